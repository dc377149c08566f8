"""E, E50 and nu from synthetic shear curves with known values; the wall-speed ramp."""

import numpy as np
import pytest

from warpdem.analysis import analyze, secant_modulus_50
from warpdem.config import TestConfig as Settings
from warpdem.phases import SHEAR as PHASE_SHEAR
from warpdem.walls.servo import WallServo


def series_from(axial: np.ndarray, q: np.ndarray, lateral: float, poisson: float) -> dict:
    """A recorded series whose shear rows have log axial strain ``axial`` (|eps_a|, signed by
    the caller), deviator ``q`` and lateral strain -poisson eps_a, lateral stress fixed."""
    n = len(axial)
    length0 = 1e-3
    z = length0 * np.exp(-axial)
    x = length0 * np.exp(poisson * axial)
    lower = np.zeros((n, 3))
    upper = np.stack([x, x, z], axis=1)
    return {"phase": np.full(n, PHASE_SHEAR), "wall_lower": lower, "wall_upper": upper,
            "stress_xx": np.full(n, lateral), "stress_yy": np.full(n, lateral),
            "stress_zz": lateral + q, "porosity": np.full(n, 0.4),
            "coordination_number": np.full(n, 4.0)}


def bilinear(strain: np.ndarray, young: float, yield_strain: float, q0: float = 0.0):
    """q = q0 + E eps up to the yield strain, then a gentle hardening to a peak at 2 %, then
    softening: the shape of a dense sand's curve with a known initial modulus."""
    qy = young * yield_strain
    q = np.where(strain < yield_strain, young * strain,
                 qy + 0.05 * young * (strain - yield_strain))
    peak = qy + 0.05 * young * (0.02 - yield_strain)
    q = np.where(strain > 0.02, peak - 0.02 * young * (strain - 0.02), q)
    return q0 + q


@pytest.mark.parametrize("mode", ["compression", "extension"])
def test_young_poisson_and_e50_of_a_bilinear_curve(mode):
    """E is the slope over 0-0.2 % (linear there: exact to rounding), nu the lateral ratio,
    E50 the secant to half the rise to the peak (on the linear part, so E50 = E), in both
    modes and with rows 7e-5 apart that bracket the half-peak crossing."""
    sign = 1.0 if mode == "compression" else -1.0
    strain = np.arange(0, 0.05, 7e-5)
    young, yield_strain = 60e6, 0.004
    q = bilinear(strain, young, yield_strain)
    values = analyze(series_from(sign * strain, sign * q, 100e3, 0.25), Settings(mode=mode))
    assert values["young_modulus"] == pytest.approx(young, rel=1e-9)
    assert values["poisson_ratio"] == pytest.approx(0.25, abs=1e-9)
    half_rise = 0.5 * q.max()
    assert half_rise < young * yield_strain
    assert values["young_modulus_50"] == pytest.approx(young, rel=1e-9)


def test_e50_ignores_an_initial_offset_and_interpolates_the_crossing():
    """E50 measures the rise from the first row (a 5 kPa offset changes nothing), with the
    crossing interpolated between rows; no rise gives NaN."""
    strain = np.array([0.0, 1e-3, 2e-3, 3e-3])
    q = 5e3 + np.array([0.0, 30e3, 50e3, 60e3])
    # half the rise is 30 kPa, reached exactly at 1e-3: E50 = 30e3 / 1e-3
    assert secant_modulus_50(strain, q) == pytest.approx(30e6)
    q2 = 5e3 + np.array([0.0, 20e3, 40e3, 60e3])
    # 30 kPa lies halfway between rows 1 and 2: eps50 = 1.5e-3
    assert secant_modulus_50(strain, q2) == pytest.approx(30e3 / 1.5e-3)
    assert np.isnan(secant_modulus_50(strain, np.full(4, 5e3)))


def test_wall_rate_ramps_from_rest_with_the_stated_time_constant():
    """rate_n = target (1 - (1 - 1/tau)^n) (YADE strainDamping = 1 - 1/tau); tau = 0 jumps."""
    servo = WallServo(np.zeros(3), np.full(3, 1e-3))
    servo.set_strain_rate(2, 10.0, ramp_steps=100.0)
    for _ in range(250):
        servo.advance(np.zeros(6), np.zeros(6), 1e-8)
    assert servo.current_rate[2] == pytest.approx(10.0 * (1.0 - 0.99**250), rel=1e-12)
    servo.set_strain_rate(2, 10.0, ramp_steps=0.0)
    servo.advance(np.zeros(6), np.zeros(6), 1e-8)
    assert servo.current_rate[2] == 10.0
