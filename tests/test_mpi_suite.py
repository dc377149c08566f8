"""Launch the MPI programs of mpi/ under mpiexec with a timeout, so a hang fails."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from warpdem.io.results import read_results

pytestmark = pytest.mark.integration  # whole runs: left out by run_tests.sh --fast

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT = 420
HERTZ_TINY = ["--set", "material.contact_law=hertz_mindlin", "--set",
              "prepare.max_multiplier=1.001", "--set", "prepare.final_max_multiplier=1.0002"]
"""The tiny preset with Hertz-Mindlin contacts: its stiffness grows with the overlap, and the
tiny preset's growth rates then overshoot the stress goal again and again (docs/triaxial.md)."""


def mpiexec() -> str:
    local = Path(sys.executable).with_name("mpiexec")
    found = str(local) if local.exists() else shutil.which("mpiexec")
    if not found:
        pytest.fail("mpiexec not found: install the project (the mpich wheel provides it)")
    return found


def launch(ranks: int, *args, timeout=TIMEOUT):
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               PYTHONUNBUFFERED="1")
    command = [mpiexec(), "-n", str(ranks), sys.executable, *args]
    try:
        return subprocess.run(command, capture_output=True, text=True, timeout=timeout, cwd=ROOT,
                              env=env)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{' '.join(command)} did not finish in {timeout} s (hang?)")


@pytest.mark.parametrize("ranks", [2, 4])
def test_mpi_programs(ranks):
    """Run mpi/ (migration, history) on 2 and 4 ranks."""
    result = launch(ranks, "-m", "pytest", "mpi", "-q", "-p", "no:cacheprovider")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]


@pytest.mark.parametrize("law", ["linear", "hertz_mindlin"])
def test_triax_is_bit_identical_on_1_to_4_ranks(tmp_path, law):
    """Give identical results.h5 series and final state on 1, 2, 3 and 4 ranks, and on 2 ranks
    with the gather form of the pair sum, with either contact law."""
    runs = {}
    settings = HERTZ_TINY if law == "hertz_mindlin" else []
    # the last run sums pair forces in the gather form (the GPU default) on 2 ranks
    for key, ranks, pair_sum in ((1, 1, "auto"), (2, 2, "auto"), (3, 3, "auto"), (4, 4, "auto"),
                                 ("gather", 2, "gather")):
        out = tmp_path / f"p{key}"
        result = launch(ranks, "-m", "warpdem", "triax", "--preset", "tiny", "--output-dir",
                        str(out), "--set", "test.axial_strain=0.03", "--set",
                        f"run.pair_sum={pair_sum}", *settings)
        assert result.returncode == 0, result.stderr[-3000:]
        runs[key] = read_results(out / "results.h5")
    series, final, _ = runs[1]
    assert len(series["step"]) > 100
    for ranks in (2, 3, 4, "gather"):
        other_series, other_final, attrs = runs[ranks]
        assert attrs["ranks"] == (2 if ranks == "gather" else ranks)
        for name, values in series.items():
            assert np.array_equal(values, other_series[name], equal_nan=True), \
                f"{name} differs on {ranks} ranks"
        for name, values in final.items():
            assert np.array_equal(values, other_final[name]), f"final {name} differs on {ranks}"


def test_a_rank_that_raises_aborts_the_job():
    """Abort every rank when one raises, within the timeout, with the message printed."""
    result = launch(3, str(ROOT / "mpi" / "raise_on_rank.py"), timeout=120)
    assert result.returncode != 0
    assert "deliberate failure on rank 1" in result.stderr


def test_more_ranks_than_the_sample_can_feed_exits_2(tmp_path):
    """Refuse 5 ranks (5 x 1 x 1 subdomains) for 100 particles with exit 2 and one clear
    line, leaving no directory; warn when the ranks outnumber the cores."""
    result = launch(5, "-m", "warpdem", "triax", "--preset", "tiny", "--output-dir",
                    str(tmp_path / "out"), "--set", "sample.particles=100", timeout=200)
    assert result.returncode == 2, result.stderr[-2000:]
    assert "narrower than the halo" in result.stderr
    assert not (tmp_path / "out").exists()
    if len(os.sched_getaffinity(0)) < 5:
        assert "5 ranks share" in result.stderr


def test_vtu_pieces_from_two_ranks_load_in_vtk(tmp_path):
    """Load the 2-rank series: one piece per rank per frame, joined by the .pvtu files."""
    from vtk_helpers import check_series

    result = launch(2, "-m", "warpdem", "triax", "--preset", "tiny", "--output-dir",
                    str(tmp_path), "--set", "output.vtk_interval=4000", "--set",
                    "test.axial_strain=0.01")
    assert result.returncode == 0, result.stderr[-3000:]
    assert check_series(tmp_path / "vtk", 300) >= 3
    assert (tmp_path / "vtk" / "particles_00000_0001.vtu").exists()


def assert_kills_resume_exactly(tmp_path, settings: list, kills) -> None:
    """Run ``settings`` on 2 ranks uninterrupted; then for each (seed, ranks) of ``kills``
    SIGKILL a 2-rank run at a random moment after its first checkpoint, resume it on
    ``ranks`` ranks, and require results bit-identical to the uninterrupted run."""
    from restart_helpers import assert_same_results, run_killed

    clean = tmp_path / "clean"
    result = launch(2, "-m", "warpdem", "triax", *settings, "--output-dir", str(clean))
    assert result.returncode == 0, result.stderr[-2000:]
    for seed, resume_ranks in kills:
        out = tmp_path / f"killed{seed}"
        command = [mpiexec(), "-n", "2", sys.executable, "-m", "warpdem", "triax", *settings,
                   "--output-dir", str(out)]
        assert run_killed(command, out, seed), "finished before the kill"
        result = launch(resume_ranks, "-m", "warpdem", "triax", "--resume", str(out))
        assert result.returncode == 0, result.stderr[-2000:]
        assert_same_results(clean, out)


@pytest.mark.parametrize("law", ["linear", "hertz_mindlin"])
def test_kill_on_two_ranks_and_resume_on_one_and_three(tmp_path, law):
    """SIGKILL a 2-rank run, resume on 1 and on 3 ranks: results equal an uninterrupted run
    (Hertz-Mindlin: one kill, resumed on 3 ranks)."""
    from restart_helpers import TINY

    tiny = TINY + (HERTZ_TINY if law == "hertz_mindlin" else [])
    kills = ((3, 1), (4, 3)) if law == "linear" else ((5, 3),)
    assert_kills_resume_exactly(tmp_path, tiny, kills)


def test_sweep_on_rank_groups_matches_one_rank(tmp_path):
    """Run two tests at once on two 1-rank groups: same results as the one-rank sweep."""
    from restart_helpers import assert_same_results

    args = ["-m", "warpdem", "sweep", "--preset", "tiny", "--set", "test.axial_strain=0.01",
            "--vary", "material.rolling_stiffness=0,1"]
    one = launch(1, *args, "--output-dir", str(tmp_path / "one"))
    assert one.returncode == 0, one.stderr[-2000:]
    two = launch(2, *args, "--group-size", "1", "--output-dir", str(tmp_path / "two"))
    assert two.returncode == 0, two.stderr[-2000:]
    for name in ("material.rolling_stiffness=0", "material.rolling_stiffness=1"):
        assert_same_results(tmp_path / "one" / name, tmp_path / "two" / name)
    import csv

    tables = []
    for name in ("one", "two"):
        with open(tmp_path / name / "sweep.csv") as f:
            tables.append([{k: v for k, v in row.items() if k != "wall_time_s"}
                           for row in csv.DictReader(f)])
    assert tables[0] == tables[1]


EVERY_CONTROL = ('test.stages=['
                 '"x=stress:1e5 y=b_value:0.5 z=rate:400.0 until=axial_strain:0.01", '
                 '"x=mean_stress:1e5 y=mean_stress:1e5 z=rate:-400.0 until=deviator_stress:2e4", '
                 '"x=volume y=volume z=rate:400.0 until=axial_strain:0.015", '
                 '"x=fixed y=fixed z=rate:-400.0 until=steps:400", '
                 '"x=stress:1e5 y=stress:1e5 z=stress:1e5 until=steps:300"]')
"""A stages test that uses every axis control and every end condition (docs/protocols.md)."""


def test_every_axis_control_is_bit_identical_on_1_to_4_ranks(tmp_path):
    """The stage loop and the coupled servo axes take the same decisions on any rank count."""
    runs = {}
    for ranks in (1, 2, 3, 4):
        out = tmp_path / f"p{ranks}"
        result = launch(ranks, "-m", "warpdem", "triax", "--preset", "tiny", "--output-dir",
                        str(out), "--set", "test.mode=stages", "--set", EVERY_CONTROL)
        assert result.returncode == 0, result.stderr[-3000:]
        runs[ranks] = out
    summary = json.loads((runs[1] / "summary.json").read_text())
    assert summary["stages_completed"] == 5
    from restart_helpers import assert_same_results

    for ranks in (2, 3, 4):
        assert_same_results(runs[1], runs[ranks])


def test_kill_in_a_cyclic_undrained_test_and_resume_on_three(tmp_path):
    """SIGKILL a 2-rank cyclic constant-volume run between reversals, resume on 3 ranks: the
    stage index and the kept volume come back with the checkpoint, results equal a clean run."""
    from restart_helpers import TINY

    cyclic = TINY + ["--set", "test.mode=cyclic", "--set", "test.drainage=undrained",
                     "--set", "test.cyclic_amplitude=0.004", "--set", "test.cycles=4"]
    assert_kills_resume_exactly(tmp_path, cyclic, ((7, 3),))


def test_a_reordered_import_gives_the_same_results_on_1_and_3_ranks(tmp_path):
    """Import a packing and the same packing with its lines shuffled: with sample.spatial_order
    the pids follow a Morton curve of the positions, so both runs, on 1 and on 3 ranks, give
    bit-identical results."""
    from restart_helpers import assert_same_results

    from warpdem.packing import write_packing

    rng = np.random.default_rng(5)
    side = 7
    grid = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)
    centres = (grid * 2.3e-4 + rng.uniform(-1e-5, 1e-5, grid.shape)).astype(float)
    radii = rng.uniform(0.9e-4, 1.1e-4, len(grid))
    write_packing(tmp_path / "file.txt", centres, radii)
    order = rng.permutation(len(radii))
    write_packing(tmp_path / "shuffled.txt", centres[order], radii[order])
    runs = []
    for name, ranks in (("file", 1), ("shuffled", 1), ("shuffled", 3)):
        out = tmp_path / f"{name}{ranks}"
        result = launch(ranks, "-m", "warpdem", "triax", "--preset", "tiny", "--output-dir",
                        str(out), "--set", f"sample.packing_file='{tmp_path / name}.txt'",
                        "--set", "test.axial_strain=0.01")
        assert result.returncode == 0, result.stderr[-3000:]
        runs.append(out)
    assert_same_results(runs[0], runs[1])
    assert_same_results(runs[0], runs[2])


PERIODIC = ["--set", "sample.boundary='periodic'"]


def test_a_periodic_cell_is_bit_identical_on_1_to_4_ranks(tmp_path):
    """The periodic tiny test (images, affine remap, cell stress servo) gives identical
    results.h5 on 1, 2, 3 and 4 ranks, and on 2 ranks with the gather form of the pair sum."""
    from restart_helpers import assert_same_results

    runs = {}
    for key, ranks, pair_sum in ((1, 1, "auto"), (2, 2, "auto"), (3, 3, "auto"), (4, 4, "auto"),
                                 ("gather", 2, "gather")):
        out = tmp_path / f"p{key}"
        result = launch(ranks, "-m", "warpdem", "triax", "--preset", "tiny", *PERIODIC,
                        "--output-dir", str(out), "--set", "test.axial_strain=0.03", "--set",
                        f"run.pair_sum={pair_sum}")
        assert result.returncode == 0, result.stderr[-3000:]
        runs[key] = out
    series, _, _ = read_results(runs[1] / "results.h5")
    assert len(series["step"]) > 100
    for key in (2, 3, 4, "gather"):
        assert_same_results(runs[1], runs[key])


def test_kill_in_a_periodic_cell_and_resume_on_three(tmp_path):
    """SIGKILL a 2-rank periodic run, resume on 3 ranks: the cell, its deformation rate and
    its sums come back with the checkpoint; results equal a clean run."""
    from restart_helpers import TINY

    assert_kills_resume_exactly(tmp_path, TINY + PERIODIC, ((11, 3),))


CYCLIC_SIMPLE_SHEAR = PERIODIC + [
    "--set", "test.mode='cyclic_simple_shear'", "--set", "test.drainage='undrained'",
    "--set", "test.cyclic_control='stress'", "--set", "test.cyclic_stress_ratio=0.2",
    "--set", "test.cycles=2"]
"""Constant-volume cyclic simple shear of the tiny cell at CSR 0.2 (docs/periodic.md)."""
FLIPPING_SIMPLE_SHEAR = PERIODIC + [
    "--set", "test.mode='simple_shear'", "--set", "test.shear_strain=0.6",
    "--set", "test.strain_rate=1000.0", "--set", "test.allow_dynamic=true"]
"""Drained simple shear of the tiny cell to gamma = 0.6: its tilt passes half the edge at
gamma = 0.5 and the cell flips."""


def test_a_sheared_cell_is_bit_identical_on_1_to_4_ranks(tmp_path):
    """Cyclic simple shear (tilted images, the off-diagonal affine velocity, the shear stress
    servo's reversals) gives identical results.h5 on 1, 2, 3 and 4 ranks (z slabs) and on 2
    ranks with the gather form; a simple shear that flips its cell on 1 and 3 ranks."""
    from restart_helpers import assert_same_results

    runs = {}
    for key, ranks, settings in ((1, 1, []), (2, 2, []), (3, 3, []), (4, 4, []),
                                 ("gather", 2, ["--set", "run.pair_sum=gather"])):
        out = tmp_path / f"c{key}"
        result = launch(ranks, "-m", "warpdem", "triax", "--preset", "tiny",
                        *CYCLIC_SIMPLE_SHEAR, *settings, "--output-dir", str(out))
        assert result.returncode == 0, result.stderr[-3000:]
        runs[key] = out
    summary = json.loads((runs[1] / "summary.json").read_text())
    assert summary["cycles_completed"] == 2 and summary["pore_pressure_ratio_max"] > 0.05
    for key in (2, 3, 4, "gather"):
        assert_same_results(runs[1], runs[key])
    flips = []
    for ranks in (1, 3):
        out = tmp_path / f"flip{ranks}"
        result = launch(ranks, "-m", "warpdem", "triax", "--preset", "tiny",
                        *FLIPPING_SIMPLE_SHEAR, "--output-dir", str(out))
        assert result.returncode == 0, result.stderr[-3000:]
        flips.append(out)
    series, _, _ = read_results(flips[0] / "results.h5")
    assert series["shear_strain"][:, 1].max() >= 0.6
    assert_same_results(flips[0], flips[1])


@pytest.mark.parametrize("settings", ["flipping", "cyclic"])
def test_kill_in_a_sheared_cell_and_resume_on_three(tmp_path, settings):
    """SIGKILL a 2-rank simple shear that flips its cell, and a 2-rank cyclic simple shear
    (10 cycles), in the shear, resume on 3 ranks: the tilts, the flips' whole edges, the shear
    controls and the stage come back with the checkpoint; results equal a clean run."""
    from restart_helpers import TINY

    shear = (FLIPPING_SIMPLE_SHEAR if settings == "flipping"
             else CYCLIC_SIMPLE_SHEAR + ["--set", "test.cycles=10"])
    # the first checkpoint just after the preparation (about 7,300 steps): the kill lands in
    # the shear
    later = ["--set", "output.checkpoint_interval=8000"]
    assert_kills_resume_exactly(tmp_path, TINY + shear + later, ((13, 3),))
