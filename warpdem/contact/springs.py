"""The spring part shared by both laws: incremental tangential force with a Coulomb cap, rolling
and twisting springs (paper section 2.1, eqs. 2, 3, 6), and their history.

A law gives ``stiffness(r_a, r_b, overlap, params) -> wp.vec2d(F_n [N], k_t [N/m])``;
``spring_pair`` and ``spring_forces`` turn it into the ``pair`` and ``forces`` functions of
warpdem/contact/model.py. The rolling and twisting stiffnesses are alpha_r R_a R_b k_t and
alpha_tw R_a R_b k_t (eq. 6, with the law's current k_t). A spring law's params struct holds
a SpringParams named ``springs`` (filled by ``spring_params``).
"""

import math

from typing import Any

import warp as wp

from warpdem.contact.laws import (
    rolling_incremental,
    rotate_history,
    tangential_incremental,
    twisting_incremental,
)
from warpdem.contact.model import ContactForces, HistoryField, PairResult
from warpdem.types import Real, Vec3

SPRING_HISTORY = (
    HistoryField("shear", 3, "tangent", "Tangential (shear) force F_s [N]"),
    HistoryField("rolling", 3, "tangent", "Rolling moment M_r [N m]", output="rolling_moment"),
    HistoryField("twisting", 1, "axial", "Twisting moment M_t about the normal [N m]"),
    HistoryField("contact_normal", 3, "normal", "Unit normal a -> b of the last step [-]"),
)
"""History of the spring laws, in block order (columns 0-2, 3-5, 6, 7-9)."""

@wp.struct
class SpringParams:
    """Constants of the springs in the current phase."""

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


def spring_params(material, dt: float) -> SpringParams:
    """SpringParams from ``material.*`` and the time step [s]."""
    params = SpringParams()
    params.tan_friction = math.tan(math.radians(material.friction_angle_deg))
    params.rolling_stiffness = float(material.rolling_stiffness)
    plastic = material.rolling_plastic_coefficient
    params.rolling_plastic = -1.0 if math.isinf(plastic) else float(plastic)
    params.twisting_stiffness = float(material.twisting_stiffness)
    params.dt = float(dt)
    return params


SpringHistory = wp.types.vector(length=10, dtype=Real)
"""One pair's history block: shear (0-2), rolling (3-5), twisting (6), normal (7-9)."""

SHEAR = wp.constant(0)
ROLLING = wp.constant(3)
TWISTING = wp.constant(6)
NORMAL = wp.constant(7)


@wp.func
def part(block: SpringHistory, column: int) -> Vec3:
    """The 3-vector at ``column`` of a history block."""
    return Vec3(block[column], block[column + 1], block[column + 2])


OPEN_MARGIN = wp.constant(Real(1.0 + 2.0**-40))
"""|d|^2 > (R_a + R_b)^2 OPEN_MARGIN means |d| > R_a + R_b, so the rounded overlap
R_a + R_b - |d| is <= 0 as well: the rounded square and product are within a few units of
2^-52 of the exact ones, and the margin is 2^12 times wider. Entries inside the margin take
the exact test."""


@wp.func
def forget(history: wp.array(dtype=SpringHistory), k: int):
    """Clear entry k's history when its contact is open: once, when it opens (a stored normal
    marks a contact)."""
    n_old = part(history[k], NORMAL)
    if n_old[0] != Real(0.0) or n_old[1] != Real(0.0) or n_old[2] != Real(0.0):
        history[k] = SpringHistory()


def spring_pair(stiffness):
    """The ``pair`` function of a spring law with this normal force and tangent stiffness."""

    @wp.func
    def pair(
        a: int,
        b: int,
        k: int,
        d: Vec3,
        velocity_a: Vec3,
        velocity_b: Vec3,
        angular_velocity: wp.array(dtype=Vec3),
        radius: wp.array(dtype=Real),
        params: Any,
        history: wp.array(dtype=SpringHistory),
    ) -> PairResult:
        zero = Vec3(Real(0.0), Real(0.0), Real(0.0))
        result = PairResult()
        result.touching = 0
        result.force = zero
        result.torque_a = zero
        result.torque_b = zero
        result.normal_force = Real(0.0)
        result.overlap = Real(0.0)
        springs = params.springs
        dt = springs.dt
        reach = radius[a] + radius[b]
        # certainly open, decided before the square root: whether a listed pair touches is
        # close to random from entry to entry, and the mispredicted branch waited for the root
        if wp.length_sq(d) > reach * reach * OPEN_MARGIN:
            forget(history, k)
            return result
        distance = wp.length(d)
        overlap = reach - distance
        if overlap <= Real(0.0):
            forget(history, k)
            return result
        block = history[k]
        n_old = part(block, NORMAL)
        n = d * (Real(1.0) / distance)
        law = stiffness(radius[a], radius[b], overlap, params)
        fn = law[0]
        ks = law[1]
        w_a = angular_velocity[a]
        w_b = angular_velocity[b]
        # velocity of b relative to a at the contact point, which lies R - u/2 from each centre
        # along n; with these branch vectors a rigid motion of the pair gives exactly zero
        branch_a = (radius[a] - Real(0.5) * overlap) * n
        branch_b = -(radius[b] - Real(0.5) * overlap) * n
        v_rel = (velocity_b + wp.cross(w_b, branch_b)) - (velocity_a + wp.cross(w_a, branch_a))
        du = (v_rel - wp.dot(v_rel, n) * n) * dt
        spin_dt = Real(0.5) * dt * wp.dot(w_a + w_b, n)
        fs_old = part(block, SHEAR)
        mr_old = part(block, ROLLING)
        # a contact of the last step carries its history into the new tangent plane; a new one
        # has none (selected, no branch: see warpdem/contact/laws.py capped)
        carried = wp.dot(n_old, n_old) > Real(0.0)
        fs_old = wp.where(carried, rotate_history(fs_old, n_old, n, spin_dt), fs_old)
        mr_old = wp.where(carried, rotate_history(mr_old, n_old, n, spin_dt), mr_old)
        fs = tangential_incremental(fs_old, du, ks, springs.tan_friction * fn)
        rotation = (w_b - w_a) * dt
        twist_angle = wp.dot(rotation, n)
        moment = zero
        mt = Real(0.0)
        if springs.rolling_stiffness > Real(0.0):
            kr = springs.rolling_stiffness * radius[a] * radius[b] * ks
            limit = Real(-1.0)
            if springs.rolling_plastic >= Real(0.0):
                limit = springs.rolling_plastic * wp.min(radius[a], radius[b]) * fn
            moment = rolling_incremental(mr_old, rotation - twist_angle * n, kr, limit)
        if springs.twisting_stiffness > Real(0.0):
            ktw = springs.twisting_stiffness * radius[a] * radius[b] * ks
            mt = twisting_incremental(block[TWISTING], twist_angle, ktw)
        history[k] = SpringHistory(fs[0], fs[1], fs[2], moment[0], moment[1], moment[2], mt,
                                   n[0], n[1], n[2])
        # force on b; a gets the opposite. Torques about the centres act at the contact point.
        f_b = fn * n + fs
        m_total = moment + mt * n
        result.touching = 1
        result.normal_force = fn
        result.overlap = overlap
        result.force = f_b
        result.torque_a = wp.cross(branch_a, -f_b) - m_total
        result.torque_b = wp.cross(branch_b, f_b) + m_total
        return result

    return pair


def spring_forces(stiffness):
    """The ``forces`` function of a spring law: F_n from the current overlap, stored F_s."""

    @wp.func
    def forces(
        a: int,
        b: int,
        k: int,
        d: Vec3,
        radius: wp.array(dtype=Real),
        params: Any,
        history: wp.array(dtype=SpringHistory),
    ) -> ContactForces:
        out = ContactForces()
        out.normal = Real(0.0)
        out.tangential = Vec3(Real(0.0), Real(0.0), Real(0.0))
        overlap = radius[a] + radius[b] - wp.length(d)
        if overlap > Real(0.0):
            out.normal = stiffness(radius[a], radius[b], overlap, params)[0]
            out.tangential = part(history[k], SHEAR)
        return out

    return forces
