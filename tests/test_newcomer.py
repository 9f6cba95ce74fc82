"""Issue 21: the newcomer's first ten minutes, files OVITO opens, a log a LAMMPS user can parse.

- the README's "First run" block works as written, in order, after `make run` (runs/demo filled);
  every file in the run directory is one the README's outputs list names; `analyze` says its paths;
- a Numba compile is announced from Numba's own compile event: also from a second install of the same
  sources sharing the cache folder (Numba keys its index on the absolute path), and never on a hit;
- the start line's plan against what was simulated (settling ends early);
- RUN/thermo.csv: named phases, one row per frame, units sidecar; a resume keeps rows up to its step;
- `drumsim export`: LAMMPS dumps read back, every body, frame and contact accounted for;
- `drumsim diff`; `--threads 0`; the HDF5 locking clash in one line; units as str;
- the commit stamped into a built wheel; the SPDX licence without setuptools warnings.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, TINY, VENV_BIN, run_cli

TINY_SCHEDULE = ["--set", "schedule.stage_time=0.02"]
# the README's demo with tiny steps: the same drum and grains, 0.13 s simulated
DEMO_TINY = ("--set schedule.settle_time=0.05 --set schedule.settle_speed=0 --set schedule.relax_time=0.02 "
             "--set schedule.stage_time=0.02")


def _readme_block(title: str) -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    sec = text[text.index(f"## {title}"):]
    block = sec[sec.index("```sh") + len("```sh"):]
    block = block[:block.index("```")]
    return [ln for ln in block.strip().splitlines() if ln.strip()]


def _readme_outputs() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    return text[text.index("## The outputs"):text.index("What the directory promises")]


@pytest.mark.slow
def test_readme_first_run_block_works_as_written(tmp_path):
    """A fresh clone after `make run`: .venv exists, runs/demo holds the demo. Each line of the
    block runs in one bash, as written (the run line gets tiny steps appended), and exits 0."""
    work = tmp_path / "clone"
    (work / ".venv" / "bin").mkdir(parents=True)
    (work / ".venv" / "bin" / "activate").write_text(
        f'export PATH="{VENV_BIN}:$PATH"\nexport PYTHONPATH="{ROOT}${{PYTHONPATH:+:$PYTHONPATH}}"\n')
    (work / "runs" / "demo").mkdir(parents=True)
    (work / "runs" / "demo" / "config.toml").write_text("seed = 1\n")    # what make run left there
    lines = _readme_block("First run")
    assert lines[0].startswith(". .venv/bin/activate")
    script = ["set -e"]
    for ln in lines:
        cmd = ln.split("  #")[0].strip()
        if cmd.startswith("drumsim run "):
            cmd += " " + DEMO_TINY
        script += [f"echo '>>> {cmd}'", cmd]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PATH"] = "/usr/bin:/bin"          # drumsim only through the activated environment
    r = subprocess.run(["bash", "-c", "\n".join(script)], cwd=work, capture_output=True, text=True,
                       timeout=900, env=env)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    out = r.stdout
    run = work / "runs" / "first"
    # analyze says where it wrote the summary, the tables, the figures and the ParaView files
    assert f"wrote {Path('runs/first/analysis/summary.json')}" in out
    assert "figures in runs/first/analysis/figures" in out and "fig8_theta_fcum.png" in out
    assert "runs/first/trajectory.xdmf" in out and "wrote runs/first/export/trajectory.lammpstrj" in out
    assert out.rstrip().splitlines()[-3].startswith("step,time,phase,stage,omega")     # head -n 3 thermo.csv
    # every file in the run directory is listed in the README's outputs
    listed = _readme_outputs()
    names = [p.relative_to(run).as_posix() for p in run.rglob("*") if p.is_file()]
    for name in names:
        base = name.split("/")[0] if not name.startswith(("analysis/", "export/")) else name
        if base.startswith("analysis/figures/"):
            base = "analysis/figures/*.png"
        assert f"`{base}`" in listed, f"{name} is not in the README's outputs list"


def test_readme_outputs_list_names_every_output_drumsim_knows():
    from drumsim.io.rundir import OUTPUTS
    from drumsim.progress import THERMO_NAME, THERMO_UNITS_NAME

    listed = _readme_outputs()
    for name in (*OUTPUTS, THERMO_NAME, THERMO_UNITS_NAME, "analysis/stages.units.csv"):
        if name in ("segments", "analysis"):
            continue
        assert re.search(rf"`{re.escape(name)}/?`", listed), name


# ------------------------------------------------------------------------------ compile announcements
PROBE = textwrap.dedent('''
    from numba import njit

    @njit(cache=True)
    def probe(x):
        s = 0.0
        for i in range(x.size):
            s += x[i] * x[i]
        return s
''')

WATCH = textwrap.dedent('''
    import sys
    import numpy as np
    from drumsim.jitwatch import CompileWatch
    lines = []
    with CompileWatch(lines.append, model="squares") as w:
        import drumsim_probe_kernels as m
        m.probe(np.arange(3.0))
        w.report()
    print(repr(lines))
''')


def test_a_compile_is_announced_from_any_install_and_only_then(tmp_path):
    """Two installs of the same source at different paths share one NUMBA_CACHE_DIR (as two installs
    of drumsim share the folder named after the sources' hash). Numba keys its index on the absolute
    path: the second install compiles again, and is announced; a cache hit is not."""
    cache = tmp_path / "cache"
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "drumsim_probe_kernels.py").write_text(PROBE)

    def watch(where):
        env = {**os.environ, "NUMBA_CACHE_DIR": str(cache),
               "PYTHONPATH": os.pathsep.join([str(tmp_path / where), str(ROOT)])}
        r = subprocess.run([sys.executable, "-c", WATCH], capture_output=True, text=True, env=env, timeout=300)
        assert r.returncode == 0, r.stderr
        return eval(r.stdout.strip().splitlines()[-1])

    first = watch("a")
    assert len(first) == 2 and first[0].startswith("compiling the Numba kernels of the squares model")
    assert "drumsim_probe_kernels.probe" in first[0] and "about" in first[0] and first[1].startswith("compiled")
    assert watch("a") == []                      # loaded from the cache: nothing to say
    assert any(cache.rglob("*.nbi"))             # the folder holds kernels ...
    second = watch("b")                          # ... but not this install's
    assert second and second[0].startswith("compiling the Numba kernels")


def test_a_second_install_of_drumsim_announces_its_compile(tmp_path):
    """drumsim itself, copied to another path (a second install of the same sources, outside the
    checkout): it shares the cache folder named after the sources' hash, which holds the checkout's
    kernels, and must still say that it compiles before the start line. Stopped once it has said so."""
    import signal
    import time

    r = run_cli("run", TINY, "-o", tmp_path / "warm", "--threads", "1", "--quiet", *TINY_SCHEDULE)
    assert r.returncode == 0, r.stderr                     # the checkout's kernels are in the cache
    site = tmp_path / "site"
    shutil.copytree(ROOT / "drumsim", site / "drumsim", ignore=shutil.ignore_patterns("__pycache__", "data"))
    env = {**os.environ, "PYTHONPATH": str(site), "NUMBA_NUM_THREADS": "2"}
    code = "import sys, drumsim; print(drumsim.__file__, flush=True); from drumsim.cli import main; main()"
    p = subprocess.Popen([sys.executable, "-c", code, "run", str(TINY), "-o", str(tmp_path / "run"), "--threads", "1"],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=tmp_path,
                         start_new_session=True)
    lines = []
    deadline = time.monotonic() + 300
    try:
        for line in p.stdout:
            lines.append(line.rstrip())
            if line.startswith(("compiling the Numba kernels", "drumsim: ")) or time.monotonic() > deadline:
                break
    finally:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
    assert lines[0].startswith(str(site)), lines[:2]       # the copy, not the checkout
    assert lines[-1].startswith("compiling the Numba kernels of the squares model"), lines


def test_families_are_named_and_other_packages_are_not_announced():
    from drumsim.jitwatch import family_of

    assert family_of("drumsim.models.squares.contact_output", "squares")[0].startswith("the contact output")
    assert family_of("drumsim.models.disks.forces", "disks")[0] == "the disks model"
    assert family_of("drumsim.neighbors", "compound")[0] == "the compound model"
    assert family_of("shapely.ops", "squares") is None and family_of(None) is None


def test_every_family_is_announced_also_inside_a_burst_of_another(monkeypatch):
    """The first sample compiles more of the model, then the first frame the contact output, with no
    report between them: the contact output is announced all the same; a long compile of more of a
    family already announced is said while it goes on."""
    import time

    from drumsim import jitwatch

    lines = []
    w = jitwatch.CompileWatch(lines.append, model="squares")
    w._started("drumsim.models.squares.beams", "link_force")
    w._ended()
    w.report()
    assert len(lines) == 2 and "the squares model" in lines[0] and lines[1].startswith("compiled the squares")
    w._started("drumsim.observables", "measure")          # more of the model: not announced
    w._ended()
    assert len(lines) == 2
    w._started("drumsim.neighbors", "build_pairs")
    w._ended()
    w._started("drumsim.models.squares.contact_output", "_contacts")   # a new family inside the same burst
    assert len(lines) == 3 and lines[2].startswith("compiling the Numba kernels of the contact output")
    w._ended()
    w.report()
    assert lines[-1].startswith("compiled the contact output")
    monkeypatch.setattr(jitwatch, "AGAIN_REPORTED", 0.05)
    n = len(lines)
    w._started("drumsim.models.squares.contact_output", "other")              # more of an announced family, and long
    time.sleep(0.3)
    assert lines[n].startswith("compiling more Numba kernels of the contact output")
    w._ended()
    w.report()
    assert lines[-1].startswith("compiled more of the contact output")


def test_the_run_announces_through_the_reporter_into_console_and_log(tmp_path, monkeypatch):
    """The runner's watch: a compile that starts while the Simulation is built is said on the
    console before the start line, and kept in the log; nothing is said on a warm cache."""
    import io

    from rich.console import Console

    from drumsim import runner
    from drumsim.progress import COMPILING

    real_run = runner.Run

    def compiling_run(*args, **kwargs):       # a cold cache, as Numba reports it
        from drumsim import jitwatch

        w = jitwatch._local.watch
        w._started("drumsim.models.squares.beams", "link_force")
        w._ended()
        return real_run(*args, **kwargs)

    out = io.StringIO()
    monkeypatch.setattr(runner, "Run", compiling_run)
    assert runner.execute_run(TINY, tmp_path / "run", {"schedule.stage_time": 0.02}, threads=1,
                              console=Console(file=out, width=200)) == 0
    printed = out.getvalue()
    assert COMPILING + " the squares model" in printed
    assert printed.index(COMPILING) < printed.index("compiled the squares model") < printed.index("drumsim: ")
    log = (tmp_path / "run" / "log.txt").read_text(encoding="utf-8")
    assert COMPILING in log and "compiled the squares model" in log
    monkeypatch.setattr(runner, "Run", real_run)
    out2 = io.StringIO()
    assert runner.execute_run(TINY, tmp_path / "run2", {"schedule.stage_time": 0.02}, threads=1,
                              console=Console(file=out2, width=200)) == 0
    assert COMPILING not in out2.getvalue()


# ------------------------------------------------------------------------------ plan, thermo
def test_start_line_plans_at_most_and_summary_says_what_ran(tmp_path):
    """Settling that ends when the bed is at rest is a cap: the start line says "at most", and the
    summary the simulated time beside the plan and where settling ended."""
    sets = ["--set", "schedule.settle_speed=1000", "--set", "schedule.settle_time=0.2", *TINY_SCHEDULE]
    r = run_cli("run", TINY, "-o", tmp_path / "run", "--threads", "1", *sets)
    assert r.returncode == 0, r.stderr
    start = next(ln for ln in r.stdout.splitlines() if ln.startswith("drumsim: "))
    assert "at most 0.28 s simulated (settling until the bed is at rest (at most 0.2 s)" in start, start
    assert "3 stages, 0.02 s each, at Ω = 0.5, 1.3, 0.5 1/s" in start
    assert "(planned at most 0.28 s; settling ended at t = 0.05 s, the bed at rest)" in r.stdout
    assert "stage -1" not in r.stdout and "settle, Ω = 0.00" in r.stdout


def test_thermo_csv_rows_phases_and_units(tmp_path):
    r = run_cli("run", TINY, "-o", tmp_path / "run", "--threads", "1", "--quiet", *TINY_SCHEDULE)
    assert r.returncode == 0, r.stderr
    from drumsim.progress import THERMO_COLUMNS

    path = tmp_path / "run" / "thermo.csv"
    t = np.genfromtxt(path, delimiter=",", names=True, dtype=None, encoding="utf-8")
    assert t.dtype.names == tuple(c for c, _, _ in THERMO_COLUMNS)
    # one row per frame: output.frame_interval = 0.005 s, 0.1 s simulated
    assert np.allclose(t["time"], np.arange(0, 0.1 + 1e-9, 0.005), atol=1e-12)
    assert list(dict.fromkeys(t["phase"])) == ["settle", "relax", "up", "down"]
    assert set(t["stage"][t["phase"] == "up"]) == {0, 1} and set(t["stage"][t["phase"] == "down"]) == {2}
    assert np.all(t["stage"][np.isin(t["phase"], ["settle", "relax"])] == -1)
    assert np.all(np.isfinite(t["kinetic_energy"])) and t["n_contacts"].max() > 0
    units = (tmp_path / "run" / "thermo.units.csv").read_text().splitlines()
    assert units[0] == "column,unit,description" and units[2].startswith("time,s,")
    assert any(u.startswith("theta_com,degree,") for u in units)
    # the run's own observables at the same steps
    from drumsim.analysis import open_run

    with open_run(tmp_path / "run") as run:
        ke = run.observables["kinetic_energy"]
        for step, val in zip(t["step"], t["kinetic_energy"]):
            k = np.flatnonzero(ke.step == step)
            assert k.size == 1 and np.isclose(ke.value[k[0]], val, rtol=1e-5, atol=1e-9)


def test_thermo_resume_keeps_rows_up_to_the_checkpoint(tmp_path):
    from drumsim.progress import ThermoTable

    d = tmp_path
    (d / "thermo.csv").write_text("step,time\n0,0\n100,0.1\n200,0.2\n300,0.3\n")
    ThermoTable(d, resume_step=200).close()
    assert (d / "thermo.csv").read_text().splitlines()[1:] == ["0,0", "100,0.1", "200,0.2"]
    ThermoTable(d, resume_step=None).close()         # a fresh run starts it anew
    assert len((d / "thermo.csv").read_text().splitlines()) == 1


# ------------------------------------------------------------------------------ export, diff
@pytest.fixture(scope="module")
def contact_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("c") / "run"
    r = run_cli("run", TINY, "-o", d, "--threads", "1", "--quiet", "--set", "output.contacts=true", *TINY_SCHEDULE)
    assert r.returncode == 0, r.stderr
    return d


def test_export_lammps_every_body_frame_and_contact(contact_run):
    from drumsim.analysis import open_run
    from drumsim.io.lammpsdump import DUMP_COLUMNS, LOCAL_COLUMNS, read_dump

    r = run_cli("export", contact_run)
    assert r.returncode == 0, r.stderr
    assert f"wrote {contact_run / 'export' / 'trajectory.lammpstrj'}" in r.stdout
    snaps = read_dump(contact_run / "export" / "trajectory.lammpstrj")
    local = read_dump(contact_run / "export" / "contacts.lammpstrj")
    with open_run(contact_run) as run:
        assert len(snaps) == len(local) == run.n_frames
        fr = run.read_frames(0, run.n_frames, names=("position", "angle", "velocity"))
        for k, s in enumerate(snaps):
            assert s["step"] == run.frame_step[k] and s["columns"] == list(DUMP_COLUMNS)
            d = {c: s["data"][:, i] for i, c in enumerate(s["columns"])}
            assert np.array_equal(d["id"], np.arange(1, run.bodies.n + 1))
            assert np.array_equal(d["type"], run.bodies.species + 1)
            assert np.array_equal(d["mol"], run.bodies.grain + 1)
            assert np.allclose(np.column_stack([d["x"], d["y"]]), fr["position"][k], rtol=1e-8, atol=1e-12)
            assert np.allclose(np.column_stack([d["vx"], d["vy"]]), fr["velocity"][k], rtol=1e-8, atol=1e-9)
            assert np.allclose(2 * np.arctan2(d["quatk"], d["quatw"]), fr["angle"][k], atol=1e-8)
            assert np.all(d["z"] == 0) and np.allclose(d["mass"], run.bodies.mass, rtol=1e-8)
            (x0, x1), (y0, y1), (z0, z1) = s["box"]
            assert x0 < d["x"].min() and d["x"].max() < x1 and y0 < d["y"].min() and z0 < 0 < z1
            c = run.read_contacts(k)
            lc = local[k]
            assert lc["columns"] == list(LOCAL_COLUMNS) and lc["data"].shape[0] == len(c["bodies"])
            if len(c["bodies"]):
                assert np.array_equal(lc["data"][:, 1:3], c["bodies"] + 1)
                assert np.allclose(lc["data"][:, 3:5], c["force"], rtol=1e-8)
        assert sum(len(s["data"]) for s in local) > 0


def test_export_gsd_polygons_read_back_with_gsd(contact_run):
    """GSD with each body's triangle as its type's polygon, read back with the gsd package itself:
    every frame, body, shape, orientation and velocity."""
    gsd_hoomd = pytest.importorskip("gsd.hoomd")
    from drumsim.analysis import open_run

    r = run_cli("export", contact_run, "--format", "gsd")
    assert r.returncode == 0, r.stderr
    path = contact_run / "export" / "trajectory.gsd"
    assert f"wrote {path}" in r.stdout
    with open_run(contact_run) as run, gsd_hoomd.open(path) as f:
        b = run.bodies
        assert len(f) == run.n_frames
        fr = run.read_frames(0, run.n_frames, names=("position", "angle", "velocity"))
        for k, g in enumerate(f):
            p = g.particles
            assert g.configuration.step == run.frame_step[k] and g.configuration.dimensions == 2
            assert g.configuration.box[0] > 2 * run.radius and g.log["time"][0] == pytest.approx(run.frame_time[k])
            assert p.N == b.n
            assert np.allclose(p.position[:, :2], fr["position"][k] - run.center, atol=1e-6)
            assert np.allclose(p.velocity[:, :2], fr["velocity"][k], rtol=1e-6, atol=1e-5)
            assert np.allclose(2 * np.arctan2(p.orientation[:, 3], p.orientation[:, 0]), fr["angle"][k], atol=1e-6)
            assert np.array_equal(g.log["particles/grain"], b.grain)
            assert np.array_equal(g.log["particles/species"], b.species)
            for i in range(b.n):
                shape = p.type_shapes[p.typeid[i]]
                assert shape["type"] == "Polygon" and np.allclose(shape["vertices"], b.vertices[i], atol=1e-12)
            assert np.allclose(p.mass, b.mass, rtol=1e-6)


LAMMPS_READ = textwrap.dedent('''
    import json, sys
    import numpy as np
    from lammps import lammps
    lmp = lammps(cmdargs=["-log", "none", "-screen", "none"])
    for c in ("units cgs", "atom_style atomic", "atom_modify map array", "region box block -9 9 -9 9 -1 1",
              "create_box 4 box", "mass * 1.0"):
        lmp.command(c)
    out = []
    for s in json.loads(sys.argv[2]):
        lmp.command(f"read_dump {sys.argv[1]} {s} x y z vx vy vz type box yes add keep")
        ids = np.array(lmp.numpy.extract_atom("id"))
        o = np.argsort(ids)
        x, v = np.array(lmp.numpy.extract_atom("x")), np.array(lmp.numpy.extract_atom("v"))
        box = lmp.extract_box()
        out.append({"n": lmp.get_natoms(), "id": ids[o].tolist(), "x": x[o, :2].tolist(), "v": v[o, :2].tolist(),
                    "type": np.array(lmp.numpy.extract_atom("type"))[o].tolist(), "lo": box[0], "hi": box[1]})
    print(json.dumps(out))
''')


def _peer_python():
    """The LAMMPS peer environment (Makefile: PEERS_VENV, `make peers-venv`), or None."""
    cand = os.environ.get("PEER_PYTHON") or str(Path.home() / ".cache" / "drumsim" / "peers-venv" / "bin" / "python")
    if not Path(cand).exists():
        return None
    env = {**os.environ, "LD_LIBRARY_PATH": str(Path(cand).parent.parent / "lib")}
    r = subprocess.run([cand, "-c", "import lammps"], capture_output=True, env=env, timeout=60)
    return (cand, env) if r.returncode == 0 else None


def test_lammps_read_dump_reads_the_export(contact_run):
    """LAMMPS itself (read_dump, from the peer environment) reads every frame of the export: every
    body, its type, position, velocity and the box."""
    peer = _peer_python()
    if peer is None:
        pytest.skip("no LAMMPS peer environment (make peers-venv, or PEER_PYTHON)")
    from drumsim.analysis import open_run

    assert run_cli("export", contact_run).returncode == 0
    dump = contact_run / "export" / "trajectory.lammpstrj"
    with open_run(contact_run) as run:
        steps = [int(s) for s in run.frame_step]
        fr = run.read_frames(0, run.n_frames, names=("position", "velocity"))
        r = subprocess.run([peer[0], "-c", LAMMPS_READ, str(dump), json.dumps(steps)], capture_output=True,
                           text=True, env=peer[1], timeout=600)
        assert r.returncode == 0, r.stderr[-2000:]
        got = json.loads(r.stdout.strip().splitlines()[-1])
        assert len(got) == run.n_frames
        for k, g in enumerate(got):
            assert g["n"] == run.bodies.n and g["id"] == list(range(1, run.bodies.n + 1))
            assert g["type"] == (run.bodies.species + 1).tolist()
            assert np.allclose(g["x"], fr["position"][k], rtol=1e-8, atol=1e-12)
            assert np.allclose(g["v"], fr["velocity"][k], rtol=1e-8, atol=1e-9)
            assert g["lo"][0] < -run.radius and g["hi"][0] > run.radius


def test_diff_ignores_provenance_and_names_what_differs(tmp_path, contact_run):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    for d, extra in ((a, []), (b, []), (c, ["--set", "seed=4"])):
        r = run_cli("run", TINY, "-o", d, "--threads", "1", "--quiet", *TINY_SCHEDULE, *extra)
        assert r.returncode == 0, r.stderr
    assert (a / "run.json").read_bytes() != (b / "run.json").read_bytes()      # provenance differs
    r = run_cli("diff", a, b)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.strip().splitlines()[-1] == f"{a} and {b} hold the same physics"
    assert "0 differing" in r.stdout and "DIFFERS" not in r.stdout
    r = run_cli("diff", a, c)
    assert r.returncode == 1 and "DIFFERS  config seed: 3 vs 4" in r.stdout
    assert "DIFFERS  trajectory /particles/bodies/position/value" in r.stdout
    assert r.stdout.strip().endswith("hold different physics")
    r = run_cli("diff", a, tmp_path / "nothing")
    assert r.returncode == 2 and "not a run directory" in r.stderr


def test_diff_arrays_same_close_differs():
    from drumsim.rundiff import _compare_arrays

    a = np.array([1.0, 2.0, np.nan])
    assert _compare_arrays(a, a.copy(), 1e-9, 0.0)[0] == "same"
    verdict, detail = _compare_arrays(a, a * (1 + 1e-12), 1e-9, 0.0)
    assert verdict == "close" and "max |Δ|" in detail
    assert _compare_arrays(a, a + 1e-3, 1e-9, 0.0)[0] == "DIFFERS"
    assert _compare_arrays(a, a[:2], 1e-9, 0.0) == ("DIFFERS", "shape (3,) vs (2,)")
    assert _compare_arrays(np.array([1, 2]), np.array([1, 3]), 1.0, 1.0)[0] == "DIFFERS"   # integers exactly


def test_threads_zero_means_all_cores(tmp_path):
    r = run_cli("run", TINY, "-o", tmp_path / "run", "--threads", "0", "--quiet", *TINY_SCHEDULE,
                env={"NUMBA_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stderr
    rec = json.loads((tmp_path / "run" / "run.json").read_text())
    assert rec["segments"][0]["threads"] == 1
    r = run_cli("run", TINY, "-o", tmp_path / "x", "--threads", "-1")
    assert r.returncode == 2 and "--threads" in r.stderr


# ------------------------------------------------------------------------------ notebook friction
def test_hdf5_locking_clash_is_one_clear_line_and_units_are_str(contact_run):
    import h5py

    from drumsim.analysis import open_run
    from drumsim.errors import InputError

    traj = contact_run / "trajectory.h5"
    with h5py.File(traj, "r"):                          # a plain h5py handle, locking on
        with pytest.raises(InputError) as exc:
            open_run(contact_run)
    msg = str(exc.value)
    assert "locking" in msg and "locking=False" in msg and "truncated" not in msg and "\n" not in msg
    with open_run(contact_run) as run:
        with h5py.File(traj, "r", locking=False) as f:  # as docs/API.md says: both open
            assert f["particles/bodies/mass"].shape == run.bodies.mass.shape
        u = run.units
        assert u["position"] == "cm" and u["omega"] == "s-1" and u["kinetic_energy"] == "g cm+2 s-2"
        assert u["particles/bodies/velocity/value"] == "cm s-1" and u["mass"] == "g"
        assert all(type(v) is str for v in u.values())
        assert run.h5["observables/omega/value"].shape[0] == run.sample_time.size


# ------------------------------------------------------------------------------ packaging
@pytest.mark.packaging
def test_wheel_carries_the_commit_and_builds_without_licence_warnings(tmp_path):
    """A wheel built from a git checkout stamps the commit into the package; an install of it,
    outside any checkout, records it in the provenance. The build prints no deprecation warning
    (project.license is an SPDX expression, no licence classifier)."""
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    clone = tmp_path / "clone"
    r = subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"not a git checkout: {r.stderr.strip()[:200]}")
    head = subprocess.run(["git", "-C", str(clone), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    code = "import sys; from setuptools import build_meta; print(build_meta.build_wheel(sys.argv[1]))"
    r = subprocess.run([sys.executable, "-W", "default", "-c", code, str(tmp_path / "dist")], cwd=clone,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    noise = [ln for ln in (r.stdout + r.stderr).splitlines()
             if re.search(r"deprecat|BuildBackendWarning|SetuptoolsWarning", ln, re.I)]
    assert not noise, noise[:5]
    wheel = tmp_path / "dist" / r.stdout.strip().splitlines()[-1]
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as z:
        info = json.loads(z.read("drumsim/_build_info.json"))
        meta = z.read(next(n for n in z.namelist() if n.endswith(".dist-info/METADATA"))).decode()
        z.extractall(site)
    assert info["commit"] == head and info["dirty"] is False
    assert "License-Expression: BSD-3-Clause" in meta and "Classifier: License ::" not in meta
    # an sdist made from the checkout carries the stamp, and a wheel built from it alone keeps it
    code_sd = "import sys; from setuptools import build_meta; print(build_meta.build_sdist(sys.argv[1]))"
    r = subprocess.run([sys.executable, "-c", code_sd, str(tmp_path / "sd")], cwd=clone, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    import tarfile

    with tarfile.open(tmp_path / "sd" / r.stdout.strip().splitlines()[-1]) as tf:
        top = tf.getnames()[0].split("/")[0]
        assert json.load(tf.extractfile(f"{top}/drumsim/_build_info.json"))["commit"] == head
    code = "import json; from drumsim.provenance import git_state; print(json.dumps(git_state()))"
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONPATH": str(site)})
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["commit"] == head and got["dirty"] is False and got["source"] == "build"
