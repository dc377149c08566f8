"""MPI invariants of the global sums: the same bits on any number of ranks."""

import math

import numpy as np
from mpi4py import MPI

from warpdem.parallel.reduce import rounded_sum
from helpers import assert_on_all_ranks


def test_rounded_sum_is_the_correctly_rounded_sum_of_all_ranks_values():
    """Each column's sum is math.fsum of every rank's values of it (correctly rounded, so
    exact to the last bit whatever rank sums it), with fewer, as many and more columns than
    ranks, and values that cancel over 40 binades."""
    comm = MPI.COMM_WORLD
    rng = np.random.default_rng(7)  # the same values on every rank
    for columns in (1, comm.size, 2 * comm.size + 1):
        values = rng.normal(size=(97, columns)) * 10.0 ** rng.integers(-20, 20, (97, columns))
        values[::5] *= -1e20
        local = values[comm.rank::comm.size]
        expected = [math.fsum(column) for column in values.T.tolist()]
        got = rounded_sum(comm, local)
        assert_on_all_ranks(comm, np.array_equal(np.asarray(expected).view(np.uint64),
                                                 got.view(np.uint64)),
                            f"{columns} columns: {got} against {expected}")
