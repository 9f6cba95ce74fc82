"""How much the grains are deformed: the strain of their links (docs/FIDELITY.md).

A grain's 4 triangles are joined centroid to centroid by links of rest length L0 = P·√2/3
(paper Eq. 15); the strain of a link is (L − L0)/L0, negative when compressed. ``BedStrain``
computes it for every grain link of a state, freud-style: construct, ``compute(...)``, then read;
reading before ``compute`` is an error.
"""

from __future__ import annotations

import numpy as np

__all__ = ["link_strain", "BedStrain"]


def link_strain(position, link_ij, rest_length):
    """Strain (L − L0)/L0 [L] of links between bodies at ``position`` [N, 2] cm; ``link_ij`` [L, 2]
    body indices, ``rest_length`` [L] cm."""
    pos = np.asarray(position, dtype=float)
    ij = np.asarray(link_ij, dtype=np.int64)
    L0 = np.asarray(rest_length, dtype=float)
    L = np.hypot(*(pos[ij[:, 1]] - pos[ij[:, 0]]).T)
    return (L - L0) / L0


class BedStrain:
    """Link strain of the grains of one state.

    After ``compute(position, link_ij, rest_length, grain)``: ``strain [L]`` (grain links only, 1),
    ``compression [L]`` = max(−strain, 0), ``mean_compression`` (mean over all grain links),
    ``max_compression``, ``p99_compression`` (99th percentile), ``max_extension``, ``n_links``.
    ``grain`` [N] is the body's grain index (−1 for wall bodies: their links are left out).
    """

    _FIELDS = ("strain", "compression", "mean_compression", "max_compression", "p99_compression",
               "max_extension", "n_links")

    def __getattr__(self, name):
        if name in BedStrain._FIELDS:
            raise AttributeError(f"BedStrain.{name}: call compute() first")
        raise AttributeError(name)

    def compute(self, position, link_ij, rest_length, grain):
        ij = np.asarray(link_ij, dtype=np.int64)
        g = np.asarray(grain)
        keep = (g[ij[:, 0]] >= 0) & (g[ij[:, 1]] >= 0)
        s = link_strain(position, ij[keep], np.asarray(rest_length, dtype=float)[keep])
        c = np.maximum(-s, 0.0)
        self.strain = s
        self.compression = c
        self.n_links = int(s.size)
        self.mean_compression = float(c.mean()) if s.size else 0.0
        self.max_compression = float(c.max()) if s.size else 0.0
        self.p99_compression = float(np.percentile(c, 99)) if s.size else 0.0
        self.max_extension = float(max(s.max(), 0.0)) if s.size else 0.0
        return self

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("mean_compression", "max_compression", "p99_compression",
                                              "max_extension", "n_links")}

