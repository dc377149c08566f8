"""Hertz-Mindlin no-slip law (Hertz 1882; Mindlin 1949; as YADE's
Ip2_FrictMat_FrictMat_MindlinPhys / Law2_ScGeom_MindlinPhys_Mindlin and LAMMPS
``hertz/material`` with ``mindlin``; formulas in docs/physics.md).

Grains of one material with shear modulus G and Poisson's ratio nu (E = 2 G (1 + nu)):
E* = E / (2 (1 - nu^2)), G* = G / (2 (2 - nu)), R* = R_a R_b / (R_a + R_b);
F_n = 4/3 E* sqrt(R*) u^1.5; k_t = 8 G* sqrt(R* u), used incrementally with the Coulomb cap and
the rolling and twisting springs of warpdem/contact/springs.py (k_s replaced by k_t).
Frictionless rigid walls: E*_wall = E / (1 - nu^2), R* = R. Time step scale: the Rayleigh
time pi min(R) sqrt(rho / G) / (0.1631 nu + 0.8766).
"""

import math

import warp as wp

from warpdem.contact.keys import check_hertz_mindlin
from warpdem.contact.model import MEAN_FORCE_FACTOR, ContactLaw
from warpdem.contact.spring_walk import scatter_entries, wall_rows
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
class HertzMindlinParams:
    """Constants of the Hertz-Mindlin law in the current phase."""

    e_star: Real
    """E* of a grain pair [Pa]."""
    g_star: Real
    """G* of a grain pair [Pa]."""
    e_wall: Real
    """E* of a grain on a rigid wall [Pa]."""
    springs: SpringParams
    """Friction, rolling, twisting, dt (warpdem/contact/springs.py)."""


@wp.func
def hertz_stiffness(radius_a: Real, radius_b: Real, overlap: Real,
                    params: HertzMindlinParams) -> wp.vec2d:
    """(F_n = 4/3 E* sqrt(R* u) u [N], k_t = 8 G* sqrt(R* u) [N/m])."""
    root = wp.sqrt(radius_a * radius_b / (radius_a + radius_b) * overlap)
    return wp.vec2d(Real(4.0) / Real(3.0) * params.e_star * root * overlap,
                    Real(8.0) * params.g_star * root)


@wp.func
def hertz_wall(radius: Real, overlap: Real, params: HertzMindlinParams) -> wp.vec2d:
    """(F = 4/3 E*_wall sqrt(R u) u [N], dF/du = 2 E*_wall sqrt(R u) [N/m])."""
    root = wp.sqrt(radius * overlap)
    return wp.vec2d(Real(4.0) / Real(3.0) * params.e_wall * root * overlap,
                    Real(2.0) * params.e_wall * root)


@wp.func
def native_constants(params: HertzMindlinParams) -> wp.vec2d:
    """(E*, G*): the constants the native walk takes (warpdem/contact/spring_walk.py)."""
    return wp.vec2d(params.e_star, params.g_star)


@wp.func
def native_wall_modulus(params: HertzMindlinParams) -> Real:
    """E*_wall: the wall modulus the native wall pass takes."""
    return params.e_wall


def moduli(material) -> tuple[float, float, float]:
    """(E*, G*, E*_wall) [Pa] of the grain material."""
    g, nu = material.shear_modulus, material.poisson_ratio
    e = 2.0 * g * (1.0 + nu)
    return e / (2.0 * (1.0 - nu * nu)), g / (2.0 * (2.0 - nu)), e / (1.0 - nu * nu)


def build_params(material, dt: float) -> HertzMindlinParams:
    params = HertzMindlinParams()
    params.e_star, params.g_star, params.e_wall = moduli(material)
    params.springs = spring_params(material, dt)
    return params


def time_step(material, r_min: float, dt_factor: float) -> float:
    """dt_factor times the Rayleigh time of the smallest grain [s]."""
    nu = material.poisson_ratio
    rayleigh = math.pi * r_min * math.sqrt(material.density / material.shear_modulus) / (
        0.1631 * nu + 0.8766)
    return dt_factor * rayleigh


def overlap_ratio(material, stress: float) -> float:
    """u / R of equal spheres under the mean contact force f at ``stress`` [Pa]: from
    f = 4/3 E* sqrt(R/2) u^1.5 (R* = R / 2), u / R = (3 sqrt(2) f / (4 E* R^2))^(2/3)."""
    force = MEAN_FORCE_FACTOR * stress  # f / R^2
    return (3.0 * math.sqrt(2.0) * force / (4.0 * moduli(material)[0])) ** (2.0 / 3.0)


LAW = ContactLaw(
    name="hertz_mindlin", doc=__doc__, history=SPRING_HISTORY, history_type=SpringHistory,
    params_type=HertzMindlinParams,
    pair=spring_pair(hertz_stiffness), forces=spring_forces(hertz_stiffness), wall=hertz_wall,
    check=check_hertz_mindlin, build_params=build_params, time_step=time_step,
    stiffness_scale=lambda material, r_mean: moduli(material)[2] * r_mean,
    overlap_ratio=overlap_ratio,
    native_scatter=scatter_entries(HertzMindlinParams, "hertz_mindlin", native_constants),
    native_walls=wall_rows(HertzMindlinParams, "hertz_mindlin", native_wall_modulus))

