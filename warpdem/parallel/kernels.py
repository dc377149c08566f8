"""Halo kernels: pack/unpack the FORWARD fields (position, velocity, angular velocity) of a list
of rows to and from one contiguous float64 buffer of 9 values per row, or copy them row to row
for ghosts a rank sends to itself."""

import warp as wp

from warpdem.types import Real, Vec3


@wp.kernel(enable_backward=False)
def pack_halo(
    rows: wp.array(dtype=wp.int32),
    position: wp.array(dtype=Vec3),
    velocity: wp.array(dtype=Vec3),
    angular_velocity: wp.array(dtype=Vec3),
    # outputs
    buffer: wp.array2d(dtype=Real),
):
    q = wp.tid()
    i = rows[q]
    x = position[i]
    v = velocity[i]
    w = angular_velocity[i]
    for c in range(3):
        buffer[q, c] = x[c]
        buffer[q, 3 + c] = v[c]
        buffer[q, 6 + c] = w[c]


@wp.kernel(enable_backward=False)
def unpack_halo(
    buffer: wp.array2d(dtype=Real),
    first_row: int,
    # outputs
    position: wp.array(dtype=Vec3),
    velocity: wp.array(dtype=Vec3),
    angular_velocity: wp.array(dtype=Vec3),
):
    q = wp.tid()
    i = first_row + q
    position[i] = Vec3(buffer[q, 0], buffer[q, 1], buffer[q, 2])
    velocity[i] = Vec3(buffer[q, 3], buffer[q, 4], buffer[q, 5])
    angular_velocity[i] = Vec3(buffer[q, 6], buffer[q, 7], buffer[q, 8])


@wp.kernel(enable_backward=False)
def copy_halo(
    source: wp.array(dtype=wp.int32),
    target: wp.array(dtype=wp.int32),
    # outputs
    position: wp.array(dtype=Vec3),
    velocity: wp.array(dtype=Vec3),
    angular_velocity: wp.array(dtype=Vec3),
):
    """A rank's ghosts of its own rows (periodic axes it does not share): row ``target[q]``
    takes the FORWARD fields of row ``source[q]``, with no buffer or message. No source is a
    target of the same launch, so the rows may be copied in any order."""
    q = wp.tid()
    i = source[q]
    j = target[q]
    position[j] = position[i]
    velocity[j] = velocity[i]
    angular_velocity[j] = angular_velocity[i]
