"""The DEM step of one rank: neighbour list, contact and boundary forces, integration.

One step (every rank, in lock-step):
1. rebuild if flagged: migrate, rebuild ghosts, rebuild the Verlet list (history by pid),
   then make the ghost refresh's plan and record the step's launches for the new rows;
2. refresh ghosts (FORWARD fields);
3. contact + wall kernel over the rows -> force, torque, the boundary's int64 sums (one
   scatter kernel, or a pair kernel and a per-particle gather, see warpdem.contact.kernels);
4. leapfrog kernel over owned rows, then the boundary's sums reduced over ranks (exact);
5. the boundary moves (the servo, from this step's exact sums; a cell also remaps the rows);
6. the largest displacement since the build plus the radius growth (and a cell's
   deformation) decides a rebuild at the next step when it exceeds skin / 2.
What differs between the six walls and a periodic cell (the sums, the servo's view of them,
the deformation, the images) is the Boundary's (warpdem/boundary.py); this module holds no
branch on it. Steps 4 and 6 share one collective (warpdem/parallel/reduce.py
``StepReduction``), started after the integration and completed after the next step's ghost
refresh (one wait per step for the other ranks; through the node's shared window when the
refresh goes that way). A step replays two fixed sequences of recorded launches
(warpdem/replay.py: the forces with their sums' zeroing, the leapfrog) and reads two small
status arrays; it allocates nothing.
"""

import dataclasses
import logging
import math
import time

import numpy as np
import warp as wp
from mpi4py import MPI

from warpdem.boundary import BOUNDARIES, FIXED_POINT_BITS, Boundary
from warpdem.config import PAIR_SUM_MODES, MaterialConfig
from warpdem.contact.kernels import kernels_for, record_force_launches
from warpdem.contact.registry import LAWS
from warpdem.device import use_native
from warpdem.protocol import boundary_name
from warpdem.integrate.kernels import record_integrate, scale_radii
from warpdem.neighbor.pairs import NeighborList, host_reader
from warpdem.parallel.domain import Domain
from warpdem.parallel.reduce import StepReduction, exact_sum, gather_by_pid, max_all, rounded_sum
from warpdem.replay import LaunchCache, Replay
from warpdem.state import Particles
from warpdem.types import Real
from warpdem.walls.servo import WallServo

log = logging.getLogger(__name__)


class UnstableError(RuntimeError):
    """The run produced non-finite values or particles escaped the walls."""


@dataclasses.dataclass(frozen=True)
class StepState:
    """Where a run stands between steps, beyond the particles: step count, time [s], the last
    step's exact wall sums (18 int64: forces, stiffnesses, contact counts; zero in a cell) and
    their fixed-point resolutions [N], [N/m]; ``cell`` the rest of the boundary's state
    (warpdem/boundary.py ``Boundary.state``: a cell's 10 sums, the volume they were taken in
    [m^3], the deformation rate [1/s] and the sums' resolutions [N m]; empty with walls). A
    checkpoint's contents (warpdem/io/checkpoint.py)."""

    step: int
    time: float
    wall_sums: tuple
    force_resolution: float
    stiffness_resolution: float
    cell: dict = dataclasses.field(default_factory=dict)


class Simulation:
    """DEM state and step of one rank.

    Args:
        comm: communicator of the ranks sharing this sample.
        material: the material of the current phase (``material.contact_law`` picks the
            law, warpdem/contact/registry.py; ``set_contact`` changes it between phases).
        lower, upper: initial wall positions [m], shape (3,).
        skin: Verlet skin [m].
        damping: global damping lambda [-].
        force_scale: typical wall force [N] setting the fixed-point resolution.
        device: Warp device.
        slots: initial contact slots per particle.
        servo: the walls and their control (default: fixed walls at lower, upper).
        pair_sum: 'scatter', 'gather' or 'auto' (scatter on the CPU, gather elsewhere): how
            pair forces are summed per particle (warpdem/contact/kernels.py; same bits on
            the CPU).
        resume: a StepState to continue from (a restart) instead of step 0.
        boundary: a ``sample.boundary`` name, warpdem/boundary.py ``BOUNDARIES`` ('walls',
            or 'periodic': the servo's box is then a periodic cell).
        native: run.native, 'auto', 'on' or 'off' (warpdem/device.py).
    """

    def __init__(self, comm: MPI.Comm, material: MaterialConfig, lower, upper, skin: float,
                 damping: float = 0.2, force_scale: float = 1.0, device: str = "cpu",
                 slots: int = 8, servo: WallServo | None = None, pair_sum: str = "auto",
                 resume: StepState | None = None, boundary: str = "walls", native: str = "auto"):
        if boundary not in BOUNDARIES:
            raise ValueError(f"boundary must be one of {tuple(BOUNDARIES)}")
        self.comm = comm
        self.device = device
        if pair_sum not in PAIR_SUM_MODES:
            raise ValueError(f"pair_sum must be one of {PAIR_SUM_MODES}, not {pair_sum!r}")
        self.pair_gather = pair_sum == "gather" or (pair_sum == "auto" and
                                               not wp.get_device(device).is_cpu)
        self.native = use_native(device, native)
        """Whether the native CPU code runs (run.native)."""
        self.walls = servo or WallServo(lower, upper)
        """The walls, or the faces of the cell, and their control."""
        self.walls.lower[:] = lower
        self.walls.upper[:] = upper
        self.boundary: Boundary = BOUNDARIES[boundary](
            self.walls, device, float(force_scale) * 2.0**-FIXED_POINT_BITS)
        self.law = LAWS[material.contact_law]
        self._kernel_sets = self.boundary.kernel_sets(kernels_for, self.law, self.native)
        """The contact kernels a step picks from (``Boundary.select_forces``)."""
        self.kernels = self._kernel_sets["forces"]
        self.material = material
        self.skin = float(skin)
        self.damping = float(damping)
        self.domain = Domain(comm, self.boundary.periodic, native=self.native,
                             slabs=self.boundary.sheared)
        self.particles = Particles(16, device)
        self.neighbor = NeighborList(comm, 16, slots, skin, device, self.law, native=self.native)
        self.neighbor.gather = self.pair_gather
        self._dt = 1.0
        self.params = self.law.build_params(material, self._dt)
        self._constants_version = 0
        self.status = wp.zeros(2, dtype=Real, device=device)
        self._status_host = host_reader(self.status)
        self._reduction = StepReduction(comm, self.domain, self.boundary.reduction_width)
        self._force_launches = LaunchCache()
        self._integrate_launch = LaunchCache()
        self.step_count = 0
        self.time = 0.0
        if resume is not None:
            self.step_count, self.time = int(resume.step), float(resume.time)
            self.boundary.force_resolution = resume.force_resolution
            self.boundary.restore(resume.wall_sums, resume.stiffness_resolution, resume.cell)
        self.radius_growth = 0.0
        self.r_max = 0.0
        self.needs_rebuild = True
        self.timers = {"neighbor": 0.0, "halo": 0.0, "forces": 0.0, "integrate": 0.0,
                       "walls": 0.0, "wait": 0.0}
        """Seconds per stage of the step; "wait" is the time spent waiting for the other
        ranks (for their ghost rows in the halo refresh, and to complete the step's
        collective), "halo" the rest of the refresh, "walls" the rest of the completion."""

    @classmethod
    def for_config(cls, config, comm: MPI.Comm, servo: WallServo, radius_mean: float,
                   material: MaterialConfig, force_scale: float = 1.0,
                   resume: StepState | None = None) -> "Simulation":
        """The Simulation of a triaxial test (the one place a run or a restart builds it):
        skin run.skin_factor * radius_mean [m], damping, device and pair sum from ``config``,
        ``material`` of the current phase."""
        run = config.run
        return cls(comm, material, servo.lower, servo.upper, skin=run.skin_factor * radius_mean,
                   damping=run.damping, force_scale=force_scale, device=run.device,
                   servo=servo, pair_sum=run.pair_sum, resume=resume,
                   boundary=boundary_name(config), native=run.native)

    # ---- set-up ---------------------------------------------------------------------------

    @property
    def dt(self) -> float:
        return self._dt

    def set_dt(self, dt: float) -> None:
        self._dt = float(dt)
        self.params = self.law.build_params(self.material, self._dt)
        self._constants_version += 1

    def set_material(self, material: MaterialConfig) -> None:
        """The material of the next steps (same contact law); rebuilds the law's constants."""
        if material.contact_law != self.law.name:
            raise ValueError(f"contact law {material.contact_law!r}: this simulation runs "
                             f"{self.law.name!r}")
        self.material = material
        self.set_dt(self._dt)

    def set_contact(self, **changes) -> None:
        """Change material keys of the current phase (friction_angle_deg, rolling_stiffness,
        ...; validated as the config is)."""
        self.set_material(dataclasses.replace(self.material, **changes))

    def state(self) -> StepState:
        """The StepState of this moment (after a completed step)."""
        b = self.boundary
        return StepState(self.step_count, self.time, tuple(int(v) for v in b.wall_sums),
                         b.force_resolution, b.stiffness_resolution, b.state())

    def load(self, pid: np.ndarray, position: np.ndarray, radius: np.ndarray,
             velocity: np.ndarray | None = None, angular_velocity: np.ndarray | None = None,
             fields: dict | None = None, history: dict | None = None):
        """Take the global particle set (identical on every rank, pid-sorted); keep the owned
        ones. ``fields``: further per-particle fields of all particles (a restart's mass,
        inertia, ...; default from the radius and density); ``history``: the padded contact
        history of all particles (as ``NeighborList.host_rows`` gives it)."""
        self.domain.frame = self.boundary.frame()
        mine = self.domain.owns(position, *self.boundary.decomposition_box())
        rows = np.nonzero(mine)[0]
        count = len(rows)
        p = self.particles
        # room for the ghosts of a decomposed run; one rank has none
        p.reserve(max(count, 1) + (count // 3 if self.comm.size > 1 else 0))
        self.neighbor.reserve(p.capacity, self.neighbor.slots)
        p.owned_count = count
        p.ghost_count = 0
        r = radius[rows].astype(np.float64)
        mass = self.material.density * 4.0 / 3.0 * np.pi * r**3
        zeros = np.zeros((count, 3))
        values = {"pid": pid[rows].astype(np.int64), "position": position[rows],
                  "position_ref": position[rows], "position_start": position[rows],
                  "velocity": zeros if velocity is None else velocity[rows],
                  "angular_velocity": zeros if angular_velocity is None else
                  angular_velocity[rows], "radius": r, "mass": mass,
                  "inertia": 0.4 * mass * r**2}
        for name, array in (fields or {}).items():
            values[name] = array[rows]
        values.update(self.boundary.row_fields(position[rows]))
        for name, array in values.items():
            p.set_rows(name, array)
        self.neighbor.clear()
        if history is not None:
            self.neighbor.reserve(p.capacity, history["partner_pid"].shape[1])
            self.neighbor.set_host_rows({k: v[rows] for k, v in history.items()}, 0)
        self.r_max = max_all(self.comm, float(r.max()) if count else 0.0)
        if self.boundary.stiffness_resolution == 0.0:
            r_mean = rounded_sum(self.comm, r)[0] / max(1, self.global_count())
            self.boundary.set_resolutions(self.law.stiffness_scale(
                self.material, max(r_mean, 1e-300)) * 2.0**-FIXED_POINT_BITS, r_mean)
        self.needs_rebuild = True

    def mark_shear_start(self) -> None:
        """Remember the current centres as the reference of the shear displacement."""
        p = self.particles
        wp.copy(p.position_start, p.position, count=p.owned_count)

    def memory_bytes(self) -> int:
        """Bytes held by this rank's Warp arrays (particles, pair lists, cells, buffers)."""
        arrays = list(self.particles.arrays.values()) + self.neighbor.arrays()
        return int(sum(a.capacity if hasattr(a, "capacity") and a.capacity else
                       a.size * wp.types.type_size_in_bytes(a.dtype) for a in arrays))

    def global_count(self) -> int:
        return self.comm.allreduce(self.particles.owned_count, op=MPI.SUM)

    @property
    def halo(self) -> float:
        """Halo width W = 2 R_max + skin [m] (R_max including growth since the build)."""
        return 2.0 * (self.r_max + self.radius_growth) + self.skin

    # ---- step -----------------------------------------------------------------------------

    def rebuild(self) -> None:
        """Migrate, rebuild ghosts and the Verlet list (collective)."""
        tick = time.perf_counter()
        p = self.particles
        self.boundary.before_build()
        self.domain.frame = self.boundary.frame()
        lower, upper = self.boundary.decomposition_box()
        r_owned = p.host("radius", slice(0, p.owned_count))
        self.r_max = max_all(self.comm, float(r_owned.max()) if len(r_owned) else 0.0)
        self.radius_growth = 0.0
        halo = self.halo
        self.domain.check_width(lower, upper, halo)
        self.domain.migrate(p, self.neighbor, lower, upper)
        self.domain.build_ghosts(p, self.neighbor, lower, upper, halo)
        self.neighbor.reserve(p.capacity, self.neighbor.slots)
        sub_lower, sub_upper = self.domain.bounds(lower, upper)
        positions = self.boundary.build_positions(p)
        self.neighbor.build(p, *self.boundary.grid_box(sub_lower - halo, sub_upper + halo),
                            self.r_max, positions)
        wp.copy(p.position_ref, p.position, count=p.owned_count)
        self.needs_rebuild = False
        if not self._reduction.pending:
            # what each build makes anew, made here so that it counts as the rebuild's cost
            # (bench --profile): the ghost refresh's plan and the step's recorded launches
            if self.domain.send_lists:
                self.domain.plan_refresh(p)
            self._record()
        self.timers["neighbor"] += time.perf_counter() - tick

    def scale_radii(self, factor: float) -> None:
        """Multiply every radius by ``factor`` (radius expansion), mass and inertia with it."""
        p = self.particles
        wp.launch(scale_radii, dim=p.total_count, inputs=[Real(factor)],
                  outputs=[p.radius, p.mass, p.inertia], device=self.device)
        self.radius_growth += (self.r_max + self.radius_growth) * (factor - 1.0)

    def step(self, count: int = 1) -> None:
        """Advance ``count`` steps (collective).

        The collective that ends a step (wall sums, largest displacement) is started after the
        integration and completed after the next step's ghost refresh, so on several ranks a
        step waits for its neighbours once instead of twice; the operations and their order
        are unchanged. The last step of the call is completed before returning.
        """
        for _ in range(count):
            self._step()
        self._finish_step()

    def _record(self) -> dict:
        """The step's launches, recorded (argument conversion done once, docs/design.md) and
        replayed as sequences (warpdem/replay.py); made again when an array, a row count or a
        constant changed."""
        p = self.particles
        # the leapfrog reads the owned rows only, so a build that keeps them keeps its Replay
        own_key = (p.version, p.owned_count, self._constants_version,
                   self.boundary.stress_resolution, self.boundary.cell_stiffness_resolution)
        key = own_key + (p.total_count, self.neighbor.version)
        return self._force_launches.get(key, lambda: self._record_step(own_key))

    def _record_step(self, own_key: tuple) -> dict:
        """Record the force launches of each kernel set, the leapfrog (kept while ``own_key``
        stays) and the boundary's own launches."""
        p = self.particles
        b = self.boundary
        walls = b.wall_arguments()
        # the sums the launches add to, zeroed first: the boundary's, and the scatter's force
        # and torque
        zeroed = b.zeroed() + ([] if self.pair_gather else [p.force, p.torque])

        def forces(kernels):
            return Replay(self.device, zeroed + record_force_launches(
                kernels, self.pair_gather, p, self.neighbor, self.params, b.kernel_constants(),
                walls, b.wall_sum, b.cell_sum))

        launches = {name: forces(kernels) for name, kernels in self._kernel_sets.items()}
        launches["integrate"] = self._integrate_launch.get(own_key, lambda: Replay(
            self.device, [self.status, record_integrate(
                p, self.damping, self._dt, self.status, b.kernel_constants(), b.cell_sum,
                self.native)]))
        launches.update(b.record(p))
        return launches

    def _launch_forces(self, every_sum: bool = False) -> None:
        """The step's contact and wall forces and the boundary's sums (all of them with
        ``every_sum``; which ones a step takes is the boundary's, ``select_forces``)."""
        launches = self._record()
        self.boundary.select_forces(launches, self.step_count, every_sum).launch()

    def compute_forces(self) -> None:
        """Contact and wall forces of the current positions; every exact boundary sum
        (collective)."""
        self._launch_forces(every_sum=True)
        self.boundary.take_all_sums(self.comm, self.particles, exact_sum)

    def integrate(self) -> float:
        """Leapfrog over owned rows; returns this rank's largest displacement since the build."""
        self._record()["integrate"].launch()
        status = self._status_host()
        return math.sqrt(status[0]) if status[1] == 0.0 else math.inf

    def _start_reduce(self, moved: float) -> None:
        """Start the step's collective from this rank's largest displacement ``moved`` [m]:
        the boundary's exact sums and what the rebuild decision needs
        (``Boundary.reduction_payload``)."""
        values, maxed = self.boundary.reduction_payload(self._reduction.buffer, moved,
                                                        self._exceeds_skin)
        self._reduction.start(values, maxed)

    def _exceeds_skin(self, moved: float) -> bool:
        """The rebuild test: a displacement bound ``moved`` [m] plus the radius growth since
        the build beyond skin / 2."""
        return moved + self.radius_growth > 0.5 * self.skin

    def _finish_step(self) -> None:
        """Complete the pending step: boundary sums and motion, clock, rebuild decision."""
        if not self._reduction.pending:
            return
        tick = time.perf_counter()
        reduced, waited = self._reduction.finish()
        # a listed pair spans at most half of (halo + skin)
        unstable, rebuild = self.boundary.take_reduced(reduced, self.dt, self._exceeds_skin,
                                                       0.5 * (self.halo + self.skin))
        self.step_count += 1
        self.time += self.dt
        if unstable:
            raise UnstableError(f"non-finite position or velocity at step {self.step_count}")
        if rebuild:
            self.needs_rebuild = True
        self.timers["wait"] += waited
        self.timers["walls"] += time.perf_counter() - tick - waited

    def _step(self) -> None:
        timers = self.timers
        if self.needs_rebuild and not self._reduction.pending:
            # flagged before this call (a new particle set, a phase change): the ghost send
            # lists may be stale, so rebuild before refreshing
            self.rebuild()
        tick = time.perf_counter()
        ghost_wait_before = self.domain.ghost_wait
        if self.domain.send_lists:
            # ghosts of the rows integrated last step; overlaps the pending collective
            self.domain.refresh_ghosts(self.particles)
        t1 = time.perf_counter()
        waited = self.domain.ghost_wait - ghost_wait_before
        timers["halo"] += t1 - tick - waited
        timers["wait"] += waited
        self._finish_step()
        if self.needs_rebuild:
            # flagged by the step just completed; the refresh above was then redundant
            self.rebuild()
        t1 = time.perf_counter()
        self._launch_forces()
        t2 = time.perf_counter()
        local = self.integrate()
        t3 = time.perf_counter()
        self._start_reduce(local)
        timers["forces"] += t2 - t1
        timers["integrate"] += t3 - t2
        timers["walls"] += time.perf_counter() - t3

    # ---- state access (collective where said) --------------------------------------------

    def owned(self, name: str) -> np.ndarray:
        """Host view of the owned rows of a particle field."""
        return self.particles.host(name, slice(0, self.particles.owned_count))

    def gather(self, names: list[str]) -> dict[str, np.ndarray]:
        """Owned fields of all ranks sorted by pid, on every rank."""
        pid = self.owned("pid")
        out = {"pid": np.sort(np.concatenate(self.comm.allgather(pid)))} if self.comm.size > 1 \
            else {"pid": np.sort(pid)}
        for name in names:
            values = self.owned(name)
            columns = values.reshape(len(values), int(np.prod(values.shape[1:])))
            rows = gather_by_pid(self.comm, pid, columns)
            out[name] = rows.reshape((-1,) + values.shape[1:])
        return out
