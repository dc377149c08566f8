"""Global sums that do not depend on the decomposition.

- ``exact_sum``: int64 fixed-point values (as the contact kernel writes for the walls) summed
  with an integer Allreduce; integer addition is associative, so every rank and every rank
  count gets the same bits.
- ``ordered_sum``: float values of owned particles summed exactly (allgather, then a correctly
  rounded math.fsum); used for diagnostics at record intervals (unbalanced force, kinetic
  energy, ...).
"""

import math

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


def ordered_sum(comm: MPI.Comm, pid: np.ndarray, columns: np.ndarray) -> np.ndarray:
    """Column sums over all owned particles of all ranks, in ascending pid order [k]."""
    columns = np.asarray(columns, dtype=np.float64)
    columns = columns.reshape(len(pid), columns.shape[1] if columns.ndim > 1 else 1)
    rows = gather_by_pid(comm, pid, columns)
    # fsum is correctly rounded, so the result does not even depend on the order
    return np.array([math.fsum(rows[:, c]) for c in range(columns.shape[1])])


def max_all(comm: MPI.Comm, value: float) -> float:
    """Largest value over ranks."""
    return value if comm.size == 1 else comm.allreduce(value, op=MPI.MAX)
