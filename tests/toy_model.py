"""A throwaway grain model for tests/test_model_registry.py, built from the squares' parts only: the
squares' builder with every grain turned a quarter turn about its centre (its triangles trade places,
so the bodies are new, the physics the squares'), the squares' stepper and stability parts, and no
per-contact output. Registering it is the only thing a new model needs (docs/ARCHITECTURE.md)."""

import math

import numpy as np

from drumsim.models.base import Model
from drumsim.models.squares import build, stability
from drumsim.models.squares.step import SquaresStepper


def build_turned(cfg, rng):
    sc = build.build(cfg, rng)
    c, s = math.cos(0.5 * math.pi), math.sin(0.5 * math.pi)
    for g in range(sc.n_grains):
        b = slice(build.TRIANGLES_PER_GRAIN * g, build.TRIANGLES_PER_GRAIN * (g + 1))
        centre = sc.position[b, :2].mean(axis=0)
        d = sc.position[b, :2] - centre
        sc.position[b, 0] = centre[0] + c * d[:, 0] - s * d[:, 1]
        sc.position[b, 1] = centre[1] + s * d[:, 0] + c * d[:, 1]
        sc.position[b, 2] += 0.5 * math.pi
    sc.position[:] = np.ascontiguousarray(sc.position)
    return sc


TURNED = Model(name="turned", build=build_turned, stepper=SquaresStepper,
               stability_parts=stability.stability_parts, wall_elements=build.wall_elements,
               wall_geometry=build.wall_geometry, self_weight_strain=stability.self_weight_strain,
               density_parts=stability.DENSITY_PARTS, bodies_per_grain=build.TRIANGLES_PER_GRAIN,
               wall="two-triangle elements (the squares')", contacts=None,
               description="test only: the squares turned a quarter turn")
