"""Kill-and-resume helpers shared by tests/ (one rank) and the MPI suite (two ranks)."""

import os
import random
import signal
import subprocess
import time
from pathlib import Path

import numpy as np

from warpdem.io.results import read_results

TINY = ["--preset", "tiny", "--set", "output.checkpoint_interval=2000",
        "--set", "test.strain_rate=100.0", "--set", "test.axial_strain=0.1"]
"""A tiny run long enough for a kill after its first checkpoint: about 35,000 steps, about
3 s on one idle core with the first checkpoint in its first half second, so the kill (0-1.5 s
after the first checkpoint) lands before the end (with 0.05 axial strain a fast machine
finished the run, 2 s, and wrote summary.json before the kill)."""


def run_killed(command: list[str], out: Path, seed: int, timeout: float = 300) -> bool:
    """Start ``command``, SIGKILL it at a random moment after its first checkpoint; True if it
    was killed before finishing."""
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               start_new_session=True)
    deadline = time.monotonic() + timeout
    while not (out / "checkpoint.h5").exists():
        if process.poll() is not None or time.monotonic() > deadline:
            break
        time.sleep(0.05)
    time.sleep(random.Random(seed).uniform(0.0, 1.5))
    finished = process.poll() is not None
    if not finished:
        os.killpg(process.pid, signal.SIGKILL)
    process.wait(timeout=60)
    return not finished


def assert_same_results(a: Path, b: Path) -> None:
    """Every series and final array of two results.h5 files is bit-identical."""
    series_a, final_a, _ = read_results(a / "results.h5")
    series_b, final_b, _ = read_results(b / "results.h5")
    assert set(series_a) == set(series_b)
    for name in series_a:
        assert np.array_equal(series_a[name], series_b[name], equal_nan=True), \
            f"series {name} differs"
    for name in final_a:
        assert np.array_equal(final_a[name], final_b[name]), f"final {name} differs"
