"""warpdem: a discrete element code for granular soil with a numerical triaxial apparatus."""

__version__ = "0.1.0"

# the layers that check their own settings register the checks in warpdem.config (which
# imports neither): the contact laws' keys, the protocol's stage lines
from warpdem import protocol  # noqa: E402,F401
from warpdem.contact import keys  # noqa: E402,F401
