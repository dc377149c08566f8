"""The sweep's wait for the other rank groups sleeps instead of spinning."""

import time

from mpi4py import MPI

from warpdem.apps.sweep import wait_for_all
from helpers import assert_on_all_ranks

LATE_S = 2.0
"""How long rank 0 keeps the others waiting [s]."""


def test_ranks_that_wait_for_a_late_rank_use_almost_no_cpu():
    """Rank 0 arrives LATE_S late. A blocking MPICH barrier polls, so a waiting rank would
    use at least a third of LATE_S of CPU time even with four ranks on two cores; sleeping
    between checks every 0.05 s costs a few milliseconds. Bound: 0.3 s."""
    comm = MPI.COMM_WORLD
    if comm.rank == 0:
        time.sleep(LATE_S)
    cpu = time.process_time()
    wall = time.perf_counter()
    wait_for_all(comm)
    cpu = time.process_time() - cpu
    wall = time.perf_counter() - wall
    waited = comm.rank != 0
    assert_on_all_ranks(comm, not waited or wall > 0.5 * LATE_S, f"did not wait: {wall:.2f} s")
    assert_on_all_ranks(comm, not waited or cpu < 0.3, f"spun while waiting: {cpu:.2f} s CPU")
