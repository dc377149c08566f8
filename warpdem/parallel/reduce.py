"""Global sums that do not depend on the decomposition.

- ``exact_sum``: int64 fixed-point values (as the contact kernel writes for the walls) summed
  with an integer Allreduce; integer addition is associative, so every rank and every rank
  count gets the same bits.
- ``rounded_sum``: float values of owned particles summed exactly (a correctly rounded
  math.fsum, whose result does not depend on the order of the values; with several ranks each
  column is summed on one rank, which receives every rank's values of it); used for
  diagnostics at record intervals (unbalanced force, kinetic energy, ...).
"""

import math
import time

import numpy as np
from mpi4py import MPI


def exact_sum(comm: MPI.Comm, values: np.ndarray) -> np.ndarray:
    """Sum int64 arrays over ranks (exact, order-independent)."""
    local = np.ascontiguousarray(values, dtype=np.int64)
    if comm.size == 1:
        return local.copy()
    out = np.empty_like(local)
    comm.Allreduce(local, out, op=MPI.SUM)
    return out


def gather_by_pid(comm: MPI.Comm, pid: np.ndarray, columns: np.ndarray) -> np.ndarray:
    """Rows of ``columns`` (shape (n, k)) of all ranks, sorted by pid, on every rank."""
    if comm.size == 1:
        return columns[np.argsort(pid, kind="stable")]
    pids = comm.allgather(pid)
    parts = comm.allgather(columns)
    all_pid = np.concatenate(pids)
    return np.concatenate(parts)[np.argsort(all_pid, kind="stable")]


def rounded_sum(comm: MPI.Comm, columns: np.ndarray) -> np.ndarray:
    """Column sums over all owned particles of all ranks, each the correctly rounded sum of its
    values [k] (math.fsum), so the same bits in any order and on any decomposition."""
    columns = np.asarray(columns, dtype=np.float64)
    columns = columns.reshape(len(columns), columns.shape[1] if columns.ndim > 1 else 1)
    # over Python floats: fsum over a numpy column would box each value as a numpy scalar
    if comm.size == 1:
        return np.array([math.fsum(column) for column in columns.T.tolist()])
    # column j is summed on rank j mod P, over every rank's rows of it, then shared
    size, count = comm.size, columns.shape[1]
    parts = comm.alltoall([np.ascontiguousarray(columns[:, rank::size]) for rank in range(size)])
    mine = [math.fsum(column) for column in np.concatenate(parts).T.tolist()]
    sums = comm.allgather(mine)
    return np.array([sums[j % size][j // size] for j in range(count)])


def max_all(comm: MPI.Comm, value: float) -> float:
    """Largest value over ranks."""
    return value if comm.size == 1 else comm.allreduce(value, op=MPI.MAX)


class StepReduction:
    """The collective that ends a step: int64 values summed over ranks, the last ``maxed`` of
    them MAXed instead, started (``start``) after the integration and completed (``finish``)
    after the next step's ghost refresh, so a step waits for the other ranks once. Through the
    node's shared window when the ghost refresh goes that way (``Domain.post_sums``,
    ``collect_sums``: the same integers, no MPI call), else one non-blocking Allreduce per
    operation; each is O(log P).

    Args:
        comm: the ranks of the sample.
        domain: their decomposition (warpdem/parallel/domain.py), for the shared window.
        width: the most values a step reduces.
    """

    def __init__(self, comm: MPI.Comm, domain, width: int):
        self.comm = comm
        self.domain = domain
        self.buffer = np.zeros(width, dtype=np.int64)
        """This rank's values, written by the caller before ``start``."""
        self._reduced = np.zeros(width, dtype=np.int64)
        self._requests: list = []
        self._in_window = False
        self._values = self.buffer[:0]
        self._maxed = 0
        self.pending = False
        """Whether a started reduction waits for ``finish``."""

    def start(self, values: np.ndarray, maxed: int) -> None:
        """Start reducing ``values`` (a leading view of ``buffer``)."""
        count = len(values)
        self._values, self._maxed = values, maxed
        self._in_window = self.comm.size > 1 and self.domain.sums_shared
        if self._in_window:
            self.domain.post_sums(values)
        elif self.comm.size > 1:
            reduced = self._reduced
            summed = count - maxed
            self._requests = [self.comm.Iallreduce(values[:summed], reduced[:summed],
                                                   op=MPI.SUM)]
            if maxed:
                self._requests.append(self.comm.Iallreduce(values[summed:], reduced[summed:count],
                                                           op=MPI.MAX))
        self.pending = True

    def finish(self) -> tuple[np.ndarray, float]:
        """Wait for the started reduction; return the reduced values (a view, valid until the
        next ``start``) and the seconds spent waiting for the other ranks."""
        count = len(self._values)
        tick = time.perf_counter()
        if self._in_window:
            reduced = self._reduced[:count]
            self.domain.collect_sums(reduced, maxed=self._maxed)
        elif self._requests:
            MPI.Request.Waitall(self._requests)
            self._requests = []
            reduced = self._reduced[:count]
        else:
            reduced = self._values
        self.pending = False
        return reduced, (time.perf_counter() - tick if self.comm.size > 1 else 0.0)
