"""The disk models' parallel step (models/disks/engine.py, ``advance_disks_parallel``): force lanes
and one per-body region, as the squares' (issue 22 item 4). Held to the serial step
(``advance_disks_serial``, the default) to round-off, to itself bit for bit on one and on two
threads, and to itself across a checkpoint.

The serial path is the reference: a kernel change that moves the parallel step off it (a lane
dropped from the sum, a grain's couple or spin computed at the wrong state, a pair-list check that
misses a body) fails here by far more than the 1e-12 of the lanes' partial sums.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest

from drumsim.models.common import constants as K
from drumsim.models.disks import engine as ED
from drumsim.simulation import Simulation

from conftest import CONFIGS

# a 2 cm drum turning at Ω = 1.3 1/s, dense grains falling in from their shelves: contacts of
# grains with grains and with the ring from the first steps
SMALL = {"drum.diameter": 2.0, "drum.wall_elements": 40, "grains.fill": 0.35,
         "schedule.omega_min": 1.3, "schedule.omega_max": 1.3, "schedule.branches": "up",
         "schedule.settle_time": 0.0, "schedule.relax_time": 0.0,
         "schedule.stage_time": 1.0, "grains.density": 25.0, "time.dt": 2e-5}
SHAPES = ("disks", "compound")
TWO_THREADS = pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs NUMBA_NUM_THREADS >= 2")


def _sim(shape, threads, parallel):
    return Simulation.from_config(CONFIGS / "compare" / f"{shape}.toml", overrides=SMALL, threads=threads,
                                  parallel=parallel)


@pytest.fixture(scope="module", params=SHAPES)
def packed(request):
    """(shape, checkpoint arrays, step) of a bed 3,000 steps (0.06 s) after placement, landed on the
    ring and on each other, taken on the serial path."""
    sim = _sim(request.param, 1, False)
    sim.run(3000)
    arrays = {k: np.array(v, copy=True) for k, v in sim.checkpoint_arrays().items()}
    return request.param, arrays, sim.step


def _from(packed, threads, parallel):
    shape, arrays, step = packed
    sim = _sim(shape, threads, parallel)
    sim.restore({k: v.copy() for k, v in arrays.items()}, step)
    return sim


def _scale(a):
    return np.abs(a).reshape(-1, a.shape[-1]).max(axis=0)


def _assert_close(ref, got, what, rel=1e-12, floor=None):
    """Per column (x, y, φ) within rel of the column's largest magnitude (or of ``floor`` [3] where
    that is larger)."""
    scale = _scale(ref) + 1e-300
    if floor is not None:
        scale = np.maximum(scale, floor)
    err = np.abs(got - ref).reshape(-1, ref.shape[-1]).max(axis=0)
    assert np.all(err <= rel * scale), (what, err / scale)


def _contacts(sim):
    ev = sim.stepper.evaluate(force_build=True)
    return int(np.count_nonzero(ev.pair_out[:ev.n_pairs, 4] > 0))


@pytest.mark.parametrize("threads", [1, 2])
def test_parallel_step_equals_serial_step(packed, threads):
    """A few steps of each path from the same packed state: the Gear stack, the forces and the
    compound grains' spins within 1e-12 of their scale, the same pair-list rebuilds. The restored
    state's list is rebuilt at the first step (its build positions are those of an older step,
    and the bodies moved since), and a body moved past the half-skin in the middle of the call forces
    another, so both the list check in the per-body region and the driven bodies' check count."""
    if threads > numba.config.NUMBA_NUM_THREADS:
        pytest.skip("needs NUMBA_NUM_THREADS >= 2")
    serial, par = _from(packed, 1, False), _from(packed, threads, True)
    assert par.parallel and not serial.parallel
    assert _contacts(serial) >= 20
    for sim in (serial, par):
        sim.run(3)
    # the ring's first disk and the first grain body: each past the half-skin of its list
    skin = serial.stepper.prm[K.P_SKIN]
    for body in (int(serial.stepper.driven[0]), 0):
        builds = [int(s.stepper.nb.nl_int[2]) for s in (serial, par)]
        for sim in (serial, par):
            sim.stepper.nb.nl_ref[body, 0] -= 0.6 * skin
            sim.run(2)
        assert [int(s.stepper.nb.nl_int[2]) for s in (serial, par)] == [b + 1 for b in builds], body
    s, p = serial.stepper, par.stepper
    assert np.array_equal(s.nb.nl_int, p.nb.nl_int) and np.array_equal(s.nb.nl_ref, p.nb.nl_ref)
    assert np.array_equal(s.nb.pairs[:s.nb.nl_int[0]], p.nb.pairs[:p.nb.nl_int[0]])
    assert np.array_equal(s.clock, p.clock)
    # r3…r5 are sums of corrections c_k·Δ with Δ = δt²/2·a − r2 (integrate.py): a round-off of the
    # forces moves them by the round-off of r2's scale, so that is their scale too
    for k in range(6):
        _assert_close(s.gear[k], p.gear[k], f"gear[{k}]", floor=_scale(s.gear[2]) if k > 2 else None)
    _assert_close(s.force_buf, p.force_buf, "force")
    if len(s.cg_state):
        _assert_close(s.cg_state, p.cg_state, "cg_state")
    # every lane's range of the list holds touching pairs, and the lanes are left zeroed
    npairs = int(p.nb.nl_int[0])
    ij = p.nb.pairs[:npairs]
    d = np.hypot(*(p.gear[0, ij[:, 0], :2] - p.gear[0, ij[:, 1], :2]).T)
    touching = d < p.rb[ij[:, 0]] + p.rb[ij[:, 1]]
    for lane in range(ED.LANES):
        assert touching[lane * npairs // ED.LANES:(lane + 1) * npairs // ED.LANES].sum() >= 2, lane
    assert not np.any(p.lane_force)


@TWO_THREADS
def test_parallel_step_is_the_same_on_one_and_two_threads(packed):
    """The parallel step on one thread and on two from the packed state: bit for bit (the lanes'
    sums depend on engine.LANES, not on the thread count)."""
    a, b = _from(packed, 1, True), _from(packed, 2, True)
    assert a.parallel and b.parallel and a.threads == 1 and b.threads == 2
    assert _contacts(b) >= 20
    for sim in (a, b):
        sim.run(200)
    for name in ("gear", "force_buf", "cg_state", "clock"):
        assert np.array_equal(getattr(a.stepper, name), getattr(b.stepper, name)), name
    assert np.array_equal(a.stepper.nb.nl_int, b.stepper.nb.nl_int)


def test_parallel_restart_is_bitwise(tmp_path, packed):
    """On the parallel path from the packed state: 2n steps against n steps, a checkpoint, and n
    more steps after restoring it (resumed on one thread when the first ran on two), bit for bit,
    and the observables too."""
    from drumsim.io.checkpoint import read_checkpoint, write_checkpoint

    n = 150
    threads = min(2, numba.config.NUMBA_NUM_THREADS)
    a = _from(packed, threads, True)
    a.run(2 * n)
    b = _from(packed, threads, True)
    b.run(n)
    write_checkpoint(tmp_path / "ck.h5", b.checkpoint_arrays(), {"step": b.step})
    arrays, attrs = read_checkpoint(tmp_path / "ck.h5")
    c = _from(packed, 1, True)
    c.restore(arrays, int(attrs["step"]))
    c.run(n)
    assert a.parallel and c.parallel and a.step == c.step == packed[2] + 2 * n
    for k, v in a.checkpoint_arrays().items():
        assert np.array_equal(v, c.checkpoint_arrays()[k]), k
    va, _ = a.measure()
    vc, _ = c.measure()
    assert va["n_contacts"] > 0
    for k in va:
        assert np.array_equal(va[k], vc[k]), k


def test_parallel_step_refuses_a_driven_body_it_would_not_check():
    """The per-body region checks the pair list for bodies of inverse mass ≠ 0 and the driver the
    driven ones: a stepper whose bodies of inverse mass 0 are not the driven ones is refused."""
    import dataclasses

    from drumsim.models.disks.step import DiskStepper

    sim = _sim("disks", 1, False)
    cfg, sc = sim.cfg, sim.scenario
    DiskStepper(cfg, sc, threads=1, parallel=True)        # the shipped scenario is accepted
    bad = dataclasses.replace(sc, driven=sc.driven[1:], drive_ref=sc.drive_ref[1:])
    with pytest.raises(ValueError, match="driven"):
        DiskStepper(cfg, bad, threads=1, parallel=True)
