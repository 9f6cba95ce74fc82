"""Grain models: one folder per model, found by the name ``grains.shape`` gives (docs/ARCHITECTURE.md,
"Adding a grain model").

Each folder has the same parts: ``build`` (the ``Scenario``: bodies, links, wall, placement),
``engine`` (its Numba kernels and step drivers), ``step`` (a ``Stepper`` that wraps them) and
``stability`` (its parts of the check before the first step), and its ``__init__.py`` declares the
``Model`` record: the builder, the stepper and the model's capabilities (models/base.py). What the
models share is in ``base`` (Python) and ``common/`` (kernels and constants); no model imports another.

``get(shape)`` returns a model's record, ``names()`` the shapes a config may ask for, ``register``
adds a model (a folder here, or a module of one's own: a plug-in or a test). This module stays light
(no Numba, no numpy): config.py imports it for the choices of ``grains.shape``, and a model's folder
is imported only when the model is asked for.
"""

from __future__ import annotations

from importlib import import_module

from ..errors import InputError

# grains.shape → (module that holds the record, the record's name). One line per model.
_REGISTRY = {
    "squares": (f"{__name__}.squares", "SQUARES"),
    "disks": (f"{__name__}.disks", "DISKS"),
    "compound": (f"{__name__}.disks", "COMPOUND"),
}

# the most grains one run may hold, whatever the model (config key grains.n_grains, the fill rule)
MAX_GRAINS = 1_000_000


def register(shape: str, module: str, record: str) -> None:
    """Make ``grains.shape = shape`` the model ``record`` (a ``Model``) of the importable ``module``.
    A name already taken is refused (ValueError): a model is replaced by editing its line above."""
    if not shape.isidentifier():
        raise ValueError(f"grain model name {shape!r}: must be an identifier")
    if shape in _REGISTRY and _REGISTRY[shape] != (module, record):
        raise ValueError(f"grain model {shape!r} is registered already ({_REGISTRY[shape][0]})")
    _REGISTRY[shape] = (module, record)


def unregister(shape: str) -> None:
    """Remove a model added with ``register`` (tests)."""
    _REGISTRY.pop(shape, None)


def names() -> tuple[str, ...]:
    """The grain models a config may name in ``grains.shape``, in registry order."""
    return tuple(_REGISTRY)


def get(shape: str):
    """The ``Model`` record of ``grains.shape`` = ``shape`` (models/base.py)."""
    if shape not in _REGISTRY:
        raise InputError(f"config key 'grains.shape' = {shape!r}: allowed values are "
                         + ", ".join(repr(n) for n in names()))
    module, record = _REGISTRY[shape]
    return getattr(import_module(module), record)


def with_contacts() -> tuple[str, ...]:
    """The models that declare per-contact output (``Model.contacts``)."""
    return tuple(n for n in names() if get(n).contacts is not None)


def contact_laws() -> tuple[str, ...]:
    """The contact laws some model declares (``Model.contact_laws``), in registry order."""
    out: list[str] = []
    for n in names():
        out += [law for law in get(n).contact_laws if law not in out]
    return tuple(out)
