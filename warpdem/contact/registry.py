"""The contact laws by their ``material.contact_law`` name. Adding a law: one module declaring
a ContactLaw (warpdem/contact/model.py) and one entry here (docs/physics.md)."""

from warpdem.contact import hertz_mindlin, linear
from warpdem.contact.model import ContactLaw

LAWS: dict[str, ContactLaw] = {law.name: law for law in (linear.LAW, hertz_mindlin.LAW)}
