"""MPI invariant of the ghost refresh and the step's sums: the shared window and the messages give
the same bits; and a refresh's waiting for other ranks is booked as such."""

import time

import numpy as np
from mpi4py import MPI

from helpers import assert_on_all_ranks, sheared_tiny_sample


def test_messages_give_the_shared_window_s_bits():
    """The same positions, velocities, wall sums and walls, bit for bit, whichever way the
    ghosts and the step's sums travel; with several ranks on one node the first run used the
    window for both (forced, also with more ranks than cores) and the second none."""
    comm = MPI.COMM_WORLD
    runs = []
    for shared in (True, False):
        sim = sheared_tiny_sample(comm, steps=1000, shared_window=shared)
        used = sim.domain.window_in_use
        assert_on_all_ranks(comm, used == (shared and comm.size > 1),
                            f"shared_window={shared}: the window was {'' if used else 'not '}used")
        summed = sim.domain.sums_posted
        assert_on_all_ranks(comm, (summed > 1000) == used,
                            f"shared_window={shared}: {summed} step sums through the window")
        state = sim.gather(["position", "velocity", "angular_velocity"])
        state |= {"wall sums": sim.boundary.wall_sums.copy(), "lower wall": sim.walls.lower.copy(),
                  "upper wall": sim.walls.upper.copy()}
        runs.append(state)
    for name in runs[0]:
        same = np.array_equal(runs[0][name].view(np.uint64), runs[1][name].view(np.uint64))
        assert_on_all_ranks(comm, same, f"{name} differs between the window and the messages")


def test_waiting_for_the_other_ranks_rows_counts_as_wait():
    """A rank whose neighbours are late for the refresh books that time as "wait", not
    "halo" (bench --profile), on both paths: every other rank sleeps 50 ms before each of
    three steps, so rank 0 waits about 150 ms for their rows."""
    comm = MPI.COMM_WORLD
    for shared in (True, False):
        sim = sheared_tiny_sample(comm, steps=20, shared_window=shared)
        before = dict(sim.timers)
        for _ in range(3):
            if comm.rank != 0:
                time.sleep(0.05)
            sim.step(1)
        waited = sim.timers["wait"] - before["wait"]
        refreshing = sim.timers["halo"] - before["halo"]
        if comm.size > 1:
            late = comm.rank != 0 or (waited > 0.1 and refreshing < 0.05)
            assert_on_all_ranks(comm, late, f"shared_window={shared}: rank 0 waited "
                                f"{waited:.3f} s, its halo stage took {refreshing:.3f} s")
