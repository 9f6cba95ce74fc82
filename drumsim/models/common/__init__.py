"""What every grain model's kernels share, in one neutral home that each model imports and that
imports no model (docs/ARCHITECTURE.md): the step parameters and codes (``constants``), the ring
drive (``drive``), the pair-list rebuild check (``rebuild``) and the per-body force gather
(``gather``). The neighbour grid (drumsim/neighbors.py), the Gear integrator (drumsim/integrate.py)
and the SIMD maths (drumsim/simd_math.py) are shared the same way, one level further down.
"""
