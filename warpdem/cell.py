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
  change from L to L', every row is remapped affinely, x <- lower' + (x - lower) L' / L (as
  LAMMPS ``fix deform remap x``); the relative velocity of a pair adds the affine part D d,
  D = (L' / L - 1) / dt per axis (the velocity gradient term of YADE's Cell). So the damping
  acts on the fluctuations only, and a cell at rest on its own lattice has zero velocities.
- Stress (compression positive): sigma = (1/V) (sum over contacts of f_b (x) d + sum over
  spheres of m v (x) v), f_b the force on b. Each pair is counted once, in the owned row of its
  lower-pid sphere; the sums are int64 fixed point (exact and order-free, like the wall sums),
  so the servo is bit-identical on any rank count. The servo reads the cell as six walls with
  force sigma_ii A_i and stiffness 2 K_i A_i / L_i, K_i = (1/V) sum k_n d_i^4 / |d|^2
  (dsigma_ii / deps_ii of an affine strain, k_n = F_n / u the secant normal stiffness).
"""

import numpy as np
import warp as wp

from warpdem.types import Real, Vec3

BOUNDARIES = ("walls", "periodic")

CELL_SUM_SIZE = 16
"""int64 cell sums: 0-5 contact stress sum f (x) d (xx, yy, zz, xy, xz, yz) [N m], 6-8
stiffness sums per axis [N m], 9 touching pairs, 10-15 kinetic m v (x) v [N m]."""
CELL_FIXED_POINT_BITS = 40
TENSOR_PAIRS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
FAR_WALL = 1e30
"""Wall position [m] handed to the force kernels in a periodic cell: no sphere reaches it."""


@wp.struct
class Cell:
    """What the force kernels need of the boundary."""

    periodic: int
    """1: periodic cell (images, affine velocity, stress sums); 0: walls."""
    length: Vec3
    """Cell lengths L [m]."""
    rate: Vec3
    """Deformation rate D per axis [1/s] (positive: the cell lengthens)."""
    stress_resolution: Real
    """Fixed-point unit of the stress sums [N m]."""
    stiffness_resolution: Real
    """Fixed-point unit of the stiffness sums [N m]."""


def cell_struct(periodic: bool, length, rate, stress_resolution: float,
                stiffness_resolution: float) -> Cell:
    cell = Cell()
    cell.periodic = 1 if periodic else 0
    cell.length = Vec3(*[float(v) for v in length])
    cell.rate = Vec3(*[float(v) for v in rate])
    cell.stress_resolution = float(stress_resolution)
    cell.stiffness_resolution = float(stiffness_resolution)
    return cell


@wp.func
def image_shift(image_a: wp.vec3i, image_b: wp.vec3i, length: Vec3) -> Vec3:
    """(k_b - k_a) L [m]: the offset of b's image from b as seen from a."""
    return Vec3(Real(image_b[0] - image_a[0]) * length[0],
                Real(image_b[1] - image_a[1]) * length[1],
                Real(image_b[2] - image_a[2]) * length[2])


@wp.func
def add_fixed(sums: wp.array(dtype=wp.int64), index: int, value: Real, resolution: Real):
    wp.atomic_add(sums, index, wp.int64(wp.round(value / resolution)))


@wp.func
def add_pair_stress(cell: Cell, force_b: Vec3, d: Vec3, normal_force: Real, overlap: Real,
                    sums: wp.array(dtype=wp.int64)):
    """One touching pair's share of the cell sums (see the module notes)."""
    res = cell.stress_resolution
    add_fixed(sums, 0, force_b[0] * d[0], res)
    add_fixed(sums, 1, force_b[1] * d[1], res)
    add_fixed(sums, 2, force_b[2] * d[2], res)
    add_fixed(sums, 3, Real(0.5) * (force_b[0] * d[1] + force_b[1] * d[0]), res)
    add_fixed(sums, 4, Real(0.5) * (force_b[0] * d[2] + force_b[2] * d[0]), res)
    add_fixed(sums, 5, Real(0.5) * (force_b[1] * d[2] + force_b[2] * d[1]), res)
    kn = normal_force / overlap
    length2 = wp.dot(d, d)
    for axis in range(3):
        component2 = d[axis] * d[axis]
        add_fixed(sums, 6 + axis, kn * component2 * component2 / length2,
                  cell.stiffness_resolution)
    wp.atomic_add(sums, 9, wp.int64(1))


@wp.func
def add_kinetic_stress(cell: Cell, m: Real, v: Vec3, sums: wp.array(dtype=wp.int64)):
    """One owned sphere's m v (x) v into sums[10:16] (fixed point, order-free); called by the
    leapfrog kernel (warpdem/integrate/kernels.py) with the new velocity."""
    res = cell.stress_resolution
    add_fixed(sums, 10, m * v[0] * v[0], res)
    add_fixed(sums, 11, m * v[1] * v[1], res)
    add_fixed(sums, 12, m * v[2] * v[2], res)
    add_fixed(sums, 13, m * v[0] * v[1], res)
    add_fixed(sums, 14, m * v[0] * v[2], res)
    add_fixed(sums, 15, m * v[1] * v[2], res)


@wp.kernel(enable_backward=False)
def remap_affine(old_lower: Vec3, new_lower: Vec3, scale: Vec3, owned_count: int,
                 position: wp.array(dtype=Vec3), position_ref: wp.array(dtype=Vec3)):
    """x <- new_lower + (x - old_lower) * scale on every row; the owned rows' build
    references too, so the displacement since the build stays the fluctuation's."""
    i = wp.tid()
    position[i] = new_lower + wp.cw_mul(position[i] - old_lower, scale)
    if i < owned_count:
        position_ref[i] = new_lower + wp.cw_mul(position_ref[i] - old_lower, scale)


@wp.kernel(enable_backward=False)
def image_positions(position: wp.array(dtype=Vec3), image: wp.array(dtype=wp.vec3i),
                    length: Vec3, out: wp.array(dtype=Vec3)):
    """x + k L of every row: where the row lies as an image (binning, ghost selection)."""
    i = wp.tid()
    k = image[i]
    out[i] = position[i] + Vec3(Real(k[0]) * length[0], Real(k[1]) * length[1],
                                Real(k[2]) * length[2])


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
    values = (sums[0:6] + sums[10:16]) * stress_resolution / volume
    tensor = np.zeros((3, 3))
    for value, (i, j) in zip(values, TENSOR_PAIRS):
        tensor[i, j] = tensor[j, i] = value
    return tensor


def cell_stiffness(sums: np.ndarray, stiffness_resolution: float, volume: float) -> np.ndarray:
    """K_i = dsigma_ii / deps_ii per axis [Pa] from the reduced sums."""
    return sums[6:9] * stiffness_resolution / volume


def servo_inputs(stress: np.ndarray, stiffness: np.ndarray, lengths: np.ndarray,
                 areas: np.ndarray, contacts: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cell as six walls for warpdem/walls/servo.py: per face the force sigma_ii A_i [N],
    the stiffness 2 K_i A_i / L_i [N/m] (each face takes half of a length change) and the
    number of touching pairs."""
    force = np.repeat(np.diag(stress) * areas, 2)
    stiff = np.repeat(2.0 * stiffness * areas / lengths, 2)
    return force, stiff, np.full(6, contacts, dtype=np.int64)
