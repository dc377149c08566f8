"""The output-directory policy of ``triax`` (docs/results.md).

- A new run refuses a directory that holds files of an earlier run (any of ``RUN_FILES``)
  unless ``--overwrite`` is given, which removes exactly those files first; other files in
  the directory are never touched.
- ``--resume DIR`` continues only the run that checkpoint.h5, config.toml and results.h5 all
  name: the run id written into checkpoint.h5 and results.h5 at the start, and the hash of
  the resolved config, which must be the hash of config.toml's text too.
- Every problem (not a directory, not creatable, not writable) is found on rank 0 before any
  simulation, by creating and removing a probe file, and reported on every rank as one
  ConfigError line naming the path.
"""

import hashlib
import os
import shutil
import uuid
from pathlib import Path

from warpdem.config import ConfigError

RUN_FILES = ("config.toml", "summary.json", "results.h5", "curves.csv", "checkpoint.h5",
             "plots", "vtk")
"""What a triaxial run writes into its output directory."""
TEMPORARY_SUFFIX = ".tmp"
"""Files being written are named NAME.tmp and renamed when complete."""
PROBE = ".warpdem-write-probe"


def config_hash(config_text: str) -> str:
    """sha256 hex digest of a resolved config's TOML text."""
    return hashlib.sha256(config_text.encode()).hexdigest()


def new_run_id() -> str:
    """A fresh run identity (random, 32 hex digits)."""
    return uuid.uuid4().hex


def _leftovers(directory: Path) -> list[str]:
    """Names in ``directory`` that a run writes, including unfinished temporary files."""
    return [entry.name for entry in sorted(directory.iterdir())
            if entry.name.removesuffix(TEMPORARY_SUFFIX) in RUN_FILES]


def _probe(directory: Path, flag: str = "--output-dir") -> None:
    """Create (if missing) and write-test ``directory``; ConfigError naming ``flag``, the path
    and the problem."""
    text = str(directory)
    if directory.exists() and not directory.is_dir():
        raise ConfigError(f"{flag} {text!r}: exists and is not a directory")
    try:
        directory.mkdir(parents=True, exist_ok=True)
        probe = directory / PROBE
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as error:
        raise ConfigError(f"{flag} {text!r}: not writable ({error.strerror or error})"
                          ) from None


def check_new_run(directory: Path, overwrite: bool) -> bool:
    """Rank 0: make ``directory`` ready for a new run, or raise ConfigError (nothing removed
    unless ``overwrite``); True when the directory was created here."""
    if directory.is_dir():
        found = _leftovers(directory)
        if found and not overwrite:
            raise ConfigError(
                f"--output-dir {str(directory)!r} holds another run's files "
                f"({', '.join(found)}): continue it with --resume {directory}, choose another "
                f"directory, or pass --overwrite to remove them")
        _probe(directory)
        for name in found:
            path = directory / name
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            else:
                path.unlink()
        return False
    _probe(directory)
    return True


def check_resume(directory: Path, checkpoint: dict) -> None:
    """Rank 0: the files of ``directory`` belong to the checkpoint's run, or ConfigError.
    Removes the temporary files a killed write left behind."""
    from warpdem.io.results import read_attrs

    text = str(directory)
    _probe(directory, "--resume")
    want_hash = checkpoint["config_hash"]
    config_path = directory / "config.toml"
    if not config_path.is_file():
        raise ConfigError(f"--resume {text!r}: config.toml is missing: this is not the "
                          f"directory of the checkpointed run")
    if config_hash(config_path.read_text()) != want_hash:
        raise ConfigError(f"--resume {text!r}: config.toml differs from the checkpoint's "
                          f"settings (another run wrote here): refusing to continue")
    results_path = directory / "results.h5"
    if results_path.is_file():
        attrs = read_attrs(results_path)
        if attrs.get("run_id") != checkpoint["run_id"]:
            raise ConfigError(f"--resume {text!r}: results.h5 belongs to another run "
                              f"(run id {attrs.get('run_id')!r}, checkpoint "
                              f"{checkpoint['run_id']!r}): refusing to continue")
    for name in RUN_FILES:
        stale = directory / (name + TEMPORARY_SUFFIX)
        if stale.is_file():
            os.unlink(stale)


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
