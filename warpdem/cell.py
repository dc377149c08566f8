"""The periodic cell (``sample.boundary = "periodic"``): images, affine deformation and the
contact stress that drives its servo (docs/periodic.md).

- The cell is the orthogonal box [lower, upper] of the WallServo, whose "walls" are then the
  cell's faces: every axis control of warpdem/walls/servo.py (stress, rate with ramp, fixed,
  constant volume, mean stress, b) moves the cell lengths.
- Positions are stored unwrapped: a sphere that leaves through a face keeps its coordinates.
  Each row carries an integer image vector k (``Particles.image``): owned rows get
  k = -floor((x - lower) / L) at every neighbour rebuild (so x + k L lies in the cell and
  decides the owner), a ghost sent across a periodic face gets k +- 1 on that axis. The branch
  vector of a pair (a, b) is
      d = (x_b - x_a) + (k_b - k_a) L      (element-wise),
  a function of the two positions and one small integer per axis, so the two rows that
  evaluate a pair across a face, on one rank or two, get the same bits whatever the images
  of the rows, and a rebuild (a re-wrap) never changes them. A ghost that images a sphere
  its own rank owns (``Particles.self_row``) therefore needs no list of its own: the owned
  row's evaluation of each pair is bit for bit the image's, so the partner's share goes to
  the owned row and each pair is evaluated once on that rank.
- Velocities are fluctuations about the cell's homogeneous motion. After the cell lengths
  change from L to L', every row that is read (not the image rows above) is remapped
  affinely, x <- lower' + (x - lower) L' / L (as LAMMPS ``fix deform remap x``); the
  relative velocity of a pair adds the affine part D d,
  D = (L' / L - 1) / dt per axis (the velocity gradient term of YADE's Cell). So the damping
  acts on the fluctuations only, and a cell at rest on its own lattice has zero velocities.
- Stress (compression positive): sigma = (1/V) (sum over contacts of f_b (x) d + sum over
  spheres of m v (x) v), f_b the force on b. Since x_b - x_a is the difference of the stored
  positions (an image ghost has its sphere's position) and each pair puts f_b on b and -f_b on
  a, the contact sum equals
      sum over spheres of F_i (x) (x_i - c)  +  sum over pairs with k_a != k_b of
                                                        f_b (x) (k_b - k_a) L
  with F_i the total contact force on sphere i and c the cell's lower corner (the sum of the
  F_i is zero, so c only keeps the terms small). The first sum is taken per owned sphere by
  the leapfrog kernel (it reads F_i and x_i anyway), the second by the owned row of the pair's
  lower-pid sphere in the force kernel (the pairs through a face: a few percent), which also
  sums the stiffness terms (a per-pair stress sum made the force kernel much slower:
  docs/performance.md "The cell's sums"). Only contact forces may enter F_i: the cell has no
  walls and no body force. All sums are int64 fixed point (exact and order-free, like the
  wall sums), so the servo is bit-identical on any rank count. The servo reads the cell as
  six walls with force sigma_ii A_i and stiffness 2 K_i A_i / L_i,
  K_i = (1/V) sum k_n d_i^4 / |d|^2 (dsigma_ii / deps_ii of an affine strain, k_n = F_n / u
  the secant normal stiffness).
- What a step sums: the diagonal stress every step (the servo's error and the records); the
  stiffness, the servo's gain only, and the touching pairs every CELL_STIFFNESS_INTERVAL
  steps, held in between (YADE's PeriTriaxController takes stress and stiffness every
  ``globUpdate`` = 5 steps): those steps launch contact kernels generated with these sums
  (warpdem/contact/kernels.py ``kernels_for``), the others kernels without their code; the
  off-diagonal stress only where asked (``Cell.shear_wanted``, warpdem/boundary.py
  ``PeriodicCell.shear_stress``: no control or record reads it): code for these sums in the
  contact kernel's loop costs even on the steps it does not run, and the off-diagonal sums
  cost the leapfrog (docs/performance.md "The cell's sums").
"""

import numpy as np
import warp as wp

from warpdem.types import Real, Vec3
from warpdem.walls.layout import face_areas

CELL_SUM_SIZE = 10
"""int64 cell sums: 0-5 the stress sum, contacts f (x) d and kinetic m v (x) v (xx, yy, zz,
xy, xz, yz) [N m], 6-8 stiffness sums per axis [N m], 9 touching pairs (6-9 on the steps that
take the stiffness); fixed point, the units in ``Cell``."""
TENSOR_INDEX = np.array([[0, 3, 4], [3, 1, 5], [4, 5, 2]])
"""Where each component of the 3 x 3 tensor lies in the six sums (xx, yy, zz, xy, xz, yz)."""
CELL_STIFFNESS_INTERVAL = 5
"""Steps between the stiffness and touching-pair sums (6-9) of the cell; a step counted from 0
whose count is a multiple of it takes them, and so does any step while the held stiffness is
zero."""
FAR_WALL = 1e30
"""Wall position [m] handed to the force kernels in a periodic cell: no sphere reaches it."""


@wp.struct
class Cell:
    """What the force kernels need of the boundary."""

    periodic: int
    """1: periodic cell, 0: walls; read by the leapfrog kernel (the contact kernels are
    generated for one boundary, warpdem/contact/kernels.py)."""
    motion: wp.array(dtype=Vec3)
    """[0] the cell lengths L [m], [1] the deformation rate D per axis [1/s] (positive: the
    cell lengthens), [2] the lower corner c [m]; a sheared cell (``SHEARED_MOTION`` rows) also
    [3] its tilts (xy, xz, yz) [m] and [4] the off-diagonal velocity gradient (L_xy, L_xz,
    L_yz) [1/s]: an array, so a step's values reach the kernels without re-packing."""
    stress_units: Real
    """Fixed-point units per N m of the stress sums (1 / their resolution)."""
    stiffness_units: Real
    """Fixed-point units per N m of the stiffness sums (1 / their resolution)."""
    shear_wanted: wp.array(dtype=wp.int32)
    """[0] 1 when this step sums the off-diagonal stress (sums 3-5; an array, set per
    step)."""


def cell_struct(periodic: bool, motion: wp.array, shear_wanted: wp.array,
                stress_resolution: float, stiffness_resolution: float) -> Cell:
    """The Cell of a run: ``motion`` the (3,) Vec3 array of lengths, rate and corner,
    ``shear_wanted`` the (1,) int32 array of the step's off-diagonal flag; the resolutions are
    the fixed-point units [N m] (0 before a sample is loaded: no sums then)."""
    cell = Cell()
    cell.periodic = 1 if periodic else 0
    cell.motion = motion
    cell.shear_wanted = shear_wanted
    cell.stress_units = 1.0 / stress_resolution if stress_resolution > 0.0 else 0.0
    cell.stiffness_units = 1.0 / stiffness_resolution if stiffness_resolution > 0.0 else 0.0
    return cell


MOTION_ROWS = 3
"""Rows of ``Cell.motion`` of the walls and the orthogonal cell."""
SHEARED_MOTION = 5
"""Rows of ``Cell.motion`` of a sheared cell (its tilts and off-diagonal rates)."""

IMAGE_BITS = wp.constant(10)
"""Bits of each axis' image difference in a packed code."""
IMAGE_MASK = wp.constant((1 << 10) - 1)
IMAGE_BIAS = wp.constant(1 << (10 - 1))
"""Bias of each axis' image difference in a packed code (|k| < IMAGE_BIAS)."""

SAME_IMAGE = wp.constant(IMAGE_BIAS * (1 + (1 << IMAGE_BITS) + (1 << (2 * IMAGE_BITS))))
"""The code of a pair whose two rows have the same image on every axis (the common case)."""


@wp.func
def image_code(difference: wp.vec3i) -> int:
    """One int32 for an image difference k_b - k_a (IMAGE_BITS per axis, |k| < IMAGE_BIAS;
    ``image_shift`` unpacks it)."""
    return ((difference[0] + IMAGE_BIAS) | ((difference[1] + IMAGE_BIAS) << IMAGE_BITS)
            | ((difference[2] + IMAGE_BIAS) << (2 * IMAGE_BITS)))


@wp.func
def image_difference(code: int) -> wp.vec3i:
    """k_b - k_a of a packed image code (``image_code``)."""
    return wp.vec3i((code & IMAGE_MASK) - IMAGE_BIAS, ((code >> IMAGE_BITS) & IMAGE_MASK)
                    - IMAGE_BIAS, ((code >> (2 * IMAGE_BITS)) & IMAGE_MASK) - IMAGE_BIAS)


@wp.func
def image_shift(code: int, length: Vec3) -> Vec3:
    """(k_b - k_a) L [m] of a packed image difference (``image_code``): the offset of b's
    image from b as seen from a (the contact kernels call it for pairs through a face only,
    warpdem/contact/kernels.py)."""
    k = image_difference(code)
    return Vec3(Real(k[0]) * length[0], Real(k[1]) * length[1], Real(k[2]) * length[2])


@wp.func
def lattice_offset(k: wp.vec3i, length: Vec3, tilt: Vec3) -> Vec3:
    """H k [m] in a sheared cell, H the cell matrix whose columns are the edges a = (L_x, 0,
    0), b = (xy, L_y, 0), c = (xz, yz, L_z) (``CellFrame``); with zero tilts the bits of
    k L."""
    k0 = Real(k[0])
    k1 = Real(k[1])
    k2 = Real(k[2])
    return Vec3(k0 * length[0] + k1 * tilt[0] + k2 * tilt[1], k1 * length[1] + k2 * tilt[2],
                k2 * length[2])


@wp.func
def sheared_shift(code: int, length: Vec3, tilt: Vec3) -> Vec3:
    """H (k_b - k_a) [m] of a packed image difference in a sheared cell: the offset of b's
    image from b as seen from a (``image_shift`` to the bit with zero tilts)."""
    return lattice_offset(image_difference(code), length, tilt)


@wp.func
def affine_shear(rate: Vec3, d: Vec3) -> Vec3:
    """The off-diagonal part of the velocity gradient times a branch vector d [m/s]: (L_xy d_y
    + L_xz d_z, L_yz d_z, 0), ``rate`` = (L_xy, L_xz, L_yz) [1/s] (an upper-triangular
    gradient keeps the cell matrix upper triangular)."""
    return Vec3(rate[0] * d[1] + rate[1] * d[2], rate[2] * d[2], Real(0.0))


@wp.func
def add_fixed(sums: wp.array(dtype=wp.int64), index: int, value: Real, units: Real):
    """sums[index] += value in fixed point, truncated toward zero (one conversion
    instruction; the same bits wherever it runs)."""
    wp.atomic_add(sums, index, wp.int64(value * units))


@wp.func
def moment_diagonal(force: Vec3, arm: Vec3) -> Vec3:
    """The diagonal of force (x) arm (xx, yy, zz) [N m]."""
    return wp.cw_mul(force, arm)


@wp.func
def moment_shear(force: Vec3, arm: Vec3) -> Vec3:
    """The symmetric off-diagonal part of force (x) arm (xy, xz, yz) [N m]."""
    return Real(0.5) * Vec3(force[0] * arm[1] + force[1] * arm[0],
                            force[0] * arm[2] + force[2] * arm[0],
                            force[1] * arm[2] + force[2] * arm[1])


@wp.func
def add_stress(cell: Cell, diagonal: Vec3, shear: Vec3, sums: wp.array(dtype=wp.int64)):
    """A symmetric tensor (its diagonal and xy, xz, yz parts) [N m] into the sums 0-2 and,
    where the step wants them, 3-5."""
    for axis in range(3):
        add_fixed(sums, axis, diagonal[axis], cell.stress_units)
    if cell.shear_wanted[0] == 1:
        for axis in range(3):
            add_fixed(sums, 3 + axis, shear[axis], cell.stress_units)


@wp.func
def add_moment(cell: Cell, force: Vec3, arm: Vec3, sums: wp.array(dtype=wp.int64)):
    """The symmetric part of force (x) arm [N m] into the stress sums (``add_stress``)."""
    add_stress(cell, moment_diagonal(force, arm), moment_shear(force, arm), sums)


@wp.func
def pair_axis_stiffness(d: Vec3, normal_force: Real, overlap: Real) -> Vec3:
    """k_n d_i^4 / |d|^2 per axis [N m], k_n = F_n / u the secant normal stiffness."""
    d2 = wp.cw_mul(d, d)
    return (normal_force / (overlap * wp.dot(d, d))) * wp.cw_mul(d2, d2)


@wp.func
def add_row_stiffness(cell: Cell, stiffness: Vec3, touching: int,
                      sums: wp.array(dtype=wp.int64)):
    """One owned row's stiffness terms (summed in the row's order, ascending partner pid, the
    same on every decomposition) into the sums 6-8 and its touching pairs into 9 (the contact
    kernels that take them, warpdem/contact/kernels.py)."""
    for axis in range(3):
        add_fixed(sums, 6 + axis, stiffness[axis], cell.stiffness_units)
    wp.atomic_add(sums, 9, wp.int64(touching))


@wp.func
def add_sphere_stress(cell: Cell, force: Vec3, x: Vec3, m: Real, v: Vec3,
                      sums: wp.array(dtype=wp.int64)):
    """One owned sphere's F (x) (x - c) + m v (x) v into the stress sums (``add_stress``; one
    fixed-point term per component); called by the leapfrog kernel
    (warpdem/integrate/kernels.py) with the position the forces were taken at and the new
    velocity."""
    arm = x - cell.motion[2]
    mv = m * v
    add_stress(cell, moment_diagonal(force, arm) + moment_diagonal(mv, v),
               moment_shear(force, arm) + moment_shear(mv, v), sums)


@wp.kernel(enable_backward=False)
def sphere_moments(force: wp.array(dtype=Vec3), position: wp.array(dtype=Vec3), cell: Cell,
                   sums: wp.array(dtype=wp.int64)):
    """F (x) (x - c) of every owned row into the stress sums (``add_stress``): the spheres'
    part of the contact stress when forces are taken without a step
    (``Simulation.compute_forces``)."""
    i = wp.tid()
    add_moment(cell, force[i], position[i] - cell.motion[2], sums)


@wp.kernel(enable_backward=False)
def remap_affine(remap: wp.array(dtype=Vec3), owned_count: int,
                 ghost_rows: wp.array(dtype=wp.int32), position: wp.array(dtype=Vec3),
                 position_ref: wp.array(dtype=Vec3)):
    """x <- new_lower + (x - old_lower) * scale, ``remap`` = [old_lower, new_lower, scale],
    on the owned rows (thread i < owned_count), with their build references, so the
    displacement since the build stays the fluctuation's, and on the ghost rows
    ``ghost_rows`` (thread owned_count + j): those that are read, not the images of a sphere
    owned here (``resolve_images`` points their entries to that sphere)."""
    i = wp.tid()
    old_lower = remap[0]
    new_lower = remap[1]
    scale = remap[2]
    if i < owned_count:
        position[i] = new_lower + wp.cw_mul(position[i] - old_lower, scale)
        position_ref[i] = new_lower + wp.cw_mul(position_ref[i] - old_lower, scale)
    else:
        row = ghost_rows[i - owned_count]
        position[row] = new_lower + wp.cw_mul(position[row] - old_lower, scale)


@wp.kernel(enable_backward=False)
def resolve_images(row_start: wp.array(dtype=wp.int32), partner_count: wp.array(dtype=wp.int32),
                   image: wp.array(dtype=wp.vec3i), self_row: wp.array(dtype=wp.int32),
                   partner_row: wp.array(dtype=wp.int32), entry_image: wp.array(dtype=wp.int32)):
    """After a build, per row a: each entry's image code k_b - k_a, and an entry whose partner
    b is an image of a sphere owned here (``self_row[b]`` >= 0) pointed to that sphere's row
    (warpdem/neighbor/pairs.py)."""
    a = wp.tid()
    e0 = row_start[a]
    for k in range(e0, e0 + partner_count[a]):
        b = partner_row[k]
        entry_image[k] = image_code(image[b] - image[a])
        owner = self_row[b]
        if owner >= 0:
            partner_row[k] = owner


@wp.kernel(enable_backward=False)
def image_positions(position: wp.array(dtype=Vec3), image: wp.array(dtype=wp.vec3i),
                    length: Vec3, out: wp.array(dtype=Vec3)):
    """x + k L of every row: where the row lies as an image (binning, ghost selection)."""
    i = wp.tid()
    k = image[i]
    out[i] = position[i] + Vec3(Real(k[0]) * length[0], Real(k[1]) * length[1],
                                Real(k[2]) * length[2])


@wp.func
def sheared_map(remap: wp.array(dtype=Vec3), x: Vec3) -> Vec3:
    """new_lower + F (x - old_lower) (``remap_sheared``)."""
    u = x - remap[0]
    return remap[1] + wp.cw_mul(u, remap[2]) + affine_shear(remap[3], u)


@wp.kernel(enable_backward=False)
def remap_sheared(remap: wp.array(dtype=Vec3), owned_count: int,
                  ghost_rows: wp.array(dtype=wp.int32), position: wp.array(dtype=Vec3),
                  position_ref: wp.array(dtype=Vec3)):
    """``remap_affine`` of a sheared cell: x <- new_lower + F (x - old_lower), F = H' H^-1
    upper triangular, ``remap`` = [old_lower, new_lower, diagonal of F, (F_xy, F_xz, F_yz)];
    with an F that is diagonal, ``remap_affine``'s bits."""
    i = wp.tid()
    if i < owned_count:
        position[i] = sheared_map(remap, position[i])
        position_ref[i] = sheared_map(remap, position_ref[i])
    else:
        row = ghost_rows[i - owned_count]
        position[row] = sheared_map(remap, position[row])


@wp.kernel(enable_backward=False)
def sheared_image_positions(position: wp.array(dtype=Vec3), image: wp.array(dtype=wp.vec3i),
                            length: Vec3, tilt: Vec3, out: wp.array(dtype=Vec3)):
    """x + H k of every row in a sheared cell (``image_positions``)."""
    i = wp.tid()
    out[i] = position[i] + lattice_offset(image[i], length, tilt)


class CellFrame:
    """The geometry of a sheared (triclinic) cell on the host: lower corner c, lengths L and
    tilts (xy, xz, yz), so the cell matrix H has the columns a = (L_x, 0, 0), b = (xy, L_y, 0),
    c = (xz, yz, L_z) (LAMMPS's restricted triclinic cell; docs/periodic.md "The sheared
    cell").

    A point's fractional coordinates are s = H^-1 (x - c); its image vector k = -floor(s)
    brings it into the cell. The decomposition and the halo work in the frame's reference
    coordinates y = c + h s (h the cell's heights, the distances between opposite faces):
    there the cell is the orthogonal box [c, c + h], an image moves y by h k, and y_i - c_i is
    the distance from the face s_i = 0 along its unit normal, so two spheres within a
    distance W have |y_a - y_b| <= W on every axis (a halo W wide in y holds every partner)."""

    def __init__(self, lower, lengths, tilt):
        self.lower = np.asarray(lower, dtype=np.float64)
        self.lengths = np.asarray(lengths, dtype=np.float64)
        self.tilt = np.asarray(tilt, dtype=np.float64)
        lx, ly, lz = self.lengths
        xy, xz, yz = self.tilt
        self.matrix = np.array([[lx, xy, xz], [0.0, ly, yz], [0.0, 0.0, lz]])
        self.inverse = np.linalg.inv(self.matrix)
        self.heights = 1.0 / np.linalg.norm(self.inverse, axis=1)
        """Distance between each pair of opposite faces [m] (1 / |row i of H^-1|)."""

    def fractional(self, position: np.ndarray) -> np.ndarray:
        """s = H^-1 (x - c) of each position, shape (n, 3)."""
        return (position - self.lower) @ self.inverse.T

    def images(self, position: np.ndarray) -> np.ndarray:
        """Image vectors k (int32) that bring ``position`` into the cell."""
        return -np.floor(self.fractional(position)).astype(np.int32)

    def reference(self, position: np.ndarray, image: np.ndarray | None = None) -> np.ndarray:
        """Reference coordinates c + h (s + k) of positions (with their images ``image``)."""
        s = self.fractional(position)
        if image is not None:
            s = s + image
        return self.lower + s * self.heights

    def wrapped_reference(self, position: np.ndarray) -> np.ndarray:
        """Reference coordinates of positions brought into the cell (ownership)."""
        s = self.fractional(position)
        return self.lower + (s - np.floor(s)) * self.heights

    def offset(self, image: np.ndarray) -> np.ndarray:
        """H k [m] of image vectors."""
        return np.asarray(image, dtype=np.float64) @ self.matrix.T

    def wrapped(self, position: np.ndarray) -> np.ndarray:
        """Positions brought into the cell, x + H k."""
        return position + self.offset(self.images(position))

    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """The reference box [c, c + h] the decomposition splits."""
        return self.lower.copy(), self.lower + self.heights

    def bounding_box(self, lower, upper) -> tuple[np.ndarray, np.ndarray]:
        """The Cartesian box around the points whose reference coordinates lie in [lower,
        upper] (a subdomain and its halo; the neighbour grid)."""
        s = (box_corners(lower, upper) - self.lower) / self.heights
        x = self.lower + s @ self.matrix.T
        return x.min(axis=0), x.max(axis=0)


def box_corners(lower, upper) -> np.ndarray:
    """The 8 corners of the box [lower, upper], shape (8, 3): corner i takes the upper bound
    on axis a where bit a of i is set."""
    return np.array([[(lower, upper)[(i >> axis) & 1][axis] for axis in range(3)]
                     for i in range(8)], dtype=np.float64)


def flipped_tilt(lengths, tilt) -> np.ndarray:
    """Tilts brought into [-L/2, L/2] of the edge they lean along (xy by L_x, xz by L_x, yz by
    L_y; yz first, whose change moves xz by xy): the same lattice of images (LAMMPS's flip;
    docs/periodic.md "The sheared cell")."""
    lx, ly, _ = (float(v) for v in lengths)
    xy, xz, yz = (float(v) for v in tilt)
    n = round(yz / ly)
    yz, xz = yz - n * ly, xz - n * xy
    xz -= round(xz / lx) * lx
    xy -= round(xy / lx) * lx
    return np.array([xy, xz, yz])


def wrap_images(position: np.ndarray, lower, upper, periodic_axes) -> np.ndarray:
    """Image vectors k (int32, shape (n, 3)) that bring unwrapped ``position`` into the cell on
    the periodic axes (0 on the others)."""
    lower = np.asarray(lower, dtype=np.float64)
    length = np.asarray(upper, dtype=np.float64) - lower
    k = np.zeros((len(position), 3), dtype=np.int32)
    for axis in periodic_axes:
        k[:, axis] = -np.floor((position[:, axis] - lower[axis]) / length[axis]).astype(np.int32)
    return k


def wrapped(position: np.ndarray, lower, upper, periodic_axes) -> np.ndarray:
    """Positions brought into the cell on the periodic axes (outputs, porosity, ownership)."""
    length = np.asarray(upper, dtype=np.float64) - np.asarray(lower, dtype=np.float64)
    return position + wrap_images(position, lower, upper, periodic_axes) * length


def cell_stress(sums: np.ndarray, stress_resolution: float, volume: float) -> np.ndarray:
    """The cell stress tensor [Pa] (3 x 3, compression positive) from the reduced sums."""
    return (sums[0:6] * (stress_resolution / volume))[TENSOR_INDEX]


def restored_sums(values) -> np.ndarray:
    """Cell sums from a checkpoint: CELL_SUM_SIZE of them since version 6; version 5 stored
    16, the kinetic part apart in 10-15, which is folded into 0-5 here."""
    sums = np.array(values, dtype=np.int64)
    if len(sums) == 16:
        sums = np.concatenate([sums[0:6] + sums[10:16], sums[6:10]])
    return sums


def cell_stiffness(sums: np.ndarray, stiffness_resolution: float, volume: float) -> np.ndarray:
    """K_i = dsigma_ii / deps_ii per axis [Pa] from the reduced sums."""
    return sums[6:9] * (stiffness_resolution / volume)


def servo_inputs(sums: np.ndarray, stress_resolution: float, stiffness_resolution: float,
                 volume: float, lengths: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cell as six walls for warpdem/walls/servo.py, from the reduced sums of a cell of
    ``volume`` [m^3] and the current ``lengths`` [m]: per face the force sigma_ii A_i [N], the
    stiffness 2 K_i A_i / L_i [N/m] (each face takes half of a length change) and the number of
    touching pairs; sigma_ii and K_i as ``cell_stress`` and ``cell_stiffness`` give them, to the
    bit. (Plain floats: a step calls this twice, and numpy's per-call cost on three numbers was
    most of it.)"""
    lx, ly, lz = lengths.tolist()
    areas = face_areas(lx, ly, lz)
    values = sums.tolist()
    stress_unit = stress_resolution / volume
    stiffness_unit = stiffness_resolution / volume
    force = [values[axis] * stress_unit * areas[axis] for axis in range(3)]
    stiff = [2.0 * (values[6 + axis] * stiffness_unit) * areas[axis] / (lx, ly, lz)[axis]
             for axis in range(3)]
    return (np.array([force[0], force[0], force[1], force[1], force[2], force[2]]),
            np.array([stiff[0], stiff[0], stiff[1], stiff[1], stiff[2], stiff[2]]),
            np.full(6, values[9], dtype=np.int64))
