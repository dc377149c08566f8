"""Output-directory policy, file problems, unusable inputs and the checkpoint self-check,
through the CLI: exit code, one line, and what is in the directory before and after."""

import json
import os
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from cli_helpers import one_error_line, run_cli, snapshot
from warpdem.packing import write_packing

pytestmark = pytest.mark.integration  # whole runs: left out by run_tests.sh --fast

SHORT = ["--preset", "tiny", "--set", "test.axial_strain=0.01"]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished short run with plots, and a note of the user's beside its files."""
    out = tmp_path_factory.mktemp("finished")
    result = run_cli("triax", *SHORT, "--set", "output.plots=true", "--output-dir", str(out))
    assert result.returncode == 0, result.stderr[-3000:]
    (out / "notes.txt").write_text("mine")
    return out, result


def copy_run(finished, tmp_path) -> Path:
    target = tmp_path / "copy"
    shutil.copytree(finished[0], target)
    return target


def test_one_generate_line_and_a_run_id(finished):
    """Log the generation once; write the run id into results.h5 and the checkpoint."""
    out, result = finished
    assert result.stderr.count("generate:") == 1
    with h5py.File(out / "results.h5") as a, h5py.File(out / "checkpoint.h5") as b:
        assert len(a.attrs["run_id"]) == 32 and a.attrs["run_id"] == b.attrs["run_id"]


def test_reused_directory_is_refused_and_left_untouched(finished, tmp_path):
    """A new run into a directory holding a run's files exits 2 naming them; nothing changes."""
    out = copy_run(finished, tmp_path)
    before = snapshot(out)
    result = run_cli("triax", *SHORT, "--set", "test.confining_pressure=300e3",
                     "--output-dir", str(out))
    line = one_error_line(result, "holds another run's files")
    assert "summary.json" in line and "--overwrite" in line and "--resume" in line
    assert snapshot(out) == before


def test_overwrite_removes_only_the_runs_files(finished, tmp_path):
    """--overwrite removes the earlier run's files (plots/ too) and keeps the user's file."""
    out = copy_run(finished, tmp_path)
    (out / "checkpoint.h5.tmp").write_bytes(b"half")
    result = run_cli("triax", *SHORT, "--set", "test.confining_pressure=300e3",
                     "--output-dir", str(out), "--overwrite")
    assert result.returncode == 0, result.stderr[-2000:]
    assert not (out / "plots").exists() and not (out / "checkpoint.h5.tmp").exists()
    assert (out / "notes.txt").read_text() == "mine"
    assert json.loads((out / "summary.json").read_text())["confining_pressure"] == 300e3


def test_resume_refuses_files_of_another_run(finished, tmp_path):
    """--resume exits 2 when config.toml or results.h5 is not the checkpoint's run's."""
    out = copy_run(finished, tmp_path)
    config = (out / "config.toml").read_text()
    (out / "config.toml").write_text(config.replace("confining_pressure = 100000.0",
                                                    "confining_pressure = 300000.0"))
    one_error_line(run_cli("triax", "--resume", str(out)), "config.toml differs")
    (out / "config.toml").write_text(config)
    with h5py.File(out / "results.h5", "a") as f:
        f.attrs["run_id"] = "0" * 32
    before = snapshot(out)
    one_error_line(run_cli("triax", "--resume", str(out)), "results.h5 belongs to another run")
    assert snapshot(out) == before


def test_resuming_a_finished_run_keeps_its_timing_and_clears_temporaries(finished, tmp_path):
    """A resumed finished run changes nothing of its summary (its time and speed stay the
    whole run's); the temporary file of a killed write is removed."""
    out = copy_run(finished, tmp_path)
    first = json.loads((out / "summary.json").read_text())
    (out / "results.h5.tmp").write_bytes(b"half")
    result = run_cli("triax", "--resume", str(out))
    assert result.returncode == 0, result.stderr[-2000:]
    again = json.loads((out / "summary.json").read_text())
    assert again == first and first["particle_steps_per_second"] > 0
    assert not (out / "results.h5.tmp").exists()


def test_damaged_checkpoints_are_refused(finished, tmp_path):
    """The self-check names a missing particle, a foreign pid set, a particle count that is
    not the config's, and settings that do not match their hash."""
    out = copy_run(finished, tmp_path)
    path = out / "checkpoint.h5"
    original = path.read_bytes()

    def damage(edit):
        path.write_bytes(original)
        with h5py.File(path, "a") as f:
            edit(f)

    def drop_last(f):
        for name in list(f["particles"]):
            values = f["particles"][name][:-1]
            del f["particles"][name]
            f["particles"][name] = values

    damage(drop_last)
    one_error_line(run_cli("triax", "--resume", str(out)), "sample.particles = 300")

    def shift_pid(f):
        f["particles/pid"][...] = f["particles/pid"][...] + 1

    damage(shift_pid)
    one_error_line(run_cli("triax", "--resume", str(out)), "particle ids are not 0..N-1")

    def edit_config(f):
        f.attrs["config"] = f.attrs["config"].replace("seed = 1", "seed = 2")

    damage(edit_config)
    one_error_line(run_cli("triax", "--resume", str(out)), "do not match their recorded hash")


def test_output_dir_problems_exit_2_before_generation(tmp_path):
    """A regular file, an uncreatable path and an empty name are refused before any work."""
    plain = tmp_path / "plain"
    plain.write_text("x")
    for target, fragment in ((plain, "is not a directory"), ("/proc/warpdem-x", "not writable"),
                             ("", "must name a directory")):
        result = run_cli("triax", *SHORT, "--output-dir", str(target))
        one_error_line(result, fragment)
        assert "generate:" not in result.stderr
    assert plain.read_text() == "x"


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_unwritable_output_dir(tmp_path):
    """A directory without write permission is refused before generation."""
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        one_error_line(run_cli("triax", *SHORT, "--output-dir", str(locked)), "not writable")
    finally:
        locked.chmod(0o700)


def test_binary_and_overlapping_packings_are_refused(tmp_path):
    """A binary packing file and one with all spheres at one centre exit 2, naming the path,
    the worst overlap and its pair, before any output."""
    binary = tmp_path / "binary.txt"
    binary.write_bytes(bytes(range(256)) * 4)
    stacked = tmp_path / "stacked.txt"
    write_packing(stacked, np.zeros((600, 3)), np.full(600, 1e-4))
    out = tmp_path / "out"
    for path, fragment in ((binary, "not a text file"), (stacked, "overlap by 2 of")):
        result = run_cli("triax", "--set", f"sample.packing_file='{path}'",
                         "--output-dir", str(out))
        line = one_error_line(result, fragment)
        assert str(path) in line
    assert not out.exists()


@pytest.mark.parametrize("assignment, fragment", [
    ("sample.particles=2", "needs at least 100 spheres"),
    ("test.strain_rate=1e-6", "raise the strain rate"),
    ("test.strain_rate=1e6", "inertial number"),
])
def test_unusable_tests_are_refused(tmp_path, assignment, fragment):
    """Too few spheres, a plan of 1e11 steps and a one-step shear exit 2 with a hint."""
    out = tmp_path / "out"
    one_error_line(run_cli("triax", *SHORT, "--set", assignment, "--output-dir", str(out)),
                   fragment)
    assert not out.exists()


def test_analyze_without_shear_rows(tmp_path):
    """analyze on a run stopped before shearing, or with no rows at all, exits 2."""
    out = tmp_path / "unprepared"
    result = run_cli("triax", "--preset", "tiny", "--set", "prepare.max_steps=1000",
                     "--output-dir", str(out))
    assert result.returncode == 3, result.stderr[-2000:]
    one_error_line(run_cli("analyze", str(out)), "0 shear rows")
    empty = tmp_path / "empty"
    empty.mkdir()
    with h5py.File(empty / "results.h5", "w") as f:
        f.create_group("series")
        f.attrs["config"] = (out / "config.toml").read_text()
    one_error_line(run_cli("analyze", str(empty)), "0 shear rows")


def test_help_names_every_command():
    """--help lists the subcommands there are."""
    text = run_cli("--help").stdout
    for command in ("triax", "sweep", "calibrate", "analyze", "bench", "info"):
        assert command in text
