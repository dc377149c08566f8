"""The walls' numbering and the layout of their exact sums, one home for both.

Walls 0..5 are x-, x+, y-, y+, z-, z+ (wall w on axis w // 2, the lower one for even w). A
step's wall sums are 3 x 6 int64 fixed-point values (docs/design.md invariant 4): the forces
of walls 0..5, their stiffnesses, their contact counts. The wall passes (warpdem/contact/
kernels.py ``wall_forces``, warpdem/contact/spring_walls.cpp) write them at ``w``,
``WALLS + w`` and ``2 WALLS + w``; the step and the servo read them through the slices.
"""

WALLS = 6
"""Walls of the box."""
WALL_SUM_SIZE = 3 * WALLS
"""int64 values of a step's wall sums."""
FORCE_SUMS = slice(0, WALLS)
STIFFNESS_SUMS = slice(WALLS, 2 * WALLS)
CONTACT_SUMS = slice(2 * WALLS, 3 * WALLS)


def face_areas(lx: float, ly: float, lz: float) -> tuple[float, float, float]:
    """The face area of each axis [m^2] of a box or cell with edge lengths ``lx``, ``ly``,
    ``lz`` [m]: (ly lz, lx lz, lx ly), on plain floats (the servo calls it every step)."""
    return (ly * lz, lx * lz, lx * ly)
