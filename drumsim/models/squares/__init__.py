"""The squares model (paper §2–3): four triangles per grain joined by beams, a wall of two-triangle
elements. build.py makes the scenario, engine.py holds the kernels (contact.py Eq. 20, beams.py
Eqs. 8–19), step.py advances it, stability.py checks δt before the run, contact_output.py gives the
per-contact output."""

from ..base import Model
from . import build, stability
from .contact_output import state_contacts
from .laws import LAWS
from .step import SquaresStepper

SQUARES = Model(name="squares", build=build.build, stepper=SquaresStepper,
                stability_parts=stability.stability_parts, wall_elements=build.wall_elements,
                wall_geometry=build.wall_geometry, self_weight_strain=stability.self_weight_strain,
                density_parts=stability.DENSITY_PARTS, bodies_per_grain=build.TRIANGLES_PER_GRAIN,
                wall="two-triangle elements on a ring, the outer triangle driven (paper Fig. 3)",
                contacts=state_contacts, contact_laws=tuple(LAWS),
                description="the paper's grains: squares of 4 triangles joined by damped beams",
                compile_seconds=45)
