"""Checkpoints: the full state of a triaxial test in one HDF5 file, and exact restart.

``DIR/checkpoint.h5`` holds, pid-sorted: every EXCHANGE particle field (position, velocities,
radius, mass, inertia, ...), each particle's contact-history slots (partner pids and the
contact law's history blocks, whatever the law keeps in them; the law's name and block layout
are attributes), and the walls with their servo state, the material of the current phase, dt,
the StepState (step, time, the last exact wall sums and their resolutions; in a periodic cell
the cell's sums, volume and deformation rate), the phase and its
loop state, the recorded series, the VTU frame list and the resolved config. It is written to
``checkpoint.h5.tmp`` and renamed, so a crash leaves the previous checkpoint intact; results.h5
is rewritten (also atomically) at the same moments, so the curves can be read while the run
goes on.

The test's part of the state is ``Triaxial.state`` and ``Triaxial.from_state``
(warpdem/apps/triax.py); this module writes and reads it, and holds the particles' part
(``particle_state``, ``load_particles``). Restart is exact: a resumed run is the same
computation as an uninterrupted one on any number of ranks, because the state above is
everything the step reads (the neighbour list is rebuilt, which never changes results: it is
a superset of the contacts and history is matched by pid).
"""

import json
import math
from pathlib import Path

import numpy as np
from mpi4py import MPI

from warpdem.config import ConfigError
from warpdem.io.outdir import atomic_path, config_hash
from warpdem.neighbor.pairs import CARRIED
from warpdem.parallel.domain import EXCHANGE_FIELDS
from warpdem.parallel.reduce import gather_by_pid
from warpdem.phases import FINISHED

FORMAT = "warpdem-checkpoint"
VERSION = 6
READABLE_VERSIONS = (4, 5, 6)
"""Version 5 adds the periodic cell's state to the StepState (empty with walls), so a
version 4 checkpoint (walls) restores unchanged; version 6 stores 10 cell sums instead of 16
(the kinetic sums folded into the stress sums, warpdem/cell.py ``restored_sums``)."""
LAST_STEP = ["force", "torque"]
"""Per-particle results of the last step, read by a record made before the next step."""


def particle_state(sim) -> dict:
    """The particles' part of a test's state: pid-sorted EXCHANGE fields, the last step's
    force and torque and the history slots of all ranks, on every rank (collective)."""
    comm = sim.comm
    pid = sim.owned("pid")
    owned = len(pid)
    nl = sim.neighbor
    width = comm.allreduce(nl.slots, op=MPI.MAX)
    out = sim.gather([n for n in EXCHANGE_FIELDS + LAST_STEP if n != "pid"])
    rows = nl.host_rows(np.arange(owned))
    for name in CARRIED:
        values = rows[name]
        padded = np.zeros((owned, width) + values.shape[2:], dtype=values.dtype)
        padded[:, : values.shape[1]] = values
        flat = padded.reshape(owned, -1)
        out[name] = gather_by_pid(comm, pid, flat).reshape((-1, width) + values.shape[2:])
    out["partner_count"] = gather_by_pid(comm, pid, rows["partner_count"].reshape(owned, 1))[:, 0]
    return out


def load_particles(sim, part: dict) -> None:
    """Load ``particle_state``'s arrays into a new ``sim`` (collective): rows by position,
    every field and history slot as saved; then the lists and ghosts, so a record made before
    the next step sees valid ones (rows keep their particles: ownership was just assigned by
    position, nothing migrates)."""
    given = ("pid", "position", "radius", "velocity", "angular_velocity")
    fields = {name: part[name] for name in EXCHANGE_FIELDS + LAST_STEP if name not in given}
    history = {name: part[name] for name in CARRIED}
    history["partner_count"] = part["partner_count"].astype(np.int32)
    sim.load(part["pid"], part["position"], part["radius"], part["velocity"],
             part["angular_velocity"], fields=fields, history=history)
    sim.rebuild()


class Checkpointer:
    """Writes checkpoints every ``interval`` steps (0: only when asked) into ``directory``."""

    def __init__(self, directory: Path, comm, interval: int, config_text: str, attrs: dict):
        self.directory = Path(directory)
        self.comm = comm
        self.interval = interval
        self.config_text = config_text
        self.attrs = attrs
        self.next_step = None

    def maybe_write(self, test) -> None:
        if self.interval == 0:
            return
        step = test.sim.step_count
        if self.next_step is None:
            self.next_step = (step // self.interval + 1) * self.interval
        if step >= self.next_step:
            self.write(test)
            self.next_step = (step // self.interval + 1) * self.interval

    def write(self, test) -> None:
        """Write checkpoint.h5 and results.h5 (collective; rank 0 writes; an OutputError on
        every rank when they cannot be written, the previous checkpoint left whole)."""
        from warpdem.io.outdir import rank0_writes

        data = test.state()
        final = test.final_state()
        rank0_writes(self.comm, lambda: self._write(test, data, final))

    def _write(self, test, data: dict, final: dict) -> None:
        import h5py

        from warpdem.io import results

        with atomic_path(self.directory / "checkpoint.h5") as tmp, h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT
            f.attrs["version"] = VERSION
            f.attrs["config"] = self.config_text
            f.attrs["config_hash"] = config_hash(self.config_text)
            f.attrs["run_id"] = self.attrs["run_id"]
            f.attrs["contact_law"] = test.sim.law.name
            f.attrs["history_layout"] = json.dumps(
                [[h.name, h.width] for h in test.sim.law.history])
            f.attrs["state"] = json.dumps(data["state"])
            group = f.create_group("particles")
            for name, values in data["particles"].items():
                group.create_dataset(name, data=values)
            group = f.create_group("series")
            for name, values in data["series"].items():
                group.create_dataset(name, data=values)
            f.attrs["complete"] = True
        results.write_results(self.directory / "results.h5", data["series"], final, self.attrs)


def read_checkpoint(directory: Path) -> dict:
    """Checkpoint contents; ConfigError for a missing, truncated or foreign file."""
    import h5py

    path = Path(directory) / "checkpoint.h5"
    if not path.is_file():
        raise ConfigError(f"--resume {str(directory)!r}: no checkpoint.h5 there")
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != FORMAT or not f.attrs.get("complete", False):
                raise ConfigError(f"--resume {str(path)!r}: not a warpdem checkpoint")
            if int(f.attrs["version"]) not in READABLE_VERSIONS:
                raise ConfigError(f"--resume {str(path)!r}: checkpoint version "
                                  f"{f.attrs['version']} is not one of {READABLE_VERSIONS}")
            data = {"config": f.attrs["config"], "config_hash": f.attrs["config_hash"],
                    "run_id": f.attrs["run_id"], "state": json.loads(f.attrs["state"]),
                    "particles": {k: np.asarray(v) for k, v in f["particles"].items()},
                    "series": {k: np.asarray(v) for k, v in f["series"].items()}}
    except ConfigError:
        raise
    except (OSError, KeyError, ValueError) as error:
        raise ConfigError(f"--resume {str(path)!r}: unreadable checkpoint ({error})") from None
    _self_check(data, path)
    return data


def _self_check(data: dict, path: Path) -> None:
    """ConfigError unless the checkpoint's parts agree and hold valid values: config text and
    its hash, the particle count and pid set (0..N-1) of every particle array, finite
    particle fields with positive radius, mass and inertia, the configured particle count,
    the phase, the material (its own checks), a finite positive dt and a finite step state,
    the walls and the particles inside them."""
    import tomllib

    from warpdem.config import MaterialConfig, build_config

    def fail(what: str) -> None:
        raise ConfigError(f"--resume {str(path)!r}: damaged checkpoint: {what}")

    if config_hash(data["config"]) != data["config_hash"]:
        fail("its settings do not match their recorded hash")
    config = build_config(tomllib.loads(data["config"]))
    part = data["particles"]
    pid = part.get("pid")
    if pid is None or not np.array_equal(pid, np.arange(len(pid))):
        fail("the particle ids are not 0..N-1")
    n = len(pid)
    for name, values in part.items():
        if len(values) != n:
            fail(f"particle field {name!r} has {len(values)} rows, not {n}")
        if values.dtype.kind == "f" and not np.all(np.isfinite(values)):
            bad = int(np.sum(~np.isfinite(values).reshape(n, -1).all(axis=1)))
            fail(f"particle field {name!r} has non-finite values in {bad} rows")
    for name in ("radius", "mass", "inertia"):
        if name in part and not np.all(part[name] > 0):
            fail(f"particle field {name!r} has {int(np.sum(~(part[name] > 0)))} values <= 0")
    if not config.sample.packing_file and config.sample.particles != n:
        fail(f"{n} particles, but its settings generate sample.particles = "
             f"{config.sample.particles}")
    state = data["state"]
    step = state["step_state"]["step"]
    if not (1 <= state["phase"] <= FINISHED and step >= 0):
        fail(f"phase {state['phase']} at step {step}")
    if state["material"]["contact_law"] != config.material.contact_law:
        fail(f"its particles ran the {state['material']['contact_law']!r} contact law, its "
             f"settings say {config.material.contact_law!r}")
    try:
        MaterialConfig(**state["material"])
    except (ConfigError, TypeError) as error:
        fail(f"its material: {error}")
    dt = state["dt"]
    if not (isinstance(dt, float) and math.isfinite(dt) and dt > 0):
        fail(f"time step {dt!r}")
    numbers = [v for v in state["step_state"].values() if isinstance(v, float)]
    if not all(math.isfinite(v) for v in numbers):
        fail("non-finite values in its step state")
    lower = np.asarray(state["walls"]["lower"])
    upper = np.asarray(state["walls"]["upper"])
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))
            and np.all(upper > lower)):
        fail(f"walls {lower.tolist()} - {upper.tolist()}")
    if config.sample.boundary == "periodic":
        return  # positions are unwrapped: a sphere may have crossed any face
    margin = 2.0 * float(part["radius"].max())
    outside = np.any((part["position"] < lower - margin) | (part["position"] > upper + margin),
                     axis=1)
    if np.any(outside):
        fail(f"{int(outside.sum())} particles lie outside its walls")
