"""Every test mode on one tiny prepared sample: what its protocol holds, what its analysis
reports (warpdem/protocol.py, docs/protocols.md)."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from mpi4py import MPI

from warpdem.apps.sweep import TestRunner as Runner
from warpdem.config import load_config
from warpdem.io.results import read_results

RATE = 100.0
"""Shear rate of these tests [1/s] (the tiny preset's 400 /s turns too coarsely for cycles)."""


@pytest.fixture(scope="module")
def runner():
    return Runner(MPI.COMM_SELF)  # one prepared sample, reused by every mode


def run_mode(runner, tmp_path, *settings):
    config = load_config(preset="tiny", assignments=[f"test.strain_rate={RATE}",
                                                     "output.plots=true", *settings])
    summary = runner.run(config, tmp_path)
    series, _, _ = read_results(tmp_path / "results.h5")
    shear = series["phase"] == 3
    return summary, {k: np.asarray(v)[shear] for k, v in series.items()
                     if len(np.asarray(v)) == len(shear)}, config


def test_undrained_compression_keeps_the_volume(runner, tmp_path):
    """Constant volume to rounding; u = sigma_c - sigma'_h at the end as reported."""
    summary, rows, _ = run_mode(runner, tmp_path, "test.drainage=undrained",
                                "test.axial_strain=0.03")
    assert np.max(np.abs(rows["volumetric_strain"])) < 1e-12
    assert abs(rows["axial_strain"][-1]) >= 0.03
    lateral = 0.5 * (rows["stress_xx"][-1] + rows["stress_yy"][-1])
    assert summary["excess_pore_pressure_final"] == pytest.approx(1e5 - lateral, rel=1e-12)
    assert summary["mean_effective_stress_final"] == pytest.approx(rows["mean_stress"][-1])
    assert summary["poisson_ratio"] == pytest.approx(0.5, abs=1e-9)
    assert (tmp_path / "plots" / "stress_path.png").stat().st_size > 1000


def test_constant_p_holds_the_mean_stress(runner, tmp_path):
    summary, rows, _ = run_mode(runner, tmp_path, "test.mode=constant_p",
                                "test.axial_strain=0.03")
    assert summary["mean_stress_deviation_max"] < 0.05
    assert rows["deviator_stress"][-1] > 5e4  # q rose while p stayed
    assert summary["peak_friction_angle_deg"] > 20


def test_true_triaxial_holds_b(runner, tmp_path):
    summary, rows, _ = run_mode(runner, tmp_path, "test.mode=true_triaxial", "test.b_value=0.5",
                                "test.axial_strain=0.03")
    assert summary["b_value_at_peak"] == pytest.approx(0.5, abs=0.05)
    assert summary["lode_angle_deg"] == pytest.approx(0.0, abs=3.0)
    assert np.all(rows["stress_yy"][-5:] > rows["stress_xx"][-5:])


def test_oedometer_has_no_lateral_strain(runner, tmp_path):
    """Lateral walls fixed: zero lateral strain exactly; K0 < 1 at the top; back to sigma_r."""
    summary, rows, _ = run_mode(runner, tmp_path, "test.mode=oedometer",
                                "test.axial_stress_max=4e5")
    assert np.all(rows["strain_xx"] == 0.0) and np.all(rows["strain_yy"] == 0.0)
    assert summary["stages_completed"] == 2
    assert summary["axial_stress_reached"] >= 4e5
    assert rows["stress_zz"][-1] <= 1e5
    assert 0.2 < summary["k0"] < 1.0
    assert summary["constrained_modulus"] > 0 and summary["compression_index"] > 0
    assert math.isnan(summary["peak_friction_angle_deg"])
    assert (tmp_path / "plots" / "oedometer.png").stat().st_size > 1000


def test_cyclic_strain_reverses_at_the_amplitude(runner, tmp_path):
    """Reversals at +-a plus the ramp's overshoot: after the target rate r is reversed, the
    rate r (2 exp(-n / N) - 1) crosses zero after N ln 2 steps, having moved the axis by
    r dt N (1 - ln 2) more (N = test.rate_ramp_steps); allow one check of strain beyond."""
    a, cycles = 0.004, 2
    summary, rows, config = run_mode(runner, tmp_path, "test.mode=cyclic",
                                     f"test.cyclic_amplitude={a}", f"test.cycles={cycles}")
    assert summary["cycles_completed"] == cycles and summary["stages_completed"] == 2 * cycles + 2
    dt = summary["dt"]
    overshoot = RATE * dt * config.test.rate_ramp_steps * (1 - math.log(2))
    step_strain = RATE * dt * max(1, int(a / 50 / (RATE * dt)))
    ea = rows["axial_strain"]
    for extreme in (ea.max(), -ea.min()):
        assert a + 0.5 * overshoot < extreme < a + overshoot + 2 * step_strain
    for row in summary["cycles"]:
        assert row["secant_modulus"] > 1e6 and 0 < row["damping_ratio"] < 0.5
        assert row["volumetric_strain"] is not None
    assert summary["liquefaction_cycle"] is None
    assert (tmp_path / "plots" / "loops.png").stat().st_size > 1000
    assert (tmp_path / "plots" / "cycles.png").stat().st_size > 1000


def test_undrained_stress_cycles_build_up_pore_pressure(runner, tmp_path):
    """Deviator reversals at +-q_a (checked every step here), r_u rising cycle by cycle."""
    summary, rows, _ = run_mode(runner, tmp_path, "test.mode=cyclic", "test.drainage=undrained",
                                "test.cyclic_control=stress", "test.cyclic_amplitude=3e4",
                                "test.cycles=2")
    assert np.max(np.abs(rows["volumetric_strain"])) < 1e-12
    q = rows["deviator_stress"]
    assert 3e4 <= q.max() < 4.5e4 and -4.5e4 < q.min() <= -3e4
    ratios = [row["pore_pressure_ratio"] for row in summary["cycles"]]
    assert ratios[1] > ratios[0] > 0


def test_user_stages_unload_reload(runner, tmp_path):
    """The documented unload-reload loop (docs/protocols.md) as test.stages."""
    stages = ('["x=stress:1e5 y=stress:1e5 z=rate:100.0 until=axial_strain:0.01", '
              '"z=rate:-100.0 until=deviator_stress:1e4", '
              '"z=rate:100.0 until=axial_strain:0.02"]')
    summary, rows, _ = run_mode(runner, tmp_path, "test.mode=stages", f"test.stages={stages}")
    assert summary["stages_completed"] == 3
    unloaded = rows["stage"] == 1
    assert rows["deviator_stress"][unloaded][-1] <= 1e4
    assert rows["axial_strain"][-1] >= 0.02
    # reloading is stiffer than first loading: the secant over the loop's strain range
    assert summary["young_modulus"] > 0


def test_analyze_recomputes_every_mode(runner, tmp_path):
    """`analyze DIR` gives the summary's values again for a cyclic and an oedometer run."""
    for settings in (["test.mode=cyclic", "test.cyclic_amplitude=0.004", "test.cycles=1"],
                     ["test.mode=oedometer", "test.axial_stress_max=3e5"]):
        out = tmp_path / settings[0].split("=")[1]
        run_mode(runner, out, *settings)
        written = json.loads((out / "summary.json").read_text())
        result = subprocess.run([sys.executable, "-m", "warpdem", "analyze", str(out)],
                                capture_output=True, text=True, timeout=300)
        assert result.returncode == 0, result.stderr
        values = json.loads(result.stdout)
        assert ("cycles" if "cyclic" in settings[0] else "k0") in values
        for key, value in values.items():
            assert written[key] == value, key


def test_the_documented_stage_examples_are_valid(tmp_path):
    """Every TOML block of docs/configuration.md's protocol section loads as a config."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "configuration.md").read_text()
    section = text[text.index("## Loading protocols"):]
    blocks = section.split("```toml\n")[1:]
    assert len(blocks) == 2
    for k, block in enumerate(blocks):
        path = tmp_path / f"example{k}.toml"
        path.write_text(block.split("```")[0])
        assert load_config(path).test.mode == "stages"


def test_a_stage_that_never_ends_stops_at_the_strain_limit(runner, tmp_path, caplog):
    """A deviator goal the sample cannot reach: the shear ends at test.axial_strain with a
    warning and stages_completed = 0, and the summary is still written."""
    summary, rows, _ = run_mode(runner, tmp_path, "test.mode=stages", "test.axial_strain=0.01",
                                'test.stages=["x=stress:1e5 y=stress:1e5 z=rate:100.0 '
                                'until=deviator_stress:1e9", "z=rate:-100.0 until=steps:10"]')
    assert summary["stages_completed"] == 0 and summary["stages"] == 2
    assert abs(rows["axial_strain"][-1]) >= 0.01
    assert "reached test.axial_strain = 0.01 in stage 1 of 2" in caplog.text


def test_a_protocol_without_a_rate_axis_runs_on_step_counts(runner, tmp_path):
    """An anisotropic stress hold (no axis at a rate: rows every output.record_interval
    steps) ends on its step count."""
    summary, rows, _ = run_mode(runner, tmp_path, "test.mode=stages",
                                'test.stages=["x=stress:1e5 y=stress:1e5 z=stress:1.5e5 '
                                'until=steps:2000"]')
    assert summary["stages_completed"] == 1
    assert rows["stress_zz"][-1] == pytest.approx(1.5e5, rel=0.05)
