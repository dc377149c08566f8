"""The contact laws by their ``material.contact_law`` name. Adding a law: one module declaring
a ContactLaw (warpdem/contact/model.py) and one entry here (docs/physics.md)."""

from warpdem.contact import hertz_mindlin, linear
from warpdem.contact.keys import LAW_KEYS
from warpdem.contact.model import ContactLaw

LAWS: dict[str, ContactLaw] = {law.name: law for law in (linear.LAW, hertz_mindlin.LAW)}
if list(LAWS) != list(LAW_KEYS) or any(LAWS[n].check is not LAW_KEYS[n] for n in LAWS):
    raise ImportError(f"the laws {list(LAWS)} and their key checks {list(LAW_KEYS)} differ "
                      f"(warpdem/contact/keys.py)")
