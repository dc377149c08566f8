"""Bad input exits 2 with one line naming the key, value and rule; nothing is written."""

import json

import pytest

from cli_helpers import run_cli

pytestmark = pytest.mark.integration  # whole runs: left out by run_tests.sh --fast


@pytest.mark.parametrize("assignment, fragment", [
    ("sample.radius_mean=-1e-4", "sample.radius_mean = -0.0001: must be a positive radius"),
    ("sample.box_porosity=1.2", "sample.box_porosity = 1.2: must be in (0, 1)"),
    ("material.friction_angle_deg=90", "material.friction_angle_deg = 90.0: must be in [0, 90)"),
    ("test.strain_rate=0", "test.strain_rate = 0.0: must be > 0"),
    ("test.mode=shear", "test.mode = 'shear': must be 'compression' or 'extension' or 'cyclic'"),
    ("material.frction_angle_deg=30", "did you mean 'friction_angle_deg'"),
    ("sample.particles=100000000", "sample.particles = 100000000"),
    ("sample.packing_file='nope.txt'", "file not found"),
    ("run.device=gpu", "run.device = 'gpu'"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, assignment, fragment):
    """Reject one bad setting with exit 2, one line, no traceback, no output directory."""
    out = tmp_path / "out"
    result = run_cli("triax", "--preset", "tiny", "--output-dir", str(out), "--set", assignment)
    assert result.returncode == 2
    lines = [line for line in result.stderr.splitlines() if "CUDA" not in line]
    assert len(lines) == 1, result.stderr
    assert fragment in lines[0]
    assert "Traceback" not in result.stderr
    assert not out.exists()


def test_malformed_and_missing_config_files(tmp_path):
    """Reject a malformed TOML file and a missing one with exit 2."""
    bad = tmp_path / "bad.toml"
    bad.write_text("[test\nmode = 1")
    for path, fragment in ((bad, "malformed TOML"), (tmp_path / "none.toml", "file not found")):
        result = run_cli("triax", "--config", str(path), "--output-dir", str(tmp_path / "o"))
        assert result.returncode == 2 and fragment in result.stderr
    assert not (tmp_path / "o").exists()


def test_bad_packing_file(tmp_path):
    """Reject a packing file with a malformed line, naming the line."""
    packing = tmp_path / "p.txt"
    packing.write_text("# x y z r\n0 0 0 1e-4\n1 2 three 4\n")
    result = run_cli("triax", "--set", f"sample.packing_file='{packing}'", "--output-dir",
                     str(tmp_path / "o"))
    assert result.returncode == 2 and "line 3" in result.stderr


def test_unknown_preset():
    """Reject an unknown preset with a hint."""
    result = run_cli("triax", "--preset", "quik")
    assert result.returncode == 2 and "did you mean 'quick'" in result.stderr


def test_too_many_particles_for_the_box():
    """Refuse a cloud that cannot be placed: exit 2 naming the rule."""
    result = run_cli("triax", "--preset", "tiny", "--set", "sample.cloud_porosity=0.41",
                     "--set", "sample.box_porosity=0.40", "--output-dir", "/tmp/never-made")
    assert result.returncode == 2 and "sample." in result.stderr


def test_bench_prints_one_json_line():
    """Print one JSON line with the documented keys."""
    result = run_cli("bench", "--particles", "300", "--steps", "50")
    assert result.returncode == 0, result.stderr
    record = json.loads(result.stdout.strip().splitlines()[-1])
    for key in ("particles", "ranks", "steps", "dtype", "particle_steps_per_second",
                "contacts_per_particle", "stage_seconds"):
        assert key in record
    assert record["particles"] == 300 and record["dtype"] == "float64"
    assert record["contacts_per_particle"] > 2.5


def test_unstable_run_stops_with_step_and_phase_and_keeps_records(tmp_path):
    """Stop a run whose kinetic energy blows up (a dynamic shear at 1e5 /s) with exit 3, keep
    the series, and write the status and no values into summary.json."""
    out = tmp_path / "out"
    result = run_cli("triax", "--preset", "tiny", "--output-dir", str(out),
                     "--set", "test.allow_dynamic=true", "--set", "test.strain_rate=1e5")
    assert result.returncode == 3, result.stderr[-2000:]
    assert "unstable run" in result.stderr and "phase shear" in result.stderr
    assert "at step" in result.stderr
    assert (out / "results.h5").exists() and (out / "curves.csv").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "unstable" and "peak_friction_angle_deg" not in summary


def test_bench_profile_and_bad_packing(tmp_path):
    """Print the stage table with --profile; refuse a missing --packing file with exit 2."""
    result = run_cli("bench", "--particles", "200", "--steps", "20", "--profile")
    assert result.returncode == 0, result.stderr
    assert "us/step" in result.stderr and "forces" in result.stderr
    missing = run_cli("bench", "--packing", str(tmp_path / "none.txt"))
    assert missing.returncode == 2
    assert "--packing" in missing.stderr and "file not found" in missing.stderr


@pytest.mark.parametrize("args, message", [
    (["--tile", "0"], "--tile 0: must be an integer in [1, 20]"),
    (["--tile", "21"], "--tile 21: must be an integer in [1, 20]"),
    (["--tile", "two"], "argument --tile: invalid int value: 'two'"),
    (["--set", "sample.spatial_order=3"], "sample.spatial_order = 3: must be of type bool"),
])
def test_bench_bad_tile_and_settings_exit_2(args, message):
    result = run_cli("bench", "--particles", "200", "--steps", "5", *args)
    assert result.returncode == 2 and message in result.stderr


@pytest.mark.parametrize("boundary", ["walls", "periodic"])
def test_bench_tile_copies_the_prepared_sample(boundary):
    """--tile 2: eight copies of the 200-sphere sample are timed, as dense as the sample (the
    same porosity in a box twice as long; mirrored copies between walls, translated ones in a
    cell) and as connected (translated copies between walls lost a fifth of the contacts, and
    a cell fitted around them gained a third of the volume: docs/performance.md "Tiles")."""
    records = []
    for tile in ("1", "2"):
        result = run_cli("bench", "--particles", "200", "--steps", "5", "--tile", tile,
                         "--set", f'sample.boundary="{boundary}"')
        assert result.returncode == 0, result.stderr
        records.append(json.loads(result.stdout.strip().splitlines()[-1]))
    one, tiled = records
    assert tiled["particles"] == 1600 and tiled["tile"] == 2
    assert abs(tiled["porosity"] - one["porosity"]) < 1e-3
    assert tiled["contacts_per_particle"] > 0.9 * one["contacts_per_particle"]


HERTZ_QUICK = ["--set", "material.contact_law=\"hertz_mindlin\"", "--set",
               "prepare.expand_stress=0.0", "--set", "prepare.max_multiplier=1.001", "--set",
               "prepare.final_max_multiplier=1.0002"]
"""The quick preset with Hertz-Mindlin contacts, expanded straight to sigma_r with gentler
growth (the paper preset's 10 kPa expansion did not settle with Hertz contacts,
docs/triaxial.md)."""


@pytest.mark.parametrize("law", ["linear", "hertz_mindlin"])
def test_quick_preset_runs_with_each_law(tmp_path, law):
    """A quick-preset compression through the CLI with each contact law."""
    settings = HERTZ_QUICK if law == "hertz_mindlin" else []
    result = run_cli("triax", "--preset", "quick", "--output-dir", str(tmp_path), *settings)
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert 30.0 < summary["peak_friction_angle_deg"] < 60.0
    assert 0.0 < summary["dilatancy_angle_deg"] < 30.0
    assert (summary["chang_young_modulus"] is None) == (law == "hertz_mindlin")
