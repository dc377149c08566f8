"""Checkpoints: kill -9 and --resume give the numbers of an uninterrupted run; bad files exit 2."""

import subprocess
import sys

import h5py
import pytest

from restart_helpers import TINY, assert_same_results, run_killed

pytestmark = pytest.mark.integration  # whole runs: left out by run_tests.sh --fast

CLI = [sys.executable, "-m", "warpdem", "triax"]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("clean")
    result = subprocess.run(CLI + TINY + ["--output-dir", str(out)], capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    return out


@pytest.mark.parametrize("seed", [1, 2])
def test_kill_and_resume_is_bit_identical(tmp_path, uninterrupted, seed):
    """SIGKILL a run at a random moment, resume it, and match the uninterrupted results."""
    out = tmp_path / "killed"
    killed = run_killed(CLI + TINY + ["--output-dir", str(out)], out, seed)
    assert killed, "the run finished before the kill: the test shows nothing"
    assert not (out / "summary.json").exists()
    result = subprocess.run(CLI + ["--resume", str(out)], capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == 0, result.stderr
    assert "resume:" in result.stderr
    assert_same_results(uninterrupted, out)


def test_results_are_readable_during_the_run(uninterrupted):
    """Keep a complete results.h5 next to each checkpoint (atomic rewrite)."""
    with h5py.File(uninterrupted / "results.h5", "r") as f:
        assert len(f["series/step"]) > 10


def test_truncated_and_foreign_checkpoints_are_refused(tmp_path, uninterrupted):
    """Refuse a truncated or foreign checkpoint with exit 2 and one line."""
    truncated = tmp_path / "truncated"
    truncated.mkdir()
    data = (uninterrupted / "checkpoint.h5").read_bytes()
    (truncated / "checkpoint.h5").write_bytes(data[: len(data) // 2])
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    with h5py.File(foreign / "checkpoint.h5", "w") as f:
        f["x"] = [1, 2, 3]
    for directory, fragment in ((truncated, "unreadable checkpoint"),
                                (foreign, "not a warpdem checkpoint"),
                                (tmp_path, "no checkpoint.h5")):
        result = subprocess.run(CLI + ["--resume", str(directory)], capture_output=True,
                                text=True, timeout=120)
        assert result.returncode == 2, result.stderr
        assert fragment in result.stderr
        lines = [line for line in result.stderr.splitlines() if "CUDA" not in line]
        assert len(lines) == 1, result.stderr


def test_resume_refuses_new_settings(uninterrupted):
    """Refuse --set together with --resume."""
    result = subprocess.run(CLI + ["--resume", str(uninterrupted), "--set", "test.mode=extension"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "--resume takes the settings" in result.stderr
