"""The squares model's contact laws by name (``contact.law``), one file each: ``paper`` (contact.py,
Eq. 20: conservative overlap-area repulsion) and ``frictional`` (friction.py: the same repulsion
with normal damping on the overlap rate, a Cundall–Strack tangential spring, a Coulomb limit and a
tangential damping). A new law is a file beside them, a code in models/common/constants.py
(``CONTACT_*``) and a line here; engine.py dispatches on the code once per chunk of pairs."""

from ..common.constants import CONTACT_FRICTIONAL, CONTACT_PAPER

LAWS = {"paper": CONTACT_PAPER, "frictional": CONTACT_FRICTIONAL}

