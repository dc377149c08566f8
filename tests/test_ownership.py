"""Who may write a run directory: one process at a time, studies that reuse only their own
tests, --overwrite that removes nothing before the run is accepted, a run killed before its
first checkpoint started again by its own command; through the CLI."""

import json
import signal
import subprocess
import sys
import time

import h5py
import pytest

from cli_helpers import one_error_line, run_cli, snapshot
from warpdem.config import config_to_toml, load_config

pytestmark = pytest.mark.integration  # whole runs: left out by run_tests.sh --fast

SHORT = ["--preset", "tiny", "--set", "test.axial_strain=0.01"]
SWEEP = ["sweep", *SHORT, "--vary", "material.friction_angle_deg=20,30"]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished short run."""
    out = tmp_path_factory.mktemp("finished")
    result = run_cli("triax", *SHORT, "--output-dir", str(out))
    assert result.returncode == 0, result.stderr[-3000:]
    return out


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """A finished two-test sweep of 300 spheres."""
    out = tmp_path_factory.mktemp("swept")
    result = run_cli(*SWEEP, "--output-dir", str(out))
    assert result.returncode == 0, result.stderr[-3000:]
    return out


def test_a_sweep_refuses_tests_of_other_settings(swept):
    """A sweep asking for 200 spheres where 300-sphere tests lie exits 2 naming the test and
    the key, and changes nothing."""
    before = snapshot(swept)
    line = one_error_line(run_cli(*SWEEP, "--set", "sample.particles=200", "--output-dir",
                                  str(swept)), "material.friction_angle_deg=20")
    assert "sample.particles = 300 there, 200 asked" in line and "--overwrite" in line
    assert snapshot(swept) == before


def test_a_sweep_reuses_its_own_tests(swept):
    """The same sweep again skips both tests and tables the same values."""
    table = (swept / "sweep.csv").read_text()
    result = run_cli(*SWEEP, "--output-dir", str(swept))
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stderr.count("done already, skipped") == 2
    assert (swept / "sweep.csv").read_text() == table


def test_sweep_overwrite_starts_over(swept, tmp_path):
    """--overwrite removes the earlier tests and tables the new settings' values."""
    out = tmp_path / "copy"
    subprocess.run(["cp", "-r", str(swept), str(out)], check=True)
    (out / "mine.txt").write_text("kept")
    (out / "material.friction_angle_deg=40").mkdir()
    (out / "material.friction_angle_deg=40" / "config.toml").write_text("")
    (out / "material.friction_angle_deg=40" / "results.h5").write_text("")
    result = run_cli(*SWEEP, "--set", "sample.particles=200", "--output-dir", str(out),
                     "--overwrite")
    assert result.returncode == 0, result.stderr[-2000:]
    for name in ("material.friction_angle_deg=20", "material.friction_angle_deg=30"):
        assert json.loads((out / name / "summary.json").read_text())["particles"] == 200
    assert not (out / "material.friction_angle_deg=40").exists()
    assert (out / "mine.txt").read_text() == "kept"


def test_calibrate_refuses_tests_of_other_settings(tmp_path):
    """A calibration rerun with another density exits 2 naming its first test; --overwrite
    starts over."""
    command = ["calibrate", *SHORT, "--target", "peak_friction_angle_deg=30", "--budget", "3",
               "--output-dir", str(tmp_path)]
    first = run_cli(*command)
    assert first.returncode in (0, 4), first.stderr[-2000:]
    before = snapshot(tmp_path)
    line = one_error_line(run_cli(*command, "--set", "material.density=5000"), "test '")
    assert "material.density = 2600.0 there, 5000.0 asked" in line
    assert snapshot(tmp_path) == before
    again = run_cli(*command, "--set", "material.density=5000", "--overwrite")
    assert again.returncode in (0, 4), again.stderr[-2000:]
    for path in (tmp_path / "tests").glob("*/config.toml"):
        assert "density = 5000.0" in path.read_text()


@pytest.mark.parametrize("setting, fragment", [
    ("run.device='cuda:7'", "run.device = 'cuda:7'"),
    ("sample.packing_file='missing.txt'", "file not found"),
    ("sample.particles=20", "at least 100 spheres"),
])
def test_a_refused_overwrite_removes_nothing(finished, tmp_path, setting, fragment):
    """--overwrite with a bad device, a missing packing or an unusable plan exits 2 and leaves
    the finished run as it was."""
    out = tmp_path / "copy"
    subprocess.run(["cp", "-r", str(finished), str(out)], check=True)
    before = snapshot(out)
    one_error_line(run_cli("triax", *SHORT, "--set", setting, "--output-dir", str(out),
                           "--overwrite"), fragment)
    assert snapshot(out) == before


def test_a_refused_device_leaves_no_new_directory(tmp_path):
    """A bad device refused after the directory check leaves no empty directory behind."""
    out = tmp_path / "new"
    one_error_line(run_cli("triax", *SHORT, "--set", "run.device='cuda:7'", "--output-dir",
                           str(out)), "no such Warp device")
    assert not out.exists()


def test_two_runs_into_one_new_directory(tmp_path):
    """Two triax processes started together on one new directory: one runs, the other exits 2
    with one line; the directory holds one run's files, all of the same settings."""
    out = tmp_path / "shared"
    commands = [[sys.executable, "-m", "warpdem", "triax", *SHORT, "--set",
                 f"test.confining_pressure={p}", "--output-dir", str(out)]
                for p in (100e3, 200e3)]
    processes = [subprocess.Popen(c, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                  text=True) for c in commands]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in processes]
    codes = sorted(code for code, _ in results)
    assert codes == [0, 2], results
    refused = next(err for code, err in results if code == 2)
    assert "in use by another warpdem run" in refused and len(refused.splitlines()) == 1
    config = (out / "config.toml").read_text()
    with h5py.File(out / "results.h5") as f:
        assert f.attrs["config"] == config
    summary = json.loads((out / "summary.json").read_text())
    assert f"confining_pressure = {summary['confining_pressure']!r}" in config


def test_resume_of_a_running_directory_is_refused(tmp_path):
    """--resume DIR while the run in DIR is going exits 2 naming the owner; the run goes on."""
    out = tmp_path / "running"
    process = subprocess.Popen([sys.executable, "-m", "warpdem", "triax", "--preset", "quick",
                                "--set", "output.checkpoint_interval=1000", "--output-dir",
                                str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not (out / "checkpoint.h5").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert process.poll() is None, "the run ended before the test could resume it"
        line = one_error_line(run_cli("triax", "--resume", str(out)), "in use by another")
        assert f"process {process.pid}" in line
    finally:
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=120) == 143


def test_a_run_killed_before_its_first_checkpoint_starts_again(tmp_path):
    """A directory holding only the config.toml (and frames) of the same settings, as a kill
    before the first checkpoint leaves it, is taken by the same command; other settings are
    refused."""
    out = tmp_path / "killed"
    out.mkdir()
    text = config_to_toml(load_config(None, "tiny", ["test.axial_strain=0.01"]))
    (out / "config.toml").write_text("# the user's comment\n" + text)
    (out / "vtk").mkdir()
    other = run_cli("triax", *SHORT, "--set", "test.confining_pressure=2e5", "--output-dir",
                    str(out))
    one_error_line(other, "holds another run's files")
    result = run_cli("triax", *SHORT, "--output-dir", str(out))
    assert result.returncode == 0, result.stderr[-2000:]
    assert (out / "summary.json").is_file() and not (out / "vtk").exists()


def test_resume_takes_its_own_directory_only(finished):
    """--resume with --output-dir is refused instead of ignoring it."""
    one_error_line(run_cli("triax", "--resume", str(finished), "--output-dir", "elsewhere"),
                   "drop --config, --preset, --set, --overwrite and --output-dir")


def test_a_comment_in_config_toml_does_not_block_resume(finished, tmp_path):
    """config.toml with a comment added still belongs to its run; a changed value does not."""
    out = tmp_path / "copy"
    subprocess.run(["cp", "-r", str(finished), str(out)], check=True)
    text = (out / "config.toml").read_text()
    (out / "config.toml").write_text("# my note\n" + text)
    result = run_cli("triax", "--resume", str(out))
    assert result.returncode == 0 and "finished already" in result.stdout, result.stderr
    (out / "config.toml").write_text(text.replace("seed = 1", "seed = 2"))
    one_error_line(run_cli("triax", "--resume", str(out)), "config.toml differs")


def test_versions_are_recorded(finished):
    """results.h5 records the versions of the dependencies the run used, as info prints them."""
    info = json.loads(run_cli("info").stdout)
    with h5py.File(finished / "results.h5") as f:
        versions = json.loads(f.attrs["versions"])
        assert f.attrs["warp_version"] == versions["warp"]
    assert versions == {k: v for k, v in info.items() if k not in ("warpdem", "devices")}


def test_the_lock_is_released(finished):
    """A finished run leaves no lock file behind."""
    assert (finished / "summary.json").is_file()
    assert not (finished / ".warpdem.lock").exists()
