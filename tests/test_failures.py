"""Every failure is one line and the right exit code, on one rank and two: stages checked like
the named modes, stresses the material cannot carry, unstable tests inside studies, files that
cannot be written, SIGINT and SIGTERM, damaged checkpoints, targets no test reports."""

import json
import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from cli_helpers import MPIEXEC, one_error_line, run_cli
from restart_helpers import assert_same_results

pytestmark = pytest.mark.integration  # whole runs: left out by run_tests.sh --fast

SHORT = ["--preset", "tiny", "--set", "test.axial_strain=0.01"]
STAGE = 'test.stages=["x=stress:1e5 y=stress:1e5 {z} until={until}"]'


def stages(z: str, until: str) -> list[str]:
    return ["--set", "test.mode='stages'", "--set", STAGE.format(z=z, until=until)]


@pytest.mark.parametrize("z, until, fragment", [
    ("z=rate:7 z=rate:8", "axial_strain:0.01", "z= is given twice in one stage"),
    ("z=rate:-100", "axial_stress:1e7", "ends at once: axial_stress starts at 100000.0"),
    ("z=rate:100", "axial_strain:0.5", "never ends: the shear stops at test.axial_strain"),
    ("z=rate:1e-3", "axial_strain:0.01", "the shear plans 1.85e+08 steps"),
    ("z=rate:1e5", "axial_strain:0.01", "a strain rate of 100000.0 /s gives an inertial number"),
])
def test_stages_are_checked_like_named_modes(tmp_path, z, until, fragment):
    """A duplicated axis, a stage that ends at once or never, too many planned steps and a
    dynamic stage rate exit 2 before anything runs."""
    out = tmp_path / "out"
    one_error_line(run_cli("triax", *SHORT, *stages(z, until), "--output-dir", str(out)),
                   fragment)
    assert not out.exists()


def test_the_summary_inertial_number_is_the_shears(tmp_path):
    """A stage at half the preset's rate reports half its inertial number."""
    named = tmp_path / "named"
    staged = tmp_path / "staged"
    assert run_cli("triax", *SHORT, "--output-dir", str(named)).returncode == 0
    result = run_cli("triax", *SHORT, *stages("z=rate:200.0", "axial_strain:0.01"),
                     "--output-dir", str(staged))
    assert result.returncode == 0, result.stderr[-2000:]
    value = {d: json.loads((d / "summary.json").read_text())["inertial_number"]
             for d in (named, staged)}
    assert value[staged] == pytest.approx(0.5 * value[named], rel=1e-12)  # tiny: 400 /s


def test_a_stress_the_material_cannot_carry_is_refused(tmp_path):
    """1e12 Pa on 800 MPa grains (overlaps of thousands of radii) exits 2 before the run."""
    out = tmp_path / "out"
    one_error_line(run_cli("triax", *SHORT, "--set", "test.confining_pressure=1e12",
                           "--output-dir", str(out)), "this material is too soft")
    assert not out.exists()


def test_an_unstable_test_inside_a_sweep(tmp_path):
    """A sweep whose first test cannot prepare goes on with the other, tables both, keeps the
    failed one's records, prints one line for it and exits 3; the rerun reuses both."""
    command = ["sweep", *SHORT, "--vary", "prepare.max_steps=1000,2000000", "--output-dir",
               str(tmp_path)]
    result = run_cli(*command)
    assert result.returncode == 3, result.stderr[-2000:]
    lines = [line for line in result.stderr.splitlines() if line.startswith("warpdem:")]
    assert lines == ["warpdem: error: test 'prepare.max_steps=1000': preparation failed: "
                     "expand did not reach its goal in prepare.max_steps = 1000 steps; its "
                     "records are kept"]
    rows = (tmp_path / "sweep.csv").read_text().splitlines()
    assert rows[1].endswith(",preparation failed") and rows[2].endswith(",finished")
    with h5py.File(tmp_path / "prepare.max_steps=1000" / "results.h5") as f:
        assert len(f["series/step"]) > 0
    again = run_cli(*command)
    assert again.returncode == 3 and again.stderr.count("done already, skipped") == 2


@pytest.fixture
def small_disk(tmp_path):
    """A 256 kB tmpfs (root and mount rights needed; skipped without them)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mount)],
                          capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"no tmpfs mount here: {done.stderr.decode().strip()}")
    yield mount
    subprocess.run(["umount", str(mount)], check=True)


@pytest.mark.parametrize("ranks", [1, 2])
def test_a_full_disk_is_one_line(small_disk, ranks):
    """A run on a disk that fills up exits 2 with one line naming the file, on one rank and
    on two, and leaves no half-written file behind."""
    out = small_disk / "out"
    result = run_cli("triax", *SHORT, "--output-dir", str(out), ranks=ranks)
    lines = [line for line in result.stderr.splitlines() if not line.startswith("[")]
    assert result.returncode == 2, result.stderr[-2000:]
    assert lines == [f"warpdem: error: cannot write '{out}/checkpoint.h5': No space left on "
                     f"device; the last checkpoint is intact"], result.stderr[-2000:]
    assert sorted(p.name for p in out.iterdir()) == ["config.toml"]


def _signal_after_a_checkpoint(command: list[str], out, signum: int, pick):
    """Start ``command``, send ``signum`` to the process ``pick(process)`` names once a new
    checkpoint.h5 appears in ``out``, and return (exit code, stderr)."""
    old = (out / "checkpoint.h5").stat().st_mtime_ns if (out / "checkpoint.h5").exists() else 0
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, start_new_session=True)
    deadline = time.monotonic() + 120
    path = out / "checkpoint.h5"
    while not (path.exists() and path.stat().st_mtime_ns != old) and \
            time.monotonic() < deadline:
        time.sleep(0.02)
    assert process.poll() is None, "the run ended before the signal"
    os.kill(pick(process), signum)
    _, stderr = process.communicate(timeout=120)
    return process.returncode, stderr


def _a_rank(process) -> int:
    """The pid of one rank (the last) under ``process``, an mpiexec."""
    found = subprocess.run(["pgrep", "-s", str(process.pid), "-f", "warpdem triax"],
                           capture_output=True, text=True).stdout.split()
    return int(found[-1])


QUICK = ["--preset", "quick", "--set", "test.axial_strain=0.02",
         "--set", "output.checkpoint_interval=2000"]


def _stop_line(stderr: str, signame: str, out) -> None:
    lines = [x for x in stderr.splitlines() if x.startswith("warpdem:")]
    assert len(lines) == 1 and lines[0].startswith("warpdem: stopped at step "), stderr[-2000:]
    assert lines[0].endswith(f"by {signame}; resume with --resume {out}")
    assert "Traceback" not in stderr


def test_sigterm_to_one_rank_and_ctrl_c(tmp_path):
    """SIGTERM to one of two ranks stops both at one step with one line and exit 143, the
    checkpoint written; Ctrl-C (SIGINT to mpiexec) stops the resumed run with exit 130; the
    run resumed again on one rank gives the uninterrupted run's bits."""
    out = tmp_path / "stopped"
    launch = [MPIEXEC, "-n", "2", sys.executable, "-m", "warpdem", "triax"]
    code, stderr = _signal_after_a_checkpoint(launch + QUICK + ["--output-dir", str(out)], out,
                                              signal.SIGTERM, _a_rank)
    assert code == 143, stderr[-2000:]
    _stop_line(stderr, "SIGTERM", out)
    assert not (out / "summary.json").exists()
    code, stderr = _signal_after_a_checkpoint(launch + ["--resume", str(out)], out,
                                              signal.SIGINT, lambda process: process.pid)
    assert code == 130, stderr[-2000:]
    _stop_line(stderr, "SIGINT", out)
    clean = tmp_path / "clean"
    assert run_cli("triax", *QUICK, "--output-dir", str(clean)).returncode == 0
    resumed = run_cli("triax", "--resume", str(out))
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert_same_results(clean, out)


def test_unstable_on_two_ranks_is_one_line(tmp_path):
    """A dynamic shear that blows up on two ranks exits 3 with one line, keeps its rows and
    writes its status and error into summary.json (docs/results.md "How a run ends"); the
    same command again is refused without --overwrite."""
    out = tmp_path / "out"
    command = ["triax", "--preset", "tiny", "--set", "test.allow_dynamic=true", "--set",
               "test.strain_rate=1e5", "--output-dir", str(out)]
    result = run_cli(*command, ranks=2)
    lines = [line for line in result.stderr.splitlines() if not line.startswith("[")]
    assert result.returncode == 3 and len(lines) == 1, result.stderr[-2000:]
    assert lines[0].startswith("warpdem: error: unstable run: kinetic energy blew up")
    assert (out / "results.h5").is_file()
    summary = json.loads((out / "summary.json").read_text())
    with h5py.File(out / "results.h5", "r") as f:
        rows = len(f["series/step"])
    assert summary["status"] == "unstable"
    assert lines[0].endswith(f"{summary['error']}; keeping the {rows} recorded rows")
    one_error_line(run_cli(*command), "--overwrite")


@pytest.mark.parametrize("field, value, fragment", [
    ("radius", np.nan, "particle field 'radius' has non-finite values in 1 rows"),
    ("mass", -1.0, "particle field 'mass' has 1 values <= 0"),
])
def test_a_checkpoint_with_bad_values_is_refused(tmp_path, field, value, fragment):
    """A checkpoint with a NaN radius or a negative mass fails its self-check with exit 2."""
    out = tmp_path / "run"
    assert run_cli("triax", *SHORT, "--output-dir", str(out)).returncode == 0
    with h5py.File(out / "checkpoint.h5", "r+") as f:
        f[f"particles/{field}"][3] = value
    one_error_line(run_cli("triax", "--resume", str(out)), fragment)


@pytest.mark.parametrize("target, fragment", [
    ("peak_friction_angle_deg=95", "must be in (0, 90)"),
    ("dilatancy_angle_deg=-90", "must be in (-90, 90)"),
    ("k0=0.5", "only an oedometer test reports it"),
    ("excess_pore_pressure_final=1e4", "only an undrained test reports it"),
])
def test_calibrate_refuses_targets_it_cannot_meet(tmp_path, target, fragment):
    """A target outside its quantity's range or not reported by the mode exits 2."""
    out = tmp_path / "out"
    one_error_line(run_cli("calibrate", *SHORT, "--target", target, "--output-dir", str(out)),
                   fragment)
    assert not out.exists()


def test_a_packing_with_mixed_columns_is_refused(tmp_path):
    """A 5-column line among 4-column lines exits 2 naming both lines."""
    path = tmp_path / "packing.txt"
    path.write_text("# x y z r\n0 0 0 1e-4\n3e-4 0 0 1e-4 7\n")
    one_error_line(run_cli("triax", "--preset", "tiny", "--set",
                           f"sample.packing_file='{path}'", "--output-dir",
                           str(tmp_path / "out")), "line 3 has 5 columns, line 2 4")


def test_analyze_on_two_ranks_prints_once(tmp_path):
    """analyze under mpiexec -n 2 on a truncated results file prints its one line once."""
    (tmp_path / "results.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(64))
    one_error_line(run_cli("analyze", str(tmp_path), ranks=2), "not a warpdem results file")
