"""Checkpoints: the full state of a triaxial test in one HDF5 file, and exact restart.

``DIR/checkpoint.h5`` holds, pid-sorted: every EXCHANGE particle field (position, velocities,
radius, mass, inertia, ...), each particle's contact-history slots (partner pids, shear force,
rolling and twisting moments, last normal), and the walls with their servo state, the contact
constants, dt, step, time, the last exact wall sums, the phase and its loop state, the recorded
series, the VTU frame list and the resolved config. It is written to ``checkpoint.h5.tmp`` and
renamed, so a crash leaves the previous checkpoint intact; results.h5 is rewritten (also
atomically) at the same moments, so the curves can be read while the run goes on.

Restart is exact: a resumed run is the same computation as an uninterrupted one on any number
of ranks, because the state above is everything the step reads (the neighbour list is rebuilt,
which never changes results: it is a superset of the contacts and history is matched by pid).
"""

import json
import os
from pathlib import Path

import numpy as np
from mpi4py import MPI

from warpdem.config import ConfigError
from warpdem.io.outdir import config_hash
from warpdem.parallel.domain import EXCHANGE_FIELDS
from warpdem.parallel.reduce import gather_by_pid

FORMAT = "warpdem-checkpoint"
VERSION = 2
HISTORY = ["partner_pid", "shear", "rolling", "twisting", "contact_normal"]
FINISHED_PHASE = 4
"""Largest phase id a checkpoint holds (a finished run; warpdem/apps/triax.py)."""
LAST_STEP = ["force", "torque"]
"""Per-particle results of the last step, read by a record made before the next step."""


def _gather(sim) -> dict:
    """pid-sorted particle fields and history slots of all ranks, on every rank (collective)."""
    comm = sim.comm
    pid = sim.owned("pid")
    owned = len(pid)
    nl = sim.neighbor
    width = comm.allreduce(nl.slots, op=MPI.MAX)
    out = sim.gather([n for n in EXCHANGE_FIELDS + LAST_STEP if n != "pid"])
    rows = nl.host_rows(np.arange(owned))
    for name in HISTORY:
        values = rows[name]
        padded = np.zeros((owned, width) + values.shape[2:], dtype=values.dtype)
        padded[:, : values.shape[1]] = values
        flat = padded.reshape(owned, -1)
        out[name] = gather_by_pid(comm, pid, flat).reshape((-1, width) + values.shape[2:])
    out["partner_count"] = gather_by_pid(comm, pid, rows["partner_count"].reshape(owned, 1))[:, 0]
    return out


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
        """Write checkpoint.h5 and results.h5 (collective; rank 0 writes)."""
        import h5py

        from warpdem.io import results

        data = capture(test)
        final = test.final_state()
        if self.comm.rank != 0:
            return
        path = self.directory / "checkpoint.h5"
        tmp = self.directory / "checkpoint.h5.tmp"
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT
            f.attrs["version"] = VERSION
            f.attrs["config"] = self.config_text
            f.attrs["config_hash"] = config_hash(self.config_text)
            f.attrs["run_id"] = self.attrs["run_id"]
            f.attrs["state"] = json.dumps(data["state"])
            group = f.create_group("particles")
            for name, values in data["particles"].items():
                group.create_dataset(name, data=values)
            group = f.create_group("series")
            for name, values in data["series"].items():
                group.create_dataset(name, data=values)
            f.attrs["complete"] = True
        os.replace(tmp, path)
        results.write_results(self.directory / "results.h5", data["series"], final, self.attrs)


def capture(test) -> dict:
    """The checkpoint contents of a test, in memory, on every rank (collective)."""
    sim = test.sim
    state = {
        "phase": test.phase, "loop": test.loop, "info": test.info, "timing": test.totals(),
        "imported": test.imported, "next_frame": test.next_frame,
        "frames": test.vtu.frames if test.vtu is not None else [],
        "step": sim.step_count, "time": sim.time, "dt": sim.dt,
        "force_resolution": sim.force_resolution,
        "stiffness_resolution": sim.stiffness_resolution,
        "contact": {k: getattr(sim.params, k) for k in (
            "stiffness_ratio", "tan_friction", "rolling_stiffness", "rolling_plastic",
            "twisting_stiffness")},
        "walls": {k: np.asarray(v).tolist() for k, v in sim.walls.state().items()},
        "wall_force": sim.wall_force.tolist(), "wall_stiffness": sim.wall_stiffness.tolist(),
        "wall_contacts": [int(v) for v in sim.wall_contacts],
    }
    return {"state": json.loads(json.dumps(state)), "particles": _gather(sim),
            "series": test.recorder.series()}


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
            if int(f.attrs["version"]) != VERSION:
                raise ConfigError(f"--resume {str(path)!r}: checkpoint version "
                                  f"{f.attrs['version']} is not {VERSION}")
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
    """ConfigError unless the checkpoint's parts agree: config text and its hash, the
    particle count and pid set (0..N-1) of every particle array, the configured particle
    count, the walls, the particles inside them, and the phase."""
    import tomllib

    from warpdem.config import build_config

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
    if not config.sample.packing_file and config.sample.particles != n:
        fail(f"{n} particles, but its settings generate sample.particles = "
             f"{config.sample.particles}")
    state = data["state"]
    if not (1 <= state["phase"] <= FINISHED_PHASE and state["step"] >= 0):
        fail(f"phase {state['phase']} at step {state['step']}")
    lower = np.asarray(state["walls"]["lower"])
    upper = np.asarray(state["walls"]["upper"])
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))
            and np.all(upper > lower)):
        fail(f"walls {lower.tolist()} - {upper.tolist()}")
    margin = 2.0 * float(part["radius"].max())
    outside = np.any((part["position"] < lower - margin) | (part["position"] > upper + margin),
                     axis=1)
    if np.any(outside):
        fail(f"{int(outside.sum())} particles lie outside its walls")


def restore(test, data: dict) -> None:
    """Rebuild ``test.sim`` and the test's phase state from a checkpoint (collective)."""
    from warpdem.apps.triax import Recorder
    from warpdem.simulation import Simulation
    from warpdem.walls.servo import AxisControl, WallServo

    c = test.config
    state = data["state"]
    part = data["particles"]
    walls = state["walls"]
    servo = WallServo(walls["lower"], walls["upper"], c.servo.stress_damping, c.servo.memory,
                      c.servo.max_velocity)
    servo.previous[:] = walls["previous"]
    servo.goal[:] = walls["goal"]
    servo.strain_rate[:] = walls["strain_rate"]
    servo.current_rate[:] = walls["current_rate"]
    servo.ramp_steps[:] = walls["ramp_steps"]
    servo.control = [AxisControl(v) for v in walls["control"]]
    sim = Simulation(test.comm, c.material.young_modulus, c.material.density,
                     np.asarray(walls["lower"]), np.asarray(walls["upper"]),
                     skin=c.run.skin_factor * float(np.mean(part["radius"])),
                     damping=c.run.damping, device=c.run.device, servo=servo,
                     pair_sum=c.run.pair_sum)
    contact = state["contact"]
    sim.params.stiffness_ratio = contact["stiffness_ratio"]
    sim.params.tan_friction = contact["tan_friction"]
    sim.params.rolling_stiffness = contact["rolling_stiffness"]
    sim.params.rolling_plastic = contact["rolling_plastic"]
    sim.params.twisting_stiffness = contact["twisting_stiffness"]
    sim.set_dt(state["dt"])
    sim.load(part["pid"], part["position"], part["radius"], part["velocity"],
             part["angular_velocity"])
    rows = np.searchsorted(part["pid"], sim.owned("pid"))
    for name in EXCHANGE_FIELDS + LAST_STEP:
        if name not in ("pid", "position", "radius", "velocity", "angular_velocity"):
            sim.particles.set_rows(name, part[name][rows])
    width = part["partner_pid"].shape[1]
    sim.neighbor.reserve(sim.particles.capacity, width)
    history = {name: part[name][rows] for name in HISTORY}
    history["partner_count"] = part["partner_count"][rows].astype(np.int32)
    sim.neighbor.set_host_rows(history, 0)
    sim.force_resolution = state["force_resolution"]
    sim.stiffness_resolution = state["stiffness_resolution"]
    sim.step_count = state["step"]
    sim.time = state["time"]
    sim.wall_force = np.asarray(state["wall_force"])
    sim.wall_stiffness = np.asarray(state["wall_stiffness"])
    sim.wall_contacts = np.asarray(state["wall_contacts"], dtype=np.int64)
    # lists and ghosts now, so a record made before the next step sees valid ones (rows keep
    # their particles: ownership was just assigned by position, nothing migrates)
    sim.rebuild()
    test.sim = sim
    test.phase = state["phase"]
    test.loop = state["loop"]
    test.info = state["info"]
    test.timing = state["timing"]
    test.imported = state["imported"]
    test.next_frame = state["next_frame"]
    test.recorder = Recorder({k: list(v) for k, v in data["series"].items()
                              if k not in ("axial_strain", "volumetric_strain", "strain_xx",
                                           "strain_yy", "strain_zz")})
    if state["frames"] and test.output_dir is not None and c.output.vtk_interval:
        from warpdem.io.vtu import VtuWriter

        test.vtu = VtuWriter(test.output_dir, test.comm)
        test.vtu.frames = [tuple(f) for f in state["frames"]]
