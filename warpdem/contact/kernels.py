"""Contact force kernel: sphere-sphere pairs from half lists and sphere-wall contacts (six
frictionless axis-aligned planes), with exact wall sums.

Row a's pairs are the entries [row_start[a], row_start[a] + partner_count[a]) of the flat
pair arrays (compressed rows, laid out in visit order by the neighbour build).

Each pair is evaluated once per rank, in canonical orientation (a = lower pid, whose row holds
the pair), so two ranks sharing a pair across a boundary compute bit-identical values. Rows are
visited in ascending pid (``visit``) and forces are scattered to both particles by plain adds:
the CPU backend runs a launch serially in thread order, so every particle receives its pair
forces in ascending partner pid, then its wall forces, whatever the decomposition (the order a
per-particle gather over pid-sorted partners would give). The scatter uses wp.atomic_add, a
plain add on the CPU; on a GPU the launch stays correct but its sum order, and so the last bits,
then depend on thread timing (bit-identity across rank counts is a CPU property for now).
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
    a = visit[wp.tid()]
    zero = Vec3(Real(0.0), Real(0.0), Real(0.0))
    dt = params.dt
    e0 = row_start[a]
    for k in range(e0, e0 + partner_count[a]):
        b = partner_row[k]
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
            continue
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
        # wp.atomic_add is a plain add on the CPU (serial, in visit order) and keeps a GPU
        # launch correct, though not order-deterministic there
        wp.atomic_add(force, a, -f_b)
        wp.atomic_add(torque, a, wp.cross(branch_a, -f_b) - m_total)
        wp.atomic_add(force, b, f_b)
        wp.atomic_add(torque, b, wp.cross(branch_b, f_b) + m_total)
    if a >= owned_count:
        return
    # walls 0..5 = x-, x+, y-, y+, z-, z+: frictionless planes, k_n = Y R; added after every
    # pair of a (pairs with lower-pid partners were visited earlier)
    x = position[a]
    r = radius[a]
    k_wall = params.young * r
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
                push = zero
                push[axis] = side * fw
                wp.atomic_add(force, a, push)
                w = 2 * axis + side_index
                wp.atomic_add(wall_sum, w, wp.int64(wp.round(fw / force_resolution)))
                wp.atomic_add(wall_sum, 6 + w, wp.int64(wp.round(k_wall / stiffness_resolution)))
                wp.atomic_add(wall_sum, 12 + w, wp.int64(1))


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
    """Per row: touching partners and sum of |F_n n + F_s| [N] from the current positions and
    stored shear (diagnostics, at record intervals). Zero both outputs first; rows are visited
    in ascending pid and the sums scattered serially, like the forces."""
    a = visit[wp.tid()]
    e0 = row_start[a]
    for k in range(e0, e0 + partner_count[a]):
        b = partner_row[k]
        overlap = radius[a] + radius[b] - wp.length(position[b] - position[a])
        if overlap > Real(0.0):
            fn = normal_stiffness(radius[a], radius[b], young) * overlap
            fs = shear[k]
            magnitude = wp.sqrt(fn * fn + wp.dot(fs, fs))
            wp.atomic_add(contact_force_sum, a, magnitude)
            wp.atomic_add(contact_force_sum, b, magnitude)
            wp.atomic_add(contact_number, a, 1)
            wp.atomic_add(contact_number, b, 1)
