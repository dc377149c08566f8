"""The leapfrog on the CPU in native code (a Warp native snippet), four spheres at a time in
SIMD lanes: the same bits as ``integrate_leapfrog`` of warpdem/integrate/kernels.py.

Every value is computed with the same IEEE operations in the same order as the Warp kernel
(each lane as the scalar code), and Warp's CPU compiler contracts nothing into FMA, here or
there (docs/design.md). The six divisions per sphere (force by mass, torque by inertia), which
a scalar loop issues one by one, and the damping's signs, chosen by selects, are where the
lanes pay. The largest squared displacement is a maximum (order-free: the values are >= +0)
and the non-finite flag an or. A last group's unused lanes repeat its last sphere and store
the same values again. In a periodic cell each sphere's F (x) (x - c) + m v (x) v goes into
the stress sums as in warpdem/cell.py add_sphere_stress: each term in fixed point, truncated
toward zero, per lane (the unused lanes masked), summed as integers (in any order).
``tests/test_integrate.py`` checks the bits against the Warp kernel, with walls and in a cell.
Other devices run the Warp kernel.
"""

from pathlib import Path

import warp as wp

from warpdem.cell import Cell
from warpdem.simd import native_snippet, native_source
from warpdem.types import Real, Vec3

SPHERES_PER_THREAD = wp.constant(256)
"""Consecutive spheres one thread advances (the CPU runs the threads in order)."""

_SNIPPET = native_snippet(native_source(Path(__file__).with_name("leapfrog.cpp")))


@wp.func_native(_SNIPPET)
def advance_spheres(i0: int, i1: int, force: wp.array(dtype=Vec3),
                    torque: wp.array(dtype=Vec3), mass: wp.array(dtype=Real),
                    inertia: wp.array(dtype=Real), position_ref: wp.array(dtype=Vec3),
                    damping: Real, dt: Real, periodic: int, cell_motion: wp.array(dtype=Vec3),
                    stress_units: Real, shear_wanted: wp.array(dtype=wp.int32),
                    position: wp.array(dtype=Vec3), velocity: wp.array(dtype=Vec3),
                    angular_velocity: wp.array(dtype=Vec3), status: wp.array(dtype=Real),
                    cell_sum: wp.array(dtype=wp.int64)):
    """Spheres [i0, i1) one leapfrog step, in a periodic cell (``periodic`` 1) with their
    part of the stress sums (see the module notes). Arrays contiguous."""
    ...


@wp.kernel(enable_backward=False)
def integrate_leapfrog_native(force: wp.array(dtype=Vec3), torque: wp.array(dtype=Vec3),
                              mass: wp.array(dtype=Real), inertia: wp.array(dtype=Real),
                              position_ref: wp.array(dtype=Vec3), damping: Real, dt: Real,
                              cell: Cell, count: int, position: wp.array(dtype=Vec3),
                              velocity: wp.array(dtype=Vec3),
                              angular_velocity: wp.array(dtype=Vec3),
                              status: wp.array(dtype=Real), cell_sum: wp.array(dtype=wp.int64)):
    """``integrate_leapfrog`` of warpdem/integrate/kernels.py, SPHERES_PER_THREAD owned rows
    per thread of ``count``, in native code (the same bits)."""
    i0 = wp.tid() * SPHERES_PER_THREAD
    advance_spheres(i0, wp.min(i0 + SPHERES_PER_THREAD, count), force, torque, mass, inertia,
                    position_ref, damping, dt, cell.periodic, cell.motion, cell.stress_units,
                    cell.shear_wanted, position, velocity, angular_velocity, status, cell_sum)
