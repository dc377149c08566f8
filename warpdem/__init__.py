"""warpdem: a discrete element code for granular soil with a numerical triaxial apparatus."""

__version__ = "0.1.0"
