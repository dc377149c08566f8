"""calibrate: the multi-pressure response-surface search recovers known parameters from a
synthetic response with the paper's trends, reports unreachable targets, validates its
input, and runs end to end on real tests."""

import math
import subprocess
import sys

import numpy as np
import pytest

from warpdem.apps.calibrate import (Search, calibrate, fit_surface, parse_free, parse_targets)
from warpdem.config import ConfigError, load_config

CHENDE = ["peak_friction_angle_deg@100e3=36.2", "peak_friction_angle_deg@500e3=34.7",
          "dilatancy_angle_deg@100e3=12.8", "dilatancy_angle_deg@300e3=10.1",
          "dilatancy_angle_deg@500e3=9.7"]


def synthetic(params: dict, pressure: float, noise: float = 0.0) -> dict:
    """phi_m and psi growing with phi (Figure 9) and with alpha_r, saturating (Figure 11),
    falling with ln(sigma_r) (Table 1); ``noise`` adds a fixed pseudo-random error of that
    size per test, like a random sample's."""
    phi = params["material.friction_angle_deg"]
    ar = params["material.rolling_stiffness"]
    log_p = math.log(pressure / 100e3)
    wiggle = noise * math.sin(1e3 * phi + 7e2 * ar + pressure)
    return {"peak_friction_angle_deg": 16.0 + 0.5 * phi + 9.0 * (1 - math.exp(-3 * ar))
            - 0.9 * log_p + wiggle,
            "dilatancy_angle_deg": -6.0 + 0.45 * phi + 6.0 * (1 - math.exp(-3 * ar))
            - 1.9 * log_p + wiggle}


def evaluator(noise: float = 0.0):
    calls = []

    def evaluate(sets, targets):
        calls.append(len(sets))
        return [{t.label: synthetic(s, t.pressure, noise)[t.name] for t in targets}
                for s in sets]
    return evaluate, calls


def targets_from(truth: dict, tolerance: float = 1.0):
    items = []
    for name, p in (("peak_friction_angle_deg", 100e3), ("peak_friction_angle_deg", 500e3),
                    ("dilatancy_angle_deg", 100e3), ("dilatancy_angle_deg", 300e3),
                    ("dilatancy_angle_deg", 500e3)):
        items.append(f"{name}@{p}={synthetic(truth, p)[name]}+-{tolerance}")
    return parse_targets(items, 100e3)


@pytest.mark.parametrize("noise", [0.0, 0.3])
def test_search_recovers_known_parameters_in_few_tests(noise):
    """From targets made with phi = 31, alpha_r = 0.45 at 100/300/500 kPa (5 values, 1 deg
    tolerance): converge within 10 parameter sets (30 tests), also with 0.3 deg of noise."""
    truth = {"material.friction_angle_deg": 31.0, "material.rolling_stiffness": 0.45}
    targets = targets_from(truth)
    free = parse_free([])
    evaluate, _ = evaluator(noise)
    result = calibrate(targets, free, 30, lambda sets: evaluate(sets, targets))
    assert result["converged"], result["history"]
    assert result["tests"] <= 30
    for t in targets:
        assert abs(result["best"][t.label] - t.value) <= t.tolerance


def test_batches_run_in_parallel_and_still_converge():
    """Three rank groups: rounds of three sets, at least rho / 2 apart, converging to a 0.5 deg
    tolerance near a corner of the box (phi = 18, alpha_r = 1.2)."""
    truth = {"material.friction_angle_deg": 18.0, "material.rolling_stiffness": 1.2}
    targets = targets_from(truth, 0.5)
    evaluate, calls = evaluator()
    result = calibrate(targets, parse_free([]), 60, lambda sets: evaluate(sets, targets),
                       batch=3)
    assert result["converged"] and result["tests"] <= 60
    assert 3 in calls[1:]


def test_unreachable_targets_end_with_the_best_compromise():
    """phi_m 36 deg at 100 kPa with psi 20 deg cannot both hold: stop (stalled or budget)
    not converged, within the budget, with the best set reported."""
    targets = parse_targets(["peak_friction_angle_deg@100e3=36+-0.5",
                             "dilatancy_angle_deg@100e3=25+-0.5"], 100e3)
    evaluate, _ = evaluator()
    result = calibrate(targets, parse_free([]), 45, lambda sets: evaluate(sets, targets))
    assert not result["converged"] and result["tests"] <= 45
    assert result["reason"] in ("stalled", "budget") and result["best"]["score"] > 1


def test_response_surface_is_exact_for_a_quadratic():
    """A quadratic in two variables is reproduced to rounding from 12 points."""
    rng = np.random.default_rng(3)
    u = rng.random((12, 2))
    f = 1 + 2 * u[:, 0] - u[:, 1] + 3 * u[:, 0] * u[:, 1] - 0.5 * u[:, 1] ** 2
    model = fit_surface(u, f, np.ones(12))
    test = rng.random((5, 2))
    expect = 1 + 2 * test[:, 0] - test[:, 1] + 3 * test[:, 0] * test[:, 1] - 0.5 * test[:, 1] ** 2
    assert np.allclose(model(test), expect, atol=1e-10)


def test_first_design_and_trust_radius():
    """The first design is the centre plus d quarter steps; rho halves on a worse round."""
    search = Search(parse_targets(["dilatancy_angle_deg=10"], 1e5), 2)
    assert np.allclose(search.initial(), [[0.5, 0.5], [0.75, 0.5], [0.5, 0.75]])
    search.add([np.array([0.5, 0.5])], [np.array([12.0])])
    search.add([np.array([0.6, 0.5])], [np.array([13.0])])
    assert search.radius == pytest.approx(0.125)


def test_targets_and_free_parameters_are_validated():
    """Malformed targets and ranges are refused with the item named."""
    for bad in (["modulus=1"], ["dilatancy_angle_deg@x=1"], ["dilatancy_angle_deg=1+-0"],
                ["dilatancy_angle_deg=1", "dilatancy_angle_deg@1e5=2"], []):
        with pytest.raises(ConfigError, match="--target"):
            parse_targets(bad, 1e5)
    for bad in (["material.friction_angle_deg=40:10"], ["friction=1:2"],
                ["material.friction_angle_deg=a:b"]):
        with pytest.raises(ConfigError, match="--free"):
            parse_free(bad)
    k0 = parse_targets(["k0@2e5=0.45", "constrained_modulus=80e6"], 1e5)
    assert [(t.pressure, t.tolerance) for t in k0] == [(2e5, 0.02), (1e5, 0.05 * 80e6)]
    chende = parse_targets(CHENDE, 1e5)
    assert [t.pressure for t in chende] == [1e5, 5e5, 1e5, 3e5, 5e5]
    assert all(t.tolerance == 1.0 for t in chende)


def test_calibrate_runs_end_to_end(tmp_path):
    """Run the command on real tiny tests at two pressures, the first design and one more
    round; prepare one sample per pressure for all rounds (phi and alpha_r act after
    consolidation); write the table and the settings; a second run resumes from the finished
    tests."""
    command = [sys.executable, "-m", "warpdem", "calibrate", "--preset", "tiny", "--set",
               "test.axial_strain=0.02", "--target", "peak_friction_angle_deg@100e3=60",
               "--target", "dilatancy_angle_deg@200e3=30", "--budget", "8",
               "--output-dir", str(tmp_path)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert result.returncode == 4, result.stderr[-2000:]  # 60 / 30 deg: out of reach
    assert "after 8 tests" in result.stdout
    assert result.stderr.count("sample prepared") == 2
    rows = (tmp_path / "calibration.csv").read_text().splitlines()
    assert len(rows) == 5  # header and four parameter sets
    config = load_config(tmp_path / "calibrated.toml")
    assert 10 <= config.material.friction_angle_deg <= 40
    again = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert again.returncode == result.returncode
    assert again.stderr.count("done already, skipped") == 8
