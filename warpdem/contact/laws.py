"""Contact sub-models as Warp functions (paper section 2.1, eqs. 1-6; YADE's CohFrictMat with
Law2_ScGeom6D_CohFrictPhys_CohesionMoment, and ScGeom::rotate for the history update)."""

import warp as wp

from warpdem.types import Real, Vec3


@wp.func
def normal_stiffness(radius_i: Real, radius_j: Real, young: Real) -> Real:
    """Normal stiffness [N/m]: k_n = 2 Y R_i R_j / (R_i + R_j) (paper eq. 4)."""
    return Real(2.0) * young * radius_i * radius_j / (radius_i + radius_j)


@wp.func
def true_sign(value: Real) -> Real:
    """Sign with sign(0) = 0 (``wp.sign(0.0)`` returns +1, docs/design.md)."""
    if value > Real(0.0):
        return Real(1.0)
    if value < Real(0.0):
        return Real(-1.0)
    return Real(0.0)


@wp.func
def rotate_history(vector: Vec3, normal_old: Vec3, normal: Vec3, spin_dt: Real) -> Vec3:
    """Carry a stored tangential vector into the new tangent plane (YADE ScGeom::rotate).

    The rotation n_old -> n is approximated by the small rotation vector n_old x n, the spin of
    the pair about the normal by ``spin_dt`` n (mean angular velocity of both spheres about n
    times dt); v' = v - v x theta for each. The result is projected onto the plane normal to n,
    so a rigidly rotating pair keeps its history tangent.
    """
    v = vector - wp.cross(vector, wp.cross(normal_old, normal))
    v = v - wp.cross(v, spin_dt * normal)
    return v - wp.dot(v, normal) * normal


@wp.func
def capped(vector: Vec3, limit: Real) -> Vec3:
    """``vector`` scaled to length ``limit`` if longer (a zero vector is kept).

    Both values are computed and one is selected (``wp.where``), with no branch: whether a
    contact slides is close to random from one pair to the next, and the mispredicted branch
    cost more than the scaling (docs/performance.md "Branches"). Same values as the branch.
    """
    magnitude = wp.length(vector)
    slides = magnitude > limit and magnitude > Real(0.0)
    return wp.where(slides, vector * (limit / magnitude), vector)


@wp.func
def tangential_incremental(shear: Vec3, displacement: Vec3, stiffness: Real, limit: Real) -> Vec3:
    """Shear force [N]: F_s <- F_s - k_s dU_s, then |F_s| <= tan(phi) F_n (paper eq. 2).

    Args:
        shear: stored shear force already rotated into the current tangent plane [N].
        displacement: tangential relative displacement of this step [m].
        stiffness: k_s = alpha k_n [N/m] (paper eq. 5).
        limit: Coulomb limit tan(phi) F_n [N].
    """
    f = shear - stiffness * displacement
    return capped(f, limit)


@wp.func
def rolling_incremental(moment: Vec3, bending: Vec3, stiffness: Real, limit: Real) -> Vec3:
    """Rolling moment [N m]: M_r <- M_r - k_r dtheta_bend (paper eq. 3, incremental).

    ``limit`` < 0 disables the plastic cap; otherwise |M_r| <= limit = eta_r min(R_i, R_j) F_n.
    k_r = alpha_r R_i R_j k_s (paper eq. 6).
    """
    m = moment - stiffness * bending
    if limit >= Real(0.0):
        return capped(m, limit)
    return m


@wp.func
def twisting_incremental(moment: Real, twist: Real, stiffness: Real) -> Real:
    """Twisting moment about the normal [N m]: M_t <- M_t - k_tw dtheta_twist."""
    return moment - stiffness * twist


@wp.func
def wall_overlap(centre: Real, radius: Real, wall: Real, side: Real) -> Real:
    """Overlap [m] of a sphere with an axis-aligned plane; side = +1 for a lower wall (normal
    +axis), -1 for an upper wall (normal -axis). Positive while touching."""
    return side * (wall - centre) + radius
