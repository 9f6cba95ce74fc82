"""The squares model (paper §2–3): four triangles per grain joined by beams, a wall of two-triangle
elements. build.py makes the scenario, step.py advances it, stability.py checks δt before the run."""

from ..base import Model
from . import build, stability
from .step import SquaresStepper

SQUARES = Model(name="squares", build=build.build, stepper=SquaresStepper,
                stability_parts=stability.stability_parts, wall_elements=build.wall_elements,
                wall_geometry=build.wall_geometry, self_weight_strain=stability.self_weight_strain,
                density_parts=stability.DENSITY_PARTS)
