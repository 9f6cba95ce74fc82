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

    def _advance_kernel(self, nsteps: int) -> int:
        fn = ED.advance_disks_parallel if self.parallel else ED.advance_disks_serial
        b = self.nb
        return fn(nsteps, self.gear, self.inv_mass, self.inv_inertia, self.mass, self.rb, self.size,
                  self.grain, self.driven, self.drive_ref, self.link_ij, self.link_par, self.link_start,
                  self.link_entries, b.pairs, b.body_start, b.body_entries, b.nl_ref, b.nl_int,
                  self.cell_start, b.cell_next, b.cell_tmp, b.pair_out, self.link_out, self.force_buf,
                  self.cg_start, self.cg_state, self.prm, self.clock, self.coef)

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
