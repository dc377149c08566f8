"""Small triaxial tests through the CLI and in-process: files, servo, dilatancy, trends."""

import json

import numpy as np
import pytest

from cli_helpers import run_cli
from mpi4py import MPI

from warpdem.apps.triax import Triaxial
from warpdem.phases import SHEAR
from warpdem.config import load_config
from warpdem.io.results import CURVE_COLUMNS, read_results
from restart_helpers import assert_same_results

pytestmark = pytest.mark.integration  # whole runs: left out by run_tests.sh --fast

SUMMARY_KEYS = ["mode", "confining_pressure", "particles", "ranks", "steps", "wall_time_s",
                "porosity_initial", "young_modulus", "young_modulus_50", "poisson_ratio",
                "peak_friction_angle_deg", "dilatancy_angle_deg", "inertial_number",
                "stiffness_number", "particle_steps_per_second"]
SERIES_KEYS = ["step", "time", "phase", "axial_strain", "volumetric_strain", "stress_xx",
               "stress_yy", "stress_zz", "deviator_stress", "mean_stress", "porosity",
               "coordination_number", "unbalanced_force", "kinetic_energy", "wall_lower",
               "wall_upper", "wall_force"]


@pytest.fixture(scope="module")
def compression(tmp_path_factory):
    out = tmp_path_factory.mktemp("compression")
    result = run_cli("triax", "--preset", "tiny", "--output-dir", str(out),
                     "--set", "output.plots=true")
    assert result.returncode == 0, result.stderr
    return out, result


def test_compression_writes_documented_files(compression):
    """Write config.toml, summary.json, results.h5, curves.csv and plots with their keys."""
    out, result = compression
    summary = json.loads((out / "summary.json").read_text())
    assert set(SUMMARY_KEYS) <= set(summary)
    assert summary["mode"] == "compression" and summary["particles"] == 300
    series, final, attrs = read_results(out / "results.h5")
    assert set(SERIES_KEYS) <= set(series)
    assert np.array_equal(final["pid"], np.arange(300))
    assert final["position"].shape == (300, 3)
    assert "[material]" in attrs["config"]
    header = (out / "curves.csv").read_text().splitlines()[0].split(",")
    assert header == CURVE_COLUMNS
    assert (out / "plots" / "response.png").stat().st_size > 1000
    assert load_config(out / "config.toml") == load_config(preset="tiny", assignments=[
        "output.plots=true"])
    assert "peak friction angle" in result.stdout


def test_the_contact_stress_of_the_consolidated_sample_equals_the_wall_stress(compression):
    """Love-Weber over every contact (sphere-sphere: force on the partner times the branch
    vector; sphere-wall: force on the wall times the centre's distance to the wall plane)
    equals the wall stress in static equilibrium (sum over spheres of (x_c - x_p) (x) f_c =
    sum over wall contacts of x_c (x) f_c when every sphere's forces balance). The residual is
    the spheres' net forces (unbalanced force below the tiny preset's servo.unbalanced_limit =
    0.02 of the mean contact force at the end of consolidation), measured 0.01-0.3 % on this
    sample: 1 %. The
    sphere-sphere contacts alone carry about 2 r / L = 14 % less here."""
    out, _ = compression
    summary = json.loads((out / "summary.json").read_text())
    walls = np.array(summary["stress_initial"])
    contacts = np.array(summary["contact_stress_initial"])
    assert np.all(np.abs(contacts - walls) < 0.01 * walls), (contacts, walls)


def test_servo_holds_lateral_stress_and_sample_contracts_then_dilates(compression):
    """Hold sigma_xx, sigma_yy near sigma_r in shear; contract first, then dilate."""
    out, _ = compression
    series, _, _ = read_results(out / "results.h5")
    shear = series["phase"] == SHEAR
    for key in ("stress_xx", "stress_yy"):
        error = np.abs(series[key][shear] - 1.0e5) / 1.0e5
        assert error.mean() < 0.03 and error.max() < 0.08, key
    ev = series["volumetric_strain"][shear]
    peak = int(np.argmax(ev))
    assert ev[peak] > 0, "no initial contraction"
    assert ev[-1] < ev[peak] - 1e-3, "no dilation after the contraction"
    q = series["deviator_stress"][shear]
    assert q.max() > 0.5e5


def test_shear_starts_without_a_jump(compression):
    """The axial walls start from rest (test.rate_ramp_steps = 100): over the first 0.2 % of
    axial strain q rises without dropping by more than 1 % of sigma_r between rows, and q at
    0.05 % stays below q at 0.1 %. A wall started at full speed (the tiny test, ramp 0)
    overshoots to 116 kPa at 0.03 % and drops 12.6 kPa between rows: both bounds fail."""
    out, _ = compression
    series, _, _ = read_results(out / "results.h5")
    shear = series["phase"] == SHEAR
    ea = series["axial_strain"][shear]
    q = series["deviator_stress"][shear]
    early = ea <= 2e-3
    assert early.sum() > 10
    assert np.min(np.diff(q[early])) > -0.01 * 1.0e5
    assert q[ea <= 5e-4].max() < np.interp(1e-3, ea, q)


def test_extension_runs_and_unloads_axially(tmp_path):
    """Run the extension test: axial stress falls below sigma_r, axial strain negative."""
    result = run_cli("triax", "--preset", "tiny", "--output-dir", str(tmp_path),
                     "--set", "test.mode=extension")
    assert result.returncode == 0, result.stderr
    series, _, _ = read_results(tmp_path / "results.h5")
    shear = series["phase"] == SHEAR
    assert series["axial_strain"][shear][-1] < -0.04
    assert series["deviator_stress"][shear].min() < -0.3e5
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["mode"] == "extension" and summary["peak_friction_angle_deg"] > 10
    # E50 from half the rise to the peak, not from a start-up jump: with the ramp E50 / E is
    # 2.1 here (the peak comes early in extension, so half of it falls where the sample is
    # stiffest); with the wall at full speed at once it was 453 / 13 MPa = 34
    assert 0.2 * summary["young_modulus"] < summary["young_modulus_50"] \
        < 4.0 * summary["young_modulus"]


def test_gather_sum_gives_the_scatter_bits(tmp_path):
    """Sum pair forces per particle through per-pair results (the GPU form) and get the CPU
    scatter's results bit for bit: the same additions in the same order (contact kernels)."""
    runs = {}
    for mode in ("scatter", "gather"):
        runs[mode] = tmp_path / mode
        result = run_cli("triax", "--preset", "tiny", "--output-dir", str(runs[mode]), "--set",
                         "test.axial_strain=0.03", "--set", f"run.pair_sum={mode}")
        assert result.returncode == 0, result.stderr
    series, _, _ = read_results(runs["scatter"] / "results.h5")
    assert (series["phase"] == SHEAR).sum() > 20
    assert_same_results(runs["scatter"], runs["gather"])


def test_densification_lowers_friction_until_the_target_porosity(tmp_path):
    """With prepare.target_porosity the consolidation lowers the friction (YADE's
    triax-tutorial procedure) until the porosity is at most the target, then shears with the
    material friction; the tiny sample's own porosity is about 0.46."""
    result = run_cli("triax", "--preset", "tiny", "--output-dir", str(tmp_path), "--set",
                     "prepare.target_porosity=0.45", "--set", "test.axial_strain=0.01")
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["porosity_initial"] <= 0.45
    line = [x for x in result.stderr.splitlines() if "<= 0.4500 with friction" in x]
    assert line, result.stderr[-2000:]
    friction = float(line[0].split("with friction")[1].split()[0])
    assert friction < 20.0  # started at material.generation_friction_angle_deg


def test_densification_to_an_impossible_porosity_stops_with_a_clear_error(tmp_path):
    """Stop once the friction is negligible and the sample has settled above the target."""
    result = run_cli("triax", "--preset", "tiny", "--output-dir", str(tmp_path), "--set",
                     "prepare.target_porosity=0.2")
    assert result.returncode == 3
    assert "preparation failed" in result.stderr and "cannot be that dense" in result.stderr
    assert (tmp_path / "results.h5").is_file()


def peak_friction(**material):
    sets = [f"material.{k}={v}" for k, v in material.items()]
    config = load_config(preset="tiny", assignments=sets + ["test.axial_strain=0.04"])
    return Triaxial(config, MPI.COMM_SELF).run()["peak_friction_angle_deg"]


def test_peak_friction_grows_with_particle_friction():
    """Raise phi_m when the inter-particle friction angle goes from 5 to 40 degrees."""
    low = peak_friction(friction_angle_deg=5.0)
    high = peak_friction(friction_angle_deg=40.0)
    assert high > low + 3.0, (low, high)


def test_peak_friction_grows_with_rolling_stiffness():
    """Raise phi_m when alpha_r goes from 0 to 1.5 (paper Figure 11)."""
    low = peak_friction(rolling_stiffness=0.0)
    high = peak_friction(rolling_stiffness=1.5)
    assert high > low + 1.0, (low, high)


def test_imported_packing_text_and_h5(tmp_path, compression):
    """Import a packing as 'x y z r' text and from results.h5; box fitted around it."""
    out, _ = compression
    _, final, _ = read_results(out / "results.h5")
    text = tmp_path / "packing.txt"
    from warpdem.packing import write_packing
    write_packing(text, final["position"], final["radius"])
    for source in (text, out / "results.h5"):
        target = tmp_path / source.suffix[1:]
        result = run_cli("triax", "--preset", "tiny", "--output-dir", str(target),
                         "--set", f"sample.packing_file='{source}'",
                         "--set", "test.axial_strain=0.01")
        assert result.returncode == 0, result.stderr
        summary = json.loads((target / "summary.json").read_text())
        assert summary["particles"] == 300
        assert "imported" in result.stderr


def test_analyze_recomputes_summary(compression, tmp_path):
    """Recompute the summary values from results.h5 with `analyze DIR`."""
    out, _ = compression
    result = run_cli("analyze", str(out), "--elastic-strain", "0.003")
    assert result.returncode == 0, result.stderr
    values = json.loads(result.stdout)
    assert values["peak_friction_angle_deg"] == pytest.approx(
        json.loads((out / "summary.json").read_text())["peak_friction_angle_deg"])
    assert run_cli("analyze", str(tmp_path)).returncode == 2


