"""calibrate: the paper's procedure recovers known parameters (synthetic responses), and runs
end to end on real tests."""

import math
import subprocess
import sys

import pytest

from warpdem.apps.calibrate import TARGET_NAMES, calibrate, parse_targets
from warpdem.config import ConfigError, config_to_dict, load_config


class ModelRunner:
    """Synthetic responses with the paper's trends: nu from Chang (eq. 14), E proportional to Y
    and growing with alpha (eq. 13 form), psi mainly from phi, phi_m from phi and alpha_r with
    saturation (Figures 9 and 11)."""

    def __init__(self):
        self.runs = 0

    def run(self, config, directory):
        self.runs += 1
        m = config.material
        a, y, phi, ar = m.stiffness_ratio, m.young_modulus, m.friction_angle_deg, \
            m.rolling_stiffness
        return {"poisson_ratio": (1 - a) / (2 + 3 * a),
                "young_modulus": 0.5 * y * a / (2 + 3 * a),
                "dilatancy_angle_deg": 0.45 * phi - 2.0 + 1.5 * (1 - math.exp(-3 * ar)),
                "peak_friction_angle_deg": 20.0 + 0.5 * phi + 12.0 * (1 - math.exp(-2 * ar))}


TRUTH = {"material.stiffness_ratio": 0.25, "material.young_modulus": 1.2e9,
         "material.friction_angle_deg": 30.0, "material.rolling_stiffness": 0.7}


def test_procedure_recovers_known_parameters(tmp_path):
    """Recover alpha, Y, phi and alpha_r from targets made with them, within tolerance."""
    truth = load_config(preset="tiny", assignments=[f"{k}={v}" for k, v in TRUTH.items()])
    targets = ModelRunner().run(truth, None)
    tolerances = {"young_modulus": 0.01 * targets["young_modulus"], "poisson_ratio": 0.002,
                  "peak_friction_angle_deg": 0.1, "dilatancy_angle_deg": 0.1}
    start = config_to_dict(load_config(preset="tiny"))  # alpha 0.1, Y 8e8, phi 22, alpha_r 0.6
    runner = ModelRunner()
    result = calibrate(start, targets, tolerances, 80, tmp_path, runner)
    assert result["converged"], result["history"][-3:]
    m = result["config"].material
    assert m.stiffness_ratio == pytest.approx(0.25, rel=0.03)
    assert m.young_modulus == pytest.approx(1.2e9, rel=0.05)
    assert m.friction_angle_deg == pytest.approx(30.0, abs=0.5)
    assert m.rolling_stiffness == pytest.approx(0.7, rel=0.1)
    assert runner.runs == len(result["history"]) <= 80


def test_unreachable_target_is_reported_not_converged(tmp_path):
    """Stop within the budget and report when phi_m cannot be reached (saturated alpha_r)."""
    targets = {"poisson_ratio": 0.3, "young_modulus": 5e7, "dilatancy_angle_deg": 10.0,
               "peak_friction_angle_deg": 80.0}
    tolerances = {"young_modulus": 1e6, "poisson_ratio": 0.01, "peak_friction_angle_deg": 0.5,
                  "dilatancy_angle_deg": 0.5}
    result = calibrate(config_to_dict(load_config(preset="tiny")), targets, tolerances, 30,
                       tmp_path, ModelRunner())
    assert not result["converged"]
    assert len(result["history"]) <= 30


def test_targets_are_validated():
    """Require all four targets as numbers."""
    with pytest.raises(ConfigError, match="missing"):
        parse_targets(["young_modulus=1e7"])
    with pytest.raises(ConfigError, match="must be one of"):
        parse_targets(["modulus=1"])
    assert set(parse_targets([f"{n}=1" for n in TARGET_NAMES])) == set(TARGET_NAMES)


def test_calibrate_runs_end_to_end(tmp_path):
    """Run the command on real tiny tests with a small budget; write the table and settings."""
    result = subprocess.run(
        [sys.executable, "-m", "warpdem", "calibrate", "--preset", "tiny", "--set",
         "test.axial_strain=0.02", "--target", "young_modulus=3e7", "--target",
         "poisson_ratio=0.3", "--target", "peak_friction_angle_deg=40", "--target",
         "dilatancy_angle_deg=10", "--budget", "5", "--output-dir", str(tmp_path)],
        capture_output=True, text=True, timeout=600)
    assert result.returncode in (0, 4), result.stderr[-2000:]
    assert (tmp_path / "calibrated.toml").exists()
    rows = (tmp_path / "calibration.csv").read_text().splitlines()
    assert 2 <= len(rows) <= 6
    load_config(tmp_path / "calibrated.toml")
