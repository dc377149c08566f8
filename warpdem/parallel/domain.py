"""Cartesian decomposition of the box over the ranks, halo (ghost) exchange and migration.

Invariants (docs/design.md, docs/parallel.md):
- The box interior is split into ``MPI.Compute_dims(P, 3)`` slabs per axis at fixed fractions of
  the current wall box, so subdomains move with the walls. The owner of a particle is a pure
  function of its position and the box, evaluated identically on every rank.
- At a neighbour-list rebuild, particles that left their subdomain migrate (axis by axis, one
  neighbour hop each) with all their EXCHANGE fields and contact-history slots; then ghosts are
  rebuilt: every row (owned, or ghost received along an earlier axis) within the halo width
  W = 2 R_max + skin of a face is sent to that face's neighbour, x then y then z, so edge and
  corner neighbours arrive without diagonal messages. Send lists are selected before any
  receive of the same axis, so a particle never comes back to its owner.
- Every step only the FORWARD fields of ghosts are refreshed, along the same send lists in the
  same order: through a shared-memory window when every rank is on one node with a core of
  its own, else two messages per decomposed axis (``refresh_ghosts``).

Periodic axes (a periodic cell, warpdem/cell.py): the Cartesian communicator is periodic
there, so the first and last slabs are neighbours (one rank alone is its own neighbour: its
ghosts there are images of its own rows, refreshed by a row-to-row copy); positions are
unwrapped and ownership, migration and the halo use the image position x + k L of each row;
a ghost sent across a periodic face carries k +- 1 on that axis. Every owned row's k is set
afresh from its position at each migration.

Cost per step: 9 floats per ghost, through the window or in 2 messages per decomposed axis
(none on a periodic axis a rank does not share: a copy of 9 floats per image). Failure modes:
a subdomain narrower than W (too many ranks for the sample), or a periodic cell shorter than
2 W (a sphere would meet two images of one neighbour), is a ConfigError-like
``DecompositionError`` raised on every rank at the same rebuild.
"""

import os
import time
from dataclasses import dataclass, field

import numpy as np
import warp as wp
from mpi4py import MPI

from warpdem.cell import wrap_images, wrapped
from warpdem.neighbor.pairs import NeighborList, write_back
from warpdem.parallel.kernels import HALO_FLOATS, copy_halo, record_pack, record_unpack
from warpdem.state import PARTICLE_FIELDS, Particles, Role, grow_capacity
from warpdem.types import Real

EXCHANGE_FIELDS = [n for n, f in PARTICLE_FIELDS.items() if f.role & Role.EXCHANGE]
BORDER_FIELDS = [n for n, f in PARTICLE_FIELDS.items() if f.role & Role.BORDER]
FORWARD_FIELDS = [n for n, f in PARTICLE_FIELDS.items() if f.role & Role.FORWARD]
assert FORWARD_FIELDS == ["position", "velocity", "angular_velocity"], "halo kernels pack these"
SPIN_POLLS = 1000
"""Polls of a counter in the shared window before each further poll yields the core."""
STAGE_COUNTERS = 4
"""int64 slots for a rank's stage counters in the shared window (a refresh has at most three
stages with messages)."""
SUM_COUNTER = STAGE_COUNTERS
"""The slot of a rank's counter of step sums posted (``post_sums``)."""
SUM_WIDTH = 32
"""int64 values in each of a rank's two step-sum buffers in the window."""
SUM_BUFFERS = (slice(SUM_COUNTER + 1, SUM_COUNTER + 1 + SUM_WIDTH),
               slice(SUM_COUNTER + 1 + SUM_WIDTH, SUM_COUNTER + 1 + 2 * SUM_WIDTH))
HEADER = SUM_COUNTER + 1 + 2 * SUM_WIDTH
"""float64 slots before the halo buffers in each rank's part of the shared window: its
counters and its two step-sum buffers (int64)."""


class DecompositionError(RuntimeError):
    """The sample cannot feed this many ranks (a subdomain is narrower than the halo)."""


def node_cores(node: MPI.Comm) -> int:
    """The CPUs the ranks of a node's communicator ``node`` may run on, together (the union
    of their affinities; the CPU count where the platform does not report one). Collective."""
    if hasattr(os, "sched_getaffinity"):
        mine = os.sched_getaffinity(0)
    else:
        mine = set(range(os.cpu_count() or 1))
    return len(set().union(*node.allgather(mine)))


def grid_dims(size: int) -> list[int]:
    """Ranks per axis for ``size`` ranks, longest split on x."""
    return list(MPI.Compute_dims(size, 3))


@dataclass
class HaloLink:
    """One direction of one axis of the ghost refresh to or from another rank: recorded
    launches, buffers and their host views."""

    dest: int
    source: int
    tag: int
    pack: tuple
    """The pack into each of the two send buffers (Replay, warpdem/replay.py), or None when
    nothing is sent."""
    send: tuple
    """The two send buffers, used in turn (``Domain.refresh_ghosts``)."""
    index: wp.array
    """Rows packed (kept alive for the recorded launch)."""
    unpack: tuple
    """The unpack of each receive buffer (Replay), or None when nothing is received."""
    recv: tuple
    """Receive buffers: one for messages, or the source's two send buffers in the node's
    shared window."""
    send_host: tuple
    recv_host: np.ndarray
    sending: list = field(default_factory=lambda: [None, None])
    """Messages: the last send from each buffer, if not yet waited for."""
    ready: np.ndarray | None = None
    """The shared window: the source's stage counters (int64), or None."""


@dataclass
class HaloStage:
    """One stage of the ghost refresh: first one row-to-row copy of the ghosts this rank sent
    itself that image a ghost it received (the links to itself of this and earlier axes that no
    message came between, each ghost copied straight from the row it finally images; images of
    owned rows are read through those rows and need no copy), then the messages of one axis."""

    copy: object
    """Recorded copy launch, or None."""
    copy_rows: tuple
    """The copy's source and target rows (kept alive for the recorded launch)."""
    links: list[HaloLink]


class Domain:
    """The subdomain of this rank and its exchanges.

    Args:
        comm: communicator of the ranks sharing the sample.
        periodic: a periodic cell (all three axes periodic); False: walls.
    """

    def __init__(self, comm: MPI.Comm, periodic: bool = False, native: bool = False,
                 slabs: bool = False):
        self.comm = comm
        self.native = native
        """Whether the halo copies run as native code (warpdem/device.py use_native)."""
        self.dims = [1, 1, comm.size] if slabs else grid_dims(comm.size)
        """Subdomains per axis; ``slabs``: z only (a sheared cell, whose flips change the x
        and y faces but never z's, so a rebuild that flips migrates along z as always:
        docs/periodic.md "The sheared cell")."""
        self.exchange_order = sorted(range(3), key=lambda axis: self.dims[axis] == 1)
        """The axes in the order ghosts are made and refreshed: the split ones first, so the
        images a rank makes of its own rows (across an axis it does not share) are made of
        its ghosts too and never travel to another rank (they are not refreshed there:
        warpdem/cell.py ``resolve_images``)."""
        self.periodic_axes = (0, 1, 2) if periodic else ()
        self._length = np.ones(3)
        """Cell lengths of the last migration [m] (image positions)."""
        self.frame = None
        """A sheared cell's warpdem/cell.py ``CellFrame`` (set at each build): positions are
        then decided in its reference coordinates, the box [lower, upper] handed in is its
        reference box; None: the box itself (walls, the orthogonal cell)."""
        self.cart = comm.Create_cart(self.dims, periods=[periodic] * 3, reorder=False)
        self.coords = self.cart.Get_coords(comm.rank)
        self.neighbours = [self.cart.Shift(axis, 1) for axis in range(3)]  # (lower, upper)
        self.send_lists: list[tuple[int, int, np.ndarray, int, np.ndarray]] = []
        """Per axis and direction: (axis, destination, rows sent, source, rows received)."""
        self._refresh_plan = None
        self._refreshes = 0
        """Refreshes so far (which of the two send buffers a refresh packs)."""
        self._node = comm.Split_type(MPI.COMM_TYPE_SHARED)
        self._own_cores = self._node.size <= node_cores(self._node)
        """Whether this node's ranks may each run on a core of their own."""
        self.shared_window: bool | None = None
        """The ghost refresh through a shared window: None (automatic) when all ranks are on
        one node, each with a core of its own (a rank waiting for another polls); True
        whenever they are on one node; False never (messages). Read when the refresh plan is
        made after each build."""
        self._window = None
        """The ranks' shared window for the ghost refresh (all ranks on one node, CPU)."""
        self._window_doubles = 0
        self._ready = np.zeros(0, dtype=np.int64)
        """This rank's header in the window (empty without it): its stage counters (the
        refresh whose rows it packed), its sum counter and sum buffers."""
        self._headers: list[np.ndarray] = []
        """Every rank's header in the window, by cart rank (this rank's too; all ranks are on
        the node while the window is in use)."""
        self._sums_posted = 0
        """Step sums this rank has posted through the window so far."""
        self.migrated = 0
        """Particles this rank has sent to another owner so far."""
        self.migrated_with_history = 0
        """Of those, particles that carried non-zero contact history."""
        self.ghost_wait = 0.0
        """Seconds the ghost refreshes so far spent waiting for other ranks' rows (and, with
        messages, for this rank's sends to complete)."""

    def close(self) -> None:
        self._complete_sends()
        self._free_window()
        self._node.Free()
        self.cart.Free()

    def _shares_memory(self, device) -> bool:
        """Whether the ghost refresh goes through a shared window: several ranks, all on this
        node, on the CPU, as ``shared_window`` says (collective: the same on every rank)."""
        wanted = self._own_cores if self.shared_window is None else self.shared_window
        local = (wanted and wp.get_device(device).is_cpu
                 and self._node.size == self.comm.size)
        return self.comm.size > 1 and self.comm.allreduce(local, op=MPI.LAND)

    @property
    def window_in_use(self) -> bool:
        """Whether the refresh plan in use goes through the shared window."""
        return self._ready.size > 0

    def _free_window(self) -> None:
        if self._window is not None:
            self._window.Unlock_all()
            self._window.Free()
            self._window = None
            self._window_doubles = 0
            self._headers = []

    def _segment(self, doubles: int) -> np.ndarray:
        """This rank's part of the shared window, at least ``doubles`` float64 after the
        stage counters (collective: a rank that needs more makes every rank allocate anew,
        counters zeroed before any rank reads them)."""
        grow = self.comm.allreduce(HEADER + doubles > self._window_doubles, op=MPI.LOR)
        if grow:
            self._free_window()
            size = grow_capacity(HEADER + doubles, 0)
            self._window = MPI.Win.Allocate_shared(8 * size, 8, comm=self._node)
            self._window.Lock_all(MPI.MODE_NOCHECK)
            self._window_doubles = size
            mine = np.frombuffer(self._window.tomemory(), dtype=np.float64)
            mine[:HEADER].view(np.int64)[:] = 0
            self._headers = [self._segment_of(rank)[:HEADER].view(np.int64)
                             for rank in range(self.cart.size)]
            self._window.Sync()
            self.comm.Barrier()
        return np.frombuffer(self._window.tomemory(), dtype=np.float64)

    @property
    def sums_shared(self) -> bool:
        """Whether the step's sums may go through the shared window (``post_sums``): the
        refresh plan in use does (the same answer on every rank). After a build, until
        ``plan_refresh`` makes the plan (which may allocate the window anew), they may not."""
        return self._refresh_plan is not None and self.window_in_use

    @property
    def sums_posted(self) -> int:
        """Step sums this rank has posted through the window so far."""
        return self._sums_posted

    def post_sums(self, values: np.ndarray) -> None:
        """Post this rank's step sums ``values`` (int64, at most SUM_WIDTH) in the window for
        ``collect_sums``, in the next of its two sum buffers. A buffer is written again two
        posts later, after this rank has collected the next post of every rank, each made
        after that rank collected this one."""
        self._sums_posted += 1
        self._ready[SUM_BUFFERS[self._sums_posted % 2]][:len(values)] = values
        self._window.Sync()
        self._ready[SUM_COUNTER] = self._sums_posted
        self._window.Sync()

    def collect_sums(self, out: np.ndarray, maxed: int = 0) -> None:
        """Wait for every rank's last ``post_sums`` and reduce them into ``out``: the integer
        SUM of each value (two's complement, so any order gives the same bits), except the
        last ``maxed``, whose MAX is taken. O(P) reads on one node, P at most its cores."""
        buffer = SUM_BUFFERS[self._sums_posted % 2]
        count = len(out)
        summed = count - maxed
        first = True
        for header in self._headers:
            self._wait_for(header, SUM_COUNTER, self._sums_posted)
            values = header[buffer][:count]
            if first:
                out[:] = values
                first = False
            else:
                np.add(out[:summed], values[:summed], out=out[:summed])
                if maxed:
                    np.maximum(out[summed:], values[summed:], out=out[summed:])

    def _wait_for(self, counters: np.ndarray, slot: int, number: int) -> None:
        """Wait until another rank's counter ``counters[slot]`` (a stage's refresh, or its sums
        posted) reaches ``number``: polling, and yielding the core after SPIN_POLLS polls, as
        MPI's own wait does (more ranks than cores would otherwise spin through the time
        slices the others need)."""
        polls = 0
        while counters[slot] < number:
            self._window.Sync()
            polls += 1
            if polls > SPIN_POLLS:
                os.sched_yield()
        self._window.Sync()

    def _segment_of(self, rank: int) -> np.ndarray:
        """The shared window's part of cart rank ``rank``."""
        node_rank = MPI.Group.Translate_ranks(self.cart.group, [rank], self._node.group)[0]
        buffer, _ = self._window.Shared_query(node_rank)
        return np.frombuffer(buffer, dtype=np.float64)

    def exchanges(self, axis: int) -> bool:
        """Whether ``axis`` has ghosts and migration (decomposed, or periodic)."""
        return self.dims[axis] > 1 or axis in self.periodic_axes

    def image_position(self, particles: Particles, rows: slice) -> np.ndarray:
        """x + k L of rows (the position itself with walls; in a sheared cell the reference
        coordinates of x + H k)."""
        x = particles.host("position", rows)
        if self.frame is not None:
            return self.frame.reference(x, particles.host("image", rows))
        if not self.periodic_axes:
            return x
        return x + particles.host("image", rows) * self._length

    def owner_coords(self, position: np.ndarray, lower, upper) -> np.ndarray:
        """Cartesian coordinates of the owner of each (unwrapped) position, shape (n, 3)."""
        lower = np.asarray(lower)
        length = np.asarray(upper) - lower
        if self.frame is not None:
            position = self.frame.wrapped_reference(position)
        elif self.periodic_axes:
            position = wrapped(position, lower, upper, self.periodic_axes)
        c = np.floor((position - lower) / length * np.asarray(self.dims)).astype(np.int64)
        return np.clip(c, 0, np.asarray(self.dims) - 1)

    def owns(self, position: np.ndarray, lower, upper) -> np.ndarray:
        """Mask of positions owned by this rank."""
        return np.all(self.owner_coords(position, lower, upper) == np.asarray(self.coords), axis=1)

    def bounds(self, lower, upper) -> tuple[np.ndarray, np.ndarray]:
        """Subdomain of this rank inside the box [lower, upper]."""
        lower = np.asarray(lower, dtype=np.float64)
        length = np.asarray(upper, dtype=np.float64) - lower
        dims = np.asarray(self.dims)
        coords = np.asarray(self.coords)
        return lower + length * coords / dims, lower + length * (coords + 1) / dims

    def check_width(self, lower, upper, halo: float) -> None:
        """Raise DecompositionError on every rank if any subdomain is narrower than ``halo``
        or a periodic cell shorter than twice it."""
        length = np.asarray(upper) - np.asarray(lower)
        width = length / np.asarray(self.dims)
        for axis in self.periodic_axes:
            if length[axis] < 2.0 * halo:
                raise DecompositionError(
                    f"the periodic cell is {length[axis]:.3g} m long on axis {'xyz'[axis]}, "
                    f"shorter than twice the halo {halo:.3g} m (2 R_max + skin): a sphere "
                    f"would meet two images of one neighbour; use more particles")
        for axis in range(3):
            if self.dims[axis] > 1 and width[axis] < halo:
                raise DecompositionError(
                    f"{self.comm.size} ranks split axis {'xyz'[axis]} into {self.dims[axis]} "
                    f"slabs {width[axis]:.3g} m wide, narrower than the halo {halo:.3g} m "
                    f"(2 R_max + skin): use fewer ranks or more particles")

    # ---- migration -------------------------------------------------------------------------

    def migrate(self, particles: Particles, neighbor: NeighborList, lower, upper) -> None:
        """Move owned particles that left this subdomain to their owners, with their history;
        in a periodic cell, then give every owned row its image k (x + k L in the cell).

        Ghost rows are dropped first (they are rebuilt by ``build_ghosts``).
        """
        particles.ghost_count = 0
        self._length = np.asarray(upper, dtype=np.float64) - np.asarray(lower, dtype=np.float64)
        sub_lower, sub_upper = self.bounds(lower, upper)
        for axis in range(3):
            if self.dims[axis] == 1:
                continue
            owned = particles.owned_count
            position = particles.host("position", slice(0, owned))
            target = self.owner_coords(position, lower, upper)[:, axis]
            mine = self.coords[axis]
            if axis in self.periodic_axes:
                # one hop, through the face the row's image position (of the last build)
                # crossed: across a periodic face the coordinates wrap
                x = self.image_position(particles, slice(0, owned))[:, axis]
                centre = 0.5 * (sub_lower[axis] + sub_upper[axis])
                go_down = np.nonzero((target != mine) & (x < centre))[0]
                go_up = np.nonzero((target != mine) & (x >= centre))[0]
            else:
                go_down = np.nonzero(target < mine)[0]
                go_up = np.nonzero(target > mine)[0]
            stay = np.nonzero(target == mine)[0]
            lower_rank, upper_rank = self.neighbours[axis]
            if (len(go_down) and lower_rank < 0) or (len(go_up) and upper_rank < 0):
                raise RuntimeError("particle left the box")
            packets = []
            arrived = []
            for rows, send_rank, recv_rank in ((go_down, lower_rank, upper_rank),
                                               (go_up, upper_rank, lower_rank)):
                # the counts first: a packet goes only where rows leave (most rebuilds move none)
                coming = self._sendrecv_count(len(rows), send_rank, recv_rank)
                packet = self._pack(particles, neighbor, rows) if len(rows) else None
                if packet is not None or coming:
                    got = self.cart.sendrecv(
                        packet, dest=send_rank if packet is not None else MPI.PROC_NULL,
                        source=recv_rank if coming else MPI.PROC_NULL)
                    if coming:
                        arrived.append(got)
                if packet is not None:
                    packets.append(packet)
            self.migrated += len(go_down) + len(go_up)
            for packet in packets:
                # the rows that carry a non-zero history block
                row_of = np.repeat(np.arange(len(packet["pid"])), packet["partner_count"])
                loaded = np.abs(packet["history"]).max(axis=1, initial=0.0) > 0.0
                self.migrated_with_history += len(np.unique(row_of[loaded]))
            if len(stay) == owned and not any(len(p["pid"]) for p in arrived):
                continue
            # the rows that stay move up in order, their list entries where they are; the
            # arrivals follow them
            count = len(stay) + sum(len(p["pid"]) for p in arrived)
            particles.reserve(count)
            neighbor.reserve(particles.capacity, neighbor.slots)
            for name in EXCHANGE_FIELDS:
                particles.set_rows(name, particles.host(name)[stay])
            neighbor.keep_rows(stay)
            start = len(stay)
            for packet in arrived:
                self._unpack(particles, neighbor, packet, start)
                start += len(packet["pid"])
            particles.owned_count = count
        if self.periodic_axes:
            position = particles.host("position", slice(0, particles.owned_count))
            particles.set_rows("image", self.frame.images(position) if self.frame is not None
                               else wrap_images(position, lower, upper, self.periodic_axes))

    def _sendrecv_count(self, count: int, dest: int, source: int) -> int:
        """Send ``count`` to ``dest`` and receive the count ``source`` sends (0 from none)."""
        got = np.zeros(1, dtype=np.int64)
        self.cart.Sendrecv(np.array([count], dtype=np.int64),
                           dest=dest if dest >= 0 else MPI.PROC_NULL, recvbuf=got,
                           source=source if source >= 0 else MPI.PROC_NULL)
        return int(got[0])

    @staticmethod
    def _pack(particles: Particles, neighbor: NeighborList, rows: np.ndarray) -> dict:
        packet = {name: particles.host(name)[rows].copy() for name in EXCHANGE_FIELDS}
        packet.update(neighbor.host_entries(rows))
        return packet

    @staticmethod
    def _unpack(particles: Particles, neighbor: NeighborList, packet: dict, start: int) -> None:
        for name in EXCHANGE_FIELDS:
            particles.set_rows(name, packet[name], start)
        neighbor.set_host_entries({k: v for k, v in packet.items()
                                   if k not in EXCHANGE_FIELDS}, start)

    # ---- ghosts ------------------------------------------------------------------------------

    def build_ghosts(self, particles: Particles, neighbor: NeighborList, lower, upper,
                     halo: float) -> None:
        """Create ghost rows: every row within ``halo`` of a face goes to that face's neighbour,
        with its BORDER fields and its contact-history slots (a ghost's slots hold the history
        of its pairs with higher-pid particles, which this rank then evaluates too); across a
        periodic face its image k moves by one cell (+1 sent down, -1 sent up). A ghost sent
        to this rank itself (a periodic axis it does not share) is an image of a sphere it
        owns: its ``self_row`` names that sphere's row (-1 on every other row)."""
        self.send_lists = []
        self._complete_sends()
        self._refresh_plan = None
        particles.ghost_count = 0
        owned = particles.owned_count
        particles.set_rows("self_row", np.full(owned, -1, dtype=np.int32))
        me = self.cart.Get_rank()
        sub_lower, sub_upper = self.bounds(lower, upper)
        last = np.asarray(self.dims) - 1
        for axis in self.exchange_order:
            if not self.exchanges(axis):
                continue
            lower_rank, upper_rank = self.neighbours[axis]
            total = particles.total_count
            x = self.image_position(particles, slice(0, total))[:, axis]
            to_lower = np.nonzero(x < sub_lower[axis] + halo)[0] if lower_rank >= 0 else \
                np.zeros(0, np.int64)
            to_upper = np.nonzero(x > sub_upper[axis] - halo)[0] if upper_rank >= 0 else \
                np.zeros(0, np.int64)
            crossing = {"down": self.coords[axis] == 0, "up": self.coords[axis] == last[axis]}
            for rows, dest, source, way in ((to_lower, lower_rank, upper_rank, "down"),
                                            (to_upper, upper_rank, lower_rank, "up")):
                packet = None
                # the owned sphere each sent row is or images (-1: a ghost of another rank's)
                sphere = np.where(rows < owned, rows,
                                  particles.host("self_row")[rows]).astype(np.int32)
                if dest >= 0:
                    packet = {name: particles.host(name)[rows].copy() for name in BORDER_FIELDS}
                    # an image's history is its sphere's; sent to this rank itself, an image of
                    # an owned sphere lists nothing (it is forwarded from the sphere's row)
                    history_rows = np.where(sphere >= 0, -1 if dest == me else sphere, rows)
                    packet["slots"] = neighbor.host_entries(history_rows)
                    if crossing[way] and axis in self.periodic_axes:
                        packet["image"][:, axis] += 1 if way == "down" else -1
                if dest == me:
                    got = packet  # source is then this rank too
                else:
                    got = self.cart.sendrecv(packet, dest=dest if dest >= 0 else MPI.PROC_NULL,
                                             source=source if source >= 0 else MPI.PROC_NULL)
                start = particles.total_count
                count = len(got["pid"]) if got is not None else 0
                if count:
                    particles.reserve(start + count)
                    neighbor.reserve(particles.capacity, neighbor.slots)
                    for name in BORDER_FIELDS:
                        particles.set_rows(name, got[name], start)
                    # the received row q is the sent row rows[q] when the source is this rank
                    images_of = sphere if source == me else np.full(count, -1, dtype=np.int32)
                    particles.set_rows("self_row", images_of, start)
                    neighbor.set_host_entries(got["slots"], start)
                    particles.ghost_count += count
                self.send_lists.append((axis, dest, rows, source,
                                        np.arange(start, start + count)))

    def _complete_sends(self) -> None:
        """Wait for the sends of the refresh plan in use (before it is dropped)."""
        for stage in self._refresh_plan or []:
            for link in stage.links:
                MPI.Request.Waitall([r for r in link.sending if r is not None])
                link.sending = [None, None]

    def _record_refresh(self, particles: Particles) -> list[HaloStage]:
        """The refresh plan (made once per build, on every rank at the same refresh): per axis
        with messages one stage, its copies and those of earlier axes without messages first;
        then a last stage for the copies after the last message. Through the shared window,
        each link's two send buffers lie in this rank's part of it, after the stage counters,
        and its receive buffers are the source's send buffers for this rank (their offsets
        exchanged once per plan)."""
        device = particles.device
        me = self.cart.Get_rank()
        forward = [particles.position, particles.velocity, particles.angular_velocity]
        # the row each ghost copied on this rank finally images (itself for the other rows)
        root = np.arange(particles.total_count, dtype=np.int32)
        copies: list[np.ndarray] = []
        stages: list[HaloStage] = []
        shared = self._shares_memory(device)
        # the links per axis: (destination, rows sent, source, rows received)
        axes = list(dict.fromkeys(entry[0] for entry in self.send_lists))  # the build's order
        linked = {axis: [] for axis in axes}
        for entry_axis, dest, rows, source, recv_rows in self.send_lists:
            if dest == me and source == me:
                root[recv_rows] = root[rows]
                # an image of an owned sphere is read through that sphere's row: the build
                # points its entries there (warpdem/cell.py resolve_images): no copy
                imaged = np.asarray(recv_rows, dtype=np.int32)
                imaged = imaged[root[imaged] >= particles.owned_count]
                linked[entry_axis].append(imaged if len(imaged) else None)
            else:
                linked[entry_axis].append((dest, rows, source, recv_rows))
        mine = None
        self._ready = np.zeros(0, dtype=np.int64)
        if shared:
            sent = [len(link[1]) for axis in axes for link in linked[axis]
                    if isinstance(link, tuple)]
            mine = self._segment(2 * HALO_FLOATS * sum(sent))
            self._ready = mine[:HEADER].view(np.int64)
        offset = HEADER

        def stage(links: list[HaloLink]) -> None:
            copy, rows = None, ()
            if copies:
                target = np.concatenate(copies)
                rows = (wp.array(root[target], dtype=wp.int32, device=device),
                        wp.array(target, dtype=wp.int32, device=device))
                copy = wp.launch(copy_halo, dim=len(target), inputs=list(rows), outputs=forward,
                                 device=device, record_cmd=True)
                copies.clear()
            if copy is not None or links:
                stages.append(HaloStage(copy=copy, copy_rows=rows, links=links))

        def buffers(segment: np.ndarray, start: int, count: int) -> tuple:
            """The two buffers of ``count`` rows at ``start`` of a window segment."""
            if count == 0:
                return tuple(wp.zeros((0, HALO_FLOATS), dtype=Real, device=device)
                             for _ in range(2))
            views = (segment[start:start + HALO_FLOATS * count],
                     segment[start + HALO_FLOATS * count:start + 2 * HALO_FLOATS * count])
            return tuple(wp.array(ptr=view.ctypes.data, dtype=Real, shape=(count, HALO_FLOATS),
                                  device=device, copy=False) for view in views)

        for axis in axes:
            links = []
            for link in linked[axis]:
                if not isinstance(link, tuple):
                    if link is not None:
                        copies.append(link)
                    continue
                dest, rows, source, recv_rows = link
                # rows of one entry travel one way (down, then up, per axis): tag = that way
                tag = len(links)
                index = wp.array(np.asarray(rows, dtype=np.int32), dtype=wp.int32,
                                 device=device)
                first = int(recv_rows[0]) if len(recv_rows) else 0
                ready = None
                if shared:
                    send = buffers(mine, offset, len(rows))
                    theirs = self.cart.sendrecv(offset, dest=dest, sendtag=tag, source=source,
                                                recvtag=tag)
                    offset += 2 * HALO_FLOATS * len(rows)
                    recv = ()
                    if source >= 0:
                        segment = self._segment_of(source)
                        ready = self._headers[source]
                        recv = buffers(segment, theirs, len(recv_rows))
                else:
                    send = tuple(wp.zeros((len(rows), HALO_FLOATS), dtype=Real, device=device)
                                 for _ in range(2))
                    recv = (wp.zeros((len(recv_rows), HALO_FLOATS), dtype=Real, device=device),)
                pack = (tuple(record_pack(index, forward, buffer, self.native)
                              for buffer in send) if len(rows) else None)
                unpack = (tuple(record_unpack(buffer, first, forward, self.native)
                                for buffer in recv) if len(recv_rows) else None)
                links.append(HaloLink(
                    dest=dest, source=source, tag=tag, pack=pack,
                    send=send, index=index, unpack=unpack,
                    recv=recv, send_host=() if shared else tuple(b.numpy() for b in send),
                    recv_host=None if shared else recv[0].numpy(), ready=ready))
            if links:
                stage(links)
        stage([])
        return stages

    def plan_refresh(self, particles: Particles) -> None:
        """Make the refresh plan of the ghosts of the last build, unless made (collective:
        it may allocate the shared window anew, so never while step sums are posted and not
        collected)."""
        if self._refresh_plan is None:
            self._refresh_plan = self._record_refresh(particles)

    def refresh_ghosts(self, particles: Particles) -> None:
        """Copy the FORWARD fields of every ghost from its owner (same order as the build): per
        axis, pack kernels, both directions' rows (9 floats each) on their way together, then
        unpack kernels; the next axis forwards what this one received. The ghosts a rank
        sends itself are copied row to row, no message (the same values arrive), in one
        launch per run of axes without messages; those that image an owned sphere are not
        copied at all (the contact kernels read that sphere's row).

        Each link packs into its two send buffers in turn (refresh n into buffer n mod 2).
        Through the shared window (``shared_window``), the buffers lie in it: a rank
        packs, then sets its stage counter to n; the other rank waits for that counter and
        unpacks straight from the buffer. A buffer is packed again two refreshes later,
        after the other rank has sent its next rows, which it does only after it unpacked
        this one. Otherwise the rows go as messages: a refresh waits for its receives only,
        and a send completes before its buffer is packed again (waiting for it at once would
        also wait for the other rank to reach its receive)."""
        self.plan_refresh(particles)
        self._refreshes += 1
        refresh = self._refreshes
        turn = refresh % 2
        window = self._window if self.window_in_use else None
        stage_number = 0
        for stage in self._refresh_plan:
            if stage.copy is not None:
                stage.copy.launch()
            messages = stage.links
            if not messages:
                continue
            if window is not None:
                for link in messages:
                    if link.pack is not None:
                        link.pack[turn].launch()
                window.Sync()
                self._ready[stage_number] = refresh
                window.Sync()
                for link in messages:
                    if link.unpack is not None:
                        tick = time.perf_counter()
                        self._wait_for(link.ready, stage_number, refresh)
                        self.ghost_wait += time.perf_counter() - tick
                        link.unpack[turn].launch()
                stage_number += 1
                continue
            requests = [self.cart.Irecv(link.recv_host, source=link.source, tag=link.tag)
                        for link in messages if link.source >= 0]
            for link in messages:
                if link.sending[turn] is not None:
                    tick = time.perf_counter()
                    link.sending[turn].Wait()
                    self.ghost_wait += time.perf_counter() - tick
                if link.pack is not None:
                    link.pack[turn].launch()
                if link.dest >= 0:
                    buffer = link.send[turn]
                    host = link.send_host[turn] if buffer.device.is_cpu else buffer.numpy()
                    link.sending[turn] = self.cart.Isend(host, dest=link.dest, tag=link.tag)
            tick = time.perf_counter()
            MPI.Request.Waitall(requests)
            self.ghost_wait += time.perf_counter() - tick
            for link in messages:
                if link.unpack is not None:
                    write_back(link.recv[0], link.recv_host)
                    link.unpack[0].launch()
