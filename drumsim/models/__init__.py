"""Grain models: one folder per model, found by the name ``grains.shape`` gives (docs/ARCHITECTURE.md,
"Adding a grain model").

Each folder has the same three parts: ``build`` (the ``Scenario``: bodies, links, wall, placement),
``step`` (a ``Stepper`` that wraps the model's Numba kernels) and ``stability`` (the model's parts of
the check before the first step); ``base`` holds what the models share. ``get(shape)`` returns the
model's ``Model`` record (models/base.py), ``names()`` the shapes a config may ask for.

This module stays light (no Numba, no numpy): config.py imports it for the choices of
``grains.shape``, and a model's folder is imported only when the model is asked for.
"""

from __future__ import annotations

from importlib import import_module

from ..errors import InputError

# grains.shape → (folder under drumsim/models/, the name of its Model record). One line per model.
_REGISTRY = {
    "squares": ("squares", "SQUARES"),
    "disks": ("disks", "DISKS"),
    "compound": ("disks", "COMPOUND"),
}

# the most grains one run may hold, whatever the model (config key grains.n_grains, the fill rule)
MAX_GRAINS = 1_000_000


def names() -> tuple[str, ...]:
    """The grain models a config may name in ``grains.shape``, in registry order."""
    return tuple(_REGISTRY)


def get(shape: str):
    """The ``Model`` record of ``grains.shape`` = ``shape`` (models/base.py)."""
    if shape not in _REGISTRY:
        raise InputError(f"config key 'grains.shape' = {shape!r}: allowed values are "
                         + ", ".join(repr(n) for n in names()))
    folder, record = _REGISTRY[shape]
    return getattr(import_module(f"{__name__}.{folder}"), record)
