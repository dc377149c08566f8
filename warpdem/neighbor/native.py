"""The Verlet-list search on the CPU in native code (a Warp native snippet), rows after rows in
one loop: the lists ``build_verlet_list`` of warpdem/neighbor/kernels.py makes.

The same candidates (the 27 cells around a row's cell, each row of three cells as one run of
``cell_items``), the same test in the same IEEE operations ((r_i + r_j) + skin against the
distance squared summed x, y, z in turn, as wp.dot; Warp's CPU compiler contracts nothing into
FMA: docs/design.md), the same insertion into the pid-sorted scratch row, the same counts past
the scratch width; ``demand`` gets the largest count (a plain maximum: the CPU runs the
threads one after another). ``tests/test_neighbor.py`` compares the lists with the Warp
kernel's. Other devices run the Warp kernel.
"""

from pathlib import Path

import warp as wp

from warpdem.neighbor.kernels import Grid
from warpdem.simd import native_snippet, native_source
from warpdem.types import Real, Vec3

ROWS_PER_THREAD = wp.constant(256)
"""Consecutive rows one thread lists."""

_SNIPPET = native_snippet(native_source(Path(__file__).with_name("verlet_rows.cpp")), lanes=False)


@wp.func_native(_SNIPPET)
def list_rows(i0: int, i1: int, position: wp.array(dtype=Vec3), radius: wp.array(dtype=Real),
              pid: wp.array(dtype=wp.int64), cell_of: wp.array(dtype=wp.int32),
              cell_start: wp.array(dtype=wp.int32), cell_count: wp.array(dtype=wp.int32),
              cell_items: wp.array(dtype=wp.int32), nx: int, ny: int, nz: int, skin: Real,
              owned_count: int, self_row: wp.array(dtype=wp.int32),
              partner_row: wp.array2d(dtype=wp.int32),
              partner_pid: wp.array2d(dtype=wp.int64),
              partner_count: wp.array(dtype=wp.int32), demand: wp.array(dtype=wp.int32)):
    """Rows [i0, i1) of the half lists (see the module notes). Arrays contiguous."""
    ...


@wp.kernel(enable_backward=False)
def build_verlet_list_native(position: wp.array(dtype=Vec3), radius: wp.array(dtype=Real),
                             pid: wp.array(dtype=wp.int64), cell_of: wp.array(dtype=wp.int32),
                             cell_start: wp.array(dtype=wp.int32),
                             cell_count: wp.array(dtype=wp.int32),
                             cell_items: wp.array(dtype=wp.int32), grid: Grid, skin: Real,
                             owned_count: int, self_row: wp.array(dtype=wp.int32), rows: int,
                             partner_row: wp.array2d(dtype=wp.int32),
                             partner_pid: wp.array2d(dtype=wp.int64),
                             partner_count: wp.array(dtype=wp.int32),
                             demand: wp.array(dtype=wp.int32)):
    """``build_verlet_list`` of warpdem/neighbor/kernels.py for ``rows`` rows,
    ROWS_PER_THREAD rows per thread, in native code (the same lists)."""
    i0 = wp.tid() * ROWS_PER_THREAD
    list_rows(i0, wp.min(i0 + ROWS_PER_THREAD, rows), position, radius, pid, cell_of,
              cell_start, cell_count, cell_items, grid.nx, grid.ny, grid.nz, skin, owned_count,
              self_row, partner_row, partner_pid, partner_count, demand)
