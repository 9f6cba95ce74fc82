"""The squares model's ``Stepper``: the drivers of models/squares/engine.py (triangle contacts and beams on SIMD blocks).

Besides the shared state (models/base.py) the squares' kernels need world vertices and frames
(``wv``, ``box``, ``trig``; the API evaluator has its own ``wv``/``box``), the links' parameters as
static structure-of-arrays blocks (``link_blk``) and the link blocks' scratch (``lX``, ``lR``, one
slot per possible thread). engine.py documents every array. CGS units.
"""

from __future__ import annotations

import numpy as np

from ..base import Stepper
from . import engine as E
from .beams import LINK_OUT_ROWS, LINK_X_ROWS, link_param_blocks
from .contact import OUT_ROWS, SOA_CHUNK, SOA_STRIDE, X_ROWS


class SquaresStepper(Stepper):
    """Advances and evaluates the squares model with ``engine.advance_serial`` /
    ``advance_parallel`` and ``engine.evaluate_forces``."""

    min_slots = E.LANES   # one scratch slot per force lane of the parallel step

    def __init__(self, cfg, sc, threads: int = 1, parallel: bool = False):
        super().__init__(cfg, sc, threads, parallel)
        n = self.n
        for b in (self.nb, self.nb_api):
            # structure-of-arrays pair blocks, one slot per possible thread (engine.pairs_*)
            b.cand = np.zeros((self.slots, SOA_CHUNK), dtype=np.int64)
            b.pX = np.zeros((self.slots, X_ROWS * SOA_STRIDE))
            b.pR = np.zeros((self.slots, OUT_ROWS * SOA_STRIDE))
        self.link_blk = link_param_blocks(self.link_par)
        self.lX = np.zeros((self.slots, LINK_X_ROWS * SOA_STRIDE))
        self.lR = np.zeros((self.slots, LINK_OUT_ROWS * SOA_STRIDE))
        self.wv = np.zeros((n, 3, 2))
        self.box = np.zeros((n, 6))
        self.trig = np.zeros((2, n))
        self.api_wv = np.zeros((n, 3, 2))
        self.api_box = np.zeros((n, 6))
        # the parallel step's force lanes (engine.LANES buffers)
        self.lane_force = np.zeros((E.LANES, n, 3))

    def _advance_kernel(self, nsteps: int) -> int:
        b = self.nb
        if self.parallel:
            return E.advance_parallel(nsteps, self.gear, self.inv_mass, self.inv_inertia, self.mass, self.verts,
                                      self.rb, self.size, self.grain, self.species, self.driven, self.drive_ref,
                                      self.link_ij, self.link_blk, self.link_start, self.link_entries, b.pairs,
                                      b.body_start, b.body_entries, b.nl_ref, b.nl_int, self.cell_start,
                                      b.cell_next, b.cell_tmp, self.wv, self.box, self.trig, b.cand, b.pX, b.pR,
                                      self.lX, self.lR, self.lane_force, self.force_buf, self.prm, self.clock,
                                      self.coef)
        return E.advance_serial(nsteps, self.gear, self.inv_mass, self.inv_inertia, self.mass, self.verts,
                                self.rb, self.size, self.grain, self.species, self.driven, self.drive_ref,
                                self.link_ij, self.link_blk, self.link_start, self.link_entries, b.pairs,
                                b.body_start, b.body_entries, b.nl_ref, b.nl_int, self.cell_start, b.cell_next,
                                b.cell_tmp, self.wv, self.box, self.trig, b.cand, b.pX, b.pR, self.lX, self.lR,
                                b.pair_out, self.link_out, self.force_buf, self.prm, self.clock, self.coef)

    def _evaluate_kernel(self, force_build: bool) -> int:
        b = self.nb_api
        return E.evaluate_forces(self.gear, self.mass, self.verts, self.rb, self.size, self.grain,
                                 self.species, self.link_ij, self.link_blk, self.link_start,
                                 self.link_entries, b.pairs, b.body_start, b.body_entries, b.nl_ref,
                                 b.nl_int, self.cell_start, b.cell_next, b.cell_tmp, self.api_wv,
                                 self.api_box, self.trig, b.cand, b.pX, b.pR, self.lX, self.lR,
                                 b.pair_out, self.api_link_out, self.api_force, self.prm, force_build)
