"""Contact force kernels: sphere-sphere pairs from half lists and sphere-wall contacts (six
frictionless axis-aligned planes), with exact wall sums.

Row a's pairs are the entries [row_start[a], row_start[a] + partner_count[a]) of the flat
pair arrays (compressed rows, laid out in visit order by the neighbour build).

Each pair is evaluated once per rank, in canonical orientation (a = lower pid, whose row holds
the pair), so two ranks sharing a pair across a boundary compute bit-identical values. Every
particle must receive its pair forces in ascending partner pid, then its wall forces, whatever
the decomposition. Two ways give exactly that sum:

- scatter (``compute_contact_forces``, the CPU default): rows are visited in ascending pid
  (``visit``) and forces are added to both particles at once. A CPU launch runs serially in
  thread order, so the adds happen in that order. (wp.atomic_add is a plain add on the CPU; on
  a GPU it keeps the launch correct but the order, and so the last bits, would then depend on
  thread timing.)
- gather (``compute_pair_forces`` then ``gather_forces``, the default on other devices): the
  first kernel stores each pair's force and both torques per entry, the second sums, for each
  particle, its incoming entries (rows of lower-pid partners, ascending) and then its own row
  and walls, in one thread per particle: deterministic on any device, and bit-identical to
  the scatter on the CPU (same additions in the same order; tested).
"""

import warp as wp

from warpdem.contact.laws import (
    normal_stiffness,
    rolling_incremental,
    rotate_history,
    tangential_incremental,
    twisting_incremental,
    wall_overlap,
)
from warpdem.types import Real, Vec3


@wp.struct
class ContactParams:
    """Contact constants of the current phase."""

    young: Real
    """Contact Young's modulus Y [Pa]."""
    stiffness_ratio: Real
    """alpha = k_s / k_n [-]."""
    tan_friction: Real
    """tan(phi) [-]."""
    rolling_stiffness: Real
    """alpha_r [-]; 0 turns rolling resistance off."""
    rolling_plastic: Real
    """eta_r [-]; < 0 disables the plastic rolling cap."""
    twisting_stiffness: Real
    """alpha_tw [-]; 0 turns twisting resistance off."""
    dt: Real
    """Time step [s]."""


@wp.struct
class PairResult:
    """Force on b (a gets the opposite) and the torques on a and b of one touching pair."""

    touching: int
    force: Vec3
    torque_a: Vec3
    torque_b: Vec3


@wp.func
def pair_interaction(
    a: int,
    b: int,
    k: int,
    position: wp.array(dtype=Vec3),
    velocity: wp.array(dtype=Vec3),
    angular_velocity: wp.array(dtype=Vec3),
    radius: wp.array(dtype=Real),
    params: ContactParams,
    shear: wp.array(dtype=Vec3),
    rolling: wp.array(dtype=Vec3),
    twisting: wp.array(dtype=Real),
    contact_normal: wp.array(dtype=Vec3),
) -> PairResult:
    """Contact law of the pair (a, b) whose history is entry k: updates the history and
    returns the forces; ``touching`` is 0 (and the history cleared) when the pair is open."""
    zero = Vec3(Real(0.0), Real(0.0), Real(0.0))
    result = PairResult()
    result.touching = 0
    result.force = zero
    result.torque_a = zero
    result.torque_b = zero
    dt = params.dt
    d = position[b] - position[a]
    distance = wp.length(d)
    overlap = radius[a] + radius[b] - distance
    if overlap <= Real(0.0):
        # clear the history once, when the contact opens (a stored normal marks a contact)
        n_old = contact_normal[k]
        if n_old[0] != Real(0.0) or n_old[1] != Real(0.0) or n_old[2] != Real(0.0):
            shear[k] = zero
            rolling[k] = zero
            twisting[k] = Real(0.0)
            contact_normal[k] = zero
        return result
    n = d * (Real(1.0) / distance)
    kn = normal_stiffness(radius[a], radius[b], params.young)
    fn = kn * overlap
    ks = params.stiffness_ratio * kn
    w_a = angular_velocity[a]
    w_b = angular_velocity[b]
    # velocity of b relative to a at the contact point, which lies R - u/2 from each centre
    # along n; with these branch vectors a rigid motion of the pair gives exactly zero
    branch_a = (radius[a] - Real(0.5) * overlap) * n
    branch_b = -(radius[b] - Real(0.5) * overlap) * n
    v_rel = (velocity[b] + wp.cross(w_b, branch_b)) - (velocity[a] + wp.cross(w_a, branch_a))
    du = (v_rel - wp.dot(v_rel, n) * n) * dt
    n_old = contact_normal[k]
    spin_dt = Real(0.5) * dt * wp.dot(w_a + w_b, n)
    fs_old = shear[k]
    mr_old = rolling[k]
    if wp.dot(n_old, n_old) > Real(0.0):
        fs_old = rotate_history(fs_old, n_old, n, spin_dt)
        mr_old = rotate_history(mr_old, n_old, n, spin_dt)
    fs = tangential_incremental(fs_old, du, ks, params.tan_friction * fn)
    rotation = (w_b - w_a) * dt
    twist_angle = wp.dot(rotation, n)
    moment = zero
    mt = Real(0.0)
    if params.rolling_stiffness > Real(0.0):
        kr = params.rolling_stiffness * radius[a] * radius[b] * ks
        limit = Real(-1.0)
        if params.rolling_plastic >= Real(0.0):
            limit = params.rolling_plastic * wp.min(radius[a], radius[b]) * fn
        moment = rolling_incremental(mr_old, rotation - twist_angle * n, kr, limit)
    if params.twisting_stiffness > Real(0.0):
        ktw = params.twisting_stiffness * radius[a] * radius[b] * ks
        mt = twisting_incremental(twisting[k], twist_angle, ktw)
    shear[k] = fs
    rolling[k] = moment
    twisting[k] = mt
    contact_normal[k] = n
    # force on b; a gets the opposite. Torques about the centres act at the contact point.
    f_b = fn * n + fs
    m_total = moment + mt * n
    result.touching = 1
    result.force = f_b
    result.torque_a = wp.cross(branch_a, -f_b) - m_total
    result.torque_b = wp.cross(branch_b, f_b) + m_total
    return result


@wp.func
def wall_forces(
    x: Vec3,
    r: Real,
    young: Real,
    wall_lo: Vec3,
    wall_hi: Vec3,
    force_resolution: Real,
    stiffness_resolution: Real,
    force: Vec3,
    wall_sum: wp.array(dtype=wp.int64),
) -> Vec3:
    """``force`` plus the pushes of the walls 0..5 = x-, x+, y-, y+, z-, z+ (frictionless
    planes, k_n = Y R) on a sphere; adds each wall's force, stiffness and contact count to the
    fixed-point sums (integer adds: exact and order-free on any device)."""
    out = force
    k_wall = young * r
    for axis in range(3):
        for side_index in range(2):
            wall = wall_lo[axis]
            side = Real(1.0)
            if side_index == 1:
                wall = wall_hi[axis]
                side = Real(-1.0)
            u = wall_overlap(x[axis], r, wall, side)
            if u > Real(0.0):
                fw = k_wall * u
                push = Vec3(Real(0.0), Real(0.0), Real(0.0))
                push[axis] = side * fw
                out = out + push
                w = 2 * axis + side_index
                wp.atomic_add(wall_sum, w, wp.int64(wp.round(fw / force_resolution)))
                wp.atomic_add(wall_sum, 6 + w, wp.int64(wp.round(k_wall / stiffness_resolution)))
                wp.atomic_add(wall_sum, 12 + w, wp.int64(1))
    return out


@wp.kernel(enable_backward=False)
def compute_contact_forces(
    visit: wp.array(dtype=wp.int32),
    position: wp.array(dtype=Vec3),
    velocity: wp.array(dtype=Vec3),
    angular_velocity: wp.array(dtype=Vec3),
    radius: wp.array(dtype=Real),
    partner_row: wp.array(dtype=wp.int32),
    row_start: wp.array(dtype=wp.int32),
    partner_count: wp.array(dtype=wp.int32),
    owned_count: int,
    params: ContactParams,
    wall_lo: Vec3,
    wall_hi: Vec3,
    force_resolution: Real,
    stiffness_resolution: Real,
    # outputs
    shear: wp.array(dtype=Vec3),
    rolling: wp.array(dtype=Vec3),
    twisting: wp.array(dtype=Real),
    contact_normal: wp.array(dtype=Vec3),
    force: wp.array(dtype=Vec3),
    torque: wp.array(dtype=Vec3),
    wall_sum: wp.array(dtype=wp.int64),
):
    """Scatter form (serial CPU order; see the module notes). Zero force and torque first."""
    a = visit[wp.tid()]
    e0 = row_start[a]
    for k in range(e0, e0 + partner_count[a]):
        b = partner_row[k]
        pair = pair_interaction(a, b, k, position, velocity, angular_velocity, radius, params,
                                shear, rolling, twisting, contact_normal)
        if pair.touching == 1:
            wp.atomic_add(force, a, -pair.force)
            wp.atomic_add(torque, a, pair.torque_a)
            wp.atomic_add(force, b, pair.force)
            wp.atomic_add(torque, b, pair.torque_b)
    if a < owned_count:
        # after every pair of a (pairs with lower-pid partners were visited earlier)
        push = wall_forces(position[a], radius[a], params.young, wall_lo, wall_hi,
                           force_resolution, stiffness_resolution,
                           Vec3(Real(0.0), Real(0.0), Real(0.0)), wall_sum)
        if wp.dot(push, push) > Real(0.0):
            wp.atomic_add(force, a, push)


@wp.kernel(enable_backward=False)
def compute_pair_forces(
    position: wp.array(dtype=Vec3),
    velocity: wp.array(dtype=Vec3),
    angular_velocity: wp.array(dtype=Vec3),
    radius: wp.array(dtype=Real),
    partner_row: wp.array(dtype=wp.int32),
    row_start: wp.array(dtype=wp.int32),
    partner_count: wp.array(dtype=wp.int32),
    params: ContactParams,
    # outputs
    shear: wp.array(dtype=Vec3),
    rolling: wp.array(dtype=Vec3),
    twisting: wp.array(dtype=Real),
    contact_normal: wp.array(dtype=Vec3),
    pair_force: wp.array(dtype=Vec3),
    pair_torque_a: wp.array(dtype=Vec3),
    pair_torque_b: wp.array(dtype=Vec3),
):
    """Gather form, first pass: each row's pairs, results stored per entry (zero when open)."""
    a = wp.tid()
    e0 = row_start[a]
    for k in range(e0, e0 + partner_count[a]):
        pair = pair_interaction(a, partner_row[k], k, position, velocity, angular_velocity,
                                radius, params, shear, rolling, twisting, contact_normal)
        pair_force[k] = pair.force
        pair_torque_a[k] = pair.torque_a
        pair_torque_b[k] = pair.torque_b


@wp.kernel(enable_backward=False)
def gather_forces(
    position: wp.array(dtype=Vec3),
    radius: wp.array(dtype=Real),
    row_start: wp.array(dtype=wp.int32),
    partner_count: wp.array(dtype=wp.int32),
    incoming_start: wp.array(dtype=wp.int32),
    incoming_count: wp.array(dtype=wp.int32),
    incoming_entry: wp.array(dtype=wp.int32),
    pair_force: wp.array(dtype=Vec3),
    pair_torque_a: wp.array(dtype=Vec3),
    pair_torque_b: wp.array(dtype=Vec3),
    params: ContactParams,
    wall_lo: Vec3,
    wall_hi: Vec3,
    force_resolution: Real,
    stiffness_resolution: Real,
    # outputs
    force: wp.array(dtype=Vec3),
    torque: wp.array(dtype=Vec3),
    wall_sum: wp.array(dtype=wp.int64),
):
    """Gather form, second pass over owned rows: lower-pid partners' entries (ascending), own
    row, walls; the scatter's additions in the scatter's order."""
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
    force[i] = wall_forces(position[i], radius[i], params.young, wall_lo, wall_hi,
                           force_resolution, stiffness_resolution, f, wall_sum)
    torque[i] = t


@wp.func
def contact_magnitude(a: int, b: int, k: int, position: wp.array(dtype=Vec3),
                      radius: wp.array(dtype=Real), shear: wp.array(dtype=Vec3),
                      young: Real) -> Real:
    """|F_n n + F_s| [N] of the pair from the current positions and stored shear; 0 if open
    (a touching pair has F_n > 0)."""
    overlap = radius[a] + radius[b] - wp.length(position[b] - position[a])
    if overlap <= Real(0.0):
        return Real(0.0)
    fn = normal_stiffness(radius[a], radius[b], young) * overlap
    fs = shear[k]
    return wp.sqrt(fn * fn + wp.dot(fs, fs))


@wp.kernel(enable_backward=False)
def measure_contacts(
    visit: wp.array(dtype=wp.int32),
    position: wp.array(dtype=Vec3),
    radius: wp.array(dtype=Real),
    partner_row: wp.array(dtype=wp.int32),
    row_start: wp.array(dtype=wp.int32),
    partner_count: wp.array(dtype=wp.int32),
    shear: wp.array(dtype=Vec3),
    young: Real,
    # outputs
    contact_force_sum: wp.array(dtype=Real),
    contact_number: wp.array(dtype=wp.int32),
):
    """Scatter form: per row, touching partners and the sum of their contact force magnitudes
    (diagnostics, at record intervals). Zero both outputs first; rows are visited in
    ascending pid and the sums scattered serially, like the forces."""
    a = visit[wp.tid()]
    e0 = row_start[a]
    for k in range(e0, e0 + partner_count[a]):
        b = partner_row[k]
        magnitude = contact_magnitude(a, b, k, position, radius, shear, young)
        if magnitude > Real(0.0):
            wp.atomic_add(contact_force_sum, a, magnitude)
            wp.atomic_add(contact_force_sum, b, magnitude)
            wp.atomic_add(contact_number, a, 1)
            wp.atomic_add(contact_number, b, 1)


@wp.kernel(enable_backward=False)
def measure_pairs(
    position: wp.array(dtype=Vec3),
    radius: wp.array(dtype=Real),
    partner_row: wp.array(dtype=wp.int32),
    row_start: wp.array(dtype=wp.int32),
    partner_count: wp.array(dtype=wp.int32),
    shear: wp.array(dtype=Vec3),
    young: Real,
    # outputs
    pair_value: wp.array(dtype=Real),
):
    """Gather form, first pass: each entry's contact force magnitude (0 when open)."""
    a = wp.tid()
    e0 = row_start[a]
    for k in range(e0, e0 + partner_count[a]):
        pair_value[k] = contact_magnitude(a, partner_row[k], k, position, radius, shear, young)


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
    """Gather form, second pass over owned rows, in the scatter's order."""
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
