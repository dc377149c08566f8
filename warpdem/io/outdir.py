"""The output-directory policy of ``triax``, ``sweep`` and ``calibrate`` (docs/results.md).

- One process per run directory: rank 0 takes ``LOCK_NAME`` (an ``flock`` on a file holding
  the owner's host and pid) before anything is written and keeps it to the end. The kernel
  drops the lock when its process dies, even by SIGKILL, so a stale lock never blocks; a live
  one refuses the second run with one line naming its owner.
- A new run refuses a directory that holds files of an earlier run (any of ``RUN_FILES``)
  unless ``--overwrite`` is given, or unless they are the files of the same configuration
  killed before its first checkpoint (config.toml with this run's hash and no
  checkpoint.h5), which is started again. What is to be removed is only noted by the check:
  ``Claim.commit`` removes it once every other check of the run has passed, and
  ``Claim.release`` after a refusal leaves the directory as it was.
- ``--resume DIR`` continues only the run that checkpoint.h5, config.toml and results.h5 all
  name: the run id written into checkpoint.h5 and results.h5 at the start, and the resolved
  config, which config.toml must resolve to as well (comments and layout aside).
- A study (sweep, calibrate) reuses a finished test only when its config.toml resolves to the
  configuration the command asks for that test; otherwise it refuses, naming the test and the
  first key that differs (``stale_test``).
- Every problem (not a directory, not creatable, not writable) is found on rank 0 before any
  simulation, by creating and removing a probe file, and reported on every rank as one
  ConfigError line naming the path; a write that fails later is an ``OutputError`` (one line
  with the path, exit 2) on every rank (``rank0_writes``).
"""

import contextlib
import fcntl
import hashlib
import json
import os
import shutil
import socket
import tomllib
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from warpdem.config import ConfigError

RUN_FILES = ("config.toml", "summary.json", "results.h5", "curves.csv", "checkpoint.h5",
             "plots", "vtk")
"""What a triaxial run writes into its output directory."""
STUDY_FILES = ("sweep.csv", "critical_state.json", "plots", "calibration.csv",
               "calibrated.toml", "tests")
"""What sweep and calibrate write into their output directory, beside the tests' folders."""
TEMPORARY_SUFFIX = ".tmp"
"""Files being written are named NAME.tmp and renamed when complete."""
PROBE = ".warpdem-write-probe"
LOCK_NAME = ".warpdem.lock"
"""The lock file of a directory in use (docs/results.md "One process per directory")."""


class OutputError(ConfigError):
    """A file of the run could not be written (disk full, permissions): one line, exit 2."""


def config_hash(config_text: str) -> str:
    """sha256 hex digest of a resolved config's TOML text."""
    return hashlib.sha256(config_text.encode()).hexdigest()


def new_run_id() -> str:
    """A fresh run identity (random, 32 hex digits)."""
    return uuid.uuid4().hex


def _leftovers(directory: Path, names=RUN_FILES) -> list[str]:
    """Names in ``directory`` that a run writes, including unfinished temporary files."""
    return [entry.name for entry in sorted(directory.iterdir())
            if entry.name.removesuffix(TEMPORARY_SUFFIX) in names]


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def _probe(directory: Path, flag: str) -> bool:
    """Create (if missing) and write-test ``directory``; True when it was created here.
    ConfigError naming ``flag``, the path and the problem."""
    text = str(directory)
    if directory.exists() and not directory.is_dir():
        raise ConfigError(f"{flag} {text!r}: exists and is not a directory")
    created = not directory.exists()
    try:
        directory.mkdir(parents=True, exist_ok=True)
        probe = directory / PROBE
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as error:
        raise ConfigError(f"{flag} {text!r}: not writable ({error.strerror or error})"
                          ) from None
    return created


def _in_use(directory: Path, flag: str, fd: int) -> ConfigError:
    """The one line for a directory whose lock another process holds (read from ``fd``, the
    lock file, which is closed)."""
    owner = os.read(fd, 4096).decode(errors="replace").strip() or "{}"
    os.close(fd)
    try:
        who = json.loads(owner)
        owner = f"process {who.get('pid')} on {who.get('host')}"
    except ValueError:
        pass
    return ConfigError(f"{flag} {str(directory)!r}: in use by another warpdem run ({owner}): "
                       f"wait for it to end, or choose another directory")


def _lock(directory: Path, flag: str) -> int:
    """Take the directory's lock (an flock held until ``_unlock``); ConfigError naming the
    owner when another live process holds it."""
    path = directory / LOCK_NAME
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise _in_use(directory, flag, fd) from None
        # the file may have been removed by its last owner between open and flock
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    os.ftruncate(fd, 0)
    os.write(fd, json.dumps({"host": socket.gethostname(), "pid": os.getpid()}).encode())
    return fd


def check_free(directory: Path, flag: str) -> None:
    """ConfigError when a live process holds ``directory``'s lock (takes nothing)."""
    path = directory / LOCK_NAME
    if not path.is_file():
        return
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        raise _in_use(directory, flag, fd) from None
    os.close(fd)


def _unlock(directory: Path, fd: int) -> None:
    try:
        os.unlink(directory / LOCK_NAME)
    except FileNotFoundError:
        pass
    os.close(fd)


@dataclass
class Claim:
    """A directory held for one run (rank 0): its lock, whether this run created it, and
    what ``commit`` removes once the run is accepted."""

    directory: Path
    created: bool
    lock: int
    remove: list[str] = field(default_factory=list)

    def commit(self) -> None:
        """Remove the earlier files this run replaces (the run has passed every check)."""
        for name in self.remove:
            _remove(self.directory / name)
        self.remove = []

    def release(self, refused: bool = False) -> None:
        """Drop the lock; after a refusal, also the directory if this run created it."""
        if self.lock < 0:
            return
        _unlock(self.directory, self.lock)
        self.lock = -1
        if refused and self.created:
            try:
                self.directory.rmdir()
            except OSError:
                pass  # something else was put there meanwhile: leave it


def resolved_text(text: str) -> str | None:
    """The resolved config of a config.toml's text (comments and layout dropped), or None
    when it is not a valid config."""
    from warpdem.config import build_config, config_to_toml

    try:
        return config_to_toml(build_config(tomllib.loads(text)))
    except (tomllib.TOMLDecodeError, ConfigError, TypeError, ValueError):
        return None


def claim_new_run(directory: Path, overwrite: bool, config_text: str) -> Claim:
    """Rank 0: hold ``directory`` for a new run of ``config_text``, or raise ConfigError
    (nothing removed; see the module notes for what ``commit`` will remove)."""
    created = _probe(directory, "--output-dir")
    claim = Claim(directory, created, _lock(directory, "--output-dir"))
    try:
        found = _leftovers(directory)
        config_path = directory / "config.toml"
        restart = (found and "checkpoint.h5" not in found and "summary.json" not in found
                   and config_path.is_file()
                   and resolved_text(config_path.read_text()) == config_text)
        if found and not (overwrite or restart):
            raise ConfigError(
                f"--output-dir {str(directory)!r} holds another run's files "
                f"({', '.join(found)}): continue it with --resume {directory}, choose another "
                f"directory, or pass --overwrite to remove them")
        claim.remove = found
    except BaseException:
        claim.release(refused=True)
        raise
    return claim


def claim_resume(directory: Path, checkpoint: dict) -> Claim:
    """Rank 0: hold ``directory`` to continue the checkpoint's run, or ConfigError. Its
    ``commit`` removes the temporary files a killed write left behind."""
    from warpdem.io.results import read_attrs

    text = str(directory)
    _probe(directory, "--resume")
    claim = Claim(directory, False, _lock(directory, "--resume"))
    try:
        config_path = directory / "config.toml"
        if not config_path.is_file():
            raise ConfigError(f"--resume {text!r}: config.toml is missing: this is not the "
                              f"directory of the checkpointed run")
        if resolved_text(config_path.read_text()) != resolved_text(checkpoint["config"]):
            raise ConfigError(f"--resume {text!r}: config.toml differs from the checkpoint's "
                              f"settings (another run wrote here): refusing to continue")
        results_path = directory / "results.h5"
        if results_path.is_file():
            attrs = read_attrs(results_path)
            if attrs.get("run_id") != checkpoint["run_id"]:
                raise ConfigError(f"--resume {text!r}: results.h5 belongs to another run "
                                  f"(run id {attrs.get('run_id')!r}, checkpoint "
                                  f"{checkpoint['run_id']!r}): refusing to continue")
        claim.remove = [name + TEMPORARY_SUFFIX for name in RUN_FILES
                        if (directory / (name + TEMPORARY_SUFFIX)).is_file()]
    except BaseException:
        claim.release()
        raise
    return claim


def claim_study(directory: Path, overwrite: bool, flag: str = "--output-dir") -> Claim:
    """Rank 0: hold a sweep's or a calibration's directory; with ``overwrite`` its commit
    removes what an earlier study wrote there (its tests' folders are named by the caller
    through ``remove``)."""
    created = _probe(directory, flag)
    claim = Claim(directory, created, _lock(directory, flag))
    if overwrite:
        claim.remove = _leftovers(directory, STUDY_FILES)
    return claim


def first_difference(old: dict, new: dict, prefix: str = "") -> tuple[str, object, object]:
    """(dotted key, old value, new value) of the first key whose values differ."""
    for key in list(new) + [k for k in old if k not in new]:
        a, b = old.get(key), new.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            found = first_difference(a, b, f"{prefix}{key}.")
            if found[0]:
                return found
        elif a != b:
            return f"{prefix}{key}", a, b
    return "", None, None


def stale_test(directory: Path, config_text: str) -> str | None:
    """Why the test in ``directory`` cannot be reused for ``config_text`` (None: it can, or
    nothing is there): the first key whose value differs, as one phrase."""
    path = directory / "config.toml"
    if not path.is_file():
        return None
    text = path.read_text()
    if resolved_text(text) == config_text:
        return None
    try:
        old = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return "its config.toml is not valid TOML"
    key, was, asked = first_difference(old, tomllib.loads(config_text))
    return f"{key} = {was!r} there, {asked!r} asked" if key else "its config.toml is not valid"


class WriteError(OSError):
    """A file could not be written: its path and the reason in a few words."""

    def __init__(self, path: Path, error: OSError):
        reason = error.strerror or str(error)
        if "error message = '" in reason:  # HDF5's wording holds the system's reason
            reason = reason.split("error message = '", 1)[1].split("'", 1)[0]
        super().__init__(error.errno, reason.splitlines()[0] if reason else "I/O error",
                         str(path))


@contextlib.contextmanager
def atomic_path(path: Path):
    """The temporary path to write ``path``'s new content to (``path`` + TEMPORARY_SUFFIX),
    renamed onto ``path`` when the block ends; when it fails, the temporary file is removed
    (the old ``path`` stays whole) and a WriteError names ``path``."""
    tmp = path.with_name(path.name + TEMPORARY_SUFFIX)
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as error:
        tmp.unlink(missing_ok=True)
        raise WriteError(path, error) from None


def rank0_writes(comm, write) -> None:
    """Run ``write()`` on rank 0 and raise a WriteError of it on every rank as one
    OutputError line naming the path (collective)."""
    message = None
    if comm.rank == 0:
        try:
            write()
        except OSError as error:
            message = (f"cannot write {str(error.filename or '')!r}: {error.strerror or error}; "
                       f"the last checkpoint is intact")
    message = comm.bcast(message, root=0)
    if message is not None:
        raise OutputError(message)


def verdict_on_rank0(comm, check):
    """Run ``check()`` on rank 0 and raise its ConfigError on every rank (collective);
    returns its result on rank 0, None elsewhere."""
    message = result = None
    if comm.rank == 0:
        try:
            result = check()
        except ConfigError as error:
            message = str(error)
    message = comm.bcast(message, root=0)
    if message is not None:
        raise ConfigError(message)
    return result
