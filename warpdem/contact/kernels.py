"""Contact force kernel: sphere-sphere (per owned particle, partners in pid order) and
sphere-wall (six frictionless axis-aligned planes), with exact wall sums.

Each owned particle visits its partner slots in ascending partner pid and accumulates its force
serially, so the sum order does not depend on the decomposition. A pair is evaluated in its
canonical orientation (lower pid = sphere a), so the two particles of a pair, on one rank or on
two, compute bit-identical pair forces and store bit-identical history in their own slots.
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
    position: wp.array(dtype=Vec3),
    velocity: wp.array(dtype=Vec3),
    angular_velocity: wp.array(dtype=Vec3),
    radius: wp.array(dtype=Real),
    pid: wp.array(dtype=wp.int64),
    partner_row: wp.array2d(dtype=wp.int32),
    partner_count: wp.array(dtype=wp.int32),
    params: ContactParams,
    wall_lo: Vec3,
    wall_hi: Vec3,
    force_resolution: Real,
    stiffness_resolution: Real,
    # outputs
    shear: wp.array2d(dtype=Vec3),
    rolling: wp.array2d(dtype=Vec3),
    twisting: wp.array2d(dtype=Real),
    contact_normal: wp.array2d(dtype=Vec3),
    force: wp.array(dtype=Vec3),
    torque: wp.array(dtype=Vec3),
    wall_sum: wp.array(dtype=wp.int64),
):
    i = wp.tid()
    zero = Vec3(Real(0.0), Real(0.0), Real(0.0))
    f_i = zero
    t_i = zero
    count = wp.min(partner_count[i], partner_row.shape[1])
    dt = params.dt
    for k in range(count):
        j = partner_row[i, k]
        a = i
        b = j
        i_is_a = True
        if pid[j] < pid[i]:
            a = j
            b = i
            i_is_a = False
        d = position[b] - position[a]
        distance = wp.length(d)
        overlap = radius[a] + radius[b] - distance
        if overlap <= Real(0.0):
            shear[i, k] = zero
            rolling[i, k] = zero
            twisting[i, k] = Real(0.0)
            contact_normal[i, k] = zero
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
        n_old = contact_normal[i, k]
        spin_dt = Real(0.5) * dt * wp.dot(w_a + w_b, n)
        fs_old = shear[i, k]
        mr_old = rolling[i, k]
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
            mt = twisting_incremental(twisting[i, k], twist_angle, ktw)
        shear[i, k] = fs
        rolling[i, k] = moment
        twisting[i, k] = mt
        contact_normal[i, k] = n
        # force on b; a gets the opposite. Torques about the centres use the contact point,
        # at R - u/2 from each centre along the normal.
        f_b = fn * n + fs
        m_total = moment + mt * n
        if i_is_a:
            f_i = f_i - f_b
            t_i = t_i + wp.cross(branch_a, -f_b) - m_total
        else:
            f_i = f_i + f_b
            t_i = t_i + wp.cross(branch_b, f_b) + m_total
    # walls 0..5 = x-, x+, y-, y+, z-, z+: frictionless planes, k_n = Y R
    x = position[i]
    r = radius[i]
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
                f_i = f_i + push
                w = 2 * axis + side_index
                wp.atomic_add(wall_sum, w, wp.int64(wp.round(fw / force_resolution)))
                wp.atomic_add(wall_sum, 6 + w, wp.int64(wp.round(k_wall / stiffness_resolution)))
                wp.atomic_add(wall_sum, 12 + w, wp.int64(1))
    force[i] = f_i
    torque[i] = t_i


@wp.kernel(enable_backward=False)
def measure_contacts(
    position: wp.array(dtype=Vec3),
    radius: wp.array(dtype=Real),
    partner_row: wp.array2d(dtype=wp.int32),
    partner_count: wp.array(dtype=wp.int32),
    shear: wp.array2d(dtype=Vec3),
    young: Real,
    # outputs
    contact_force_sum: wp.array(dtype=Real),
    contact_number: wp.array(dtype=wp.int32),
):
    """Per owned particle: number of touching partners and sum of |F_n n + F_s| [N], from the
    current positions and stored shear (diagnostics only, at record intervals)."""
    i = wp.tid()
    total = Real(0.0)
    touching = int(0)
    for k in range(wp.min(partner_count[i], partner_row.shape[1])):
        j = partner_row[i, k]
        overlap = radius[i] + radius[j] - wp.length(position[j] - position[i])
        if overlap > Real(0.0):
            fn = normal_stiffness(radius[i], radius[j], young) * overlap
            fs = shear[i, k]
            total = total + wp.sqrt(fn * fn + wp.dot(fs, fs))
            touching = touching + 1
    contact_force_sum[i] = total
    contact_number[i] = touching
