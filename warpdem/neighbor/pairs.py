"""Verlet neighbour list with pid-keyed contact history stored in compressed rows.

Invariants:
- Half list: row i (owned or ghost) lists every row j of higher pid with
  |x_j - x_i| < R_i + R_j + skin at build time, in ascending partner pid, if i or j is owned;
  so every pair touching an owned particle before the next rebuild is listed once, provided
  the largest displacement plus the largest radius growth since the build stays below skin / 2.
  A ghost that is a periodic image of a sphere this rank owns (``self_row`` >= 0) lists
  nothing: the owned row's pairs cover it, and the entries that list it point to the owned
  row after the build (each with its image difference, ``entry_image``), so what its partners
  give it goes to the owned row, bit for bit what its own list would give (warpdem/cell.py).
- Storage: row i's pairs are the entries [start[i], start[i] + count[i]) of flat entry arrays
  (partner row, partner pid, and the contact law's history block: a Warp vector of float64
  per entry, whose layout only the law knows, warpdem/contact/model.py); after a
  build the rows are laid out in ascending pid, the order the force kernel walks them, so a
  step streams the history once with no unused slots.
- History of a pair lives in the entry of its lower-pid particle; ghost rows receive their
  owner's entries when they are created; a rebuild carries history over by partner pid, so
  rebuild timing never changes results.
- ``visit`` lists the rows that hold pairs (all but the images of spheres owned here) in
  ascending pid, and ``entry_row`` gives each entry its row (the scatter form's; the gather
  form indexes each row's incoming entries instead): the force kernels walk the pairs in that
  order.
- The build writes each row's candidates into a per-row scratch of ``slots`` columns first and
  never truncates silently: the build kernel counts past capacity; the host takes the largest
  demand over all ranks, grows every rank's scratch together and redoes the build.
- Rows edited by migration or ghost creation (``set_host_entries``) get new entries appended; the
  next build compacts them.

Cost: one counting sort of all rows into cells, then 27 cells per row (nine runs of three
consecutive cells), then one compaction.
"""

import logging

import numpy as np
import warp as wp
from mpi4py import MPI

from warpdem.cell import IMAGE_BIAS, SAME_IMAGE, resolve_images
from warpdem.neighbor import kernels, native
from warpdem.state import Particles, grow_capacity
from warpdem.types import Real, Vec3

log = logging.getLogger(__name__)

CARRIED = ("partner_pid", "history")
"""Per-entry arrays that travel with a row (migration, ghosts, checkpoints): the partner's pid
(the key) and the law's history block."""


def write_back(array: wp.array, host: np.ndarray) -> None:
    """Make host edits of ``array.numpy()`` effective: a view on the CPU, a copy elsewhere."""
    if not array.device.is_cpu:
        array.assign(host)


def host_reader(array: wp.array):
    """A function that returns ``array``'s current values on the host: a view made once on
    the CPU, a copy at each call elsewhere."""
    if array.device.is_cpu:
        view = array.numpy()
        return lambda: view
    return array.numpy


def row_offsets(count: np.ndarray) -> np.ndarray:
    """Exclusive prefix sum of per-row counts (int64)."""
    out = np.zeros(len(count), dtype=np.int64)
    np.cumsum(count[:-1], out=out[1:])
    return out


def entry_index(start: np.ndarray, count: np.ndarray):
    """For rows with these starts and counts: (row position, column, entry index) of every
    entry, row by row."""
    count = np.asarray(count, dtype=np.int64)
    total = int(count.sum())
    rows = np.repeat(np.arange(len(count)), count)
    columns = np.arange(total) - np.repeat(row_offsets(count), count)
    return rows, columns, np.repeat(np.asarray(start, dtype=np.int64), count) + columns


class ContactStore:
    """Pair entries of one rank in compressed rows (see the module invariants).

    Args:
        device: Warp device.
        history_type: Warp vector type of one entry's history block (the contact law's).
    """

    def __init__(self, device: str, history_type):
        self.device = device
        self.history_type = history_type
        self.start = wp.zeros(0, dtype=wp.int32, device=device)
        self.count = wp.zeros(0, dtype=wp.int32, device=device)
        self.partner_row = wp.zeros(0, dtype=wp.int32, device=device)
        self.partner_pid = wp.zeros(0, dtype=wp.int64, device=device)
        self.history = wp.zeros(0, dtype=history_type, device=device)
        self.used = 0
        """Entries in use (rows point into [0, used))."""

    @property
    def entry_capacity(self) -> int:
        return self.partner_pid.shape[0]

    def reserve_rows(self, capacity: int) -> None:
        """Room for ``capacity`` rows, keeping the rows' starts and counts."""
        if capacity <= self.start.shape[0]:
            return
        for name in ("start", "count"):
            old = getattr(self, name)
            new = wp.zeros(capacity, dtype=wp.int32, device=self.device)
            if old.shape[0]:
                wp.copy(new, old, count=old.shape[0])
            setattr(self, name, new)

    def reserve_entries(self, count: int, keep: bool) -> None:
        """Room for ``count`` entries; ``keep`` copies the entries in use."""
        if count <= self.entry_capacity:
            return
        capacity = grow_capacity(count, self.entry_capacity)
        used = self.used if keep else 0
        for name in CARRIED + ("partner_row",):
            old = getattr(self, name)
            new = wp.zeros(capacity, dtype=old.dtype, device=self.device)
            if used:
                wp.copy(new, old, count=used)
            setattr(self, name, new)

    def clear(self) -> None:
        """No row has entries."""
        self.count.zero_()
        self.used = 0

    def arrays(self) -> list[wp.array]:
        return [self.start, self.count, self.partner_row, self.partner_pid, self.history]


class NeighborList:
    """Verlet list of the rows of one rank.

    Args:
        comm: communicator over which scratch growth is agreed.
        capacity: particle rows to allocate for.
        slots: initial scratch columns per row (the most partners a build can list per row
            before it regrows).
        skin: Verlet skin [m].
        device: Warp device.
        law: the contact law (warpdem/contact/model.py): its history block type sizes the
            entries; its field names only label views (``history``).
    """

    def __init__(self, comm: MPI.Comm, capacity: int, slots: int, skin: float, device: str,
                 law, native: bool = False):
        self.comm = comm
        self.native = native
        """Whether the list search runs as native code (warpdem/device.py use_native)."""
        self.layout = law.layout()
        self.history_width = law.history_width
        history_type = law.history_type
        self.version = 0
        """Bumped whenever an array a step reads is replaced or its rows change."""
        self.device = device
        self.skin = float(skin)
        self.slots = max(1, int(slots))
        self.capacity = 0
        self.cell_capacity = 0
        self.builds = 0
        self.regrows = 0
        self.rows = 0
        """Rows listed by the last build."""
        self.gather = False
        """Also index each row's incoming entries and keep per-entry results (gather form of
        the force sum, see warpdem.contact.kernels)."""
        self.incoming_start = wp.zeros(0, dtype=wp.int32, device=device)
        self.incoming_count = wp.zeros(0, dtype=wp.int32, device=device)
        self.incoming_entry = wp.zeros(0, dtype=wp.int32, device=device)
        self.pair_force = wp.zeros(0, dtype=Vec3, device=device)
        self.pair_torque_a = wp.zeros(0, dtype=Vec3, device=device)
        self.pair_torque_b = wp.zeros(0, dtype=Vec3, device=device)
        self.pair_value = wp.zeros(0, dtype=Real, device=device)
        self.current = ContactStore(device, history_type)
        self.spare = ContactStore(device, history_type)
        self._compact = kernels.compact_pairs_for(history_type)
        self.build_row = None
        self.build_pid = None
        self.demand = wp.zeros(1, dtype=wp.int32, device=device)
        self.visit = wp.zeros(0, dtype=wp.int32, device=device)
        self.entry_row = wp.zeros(0, dtype=wp.int32, device=device)
        self.entry_image = wp.full(1, SAME_IMAGE, dtype=wp.int32, device=device)
        """Per entry, the packed image difference k_b - k_a of its two rows (a periodic cell;
        warpdem/cell.py ``image_code``, set by ``_resolve_images``); one unread element with
        walls."""
        self.reserve(capacity, self.slots)

    @property
    def partner_row(self) -> wp.array:
        """Partner row of every entry of the current list."""
        return self.current.partner_row

    @property
    def partner_count(self) -> wp.array:
        """Entries per row of the current list."""
        return self.current.count

    @property
    def row_start(self) -> wp.array:
        """First entry of each row of the current list."""
        return self.current.start

    def reserve(self, capacity: int, slots: int) -> None:
        """Grow rows and/or the build scratch, keeping the history in use."""
        if capacity <= self.capacity and slots <= self.slots and self.build_row is not None:
            return
        new_capacity = max(capacity, self.capacity)
        if new_capacity > self.capacity:
            new_capacity = grow_capacity(new_capacity, self.capacity)
        self.slots = max(slots, self.slots)
        for store in (self.current, self.spare):
            store.reserve_rows(new_capacity)
        self.build_row = wp.full((new_capacity, self.slots), -1, dtype=wp.int32,
                                 device=self.device)
        self.build_pid = wp.zeros((new_capacity, self.slots), dtype=wp.int64, device=self.device)
        self.cell_of = wp.zeros(new_capacity, dtype=wp.int32, device=self.device)
        self.cell_items = wp.zeros(new_capacity, dtype=wp.int32, device=self.device)
        self.capacity = new_capacity
        self.version += 1

    def clear(self) -> None:
        """Forget every pair and its history (a new particle set)."""
        self.current.clear()
        self.spare.clear()
        self.rows = 0
        self.version += 1

    def _reserve_cells(self, cells: int) -> None:
        if cells <= self.cell_capacity:
            return
        self.cell_capacity = grow_capacity(cells, self.cell_capacity)
        self.cell_count = wp.zeros(self.cell_capacity, dtype=wp.int32, device=self.device)
        self.cell_start = wp.zeros(self.cell_capacity, dtype=wp.int32, device=self.device)
        self.cell_cursor = wp.zeros(self.cell_capacity, dtype=wp.int32, device=self.device)

    def make_grid(self, lower: np.ndarray, upper: np.ndarray, reach: float) -> kernels.Grid:
        """Grid over the box [lower, upper] with cells at least ``reach`` wide."""
        grid = kernels.Grid()
        extent = np.maximum(np.asarray(upper) - np.asarray(lower), reach)
        n = np.maximum(1, np.floor(extent / reach).astype(int))
        n = np.minimum(n, 256)
        cell = float(np.max(extent / n))
        grid.origin = Vec3(*[float(v) for v in lower])
        grid.inverse_cell = 1.0 / cell
        grid.nx, grid.ny, grid.nz = (int(v) for v in n)
        return grid

    def build(self, particles: Particles, lower: np.ndarray, upper: np.ndarray, r_max: float,
              positions: wp.array | None = None):
        """Rebuild the half lists of every row in use; grows the scratch on overflow.

        ``lower``/``upper`` bound the rows (subdomain plus halo); rows outside are clamped into
        edge cells, which keeps the search complete. ``positions``: where the rows lie, if not
        their positions (the image positions of a periodic cell, warpdem/cell.py); then each
        entry also gets its image code, and an entry whose partner is an image of a sphere
        owned here points to that sphere's row (``_resolve_images``).
        """
        position = particles.position if positions is None else positions
        total = particles.total_count
        owned = particles.owned_count
        self.reserve(particles.capacity, self.slots)
        grid = self.make_grid(lower, upper, 2.0 * r_max + self.skin)
        cells = grid.nx * grid.ny * grid.nz
        self._reserve_cells(cells)
        old, new = self.current, self.spare
        while True:
            # binning is redone after a regrowth, which reallocates the per-row arrays
            self.cell_count.zero_()
            self.cell_cursor.zero_()
            wp.launch(kernels.count_cells, dim=total, inputs=[position, grid],
                      outputs=[self.cell_of, self.cell_count], device=self.device)
            wp.utils.array_scan(self.cell_count, self.cell_start, inclusive=False)
            wp.launch(kernels.fill_cells, dim=total, inputs=[self.cell_of, self.cell_start],
                      outputs=[self.cell_cursor, self.cell_items], device=self.device)
            self.demand.zero_()
            search = [position, particles.radius, particles.pid, self.cell_of, self.cell_start,
                      self.cell_count, self.cell_items, grid, Real(self.skin), owned,
                      particles.self_row]
            outputs = [self.build_row, self.build_pid, new.count, self.demand]
            if self.native:
                # the same lists in native code (warpdem/neighbor/native.py)
                wp.launch(native.build_verlet_list_native,
                          dim=-(-total // native.ROWS_PER_THREAD), inputs=search + [total],
                          outputs=outputs, device=self.device)
            else:
                wp.launch(kernels.build_verlet_list, dim=total, inputs=search, outputs=outputs,
                          device=self.device)
            demand = self.comm.allreduce(int(self.demand.numpy()[0]), op=MPI.MAX)
            if demand <= self.slots:
                break
            new_slots = grow_capacity(demand, self.slots)
            log.info("contact slots per particle %d -> %d", self.slots, new_slots)
            self.regrows += 1
            self.reserve(self.capacity, new_slots)
        # lay the rows out in ascending pid, the order the force kernel visits them
        order = np.argsort(particles.host("pid"), kind="stable").astype(np.int32)
        count = new.count.numpy()[:total]
        start = np.zeros(total, dtype=np.int32)
        start[order] = row_offsets(count[order])
        host = new.start.numpy()
        host[:total] = start
        write_back(new.start, host)
        used = int(count.sum())
        new.reserve_entries(used, keep=False)
        new.used = used
        wp.launch(
            self._compact,
            dim=total,
            inputs=[self.build_row, self.build_pid, new.count, new.start, old.start, old.count,
                    old.partner_pid, old.history],
            outputs=[new.partner_row, new.partner_pid, new.history],
            device=self.device,
        )
        self.current, self.spare = new, old
        self.rows = total
        self._self_row = particles.host("self_row").copy()
        if positions is not None:
            self._resolve_images(particles, total)
        # images of spheres owned here list nothing: the force kernel skips their rows
        self.visit = wp.array(order[self._self_row[order] < 0], dtype=wp.int32,
                              device=self.device)
        if self.gather:
            self._index_incoming(total)
        else:
            self.entry_row = wp.array(np.repeat(order, count[order]), dtype=wp.int32,
                                      device=self.device)
        self.builds += 1
        self.version += 1

    def _resolve_images(self, particles: Particles, total: int) -> None:
        """A periodic cell: each entry's image code (``entry_image``), and each entry whose
        partner is an image of a sphere owned here pointed to that sphere's row: the kernels
        read the sphere's state and give it its share there (the image row holds the same
        values and is not refreshed, warpdem/parallel/domain.py)."""
        store = self.current
        image = particles.host("image", slice(0, total))
        if len(image) and np.abs(image).max() >= IMAGE_BIAS // 2:
            # a sphere this many cells from where it started: the packed differences would wrap
            raise ValueError("a sphere's periodic image index exceeds the packed range")
        if self.entry_image.shape[0] < store.used:
            self.entry_image = wp.full(grow_capacity(store.used, self.entry_image.shape[0]),
                                       SAME_IMAGE, dtype=wp.int32, device=self.device)
        wp.launch(resolve_images, dim=total,
                  inputs=[store.start, store.count, particles.image, particles.self_row],
                  outputs=[store.partner_row, self.entry_image], device=self.device)

    def _index_incoming(self, total: int) -> None:
        """Gather form: row j's incoming entries (the pairs that lower-pid rows list with j),
        ascending in the listing row's pid, and room for per-entry results."""
        used = self.current.used
        partner = self.current.partner_row.numpy()[:used]
        # entries lie in ascending pid of their row, so a stable sort keeps that order
        entry = np.argsort(partner, kind="stable").astype(np.int32)
        count = np.bincount(partner, minlength=total).astype(np.int32)
        device = self.device
        self.incoming_start = wp.array(row_offsets(count).astype(np.int32), dtype=wp.int32,
                                       device=device)
        self.incoming_count = wp.array(count, dtype=wp.int32, device=device)
        self.incoming_entry = wp.array(entry, dtype=wp.int32, device=device)
        if self.pair_force.shape[0] < used:
            capacity = grow_capacity(used, self.pair_force.shape[0])
            self.pair_force = wp.zeros(capacity, dtype=Vec3, device=device)
            self.pair_torque_a = wp.zeros(capacity, dtype=Vec3, device=device)
            self.pair_torque_b = wp.zeros(capacity, dtype=Vec3, device=device)
            self.pair_value = wp.zeros(capacity, dtype=Real, device=device)

    def history(self, name: str) -> np.ndarray:
        """Host copy of the history field ``name`` (or ``partner_pid``) padded per row:
        [row, k, ...] is the row's k-th partner in pid order (zero past its count)."""
        rows = self.host_rows(np.arange(self.rows))
        if name in CARRIED:
            return rows[name]
        values = rows["history"][:, :, self.layout[name]]
        return values[:, :, 0] if values.shape[2] == 1 else values

    def _entries_of(self, rows: np.ndarray):
        """Each of ``rows``'s entry count (0 for a negative row) and ``entry_index`` of its
        entries in the current store."""
        rows = np.asarray(rows, dtype=np.int64)
        store = self.current
        listed = rows >= 0
        read = np.where(listed, rows, 0)
        count = np.where(listed, store.count.numpy()[read], 0).astype(np.int32)
        return count, entry_index(store.start.numpy()[read], count)

    def host_entries(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """Copies of the entries of rows ``rows``, row after row (CARRIED: partner pids,
        history blocks), plus each row's ``partner_count``: the compact form migration and
        ghost creation carry. A negative row gives an empty row."""
        count, (_, _, entry) = self._entries_of(rows)
        out = {name: getattr(self.current, name).numpy()[entry] for name in CARRIED}
        out["partner_count"] = count
        return out

    def host_rows(self, rows: np.ndarray, width: int | None = None) -> dict[str, np.ndarray]:
        """The entries of ``host_entries`` as padded [row, k] arrays of ``width`` (default:
        the scratch width) columns, zero past a row's count: the form checkpoints keep."""
        count, (at, column, entry) = self._entries_of(rows)
        width = self.slots if width is None else width
        out = {"partner_count": count}
        for name in CARRIED:
            values = getattr(self.current, name).numpy()
            padded = np.zeros((len(count), width) + values.shape[1:], dtype=values.dtype)
            padded[at, column] = values[entry]
            out[name] = padded
        return out

    def set_host_rows(self, data: dict[str, np.ndarray], start: int = 0) -> None:
        """Give rows [start, start + len) the history of padded rows (as from ``host_rows``;
        the caller reserves the padded width if it wants the scratch that wide, as
        ``Simulation.load`` does)."""
        count = np.asarray(data["partner_count"], dtype=np.int32)
        at, column, _ = entry_index(np.zeros(len(count)), count)
        self.set_host_entries({"partner_count": count} |
                              {name: data[name][at, column] for name in CARRIED}, start)

    def set_host_entries(self, data: dict[str, np.ndarray], start: int = 0) -> None:
        """Give rows [start, start + len) the entries of ``data`` (as from
        ``host_entries``): they are appended to the current store."""
        count = np.asarray(data["partner_count"], dtype=np.int32)
        rows = len(count)
        if rows == 0:
            return
        widest = int(count.max())
        if start + rows > self.capacity or widest > self.slots:
            self.reserve(max(self.capacity, start + rows), widest)
        if data["history"].shape[1] != self.history_width:
            raise ValueError(f"history blocks of {data['history'].shape[1]} values, this "
                             f"contact law keeps {self.history_width}")
        store = self.current
        base = store.used
        added = int(count.sum())
        store.reserve_entries(base + added, keep=True)
        for name in CARRIED:
            array = getattr(store, name)
            host = array.numpy()
            host[base:base + added] = data[name]
            write_back(array, host)
        for name, values in (("start", base + row_offsets(count)), ("count", count)):
            array = getattr(store, name)
            host = array.numpy()
            host[start:start + rows] = values
            write_back(array, host)
        store.used = base + added
        self.version += 1

    def keep_rows(self, rows: np.ndarray) -> None:
        """Rows ``rows`` become rows 0 ... len(rows) - 1, in that order, with their entries
        (which stay where they are in the store)."""
        store = self.current
        for name in ("start", "count"):
            array = getattr(store, name)
            host = array.numpy()
            host[:len(rows)] = host[rows]
            write_back(array, host)
        self.version += 1

    def arrays(self) -> list[wp.array]:
        """Every Warp array held (for memory accounting)."""
        out = self.current.arrays() + self.spare.arrays()
        out += [self.build_row, self.build_pid, self.cell_of, self.cell_items, self.visit,
                self.entry_row, self.demand]
        out += [self.incoming_start, self.incoming_count, self.incoming_entry, self.pair_force,
                self.pair_torque_a, self.pair_torque_b, self.pair_value]
        return out + [getattr(self, name) for name in ("cell_count", "cell_start", "cell_cursor")
                      if hasattr(self, name)]
