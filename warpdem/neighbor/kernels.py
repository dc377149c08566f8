"""Cell binning and Verlet-list kernels.

Particles (owned and ghost rows) are counting-sorted into a dense grid of cubic cells at least
as wide as the largest search distance 2 R_max + skin. The list of a row is a half list: every
row of higher pid within R_i + R_j + skin, sorted by partner pid, keeping only pairs with at
least one owned row (so ghost rows list owned partners only). When a row has more candidates
than slots the kernel keeps counting without writing, so the host can grow the slots and redo
the build. ``compact_pairs`` then copies the rows into compressed storage and carries the
history of the previous list over by matching partner pids.
"""

import warp as wp

from warpdem.types import Real, Vec3


@wp.struct
class Grid:
    """Dense cell grid covering the rows of one rank."""

    origin: Vec3
    """Lower corner [m]."""
    inverse_cell: Real
    """1 / cell width [1/m]."""
    nx: int
    ny: int
    nz: int


@wp.func
def cell_coord(x: Real, origin: Real, inverse_cell: Real, n: int) -> int:
    """Cell index along one axis, clamped into the grid (rows outside fall into edge cells)."""
    c = int(wp.floor((x - origin) * inverse_cell))
    return wp.clamp(c, 0, n - 1)


@wp.kernel(enable_backward=False)
def count_cells(
    position: wp.array(dtype=Vec3),
    grid: Grid,
    # outputs
    cell_of: wp.array(dtype=wp.int32),
    cell_count: wp.array(dtype=wp.int32),
):
    i = wp.tid()
    x = position[i]
    cx = cell_coord(x[0], grid.origin[0], grid.inverse_cell, grid.nx)
    cy = cell_coord(x[1], grid.origin[1], grid.inverse_cell, grid.ny)
    cz = cell_coord(x[2], grid.origin[2], grid.inverse_cell, grid.nz)
    c = (cz * grid.ny + cy) * grid.nx + cx
    cell_of[i] = c
    wp.atomic_add(cell_count, c, 1)


@wp.kernel(enable_backward=False)
def fill_cells(
    cell_of: wp.array(dtype=wp.int32),
    cell_start: wp.array(dtype=wp.int32),
    # outputs
    cell_cursor: wp.array(dtype=wp.int32),
    cell_items: wp.array(dtype=wp.int32),
):
    i = wp.tid()
    c = cell_of[i]
    slot = wp.atomic_add(cell_cursor, c, 1)
    cell_items[cell_start[c] + slot] = i


@wp.kernel(enable_backward=False)
def build_verlet_list(
    position: wp.array(dtype=Vec3),
    radius: wp.array(dtype=Real),
    pid: wp.array(dtype=wp.int64),
    cell_of: wp.array(dtype=wp.int32),
    cell_start: wp.array(dtype=wp.int32),
    cell_count: wp.array(dtype=wp.int32),
    cell_items: wp.array(dtype=wp.int32),
    grid: Grid,
    skin: Real,
    owned_count: int,
    self_row: wp.array(dtype=wp.int32),
    # outputs
    partner_row: wp.array2d(dtype=wp.int32),
    partner_pid: wp.array2d(dtype=wp.int64),
    partner_count: wp.array(dtype=wp.int32),
    demand: wp.array(dtype=wp.int32),
):
    """Per row: the partners of the half list in ascending pid, in the row's scratch columns;
    ``partner_count`` gets the full count even past the scratch width (then nothing past it
    is written), ``demand`` the largest count."""
    i = wp.tid()
    if self_row[i] >= 0:
        # an image of a sphere owned here: its pairs are the owned row's (warpdem/cell.py)
        partner_count[i] = 0
        return
    slots = partner_row.shape[1]
    x = position[i]
    r = radius[i]
    p = pid[i]
    ghost = i >= owned_count
    c = cell_of[i]
    cx = c % grid.nx
    cy = (c // grid.nx) % grid.ny
    cz = c // (grid.nx * grid.ny)
    count = int(0)
    x_lo = wp.max(cx - 1, 0)
    x_hi = wp.min(cx + 1, grid.nx - 1)
    for z in range(wp.max(cz - 1, 0), wp.min(cz + 1, grid.nz - 1) + 1):
        for y in range(wp.max(cy - 1, 0), wp.min(cy + 1, grid.ny - 1) + 1):
            # the cells x_lo..x_hi of one row of the grid are consecutive in cell_items: one
            # run of candidates instead of three (docs/performance.md "List build")
            first = (z * grid.ny + y) * grid.nx
            q_end = cell_start[first + x_hi] + cell_count[first + x_hi]
            for q in range(cell_start[first + x_lo], q_end):
                j = cell_items[q]
                if pid[j] <= p:
                    continue
                if ghost and j >= owned_count:
                    continue
                d = position[j] - x
                reach = r + radius[j] + skin
                if wp.dot(d, d) < reach * reach:
                    if count < slots:
                        # insertion into the pid-sorted row
                        pj = pid[j]
                        k = count
                        while k > 0 and partner_pid[i, k - 1] > pj:
                            partner_pid[i, k] = partner_pid[i, k - 1]
                            partner_row[i, k] = partner_row[i, k - 1]
                            k = k - 1
                        partner_pid[i, k] = pj
                        partner_row[i, k] = j
                    count = count + 1
    partner_count[i] = count
    wp.atomic_max(demand, 0, count)


_COMPACT: dict = {}


def compact_pairs_for(history_type) -> wp.Kernel:
    """The compaction kernel for history blocks of ``history_type`` (built once per type)."""
    if history_type not in _COMPACT:
        _COMPACT[history_type] = _compact_pairs(history_type)
    return _COMPACT[history_type]


def _compact_pairs(History):
    @wp.kernel(enable_backward=False, module="unique")
    def compact_pairs(
        build_row: wp.array2d(dtype=wp.int32),
        build_pid: wp.array2d(dtype=wp.int64),
        count: wp.array(dtype=wp.int32),
        start: wp.array(dtype=wp.int32),
        old_start: wp.array(dtype=wp.int32),
        old_count: wp.array(dtype=wp.int32),
        old_pid: wp.array(dtype=wp.int64),
        old_history: wp.array(dtype=History),
        # outputs
        partner_row: wp.array(dtype=wp.int32),
        partner_pid: wp.array(dtype=wp.int64),
        history: wp.array(dtype=History),
    ):
        """Copy row i's scratch columns to its entries [start, start + count) and carry each
        entry's history block over from the row's previous entries by partner pid (both
        pid-sorted: a merge); a new pair starts with a zero block."""
        i = wp.tid()
        e0 = start[i]
        m = old_start[i]
        m_end = m + old_count[i]
        for k in range(count[i]):
            e = e0 + k
            pk = build_pid[i, k]
            partner_row[e] = build_row[i, k]
            partner_pid[e] = pk
            while m < m_end and old_pid[m] < pk:
                m = m + 1
            if m < m_end and old_pid[m] == pk:
                history[e] = old_history[m]
            else:
                history[e] = History()

    return compact_pairs
