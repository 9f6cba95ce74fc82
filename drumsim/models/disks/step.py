"""The disk models' ``Stepper`` (disks and compound grains): the drivers of models/disks/engine.py.

Besides the shared state (models/base.py) the drivers need the compound grains' body ranges
``cg_start [Gc+1]`` (grain g owns bodies 5g..5g+4) and their scratch ``cg_state [Gc, 4]``; Gc = 0 for
the disks model, whose disks spin freely. models/disks/engine.py documents every array. CGS units.
"""

from __future__ import annotations

import numpy as np

from ..base import Stepper
from . import engine as ED
from .build import COMPOUND_BODIES


class DiskStepper(Stepper):
    """Advances and evaluates a disk model with ``engine.advance_disks_serial`` /
    ``advance_disks_parallel`` and ``engine.evaluate_forces_disks``. ``bodies_per_grain``:
    1 for disks (free spin), COMPOUND_BODIES for compound grains (spin locked to the grain)."""

    bodies_per_grain = 1

    def __init__(self, cfg, sc, threads: int = 1, parallel: bool = False):
        super().__init__(cfg, sc, threads, parallel)
        per = self.bodies_per_grain
        ncg = sc.n_grains if per > 1 else 0
        self.cg_start = (per * np.arange(ncg + 1)).astype(np.int64)
        self.cg_state = np.zeros((ncg, 4))
        # the parallel step's force lanes (engine.LANES buffers); its pair-list check of the
        # bodies of inverse mass 0 goes through ``driven`` (engine.advance_disks_parallel)
        self.lane_force = np.zeros((ED.LANES, self.n, 3)) if self.parallel else np.zeros((ED.LANES, 0, 3))
        # and its grain spins are computed before the drive: no compound grain's body is driven;
        # it adds each grain's springs per grain: cg_link_start [Gc+1], the first spring of each
        self.cg_link_start = _grain_links(self.link_ij, self.cg_start)
        if self.parallel and not (np.array_equal(np.sort(self.driven), np.flatnonzero(self.inv_mass == 0.0))
                                  and np.all(self.driven >= self.cg_start[-1])):
            raise ValueError("the disks' parallel step needs the driven bodies to be those of inverse mass 0, "
                             "after the compound grains' bodies")
        if self.parallel and self.cg_link_start is None:
            raise ValueError("the disks' parallel step needs the springs grouped by compound grain, each "
                             "joining two bodies of its grain")

    def _advance_kernel(self, nsteps: int) -> int:
        b = self.nb
        if self.parallel:
            return ED.advance_disks_parallel(nsteps, self.gear, self.inv_mass, self.inv_inertia, self.mass, self.rb,
                                             self.size, self.grain, self.driven, self.drive_ref, self.link_ij,
                                             self.link_par, b.pairs, b.body_start, b.body_entries, b.nl_ref,
                                             b.nl_int, self.cell_start, b.cell_next, b.cell_tmp, self.lane_force,
                                             self.force_buf, self.cg_start, self.cg_state, self.cg_link_start,
                                             self.prm, self.clock, self.coef, self.im3)
        return ED.advance_disks_serial(nsteps, self.gear, self.inv_mass, self.inv_inertia, self.mass, self.rb,
                                       self.size, self.grain, self.driven, self.drive_ref, self.link_ij,
                                       self.link_par, self.link_start, self.link_entries, b.pairs, b.body_start,
                                       b.body_entries, b.nl_ref, b.nl_int, self.cell_start, b.cell_next,
                                       b.cell_tmp, b.pair_out, self.link_out, self.force_buf, self.cg_start,
                                       self.cg_state, self.prm, self.clock, self.coef, self.im3)

    def _evaluate_kernel(self, force_build: bool) -> int:
        # evaluate_forces_disks always rebuilds its pair list (force_build is implied)
        b = self.nb_api
        return ED.evaluate_forces_disks(self.gear, self.mass, self.rb, self.size, self.grain, self.inv_mass,
                                        self.link_ij, self.link_par, self.link_start, self.link_entries,
                                        b.pairs, b.body_start, b.body_entries, b.nl_ref, b.nl_int,
                                        self.cell_start, b.cell_next, b.cell_tmp, b.pair_out,
                                        self.api_link_out, self.api_force, self.cg_start, self.cg_state,
                                        self.prm)


class CompoundStepper(DiskStepper):
    """The compound grains' stepper: five disks per grain, spin locked to the grain."""

    bodies_per_grain = COMPOUND_BODIES


def _grain_links(link_ij, cg_start):
    """cg_link_start [Gc+1]: springs cg_link_start[g] … cg_link_start[g+1] − 1 are grain g's, when
    the springs come grouped by grain in grain order with both ends in their grain; else None."""
    ncg = len(cg_start) - 1
    if len(link_ij) == 0:
        return np.zeros(ncg + 1, dtype=np.int64)
    owner = np.searchsorted(cg_start, link_ij, side="right") - 1      # [L, 2]
    if ncg == 0 or np.any(link_ij >= cg_start[-1]) or np.any(owner[:, 0] != owner[:, 1]) \
            or np.any(np.diff(owner[:, 0]) < 0):
        return None
    return np.searchsorted(owner[:, 0], np.arange(ncg + 1), side="left").astype(np.int64)
