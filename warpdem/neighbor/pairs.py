"""Verlet neighbour list with per-particle, pid-keyed contact-history slots.

Invariants:
- Half list: row i (owned or ghost) lists every row j of higher pid with
  |x_j - x_i| < R_i + R_j + skin at build time, in ascending partner pid, if i or j is owned;
  so every pair touching an owned particle before the next rebuild is listed once, provided
  the largest displacement plus the largest radius growth since the build stays below skin / 2.
- History (shear force, rolling and twisting moments, last normal) of a pair lives in the slot
  of its lower-pid particle; ghost rows receive their owner's slots when they are created; a
  rebuild carries history over by partner pid, so rebuild timing never changes results.
- ``visit`` lists the rows in ascending pid: the force kernel walks pairs in that order.
- Slots never truncate silently: the build kernel counts past capacity; the host takes the
  largest demand over all ranks, grows every rank's slots together (keeping history) and redoes
  the build.

Cost: one counting sort of all rows into cells, then 27 cells per owned row.
"""

import logging

import numpy as np
import warp as wp
from mpi4py import MPI

from warpdem.neighbor import kernels
from warpdem.state import Particles, grow_capacity
from warpdem.types import Real, Vec3

log = logging.getLogger(__name__)

HISTORY_FIELDS = {
    "partner_pid": wp.int64,
    "shear": Vec3,
    "rolling": Vec3,
    "twisting": Real,
    "contact_normal": Vec3,
}
"""Per-slot arrays that carry contact history (they move with a migrating particle)."""


def write_back(array: wp.array, host: np.ndarray) -> None:
    """Make host edits of ``array.numpy()`` effective: a view on the CPU, a copy elsewhere."""
    if not array.device.is_cpu:
        array.assign(host)


class NeighborList:
    """Verlet list of the owned rows of one rank.

    Args:
        comm: communicator over which slot growth is agreed.
        capacity: particle rows to allocate for.
        slots: initial slots per particle.
        skin: Verlet skin [m].
        device: Warp device.
    """

    def __init__(self, comm: MPI.Comm, capacity: int, slots: int, skin: float, device: str):
        self.comm = comm
        self.device = device
        self.skin = float(skin)
        self.slots = max(1, int(slots))
        self.capacity = 0
        self.cell_capacity = 0
        self.builds = 0
        self.regrows = 0
        self.current: dict[str, wp.array] = {}
        self.spare: dict[str, wp.array] = {}
        self.partner_row = None
        self.partner_count = None
        self.old_count = None
        self.demand = wp.zeros(1, dtype=wp.int32, device=device)
        self.visit = wp.zeros(0, dtype=wp.int32, device=device)
        self.reserve(capacity, self.slots)

    def _allocate(self, capacity: int, slots: int) -> dict[str, wp.array]:
        return {
            name: wp.zeros((capacity, slots), dtype=dtype, device=self.device)
            for name, dtype in HISTORY_FIELDS.items()
        }

    def reserve(self, capacity: int, slots: int) -> None:
        """Grow rows and/or slots, keeping the history in use."""
        if capacity <= self.capacity and slots <= self.slots and self.current:
            return
        new_capacity = max(capacity, self.capacity)
        if new_capacity > self.capacity:
            new_capacity = grow_capacity(new_capacity, self.capacity)
        new_slots = max(slots, self.slots)
        current = self._allocate(new_capacity, new_slots)
        if self.current:
            rows = min(self.capacity, new_capacity)
            for name, array in self.current.items():
                host = current[name].numpy()
                host[:rows, : self.slots] = array.numpy()[:rows]
                write_back(current[name], host)
        counts = wp.zeros(new_capacity, dtype=wp.int32, device=self.device)
        old_counts = wp.zeros(new_capacity, dtype=wp.int32, device=self.device)
        if self.partner_count is not None:
            wp.copy(counts, self.partner_count, count=self.capacity)
            wp.copy(old_counts, self.old_count, count=self.capacity)
        self.current = current
        self.spare = self._allocate(new_capacity, new_slots)
        self.partner_row = wp.full((new_capacity, new_slots), -1, dtype=wp.int32,
                                   device=self.device)
        self.partner_count = counts
        self.old_count = old_counts
        self.cell_of = wp.zeros(new_capacity, dtype=wp.int32, device=self.device)
        self.cell_items = wp.zeros(new_capacity, dtype=wp.int32, device=self.device)
        self.capacity = new_capacity
        self.slots = new_slots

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

    def build(self, particles: Particles, lower: np.ndarray, upper: np.ndarray, r_max: float):
        """Rebuild the half lists of every row in use; grows slots on overflow.

        ``lower``/``upper`` bound the rows (subdomain plus halo); rows outside are clamped into
        edge cells, which keeps the search complete.
        """
        total = particles.total_count
        owned = particles.owned_count
        self.reserve(particles.capacity, self.slots)
        grid = self.make_grid(lower, upper, 2.0 * r_max + self.skin)
        cells = grid.nx * grid.ny * grid.nz
        self._reserve_cells(cells)
        wp.copy(self.old_count, self.partner_count)
        while True:
            # binning is redone after a regrowth, which reallocates the per-row arrays
            self.cell_count.zero_()
            self.cell_cursor.zero_()
            wp.launch(kernels.count_cells, dim=total, inputs=[particles.position, grid],
                      outputs=[self.cell_of, self.cell_count], device=self.device)
            wp.utils.array_scan(self.cell_count, self.cell_start, inclusive=False)
            wp.launch(kernels.fill_cells, dim=total, inputs=[self.cell_of, self.cell_start],
                      outputs=[self.cell_cursor, self.cell_items], device=self.device)
            self.demand.zero_()
            old = self.current
            new = self.spare
            wp.launch(
                kernels.build_verlet_list,
                dim=total,
                inputs=[
                    particles.position, particles.radius, particles.pid, self.cell_of,
                    self.cell_start, self.cell_count, self.cell_items, grid, Real(self.skin),
                    owned, old["partner_pid"], self.old_count, old["shear"], old["rolling"],
                    old["twisting"], old["contact_normal"],
                ],
                outputs=[
                    self.partner_row, new["partner_pid"], self.partner_count, new["shear"],
                    new["rolling"], new["twisting"], new["contact_normal"], self.demand,
                ],
                device=self.device,
            )
            demand = self.comm.allreduce(int(self.demand.numpy()[0]), op=MPI.MAX)
            if demand <= self.slots:
                break
            new_slots = grow_capacity(demand, self.slots)
            log.info("contact slots per particle %d -> %d", self.slots, new_slots)
            self.regrows += 1
            self.reserve(self.capacity, new_slots)
        self.current, self.spare = new, old
        order = np.argsort(particles.host("pid"), kind="stable").astype(np.int32)
        self.visit = wp.array(order, dtype=wp.int32, device=self.device)
        self.builds += 1

    def history(self, name: str) -> wp.array:
        """Current per-slot history array ``name`` of HISTORY_FIELDS."""
        return self.current[name]

    def host_rows(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """Copies of the slot rows ``rows`` (count and history), for migration."""
        out = {name: array.numpy()[rows].copy() for name, array in self.current.items()}
        out["partner_count"] = self.partner_count.numpy()[rows].copy()
        return out

    def set_host_rows(self, data: dict[str, np.ndarray], start: int = 0) -> None:
        """Write slot rows (as from ``host_rows``) at rows [start, start + len)."""
        count = len(data["partner_count"])
        if count == 0:
            return
        stop = start + count
        width = data["partner_pid"].shape[1]
        if width > self.slots:
            self.reserve(self.capacity, width)
        for name, array in self.current.items():
            host = array.numpy()
            host[start:stop] = 0
            host[start:stop, :width] = data[name]
            write_back(array, host)
        host = self.partner_count.numpy()
        host[start:stop] = data["partner_count"]
        write_back(self.partner_count, host)
