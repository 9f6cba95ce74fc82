"""The step's shared parameters and codes, with no Numba: the indices into ``prm``, the body species,
the link kinds and the drivers' status. Kernels read them as compile-time globals; Python code (the
steppers, the observables, the writers) reads the same names. CGS units.
"""

import numpy as np

# indices into prm [NPRM], the step's scalar parameters
P_DT = 0          # time step δt (s)
P_Y = 1           # triangle contact stiffness Y (g/(cm·s²))
P_GX = 2          # gravity x (cm/s²)
P_GY = 3          # gravity y (cm/s²)
P_SKIN = 4        # pair-list skin (cm)
P_LO = 5          # lower corner of the neighbour grid (cm)
P_CELL = 6        # neighbour cell side (cm)
P_OMEGA = 7       # ring speed Ω (1/s, clockwise)
P_C0 = 8          # Gear corrector c0
P_DISK_Y = 9      # disks: Hertz stiffness Y (g/(cm·s²))
P_DISK_GN = 10    # disks: normal damping γ_n (1/s)
P_DISK_GS = 11    # disks: shear damping γ_s (1/s)
P_DISK_MU = 12    # disks: Coulomb μ
P_DRAG = 13       # settling drag, × m·v/δt (0 when off)
P_LAW = 14        # triangle contact law: CONTACT_PAPER or CONTACT_FRICTIONAL
P_CDAMP = 15      # triangle contacts: normal damping γ_n on the overlap rate (g/(cm·s))
P_MU = 16         # triangle contacts: Coulomb μ
P_KT = 17         # triangle contacts: tangential stiffness k_t (g/s²)
P_GT = 18         # triangle contacts: tangential damping γ_t (g/s)
P_DOP = 19        # squares: half the octagon pair test's margin, widening each body's diagonal extents (cm)
P_NEAR = 20       # squares: the near list's margin m (cm): it holds the pairs whose octagons are within 2m
NPRM = 21

# triangle contact laws (prm[P_LAW]; models/squares/contact.py, friction.py)
CONTACT_PAPER = 0
CONTACT_FRICTIONAL = 1

# link kinds (link_par[:, 0])
LINK_BEAM_PAPER = 0
LINK_BEAM_CONSISTENT = 1
LINK_SPRING = 2

# body species (Scenario.species)
SPECIES_GRAIN_TRIANGLE = 0
SPECIES_GRAIN_DISK = 1
SPECIES_WALL_FREE = 2
SPECIES_WALL_DRIVEN = 3

# the evaluators' row widths, every model: pair_out [K, PAIR_OUT_COLS] = force on the pair's second
# body (x, y; dyn), torques on the first and the second (dyn·cm), overlap measure, depth ratio,
# fallback flag; link_out [L, LINK_OUT_COLS] = force on the link's first body (x, y), torques on
# the first and the second, elastic energy (erg)
PAIR_OUT_COLS = 7
LINK_OUT_COLS = 5

# what a driver returns
STATUS_OK = 0
STATUS_OVERFLOW = 1


def empty_prm():
    """A zeroed prm [NPRM] array (float64)."""
    return np.zeros(NPRM)
