"""sweep: one prepared sample reused, results equal standalone runs, resume skips, Mohr fit."""

import csv
import math
import subprocess
import sys

import pytest

from warpdem.apps.sweep import mohr_envelope, parse_vary, plan
from warpdem.config import ConfigError
from restart_helpers import assert_same_results

pytestmark = pytest.mark.integration  # whole runs: left out by run_tests.sh --fast

CLI = [sys.executable, "-m", "warpdem"]
BASE = ["--preset", "tiny", "--set", "test.axial_strain=0.02"]


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    result = subprocess.run(CLI + ["sweep", *BASE, "--vary", "material.friction_angle_deg=10,40",
                                   "--output-dir", str(out)],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    return out, result


def test_sweep_prepares_once_and_tables_every_test(swept):
    """Prepare one sample for two friction angles and table both tests."""
    out, result = swept
    assert result.stderr.count("sample prepared") == 1
    with open(out / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["material.friction_angle_deg"] for r in rows] == ["10", "40"]
    assert float(rows[1]["peak_friction_angle_deg"]) > float(rows[0]["peak_friction_angle_deg"])
    assert (out / "plots" / "values.png").exists() and (out / "plots" / "responses.png").exists()


def test_reused_sample_gives_the_standalone_result(swept, tmp_path):
    """Match, bit for bit, a standalone triax run with the same settings."""
    out, _ = swept
    result = subprocess.run(CLI + ["triax", *BASE, "--set", "material.friction_angle_deg=40",
                                   "--output-dir", str(tmp_path)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert_same_results(tmp_path, out / "material.friction_angle_deg=40")


def test_sweep_resume_skips_finished_tests(swept):
    """Skip tests whose summary.json exists and rebuild the same table."""
    out, _ = swept
    before = (out / "sweep.csv").read_text()
    result = subprocess.run(CLI + ["sweep", *BASE, "--vary", "material.friction_angle_deg=10,40",
                                   "--output-dir", str(out)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert result.stderr.count("skipped") == 2 and "sample prepared" not in result.stderr
    assert (out / "sweep.csv").read_text() == before


def test_plan_grid_zip_and_bad_values():
    """Build grids and zips; reject unequal zips and invalid values before running."""
    base = {"config": None, "preset": "tiny", "set": []}
    vary = parse_vary(["material.friction_angle_deg=10,20", "material.rolling_stiffness=0,1"])
    assert len(plan(base, vary, zipped=False)) == 4
    assert len(plan(base, vary, zipped=True)) == 2
    with pytest.raises(ConfigError, match="same length"):
        plan(base, parse_vary(["material.friction_angle_deg=10,20",
                               "material.rolling_stiffness=0"]), zipped=True)
    with pytest.raises(ConfigError, match="material.friction_angle_deg"):
        plan(base, parse_vary(["material.friction_angle_deg=10,95"]), zipped=False)


def test_mohr_coulomb_envelope_recovers_the_friction_angle():
    """Fit s1 = K s3 through circles made with a known 35 degree envelope."""
    k = (1 + math.sin(math.radians(35))) / (1 - math.sin(math.radians(35)))
    rows = [{"confining_pressure": s3, "peak_deviator_stress": (k - 1) * s3}
            for s3 in (100e3, 300e3, 500e3)]
    phi, _, _ = mohr_envelope(rows)
    assert phi == pytest.approx(35.0, abs=1e-9)


def test_plan_varies_the_hertz_mindlin_keys():
    """sweep (and calibrate, which builds its tests the same way) vary the second law's keys;
    a bad value is refused by the law's own check before anything runs."""
    base = {"config": None, "preset": "tiny",
            "set": ["material.contact_law=\"hertz_mindlin\""]}
    tests = plan(base, parse_vary(["material.shear_modulus=10e9,29e9",
                                   "material.poisson_ratio=0.2,0.3"]), True)
    assert [(t["config"].material.shear_modulus, t["config"].material.poisson_ratio)
            for t in tests] == [(10e9, 0.2), (29e9, 0.3)]
    with pytest.raises(ConfigError, match="material.poisson_ratio"):
        plan(base, parse_vary(["material.poisson_ratio=0.6"]), False)


def test_plan_varies_the_test_modes_and_shares_the_sample(tmp_path):
    """The protocol keys vary like any other, a bad one is refused before anything runs, and
    they leave the preparation key alone (one prepared sample for every mode); sweep.csv adds
    the mode values a row has."""
    from warpdem.apps.sweep import preparation_key, write_table

    base = {"config": None, "preset": "tiny", "set": ["test.axial_stress_max=4e5",
                                                      "test.cyclic_amplitude=0.004"]}
    tests = plan(base, parse_vary(["test.mode=compression,oedometer,cyclic,constant_p"]), False)
    assert [t["config"].test.mode for t in tests] == ["compression", "oedometer", "cyclic",
                                                     "constant_p"]
    assert len({preparation_key(t["config"]) for t in tests}) == 1
    with pytest.raises(ConfigError, match="test.b_value"):
        plan(base, parse_vary(["test.b_value=0.5,2"]), False)
    rows = [{"name": "a", "k0": 0.45}, {"name": "b"}]
    write_table(tmp_path / "sweep.csv", rows, [])
    header = (tmp_path / "sweep.csv").read_text().splitlines()[0].split(",")
    assert header[-2:] == ["k0", "status"] and "liquefaction_cycle" not in header
