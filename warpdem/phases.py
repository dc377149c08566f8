"""The phases of a triaxial test (warpdem/apps/triax.py): their ids, as recorded in the
``phase`` series and checkpoints, and their names."""

GENERATE, EXPAND, CONSOLIDATE, SHEAR, FINISHED = range(5)

PHASE_NAMES = ["generate", "expand", "consolidate", "shear", "finished"]
"""Name of each phase id."""
