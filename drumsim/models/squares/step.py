"""The squares model's ``Stepper``: the drivers of models/squares/engine.py (triangle contacts and beams on SIMD blocks).

Besides the shared state (models/base.py) the squares' kernels need world vertices and frames
(``wv``, ``box``, ``trig``; the API evaluator has its own ``wv``/``box``), the links' parameters as
static structure-of-arrays blocks (``link_blk``) and the link blocks' scratch (``lX``, ``lR``, one
slot per possible thread). engine.py documents every array. Under the frictional contact law
(friction.py) the run's pair list carries each pair's tangential displacement ``hist [K, 2]`` (cm),
in the checkpoint as ``contact_history``; the API's list gets a copy mapped onto its own pairs.
CGS units.
"""

from __future__ import annotations

import numpy as np

from ...errors import InputError
from ..base import Stepper
from ..common import constants as K
from ..common.rebuild import carry_history, maybe_rebuild
from . import engine as E
from .beams import LINK_OUT_ROWS, LINK_X_ROWS, link_param_blocks
from .contact import OUT_ROWS, SOA_CHUNK, SOA_STRIDE, X_ROWS
from .friction import FOUT_ROWS, FX_ROWS
from .laws import LAWS

# the frictional law's history in a checkpoint: |ξ| beyond this many grain sizes is not a contact's
MAX_HISTORY_SIZES = 10.0


class SquaresStepper(Stepper):
    """Advances and evaluates the squares model with ``engine.advance_serial`` /
    ``advance_parallel`` and ``engine.evaluate_forces``."""

    min_slots = E.LANES   # one scratch slot per force lane of the parallel step

    def __init__(self, cfg, sc, threads: int = 1, parallel: bool = False):
        super().__init__(cfg, sc, threads, parallel)
        n = self.n
        self.law = LAWS[cfg["contact.law"]]
        self.prm[K.P_LAW] = self.law
        self.prm[K.P_CDAMP] = cfg["contact.damping"]
        self.prm[K.P_MU] = cfg["contact.friction"]
        self.prm[K.P_KT] = cfg["contact.tangential_stiffness"]
        self.prm[K.P_GT] = cfg["contact.tangential_damping"]
        self.prm[K.P_DOP] = E.dop_half_margin(self.verts)
        self.prm[K.P_NEAR] = E.NEAR_MARGIN * cfg["grains.size_min"]
        self.frictional = self.law != K.CONTACT_PAPER
        for b in (self.nb, self.nb_api):
            # structure-of-arrays pair blocks, one slot per possible thread (engine.pairs_*); the
            # frictional law's blocks hold the pairs' velocities and history too (friction.py)
            b.cand = np.zeros((self.slots, SOA_CHUNK), dtype=np.int64)
            b.pX = np.zeros((self.slots, (FX_ROWS if self.frictional else X_ROWS) * SOA_STRIDE))
            b.pR = np.zeros((self.slots, (FOUT_ROWS if self.frictional else OUT_ROWS) * SOA_STRIDE))
            # per listed pair: the tangential displacement ξ (cm); [1, 2] when the law has none
            b.hist = np.zeros((len(b.pairs) if self.frictional else 1, 2))
        kh = len(self.nb.pairs) if self.frictional else 1
        self.pairs_old = np.zeros((kh, 2), dtype=np.int64)
        self.hist_old = np.zeros((kh, 2))
        self.link_blk = link_param_blocks(self.link_par)
        self.lX = np.zeros((self.slots, LINK_X_ROWS * SOA_STRIDE))
        self.lR = np.zeros((self.slots, LINK_OUT_ROWS * SOA_STRIDE))
        self.wv = np.zeros((n, 3, 2))
        self.box = np.zeros((n, E.BOX_COLS))
        self.trig = np.zeros((2, n))
        self.api_wv = np.zeros((n, 3, 2))
        self.api_box = np.zeros((n, E.BOX_COLS))
        # the parallel step's force lanes (engine.LANES buffers)
        self.lane_force = np.zeros((E.LANES, n, 3))
        # the run's near list (engine.update_near): made at the start of every advance call, so it
        # is never stale after a restore, a set_state or a checkpoint
        cap = len(self.nb.pairs)
        self.near = np.zeros((cap, 3), dtype=np.int64)
        self.near_count = np.zeros(cap // SOA_CHUNK + 1, dtype=np.int64)
        self.near_ref = np.zeros((n, 3))
        self.near_int = np.zeros(2, dtype=np.int64)

    def _advance_kernel(self, nsteps: int) -> int:
        b = self.nb
        if self.parallel:
            return E.advance_parallel(nsteps, self.gear, self.inv_mass, self.inv_inertia, self.mass, self.verts,
                                      self.rb, self.size, self.grain, self.species, self.driven, self.drive_ref,
                                      self.link_ij, self.link_blk, self.link_start, self.link_entries, b.pairs,
                                      b.body_start, b.body_entries, b.nl_ref, b.nl_int, self.cell_start,
                                      b.cell_next, b.cell_tmp, self.wv, self.box, self.trig, b.cand, b.pX, b.pR,
                                      self.lX, self.lR, self.lane_force, self.force_buf, self.prm, self.clock,
                                      self.coef, b.hist, self.pairs_old, self.hist_old,
                                      self.near, self.near_count, self.near_ref, self.near_int, self.im3)
        return E.advance_serial(nsteps, self.gear, self.inv_mass, self.inv_inertia, self.mass, self.verts,
                                self.rb, self.size, self.grain, self.species, self.driven, self.drive_ref,
                                self.link_ij, self.link_blk, self.link_start, self.link_entries, b.pairs,
                                b.body_start, b.body_entries, b.nl_ref, b.nl_int, self.cell_start, b.cell_next,
                                b.cell_tmp, self.wv, self.box, self.trig, b.cand, b.pX, b.pR, self.lX, self.lR,
                                b.pair_out, self.link_out, self.force_buf, self.prm, self.clock, self.coef,
                                b.hist, self.pairs_old, self.hist_old, self.im3, self.near, self.near_count,
                                self.near_ref, self.near_int)

    def near_list(self):
        """The run's near list made anew at the octagons the last step's frames left in ``box``:
        copies (near [K, 3], near_count), for tools that time the force kernels on a frozen state
        (scripts/profile_step.py, scripts/amdahl.py)."""
        near, count = self.near.copy(), self.near_count.copy()
        E.boxes(self.wv, self.box, self.prm, self.trig)   # the serial step makes the box only for its near list
        E.update_near(self.gear, self.nb.pairs, int(self.nb.nl_int[0]), self.box, self.prm, near, count,
                      self.near_ref.copy(), self.near_int.copy(), True, 0.0, self.nb.hist.copy(), False)
        return near, count

    def _evaluate_kernel(self, force_build: bool) -> int:
        b = self.nb_api
        if self.frictional:
            # the API's list with the run's history on its pairs: rebuild it here (when due), map
            # the history, then evaluate without a second rebuild
            st = maybe_rebuild(self.gear, self.rb, self.grain, self.prm, b.pairs, b.body_start, b.body_entries,
                               b.nl_ref, b.nl_int, self.cell_start, b.cell_next, b.cell_tmp, force_build, True)
            if st != K.STATUS_OK:
                return st
            run = self.nb
            carry_history(run.pairs, run.nl_int[0], run.hist, b.pairs, b.nl_int[0], b.hist)
            force_build = False
        return E.evaluate_forces(self.gear, self.mass, self.verts, self.rb, self.size, self.grain,
                                 self.species, self.link_ij, self.link_blk, self.link_start,
                                 self.link_entries, b.pairs, b.body_start, b.body_entries, b.nl_ref,
                                 b.nl_int, self.cell_start, b.cell_next, b.cell_tmp, self.api_wv,
                                 self.api_box, self.trig, b.cand, b.pX, b.pR, self.lX, self.lR,
                                 b.pair_out, self.api_link_out, self.api_force, self.prm, force_build, b.hist)

    # ---------------------------------------------------------------- the frictional law's history
    def checkpoint_units(self) -> dict:
        units = super().checkpoint_units()
        if self.frictional:
            units["contact_history"] = "cm"
        return units

    def checkpoint_expect(self) -> dict:
        shapes = super().checkpoint_expect()
        if self.frictional:   # one row per listed pair: up to the list's capacity
            shapes["contact_history"] = (range(len(self.nb.pairs) + 1), 2)
        return shapes

    def checkpoint_arrays(self) -> dict:
        arrays = super().checkpoint_arrays()
        if self.frictional:
            arrays["contact_history"] = self.nb.hist[:int(self.nb.nl_int[0])]
        return arrays

    def validate_checkpoint_arrays(self, arrays: dict, where: str) -> None:
        super().validate_checkpoint_arrays(arrays, where)
        if not self.frictional:
            if "contact_history" in arrays:
                raise InputError(f"{where}: array 'contact_history' is a frictional run's; this run has "
                                 f"contact.law = \"paper\"")
            return
        if "contact_history" not in arrays:
            raise InputError(f"{where}: array 'contact_history' is missing (contact.law = \"frictional\" "
                             f"keeps each contact's tangential displacement)")
        h = arrays["contact_history"]
        count = int(arrays["nl_int"][0])
        if h.shape != (count, 2) or h.dtype != np.float64:
            raise InputError(f"{where}: array 'contact_history' has shape {h.shape} and dtype {h.dtype}; this "
                             f"checkpoint's pair list needs ({count}, 2) float64")
        bound = MAX_HISTORY_SIZES * float(self.size.max())
        if not np.all(np.isfinite(h)) or (h.size and float(np.abs(h).max()) > bound):
            raise InputError(f"{where}: array 'contact_history' holds NaN, infinity or a displacement beyond "
                             f"{bound:g} cm ({MAX_HISTORY_SIZES:g} grain sizes)")

    def restore(self, arrays: dict) -> None:
        super().restore(arrays)
        if self.frictional:
            h = arrays["contact_history"]
            self.nb.hist[:] = 0.0
            self.nb.hist[:len(h)] = h
