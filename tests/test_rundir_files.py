"""The run directory as standard tools read it (docs/RUNDIR.md): H5MD units and connectivity read by
pyh5md and by hand, per-contact output (forces against the force kernel, per frame, across a resume),
the units of the analysis tables, the atomic-write helper and the observables table."""

import os
import signal
import subprocess
import time

import h5py
import numpy as np
import pytest

from conftest import DRUMSIM, TINY, TINY_SCHEDULE, run_cli, set_args
from drumsim.io.atomic import atomic_h5_file, atomic_write_bytes, atomic_write_text
from drumsim.io.contacts import frame_contacts
from drumsim.models.squares.contact_output import contacts_of_state
from drumsim.io.reader import open_run
from drumsim.io.tables import split_constant_columns
from drumsim.observables import OBSERVABLES, OUT_SIZE, values_from_out
from drumsim.simulation import Simulation

CONTACTS_ON = ["--set", "output.contacts=true"]
# a few thousand steps: the grains land on the wall and on each other
SHORT = {**TINY_SCHEDULE, "schedule.stage_time": 0.04}
# the H5MD units grammar: an optional number first, then symbols each with an optional *signed*
# integer power ("cm+2", "s-1"), and only symbols of the SI table's kind drumsim uses
UNIT_GRAMMAR = r"^(\d+(\.\d+)? )?(cm|g|s|rad)([+-][1-9]\d*)?( (cm|g|s|rad)([+-][1-9]\d*)?)*$"


def _settled_sims(Y):
    """Two simulations of the tiny drum in the same state with contact.Y = Y and Y/2, after 2500
    steps: the contact forces are linear in Y and nothing else depends on it."""
    a = Simulation.from_config(TINY, overrides={"contact.Y": Y})
    a.run(steps=2500)
    st = a.state
    b = Simulation.from_config(TINY, overrides={"contact.Y": Y / 2})
    # white-box: the same step and ring phase, so the driven wall bodies sit and move alike
    b.step, b.clock[:] = a.step, a.clock
    for sim in (a, b):
        sim.set_state(position=st.position, angle=st.angle, velocity=st.velocity,
                      angular_velocity=st.angular_velocity)
    return a, b


def test_contacts_sum_to_the_force_kernel():
    Y = 2e7
    a, b = _settled_sims(Y)
    c = frame_contacts(a)
    bodies, force, point = c["bodies"], c["force"], c["point"]
    grain = a.bodies.grain
    assert len(bodies) > 20 and np.any(grain[bodies].min(axis=1) < 0)  # grain–grain and grain–wall
    assert np.all(bodies[:, 0] < bodies[:, 1]) and np.all(grain[bodies[:, 0]] != grain[bodies[:, 1]])
    # the kernel's contact part: F(Y) − F(Y/2) = F_contact(Y) / 2, forces and torques
    fa, ta = a.forces()
    fb, tb = b.forces()
    want_f, want_t = 2.0 * (fa - fb), 2.0 * (ta - tb)
    pos = a.state.position
    got_f = np.zeros_like(want_f)
    got_t = np.zeros_like(want_t)
    np.add.at(got_f, bodies[:, 1], force)
    np.add.at(got_f, bodies[:, 0], -force)
    arm_b = point - pos[bodies[:, 1]]
    arm_a = point - pos[bodies[:, 0]]
    np.add.at(got_t, bodies[:, 1], arm_b[:, 0] * force[:, 1] - arm_b[:, 1] * force[:, 0])
    np.add.at(got_t, bodies[:, 0], -(arm_a[:, 0] * force[:, 1] - arm_a[:, 1] * force[:, 0]))
    scale = np.abs(fa).max()
    assert np.abs(want_f).max() > 1e-3 * scale  # the contacts are a real part of the forces
    np.testing.assert_allclose(got_f, want_f, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(got_t, want_t, rtol=0, atol=1e-9 * scale * a.bodies.size.max())
    # the contact point lies inside both triangles' bounding circles
    for k in (0, 1):
        d = np.hypot(*(point - pos[bodies[:, k]]).T)
        assert np.all(d <= a.bodies.radius[bodies[:, k]] * (1 + 1e-12))


def test_contacts_of_two_hand_made_triangles():
    # a: apex up at (0, 0); b: apex down at (0, -0.1), above a. The overlap is the rhombus (0, 0),
    # (±0.05, -0.05), (0, -0.1): area 0.005 cm², centroid (0, -0.05); its chord is horizontal, so
    # the force on b is Y·Q straight up (out of a), and the negative on a.
    world = np.array([[[-1.0, -1.0], [1.0, -1.0], [0.0, 0.0]],      # counter-clockwise
                      [[0.0, -0.1], [1.0, 0.9], [-1.0, 0.9]]])
    pos = world.mean(axis=1)
    c = contacts_of_state(pos, np.zeros(2), world - pos[:, None, :], np.array([1.5, 1.5]),
                          np.array([0, 1]), np.array([0.2, 0.2]), Y=1e6)
    assert c["bodies"].tolist() == [[0, 1]]
    np.testing.assert_allclose(c["force"][0], [0.0, 1e6 * 0.005], atol=1e-6)
    np.testing.assert_allclose(c["point"][0], [0.0, -0.05], atol=1e-12)
    # same grain, or both wall bodies: no contact, as in the kernel
    for grain in ([0, 0], [-1, -1]):
        c = contacts_of_state(pos, np.zeros(2), world - pos[:, None, :], np.array([1.5, 1.5]),
                              np.array(grain), np.array([0.2, 0.2]), Y=1e6)
        assert c["bodies"].shape == (0, 2)


def _datasets(path):
    out = {}

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset) and not name.startswith("h5md"):
            out[name] = obj[...]

    with h5py.File(path, "r") as f:
        f.visititems(visit)
    return out


@pytest.fixture(scope="module")
def contacts_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("contacts") / "run"
    r = run_cli("run", TINY, "-o", run, *set_args(SHORT), *CONTACTS_ON, "--quiet", "--threads", 1)
    assert r.returncode == 0, r.stderr
    return run


def test_trajectory_units_connectivity_and_pyh5md(contacts_run):
    pyh5md = pytest.importorskip("pyh5md")
    path = contacts_run / "trajectory.h5"
    with h5py.File(path, "r") as f:
        units = f["h5md/modules/units"]
        # `system` and every `unit`: scalar fixed-length ASCII strings (h5py reads them as bytes)
        assert list(units.attrs["version"]) == [1, 0] and units.attrs["system"] == b"SI"
        found = {}

        def visit(name, obj):
            if "unit" in obj.attrs:
                raw = obj.attrs["unit"]
                assert isinstance(raw, bytes) and not obj.attrs.get_id("unit").get_type().is_variable_str(), name
                found[name] = raw.decode("ascii")

        f.visititems(visit)
        assert found["particles/bodies/velocity/value"] == "cm s-1"
        assert found["observables/omega/value"] == "s-1"
        assert found["contacts/force"] == "g cm s-2" and found["particles/bodies/inertia"] == "g cm+2"
        assert all(__import__("re").match(UNIT_GRAMMAR, u) for u in found.values()), found
        assert "unit" not in f["observables/n_contacts/value"].attrs  # dimensionless: none
        # connectivity rebuilds the grains and the beams without drumsim
        grain = f["particles/bodies/grain"][...]
        table = f["connectivity/grains"][...]
        assert f[f["connectivity/grains"].attrs["particles_group"]].name == "/particles/bodies"
        assert table.shape == (grain.max() + 1, 4)  # squares: 4 triangles each
        for g, row in enumerate(table):
            assert sorted(row[row >= 0]) == list(np.flatnonzero(grain == g))
        beams = f["connectivity/beams"][...]
        assert beams.shape[1] == 2 and len(beams) > 0
        within = grain[beams[:, 0]] == grain[beams[:, 1]]
        assert within.all()  # every beam joins bodies of one grain (or one wall element)
        # a square's 4 triangles are linked in a ring: 4 links, each triangle in two
        in_grains = beams[grain[beams[:, 0]] >= 0]
        assert len(in_grains) == 4 * len(table)
        assert np.all(np.bincount(in_grains.ravel(), minlength=table.size) == 2)
    with pyh5md.File(str(path), "r") as f:
        bodies = f.particles_group("bodies")
        position = pyh5md.element(bodies, "position")
        assert position.value.shape[1:] == (len(grain), 2) and position.value.shape[0] > 5
        assert pyh5md.element(bodies, "mass").value.shape == (len(grain),)
        omega = pyh5md.element(f["observables"], "omega")
        assert omega.value.shape == omega.time.shape


def test_contacts_per_frame_match_the_frames(contacts_run):
    sim = Simulation.from_config(contacts_run / "config.toml")
    b = sim.bodies
    with open_run(contacts_run) as run:
        assert run.has_contacts
        with h5py.File(contacts_run / "trajectory.h5", "r", locking=False) as f:
            offset = f["contacts/offset"][...]
            n_obs = f["observables/n_contacts/value"][...]
            sample_step = f["observables/n_contacts/step"][...]
            assert np.array_equal(f["contacts/step"][...], run.frame_step)
        assert offset[0] == 0 and len(offset) == run.n_frames + 1 and np.all(np.diff(offset) >= 0)
        assert offset[-1] > 0
        for k in range(run.n_frames):
            got = run.read_contacts(k)
            fr = run.read_frames(k, k + 1)
            want = contacts_of_state(fr["position"][0], fr["angle"][0], b.vertices, b.radius, b.grain,
                                     b.size, sim.cfg["contact.Y"])
            for name in ("bodies", "force", "point"):
                np.testing.assert_array_equal(got[name], want[name])
            # the n_contacts observable of the same step counts the same pairs
            j = np.flatnonzero(sample_step == run.frame_step[k])
            if j.size:
                assert n_obs[j[0]] == len(got["bodies"])


def _checkpoint_step(run):
    try:
        with h5py.File(run / "checkpoint.h5", "r") as f:
            return int(f.attrs["step"])
    except (OSError, KeyError):
        return -1


def test_resume_with_contacts_is_bitwise(tmp_path, contacts_run):
    run = tmp_path / "stopped"
    env = dict(os.environ, NUMBA_NUM_THREADS="2")
    p = subprocess.Popen([DRUMSIM, "run", str(TINY), "-o", str(run), *set_args(SHORT), *CONTACTS_ON,
                          "--quiet", "--threads", "1"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    t0 = time.time()
    while _checkpoint_step(run) < 2000:
        assert p.poll() is None, f"run ended before it could be interrupted: {p.communicate()}"
        assert time.time() - t0 < 120
        time.sleep(0.01)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 75, err
    r = run_cli("run", "-o", run, "--resume", "--quiet", "--threads", 1)
    assert r.returncode == 0, r.stderr
    a, b = _datasets(contacts_run / "trajectory.h5"), _datasets(run / "trajectory.h5")
    assert set(a) == set(b) and "contacts/force" in a
    for name in a:
        if a[name].dtype.kind == "O":  # strings: compare the values, not the pointers
            assert a[name].tolist() == b[name].tolist(), name
        else:
            assert a[name].dtype == b[name].dtype and a[name].tobytes() == b[name].tobytes(), name


@pytest.mark.parametrize("setting, words", [
    ('grains.shape="disks"', ["output.contacts", "squares", "disks"]),
    ("output.contacts=1", ["output.contacts", "true or false"]),
])
def test_contacts_bad_config_is_exit_2(tmp_path, setting, words):
    extra = CONTACTS_ON if "shape" in setting else []
    r = run_cli("run", TINY, "-o", tmp_path / "run", "--set", setting, *extra, "--quiet")
    assert r.returncode == 2, r.stderr
    line = r.stderr.strip()
    assert len(line.splitlines()) == 1 and "Traceback" not in line
    assert all(w in line for w in words), line
    assert not (tmp_path / "run" / "trajectory.h5").exists()


def test_observables_table_matches_the_kernel():
    sim = Simulation.from_config(TINY)
    sim.run(steps=2500)
    vals, _ = sim.measure()
    assert list(vals) == [f.name for f in OBSERVABLES]
    # rebuild the dict from measure()'s out with the table's slots: same values
    from drumsim.observables import measure

    out = np.zeros(OUT_SIZE)
    ev = sim.stepper.evaluate(force_build=False)  # the buffers Simulation.measure() reads
    measure(sim.gear, sim.mass, sim.scenario.inertia, sim.grain, sim.species, sim.scenario.n_grains,
            ev.force, ev.pair_out, ev.n_pairs, ev.link_out, sim.dt, out)
    again = values_from_out(out, vals["omega"], vals["drum_angle"], vals["stage"], vals["branch"])
    for f in OBSERVABLES:
        np.testing.assert_array_equal(np.asarray(again[f.name]), np.asarray(vals[f.name]), err_msg=f.name)
        assert np.asarray(again[f.name]).dtype.kind == np.dtype(f.dtype).kind, f.name
    assert vals["n_contacts"] > 0


def test_atomic_writes_leave_old_or_new(tmp_path):
    path = tmp_path / "sub" / "a.txt"
    atomic_write_text(path, "one\n")
    assert path.read_text() == "one\n"
    atomic_write_bytes(path, b"two\n")
    assert path.read_bytes() == b"two\n"

    class Boom(Exception):
        pass

    with pytest.raises(Boom):
        with atomic_h5_file(tmp_path / "x.h5") as f:
            f["a"] = np.arange(3)
            raise Boom
    assert not (tmp_path / "x.h5").exists()
    with atomic_h5_file(tmp_path / "x.h5") as f:
        f["a"] = np.arange(3)
    with pytest.raises(Boom):
        with atomic_h5_file(tmp_path / "x.h5") as f:
            f["a"] = np.arange(5)
            raise Boom
    with h5py.File(tmp_path / "x.h5", "r") as f:
        assert f["a"].shape == (3,)
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a.txt", "sub", "x.h5"]


def test_split_constant_columns():
    header, rows, constants = split_constant_columns(
        ["id", "fill", "seed", "theta"], [["a", 0.3, 1, 20.0], ["b", 0.3, 1, 21.0], ["c", 0.3, 2, 22.0]],
        keep=("id",))
    assert header == ["id", "seed", "theta"] and constants == {"fill": 0.3}
    assert rows == [["a", 1, 20.0], ["b", 1, 21.0], ["c", 2, 22.0]]
    assert split_constant_columns(["x"], [[1]]) == (["x"], [[1]], {})
