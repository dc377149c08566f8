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

import warp as wp

from warpdem.neighbor.kernels import Grid
from warpdem.types import Real, Vec3

ROWS_PER_THREAD = wp.constant(256)
"""Consecutive rows one thread lists."""

_SNIPPET = r"""
#if !defined(__CUDA_ARCH__)
    const double* X = (const double*)position.data;
    const double* R = (const double*)radius.data;
    const long long* P = (const long long*)pid.data;
    const int* cell = (const int*)cell_of.data;
    const int* start = (const int*)cell_start.data;
    const int* number = (const int*)cell_count.data;
    const int* items = (const int*)cell_items.data;
    const int* image_of = (const int*)self_row.data;
    int* rows = (int*)partner_row.data;
    long long* pids = (long long*)partner_pid.data;
    int* counts = (int*)partner_count.data;
    int* most = (int*)demand.data;
    const int slots = partner_row.shape[1];
    for (int i = i0; i < i1; ++i) {
        if (image_of[i] >= 0) { counts[i] = 0; continue; }
        const double x = X[3 * i], y = X[3 * i + 1], z = X[3 * i + 2], r = R[i];
        const long long p = P[i];
        const bool ghost = i >= owned_count;
        const int c = cell[i];
        const int cx = c % nx, cy = (c / nx) % ny, cz = c / (nx * ny);
        const int x_lo = cx - 1 > 0 ? cx - 1 : 0, x_hi = cx + 1 < nx - 1 ? cx + 1 : nx - 1;
        const int y_lo = cy - 1 > 0 ? cy - 1 : 0, y_hi = cy + 1 < ny - 1 ? cy + 1 : ny - 1;
        const int z_lo = cz - 1 > 0 ? cz - 1 : 0, z_hi = cz + 1 < nz - 1 ? cz + 1 : nz - 1;
        int* row = rows + (long long)i * slots;
        long long* row_pid = pids + (long long)i * slots;
        int count = 0;
        for (int zz = z_lo; zz <= z_hi; ++zz)
            for (int yy = y_lo; yy <= y_hi; ++yy) {
                const int first = (zz * ny + yy) * nx;
                const int q_end = start[first + x_hi] + number[first + x_hi];
                for (int q = start[first + x_lo]; q < q_end; ++q) {
                    const int j = items[q];
                    const long long pj = P[j];
                    if (pj <= p || (ghost && j >= owned_count)) continue;
                    const double dx = X[3 * j] - x, dy = X[3 * j + 1] - y, dz = X[3 * j + 2] - z;
                    const double reach = r + R[j] + skin;
                    if (dx * dx + dy * dy + dz * dz < reach * reach) {
                        if (count < slots) {
                            int k = count;
                            while (k > 0 && row_pid[k - 1] > pj) {
                                row_pid[k] = row_pid[k - 1];
                                row[k] = row[k - 1];
                                --k;
                            }
                            row_pid[k] = pj;
                            row[k] = j;
                        }
                        ++count;
                    }
                }
            }
        counts[i] = count;
        if (count > most[0]) most[0] = count;
    }
#endif
"""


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
