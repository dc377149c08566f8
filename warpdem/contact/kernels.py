"""Contact force kernels of a declared law (warpdem/contact/model.py), built once per law, and
their launchers: sphere-sphere pairs from half lists and sphere-wall contacts (six frictionless
axis-aligned planes), with exact wall sums.

Row a's pairs are the entries [row_start[a], row_start[a] + partner_count[a]) of the flat
pair arrays (compressed rows, laid out in visit order by the neighbour build); each entry has a
history block (the law's ``history_type``), which only the law reads.

Each pair is evaluated once per rank, in canonical orientation (a = lower pid, whose row holds
the pair), so two ranks sharing a pair across a boundary compute bit-identical values. Every
particle must receive its pair forces in ascending partner pid, then its wall forces, whatever
the decomposition. Two ways give exactly that sum:

- scatter (``scatter`` then ``scatter_walls``, the CPU default): the threads walk the entries
  in the stored order (rows in ascending pid, each row's partners in ascending pid;
  ENTRIES_PER_THREAD consecutive entries each) and add each pair's forces to both particles
  at once; then each owned row gets its wall forces (no later row lists it: every row lists
  higher pids only). A CPU launch runs serially in thread order, so the adds happen in that
  order. (wp.atomic_add is a plain add on the CPU; on a GPU it keeps the launch correct but
  the order, and so the last bits, would then depend on thread timing.) The steps of a
  periodic cell that take its stiffness sums, summed per row before rounding, walk the rows
  instead (``scatter_rows``, the same adds). A law with a ``native_scatter`` (both spring
  laws, warpdem/contact/spring_walk.py) runs that walk in the scatter's place on the CPU
  (``scatter_native``, with walls and in a cell): the same values, adds and sums, four
  touching entries at a time; on the cell's stiffness steps it walks the entries too and
  sums each row's terms in the row's order, which ``add_stiffness_rows`` then rounds.
  Its ``native_walls`` (the spring laws' too) runs the wall pass in ``scatter_walls``' place
  (``scatter_walls_native``): the same adds and sums, in plain C.
- gather (``pair_forces`` then ``gather_forces``, the default on other devices): the first
  kernel stores each pair's force and both torques per entry, the second sums, for each
  particle, its incoming entries (rows of lower-pid partners, ascending) and then its own row
  and walls, in one thread per particle: deterministic on any device, and bit-identical to
  the scatter on the CPU (same additions in the same order; tested).

In a periodic cell (warpdem/cell.py) the branch vector of a pair adds the image offset
(k_b - k_a) L (the entry's packed image difference, ``entry_image`` of the neighbour list; a
partner that images a sphere owned here is that sphere's row) and b's velocity the cell's
affine part D d; the owned row of each pair's
lower-pid sphere adds, for a pair through a face, its f_b (x) (k_b - k_a) L to the cell sums
(the rest of the contact stress is summed per sphere by the leapfrog kernel) and, in the
kernels generated for the steps that take them, its stiffness terms and touching count. The
kernels are generated for one boundary (``kernels_for``): the walled ones contain none of
this.
"""

import dataclasses
from dataclasses import dataclass

import warp as wp

from warpdem.cell import (SAME_IMAGE, Cell, add_moment, add_row_stiffness, affine_shear,
                          image_shift, pair_axis_stiffness, sheared_shift)
from warpdem.contact.laws import wall_overlap
from warpdem.contact.model import ContactLaw, PairResult
from warpdem.simd import require_contiguous
from warpdem.types import Real, Vec3
from warpdem.walls.layout import WALLS


WALL_COUNT = wp.constant(WALLS)
"""The walls (warpdem/walls/layout.py), for the kernels."""
ENTRIES_PER_THREAD = wp.constant(64)
"""Consecutive entries one thread of the scatter kernel walks (the CPU runs its threads in
order, so any count gives the same adds; 32-256 were about equally fast: docs/performance.md
"Branches")."""


WALL_ROWS_PER_THREAD = wp.constant(1024)
"""Consecutive owned rows one thread of a native wall pass takes (the CPU runs the threads
in order, so any count gives the same adds)."""


@dataclass(frozen=True)
class LawKernels:
    """The kernels of one law (see ``kernels_for``)."""

    stiffness_sums: bool
    """A cell's kernels that also take the stiffness sums (the Warp scatter then walks rows;
    the native walk sums per row as it walks the entries)."""
    scatter: wp.Kernel
    scatter_native: wp.Kernel | None
    """The law's ``native_scatter`` in ``scatter``'s place (the same bits; CPU)."""
    scatter_walls: wp.Kernel
    scatter_walls_native: wp.Kernel | None
    """The law's ``native_walls`` in ``scatter_walls``' place (the same bits; CPU, walls)."""
    scatter_rows: wp.Kernel
    pair_forces: wp.Kernel
    gather_forces: wp.Kernel
    measure_contacts: wp.Kernel
    measure_pairs: wp.Kernel
    entry_forces: wp.Kernel
    wall_branch_forces: wp.Kernel


_BUILT: dict[tuple[str, bool, bool, bool], LawKernels] = {}


def kernels_for(law: ContactLaw, periodic: bool, cell_stiffness: bool = False,
                native: bool = False, sheared: bool = False) -> LawKernels:
    """The kernels of ``law`` for a periodic cell or for walls (built on first use; one Warp
    module each). The boundary is fixed when the kernels are generated (``wp.static``), so
    the walled kernels carry no image, affine or stress-sum code and the cell's no tests.
    ``cell_stiffness``: a cell's contact kernels that also sum the stiffness terms and the
    touching pairs (cell sums 6-9, the steps that take them, warpdem/cell.py); the others
    carry none of that code, which slowed their loop even where it did not run. Without
    ``native`` (warpdem/device.py use_native) the law's native walk and wall pass are left
    out (``scatter_native``, ``scatter_walls_native`` None: the Warp kernels run).
    ``sheared``: a sheared cell's kernels (warpdem/cell.py ``sheared_shift``, ``affine_shear``:
    the image offsets H k and the off-diagonal affine velocity), the orthogonal cell's bits
    at zero tilt."""
    key = (law.name, bool(periodic), bool(periodic and cell_stiffness),
           bool(periodic and sheared))
    if key not in _BUILT:
        _BUILT[key] = _build(law, *key[1:])
    if not native:
        return dataclasses.replace(_BUILT[key], scatter_native=None, scatter_walls_native=None)
    return _BUILT[key]


@wp.func
def wall_side(w: int) -> Real:
    """+1 for the lower wall of an axis (walls 0, 2, 4: normal +axis), -1 for the upper."""
    if w % 2 == 0:
        return Real(1.0)
    return Real(-1.0)


@wp.func
def wall_plane(w: int, wall_lo: Vec3, wall_hi: Vec3) -> Real:
    """Coordinate [m] of wall w = 0..5 (x-, x+, y-, y+, z-, z+) on its axis."""
    if w % 2 == 0:
        return wall_lo[w // 2]
    return wall_hi[w // 2]


def _build(law: ContactLaw, periodic: bool,  # noqa: C901 (one closure per kernel)
           stiffness_sums: bool, sheared: bool) -> LawKernels:
    Params = law.params_type
    History = law.history_type
    pair_law, forces_law, wall_law = law.pair, law.forces, law.wall

    @wp.func
    def wall_forces(x: Vec3, r: Real, params: Params, wall_lo: Vec3, wall_hi: Vec3,
                    force_resolution: Real, stiffness_resolution: Real, force: Vec3,
                    wall_sum: wp.array(dtype=wp.int64)) -> Vec3:
        """``force`` plus the pushes of the walls 0..5 = x-, x+, y-, y+, z-, z+ (frictionless
        planes, the law's wall force) on a sphere; adds each wall's force, stiffness and
        contact count to the fixed-point sums (integer adds: exact and order-free). A
        periodic cell has no walls: ``force`` unchanged."""
        if wp.static(periodic):
            return force
        # most spheres touch no wall: wall w's overlap r - g_w (g_w the rounded gap x - lo or
        # hi - x) is positive exactly when r > g_w, so none touches when r <= every gap
        if wp.min(wp.min(x - wall_lo), wp.min(wall_hi - x)) >= r:
            return force
        out = force
        for w in range(WALL_COUNT):
            axis = w // 2
            side = wall_side(w)
            u = wall_overlap(x[axis], r, wall_plane(w, wall_lo, wall_hi), side)
            if u > Real(0.0):
                contact = wall_law(r, u, params)
                fw = contact[0]
                push = Vec3(Real(0.0), Real(0.0), Real(0.0))
                push[axis] = side * fw
                out = out + push
                # warpdem/walls/layout.py: forces, stiffnesses, contacts
                wp.atomic_add(wall_sum, w, wp.int64(wp.round(fw / force_resolution)))
                wp.atomic_add(wall_sum, WALL_COUNT + w,
                              wp.int64(wp.round(contact[1] / stiffness_resolution)))
                wp.atomic_add(wall_sum, 2 * WALL_COUNT + w, wp.int64(1))
        return out

    @wp.kernel(enable_backward=False, module="unique")
    def wall_branch_forces(position: wp.array(dtype=Vec3), radius: wp.array(dtype=Real),
                           params: Params, wall_lo: Vec3, wall_hi: Vec3,
                           out: wp.array(dtype=Vec3)):
        """Per row, the sum over its wall contacts of the force on the wall times the
        distance from the centre to the wall plane, on the wall's axis [N m]: the
        sphere-wall contacts' part of the Love-Weber stress (warpdem/diagnostics.py)."""
        i = wp.tid()
        x = position[i]
        r = radius[i]
        total = Vec3(Real(0.0), Real(0.0), Real(0.0))
        for w in range(6):
            axis = w // 2
            u = wall_overlap(x[axis], r, wall_plane(w, wall_lo, wall_hi), wall_side(w))
            if u > Real(0.0):
                total[axis] = total[axis] + wall_law(r, u, params)[0] * (r - u)
        out[i] = total

    @wp.func
    def entry_code(k: int, entry_image: wp.array(dtype=wp.int32)) -> int:
        """Entry k's packed image difference k_b - k_a (from the build,
        warpdem/neighbor/pairs.py); SAME_IMAGE with walls."""
        if wp.static(periodic):
            return entry_image[k]
        return SAME_IMAGE

    @wp.func
    def face_offset(code: int, cell: Cell) -> Vec3:
        """The image offset of a pair through a face: (k_b - k_a) L, or H (k_b - k_a) in a
        sheared cell (warpdem/cell.py)."""
        if wp.static(sheared):
            return sheared_shift(code, cell.motion[0], cell.motion[3])
        return image_shift(code, cell.motion[0])

    @wp.func
    def to_image(d: Vec3, code: int, cell: Cell) -> Vec3:
        """d = x_b - x_a plus the image offset (k_b - k_a) L of a pair through a face (code
        not SAME_IMAGE), d itself otherwise: no zero offset is added (that add would change
        no value, only a -0.0 into +0.0, yet it slowed the cell's contact kernel:
        docs/performance.md "The cell's sums")."""
        if wp.static(periodic):
            if code != SAME_IMAGE:
                return d + face_offset(code, cell)
        return d

    @wp.func
    def add_face_moment(cell: Cell, force_b: Vec3, code: int,
                        cell_sum: wp.array(dtype=wp.int64)):
        """A pair through a face (image code not SAME_IMAGE): its f_b (x) (k_b - k_a) L, the
        part of the contact stress the spheres' sums leave out (warpdem/cell.py)."""
        if code != SAME_IMAGE:
            add_moment(cell, force_b, face_offset(code, cell), cell_sum)

    @wp.func
    def branch(a: int, b: int, k: int, position: wp.array(dtype=Vec3),
               entry_image: wp.array(dtype=wp.int32), cell: Cell) -> Vec3:
        """The branch vector from a's centre to that of its partner b in entry k (b's image in
        a periodic cell) [m]."""
        return to_image(position[b] - position[a], entry_code(k, entry_image), cell)

    @wp.func
    def evaluate(a: int, b: int, k: int, d: Vec3, v_a: Vec3,
                 velocity: wp.array(dtype=Vec3), angular_velocity: wp.array(dtype=Vec3),
                 radius: wp.array(dtype=Real), params: Params, cell: Cell,
                 history: wp.array(dtype=History)) -> PairResult:
        """The law's pair of entry k of row a with branch vector d (b's velocity plus the
        cell's affine part D d in a periodic cell, and in a sheared one the off-diagonal part of
        the velocity gradient times d)."""
        v_b = velocity[b]
        if wp.static(periodic):
            v_b = v_b + wp.cw_mul(cell.motion[1], d)
        if wp.static(sheared):
            v_b = v_b + affine_shear(cell.motion[4], d)
        return pair_law(a, b, k, d, v_a, v_b, angular_velocity, radius, params, history)

    @wp.func
    def scatter_pair(a: int, b: int, pair: PairResult, code: int, stress_sums: bool,
                     cell: Cell, force: wp.array(dtype=Vec3), torque: wp.array(dtype=Vec3),
                     cell_sum: wp.array(dtype=wp.int64)):
        """A touching pair's forces and torques added to a and b (plain adds on the CPU), and
        in a cell its face moment (an owned row's pair: ``stress_sums``)."""
        if pair.touching == 1:
            wp.atomic_add(force, a, -pair.force)
            wp.atomic_add(torque, a, pair.torque_a)
            wp.atomic_add(force, b, pair.force)
            wp.atomic_add(torque, b, pair.torque_b)
            if stress_sums:
                add_face_moment(cell, pair.force, code, cell_sum)

    @wp.kernel(enable_backward=False, module="unique")
    def scatter(entry_row: wp.array(dtype=wp.int32), position: wp.array(dtype=Vec3),
                velocity: wp.array(dtype=Vec3), angular_velocity: wp.array(dtype=Vec3),
                radius: wp.array(dtype=Real), partner_row: wp.array(dtype=wp.int32),
                entry_image: wp.array(dtype=wp.int32), entry_count: int, owned_count: int,
                params: Params, cell: Cell, history: wp.array(dtype=History),
                force: wp.array(dtype=Vec3), torque: wp.array(dtype=Vec3),
                cell_sum: wp.array(dtype=wp.int64)):
        """Scatter form (serial CPU order; see the module notes): each thread walks the next
        ENTRIES_PER_THREAD entries in the stored order (rows in ascending pid, ``entry_row``
        the row of each entry), so the adds are those of a walk over the rows. Zero force and
        torque first; the walls come after (``scatter_walls``). No loop per row: its exit,
        after a few entries, was close to random and so mispredicted, like whether an entry
        touches; each entry's row, partner and branch vector are loaded while the entry
        before it is evaluated, so after a mispredicted touching test they are on their way
        (docs/performance.md "Branches")."""
        k0 = wp.tid() * ENTRIES_PER_THREAD
        k1 = wp.min(k0 + ENTRIES_PER_THREAD, entry_count)
        a_next = entry_row[k0]
        b_next = partner_row[k0]
        code_next = entry_code(k0, entry_image)
        d_next = to_image(position[b_next] - position[a_next], code_next, cell)
        for k in range(k0, k1):
            a = a_next
            b = b_next
            code = code_next
            d = d_next
            ahead = wp.min(k + 1, k1 - 1)
            a_next = entry_row[ahead]
            b_next = partner_row[ahead]
            code_next = entry_code(ahead, entry_image)
            d_next = to_image(position[b_next] - position[a_next], code_next, cell)
            pair = evaluate(a, b, k, d, velocity[a], velocity, angular_velocity, radius,
                            params, cell, history)
            scatter_pair(a, b, pair, code, wp.static(periodic) and a < owned_count, cell,
                         force, torque, cell_sum)

    scatter_native = None
    if law.native_scatter is not None:
        native_scatter = law.native_scatter

        @wp.kernel(enable_backward=False, module="unique")
        def scatter_native(entry_row: wp.array(dtype=wp.int32), position: wp.array(dtype=Vec3),
                           velocity: wp.array(dtype=Vec3), angular_velocity: wp.array(dtype=Vec3),
                           radius: wp.array(dtype=Real), partner_row: wp.array(dtype=wp.int32),
                           entry_image: wp.array(dtype=wp.int32), entry_count: int,
                           owned_count: int, params: Params, cell: Cell,
                           history: wp.array(dtype=History), force: wp.array(dtype=Vec3),
                           torque: wp.array(dtype=Vec3), cell_sum: wp.array(dtype=wp.int64),
                           row_stiffness: wp.array(dtype=Vec3),
                           row_touching: wp.array(dtype=wp.int32)):
            """``scatter`` with the law's native walk (the same launch arguments and bits);
            in a cell's kernels that take the stiffness, each owned row's terms and touching
            pairs into ``row_stiffness`` and ``row_touching`` (``add_stiffness_rows`` then
            rounds them: the sums of ``scatter_rows``)."""
            k0 = wp.tid() * ENTRIES_PER_THREAD
            native_scatter(k0, wp.min(k0 + ENTRIES_PER_THREAD, entry_count), entry_row,
                           partner_row, entry_image, owned_count, position, velocity,
                           angular_velocity, radius, params, cell, history, force, torque,
                           cell_sum, wp.static(int(stiffness_sums)), wp.static(int(sheared)),
                           row_stiffness, row_touching)

    @wp.kernel(enable_backward=False, module="unique")
    def scatter_walls(position: wp.array(dtype=Vec3), radius: wp.array(dtype=Real),
                      params: Params, wall_planes: wp.array(dtype=Vec3), force_resolution: Real,
                      stiffness_resolution: Real, force: wp.array(dtype=Vec3),
                      wall_sum: wp.array(dtype=wp.int64)):
        """Scatter form, after ``scatter``: each owned row's wall forces, added after all its
        pair forces (every later row lists only higher pids)."""
        a = wp.tid()
        push = wall_forces(position[a], radius[a], params, wall_planes[0], wall_planes[1],
                           force_resolution, stiffness_resolution,
                           Vec3(Real(0.0), Real(0.0), Real(0.0)), wall_sum)
        if wp.dot(push, push) > Real(0.0):
            wp.atomic_add(force, a, push)

    scatter_walls_native = None
    if law.native_walls is not None and not periodic:
        native_walls = law.native_walls

        @wp.kernel(enable_backward=False, module="unique")
        def scatter_walls_native(position: wp.array(dtype=Vec3), radius: wp.array(dtype=Real),
                                 params: Params, wall_planes: wp.array(dtype=Vec3),
                                 force_resolution: Real, stiffness_resolution: Real,
                                 owned_count: int, force: wp.array(dtype=Vec3),
                                 wall_sum: wp.array(dtype=wp.int64)):
            """``scatter_walls`` with the law's native pass, WALL_ROWS_PER_THREAD rows a
            thread (the same bits)."""
            a0 = wp.tid() * WALL_ROWS_PER_THREAD
            native_walls(a0, wp.min(a0 + WALL_ROWS_PER_THREAD, owned_count), position, radius,
                         params, wall_planes[0], wall_planes[1], force_resolution,
                         stiffness_resolution, force, wall_sum)

    @wp.kernel(enable_backward=False, module="unique")
    def scatter_rows(visit: wp.array(dtype=wp.int32), position: wp.array(dtype=Vec3),
                     velocity: wp.array(dtype=Vec3), angular_velocity: wp.array(dtype=Vec3),
                     radius: wp.array(dtype=Real), partner_row: wp.array(dtype=wp.int32),
                     row_start: wp.array(dtype=wp.int32),
                     partner_count: wp.array(dtype=wp.int32),
                     entry_image: wp.array(dtype=wp.int32), owned_count: int, params: Params,
                     cell: Cell, history: wp.array(dtype=History), force: wp.array(dtype=Vec3),
                     torque: wp.array(dtype=Vec3), cell_sum: wp.array(dtype=wp.int64)):
        """Scatter form of the cell's steps that take the stiffness sums, which are summed
        per owned row before they are rounded (warpdem/cell.py): one thread per row in
        ``visit`` order, the same adds as ``scatter``, each entry loaded ahead as there. Zero
        force and torque first."""
        a = visit[wp.tid()]
        e0 = row_start[a]
        e1 = e0 + partner_count[a]
        x_a = position[a]
        v_a = velocity[a]
        stress_sums = a < owned_count
        stiffness = Vec3(Real(0.0), Real(0.0), Real(0.0))
        touching = int(0)
        if e1 == e0:
            return
        b_next = partner_row[e0]
        code_next = entry_code(e0, entry_image)
        d_next = to_image(position[b_next] - x_a, code_next, cell)
        for k in range(e0, e1):
            b = b_next
            code = code_next
            d = d_next
            ahead = wp.min(k + 1, e1 - 1)
            b_next = partner_row[ahead]
            code_next = entry_code(ahead, entry_image)
            d_next = to_image(position[b_next] - x_a, code_next, cell)
            pair = evaluate(a, b, k, d, v_a, velocity, angular_velocity, radius, params, cell,
                            history)
            scatter_pair(a, b, pair, code, stress_sums, cell, force, torque, cell_sum)
            if stress_sums and pair.touching == 1:
                stiffness = stiffness + pair_axis_stiffness(d, pair.normal_force, pair.overlap)
                touching = touching + 1
        if stress_sums:
            add_row_stiffness(cell, stiffness, touching, cell_sum)

    @wp.kernel(enable_backward=False, module="unique")
    def pair_forces(position: wp.array(dtype=Vec3), velocity: wp.array(dtype=Vec3),
                    angular_velocity: wp.array(dtype=Vec3), radius: wp.array(dtype=Real),
                    partner_row: wp.array(dtype=wp.int32), row_start: wp.array(dtype=wp.int32),
                    partner_count: wp.array(dtype=wp.int32),
                    entry_image: wp.array(dtype=wp.int32), owned_count: int,
                    params: Params, cell: Cell,
                    history: wp.array(dtype=History), pair_force: wp.array(dtype=Vec3),
                    pair_torque_a: wp.array(dtype=Vec3), pair_torque_b: wp.array(dtype=Vec3),
                    cell_sum: wp.array(dtype=wp.int64)):
        """Gather form, first pass: each row's pairs, results stored per entry (zero when
        open); the cell sums as in the scatter."""
        a = wp.tid()
        e0 = row_start[a]
        x_a = position[a]
        v_a = velocity[a]
        stress_sums = wp.static(periodic) and a < owned_count
        stiffness = Vec3(Real(0.0), Real(0.0), Real(0.0))
        touching = int(0)
        for k in range(e0, e0 + partner_count[a]):
            b = partner_row[k]
            code = entry_code(k, entry_image)
            d = to_image(position[b] - x_a, code, cell)
            pair = evaluate(a, b, k, d, v_a, velocity, angular_velocity, radius, params, cell,
                            history)
            pair_force[k] = pair.force
            pair_torque_a[k] = pair.torque_a
            pair_torque_b[k] = pair.torque_b
            if stress_sums and pair.touching == 1:
                if wp.static(stiffness_sums):
                    stiffness = stiffness + pair_axis_stiffness(d, pair.normal_force,
                                                                pair.overlap)
                    touching = touching + 1
                add_face_moment(cell, pair.force, code, cell_sum)
        if wp.static(stiffness_sums):
            if stress_sums:
                add_row_stiffness(cell, stiffness, touching, cell_sum)

    @wp.kernel(enable_backward=False, module="unique")
    def gather_forces(position: wp.array(dtype=Vec3), radius: wp.array(dtype=Real),
                      row_start: wp.array(dtype=wp.int32),
                      partner_count: wp.array(dtype=wp.int32),
                      incoming_start: wp.array(dtype=wp.int32),
                      incoming_count: wp.array(dtype=wp.int32),
                      incoming_entry: wp.array(dtype=wp.int32),
                      pair_force: wp.array(dtype=Vec3), pair_torque_a: wp.array(dtype=Vec3),
                      pair_torque_b: wp.array(dtype=Vec3), params: Params,
                      wall_planes: wp.array(dtype=Vec3), force_resolution: Real,
                      stiffness_resolution: Real,
                      force: wp.array(dtype=Vec3), torque: wp.array(dtype=Vec3),
                      wall_sum: wp.array(dtype=wp.int64)):
        """Gather form, second pass over owned rows: lower-pid partners' entries (ascending),
        own row, walls; the scatter's additions in the scatter's order."""
        i = wp.tid()
        f = Vec3(Real(0.0), Real(0.0), Real(0.0))
        t = Vec3(Real(0.0), Real(0.0), Real(0.0))
        q0 = incoming_start[i]
        for q in range(q0, q0 + incoming_count[i]):
            e = incoming_entry[q]
            f = f + pair_force[e]
            t = t + pair_torque_b[e]
        e0 = row_start[i]
        for e in range(e0, e0 + partner_count[i]):
            f = f - pair_force[e]
            t = t + pair_torque_a[e]
        force[i] = wall_forces(position[i], radius[i], params, wall_planes[0], wall_planes[1],
                               force_resolution, stiffness_resolution, f, wall_sum)
        torque[i] = t

    @wp.func
    def magnitude(a: int, b: int, k: int, position: wp.array(dtype=Vec3),
                  entry_image: wp.array(dtype=wp.int32), cell: Cell,
                  radius: wp.array(dtype=Real), params: Params,
                  history: wp.array(dtype=History)) -> Real:
        """|F_n n + F_s| [N] of entry k; 0 if open (a touching pair has F_n > 0)."""
        c = forces_law(a, b, k, branch(a, b, k, position, entry_image, cell), radius, params,
                       history)
        if c.normal <= Real(0.0):
            return Real(0.0)
        return wp.sqrt(c.normal * c.normal + wp.dot(c.tangential, c.tangential))

    @wp.kernel(enable_backward=False, module="unique")
    def measure_contacts(visit: wp.array(dtype=wp.int32), position: wp.array(dtype=Vec3),
                         entry_image: wp.array(dtype=wp.int32), cell: Cell,
                         radius: wp.array(dtype=Real), partner_row: wp.array(dtype=wp.int32),
                         row_start: wp.array(dtype=wp.int32),
                         partner_count: wp.array(dtype=wp.int32),
                         params: Params, history: wp.array(dtype=History),
                         contact_force_sum: wp.array(dtype=Real),
                         contact_number: wp.array(dtype=wp.int32)):
        """Scatter form: per row, touching partners and the sum of their contact force
        magnitudes (diagnostics). Zero both outputs first; rows in ascending pid, sums
        scattered serially, like the forces."""
        a = visit[wp.tid()]
        e0 = row_start[a]
        for k in range(e0, e0 + partner_count[a]):
            b = partner_row[k]
            value = magnitude(a, b, k, position, entry_image, cell, radius, params, history)
            if value > Real(0.0):
                wp.atomic_add(contact_force_sum, a, value)
                wp.atomic_add(contact_force_sum, b, value)
                wp.atomic_add(contact_number, a, 1)
                wp.atomic_add(contact_number, b, 1)

    @wp.kernel(enable_backward=False, module="unique")
    def measure_pairs(position: wp.array(dtype=Vec3), entry_image: wp.array(dtype=wp.int32),
                      cell: Cell, radius: wp.array(dtype=Real),
                      partner_row: wp.array(dtype=wp.int32), row_start: wp.array(dtype=wp.int32),
                      partner_count: wp.array(dtype=wp.int32), params: Params,
                      history: wp.array(dtype=History), pair_value: wp.array(dtype=Real)):
        """Gather form, first pass: each entry's contact force magnitude (0 when open)."""
        a = wp.tid()
        e0 = row_start[a]
        for k in range(e0, e0 + partner_count[a]):
            pair_value[k] = magnitude(a, partner_row[k], k, position, entry_image, cell, radius,
                                      params, history)

    @wp.kernel(enable_backward=False, module="unique")
    def entry_forces(row: wp.array(dtype=wp.int32), partner: wp.array(dtype=wp.int32),
                     entry: wp.array(dtype=wp.int32), position: wp.array(dtype=Vec3),
                     entry_image: wp.array(dtype=wp.int32), cell: Cell,
                     radius: wp.array(dtype=Real), params: Params,
                     history: wp.array(dtype=History), normal: wp.array(dtype=Real),
                     tangential: wp.array(dtype=Real), force_b: wp.array(dtype=Vec3),
                     branch_vector: wp.array(dtype=Vec3)):
        """Normal force, |tangential force| [N], the force on the partner [N] and the branch
        vector [m] of the listed entries (VTU output, contact stress)."""
        i = wp.tid()
        d = branch(row[i], partner[i], entry[i], position, entry_image, cell)
        c = forces_law(row[i], partner[i], entry[i], d, radius, params, history)
        normal[i] = c.normal
        tangential[i] = wp.length(c.tangential)
        branch_vector[i] = d
        if c.normal > Real(0.0):
            force_b[i] = c.normal * wp.normalize(d) + c.tangential

    return LawKernels(stiffness_sums, scatter, scatter_native, scatter_walls,
                      scatter_walls_native, scatter_rows,
                      pair_forces, gather_forces, measure_contacts, measure_pairs, entry_forces,
                      wall_branch_forces)


@wp.kernel(enable_backward=False)
def add_stiffness_rows(cell: Cell, row_stiffness: wp.array(dtype=Vec3),
                       row_touching: wp.array(dtype=wp.int32),
                       cell_sum: wp.array(dtype=wp.int64)):
    """After the native walk of a cell's step that takes the stiffness: each owned row's
    summed terms and touching pairs into the cell sums 6-9 (``add_row_stiffness``, as
    ``scatter_rows`` adds them), then cleared for the next such step."""
    a = wp.tid()
    add_row_stiffness(cell, row_stiffness[a], row_touching[a], cell_sum)
    row_stiffness[a] = Vec3(Real(0.0), Real(0.0), Real(0.0))
    row_touching[a] = 0


def record_force_launches(kernels: LawKernels, gather: bool, p, nl, params, cell: Cell,
                          walls: list, wall_sum: wp.array, cell_sum: wp.array) -> list:
    """Recorded launches of one step's contact and wall forces over the particles ``p`` and
    the neighbour list ``nl``: the scatter kernel, or the pair pass and the gather pass. The
    last launch takes the walls ``[planes, force resolution, stiffness resolution]``, planes
    an array of the lower and the upper corner that the caller keeps current (read at each
    launch, so nothing is re-recorded as the walls move); the launches that read the pairs
    take ``cell`` (set before each launch in a periodic cell, warpdem/cell.py)."""
    history = nl.current.history
    lists = [nl.partner_row, nl.row_start, nl.partner_count, nl.entry_image]
    if gather:
        pairs = [nl.pair_force, nl.pair_torque_a, nl.pair_torque_b]
        return [
            wp.launch(kernels.pair_forces, dim=p.total_count,
                      inputs=[p.position, p.velocity, p.angular_velocity, p.radius, *lists,
                              p.owned_count, params, cell],
                      outputs=[history] + pairs + [cell_sum], device=p.device,
                      record_cmd=True),
            wp.launch(kernels.gather_forces, dim=p.owned_count,
                      inputs=[p.position, p.radius, nl.row_start, nl.partner_count,
                              nl.incoming_start, nl.incoming_count, nl.incoming_entry, *pairs,
                              params, *walls],
                      outputs=[p.force, p.torque, wall_sum], device=p.device, record_cmd=True),
        ]
    state = [p.position, p.velocity, p.angular_velocity, p.radius]
    sums = [history, p.force, p.torque, cell_sum]
    native = kernels.scatter_native is not None
    if kernels.stiffness_sums and not native:
        return [wp.launch(kernels.scatter_rows, dim=nl.visit.shape[0],
                          inputs=[nl.visit, *state, *lists, p.owned_count, params, cell],
                          outputs=sums, device=p.device, record_cmd=True)]
    entries = nl.current.used

    def launch_entries(walk, outputs):
        return wp.launch(walk, dim=-(-entries // ENTRIES_PER_THREAD),
                         inputs=[nl.entry_row, *state, nl.partner_row, nl.entry_image, entries,
                                 p.owned_count, params, cell],
                         outputs=outputs, device=p.device, record_cmd=True)

    if native:
        # the owned rows' stiffness terms and touching pairs of a cell's step that takes them
        rows = max(1, p.owned_count) if kernels.stiffness_sums else 1
        row_sums = [wp.zeros(rows, dtype=Vec3, device=p.device),
                    wp.zeros(rows, dtype=wp.int32, device=p.device)]
        require_contiguous([nl.entry_row, nl.partner_row, nl.entry_image, cell.motion, *state,
                            *sums, *row_sums], "the native walk")
        launches = [launch_entries(kernels.scatter_native, sums + row_sums)]
        if kernels.stiffness_sums:
            launches.append(wp.launch(add_stiffness_rows, dim=p.owned_count, inputs=[cell],
                                      outputs=[*row_sums, cell_sum], device=p.device,
                                      record_cmd=True))
    else:
        launches = [launch_entries(kernels.scatter, sums)]
    if not cell.periodic:
        # the law's native wall pass on the CPU (WALL_ROWS_PER_THREAD rows a thread), else
        # Warp's (a row a thread)
        if kernels.scatter_walls_native is not None:
            require_contiguous([p.position, p.radius, p.force, wall_sum], "the native wall pass")
            wall_pass, threads, rows = (kernels.scatter_walls_native,
                                        -(-p.owned_count // WALL_ROWS_PER_THREAD),
                                        [p.owned_count])
        else:
            wall_pass, threads, rows = kernels.scatter_walls, p.owned_count, []
        launches.append(wp.launch(wall_pass, dim=threads,
                                  inputs=[p.position, p.radius, params, *walls, *rows],
                                  outputs=[p.force, wall_sum], device=p.device,
                                  record_cmd=True))
    # Warp records nothing for a launch of no threads (no entries, or no walls to test)
    return [launch for launch in launches if launch is not None]


@wp.kernel(enable_backward=False)
def gather_contacts(
    row_start: wp.array(dtype=wp.int32),
    partner_count: wp.array(dtype=wp.int32),
    incoming_start: wp.array(dtype=wp.int32),
    incoming_count: wp.array(dtype=wp.int32),
    incoming_entry: wp.array(dtype=wp.int32),
    pair_value: wp.array(dtype=Real),
    # outputs
    contact_force_sum: wp.array(dtype=Real),
    contact_number: wp.array(dtype=wp.int32),
):
    """Gather form of the diagnostics, second pass over owned rows, in the scatter's order."""
    i = wp.tid()
    total = Real(0.0)
    number = int(0)
    q0 = incoming_start[i]
    for q in range(q0, q0 + incoming_count[i]):
        value = pair_value[incoming_entry[q]]
        if value > Real(0.0):
            total = total + value
            number = number + 1
    e0 = row_start[i]
    for e in range(e0, e0 + partner_count[i]):
        value = pair_value[e]
        if value > Real(0.0):
            total = total + value
            number = number + 1
    contact_force_sum[i] = total
    contact_number[i] = number
