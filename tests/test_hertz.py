"""Hertz-Mindlin law against closed forms (warpdem/contact/hertz_mindlin.py, docs/physics.md).

E = 2 G (1 + nu), E* = E / (2 (1 - nu^2)), G* = G / (2 (2 - nu)), R* = R_a R_b / (R_a + R_b).
"""

import math

import numpy as np
import pytest

from warpdem.config import ConfigError, MaterialConfig
from helpers import scene, set_owned

G, NU, RHO = 29.0e9, 0.25, 2600.0
E = 2.0 * G * (1.0 + NU)
E_STAR = E / (2.0 * (1.0 - NU**2))
G_STAR = G / (2.0 * (2.0 - NU))
HERTZ = {"contact_law": "hertz_mindlin", "shear_modulus": G, "poisson_ratio": NU}


def hertz_pair(r1, r2, overlap, **kwargs):
    d = r1 + r2 - overlap
    sim = scene([[0.0, 0.0, 0.0], [d, 0.0, 0.0]], [r1, r2], density=RHO, **HERTZ, **kwargs)
    sim.rebuild()
    return sim


def test_normal_force_follows_hertz():
    """F_n = 4/3 E* sqrt(R*) u^1.5 for unequal radii at three overlaps (slope 1.5 in log-log)."""
    r1, r2 = 1.0e-4, 0.6e-4
    r_star = r1 * r2 / (r1 + r2)
    forces = []
    for u in (1e-8, 4e-8, 1.6e-7):
        sim = hertz_pair(r1, r2, u)
        sim.compute_forces()
        f = sim.owned("force")
        expected = 4.0 / 3.0 * E_STAR * math.sqrt(r_star) * u**1.5
        # the overlap R1 + R2 - |d| carries ~1e-16 R / u ~ 1e-12 relative error
        assert f[1, 0] == pytest.approx(expected, rel=1e-9)
        assert f[0, 0] == pytest.approx(-expected, rel=1e-9)
        assert np.abs(f[:, 1:]).max() == 0.0
        forces.append(f[1, 0])
    assert math.log(forces[1] / forces[0]) / math.log(4.0) == pytest.approx(1.5, rel=1e-9)


def test_mindlin_tangential_stiffness():
    """One step of tangential sliding du gives F_t = k_t du, k_t = 8 G* sqrt(R* u)."""
    r1, r2, u = 1.0e-4, 0.6e-4, 1.0e-7
    sim = hertz_pair(r1, r2, u, friction_angle_deg=30.0)
    sim.set_dt(1.0e-9)
    speed = 1.0e-3
    set_owned(sim, "velocity", [[0, 0, 0], [0, speed, 0]])
    sim.compute_forces()
    k_t = 8.0 * G_STAR * math.sqrt(r1 * r2 / (r1 + r2) * u)
    f = sim.owned("force")[1]
    # positions are held, so the tangential displacement is exactly speed * dt
    assert f[1] == pytest.approx(-k_t * speed * sim.dt, rel=1e-9)
    # the stiffness follows the current overlap: 4 u gives 2 k_t
    sim4 = hertz_pair(r1, r2, 4 * u, friction_angle_deg=30.0)
    sim4.set_dt(1.0e-9)
    set_owned(sim4, "velocity", [[0, 0, 0], [0, speed, 0]])
    sim4.compute_forces()
    assert sim4.owned("force")[1][1] == pytest.approx(2.0 * f[1], rel=1e-9)


def test_coulomb_cap_with_hertz_normal_force():
    """Driven far enough, |F_t| stays at tan(phi) F_n."""
    r1, r2, u, phi = 1.0e-4, 1.0e-4, 1.0e-7, 20.0
    sim = hertz_pair(r1, r2, u, friction_angle_deg=phi)
    sim.set_dt(1.0e-8)
    set_owned(sim, "velocity", [[0, 0, 0], [0, 1.0, 0]])
    for _ in range(50):
        sim.compute_forces()
    f = sim.owned("force")[1]
    fn = 4.0 / 3.0 * E_STAR * math.sqrt(r1 * r2 / (r1 + r2)) * u**1.5
    assert f[0] == pytest.approx(fn, rel=1e-9)
    assert abs(f[1]) == pytest.approx(math.tan(math.radians(phi)) * fn, rel=1e-9)


def test_head_on_collision_lasts_hertz_contact_time():
    """An undamped head-on collision of equal spheres lasts Hertz's
    t_c = 2.9432 (15 m* / (16 E* sqrt(R*)))^(2/5) v^(-1/5) (v: approach speed)."""
    r, v = 1.0e-4, 0.1
    m = RHO * 4.0 / 3.0 * math.pi * r**3
    m_star, r_star = 0.5 * m, 0.5 * r
    t_c = 2.9432 * (15.0 * m_star / (16.0 * E_STAR * math.sqrt(r_star)))**0.4 * v**-0.2
    gap = 1.0e-9
    sim = scene([[-r - gap, 0, 0], [r + gap, 0, 0]], [r, r], density=RHO,
                velocities=[[0.5 * v, 0, 0], [-0.5 * v, 0, 0]], **HERTZ)
    sim.set_dt(t_c / 2000.0)
    touching, steps = 0, 0
    while steps < 10_000:
        sim.step()
        steps += 1
        x = sim.owned("position")
        if x[1, 0] - x[0, 0] < 2.0 * r:
            touching += 1
        elif touching:
            break
    # resolution: one step in 2000 at each end
    assert touching * sim.dt == pytest.approx(t_c, rel=2e-3)
    vel = sim.owned("velocity")
    # elastic: the spheres leave with their approach speed (leapfrog error O(dt^2))
    assert vel[1, 0] - vel[0, 0] == pytest.approx(v, rel=1e-4)


def test_hertz_wall_force():
    """A sphere pressed u into a rigid frictionless wall: F = 4/3 E/(1 - nu^2) sqrt(R) u^1.5,
    and the wall stiffness sum dF/du = 2 E/(1 - nu^2) sqrt(R u)."""
    r, u = 1.0e-4, 1.0e-7
    sim = scene([[0.0, 0.0, 0.0]], [r], density=RHO, lower=[-r + u, -1, -1], upper=[1, 1, 1],
                **HERTZ)
    sim.rebuild()
    sim.compute_forces()
    e_wall = E / (1.0 - NU**2)
    expected = 4.0 / 3.0 * e_wall * math.sqrt(r) * u**1.5
    assert sim.owned("force")[0, 0] == pytest.approx(expected, rel=1e-9)
    # fixed-point wall sums: resolution force_scale 2^-40 (relative 1e-12 here)
    assert sim.boundary.face_force[0] == pytest.approx(expected, rel=1e-9)
    assert sim.boundary.face_stiffness[0] == pytest.approx(2.0 * e_wall * math.sqrt(r * u),
                                                           rel=1e-9)


def test_bad_hertz_settings_give_one_line_errors():
    with pytest.raises(ConfigError, match="material.poisson_ratio"):
        MaterialConfig(contact_law="hertz_mindlin", poisson_ratio=0.5)
    with pytest.raises(ConfigError, match="material.shear_modulus"):
        MaterialConfig(contact_law="hertz_mindlin", shear_modulus=-1.0)
    with pytest.raises(ConfigError, match="did you mean 'hertz_mindlin'"):
        MaterialConfig(contact_law="hertz-mindlin")
