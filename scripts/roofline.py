#!/usr/bin/env python3
"""The squares step against this machine's roofline: each per-step kernel's work per item, its time,
and how far it is from the bound of its instruction mix or of its data's cache level.

Three parts (docs/PERFORMANCE.md, "The limit, as a number"):

1. **Peaks**, measured with Numba micro-benchmarks compiled like the kernels (``njit``, no fastmath,
   ``error_model="numpy"``), one core, CPU time, best of ``--repeat``: double-precision add, mul,
   add+mul, FMA (an ``llvm.fma`` intrinsic: without fastmath LLVM never fuses a*b + c, so the
   kernels contain no FMA), compare+select, min, division and square root, each as 16-op dependent
   chains per element of an L1-resident array (the elements are independent, so the vectorised
   loop and the out-of-order core keep enough chains in flight to reach throughput); the vector
   width LLVM emits (counted in each micro-benchmark's assembly); in-place read/write streaming
   bandwidth (a[i] = a[i] + s, 16 bytes per element) at L1-, L2-, L3- and DRAM-sized arrays; and
   the **peak for each kernel's own mix**: a generated loop with the kernel's counted operations
   per item (adds, muls, compare+selects, min/max, divisions, roots) spread round-robin over 8
   independent chains.
2. **Work per item**, counted by running each kernel's pure-Python source (``py_func``) on a copy
   of the frozen state with a float subclass that counts every +, −, ×, ÷, comparison, select
   (a comparison's result used by ``x if m else y``, ``and``/``or`` or ``if``), min/max, abs, negation,
   sqrt and floor, and with array wrappers that count every element loaded and stored (and the
   distinct cache lines touched: the footprint that says which cache level the data live in). The
   kernels' globals are re-bound so that the njit helpers they call (geometry, simd_math, integrate)
   run as their py_func too. These are source-level counts: LLVM may merge a repeated product or
   turn a select into min/max; the SIMD kernels' assembly counts (packed instructions per item) are
   printed beside them as a check. Integer and index arithmetic is not counted.
3. **Roofline**: the kernels timed as scripts/profile_step.py times them (its functions, one thread,
   ``--reps`` calls in one compiled loop), per kernel the achieved GFLOP/s and GB/s, the compute
   bound (the measured mix peak × items), the memory bound (bytes / streaming bandwidth of the level
   the footprint fits in), and time / max(bounds).

    python scripts/roofline.py [--case n250] [--reps 2000] [--repeat 5] [--cpu-time] [--markdown]

The flop counter is tested in tests/test_roofline.py.
"""

from __future__ import annotations

import argparse
import ast
import collections
import inspect
import math
import os
import re
import sys
import textwrap
import time
import types
from pathlib import Path

if __name__ == "__main__":
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")   # before Numba starts: one thread, the serial step

import numpy as np  # noqa: E402
from numba import njit, types as nbtypes  # noqa: E402
from numba.core.registry import CPUDispatcher  # noqa: E402
from numba.extending import intrinsic  # noqa: E402

HERE = Path(__file__).resolve().parent

# --------------------------------------------------------------------------------------------
# 1. the flop and byte counter
# --------------------------------------------------------------------------------------------

CATEGORIES = ("add", "sub", "mul", "div", "sqrt", "cmp", "sel", "minmax", "mask", "abs", "neg", "floor",
              "trans")
# what counts as a floating-point operation in the GFLOP/s figures (abs, neg and the mask logic are
# bit operations; floor is a rounding instruction; "trans" are libm calls, counted as calls)
FLOP_CATS = ("add", "sub", "mul", "div", "sqrt", "cmp", "sel", "minmax")


class Tally:
    """Operation counts, bytes loaded and stored per array, and the distinct cache lines touched."""

    def __init__(self):
        self.ops = collections.Counter()
        self.loads = collections.Counter()
        self.stores = collections.Counter()
        self.lines = collections.defaultdict(set)

    def flops(self):
        return sum(self.ops[c] for c in FLOP_CATS)

    def bytes(self):
        return sum(self.loads.values()) + sum(self.stores.values())

    def footprint(self):
        """Bytes of the distinct 64-byte lines touched."""
        return 64 * sum(len(s) for s in self.lines.values())

    def minus(self, other):
        t = Tally()
        t.ops = self.ops - other.ops
        t.loads = self.loads - other.loads
        t.stores = self.stores - other.stores
        return t


_T = [Tally()]     # the active tally (a stack of one)


def _tally():
    return _T[0]


def _raw(x):
    return x.v if isinstance(x, Mask) else x


class Mask:
    """The result of a counted comparison. Using it (``x if m else y``, ``and``, ``or``, ``if``,
    ``not``) counts one select; ``&``, ``|``, ``~`` between masks count one mask operation."""

    __slots__ = ("v",)

    def __init__(self, v):
        self.v = bool(v)

    def __bool__(self):
        _tally().ops["sel"] += 1
        return self.v

    def __and__(self, o):
        _tally().ops["mask"] += 1
        return Mask(self.v and bool(_raw(o)))

    def __or__(self, o):
        _tally().ops["mask"] += 1
        return Mask(self.v or bool(_raw(o)))

    __rand__ = __and__
    __ror__ = __or__

    def __invert__(self):
        _tally().ops["mask"] += 1
        return Mask(not self.v)


def _ieee_div(a, b):
    try:
        return a / b
    except ZeroDivisionError:
        if a != a or a == 0.0:
            return math.nan
        return math.copysign(math.inf, a) * math.copysign(1.0, b)


class CF(float):
    """A float that counts the operations done on it (results are CF too)."""

    __slots__ = ()

    def _op(cat, f):   # noqa: N805  (a factory run in the class body)
        def op(self, other):
            o = _raw(other)
            if not isinstance(o, (int, float)):
                return NotImplemented
            _tally().ops[cat] += 1
            return CF(f(float(self), float(o)))
        return op

    __add__ = _op("add", lambda a, b: a + b)
    __radd__ = _op("add", lambda a, b: b + a)
    __sub__ = _op("sub", lambda a, b: a - b)
    __rsub__ = _op("sub", lambda a, b: b - a)
    __mul__ = _op("mul", lambda a, b: a * b)
    __rmul__ = _op("mul", lambda a, b: b * a)
    __truediv__ = _op("div", _ieee_div)
    __rtruediv__ = _op("div", lambda a, b: _ieee_div(b, a))
    __pow__ = _op("mul", lambda a, b: a ** b)

    def _cmp(f):   # noqa: N805
        def op(self, other):
            o = _raw(other)
            if not isinstance(o, (int, float)):
                return NotImplemented
            _tally().ops["cmp"] += 1
            return Mask(f(float(self), float(o)))
        return op

    __lt__ = _cmp(lambda a, b: a < b)
    __le__ = _cmp(lambda a, b: a <= b)
    __gt__ = _cmp(lambda a, b: a > b)
    __ge__ = _cmp(lambda a, b: a >= b)
    __eq__ = _cmp(lambda a, b: a == b)
    __ne__ = _cmp(lambda a, b: a != b)
    __hash__ = float.__hash__
    del _op, _cmp

    def __neg__(self):
        _tally().ops["neg"] += 1
        return CF(-float(self))

    def __pos__(self):
        return self

    def __abs__(self):
        _tally().ops["abs"] += 1
        return CF(abs(float(self)))


def _counted1(cat, f):
    def g(x, *rest):
        if isinstance(x, CF):
            _tally().ops[cat] += 1
            try:
                return CF(f(float(x), *rest))
            except ValueError:
                return CF(math.nan)
        return f(x, *rest)
    return g


def _cmin(*args):
    if any(isinstance(a, CF) for a in args):
        _tally().ops["minmax"] += len(args) - 1
        return CF(min(float(a) for a in args))
    return min(*args)


def _cmax(*args):
    if any(isinstance(a, CF) for a in args):
        _tally().ops["minmax"] += len(args) - 1
        return CF(max(float(a) for a in args))
    return max(*args)


class _Shim:
    """A module whose listed functions count (math, numpy); everything else is the module's."""

    def __init__(self, mod, **fns):
        self._mod = mod
        self.__dict__.update(fns)

    def __getattr__(self, name):
        return getattr(self._mod, name)


_TRANS = {n: _counted1("trans", getattr(math, n)) for n in ("sin", "cos", "atan", "exp", "log", "tan")}
MATH = _Shim(math, sqrt=_counted1("sqrt", math.sqrt),
             atan2=lambda y, x: (_tally().ops.update(trans=1), CF(math.atan2(float(y), float(x))))[1],
             **_TRANS)


def _np_wrap(fn):
    def g(*a, **k):
        out = fn(*a, **k)
        return CA(out, "local") if isinstance(out, np.ndarray) else out
    return g


NP = _Shim(np, sqrt=_counted1("sqrt", math.sqrt), floor=_counted1("floor", lambda x: float(math.floor(x))),
           cos=_counted1("trans", math.cos), sin=_counted1("trans", math.sin),
           empty=_np_wrap(np.empty), zeros=_np_wrap(np.zeros), ones=_np_wrap(np.ones))


class CA:
    """An array whose element loads and stores are counted (per ``name``, in bytes, and the distinct
    64-byte lines touched); float elements come out as CF. Indexing with fewer indices than
    dimensions, or with a slice, gives a counted view."""

    __slots__ = ("a", "name", "base")

    def __init__(self, a, name, base=None):
        self.a = a
        self.name = name
        self.base = a if base is None else base

    @property
    def shape(self):
        return self.a.shape

    @property
    def dtype(self):
        return self.a.dtype

    @property
    def size(self):
        return self.a.size

    def __len__(self):
        return len(self.a)

    def copy(self):
        return CA(self.a.copy(), self.name)

    def _addr(self, key):
        off = sum(int(k) * s for k, s in zip(key, self.a.strides))
        return self.a.__array_interface__["data"][0] + off

    def _key(self, key):
        key = key if isinstance(key, tuple) else (key,)
        key = tuple(int(k) if isinstance(k, (int, np.integer)) else k for k in key)
        full = len(key) == self.a.ndim and all(isinstance(k, int) for k in key)
        return key, full

    def __getitem__(self, key):
        key, full = self._key(key)
        if not full:
            return CA(self.a[key], self.name, self.base)
        v = self.a[key]
        t = _tally()
        t.loads[self.name] += self.a.itemsize
        t.lines[self.name].add(self._addr(key) // 64)
        return CF(v) if self.a.dtype.kind == "f" else int(v)

    def __setitem__(self, key, value):
        key, full = self._key(key)
        if not full:
            raise TypeError("counted arrays take element stores only")
        self.a[key] = _raw(value)
        t = _tally()
        t.stores[self.name] += self.a.itemsize
        t.lines[self.name].add(self._addr(key) // 64)


_REBOUND = {}


def _sel(cond, a, b):
    """``a() if cond else b()`` with both arms evaluated, as the branch-free SIMD code computes
    both and blends (an arm that raises, e.g. an index out of range that the compiled select would
    never load, is skipped)."""
    take = bool(cond)
    try:
        va = a()
    except (IndexError, ZeroDivisionError, ValueError, OverflowError):
        va = None
    try:
        vb = b()
    except (IndexError, ZeroDivisionError, ValueError, OverflowError):
        vb = None
    v = va if take else vb
    # a data-dependent select of a constant gives a value the code goes on computing with: count
    # what is done with it too
    return CF(v) if isinstance(cond, Mask) and type(v) is float else v


class _EagerSelects(ast.NodeTransformer):
    """``A if C else B`` → ``_sel(C, lambda: A, lambda: B)``: Python evaluates one arm, the
    vectorised kernels evaluate both."""

    def visit_IfExp(self, node):
        self.generic_visit(node)
        noargs = ast.arguments(posonlyargs=[], args=[], kwonlyargs=[], kw_defaults=[], defaults=[])
        return ast.copy_location(ast.Call(func=ast.Name("_sel", ast.Load()),
                                          args=[node.test, ast.Lambda(noargs, node.body),
                                                ast.Lambda(noargs, node.orelse)], keywords=[]), node)


def _eager_function(f, g):
    """f compiled again from its source with eager selects, its globals g; None if its source is
    not available or it closes over variables."""
    if f.__code__.co_freevars:
        return None
    try:
        src = textwrap.dedent(inspect.getsource(f))
    except (OSError, TypeError):
        return None
    tree = ast.parse(src)
    fdef = tree.body[0]
    if not isinstance(fdef, ast.FunctionDef):
        return None
    fdef.decorator_list = []
    tree = ast.fix_missing_locations(_EagerSelects().visit(tree))
    ast.increment_lineno(tree, f.__code__.co_firstlineno - 1)
    loc = {}
    exec(compile(tree, f.__code__.co_filename, "exec"), g, loc)
    new = loc[f.__name__]
    new.__defaults__ = f.__defaults__
    return new


def rebound(fn, eager=True):
    """The pure-Python source of an njit function (or a plain function) with its globals re-bound:
    njit functions it calls become their own re-bound py_func, math and numpy count, and min/max
    count; with ``eager``, both arms of every ``x if c else y`` are evaluated (as in the branch-free
    SIMD code; ``if`` statements, ``and`` and ``or`` stay branches). Memoised, so mutually calling
    kernels share one re-bound copy."""
    f = fn.py_func if isinstance(fn, CPUDispatcher) else fn
    if (f, eager) in _REBOUND:
        return _REBOUND[(f, eager)]
    g = dict(f.__globals__)
    g["_sel"] = _sel
    new = (_eager_function(f, g) if eager else None) or types.FunctionType(
        f.__code__, g, f.__name__, f.__defaults__, f.__closure__)
    _REBOUND[(f, eager)] = new
    for name, v in list(g.items()):
        if isinstance(v, CPUDispatcher):
            g[name] = rebound(v, eager)
        elif v is math:
            g[name] = MATH
        elif v is np:
            g[name] = NP
    g["min"] = _cmin
    g["max"] = _cmax
    return new


def count(fn, *args, eager=True):
    """Run ``fn``'s re-bound source on ``args`` (wrap arrays with CA and floats with CF first) and
    return (its result, the Tally)."""
    t = Tally()
    _T[0], old = t, _T[0]
    try:
        out = rebound(fn, eager)(*args)
    finally:
        _T[0] = old
    return out, t


def wrap(name, a):
    """A counted copy of array ``a`` (the kernels write into their arguments)."""
    return CA(np.array(a, copy=True), name)


# --------------------------------------------------------------------------------------------
# 2. peaks
# --------------------------------------------------------------------------------------------

@intrinsic
def fma(typingctx, a, b, c):
    """llvm.fma.f64 (Numba has no fused multiply-add without fastmath)."""
    sig = nbtypes.float64(nbtypes.float64, nbtypes.float64, nbtypes.float64)

    def codegen(context, builder, signature, args):
        return builder.fma(*args)
    return sig, codegen


CHAIN = 16      # dependent operations per chain in the single-op micro-benchmarks
CHAINS = 8      # independent chains per element (and 8 elements per zmm vector: 64 in flight)
_OPS = {
    # name: (statement on chain c, k the op's index; flops per statement)
    "add": (lambda k, c: f"{c} = {c} + {1e-9 * (1 + k % 3)!r}", 1),
    "mul": (lambda k, c: f"{c} = {c} * {1.0 + 1e-9 * (1 + k % 3)!r}", 1),
    "add+mul": (lambda k, c: f"{c} = {c} * {1.0 + 1e-9 * (1 + k % 3)!r}" if (k // CHAINS) % 2
                else f"{c} = {c} + {1e-9 * (1 + k % 3)!r}", 1),
    "fma": (lambda k, c: f"{c} = fma({c}, {1.0 - 1e-9 * (1 + k % 3)!r}, {1e-9 * (1 + k % 3)!r})", 2),
    "cmp+sel": (lambda k, c: f"{c} = y if {c} > {1.5 + 1e-3 * k!r} else {c}", 2),
    "min": (lambda k, c: f"{c} = min({c}, {1.5 + 1e-3 * k!r})", 1),
    "div": (lambda k, c: f"{c} = {1.0 + 1e-9 * (1 + k % 3)!r} / {c}", 1),
    "sqrt": (lambda k, c: f"{c} = math.sqrt({c})", 1),
}


def _compile(src, name):
    g = {"njit": njit, "math": math, "fma": fma}
    exec(compile(src, f"<roofline {name}>", "exec"), g)
    return g[name]


def _kernel_src(lines, chains):
    """An njit loop over elements i of a [chains·n]: load the chains c0… from a, run ``lines``
    (statements on them; y = a[i]/2 is a second operand), store them back; ``reps`` times."""
    loads = "\n".join(f"            c{j} = a[{j} * n + i]" for j in range(chains))
    stores = "\n".join(f"            a[{j} * n + i] = c{j}" for j in range(chains))
    body = "\n".join(f"            {s}" for s in lines)
    return (f"@njit(error_model='numpy')\ndef kern(a, reps):\n    n = a.shape[0] // {chains}\n"
            f"    for r in range(reps):\n        for i in range(n):\n            y = a[i] * 0.5\n{loads}\n{body}\n"
            f"{stores}\n")


def _chain_kernel(op):
    stmt, per = _OPS[op]
    lines = [stmt(k, f"c{k % CHAINS}") for k in range(CHAIN * CHAINS)]
    return _compile(_kernel_src(lines, CHAINS), "kern"), CHAIN * CHAINS * per


def mix_kernel(counts, chains=CHAINS):
    """A loop with ``counts`` per element (add, sub, mul, div, sqrt, cmp, sel, minmax) spread
    round-robin over ``chains`` independent chains: the peak for that mix. A compare makes a mask
    that the next select of its chain uses (selects beyond the compares reuse their chain's last
    mask; compares beyond the selects are and-ed into it), so none is dead code.
    Returns (the njit kernel, its flops per element as counted by this script's categories)."""
    n = {c: int(round(counts.get(c, 0))) for c in ("add", "sub", "mul", "div", "sqrt", "cmp", "sel", "minmax")}
    pairs_ = min(n["cmp"], n["sel"])
    seq = (["add"] * n["add"] + ["sub"] * n["sub"] + ["mul"] * n["mul"] + ["div"] * n["div"]
           + ["sqrt"] * n["sqrt"] + ["minmax"] * n["minmax"] + ["cmpsel"] * pairs_
           + ["sel"] * (n["sel"] - pairs_) + ["cmpand"] * (n["cmp"] - pairs_))
    # interleave the categories evenly (as a compiler's schedule would): sort by fractional position
    pos = collections.Counter()
    tot = collections.Counter(seq)
    keyed = []
    for cat in seq:
        keyed.append(((pos[cat] + 0.5) / tot[cat], cat))
        pos[cat] += 1
    keyed.sort()
    lines = [f"m{j} = c{j} > 9.0" for j in range(chains)]
    for k, (_, cat) in enumerate(keyed):
        j = k % chains
        c = f"c{j}"
        eps = 1e-9 * (1 + k % 7)
        t = 1.5 + 1e-3 * k
        lines += {
            "add": [f"{c} = {c} + {eps!r}"],
            "sub": [f"{c} = {c} - {eps!r}"],
            "mul": [f"{c} = {c} * {1.0 + eps!r}"],
            "div": [f"{c} = {1.0 + eps!r} / {c}"],
            "sqrt": [f"{c} = math.sqrt({c})"],
            "minmax": [f"{c} = min({c}, {t!r})"],
            "cmpsel": [f"m{j} = {c} > {t!r}", f"{c} = y if m{j} else {c}"],
            "sel": [f"{c} = y if m{j} else {c}"],
            "cmpand": [f"m{j} = m{j} & ({c} < {t + 7.0!r})"],
        }[cat]
    lines += [f"c{j} = c{j} + (1.0 if m{j} else 0.0)" for j in range(chains)]
    flops = sum(n[c] for c in ("add", "sub", "mul", "div", "sqrt", "minmax", "cmp", "sel"))
    return _compile(_kernel_src(lines, chains), "kern"), flops


@njit(error_model="numpy")
def _stream(a, reps, s):
    """In-place read/write stream: 8 bytes read and 8 written per element."""
    for r in range(reps):
        for i in range(a.shape[0]):
            a[i] = a[i] + s


def _best(fn, args, repeat, clock):
    fn(*args[:1], 1, *args[2:])          # compile and warm
    best = math.inf
    for _ in range(repeat):
        t0 = clock()
        fn(*args)
        best = min(best, clock() - t0)
    return best


def vector_width(fn):
    """The widest vector registers in fn's machine code and the count of packed double arithmetic
    (add/sub/mul/div/sqrt/fma/min/max/cmp/blend) per width."""
    asm = fn.inspect_asm(fn.signatures[0])
    widths = collections.Counter()
    for line in asm.splitlines():
        m = re.match(r"\s+(v(add|sub|mul|div|sqrt|fmadd\w*|fnmadd\w*|min|max|cmp\w*|blendm)pd)\s+(.*)", line)
        if m:
            args = m.group(3)
            widths["zmm" if "zmm" in args else "ymm" if "ymm" in args else "xmm"] += 1
    return widths


ASM_KINDS = ("add", "mul", "div", "sqrt", "cmp", "sel", "minmax", "logic", "round", "fma")


def asm_mix(fn, *args):
    """Packed double instructions by kind in the machine code of ``fn`` compiled afresh (Numba
    does not show the code of a kernel loaded from its disk cache) and called on ``args``, counted
    over the widest register class that appears (the main vector loop; its prologue and epilogue
    are included). Masked moves and blends count as selects, k-register logic as logic.
    Returns ({kind: count}, doubles per vector)."""
    opts = {k: v for k, v in fn.targetoptions.items() if k in ("error_model", "fastmath", "boundscheck")}
    fresh = njit(cache=False, **opts)(fn.py_func)
    fresh(*args)
    asm = fresh.inspect_asm(fresh.signatures[0])
    per = collections.defaultdict(collections.Counter)
    for line in asm.splitlines():
        m = re.match(r"\s+(v[a-z0-9]+|k[a-z]+[bwdq])\s+(.*)", line)
        if not m:
            continue
        op, args_ = m.groups()
        if op.startswith("k"):
            per["k"]["logic"] += 1
            continue
        w = "zmm" if "zmm" in args_ else "ymm" if "ymm" in args_ else None
        if w is None or not (op.endswith("pd") or op.startswith("vbroadcast")):
            continue
        masked = "{%k" in args_
        kind = ("add" if op in ("vaddpd", "vsubpd") else "mul" if op == "vmulpd" else
                "div" if op == "vdivpd" else "sqrt" if op == "vsqrtpd" else
                "fma" if "fmadd" in op or "fmsub" in op else "cmp" if op.startswith("vcmp") else
                "sel" if op == "vblendmpd" or (masked and op.startswith("vmov")) else
                "minmax" if op in ("vminpd", "vmaxpd") else
                "logic" if op in ("vandpd", "vxorpd", "vorpd", "vandnpd") else
                "round" if op.startswith("vrndscale") or op.startswith("vround") else "move")
        per[w][kind] += 1
    w = "zmm" if per["zmm"] else "ymm"
    mix = per[w]
    mix["logic"] += per["k"]["logic"]
    return mix, (8 if w == "zmm" else 4)


def measure_peaks(repeat, clock):
    """{name: GFLOP/s (one core)} for the single-op chains, the vector width of each, and
    {level: GB/s} for the streaming loop."""
    a = np.ones(CHAINS * 256)              # 16 KB: L1
    out = {}
    width = {}
    for op in _OPS:
        fn, flops = _chain_kernel(op)
        reps = 2500
        t = _best(fn, (a, reps), repeat, clock)
        out[op] = flops * (a.size // CHAINS) * reps / t / 1e9
        width[op] = vector_width(fn)
        a[:] = 1.0
    bw = {}
    for level, nbytes, reps in (("L1", 16 << 10, 80000), ("L2", 256 << 10, 5000), ("L3", 8 << 20, 100),
                                ("DRAM", 512 << 20, 2)):
        x = np.ones(nbytes // 8)
        t = _best(_stream, (x, reps, 1e-9), repeat, clock)
        bw[level] = 16 * x.size * reps / t / 1e9
    w = vector_width(_stream)
    return out, width, bw, w


def mix_peak(counts, repeat, clock):
    """ns per item for a loop with the item's operation mix (counts per item), and the flops it
    does per item (as counted here)."""
    fn, flops = mix_kernel(counts)
    a = np.ones(CHAINS * 256)
    reps = max(20, int(1e8 / max(flops, 1) / 256))
    t = _best(fn, (a, reps), repeat, clock)
    return t / (256 * reps) * 1e9, flops, vector_width(fn)


# --------------------------------------------------------------------------------------------
# 3. the kernels: work per item (counted) and time per step (profile_step.py's timing)
# --------------------------------------------------------------------------------------------

def _import_profile_step(case, reps, cpu_time):
    """scripts/profile_step.py, imported with its own arguments (it parses them at import)."""
    argv = sys.argv
    sys.argv = ["profile_step.py", "--case", case, "--reps", str(reps), "--threads", "1"] + (
        ["--cpu-time"] if cpu_time else [])
    sys.path.insert(0, str(HERE))
    try:
        import profile_step
    finally:
        sys.argv = argv
    return profile_step


def level_of(footprint, caches):
    for name, size in caches:
        if footprint <= size:
            return name
    return "DRAM"


def cache_sizes():
    """Per-core L1d, L2 and the L3 from lscpu (bytes), for the level a footprint fits in."""
    sizes = {"L1": 48 << 10, "L2": 1 << 20, "L3": 32 << 20}
    try:
        import subprocess
        txt = subprocess.run(["lscpu", "-B"], capture_output=True, text=True).stdout
        for key, name in (("L1d cache", "L1"), ("L2 cache", "L2"), ("L3 cache", "L3")):
            m = re.search(rf"{key}:\s+(\d+)(?:.*\((\d+) instances?\))?", txt)
            if m:
                n = int(m.group(2) or 1)
                sizes[name] = int(m.group(1)) // (n if name != "L3" else 1)
    except OSError:
        pass
    return [(k, sizes[k]) for k in ("L1", "L2", "L3")]


def kernel_work(st, b, npairs, case_counts):
    """Tallies of one step's work per kernel on copies of the frozen state: {kernel: (Tally, items,
    item name)}. ``case_counts`` receives the pair counts."""
    from drumsim.integrate import correct, predict
    from drumsim.models.common.constants import P_DT, P_Y
    from drumsim.models.common.drive import drive_all
    from drumsim.models.common.rebuild import maybe_rebuild
    from drumsim.models.squares import engine as E
    from drumsim.models.squares.beams import link_forces_soa
    from drumsim.models.squares.contact import SOA_CHUNK, contact_forces_soa

    n = st.gear.shape[1]
    nlinks = len(st.link_ij)
    dt = st.dt
    half_dt2 = CF(0.5 * dt * dt)
    inv_dt = CF(1.0 / st.prm[P_DT])
    Y = CF(st.prm[P_Y])
    work = {}

    def W(name):
        arrays = dict(gear=st.gear, verts=st.verts, wv=st.wv, box=st.box, mass=st.mass, prm=st.prm,
                      force=st.force_buf, trig=st.trig, pairs=b.pairs, size=st.size, cand=b.cand, pX=b.pX,
                      pR=b.pR, link_ij=st.link_ij, link_blk=st.link_blk, lX=st.lX, lR=st.lR,
                      inv_mass=st.inv_mass, inv_inertia=st.inv_inertia, coef=st.coef, rb=st.rb,
                      grain=st.grain, driven=st.driven, drive_ref=st.drive_ref, nl_ref=b.nl_ref,
                      nl_int=b.nl_int, body_start=b.body_start, body_entries=b.body_entries,
                      cell_start=st.cell_start, cell_next=b.cell_next, cell_tmp=b.cell_tmp)
        return wrap(name, arrays[name])

    _, t = count(predict, W("gear"))
    work["predict"] = (t, n, "body")
    _, t = count(correct, W("gear"), W("force"), W("inv_mass"), W("inv_inertia"), half_dt2, W("coef"))
    work["correct"] = (t, n, "body")
    _, t = count(E.frames, W("gear"), W("verts"), W("wv"), W("box"), W("mass"), W("prm"), W("force"), W("trig"))
    work["frames"] = (t, n, "body")
    ndrv = len(st.driven)
    _, t1 = count(drive_all, W("gear"), W("driven"), W("drive_ref"), CF(0.1), CF(0.5), CF(dt))
    _, t2 = count(maybe_rebuild, W("gear"), W("rb"), W("grain"), W("prm"), W("pairs"), W("body_start"),
                  W("body_entries"), W("nl_ref"), W("nl_int"), W("cell_start"), W("cell_next"), W("cell_tmp"),
                  False, False)
    t = Tally()
    for x in (t1, t2):
        t.ops.update(x.ops)
        t.loads.update(x.loads)
        t.stores.update(x.stores)
        for k, v in x.lines.items():
            t.lines[k] |= v
    work["drive + list check"] = (t, n, "body")
    # the pairs: box test and gather (the variant the step uses), the SIMD kernel, the scatter
    branchy = npairs <= E.PREDICTABLE_PAIRS
    gather = E.gather_pair_block_branchy if branchy else E.gather_pair_block
    gear, wv, box, size, pairs = W("gear"), W("wv"), W("box"), W("size"), W("pairs")
    cand, pX = W("cand"), W("pX")
    tg = Tally()
    tk = Tally()
    npass = 0
    first = None
    for lo in range(0, npairs, SOA_CHUNK):
        m, t = count(gather, pairs, lo, min(lo + SOA_CHUNK, npairs), gear, wv, box, size, cand[0], pX[0])
        npass += m
        for k_ in ("ops", "loads", "stores"):
            getattr(tg, k_).update(getattr(t, k_))
        for k_, v in t.lines.items():
            tg.lines[k_] |= v
        if first is None:
            first = m
            # the SIMD kernel over this first block (branch-free: every pair costs the same; checked
            # on single pairs below)
            _, tk = count(contact_forces_soa, m, pX[0], Y, W("pR")[0])
            per_pair = set()
            for i in range(min(m, 40)):
                Xi = CA(np.ascontiguousarray(pX.a[0].reshape(17, -1)[:, i:i + 1].repeat(520, 1)).ravel(), "pX")
                _, ti = count(contact_forces_soa, 1, Xi, Y, W("pR")[0])
                per_pair.add(tuple(sorted(ti.ops.items())))
            case_counts["contact ops identical on every pair"] = len(per_pair) == 1
    work["box test + gather"] = (tg, npairs, "listed pair")
    # the kernel: scale the first block's tally to all passing pairs
    scale = npass / max(first, 1)
    tks = Tally()
    tks.ops = collections.Counter({k: v * scale for k, v in tk.ops.items()})
    tks.loads = collections.Counter({k: v * scale for k, v in tk.loads.items()})
    tks.stores = collections.Counter({k: v * scale for k, v in tk.stores.items()})
    tks.lines = tk.lines
    work["contact kernel"] = (tks, npass, "passing pair")
    # the scatter: _pair_chunk (gather + kernel + scatter) with the kernel run uncounted (its work
    # is above), minus the gather
    rb_chunk = rebound(E._pair_chunk)
    g = rb_chunk.__globals__
    g["contact_forces_soa"] = lambda m, X, Y_, R: contact_forces_soa(m, X.a, float(Y_), R.a)
    force = W("force")
    tall = Tally()
    try:
        for lo in range(0, npairs, SOA_CHUNK):
            _, t = count(E._pair_chunk, pairs, lo, min(lo + SOA_CHUNK, npairs), gear, wv, box, size, Y, cand[0],
                         pX[0], W("pR")[0], force, branchy)
            for k_ in ("ops", "loads", "stores"):
                getattr(tall, k_).update(getattr(t, k_))
            for k_, v in t.lines.items():
                if k_ in ("force", "pR"):
                    tall.lines[k_] |= v
    finally:
        g["contact_forces_soa"] = rebound(contact_forces_soa)
    tsc = tall.minus(tg)
    tsc.lines = tall.lines
    work["scatter of pair forces"] = (tsc, npass, "passing pair")
    # the beams: gather, SIMD kernel, scatter (links_scatter), and the SIMD kernel alone
    _, tl = count(E.links_scatter, W("link_ij"), W("link_blk"), W("gear"), W("trig"), inv_dt, W("lX"), W("lR"),
                  W("force"))
    work["beams"] = (tl, nlinks, "link")
    lX = W("lX")
    count(E.gather_link_block, W("link_ij"), 0, min(SOA_CHUNK, nlinks), W("gear"), W("trig"), inv_dt, lX[0])
    _, tlk = count(link_forces_soa, min(SOA_CHUNK, nlinks), lX[0], W("link_blk")[0], W("lR")[0])
    work["beams: SIMD kernel alone"] = (tlk, min(SOA_CHUNK, nlinks), "link")
    # the rebuild (one, forced; amortised per step by the caller)
    _, tr = count(maybe_rebuild, W("gear"), W("rb"), W("grain"), W("prm"), W("pairs"), W("body_start"),
                  W("body_entries"), W("nl_ref"), W("nl_int"), W("cell_start"), W("cell_next"), W("cell_tmp"),
                  True, False)
    work["pair-list rebuild (one)"] = (tr, n, "body")
    case_counts.update(npass=npass, nlinks=nlinks, nbodies=n, ndriven=ndrv)
    return work


def kernel_times(ps, sim, st, b, reps, clock):
    """µs per call of each kernel, with profile_step.py's functions (its compiled repeat loop),
    the whole step and the rebuild interval (profile_step.main's protocol)."""
    from drumsim.integrate import correct, predict
    from drumsim.models.common.constants import P_Y
    from drumsim.models.common.drive import drive_all
    from drumsim.models.common.rebuild import maybe_rebuild
    from drumsim.models.squares import engine as E
    from drumsim.models.squares.contact import SOA_CHUNK

    steps0, builds0 = sim.step, int(b.nl_int[2])
    sim.advance(200)
    t0 = clock()
    sim.advance(reps)
    t_step = (clock() - t0) / reps * 1e6
    interval = (sim.step - steps0) / max(int(b.nl_int[2]) - builds0, 1)
    g = st.gear.copy()
    f = st.force_buf.copy()
    half_dt2 = 0.5 * st.dt ** 2
    inv_dt = 1.0 / st.dt
    state = (st.gear, st.wv, st.box)
    npairs = int(b.nl_int[0])
    timed = ps.timed
    out = {"whole step": t_step}
    out["predict"] = timed(predict, g, reps=reps)
    out["correct"] = timed(correct, g, f, st.inv_mass, st.inv_inertia, half_dt2, st.coef, reps=reps)
    out["frames"] = timed(E.frames, st.gear, st.verts, st.wv, st.box, st.mass, st.prm, f, st.trig, reps=reps)
    gcopy = st.gear.copy()
    out["drive + list check"] = (
        timed(drive_all, gcopy, st.driven, st.drive_ref, 0.1, 0.5, st.dt, reps=reps)
        + timed(maybe_rebuild, st.gear, st.rb, st.grain, st.prm, b.pairs.copy(), b.body_start.copy(),
                b.body_entries.copy(), b.nl_ref.copy(), b.nl_int.copy(), st.cell_start.copy(), b.cell_next.copy(),
                b.cell_tmp.copy(), False, False, reps=reps))
    t_pairs = timed(E.pairs_scatter, b.pairs, npairs, *state, st.size, st.prm[P_Y], b.cand, b.pX, b.pR, f,
                    reps=reps)
    out["box test + gather"] = timed(ps._pair_gather, b.pairs, npairs, *state, st.size, b.cand, b.pX, reps=reps)
    m = E.gather_pair_block(b.pairs, 0, min(SOA_CHUNK, npairs), *state, st.size, b.cand[0], b.pX[0])
    ns_pair = timed(ps._hot_kernel, m, b.pX[0], st.prm[P_Y], b.pR[0], 10, reps=reps) * 1e3 / (10 * m)
    npass = ps._box_pass(b.pairs, npairs, st.box)
    out["contact kernel"] = ns_pair * npass / 1e3
    out["scatter of pair forces"] = t_pairs - out["box test + gather"] - out["contact kernel"]
    out["pairs (all three)"] = t_pairs
    for branchy in (True, False):
        out[f"gather ns/listed pair, {'branch' if branchy else 'branch-free'}"] = timed(
            ps._gather_with, branchy, b.pairs, npairs, *state, st.size, b.cand, b.pX, reps=reps) * 1e3 / npairs
    out["beams"] = timed(E.links_scatter, st.link_ij, st.link_blk, st.gear, st.trig, inv_dt, st.lX, st.lR, f,
                         reps=reps)
    nl0 = min(SOA_CHUNK, len(st.link_ij))
    E.gather_link_block(st.link_ij, 0, nl0, st.gear, st.trig, inv_dt, st.lX[0])
    out["beams: SIMD kernel alone"] = timed(_hot_links(), nl0, st.lX[0], st.link_blk[0], st.lR[0], 10,
                                            reps=reps) / 10 * len(st.link_ij) / nl0
    t_build = timed(ps._rebuild, st.gear, st.rb, st.grain, st.prm, b.pairs.copy(), b.body_start.copy(),
                    b.body_entries.copy(), b.nl_ref.copy(), b.nl_int.copy(), st.cell_start.copy(),
                    b.cell_next.copy(), b.cell_tmp.copy(), reps=max(reps // 10, 1))
    out["pair-list rebuild (one)"] = t_build
    out["rebuild, per step"] = t_build / interval
    return out, interval, ns_pair


def _hot_links():
    """The beams' SIMD kernel ``times`` times over one gathered block (in cache, as in the step;
    the loop of profile_step._hot_kernel)."""
    from drumsim.models.squares.beams import link_forces_soa

    @njit
    def hot(n, X, P, R, times):
        for _ in range(times):
            link_forces_soa(n, X, P, R)
    return hot


# --------------------------------------------------------------------------------------------
# report
# --------------------------------------------------------------------------------------------

def _md(rows, head):
    out = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _f(x, nd=1):
    if isinstance(x, str):
        return x
    if x == 0:
        return "0"
    if abs(x) >= 100:
        return f"{x:,.0f}"
    if abs(x) >= 10:
        return f"{x:.{max(nd - 1, 0) if nd > 1 else 1}f}"
    return f"{x:.{nd + 1}f}" if abs(x) < 1 else f"{x:.{nd}f}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default="n250", help="a case of scripts/bench.py (n250, n1000, n2000)")
    ap.add_argument("--reps", type=int, default=2000, help="calls per kernel timing (profile_step.py)")
    ap.add_argument("--repeat", type=int, default=5, help="repeats of each micro-benchmark (best taken)")
    ap.add_argument("--cpu-time", action="store_true", help="CPU time of this process instead of the wall clock")
    ap.add_argument("--no-peaks", action="store_true", help="skip the micro-benchmarks (tables need them)")
    args = ap.parse_args(argv)
    clock = time.process_time if args.cpu_time else time.perf_counter

    print(f"# {time.strftime('%Y-%m-%d %H:%M:%S %Z')}; load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} "
          f"{os.getloadavg()[2]:.2f}; {'CPU' if args.cpu_time else 'wall'} time; NUMBA_NUM_THREADS=1")
    try:
        import llvmlite.binding as llvm
        cpu = llvm.get_host_cpu_name()
    except Exception:      # pragma: no cover
        cpu = "?"
    caches = cache_sizes()
    print(f"# LLVM target CPU: {cpu}; caches per core: " + ", ".join(f"{k} {v >> 10} KiB" for k, v in caches))

    # ---- peaks
    peaks, widths, bw, sw = measure_peaks(args.repeat, clock)
    print("\n## Peaks (one core, double precision, best of %d)\n" % args.repeat)
    rows = []
    for op, gf in peaks.items():
        w = widths[op]
        reg = max(w, key=w.get) if w else "-"
        rows.append((op, f"{gf:.1f}", f"{gf / 8:.2f}" if reg == "zmm" else f"{gf / 4:.2f}", reg,
                     f"{1 / gf:.3f}"))
    print(_md(rows, ("operation", "GFLOP/s", "G vector-instr/s", "registers", "ns per flop")))
    print()
    print(_md([(k, f"{v:.0f}") for k, v in bw.items()], ("stream a[i] += s, level", "GB/s")))
    print(f"\n(stream loop registers: {dict(sw)}; sizes 16 KiB, 256 KiB, 8 MiB, 512 MiB)")

    # ---- the case, its kernels' work and times
    ps = _import_profile_step(args.case, args.reps, args.cpu_time)
    from bench import case_simulation
    sim, _ = case_simulation(args.case, 1)
    st = sim.stepper
    b = st.nb
    times, interval, ns_pair = kernel_times(ps, sim, st, b, args.reps, clock)
    npairs = int(b.nl_int[0])
    ev = st.evaluate(force_build=False)
    nover = int((ev.pair_out[:ev.n_pairs, 4] > 0).sum())
    cc = {}
    t0 = time.perf_counter()
    work = kernel_work(st, b, npairs, cc)
    t_count = time.perf_counter() - t0
    grains = int((st.grain >= 0).sum())
    print(f"\n## case {args.case}: {sim.n} bodies ({grains} in grains, {cc['ndriven']} driven), {cc['nlinks']} links, "
          f"listed pairs {npairs:,}, box-pass {cc['npass']:,}, overlapping {nover:,}; rebuilt every "
          f"{interval:.0f} steps; (counting took {t_count:.1f} s; contact ops identical on every pair "
          f"checked: {cc['contact ops identical on every pair']})")

    # ---- work per item
    print("\n## Work per item (source-level counts; bytes = element loads + stores × 8)\n")
    rows = []
    for name, (t, items, unit) in work.items():
        o = t.ops
        per = {c: o[c] / items for c in CATEGORIES}
        fl = t.flops() / items
        by = t.bytes() / items
        rows.append((name, unit, f"{items:,}", _f(per["add"] + per["sub"]), _f(per["mul"]), _f(per["div"]),
                     _f(per["sqrt"]), _f(per["cmp"]), _f(per["sel"]), _f(per["minmax"]),
                     _f(per["abs"] + per["neg"] + per["mask"] + per["floor"]), _f(per["trans"]),
                     _f(fl), _f(by), f"{fl / by:.2f}" if by else "-",
                     f"{t.footprint() / 1024:.0f}"))
    print(_md(rows, ("kernel", "item", "items/step", "add/sub", "mul", "div", "sqrt", "cmp", "select",
                     "min/max", "bit ops", "libm", "flops", "bytes", "flop/byte", "footprint KiB")))
    print("\nbytes per item by array:")
    for name, (t, items, unit) in work.items():
        parts = collections.Counter()
        for k, v in t.loads.items():
            parts[k + " r"] += v / items
        for k, v in t.stores.items():
            parts[k + " w"] += v / items
        print(f"  {name} (per {unit}): " + ", ".join(f"{k} {v:.1f}" for k, v in sorted(parts.items()) if v))

    # ---- the SIMD kernels' assembly
    from drumsim.models.squares import engine as E
    from drumsim.models.squares.beams import link_forces_soa
    from drumsim.models.squares.contact import contact_forces_soa
    from drumsim.models.common.constants import P_Y
    from drumsim.models.squares.contact import SOA_CHUNK
    print("\n## Packed instructions in the machine code's vector loop (each does one op for each of the 8 "
          "items in its lanes: the count is the ops per item), and the peak of that mix\n")
    nl0 = min(SOA_CHUNK, len(st.link_ij))
    m0 = E.gather_pair_block(b.pairs, 0, min(SOA_CHUNK, npairs), st.gear, st.wv, st.box, st.size, b.cand[0],
                             b.pX[0])
    rows = []
    machine = {}
    for name, fn, fargs in (
            ("contact kernel", contact_forces_soa, (m0, b.pX[0].copy(), st.prm[P_Y], b.pR[0].copy())),
            ("beams: SIMD kernel alone", link_forces_soa, (nl0, st.lX[0].copy(), st.link_blk[0], st.lR[0].copy())),
            ("frames: body_trig (sincos)", E.body_trig, (st.gear, st.trig[0].copy(), st.trig[1].copy()))):
        mix, lanes = asm_mix(fn, *fargs)
        per = {k: mix.get(k, 0) for k in ASM_KINDS}   # one lane per item: a vector instruction per item
        ns, _, _ = mix_peak(per, args.repeat, clock)
        machine[name] = ns
        rows.append((name, "zmm" if lanes == 8 else "ymm", *(f"{per[k]:.1f}" for k in ASM_KINDS), f"{ns:.2f}"))
    print(_md(rows, ("kernel", "width", *ASM_KINDS, "mix peak ns/item")))
    print("(the mix peak of the machine code leaves out logic, rounding and moves: loads, stores and "
          "register copies)")

    # ---- mix peaks and the roofline
    rooft = {
        "predict": "predict", "correct": "correct", "frames": "frames", "drive + list check": "drive + list check",
        "box test + gather": "box test + gather", "contact kernel": "contact kernel",
        "scatter of pair forces": "scatter of pair forces", "beams": "beams",
        "beams: SIMD kernel alone": "beams: SIMD kernel alone",
    }
    print("\n## Roofline (µs per step; compute bound = items × the measured peak of the kernel's own mix;\n"
          "## memory bound = bytes / streaming bandwidth of the level its footprint fits in)\n")
    rows = []
    summary = []
    for name, key in rooft.items():
        t, items, unit = work[key]
        per = {c: t.ops[c] / items for c in CATEGORIES}
        counts = {c: per[c] for c in ("add", "sub", "mul", "div", "sqrt", "cmp", "sel", "minmax")}
        if sum(counts.values()) >= 0.5:
            ns_item, _, _ = mix_peak(counts, args.repeat, clock)
        else:
            ns_item = 0.0
        tc = ns_item * items / 1e3
        lev = level_of(t.footprint(), caches)
        tm = t.bytes() / (bw[lev] * 1e9) * 1e6
        tt = times[name]
        bound = max(tc, tm)
        if name in machine:
            tcm = f"{_f(machine[name] * items / 1e3)}"
        else:
            tcm = ""
        rows.append((name, _f(tt), _f(t.flops() / tt / 1e3), _f(t.bytes() / tt / 1e3), _f(tc), tcm,
                     f"{_f(tm)} ({lev})",
                     "compute" if tc >= tm else "memory", _f(bound), f"{tt / bound:.1f}" if bound > 0 else "-",
                     _f(tt - bound)))
        if not name.startswith("beams:"):
            summary.append((tt - bound, name))
    rows.append(("pair-list rebuild, per step", _f(times["rebuild, per step"]), "", "", "", "", "",
                 "integer/branch", "", "", ""))
    rest = times["whole step"] - sum(times[k] for k in ("predict", "correct", "frames", "drive + list check",
                                                         "pairs (all three)", "beams", "rebuild, per step"))
    rows.append(("whole step (measured)", _f(times["whole step"]), *[""] * 9))
    rows.append(("  not in the kernels above", _f(rest), *[""] * 9))
    print(_md(rows, ("kernel", "time µs", "GFLOP/s", "GB/s", "compute bound µs", "(machine code's mix)",
                     "memory bound µs (level)",
                     "bound", "bound µs", "time / bound", "gap µs")))
    print(f"\n(contact kernel {ns_pair:.1f} ns per box-passing pair on a block in cache; the scatter is "
          f"pairs_scatter − gather − kernel; one rebuild {times['pair-list rebuild (one)']:.0f} µs every "
          f"{interval:.0f} steps)")
    print("(box test + gather on this list, ns per listed pair: the box test as a branch "
          f"{times['gather ns/listed pair, branch']:.2f}, branch-free "
          f"{times['gather ns/listed pair, branch-free']:.2f}; the step takes the "
          f"{'branch' if npairs <= E.PREDICTABLE_PAIRS else 'branch-free'} one)")
    summary.sort(reverse=True)
    print("\nlargest gaps (µs per step above the bound): " + "; ".join(f"{n} {g:.1f}" for g, n in summary[:4]))
    print(f"# done {time.strftime('%H:%M:%S')}; load: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
