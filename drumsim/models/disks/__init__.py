"""The disk models (paper §1, Eqs. 2–6; docs/MODELS.md): ``disks`` (one Hertz disk per grain, free
spin) and ``compound`` (five disks per grain on damped springs, spin locked to the grain), both with a
wall of driven disks. build.py makes the scenario, engine.py holds the kernels (forces.py Eqs. 2–6),
step.py advances it, stability.py checks δt."""

from ..base import Model
from . import build, stability
from .step import CompoundStepper, DiskStepper

DISKS = Model(name="disks", build=build.build_disks, stepper=DiskStepper,
              stability_parts=stability.disk_parts, wall_elements=build.wall_elements,
              wall_geometry=build.disk_wall_geometry, bodies_per_grain=DiskStepper.bodies_per_grain,
              wall="driven disks on a ring", description="the paper's comparison: one Hertz disk per grain",
              compile_seconds=15)
COMPOUND = Model(name="compound", build=build.build_disks, stepper=CompoundStepper,
                 stability_parts=stability.compound_parts, wall_elements=build.wall_elements,
                 wall_geometry=build.disk_wall_geometry, bodies_per_grain=CompoundStepper.bodies_per_grain,
                 wall="driven disks on a ring",
                 description="the paper's compound grains: five disks on damped springs, spin locked",
                 compile_seconds=15)
