"""The DEM step of one rank: neighbour list, contact and wall forces, integration, walls.

One step (every rank, in lock-step):
1. rebuild if flagged: migrate, rebuild ghosts, rebuild the Verlet list (history by pid);
2. refresh ghosts (FORWARD fields);
3. contact + wall kernel over the rows -> force, torque, int64 wall sums (one scatter kernel,
   or a pair kernel and a per-particle gather, see warpdem.contact.kernels);
4. leapfrog kernel over owned rows, then the 18 wall integers summed over ranks (exact);
5. walls move (servo / strain rate) from this step's exact wall forces;
6. the largest displacement since the build plus the radius growth decides a rebuild at the
   next step when it exceeds skin / 2.
Steps 4 and 6 share one collective (an Allgather of 19 integers), started after the integration
and completed after the next step's ghost refresh (one wait per step for the other ranks). A
step launches two (gather: three) recorded kernels and reads two small status arrays; it
allocates nothing.
"""

import logging
import math
import time

import numpy as np
import warp as wp
from mpi4py import MPI

from warpdem.config import PAIR_SUM_MODES
from warpdem.contact.kernels import (
    ContactParams,
    compute_contact_forces,
    compute_pair_forces,
    gather_contacts,
    gather_forces,
    measure_contacts,
    measure_pairs,
)
from warpdem.integrate.kernels import integrate_leapfrog, scale_radii
from warpdem.neighbor.pairs import NeighborList
from warpdem.parallel.domain import Domain
from warpdem.parallel.reduce import exact_sum, gather_by_pid, max_all, ordered_sum
from warpdem.state import Particles
from warpdem.types import Real, Vec3
from warpdem.walls.servo import WallServo

log = logging.getLogger(__name__)

FIXED_POINT_BITS = 40
"""Wall sums are int64 multiples of scale * 2^-40 (scale: a typical wall force or stiffness)."""


class UnstableError(RuntimeError):
    """The run produced non-finite values or particles escaped the walls."""


class Simulation:
    """DEM state and step of one rank.

    Args:
        comm: communicator of the ranks sharing this sample.
        young: contact Young's modulus [Pa].
        density: grain density [kg/m^3].
        lower, upper: initial wall positions [m], shape (3,).
        skin: Verlet skin [m].
        damping: global damping lambda [-].
        force_scale: typical wall force [N] setting the fixed-point resolution.
        device: Warp device.
        slots: initial contact slots per particle.
        pair_sum: 'scatter', 'gather' or 'auto' (scatter on the CPU, gather elsewhere): how
            pair forces are summed per particle (warpdem.contact.kernels; same bits on the CPU).
    """

    def __init__(self, comm: MPI.Comm, young: float, density: float, lower, upper, skin: float,
                 damping: float = 0.2, force_scale: float = 1.0, device: str = "cpu",
                 slots: int = 8, servo: WallServo | None = None, pair_sum: str = "auto"):
        self.comm = comm
        self.device = device
        if pair_sum not in PAIR_SUM_MODES:
            raise ValueError(f"pair_sum must be one of {PAIR_SUM_MODES}, not {pair_sum!r}")
        self.pair_gather = pair_sum == "gather" or (pair_sum == "auto" and
                                               not wp.get_device(device).is_cpu)
        self.density = float(density)
        self.skin = float(skin)
        self.damping = float(damping)
        self.domain = Domain(comm)
        self.walls = servo or WallServo(lower, upper)
        self.walls.lower[:] = lower
        self.walls.upper[:] = upper
        self.particles = Particles(16, device)
        self.neighbor = NeighborList(comm, 16, slots, skin, device)
        self.neighbor.gather = self.pair_gather
        self.params = ContactParams()
        self.params.young = float(young)
        self.params.stiffness_ratio = 0.0
        self.params.tan_friction = 0.0
        self.params.rolling_stiffness = 0.0
        self.params.rolling_plastic = -1.0
        self.params.twisting_stiffness = 0.0
        self.params.dt = 1.0
        self.force_resolution = float(force_scale) * 2.0**-FIXED_POINT_BITS
        self.stiffness_resolution = 1.0
        self.wall_sum = wp.zeros(18, dtype=wp.int64, device=device)
        self.status = wp.zeros(2, dtype=Real, device=device)
        self._step_buffer = np.zeros(19, dtype=np.int64)
        self._step_gather = np.zeros((comm.size, 19), dtype=np.int64)
        self._pending = False
        self._request = None
        self.wall_force = np.zeros(6)
        self.wall_stiffness = np.zeros(6)
        self.wall_contacts = np.zeros(6, dtype=np.int64)
        self.step_count = 0
        self.time = 0.0
        self.radius_growth = 0.0
        self.r_max = 0.0
        self.needs_rebuild = True
        self._launches = None
        self.timers = {"neighbor": 0.0, "halo": 0.0, "forces": 0.0, "integrate": 0.0,
                       "walls": 0.0}

    # ---- set-up ---------------------------------------------------------------------------

    @property
    def dt(self) -> float:
        return float(self.params.dt)

    def set_dt(self, dt: float) -> None:
        self.params.dt = float(dt)
        self._launches = None

    def set_contact(self, stiffness_ratio: float, friction_deg: float, rolling: float = 0.0,
                    rolling_plastic: float = math.inf, twisting: float = 0.0) -> None:
        """Set the contact law constants (paper Table 1 names)."""
        self.params.stiffness_ratio = float(stiffness_ratio)
        self.params.tan_friction = math.tan(math.radians(friction_deg))
        self.params.rolling_stiffness = float(rolling)
        plastic = -1.0 if math.isinf(rolling_plastic) else float(rolling_plastic)
        self.params.rolling_plastic = plastic
        self.params.twisting_stiffness = float(twisting)
        self._launches = None

    def load(self, pid: np.ndarray, position: np.ndarray, radius: np.ndarray,
             velocity: np.ndarray | None = None, angular_velocity: np.ndarray | None = None):
        """Take the global particle set (identical on every rank); keep the owned ones."""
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
        mass = self.density * 4.0 / 3.0 * np.pi * r**3
        zeros = np.zeros((count, 3))
        p.set_rows("pid", pid[rows].astype(np.int64))
        p.set_rows("position", position[rows])
        p.set_rows("position_ref", position[rows])
        p.set_rows("position_start", position[rows])
        p.set_rows("velocity", zeros if velocity is None else velocity[rows])
        p.set_rows("angular_velocity", zeros if angular_velocity is None else
                   angular_velocity[rows])
        p.set_rows("radius", r)
        p.set_rows("mass", mass)
        p.set_rows("inertia", 0.4 * mass * r**2)
        self.neighbor.clear()
        self.r_max = max_all(self.comm, float(r.max()) if count else 0.0)
        r_mean = ordered_sum(self.comm, pid[rows], r)[0] / max(1, self.global_count())
        self.stiffness_resolution = self.params.young * max(r_mean, 1e-300) * 2.0**-FIXED_POINT_BITS
        self.needs_rebuild = True
        self._launches = None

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
        self.neighbor.build(p, sub_lower - halo, sub_upper + halo, self.r_max)
        wp.copy(p.position_ref, p.position, count=p.owned_count)
        self.needs_rebuild = False
        self._launches = None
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
        """Recorded launches of the step kernels (argument packing done once, WARP_CPU_NOTES);
        re-recorded whenever an array or a constant parameter changes."""
        if self._launches is not None:
            return self._launches
        p = self.particles
        nl = self.neighbor
        history = nl.current.entries
        owned = p.owned_count
        walls = [Vec3(*self.walls.lower), Vec3(*self.walls.upper),
                 Real(self.force_resolution), Real(self.stiffness_resolution)]
        history_out = [history["shear"], history["rolling"], history["twisting"],
                       history["contact_normal"]]
        lists = [nl.partner_row, nl.row_start, nl.partner_count]
        if self.pair_gather:
            pairs = [nl.pair_force, nl.pair_torque_a, nl.pair_torque_b]
            forces = [
                wp.launch(compute_pair_forces, dim=p.total_count,
                          inputs=[p.position, p.velocity, p.angular_velocity, p.radius, *lists,
                                  self.params],
                          outputs=history_out + pairs, device=self.device, record_cmd=True),
                wp.launch(gather_forces, dim=owned,
                          inputs=[p.position, p.radius, nl.row_start, nl.partner_count,
                                  nl.incoming_start, nl.incoming_count, nl.incoming_entry,
                                  *pairs, self.params, *walls],
                          outputs=[p.force, p.torque, self.wall_sum], device=self.device,
                          record_cmd=True),
            ]
        else:
            forces = [wp.launch(
                compute_contact_forces, dim=p.total_count,
                inputs=[nl.visit, p.position, p.velocity, p.angular_velocity, p.radius, *lists,
                        owned, self.params, *walls],
                outputs=history_out + [p.force, p.torque, self.wall_sum],
                device=self.device, record_cmd=True)]
        integrate = wp.launch(
            integrate_leapfrog, dim=owned,
            inputs=[p.force, p.torque, p.mass, p.inertia, p.position_ref, Real(self.damping),
                    self.params.dt],
            outputs=[p.position, p.velocity, p.angular_velocity, self.status],
            device=self.device, record_cmd=True)
        self._launches = {"forces": forces, "integrate": integrate}
        return self._launches

    def _launch_forces(self) -> None:
        forces = self._record()["forces"]
        # the last launch takes the walls (the scatter kernel or the gather pass)
        forces[-1].set_param_by_name("wall_lo", Vec3(*self.walls.lower))
        forces[-1].set_param_by_name("wall_hi", Vec3(*self.walls.upper))
        self.wall_sum.zero_()
        if not self.pair_gather:
            self.particles.force.zero_()
            self.particles.torque.zero_()
        for launch in forces:
            launch.launch()

    def _set_wall_sums(self, sums: np.ndarray) -> None:
        self.wall_force = sums[0:6] * self.force_resolution
        self.wall_stiffness = sums[6:12] * self.stiffness_resolution
        self.wall_contacts = sums[12:18]

    def compute_forces(self) -> None:
        """Contact and wall forces of the current positions; exact wall sums (collective)."""
        self._launch_forces()
        self._set_wall_sums(exact_sum(self.comm, self.wall_sum.numpy()))

    def integrate(self) -> float:
        """Leapfrog over owned rows; returns this rank's largest displacement since the build."""
        self.status.zero_()
        self._record()["integrate"].launch()
        status = self.status.numpy()
        return math.sqrt(status[0]) if status[1] == 0.0 else math.inf

    def _start_reduce(self, moved: float) -> None:
        """Start the step's collective: exact wall sums (int64 SUM) and the largest displacement
        (MAX; non-negative doubles order like their int64 bit patterns)."""
        local = self._step_buffer
        local[:18] = self.wall_sum.numpy()
        local[18:] = np.array([moved], dtype=np.float64).view(np.int64)
        if self.comm.size > 1:
            self._request = self.comm.Iallgather(local, self._step_gather)
        self._pending = True

    def _finish_step(self) -> None:
        """Complete the pending step: wall sums, wall motion, clock, rebuild decision."""
        if not self._pending:
            return
        tick = time.perf_counter()
        if self._request is not None:
            self._request.Wait()
            self._request = None
            gathered = self._step_gather
        else:
            gathered = self._step_buffer[None, :]
        self._pending = False
        self._set_wall_sums(gathered[:, :18].sum(axis=0))
        moved = float(gathered[:, 18].max().view(np.float64))
        self.walls.advance(self.wall_force, self.wall_stiffness, self.dt)
        self.step_count += 1
        self.time += self.dt
        if not math.isfinite(moved):
            raise UnstableError(f"non-finite position or velocity at step {self.step_count}")
        if moved + self.radius_growth > 0.5 * self.skin:
            self.needs_rebuild = True
        self.timers["walls"] += time.perf_counter() - tick

    def _step(self) -> None:
        timers = self.timers
        if self.needs_rebuild and not self._pending:
            # flagged before this call (a new particle set, a phase change): the ghost send
            # lists may be stale, so rebuild before refreshing
            self.rebuild()
        tick = time.perf_counter()
        if self.domain.send_lists:
            # ghosts of the rows integrated last step; overlaps the pending collective
            self.domain.refresh_ghosts(self.particles)
        t1 = time.perf_counter()
        timers["halo"] += t1 - tick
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

    # ---- diagnostics (collective) ----------------------------------------------------------

    def owned(self, name: str) -> np.ndarray:
        """Host view of the owned rows of a particle field."""
        return self.particles.host(name, slice(0, self.particles.owned_count))

    def diagnostics(self) -> dict:
        """Global, decomposition-independent diagnostics of the last step.

        unbalanced_force: mean |net force| over particles / mean |contact force| over sphere
        contacts (YADE's unbalancedForce without walls in the denominator);
        coordination_number: 2 contacts / particles; kinetic_energy: translational plus
        rotational [J]; solid_volume [m^3].
        """
        p = self.particles
        nl = self.neighbor
        if self.domain.send_lists:
            # ghosts must be at the owned rows' time level (idempotent: the next step repeats it)
            self.domain.refresh_ghosts(p)
        lists = [nl.partner_row, nl.row_start, nl.partner_count]
        shear = nl.current.entries["shear"]
        outputs = [p.contact_force_sum, p.contact_number]
        if self.pair_gather:
            wp.launch(measure_pairs, dim=p.total_count,
                      inputs=[p.position, p.radius, *lists, shear, self.params.young],
                      outputs=[nl.pair_value], device=self.device)
            wp.launch(gather_contacts, dim=p.owned_count,
                      inputs=[nl.row_start, nl.partner_count, nl.incoming_start,
                              nl.incoming_count, nl.incoming_entry, nl.pair_value],
                      outputs=outputs, device=self.device)
        else:
            p.contact_force_sum.zero_()
            p.contact_number.zero_()
            wp.launch(measure_contacts, dim=p.total_count,
                      inputs=[nl.visit, p.position, p.radius, *lists, shear, self.params.young],
                      outputs=outputs, device=self.device)
        pid = self.owned("pid")
        f = self.owned("force")
        v = self.owned("velocity")
        w = self.owned("angular_velocity")
        m = self.owned("mass")
        inertia = self.owned("inertia")
        r = self.owned("radius")
        columns = np.column_stack([
            np.linalg.norm(f, axis=1),
            self.owned("contact_force_sum"),
            self.owned("contact_number").astype(np.float64),
            0.5 * m * np.einsum("ij,ij->i", v, v) + 0.5 * inertia * np.einsum("ij,ij->i", w, w),
            4.0 / 3.0 * np.pi * r**3,
            r,
        ])
        sums = ordered_sum(self.comm, pid, columns)
        n = self.comm.allreduce(len(pid), op=MPI.SUM)
        contacts2 = sums[2]
        mean_contact = sums[1] / contacts2 if contacts2 > 0 else 0.0
        unbalanced = (sums[0] / n) / mean_contact if mean_contact > 0 else 1.0
        r_min = self.comm.allreduce(float(r.min()) if len(r) else math.inf, op=MPI.MIN)
        r_max = max_all(self.comm, float(r.max()) if len(r) else 0.0)
        return {"unbalanced_force": unbalanced, "coordination_number": contacts2 / n,
                "kinetic_energy": sums[3], "solid_volume": sums[4], "particles": n,
                "radius_mean": sums[5] / n, "radius_min": r_min, "radius_max": r_max}

    def escaped(self, margin: float) -> int:
        """Number of particles whose centre is more than ``margin`` outside the walls."""
        x = self.owned("position")
        out = np.any((x < self.walls.lower - margin) | (x > self.walls.upper + margin), axis=1)
        return int(self.comm.allreduce(int(out.sum()), op=MPI.SUM))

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
