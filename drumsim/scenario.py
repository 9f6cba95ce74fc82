"""Old import path of the scenario builders, kept for scripts and notebooks written against it.

The grain models live in drumsim/models/ (one folder per model); ``build`` asks the registry.
"""

from .models import get as _model
from .models.base import Scenario, n_grains_for_fill, shelf_positions  # noqa: F401
from .models.squares.build import bed_radius, square_triangles, wall_geometry  # noqa: F401


def build(cfg, rng):
    """The Scenario of ``cfg``'s grain model (``drumsim.models.get(shape).build``)."""
    return _model(cfg["grains.shape"]).build(cfg, rng)
