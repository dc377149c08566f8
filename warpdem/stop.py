"""Stop requests: SIGINT (Ctrl-C) and SIGTERM end a run cleanly, on every rank together.

The handlers (``install``, called by the CLI) only note the signal. ``check`` is called at
each record, a point every rank of the test reaches at the same step: it takes the largest
signal noted on any rank (one allreduce of one integer a record), so a signal delivered to
one rank only stops them all at the same step, where the run writes its checkpoint and exits
128 + the signal's number (docs/restart.md "Stopping a run"). A second signal to a rank that
is already stopping ends that process at once.
"""

import os
import signal
import sys

from mpi4py import MPI

_requested = 0
SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(Exception):
    """A stop request reached every rank (raised by ``check`` on all of them)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum

    @property
    def exit_code(self) -> int:
        """128 + the signal's number: 130 for SIGINT, 143 for SIGTERM."""
        return 128 + self.signum


def _note(signum, frame) -> None:
    global _requested
    if _requested:
        os.write(sys.stderr.fileno(), b"warpdem: stopped at once by a second signal; resume "
                                      b"from the last checkpoint with --resume DIR\n")
        os._exit(128 + signum)
    _requested = signum


def install() -> None:
    """Note SIGINT and SIGTERM instead of raising or dying (this process)."""
    for signum in SIGNALS:
        signal.signal(signum, _note)


def requested() -> int:
    """The signal noted on this rank (0: none)."""
    return _requested


def check(comm) -> None:
    """Raise Interrupted on every rank of ``comm`` when any of them noted a signal
    (collective)."""
    signum = comm.allreduce(_requested, op=MPI.MAX)
    if signum:
        raise Interrupted(signum)
