"""Say when Numba compiles, whatever the install (docs/CLI.md, "Progress").

Numba's disk cache is keyed on each source file's absolute path and modification stamp, so whether
the cache folder holds *some* compiled kernels says nothing about whether *this* install's kernels
are in it: a second install of the same sources (a wheel, a fresh clone, a venv elsewhere) shares
the folder (drumsim/__init__.py names it after a hash of the sources) and compiles anyway. Rather
than guess from the folder, this module listens to Numba's own event ``numba:compile``, which Numba
fires exactly when it compiles a function (after a cache miss) and never when it loads one from the
cache: a compile is announced the moment it starts, for every kernel family (the run's grain
model: squares, disks or compound, and the contact output), from any install, and never when
nothing compiles.

    watch = CompileWatch(say)      # say(text): where the lines go
    with watch:                    # this thread's compiles are announced through say()
        ...                        # build the Simulation, run
        watch.report()             # "compiled the squares model in 36 s", once it is over

The listener is process-wide (installed once); each thread has at most one active watch, so sweep
points run in threads announce their own compiles.
"""

from __future__ import annotations

import threading
import time

# the contact output's kernels live in the model's contact_output module (models/squares/); a cold
# compile of them took about this long on the 2-core AMD EPYC VM (2026-12-20; docs/CLI.md). A grain
# model's own estimate is its Model.compile_seconds.
CONTACTS_MODULE_SUFFIX = ".contact_output"
CONTACTS_SECONDS = 90

AGAIN_REPORTED = 10.0   # s: a later compile of a family already announced is reported when this long

_local = threading.local()
_install_lock = threading.Lock()
_installed = False


def family_of(module: str | None, model: str | None = None) -> tuple[str, int] | None:
    """The kernel family of a module compiled while a run of grain model ``model`` builds or
    steps: its name and a cold compile's seconds; None when the module is not drumsim's (other
    packages' Numba functions are not announced)."""
    if not module or not module.startswith("drumsim"):
        return None
    if module.endswith(CONTACTS_MODULE_SUFFIX):
        return "the contact output", CONTACTS_SECONDS
    if model:
        from .models import get

        try:
            seconds = get(model).compile_seconds
        except Exception:  # noqa: BLE001  (a name the registry does not hold: no estimate)
            seconds = 60
        return f"the {model} model", seconds
    return "drumsim", 60


def _install() -> None:
    global _installed
    with _install_lock:
        if _installed:
            return
        from numba.core import event

        class _Listener(event.Listener):
            def on_start(self, ev):
                depth = getattr(_local, "depth", 0)
                _local.depth = depth + 1
                watch = getattr(_local, "watch", None)
                if watch is not None and depth == 0:
                    disp = (ev.data or {}).get("dispatcher")
                    fn = getattr(disp, "py_func", None)
                    try:            # saying so must never break the compile it reports
                        watch._started(getattr(fn, "__module__", None), getattr(fn, "__qualname__", "?"))
                    except Exception:  # noqa: BLE001
                        pass

            def on_end(self, ev):
                _local.depth = max(0, getattr(_local, "depth", 1) - 1)
                watch = getattr(_local, "watch", None)
                if watch is not None and _local.depth == 0:
                    watch._ended()

        event.register("numba:compile", _Listener())
        _installed = True


class CompileWatch:
    """Announce this thread's Numba compiles of drumsim kernels through ``say(text)``: one line when
    compiling begins (the family and an estimate), and :meth:`report` one line when it is over."""

    def __init__(self, say, model: str | None = None):
        self.say = say
        self.model = model         # grains.shape of the run: names the family
        self._open = None          # [family, t_start, t_last_end, n_functions, again] until reported
        self._prev = None
        self.seconds = 0.0         # compile time announced so far (s, wall)
        self.families: list[str] = []
        self._timer = None         # threading.Timer of a burst not announced (more of a family)
        self._active = False       # a top-level compile is going on now

    def __enter__(self):
        _install()
        self._prev = getattr(_local, "watch", None)
        _local.watch = self
        return self

    def __exit__(self, *exc):
        _local.watch = self._prev
        return False

    def _started(self, module, qualname):
        fam = family_of(module, self.model)
        if fam is None:
            return
        name, est = fam
        now = time.perf_counter()
        self._active = True
        if self._open is not None:
            if name == self._open[0] or name in self.families:
                self._open[3] += 1
                return
            self.report()               # a new family within a burst: close the one open, announce this
        again = name in self.families
        self._open = [name, now, now, 1, again]
        if again:                       # more of a family already announced: said when it is long
            timer = threading.Timer(AGAIN_REPORTED, self._late, args=(self._open,))
            timer.daemon = True
            self._timer = timer
            timer.start()
            return
        self.families.append(name)
        self.say(f"compiling the Numba kernels of {name} ({module}.{qualname} is not in this install's "
                 f"cache; about {est} s on 2 cores, cached for the next run) …")

    def _late(self, burst):
        """A compile of a family announced before has gone on for AGAIN_REPORTED s: say so now."""
        if self._open is burst and burst[4] is True and self._active:
            burst[4] = "late"
            self.say(f"compiling more Numba kernels of {burst[0]} ({AGAIN_REPORTED:.0f} s so far) …")

    def _ended(self):
        self._active = False
        if self._open is not None:
            self._open[2] = time.perf_counter()

    @property
    def compiling(self) -> bool:
        """An announced compile that :meth:`report` has not closed yet."""
        return self._open is not None

    def report(self) -> None:
        """Close the announced compile, if any: ``compiled … in N s``."""
        if self._open is None:
            return
        name, t0, t1, n, again = self._open
        self._open = None
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        dur = (t1 if t1 > t0 else time.perf_counter()) - t0
        self.seconds += dur
        if not again or dur >= AGAIN_REPORTED:
            self.say(f"compiled {'more of ' if again else ''}{name} in {dur:.0f} s ({n} top-level function(s))")
