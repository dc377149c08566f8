"""The sample's boundary: what differs between six walls and a periodic cell.

warpdem/simulation.py runs a step the same way for every boundary; a Boundary owns what
differs (docs/design.md "The boundary"):
- its servo (warpdem/walls/servo.py ``WallServo``: the six walls, or the six faces of the
  cell) and the view of the boundary the servo reads, per face ``face_force`` [N],
  ``face_stiffness`` [N/m] and ``face_contacts``;
- its exact int64 sums, their fixed-point resolutions, what the force kernels are generated
  for (``periodic``) and read (``kernel_constants``, ``wall_arguments``), which sums a step
  zeroes, and its part of the step's collective (``reduction_payload``, ``take_reduced``);
- what a particle row carries (``row_fields``: a cell's images), where a row lies for binning
  (``build_positions``), its own motion after each step and the launches of it (``record``);
- what outputs draw (``wrapped``, ``contact_segment``, ``frame_name``) and what a checkpoint
  keeps (``state``, ``restore``).
Three implementations: ``WallBox`` (the paper's six frictionless walls), ``PeriodicCell``
(warpdem/cell.py has its kernels and formulas, docs/periodic.md) and ``ShearedCell`` (a
periodic cell with tilts, for the tests that shear it). Mixed axes (walls on one axis,
periodic on the others) would be one more.
"""

import math

import numpy as np
import warp as wp

from warpdem import cell as periodic_cell
from warpdem.neighbor.pairs import host_reader, write_back
from warpdem.types import Real, Vec3
from warpdem.walls.layout import CONTACT_SUMS, FORCE_SUMS, STIFFNESS_SUMS, WALL_SUM_SIZE, WALLS
from warpdem.walls.servo import WallServo

FIXED_POINT_BITS = 40
"""Boundary sums are int64 multiples of scale * 2^-40 (scale: a typical wall force or
stiffness)."""
OFF_DIAGONAL = ~np.eye(3, dtype=bool)
IDENTITY = (1.0, 0.0, 0.0, 1.0, 0.0, 1.0)
"""The upper-triangular identity (xx, xy, xz, yy, yz, zz)."""


class Boundary:
    """The interface, and the device arrays every boundary hands the kernels.

    The force and leapfrog kernels take the wall sums, the cell sums and the ``Cell`` struct
    whatever the boundary (one signature per kernel); the kernels generated for a boundary
    write only its own sums, the others stay zero.

    Args:
        servo: the walls or faces and their control.
        device: Warp device.
        force_resolution: fixed-point unit of the wall force sums [N] (the stiffness's and
            the cell's follow at the first sample, ``set_resolutions``).
    """

    name = ""
    """The ``sample.boundary`` setting that selects it."""
    frame_name = ""
    """The boundary's name in VTU frames (warpdem/io/vtu.py)."""
    periodic = False
    """What the contact kernels are generated for (warpdem/contact/kernels.py ``kernels_for``)."""
    periodic_axes: tuple = ()
    """The axes across which spheres interact through images (warpdem/parallel/domain.py)."""
    reduction_width = 0
    """int64 values of the boundary's part of a step's collective (``reduction_payload``)."""
    sheared = False
    """A sheared cell: its kernels (warpdem/contact/kernels.py ``kernels_for``), and the
    decomposition in z slabs (warpdem/parallel/domain.py)."""
    motion_rows = periodic_cell.MOTION_ROWS
    """Rows of the Cell's motion array (warpdem/cell.py ``Cell.motion``)."""

    def __init__(self, servo: WallServo, device: str, force_resolution: float):
        self.servo = servo
        self.device = device
        self.wall_sum = wp.zeros(WALL_SUM_SIZE, dtype=wp.int64, device=device)
        self.cell_sum = wp.zeros(periodic_cell.CELL_SUM_SIZE, dtype=wp.int64, device=device)
        self.wall_planes = wp.zeros(2, dtype=Vec3, device=device)
        """The wall planes the force kernels read: lower corner, upper corner [m]."""
        self._wall_planes_host = self.wall_planes.numpy()
        self._motion = wp.zeros(self.motion_rows, dtype=Vec3, device=device)
        self._motion_host = self._motion.numpy()
        """The Cell's lengths, rate and lower corner (warpdem/cell.py)."""
        self._shear_wanted = wp.zeros(1, dtype=wp.int32, device=device)
        self._shear_wanted_host = self._shear_wanted.numpy()
        """The Cell's off-diagonal flag of the step being taken."""
        self._cell = None
        self.rate = np.zeros(3)
        """Deformation rate D per axis in the last step [1/s] (a cell's; zero with walls,
        which move without deforming what lies between them)."""
        self.force_resolution = float(force_resolution)
        self.stiffness_resolution = 0.0
        self.stress_resolution = 0.0
        self.cell_stiffness_resolution = 0.0
        """Fixed-point units of the sums: wall force [N] and stiffness [N/m], cell stress and
        stiffness [N m] (``set_resolutions``; zero before the first sample)."""
        self.wall_sums = np.zeros(WALL_SUM_SIZE, dtype=np.int64)
        """The last step's reduced wall sums (zero in a cell)."""
        self.face_force = np.zeros(WALLS)
        self.face_stiffness = np.zeros(WALLS)
        self.face_contacts = np.zeros(WALLS, dtype=np.int64)
        """The servo's view of the last step: per wall or face its force [N], stiffness [N/m]
        and contacts."""

    # ---- set-up ---------------------------------------------------------------------------

    def set_resolutions(self, stiffness_resolution: float, r_mean: float) -> None:
        """The stiffness's fixed-point unit [N/m], and the cell's from both units and the mean
        radius ``r_mean`` [m] (its sums are moments, force times length)."""
        self.stiffness_resolution = float(stiffness_resolution)
        self.stress_resolution = self.force_resolution * r_mean
        self.cell_stiffness_resolution = self.stiffness_resolution * r_mean**2

    def kernel_sets(self, kernels_for, law, native: bool) -> dict:
        """The contact kernels a step picks from, by name (``select_forces``);
        ``kernels_for`` is warpdem/contact/kernels.py's."""
        return {"forces": kernels_for(law, self.periodic, native=native)}

    def kernel_constants(self) -> periodic_cell.Cell:
        """The Cell struct the kernels read (one per pair of resolutions), its motion array set
        to the servo's current lengths, the last deformation rate and the current lower
        corner."""
        host = self._motion_host
        host[0] = self.servo.lengths
        host[1] = self.rate
        host[2] = self.servo.lower
        write_back(self._motion, host)
        units = (self.stress_resolution, self.cell_stiffness_resolution)
        if self._cell is None or self._cell[0] != units:
            self._cell = (units, periodic_cell.cell_struct(self.periodic, self._motion,
                                                           self._shear_wanted, *units))
        return self._cell[1]

    def wall_arguments(self) -> list:
        """The force kernels' wall arguments: the planes (kept current, ``write_wall_planes``),
        force and stiffness resolution."""
        self.write_wall_planes()
        return [self.wall_planes, Real(self.force_resolution), Real(self.stiffness_resolution)]

    def write_wall_planes(self) -> None:
        """The wall planes the force kernels read (lower, upper corner) as the boundary places
        them."""
        raise NotImplementedError

    def zeroed(self) -> list:
        """The sums a step's force launches add to, zeroed before them."""
        raise NotImplementedError

    def record(self, particles) -> dict:
        """Recorded launches of the boundary's own per-step work over ``particles``, made anew
        with the force launches (warpdem/simulation.py ``_record``)."""
        return {}

    def row_fields(self, position: np.ndarray) -> dict:
        """Per-row fields beyond the particles' own for rows at ``position`` [m]."""
        return {}

    # ---- step -----------------------------------------------------------------------------

    def select_forces(self, launches: dict, step_count: int, every_sum: bool):
        """The step's force Replay among ``launches`` with the constants it reads written;
        ``every_sum``: a step that takes every sum the boundary has."""
        raise NotImplementedError

    def reduction_payload(self, buffer: np.ndarray, moved: float, exceeds) -> tuple:
        """Write this rank's part of the step's collective into ``buffer`` (int64) from its
        largest displacement ``moved`` [m] and the rebuild test ``exceeds(moved)``; return
        the values and how many of the last ones are MAXed rather than summed."""
        raise NotImplementedError

    def take_reduced(self, reduced: np.ndarray, dt: float, exceeds, pair_span: float) -> tuple:
        """Complete the step from the reduced payload: the sums, the servo's motion over ``dt``
        [s] and the boundary's own; ``pair_span`` [m] bounds a listed pair's distance (a
        deformation's effect on it). Return (unstable, rebuild)."""
        raise NotImplementedError

    def take_all_sums(self, comm, particles, exact_sum) -> None:
        """After a force launch with ``every_sum``: reduce the sums (collective)."""
        raise NotImplementedError

    def build_positions(self, particles):
        """Where the rows lie for binning at a rebuild (a Warp array), or None: at their
        positions."""
        return None

    def record_fields(self) -> dict:
        """The boundary's own columns of a recorded row (a sheared cell's shear stresses and
        tilts)."""
        return {}

    def shear_state(self) -> tuple[np.ndarray, np.ndarray]:
        """(gamma_xy, gamma_xz, gamma_yz, tau_xy, tau_xz, tau_yz) of the last step as two
        arrays [-], [Pa]: zero where nothing shears."""
        return np.zeros(3), np.zeros(3)

    def before_build(self) -> None:
        """What the boundary changes at a rebuild, before the migration (a sheared cell's
        flip)."""

    def frame(self):
        """The warpdem/cell.py ``CellFrame`` the decomposition reads positions in (a sheared
        cell), or None: the box itself."""
        return None

    def decomposition_box(self) -> tuple[np.ndarray, np.ndarray]:
        """The box [lower, upper] the ranks split (in the frame's reference coordinates when
        there is one) [m]."""
        return self.servo.lower, self.servo.upper

    def grid_box(self, lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The Cartesian box of the neighbour grid around a subdomain and its halo [lower,
        upper] of the decomposition box."""
        return lower, upper

    # ---- views ----------------------------------------------------------------------------

    def wrapped(self, position: np.ndarray) -> np.ndarray:
        """``position`` [m] brought inside the boundary (unchanged with walls)."""
        return position

    def contact_segment(self, x_a: np.ndarray, x_b: np.ndarray, branch: np.ndarray) -> tuple:
        """The ends of contact lines drawn from spheres at ``x_a`` to partners at ``x_b`` with
        branch vectors ``branch`` [m]."""
        return x_a, x_b

    def corners(self) -> np.ndarray:
        """The 8 corners of the box or cell [m], shape (8, 3), corner i at (i & 1, i & 2,
        i & 4) of the edges (VTU frames)."""
        return periodic_cell.box_corners(self.servo.lower, self.servo.upper)

    def image_vectors(self, offset: np.ndarray) -> np.ndarray:
        """The image differences k_b - k_a [-] (floats of whole numbers, shape (n, 3)) of
        pairs whose branch vectors exceed their stored positions' difference by ``offset``
        [m], in the servo's own cell (the one a shear starts from): zero with walls."""
        return np.rint(offset / self.servo.lengths)

    def outside(self, position: np.ndarray, margin: float) -> np.ndarray:
        """Which centres lie more than ``margin`` [m] outside the boundary (bool)."""
        return np.zeros(len(position), dtype=bool)

    def wall_contact_terms(self, kernels, particles, params):
        """Per owned row the sphere-wall force times branch to the wall plane [N m] (shape
        (n, 3)), or None where there are no walls (warpdem/diagnostics.py
        ``contact_stress``)."""
        return None

    def packing_stiffness(self, radius_mean: float) -> float:
        """K_p = dp / d ln R of the packing [Pa] estimated at the boundary (the expansion's
        growth cap, warpdem/apps/expansion.py)."""
        raise NotImplementedError

    def take_stiffness_every_step(self, every_step: bool) -> None:
        """Take the stiffness sums at every step (a phase that reads the stiffness beyond the
        servo's gain), or at the boundary's own interval."""

    # ---- checkpoint -----------------------------------------------------------------------

    def state(self) -> dict:
        """What a checkpoint keeps of the boundary beyond the servo, the wall sums and the
        resolutions of force and stiffness (the ``cell`` entry of warpdem/simulation.py
        ``StepState``; empty with walls)."""
        return {}

    def restore(self, wall_sums: np.ndarray, stiffness_resolution: float, cell: dict) -> None:
        """Take a checkpoint's ``wall_sums``, stiffness resolution [N/m] and ``state()``."""
        self.stiffness_resolution = float(stiffness_resolution)
        self._set_wall_sums(np.asarray(wall_sums, dtype=np.int64))

    def _set_wall_sums(self, sums: np.ndarray) -> None:
        self.wall_sums = sums.copy()
        self.face_force = sums[FORCE_SUMS] * self.force_resolution
        self.face_stiffness = sums[STIFFNESS_SUMS] * self.stiffness_resolution
        self.face_contacts = sums[CONTACT_SUMS]


class WallBox(Boundary):
    """Six frictionless walls, the box [lower, upper] of the servo (the paper's apparatus).

    A step sums per wall its force, stiffness and contact count (warpdem/walls/layout.py);
    the collective adds two rank counts for the rebuild decision (``reduction_payload``)."""

    name = "walls"
    frame_name = "walls"
    reduction_width = WALL_SUM_SIZE + 2

    def __init__(self, servo: WallServo, device: str, force_resolution: float):
        super().__init__(servo, device, force_resolution)
        self._wall_sum_host = host_reader(self.wall_sum)

    def write_wall_planes(self) -> None:
        host = self._wall_planes_host
        host[0], host[1] = self.servo.lower, self.servo.upper
        write_back(self.wall_planes, host)

    def zeroed(self) -> list:
        return [self.wall_sum]

    def select_forces(self, launches: dict, step_count: int, every_sum: bool):
        self.write_wall_planes()
        return launches["forces"]

    def reduction_payload(self, buffer: np.ndarray, moved: float, exceeds) -> tuple:
        """The 18 wall sums and two rank counts, all summed: the ranks whose displacement is
        not finite, and those whose displacement plus the radius growth exceeds skin / 2. The
        decision "largest displacement + growth > skin / 2" holds exactly when some rank's own
        does (rounding is monotonic), so one SUM stands for the MAX."""
        n = WALL_SUM_SIZE
        buffer[:n] = self._wall_sum_host()
        finite = math.isfinite(moved)
        buffer[n] = not finite
        buffer[n + 1] = finite and exceeds(moved)
        return buffer[:n + 2], 0

    def take_reduced(self, reduced: np.ndarray, dt: float, exceeds, pair_span: float) -> tuple:
        n = WALL_SUM_SIZE
        self._set_wall_sums(reduced[:n])
        self.servo.advance(self.face_force, self.face_stiffness, dt)
        return reduced[n] > 0, reduced[n + 1] > 0

    def take_all_sums(self, comm, particles, exact_sum) -> None:
        self._set_wall_sums(exact_sum(comm, self.wall_sum.numpy()))

    def outside(self, position: np.ndarray, margin: float) -> np.ndarray:
        return np.any((position < self.servo.lower - margin) |
                      (position > self.servo.upper + margin), axis=1)

    def wall_contact_terms(self, kernels, particles, params):
        owned = particles.owned_count
        terms = wp.zeros(owned, dtype=Vec3, device=self.device)
        if owned:
            wp.launch(kernels.wall_branch_forces, dim=owned,
                      inputs=[particles.position, particles.radius, params,
                              Vec3(*self.servo.lower), Vec3(*self.servo.upper)],
                      outputs=[terms], device=self.device)
        return terms.numpy()

    def packing_stiffness(self, radius_mean: float) -> float:
        """The mean over the six walls of K_w R_mean / A (exact wall stiffness sums, so the
        same on every rank)."""
        areas = np.repeat(self.servo.areas(), 2)
        return float(np.mean(self.face_stiffness * radius_mean / areas))


class PeriodicCell(Boundary):
    """The orthogonal periodic cell [lower, upper] of the servo, whose faces are its "walls"
    (warpdem/cell.py: images, affine remap, the stress sums, docs/periodic.md).

    A step sums the cell's stress, and every ``stiffness_interval`` steps its stiffness and
    touching pairs; the collective adds the largest displacement (a MAX), since the rebuild
    decision adds the cell's deformation, known only after the sums."""

    name = "periodic"
    frame_name = "cell"
    periodic = True
    periodic_axes = (0, 1, 2)
    reduction_width = periodic_cell.CELL_SUM_SIZE + 1
    remap_kernel = periodic_cell.remap_affine
    """The affine remap of the rows after each step (``record``)."""

    def __init__(self, servo: WallServo, device: str, force_resolution: float):
        super().__init__(servo, device, force_resolution)
        self._cell_sum_host = host_reader(self.cell_sum)
        self.stiffness_interval = periodic_cell.CELL_STIFFNESS_INTERVAL
        """Steps between the stiffness sums (1: every step, ``take_stiffness_every_step``)."""
        self.shear_stress = False
        """Sum the off-diagonal stress at every step (otherwise ``stress`` has NaN there after
        a step: nothing reads them today)."""
        self._takes_stiffness = False
        """Whether the step being taken (or the last one) takes the stiffness sums."""
        self._remap = wp.zeros(3, dtype=Vec3, device=device)
        self._remap_host = self._remap.numpy()
        """The affine remap's old lower corner, new lower corner and scale."""
        self._scale = [1.0, 1.0, 1.0]
        """Product of the cell's length ratios per axis since the last build."""
        self._launches: dict = {}
        """The recorded remap (``record``)."""
        self._sums = np.zeros(periodic_cell.CELL_SUM_SIZE, dtype=np.int64)
        """The reduced cell sums of the last step (the stiffness and touching pairs 6-9 held
        between the steps that take them)."""
        self._volume = 0.0
        """The cell volume those sums were taken in [m^3]."""
        self._shear_summed = False
        """Whether they hold the off-diagonal stress."""

    def kernel_sets(self, kernels_for, law, native: bool) -> dict:
        """The cell's kernels without and with the stiffness sums (the steps that take
        them)."""
        return {"forces": kernels_for(law, True, native=native),
                "forces_stiffness": kernels_for(law, True, cell_stiffness=True, native=native)}

    def write_wall_planes(self) -> None:
        host = self._wall_planes_host
        host[0], host[1] = -periodic_cell.FAR_WALL, periodic_cell.FAR_WALL
        write_back(self.wall_planes, host)

    def zeroed(self) -> list:
        return [self.cell_sum]

    def record(self, particles) -> dict:
        """The affine remap over the rows that are read: the owned ones and the ghosts that are
        not images of this rank's own rows."""
        p = particles
        ghosts = p.host("self_row", slice(p.owned_count, p.total_count))
        read = wp.array(np.nonzero(ghosts < 0)[0].astype(np.int32) + p.owned_count,
                        dtype=wp.int32, device=self.device)
        remap = wp.launch(self.remap_kernel, dim=p.owned_count + read.shape[0],
                          inputs=[self._remap, p.owned_count, read, p.position, p.position_ref],
                          device=self.device, record_cmd=True)
        self._launches = {"remap": remap, "remap_rows": read}
        return self._launches

    def row_fields(self, position: np.ndarray) -> dict:
        return {"image": periodic_cell.wrap_images(position, self.servo.lower,
                                                   self.servo.upper, self.periodic_axes)}

    def select_forces(self, launches: dict, step_count: int, every_sum: bool):
        """The stiffness and touching pairs every ``stiffness_interval`` steps (or while the
        held stiffness is zero: those steps launch the kernels that take them), the
        off-diagonal stress with ``every_sum`` or ``shear_stress``."""
        self.kernel_constants()
        self._takes_stiffness = (every_sum or step_count % self.stiffness_interval == 0
                                 or not self._sums[6:9].any())
        shear = self._shear_wanted_host
        shear[0] = every_sum or self.shear_stress
        write_back(self._shear_wanted, shear)
        return launches["forces_stiffness" if self._takes_stiffness else "forces"]

    def reduction_payload(self, buffer: np.ndarray, moved: float, exceeds) -> tuple:
        """The 10 cell sums, summed, and the largest displacement, MAXed as its int64 bit
        pattern (which orders like non-negative doubles)."""
        n = periodic_cell.CELL_SUM_SIZE
        buffer[:n] = self._cell_sum_host()
        buffer[n] = np.float64(moved).view(np.int64)
        return buffer[:n + 1], 1

    def take_reduced(self, reduced: np.ndarray, dt: float, exceeds, pair_span: float) -> tuple:
        servo = self.servo
        lower, lengths = servo.lower.copy(), servo.lengths
        moved = self._take_sums(reduced)
        servo.advance(self.face_force, self.face_stiffness, dt)
        self._as_faces()
        moved += self._deform(lower, lengths, dt) * pair_span
        return not math.isfinite(moved), exceeds(moved)

    def _take_sums(self, reduced: np.ndarray) -> float:
        """Take the reduced cell sums of the step (the stiffness and touching pairs held on
        the steps that do not take them); return the largest displacement [m]."""
        n = periodic_cell.CELL_SUM_SIZE
        sums = reduced[:n].copy()
        if not self._takes_stiffness:
            sums[6:10] = self._sums[6:10]  # the held stiffness and touching pairs
        self._set_sums(sums, self.servo.box_volume())
        return float(reduced[n:n + 1].view(np.float64)[0])

    def _deform(self, old_lower: np.ndarray, old_lengths: np.ndarray, dt: float) -> float:
        """Remap the rows that are read (``remap_affine``) affinely from the cell [old_lower,
        old_lower + old_lengths] to the servo's new one; set the deformation rate; return the
        largest strain |L / L_build - 1| since the build, which times a listed pair's span
        bounds its distance change, counted like a displacement in the rebuild decision
        (warpdem/cell.py)."""
        # (Python floats: numpy's per-call cost on three numbers is most of this host work)
        scale = [new / old for new, old in zip(self.servo.lengths.tolist(),
                                               old_lengths.tolist())]
        host = self._remap_host
        host[0] = old_lower
        host[1] = self.servo.lower
        host[2] = scale
        write_back(self._remap, host)
        self._launches["remap"].launch()
        self.rate = np.array([(s - 1.0) / dt for s in scale])
        self._scale = [total * s for total, s in zip(self._scale, scale)]
        return max(abs(s - 1.0) for s in self._scale)

    def take_all_sums(self, comm, particles, exact_sum) -> None:
        p = particles
        wp.launch(periodic_cell.sphere_moments, dim=p.owned_count,
                  inputs=[p.force, p.position, self.kernel_constants()],
                  outputs=[self.cell_sum], device=self.device)
        self._set_sums(exact_sum(comm, self.cell_sum.numpy()), self.servo.box_volume())

    def build_positions(self, particles):
        """x + k L of every row: where it lies as an image."""
        p = particles
        positions = wp.empty(p.total_count, dtype=Vec3, device=self.device)
        wp.launch(periodic_cell.image_positions, dim=p.total_count,
                  inputs=[p.position, p.image, Vec3(*self.servo.lengths)],
                  outputs=[positions], device=self.device)
        self._scale = [1.0, 1.0, 1.0]
        return positions

    def _set_sums(self, sums: np.ndarray, volume: float) -> None:
        """Take the reduced cell sums ``sums`` (kept, not copied) of a cell of ``volume``
        [m^3] and the six-face view of them for the servo (``_as_faces``)."""
        self._sums = sums
        self._volume = float(volume)
        self._shear_summed = bool(self._shear_wanted_host[0])
        self._as_faces()

    def _as_faces(self) -> None:
        """face_force, face_stiffness, face_contacts: the cell's stress and stiffness seen as
        six walls of the current cell (so ``servo.stresses`` gives the cell stress)."""
        self.face_force, self.face_stiffness, self.face_contacts = periodic_cell.servo_inputs(
            self._sums, self.stress_resolution, self.cell_stiffness_resolution, self._volume,
            self.servo.lengths)

    @property
    def stress(self) -> np.ndarray:
        """Cell stress tensor of the last step [Pa], 3 x 3, compression positive (the
        off-diagonal components NaN unless that step summed them, ``shear_stress``; zero
        before any sums)."""
        if self._volume == 0.0:
            return np.zeros((3, 3))
        stress = periodic_cell.cell_stress(self._sums, self.stress_resolution, self._volume)
        if not self._shear_summed:
            stress[OFF_DIAGONAL] = np.nan
        return stress

    @property
    def stiffness(self) -> np.ndarray:
        """dsigma_ii / deps_ii per axis [Pa] of the last step that took it (every
        ``stiffness_interval`` steps; zero before any sums)."""
        if self._volume == 0.0:
            return np.zeros(3)
        return periodic_cell.cell_stiffness(self._sums, self.cell_stiffness_resolution,
                                            self._volume)

    @property
    def sums(self) -> np.ndarray:
        """The reduced cell sums of the last step (warpdem/cell.py ``CELL_SUM_SIZE``)."""
        return self._sums

    def wrapped(self, position: np.ndarray) -> np.ndarray:
        return periodic_cell.wrapped(position, self.servo.lower, self.servo.upper,
                                     self.periodic_axes)

    def contact_segment(self, x_a: np.ndarray, x_b: np.ndarray, branch: np.ndarray) -> tuple:
        """From a's centre in the cell to b's image next to it."""
        start = self.wrapped(x_a)
        return start, start + branch

    def packing_stiffness(self, radius_mean: float) -> float:
        """From the contacts themselves: a growth d ln R changes every overlap by |d| d ln R,
        so dp / d ln R = (1/3V) sum k_n |d|^2, which is 5/3 of the mean axis stiffness
        K_i = (1/V) sum k_n d_i^4 / |d|^2 of an isotropic fabric (<n_i^4> = 1/5)."""
        return 5.0 / 3.0 * float(np.mean(self.stiffness))

    def take_stiffness_every_step(self, every_step: bool) -> None:
        self.stiffness_interval = 1 if every_step else periodic_cell.CELL_STIFFNESS_INTERVAL

    def state(self) -> dict:
        return {"sums": [int(v) for v in self._sums], "volume": self._volume,
                "rate": [float(v) for v in self.rate],
                "stress_resolution": self.stress_resolution,
                "stiffness_resolution": self.cell_stiffness_resolution}

    def restore(self, wall_sums: np.ndarray, stiffness_resolution: float, cell: dict) -> None:
        super().restore(wall_sums, stiffness_resolution, cell)
        self.stress_resolution = cell["stress_resolution"]
        self.cell_stiffness_resolution = cell["stiffness_resolution"]
        self.rate = np.asarray(cell["rate"], dtype=np.float64)
        self._set_sums(periodic_cell.restored_sums(cell["sums"]), cell["volume"])


class ShearedCell(PeriodicCell):
    """A periodic cell that shears: the cell matrix H with the tilts (xy, xz, yz) of the servo
    beside its lengths, deformed by an upper-triangular velocity gradient (warpdem/cell.py
    ``CellFrame``, docs/periodic.md "The sheared cell"). The stress is the full tensor at
    every step; the servo's shear components read it as tau_ij = -sigma_ij (positive for a
    positive shear strain, sigma compression positive) with the gain of the mean axis
    stiffness (warpdem/walls/servo.py ``advance_shear``).

    The servo's tilts are the physical ones, tilt = gamma L, whatever the strain. The cell the
    kernels, images and decomposition use has the edges H M, M = [[1, m_xy, m_xz], [0, 1,
    m_yz], [0, 0, 1]] with whole numbers m (``lattice``): the same lattice of images. A tilt of
    H M past half the edge it leans along is flipped at the next rebuild, which changes m
    (LAMMPS's flip)."""

    name = "sheared"
    sheared = True
    motion_rows = periodic_cell.SHEARED_MOTION
    remap_kernel = periodic_cell.remap_sheared

    def __init__(self, servo: WallServo, device: str, force_resolution: float):
        super().__init__(servo, device, force_resolution)
        self.shear_stress = True
        # every step sums the off-diagonal stress, so the sums a checkpoint restores hold it
        self._shear_wanted_host[0] = 1
        write_back(self._shear_wanted, self._shear_wanted_host)
        self._remap = wp.zeros(4, dtype=Vec3, device=device)
        self._remap_host = self._remap.numpy()
        """The affine remap's old and new lower corner, diagonal of F and (F_xy, F_xz,
        F_yz)."""
        self.shear_rate = np.zeros(3)
        """The off-diagonal velocity gradient (L_xy, L_xz, L_yz) of the last step [1/s]."""
        self._total = IDENTITY
        """The product of the deformations F since the last build (xx, xy, xz, yy, yz,
        zz)."""
        self.lattice = np.zeros(3, dtype=np.int64)
        """(m_xy, m_xz, m_yz): the whole edges the cell's tilts are shifted by from the
        servo's (flips)."""
        self.flips = 0
        """Flips so far."""

    def tilt(self) -> np.ndarray:
        """The tilts (xy, xz, yz) of the cell H M the kernels use [m]: xy + m_xy L_x,
        xz + m_yz xy + m_xz L_x, yz + m_yz L_y (the servo's own with m = 0)."""
        lx, ly, _ = self.servo.lengths.tolist()
        xy, xz, yz = self.servo.tilt.tolist()
        m_xy, m_xz, m_yz = (float(m) for m in self.lattice)
        if not (m_xy or m_xz or m_yz):
            return np.array([xy, xz, yz])
        return np.array([xy + m_xy * lx, xz + m_yz * xy + m_xz * lx, yz + m_yz * ly])

    def kernel_sets(self, kernels_for, law, native: bool) -> dict:
        return {"forces": kernels_for(law, True, native=native, sheared=True),
                "forces_stiffness": kernels_for(law, True, cell_stiffness=True, native=native,
                                                sheared=True)}

    def kernel_constants(self) -> periodic_cell.Cell:
        host = self._motion_host
        host[3] = self.tilt()
        host[4] = self.shear_rate
        return super().kernel_constants()

    def frame(self) -> periodic_cell.CellFrame:
        return periodic_cell.CellFrame(self.servo.lower, self.servo.lengths, self.tilt())

    def decomposition_box(self) -> tuple[np.ndarray, np.ndarray]:
        return self.frame().box()

    def grid_box(self, lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.frame().bounding_box(lower, upper)

    def before_build(self) -> None:
        """Flip: the whole numbers m that bring every tilt of H M within half its edge."""
        target = periodic_cell.flipped_tilt(self.servo.lengths, self.tilt())
        lx, ly, _ = self.servo.lengths.tolist()
        xy, xz, _ = self.servo.tilt.tolist()
        m_xy = round((target[0] - xy) / lx)
        m_yz = round((target[2] - self.servo.tilt[2]) / ly)
        m_xz = round((target[1] - xz - m_yz * xy) / lx)
        lattice = np.array([m_xy, m_xz, m_yz], dtype=np.int64)
        if not np.array_equal(lattice, self.lattice):
            self.lattice = lattice
            self.flips += 1

    def row_fields(self, position: np.ndarray) -> dict:
        return {"image": self.frame().images(position)}

    def wrapped(self, position: np.ndarray) -> np.ndarray:
        return self.frame().wrapped(position)

    def corners(self) -> np.ndarray:
        """The cell H M's corners c + H M s, s in {0, 1}^3 (the spheres are drawn inside
        it)."""
        frame = self.frame()
        return frame.lower + periodic_cell.box_corners(np.zeros(3), np.ones(3)) @ frame.matrix.T

    def image_vectors(self, offset: np.ndarray) -> np.ndarray:
        """M (H M)^-1 offset: the images in the servo's cell H."""
        k = np.rint(offset @ self.frame().inverse.T)
        m_xy, m_xz, m_yz = (float(m) for m in self.lattice)
        change = np.array([[1.0, m_xy, m_xz], [0.0, 1.0, m_yz], [0.0, 0.0, 1.0]])
        return k @ change.T

    def build_positions(self, particles):
        """x + H k of every row."""
        p = particles
        positions = wp.empty(p.total_count, dtype=Vec3, device=self.device)
        wp.launch(periodic_cell.sheared_image_positions, dim=p.total_count,
                  inputs=[p.position, p.image, Vec3(*self.servo.lengths), Vec3(*self.tilt())],
                  outputs=[positions], device=self.device)
        self._total = IDENTITY
        return positions

    def take_reduced(self, reduced: np.ndarray, dt: float, exceeds, pair_span: float) -> tuple:
        servo = self.servo
        lower, lengths, tilt = servo.lower.copy(), servo.lengths, servo.tilt.copy()
        moved = self._take_sums(reduced)
        servo.advance(self.face_force, self.face_stiffness, dt)
        # the gain: the mean axis stiffness (``stiffness``), on Python floats as the
        # servo's advance (numpy's per-call cost was most of this host work)
        stiffness_unit = self.cell_stiffness_resolution / self._volume
        values = self._sums[6:9].tolist()
        gain = (values[0] * stiffness_unit + values[1] * stiffness_unit
                + values[2] * stiffness_unit) / 3.0
        servo.advance_shear(self.shear_stresses(), gain, lengths, dt)
        self._as_faces()
        moved += self._deform_sheared(lower, lengths, tilt, dt) * pair_span
        lx, ly, _ = servo.lengths.tolist()
        xy, xz, yz = self.tilt().tolist()
        flip = abs(xy) > 0.5 * lx or abs(xz) > 0.5 * lx or abs(yz) > 0.5 * ly
        return not math.isfinite(moved), exceeds(moved) or flip

    def _deform_sheared(self, old_lower: np.ndarray, old_lengths: np.ndarray,
                        old_tilt: np.ndarray, dt: float) -> float:
        """Remap the rows that are read by F = H' H^-1 from the old cell to the servo's new
        one (``remap_sheared``); set the velocity gradient (F - I) / dt; return the Frobenius
        norm of the deformation since the build minus I, which times a listed pair's span
        bounds its distance change."""
        lx, ly, lz = old_lengths.tolist()
        xy, xz, yz = old_tilt.tolist()
        nx, ny, nz = self.servo.lengths.tolist()
        nxy, nxz, nyz = self.servo.tilt.tolist()
        fxx, fyy, fzz = nx / lx, ny / ly, nz / lz
        fxy = (nxy - fxx * xy) / ly
        fyz = (nyz - fyy * yz) / lz
        fxz = (nxz - fxx * xz - fxy * yz) / lz
        host = self._remap_host
        host[0] = old_lower
        host[1] = self.servo.lower
        host[2] = (fxx, fyy, fzz)
        host[3] = (fxy, fxz, fyz)
        write_back(self._remap, host)
        self._launches["remap"].launch()
        self.rate = np.array([(fxx - 1.0) / dt, (fyy - 1.0) / dt, (fzz - 1.0) / dt])
        self.shear_rate = np.array([fxy / dt, fxz / dt, fyz / dt])
        # the product of upper-triangular deformations since the build, F (x) total
        txx, txy, txz, tyy, tyz, tzz = self._total
        self._total = (fxx * txx, fxx * txy + fxy * tyy, fxx * txz + fxy * tyz + fxz * tzz,
                       fyy * tyy, fyy * tyz + fyz * tzz, fzz * tzz)
        txx, txy, txz, tyy, tyz, tzz = self._total
        return math.sqrt((txx - 1.0) ** 2 + txy**2 + txz**2 + (tyy - 1.0) ** 2 + tyz**2
                         + (tzz - 1.0) ** 2)

    def record_fields(self) -> dict:
        return {"shear_stress": self.shear_stresses(), "cell_tilt": self.servo.tilt.copy()}

    def shear_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.servo.shear_strain, self.shear_stresses()

    def shear_stresses(self) -> np.ndarray:
        """tau_xy, tau_xz, tau_yz of the last step [Pa]: minus the off-diagonal components of
        ``stress`` (compression positive), so positive under a positive shear strain (Python
        floats: the servo reads them at every step); zero before any sums."""
        if self._volume == 0.0:
            return np.zeros(3)
        unit = self.stress_resolution / self._volume
        return np.array([-(value * unit) for value in self._sums[3:6].tolist()])

    def state(self) -> dict:
        return super().state() | {"shear_rate": [float(v) for v in self.shear_rate],
                                  "lattice": [int(m) for m in self.lattice],
                                  "flips": self.flips}

    def restore(self, wall_sums: np.ndarray, stiffness_resolution: float, cell: dict) -> None:
        super().restore(wall_sums, stiffness_resolution, cell)
        self.shear_rate = np.asarray(cell["shear_rate"], dtype=np.float64)
        self.lattice = np.asarray(cell["lattice"], dtype=np.int64)
        self.flips = int(cell["flips"])


BOUNDARIES = {kind.name: kind for kind in (WallBox, PeriodicCell, ShearedCell)}
"""The boundaries by their ``sample.boundary`` name."""
