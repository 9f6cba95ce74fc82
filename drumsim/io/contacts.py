"""Per-contact output (``output.contacts = true``; docs/RUNDIR.md, "Contacts"): the force chains.

At every frame the runner asks :func:`frame_contacts` for the contacts of the state it writes; they
go into the trajectory's ``/contacts`` group (drumsim.io.h5md). What a contact is, and its force, is
the grain model's: the model declares the capability (``Model.contacts``, models/base.py) and
computes it with its own force kernel (the squares: models/squares/contact_output.py). No force law
lives here; a model without the capability has ``output.contacts`` refused when the config is read.
"""

from __future__ import annotations

from drumsim.errors import InputError

__all__ = ["frame_contacts", "check_contacts_config"]


def check_contacts_config(cfg) -> None:
    """InputError (exit 2) when ``output.contacts`` is on for a grain model without this output."""
    from drumsim.models import get, with_contacts

    if cfg["output.contacts"] and get(cfg["grains.shape"]).contacts is None:
        raise InputError(f"config key 'output.contacts' = true: per-contact output exists for "
                         f"grains.shape = {' | '.join(with_contacts())}, not {cfg['grains.shape']!r}; "
                         f"set output.contacts = false")


def frame_contacts(sim) -> dict:
    """The contacts of a :class:`drumsim.Simulation`'s current state: {"bodies" [m, 2] int64 (a < b),
    "force" [m, 2] dyn (on b), "point" [m, 2] cm}, from the model's ``contacts`` capability."""
    check_contacts_config(sim.cfg)
    return sim.model.contacts(sim)
