"""Program for the abort test: rank 1 raises while the others wait in a collective."""

import sys

from mpi4py import MPI

from warpdem.cli import guarded


def body():
    comm = MPI.COMM_WORLD
    if comm.rank == 1:
        raise RuntimeError("deliberate failure on rank 1")
    comm.Barrier()  # never completes: rank 1 is gone
    return 0


if __name__ == "__main__":
    sys.exit(guarded(MPI.COMM_WORLD, body))
