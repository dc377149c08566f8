"""The DEM step of one rank: neighbour list, contact and wall forces, integration, walls.

One step (every rank, in lock-step):
1. rebuild if flagged: migrate, rebuild ghosts, rebuild the Verlet list (history by pid),
   then make the ghost refresh's plan and record the step's launches for the new rows;
2. refresh ghosts (FORWARD fields);
3. contact + wall kernel over the rows -> force, torque, int64 wall sums (one scatter kernel,
   or a pair kernel and a per-particle gather, see warpdem.contact.kernels);
4. leapfrog kernel over owned rows, then the 18 wall integers summed over ranks (exact);
5. walls move (servo / strain rate) from this step's exact wall forces;
6. the largest displacement since the build plus the radius growth decides a rebuild at the
   next step when it exceeds skin / 2.
In a periodic cell (``boundary = "periodic"``, warpdem/cell.py) there are no walls: step 3 adds
the cell's contact stress sums, step 4 its kinetic sums, and in step 5 the cell's servo (the
same WallServo, reading the cell as six walls) changes the lengths and every row that is read is
remapped affinely.
Steps 4 and 6 share one collective (with walls one non-blocking Allreduce, O(log P): a SUM of
the 18 wall integers and two rank counts that decide a rebuild; in a cell a SUM of its 10
integers and a MAX of the displacement's bit pattern, ``_start_reduce``), started after the
integration and
completed after the next step's ghost refresh (one wait per step for the other ranks; through
the node's shared window when the refresh goes that way). A step replays two fixed sequences
of recorded launches (warpdem/replay.py: the forces with their sums' zeroing, the leapfrog) and
reads two small status arrays; it allocates nothing.
"""

import dataclasses
import logging
import math
import time

import numpy as np
import warp as wp
from mpi4py import MPI

from warpdem import cell as periodic_cell
from warpdem.config import PAIR_SUM_MODES, MaterialConfig
from warpdem.contact.kernels import kernels_for, record_force_launches
from warpdem.device import use_native
from warpdem.contact.registry import LAWS
from warpdem.integrate.kernels import record_integrate, scale_radii
from warpdem.neighbor.pairs import NeighborList, host_reader, write_back
from warpdem.parallel.domain import Domain
from warpdem.parallel.reduce import exact_sum, gather_by_pid, max_all, rounded_sum
from warpdem.replay import Replay
from warpdem.state import Particles
from warpdem.types import Real, Vec3
from warpdem.walls.layout import CONTACT_SUMS, FORCE_SUMS, STIFFNESS_SUMS, WALL_SUM_SIZE
from warpdem.walls.servo import WallServo

log = logging.getLogger(__name__)

OFF_DIAGONAL = ~np.eye(3, dtype=bool)
FIXED_POINT_BITS = 40
"""Wall sums are int64 multiples of scale * 2^-40 (scale: a typical wall force or stiffness)."""


class UnstableError(RuntimeError):
    """The run produced non-finite values or particles escaped the walls."""


@dataclasses.dataclass(frozen=True)
class StepState:
    """Where a run stands between steps, beyond the particles: step count, time [s], the last
    step's exact wall sums (18 int64: forces, stiffnesses, contact counts) and their
    fixed-point resolutions [N], [N/m]; in a periodic cell ``cell`` (the last step's 10 cell
    sums, the volume they were taken in [m^3], the deformation rate [1/s] and the sums'
    resolutions [N m]; empty with walls). A checkpoint's contents (warpdem/io/checkpoint.py)."""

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
        boundary: 'walls', or 'periodic' (the servo's box is then a periodic cell,
            warpdem/cell.py).
    """

    def __init__(self, comm: MPI.Comm, material: MaterialConfig, lower, upper, skin: float,
                 damping: float = 0.2, force_scale: float = 1.0, device: str = "cpu",
                 slots: int = 8, servo: WallServo | None = None, pair_sum: str = "auto",
                 resume: StepState | None = None, boundary: str = "walls", native: str = "auto"):
        if boundary not in periodic_cell.BOUNDARIES:
            raise ValueError(f"boundary must be one of {periodic_cell.BOUNDARIES}")
        self.comm = comm
        self.periodic = boundary == "periodic"
        self.device = device
        if pair_sum not in PAIR_SUM_MODES:
            raise ValueError(f"pair_sum must be one of {PAIR_SUM_MODES}, not {pair_sum!r}")
        self.pair_gather = pair_sum == "gather" or (pair_sum == "auto" and
                                               not wp.get_device(device).is_cpu)
        self.native = use_native(device, native)
        """Whether the native CPU code runs (run.native)."""
        self.law = LAWS[material.contact_law]
        self.kernels = kernels_for(self.law, self.periodic, native=self.native)
        self._stiffness_kernels = (kernels_for(self.law, True, cell_stiffness=True,
                                               native=self.native)
                                   if self.periodic else None)
        """A cell's contact kernels for the steps that take the stiffness sums."""
        self.material = material
        self.skin = float(skin)
        self.damping = float(damping)
        self.domain = Domain(comm, self.periodic, native=self.native)
        self.walls = servo or WallServo(lower, upper)
        self.walls.lower[:] = lower
        self.walls.upper[:] = upper
        self.particles = Particles(16, device)
        self.neighbor = NeighborList(comm, 16, slots, skin, device, self.law, native=self.native)
        self.neighbor.gather = self.pair_gather
        self._dt = 1.0
        self.params = self.law.build_params(material, self._dt)
        self._constants_version = 0
        self.wall_sum = wp.zeros(WALL_SUM_SIZE, dtype=wp.int64, device=device)
        self.wall_planes = wp.zeros(2, dtype=Vec3, device=device)
        """The wall planes the force kernels read: lower corner, upper corner [m]."""
        self._wall_planes_host = self.wall_planes.numpy()
        self.cell_sum = wp.zeros(periodic_cell.CELL_SUM_SIZE, dtype=wp.int64, device=device)
        self.status = wp.zeros(2, dtype=Real, device=device)
        self._wall_sum_host = host_reader(self.wall_sum)
        self._status_host = host_reader(self.status)
        self._cell_sum_host = host_reader(self.cell_sum)
        self._sums = WALL_SUM_SIZE + periodic_cell.CELL_SUM_SIZE
        # the sums, then (walls) two rank counts or (a cell) the displacement's bit pattern
        self._step_buffer = np.zeros(self._sums + 2, dtype=np.int64)
        self._step_reduced = np.zeros(self._sums + 2, dtype=np.int64)
        self._pending = False
        self._requests: list = []
        self._sums_in_window = False
        """Whether the pending step's sums went through the shared window (Domain.post_sums)."""
        self.force_resolution = float(force_scale) * 2.0**-FIXED_POINT_BITS
        self.stiffness_resolution = 0.0
        """Set from the law's typical wall stiffness at the first ``load`` (or ``resume``)."""
        self.cell_stress_resolution = 0.0
        self.cell_stiffness_resolution = 0.0
        """Fixed-point units of the cell sums [N m] (set with the stiffness resolution)."""
        self.cell_rate = np.zeros(3)
        """Deformation rate D of the cell in the last step [1/s] (periodic)."""
        self._cell_motion = wp.zeros(3, dtype=Vec3, device=device)
        self._cell_motion_host = self._cell_motion.numpy()
        """The Cell's lengths, rate and lower corner (warpdem/cell.py), written before each
        force launch."""
        self._cell_shear_wanted = wp.zeros(1, dtype=wp.int32, device=device)
        self._cell_shear_wanted_host = self._cell_shear_wanted.numpy()
        """The Cell's off-diagonal flag of the step being taken."""
        self._cell_takes_stiffness = False
        """Whether the step being taken (or the last one) takes the cell's stiffness sums."""
        self.cell_stiffness_interval = periodic_cell.CELL_STIFFNESS_INTERVAL
        """Steps between the cell's stiffness sums (periodic; 1: every step, for a phase that
        reads the stiffness beyond the servo's gain, warpdem/apps/triax.py ``expand``)."""
        self.cell_shear_stress = False
        """Sum the cell's off-diagonal stress at every step (periodic; otherwise
        ``cell_stress`` has NaN there after a step: nothing reads them today)."""
        self._remap = wp.zeros(3, dtype=Vec3, device=device)
        self._remap_host = self._remap.numpy()
        """The affine remap's old lower corner, new lower corner and scale (periodic)."""
        self._cell = None
        self._cell_scale = [1.0, 1.0, 1.0]
        """Product of the cell's length ratios per axis since the last build (periodic)."""
        self.step_count = 0
        self.time = 0.0
        self._set_wall_sums(np.zeros(WALL_SUM_SIZE, dtype=np.int64))
        self._cell_sums = np.zeros(periodic_cell.CELL_SUM_SIZE, dtype=np.int64)
        """The reduced cell sums of the last step (periodic; the stiffness and touching pairs
        6-9 held between the steps that take them)."""
        self._cell_volume = 0.0
        """The cell volume those sums were taken in [m^3]."""
        self._cell_shear_summed = False
        """Whether they hold the off-diagonal stress."""
        if resume is not None:
            self.step_count, self.time = int(resume.step), float(resume.time)
            self.force_resolution = resume.force_resolution
            self.stiffness_resolution = resume.stiffness_resolution
            self._set_wall_sums(np.asarray(resume.wall_sums, dtype=np.int64))
            if self.periodic:
                c = resume.cell
                self.cell_stress_resolution = c["stress_resolution"]
                self.cell_stiffness_resolution = c["stiffness_resolution"]
                self.cell_rate = np.asarray(c["rate"], dtype=np.float64)
                self._set_cell_sums(periodic_cell.restored_sums(c["sums"]), c["volume"])
        self.radius_growth = 0.0
        self.r_max = 0.0
        self.needs_rebuild = True
        self._launches: tuple | None = None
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
                   boundary=config.sample.boundary, native=run.native)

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
        cell = {}
        if self.periodic:
            cell = {"sums": [int(v) for v in self._cell_sums], "volume": self._cell_volume,
                    "rate": [float(v) for v in self.cell_rate],
                    "stress_resolution": self.cell_stress_resolution,
                    "stiffness_resolution": self.cell_stiffness_resolution}
        return StepState(self.step_count, self.time, tuple(int(v) for v in self.wall_sums),
                         self.force_resolution, self.stiffness_resolution, cell)

    def load(self, pid: np.ndarray, position: np.ndarray, radius: np.ndarray,
             velocity: np.ndarray | None = None, angular_velocity: np.ndarray | None = None,
             fields: dict | None = None, history: dict | None = None):
        """Take the global particle set (identical on every rank, pid-sorted); keep the owned
        ones. ``fields``: further per-particle fields of all particles (a restart's mass,
        inertia, ...; default from the radius and density); ``history``: the padded contact
        history of all particles (as ``NeighborList.host_rows`` gives it)."""
        mine = self.domain.owns(position, self.walls.lower, self.walls.upper)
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
        if self.periodic:
            values["image"] = periodic_cell.wrap_images(position[rows], self.walls.lower,
                                                        self.walls.upper,
                                                        self.domain.periodic_axes)
        for name, array in values.items():
            p.set_rows(name, array)
        self.neighbor.clear()
        if history is not None:
            self.neighbor.reserve(p.capacity, history["partner_pid"].shape[1])
            self.neighbor.set_host_rows({k: v[rows] for k, v in history.items()}, 0)
        self.r_max = max_all(self.comm, float(r.max()) if count else 0.0)
        if self.stiffness_resolution == 0.0:
            r_mean = rounded_sum(self.comm, r)[0] / max(1, self.global_count())
            self.stiffness_resolution = self.law.stiffness_scale(
                self.material, max(r_mean, 1e-300)) * 2.0**-FIXED_POINT_BITS
            self.cell_stress_resolution = self.force_resolution * r_mean
            self.cell_stiffness_resolution = self.stiffness_resolution * r_mean**2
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
        lower, upper = self.walls.lower, self.walls.upper
        r_owned = p.host("radius", slice(0, p.owned_count))
        self.r_max = max_all(self.comm, float(r_owned.max()) if len(r_owned) else 0.0)
        self.radius_growth = 0.0
        halo = self.halo
        self.domain.check_width(lower, upper, halo)
        self.domain.migrate(p, self.neighbor, lower, upper)
        self.domain.build_ghosts(p, self.neighbor, lower, upper, halo)
        self.neighbor.reserve(p.capacity, self.neighbor.slots)
        sub_lower, sub_upper = self.domain.bounds(lower, upper)
        positions = None
        if self.periodic:
            positions = wp.empty(p.total_count, dtype=Vec3, device=self.device)
            wp.launch(periodic_cell.image_positions, dim=p.total_count,
                      inputs=[p.position, p.image, Vec3(*self.walls.lengths)],
                      outputs=[positions], device=self.device)
            self._cell_scale = [1.0, 1.0, 1.0]
        self.neighbor.build(p, sub_lower - halo, sub_upper + halo, self.r_max, positions)
        wp.copy(p.position_ref, p.position, count=p.owned_count)
        self.needs_rebuild = False
        if not self._pending:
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
        nl = self.neighbor
        # the leapfrog reads the owned rows only, so a build that keeps them keeps its Replay
        own_key = (p.version, p.owned_count, self._constants_version,
                   self.cell_stress_resolution, self.cell_stiffness_resolution)
        key = own_key + (p.total_count, nl.version)
        if self._launches is not None and self._launches[0] == key:
            return self._launches[1]
        self._set_wall_planes()
        walls = [self.wall_planes, Real(self.force_resolution), Real(self.stiffness_resolution)]
        def forces(kernels):
            # the sums the launches add to, zeroed first: the cell's or the walls', and the
            # scatter's force and torque
            zeroed = [self.cell_sum if self.periodic else self.wall_sum]
            if not self.pair_gather:
                zeroed += [p.force, p.torque]
            return Replay(self.device, zeroed + record_force_launches(
                kernels, self.pair_gather, p, nl, self.params, self.cell_constants(), walls,
                self.wall_sum, self.cell_sum))

        if self._launches is not None and self._launches[0][:len(own_key)] == own_key:
            integrate = self._launches[1]["integrate"]
        else:
            integrate = Replay(self.device, [self.status, record_integrate(
                p, self.damping, self._dt, self.status, self.cell_constants(), self.cell_sum,
                self.native)])
        launches = {"forces": forces(self.kernels), "integrate": integrate}
        if self.periodic:
            launches["forces_stiffness"] = forces(self._stiffness_kernels)
            ghosts = p.host("self_row", slice(p.owned_count, p.total_count))
            read = wp.array(np.nonzero(ghosts < 0)[0].astype(np.int32) + p.owned_count,
                            dtype=wp.int32, device=self.device)
            launches["remap"] = wp.launch(
                periodic_cell.remap_affine, dim=p.owned_count + read.shape[0],
                inputs=[self._remap, p.owned_count, read, p.position, p.position_ref],
                device=self.device, record_cmd=True)
            launches["remap_rows"] = read
        self._launches = (key, launches)
        return launches

    def _set_wall_planes(self) -> None:
        """The wall planes the force kernels read (``wall_planes``: lower, upper corner): the
        servo's walls, or none in a cell."""
        host = self._wall_planes_host
        if self.periodic:
            host[0], host[1] = -periodic_cell.FAR_WALL, periodic_cell.FAR_WALL
        else:
            host[0], host[1] = self.walls.lower, self.walls.upper
        write_back(self.wall_planes, host)

    def cell_constants(self) -> periodic_cell.Cell:
        """The Cell struct (one per pair of resolutions), its motion array set to the servo's
        current lengths, the last deformation rate and the current lower corner."""
        host = self._cell_motion_host
        host[0] = self.walls.lengths
        host[1] = self.cell_rate
        host[2] = self.walls.lower
        write_back(self._cell_motion, host)
        units = (self.cell_stress_resolution, self.cell_stiffness_resolution)
        if self._cell is None or self._cell[0] != units:
            self._cell = (units, periodic_cell.cell_struct(self.periodic, self._cell_motion,
                                                           self._cell_shear_wanted, *units))
        return self._cell[1]

    def _launch_forces(self, every_sum: bool = False) -> None:
        """The step's contact and wall forces; in a cell its sums, all of them with
        ``every_sum``, else the stiffness and touching pairs every ``cell_stiffness_interval``
        steps (or while the held stiffness is zero: those steps launch the kernels that take
        them) and the off-diagonal stress if ``cell_shear_stress``."""
        launches = self._record()
        forces = launches["forces"]
        if self.periodic:
            self.cell_constants()
            self._cell_takes_stiffness = (every_sum
                                          or self.step_count % self.cell_stiffness_interval == 0
                                          or not self._cell_sums[6:9].any())
            if self._cell_takes_stiffness:
                forces = launches["forces_stiffness"]
            shear = self._cell_shear_wanted_host
            shear[0] = every_sum or self.cell_shear_stress
            write_back(self._cell_shear_wanted, shear)
        else:
            self._set_wall_planes()
        forces.launch()

    def _set_wall_sums(self, sums: np.ndarray) -> None:
        self.wall_sums = sums.copy()
        self.wall_force = sums[FORCE_SUMS] * self.force_resolution
        self.wall_stiffness = sums[STIFFNESS_SUMS] * self.stiffness_resolution
        self.wall_contacts = sums[CONTACT_SUMS]

    def _set_cell_sums(self, sums: np.ndarray, volume: float) -> None:
        """Take the reduced cell sums ``sums`` (kept, not copied) of a cell of ``volume``
        [m^3] and the six-wall view of them for the servo (``_cell_as_walls``)."""
        self._cell_sums = sums
        self._cell_volume = float(volume)
        self._cell_shear_summed = bool(self._cell_shear_wanted_host[0])
        self._cell_as_walls()

    @property
    def cell_stress(self) -> np.ndarray:
        """Cell stress tensor of the last step [Pa], 3 x 3, compression positive (periodic;
        the off-diagonal components NaN unless that step summed them, ``cell_shear_stress``;
        zero before any sums)."""
        if self._cell_volume == 0.0:
            return np.zeros((3, 3))
        stress = periodic_cell.cell_stress(self._cell_sums, self.cell_stress_resolution,
                                           self._cell_volume)
        if not self._cell_shear_summed:
            stress[OFF_DIAGONAL] = np.nan
        return stress

    @property
    def cell_stiffness(self) -> np.ndarray:
        """dsigma_ii / deps_ii per axis [Pa] of the last step that took it (periodic; every
        ``cell_stiffness_interval`` steps, warpdem/cell.py; zero before any sums)."""
        if self._cell_volume == 0.0:
            return np.zeros(3)
        return periodic_cell.cell_stiffness(self._cell_sums, self.cell_stiffness_resolution,
                                            self._cell_volume)

    def _cell_as_walls(self) -> None:
        """wall_force, wall_stiffness, wall_contacts: the cell's stress and stiffness seen as
        six walls of the current cell (so ``walls.stresses`` gives the cell stress)."""
        self.wall_force, self.wall_stiffness, self.wall_contacts = periodic_cell.servo_inputs(
            self._cell_sums, self.cell_stress_resolution, self.cell_stiffness_resolution,
            self._cell_volume, self.walls.lengths)

    def compute_forces(self) -> None:
        """Contact and wall forces of the current positions; exact wall sums (collective)."""
        self._launch_forces(every_sum=True)
        self._set_wall_sums(exact_sum(self.comm, self.wall_sum.numpy()))
        if self.periodic:
            p = self.particles
            wp.launch(periodic_cell.sphere_moments, dim=p.owned_count,
                      inputs=[p.force, p.position, self.cell_constants()],
                      outputs=[self.cell_sum], device=self.device)
            self._set_cell_sums(exact_sum(self.comm, self.cell_sum.numpy()),
                                self.walls.box_volume())

    def integrate(self) -> float:
        """Leapfrog over owned rows; returns this rank's largest displacement since the build."""
        self._record()["integrate"].launch()
        status = self._status_host()
        return math.sqrt(status[0]) if status[1] == 0.0 else math.inf

    def _start_reduce(self, moved: float) -> None:
        """Start the step's collective from this rank's largest displacement ``moved`` [m]:
        the exact wall and cell sums (int64 SUM) and what the rebuild decision needs.

        With walls, two counts summed with the rest: the ranks whose displacement is not
        finite, and those whose displacement plus the radius growth exceeds skin / 2. The
        decision "largest displacement + growth > skin / 2" holds exactly when some rank's
        own does (rounding is monotonic), so one SUM stands for the MAX. In a cell the
        decision adds the cell's deformation, known only after the sums, so the largest
        displacement itself is reduced (MAX of the int64 bit patterns, which order like
        non-negative doubles): two reductions. Each is O(log P). When the ghost refresh goes
        through the node's shared window, so do the sums (Domain.post_sums, collect_sums):
        the same integers, no MPI call."""
        local = self._step_buffer
        n = self._sums
        local[:WALL_SUM_SIZE] = self._wall_sum_host()
        local[WALL_SUM_SIZE:n] = self._cell_sum_host()
        if self.periodic:
            local[n] = np.float64(moved).view(np.int64)
        else:
            finite = math.isfinite(moved)
            local[n] = not finite
            local[n + 1] = finite and self._exceeds_skin(moved)
        self._sums_in_window = self.comm.size > 1 and self.domain.sums_shared
        if self._sums_in_window:
            # one post for both reductions; in a cell its last value is the MAX's
            self.domain.post_sums(local[:n + 1] if self.periodic else local)
        elif self.comm.size > 1:
            reduced = self._step_reduced
            if self.periodic:
                self._requests = [
                    self.comm.Iallreduce(local[:n], reduced[:n], op=MPI.SUM),
                    self.comm.Iallreduce(local[n:n + 1], reduced[n:n + 1], op=MPI.MAX)]
            else:
                self._requests = [self.comm.Iallreduce(local, reduced, op=MPI.SUM)]
        self._pending = True

    def _exceeds_skin(self, moved: float) -> bool:
        """The rebuild test: a displacement bound ``moved`` [m] plus the radius growth since
        the build beyond skin / 2."""
        return moved + self.radius_growth > 0.5 * self.skin

    def _finish_step(self) -> None:
        """Complete the pending step: wall sums, wall motion, clock, rebuild decision."""
        if not self._pending:
            return
        tick = time.perf_counter()
        waited = 0.0
        if self._sums_in_window:
            reduced = self._step_reduced
            if self.periodic:
                self.domain.collect_sums(reduced[:self._sums + 1], maxed=1)
            else:
                self.domain.collect_sums(reduced)
            waited = time.perf_counter() - tick
        elif self._requests:
            MPI.Request.Waitall(self._requests)
            waited = time.perf_counter() - tick
            self._requests = []
            reduced = self._step_reduced
        else:
            reduced = self._step_buffer
        self._pending = False
        n = self._sums
        if self.periodic:
            moved = float(reduced[n:n + 1].view(np.float64)[0])
            # zero (no walls); the cell's view follows
            self.wall_sums = reduced[:WALL_SUM_SIZE].copy()
            lower, lengths = self.walls.lower.copy(), self.walls.lengths
            sums = reduced[WALL_SUM_SIZE:n].copy()
            if not self._cell_takes_stiffness:
                sums[6:10] = self._cell_sums[6:10]  # the held stiffness and touching pairs
            self._set_cell_sums(sums, self.walls.box_volume())
            self.walls.advance(self.wall_force, self.wall_stiffness, self.dt)
            self._cell_as_walls()
            moved += self._deform_cell(lower, lengths)
            unstable = not math.isfinite(moved)
            rebuild = self._exceeds_skin(moved)
        else:
            self._set_wall_sums(reduced[:WALL_SUM_SIZE])
            self.walls.advance(self.wall_force, self.wall_stiffness, self.dt)
            unstable, rebuild = reduced[n] > 0, reduced[n + 1] > 0
        self.step_count += 1
        self.time += self.dt
        if unstable:
            raise UnstableError(f"non-finite position or velocity at step {self.step_count}")
        if rebuild:
            self.needs_rebuild = True
        self.timers["wait"] += waited
        self.timers["walls"] += time.perf_counter() - tick - waited

    def _deform_cell(self, old_lower: np.ndarray, old_lengths: np.ndarray) -> float:
        """Remap the rows that are read (``remap_affine``) affinely from the cell [old_lower,
        old_lower + old_lengths] to the servo's new one; set the deformation rate; return the
        bound on a listed pair's distance change from the cell's deformation since the build
        [m], which counts like a displacement in the rebuild decision (warpdem/cell.py)."""
        # (Python floats: numpy's per-call cost on three numbers is most of this host work)
        scale = [new / old for new, old in zip(self.walls.lengths.tolist(), old_lengths.tolist())]
        host = self._remap_host
        host[0] = old_lower
        host[1] = self.walls.lower
        host[2] = scale
        write_back(self._remap, host)
        self._record()["remap"].launch()
        self.cell_rate = np.array([(s - 1.0) / self.dt for s in scale])
        self._cell_scale = [total * s for total, s in zip(self._cell_scale, scale)]
        reach = 2.0 * (self.r_max + self.radius_growth) + self.skin
        return 0.5 * (reach + self.skin) * max(abs(s - 1.0) for s in self._cell_scale)

    def _step(self) -> None:
        timers = self.timers
        if self.needs_rebuild and not self._pending:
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

    def cell_positions(self, position: np.ndarray) -> np.ndarray:
        """``position`` brought into the periodic cell (unchanged with walls) [m]."""
        if not self.periodic:
            return position
        return periodic_cell.wrapped(position, self.walls.lower, self.walls.upper,
                                     self.domain.periodic_axes)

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
