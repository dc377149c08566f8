"""The Python API (warpdem/api.py, docs/api.md): settings, a test scripted stage by stage with
the CLI's bits, its errors, and the examples on the tiny preset on one rank and two."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import warpdem.api as dem
from cli_helpers import MPIEXEC, run_cli
from warpdem.io.results import read_results

pytestmark = pytest.mark.integration  # whole runs: left out by run_tests.sh --fast

ROOT = Path(__file__).resolve().parent.parent
SHORT = {"test.axial_strain": 0.01}


def test_settings_from_dotted_keys_and_tables():
    """Dotted keys and tables override the preset; a bad key raises the CLI's one line."""
    config = dem.settings("tiny", values={"test.mode": "extension"},
                          material={"friction_angle_deg": 25.0})
    assert config.test.mode == "extension" and config.material.friction_angle_deg == 25.0
    assert config.sample.particles == 300
    with pytest.raises(dem.ConfigError, match="did you mean 'friction_angle_deg'"):
        dem.settings("tiny", values={"material.frction_angle_deg": 1.0})


def test_a_scripted_test_gives_the_clis_bits(tmp_path):
    """prepare, shear and save give the results.h5 of `triax` with the same settings."""
    config = dem.settings("tiny", values=SHORT)
    test = dem.TriaxialTest(config, output_dir=tmp_path / "api")
    test.prepare()
    result = test.shear()
    test.save()
    assert run_cli("triax", "--preset", "tiny", "--set", "test.axial_strain=0.01",
                   "--output-dir", str(tmp_path / "cli")).returncode == 0
    series, final, _ = read_results(tmp_path / "api" / "results.h5")
    want, want_final, _ = read_results(tmp_path / "cli" / "results.h5")
    for name in want:
        assert np.array_equal(series[name], want[name], equal_nan=True), name
        assert np.array_equal(result.series[name], want[name], equal_nan=True), name
    for name in want_final:
        assert np.array_equal(final[name], want_final[name]), name
    summary = json.loads((tmp_path / "cli" / "summary.json").read_text())
    assert result.summary["peak_friction_angle_deg"] == summary["peak_friction_angle_deg"]


def test_continue_shear_follows_the_last_stage(tmp_path):
    """A continuation's stages follow the first shear's: stage ids go on, the axial strain
    comes back to the asked threshold, and a test not sheared yet cannot continue."""
    config = dem.settings("tiny", values={"test.axial_strain": 0.02})
    test = dem.TriaxialTest(config)
    test.prepare()
    with pytest.raises(dem.ConfigError, match="has not sheared yet"):
        test.continue_shear(["z=rate:-400.0 until=axial_strain:0.0"])
    first = test.shear(stages=["x=stress:1e5 y=stress:1e5 z=rate:400.0 "
                               "until=axial_strain:0.01"])
    assert set(first.shear("stage")) == {0}
    result = test.continue_shear(["z=rate:-400.0 until=axial_strain:0.004"])
    stage = result.shear("stage")
    assert set(stage) == {0, 1}
    strain = result.shear("axial_strain")
    assert strain[stage == 0][-1] >= 0.01 and 0.0035 < strain[-1] <= 0.004
    assert result.summary["stages_completed"] == 2


def test_a_test_the_cli_refuses_is_refused():
    """The plan checks of the CLI apply to a scripted test."""
    with pytest.raises(dem.ConfigError, match="at least 100 spheres"):
        dem.TriaxialTest(dem.settings("tiny", values={"sample.particles": 20}))


@pytest.mark.parametrize("script", ["paper_test", "stress_path", "friction_study"])
@pytest.mark.parametrize("ranks", [1, 2])
def test_examples_run_on_the_tiny_preset(tmp_path, script, ranks):
    """Each example runs on the tiny preset, on one rank and under mpiexec on two."""
    command = [sys.executable, str(ROOT / "examples" / f"{script}.py"), "--preset", "tiny",
               "--output-dir", str(tmp_path / "out")]
    if ranks > 1:
        command = [MPIEXEC, "-n", str(ranks), *command]
    done = subprocess.run(command, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() and "Traceback" not in done.stderr
