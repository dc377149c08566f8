"""The paper's linear law (section 2.1): k_n = 2 Y R_a R_b / (R_a + R_b) (eq. 4), F_n = k_n u,
k_s = alpha k_n (eq. 5), springs and Coulomb cap of warpdem/contact/springs.py; frictionless
walls with k_n = Y R; time step scale min(R) sqrt(rho / Y) (half of it by default: the paper's
half P-wave time)."""

import math

import warp as wp

from warpdem.contact.laws import normal_stiffness
from warpdem.contact.spring_walk import scatter_entries, wall_rows
from warpdem.contact.keys import check_linear
from warpdem.contact.model import MEAN_FORCE_FACTOR, ContactLaw
from warpdem.contact.springs import (
    SPRING_HISTORY,
    SpringHistory,
    SpringParams,
    spring_forces,
    spring_pair,
    spring_params,
)
from warpdem.types import Real


@wp.struct
class LinearParams:
    """Constants of the linear law in the current phase."""

    young: Real
    """Contact Young's modulus Y [Pa]."""
    stiffness_ratio: Real
    """alpha = k_s / k_n [-]."""
    springs: SpringParams
    """Friction, rolling, twisting, dt (warpdem/contact/springs.py)."""


@wp.func
def linear_stiffness(radius_a: Real, radius_b: Real, overlap: Real,
                     params: LinearParams) -> wp.vec2d:
    """(F_n = k_n u [N], k_s = alpha k_n [N/m])."""
    kn = normal_stiffness(radius_a, radius_b, params.young)
    return wp.vec2d(kn * overlap, params.stiffness_ratio * kn)


@wp.func
def linear_wall(radius: Real, overlap: Real, params: LinearParams) -> wp.vec2d:
    """(F = Y R u [N], k = Y R [N/m]) on a frictionless plane."""
    k_wall = params.young * radius
    return wp.vec2d(k_wall * overlap, k_wall)


def build_params(material, dt: float) -> LinearParams:
    params = LinearParams()
    params.young = float(material.young_modulus)
    params.stiffness_ratio = float(material.stiffness_ratio)
    params.springs = spring_params(material, dt)
    return params


@wp.func
def native_constants(params: LinearParams) -> wp.vec2d:
    """(Y, alpha): the constants the native walk takes (warpdem/contact/spring_walk.py)."""
    return wp.vec2d(params.young, params.stiffness_ratio)


@wp.func
def native_wall_modulus(params: LinearParams) -> Real:
    """Y: the wall modulus the native wall pass takes."""
    return params.young


def time_step(material, r_min: float, dt_factor: float) -> float:
    """dt_factor min(R) sqrt(rho / Y) [s]."""
    return dt_factor * r_min * math.sqrt(material.density / material.young_modulus)


LAW = ContactLaw(
    name="linear", doc=__doc__, history=SPRING_HISTORY, history_type=SpringHistory,
    params_type=LinearParams,
    pair=spring_pair(linear_stiffness), forces=spring_forces(linear_stiffness),
    wall=linear_wall, check=check_linear, build_params=build_params, time_step=time_step,
    stiffness_scale=lambda material, r_mean: material.young_modulus * r_mean,
    # u / R = f / (k_n R) with k_n = Y R for equal spheres (paper eq. 4)
    overlap_ratio=lambda material, stress: MEAN_FORCE_FACTOR * stress / material.young_modulus,
    mean_pair_stiffness=lambda material, r_mean: (material.young_modulus * r_mean,
                                                  material.stiffness_ratio),
    native_scatter=scatter_entries(LinearParams, "linear", native_constants),
    native_walls=wall_rows(LinearParams, "linear", native_wall_modulus))
