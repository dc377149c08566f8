"""Halo kernels: pack/unpack the FORWARD fields (position, velocity, angular velocity) of a list
of rows to and from one contiguous float64 buffer of 9 values per row, or copy them row to row
for ghosts a rank sends to itself. On the CPU the pack and the unpack run as native loops of
plain copies (``record_pack``, ``record_unpack``): a Warp thread per row costs several times the
copy (docs/performance.md "Launch overhead")."""

from pathlib import Path

import warp as wp

from warpdem.replay import Replay
from warpdem.simd import native_snippet, native_source, require_contiguous
from warpdem.state import PARTICLE_FIELDS, Role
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


FORWARD_NAMES = [name for name, field in PARTICLE_FIELDS.items() if Role.FORWARD in field.role]
"""The fields a ghost refresh carries, in buffer order (warpdem/state.py FORWARD)."""
if FORWARD_NAMES != ["position", "velocity", "angular_velocity"] or any(
        PARTICLE_FIELDS[name].dtype is not Vec3 for name in FORWARD_NAMES):
    raise ImportError(f"the halo kernels carry position, velocity and angular_velocity as "
                      f"3-vectors; state.py's FORWARD fields are {FORWARD_NAMES}")
HALO_FLOATS = 3 * len(FORWARD_NAMES)
"""float64 values of one ghost row in a halo buffer."""
ROWS_PER_THREAD = wp.constant(1 << 16)
"""Rows one thread of the native pack or unpack copies (the CPU runs the threads in order)."""


_HALO_LAYOUT = {"HALO_FLOATS": HALO_FLOATS, "VECTOR_BYTES": 3 * 8}


@wp.func_native(native_snippet(native_source(Path(__file__).with_name("halo_pack.cpp"),
                                             _HALO_LAYOUT), lanes=False))
def pack_rows(q0: int, q1: int, rows: wp.array(dtype=wp.int32), position: wp.array(dtype=Vec3),
              velocity: wp.array(dtype=Vec3), angular_velocity: wp.array(dtype=Vec3),
              buffer: wp.array2d(dtype=Real)):
    """``pack_halo`` of buffer rows [q0, q1). Arrays contiguous."""
    ...


@wp.func_native(native_snippet(native_source(Path(__file__).with_name("halo_unpack.cpp"),
                                             _HALO_LAYOUT), lanes=False))
def unpack_rows(q0: int, q1: int, buffer: wp.array2d(dtype=Real), first_row: int,
                position: wp.array(dtype=Vec3), velocity: wp.array(dtype=Vec3),
                angular_velocity: wp.array(dtype=Vec3)):
    """``unpack_halo`` of buffer rows [q0, q1). Arrays contiguous."""
    ...


@wp.kernel(enable_backward=False)
def pack_halo_native(rows: wp.array(dtype=wp.int32), count: int, position: wp.array(dtype=Vec3),
                     velocity: wp.array(dtype=Vec3), angular_velocity: wp.array(dtype=Vec3),
                     buffer: wp.array2d(dtype=Real)):
    """``pack_halo`` of ``count`` rows in native code, ROWS_PER_THREAD a thread."""
    q0 = wp.tid() * ROWS_PER_THREAD
    pack_rows(q0, wp.min(q0 + ROWS_PER_THREAD, count), rows, position, velocity,
              angular_velocity, buffer)


@wp.kernel(enable_backward=False)
def unpack_halo_native(buffer: wp.array2d(dtype=Real), first_row: int, count: int,
                       position: wp.array(dtype=Vec3), velocity: wp.array(dtype=Vec3),
                       angular_velocity: wp.array(dtype=Vec3)):
    """``unpack_halo`` of ``count`` rows in native code, ROWS_PER_THREAD a thread."""
    q0 = wp.tid() * ROWS_PER_THREAD
    unpack_rows(q0, wp.min(q0 + ROWS_PER_THREAD, count), buffer, first_row, position, velocity,
                angular_velocity)


def record_pack(rows: wp.array, forward: list, buffer: wp.array, native: bool) -> Replay:
    """The pack of the FORWARD fields ``forward`` of ``rows`` into ``buffer``: native with
    ``native`` (the CPU; the same values), ``pack_halo`` otherwise."""
    device = buffer.device
    count = rows.shape[0]
    if native:
        require_contiguous([rows, *forward, buffer], "the native pack")
        launch = wp.launch(pack_halo_native, dim=max(1, -(-count // ROWS_PER_THREAD)),
                           inputs=[rows, count, *forward], outputs=[buffer], device=device,
                           record_cmd=True)
    else:
        launch = wp.launch(pack_halo, dim=count, inputs=[rows, *forward], outputs=[buffer],
                           device=device, record_cmd=True)
    return Replay(device, [launch])


def record_unpack(buffer: wp.array, first_row: int, forward: list, native: bool) -> Replay:
    """The unpack of ``buffer`` into the FORWARD fields ``forward`` from row ``first_row``:
    native with ``native`` (the CPU), ``unpack_halo`` otherwise."""
    device = buffer.device
    count = buffer.shape[0]
    if native:
        require_contiguous([buffer, *forward], "the native unpack")
        launch = wp.launch(unpack_halo_native, dim=max(1, -(-count // ROWS_PER_THREAD)),
                           inputs=[buffer, first_row, count], outputs=forward, device=device,
                           record_cmd=True)
    else:
        launch = wp.launch(unpack_halo, dim=count, inputs=[buffer, first_row], outputs=forward,
                           device=device, record_cmd=True)
    return Replay(device, [launch])
