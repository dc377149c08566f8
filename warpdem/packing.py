"""Particle sets: size distributions, the random loose cloud, and packing files.

Every rank calls these with the same arguments and gets the same arrays (one seeded numpy
Generator, no rank-dependent step), so generation does not depend on the rank count.
"""

import math
from pathlib import Path

import numpy as np

from warpdem.config import ConfigError, SampleConfig


def sample_radii(sample: SampleConfig, rng: np.random.Generator) -> np.ndarray:
    """Radii [m] of ``sample.particles`` spheres from the configured size distribution.

    Uniform in [mean (1 - spread), mean (1 + spread)] by default. With ``sample.gradation``
    (diameter, percent passing by mass), diameters are drawn from the mass distribution
    (piecewise linear inverse CDF) and then kept with probability proportional to d^-3, which
    turns mass fractions into number fractions.
    """
    n = sample.particles
    if not sample.gradation:
        low = sample.radius_mean * (1.0 - sample.radius_spread)
        high = sample.radius_mean * (1.0 + sample.radius_spread)
        return rng.uniform(low, high, n)
    table = np.asarray(sample.gradation, dtype=np.float64)
    diameter, passing = table[:, 0], table[:, 1] / 100.0
    keep = np.concatenate([[True], np.diff(passing) > 0])
    diameter, passing = diameter[keep], passing[keep]
    out = np.empty(0)
    d_min = diameter[0]
    while len(out) < n:
        d = np.interp(rng.uniform(passing[0], 1.0, 4 * n), passing, diameter)
        accept = rng.uniform(0.0, 1.0, len(d)) < (d_min / d) ** 3
        out = np.concatenate([out, d[accept]])
    return 0.5 * out[:n]


def box_for(radii: np.ndarray, porosity: float, aspect_ratio: float = 1.0):
    """Box [lower, upper] (centred at 0) whose porosity with these radii is ``porosity``."""
    solid = float(np.sum(4.0 / 3.0 * np.pi * radii**3))
    volume = solid / (1.0 - porosity)
    width = (volume / aspect_ratio) ** (1.0 / 3.0)
    half = 0.5 * np.array([width, width, width * aspect_ratio])
    return -half, half


# the 27 cells around a grid cell, the cell itself included
_NEIGHBOUR_CELLS = [(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)]


def random_cloud(radii: np.ndarray, lower, upper, rng: np.random.Generator,
                 max_tries: int = 2000) -> np.ndarray:
    """Centres [m] of non-overlapping spheres placed at random inside the box.

    Larger spheres are placed first; each is retried until it overlaps no placed sphere and no
    wall. Raises ConfigError when the box is too full to place them. Runs on Python floats
    (the same IEEE operations as numpy on 3-vectors: the candidate lo + (hi - lo) u is what
    ``rng.uniform`` draws, |d|^2 summed x, y, z in turn what numpy's dot gives).
    """
    lower = np.asarray(lower, dtype=np.float64)
    upper = np.asarray(upper, dtype=np.float64)
    n = len(radii)
    cell = 2.0 * float(radii.max())
    dims = np.maximum(1, np.floor((upper - lower) / cell).astype(int)).tolist()
    lx, ly, lz = lower.tolist()
    # grid cell -> (x, y, z, r) of the spheres placed in it
    grid: dict[tuple, list[tuple]] = {}
    centres = np.zeros((n, 3))
    for index in np.argsort(-radii, kind="stable").tolist():
        r = float(radii[index])
        lo, hi = lower + r, upper - r
        if np.any(hi <= lo):
            raise ConfigError(f"sample: a sphere of radius {r:.3g} m does not fit in the box")
        (x0, y0, z0), (sx, sy, sz) = lo.tolist(), (hi - lo).tolist()
        for _ in range(max_tries):
            # rng.uniform(lo, hi), which is lo + (hi - lo) u, without its per-call cost
            u, v, w = rng.random(3).tolist()
            x, y, z = x0 + sx * u, y0 + sy * v, z0 + sz * w
            i = min(int((x - lx) / cell), dims[0] - 1)
            j = min(int((y - ly) / cell), dims[1] - 1)
            k = min(int((z - lz) / cell), dims[2] - 1)
            if not _overlaps_placed(grid, i, j, k, x, y, z, r):
                centres[index] = (x, y, z)
                grid.setdefault((i, j, k), []).append((x, y, z, r))
                break
        else:
            raise ConfigError(
                f"sample.particles = {n}: could not place sphere {index} without overlap after "
                f"{max_tries} tries: raise sample.cloud_porosity")
    return centres


def _overlaps_placed(grid: dict, i: int, j: int, k: int, x: float, y: float, z: float,
                     r: float) -> bool:
    """Whether a sphere at (x, y, z) [m] of radius r [m] in grid cell (i, j, k) overlaps a
    placed sphere of the 27 cells around it."""
    for di, dj, dk in _NEIGHBOUR_CELLS:
        for ox, oy, oz, other_r in grid.get((i + di, j + dj, k + dk), ()):
            dx, dy, dz = ox - x, oy - y, oz - z
            reach = other_r + r
            if dx * dx + dy * dy + dz * dz < reach * reach:
                return True
    return False


def read_packing(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Centres and radii [m] from a text file of 'x y z r' lines (YADE export.text; '#' lines
    ignored) or from the ``final`` group of a warpdem results.h5."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"sample.packing_file = {str(path)!r}: file not found")
    if path.suffix in (".h5", ".hdf5"):
        import h5py

        try:
            with h5py.File(path, "r") as f:
                final = f["final"]
                centres = np.asarray(final["position"], dtype=np.float64)
                radii = np.asarray(final["radius"], dtype=np.float64)
        except (OSError, KeyError) as error:
            raise ConfigError(f"sample.packing_file = {str(path)!r}: not a warpdem results file "
                              f"with a 'final' group ({error})") from None
    else:
        try:
            text_lines = path.read_text().splitlines()
        except UnicodeDecodeError:
            raise ConfigError(f"sample.packing_file = {str(path)!r}: not a text file of "
                              f"'x y z r' lines (nor a .h5 results file)") from None
        except OSError as error:
            raise ConfigError(f"sample.packing_file = {str(path)!r}: unreadable "
                              f"({error.strerror or error})") from None
        rows = []
        columns = None  # (count, line number) of the first sphere line
        for number, line in enumerate(text_lines, 1):
            text = line.strip()
            if not text or text.startswith("#"):
                continue
            parts = text.split()
            columns = columns or (len(parts), number)
            if len(parts) != columns[0]:
                raise ConfigError(f"sample.packing_file = {str(path)!r}: line {number} has "
                                  f"{len(parts)} columns, line {columns[1]} {columns[0]}: "
                                  f"every line must be 'x y z r' with the same columns")
            try:
                values = [float(v) for v in parts[:4]]
            except ValueError:
                values = []
            if len(values) != 4 or not all(math.isfinite(v) for v in values):
                raise ConfigError(f"sample.packing_file = {str(path)!r}: line {number} is not "
                                  f"'x y z r': {text[:60]!r}")
            rows.append(values)
        if not rows:
            raise ConfigError(f"sample.packing_file = {str(path)!r}: no spheres in the file")
        data = np.asarray(rows)
        centres, radii = data[:, :3], data[:, 3]
    if len(radii) < 2 or np.any(radii <= 0):
        raise ConfigError(f"sample.packing_file = {str(path)!r}: needs at least two spheres, "
                          f"all with radius > 0")
    overlap, i, j = worst_overlap(centres, radii)
    if overlap > MAX_IMPORT_OVERLAP:
        raise ConfigError(f"sample.packing_file = {str(path)!r}: spheres {i} and {j} (0-based) "
                          f"overlap by {overlap:.3g} of the smaller radius, more than "
                          f"{MAX_IMPORT_OVERLAP:g}: not a packing")
    return centres, radii


def read_cell(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The periodic cell of a packing file (docs/periodic.md "An imported packing"): lower and
    upper corner [m] and tilts (xy, xz, yz) [m], from a text file's line ``# cell xlo ylo zlo
    xhi yhi zhi [xy xz yz]`` (LAMMPS's box values; the tilts 0 when left out) or, for a
    warpdem results.h5 of a periodic run, its last recorded cell."""
    path = Path(path)
    where = f"sample.packing_file = {str(path)!r}"
    if path.suffix in (".h5", ".hdf5"):
        import h5py
        import tomllib

        with h5py.File(path, "r") as f:
            config = tomllib.loads(f.attrs.get("config", ""))
            if config.get("sample", {}).get("boundary") != "periodic":
                raise ConfigError(f"{where}: not the results of a periodic run (no cell to "
                                  f"start a periodic run in)")
            series = f["series"]
            tilt = (np.asarray(series["cell_tilt"][-1]) if "cell_tilt" in series
                    else np.zeros(3))
            return (np.asarray(series["wall_lower"][-1], dtype=np.float64),
                    np.asarray(series["wall_upper"][-1], dtype=np.float64),
                    np.asarray(tilt, dtype=np.float64))
    for line in path.read_text().splitlines():
        words = line.strip().lstrip("#").split()
        if line.strip().startswith("#") and words[:1] == ["cell"]:
            try:
                values = [float(v) for v in words[1:]]
            except ValueError:
                values = []
            if len(values) not in (6, 9) or not all(math.isfinite(v) for v in values):
                raise ConfigError(f"{where}: '{line.strip()[:60]}' must be '# cell xlo ylo zlo "
                                  f"xhi yhi zhi [xy xz yz]' (numbers) [m]")
            lower, upper = np.array(values[0:3]), np.array(values[3:6])
            if np.any(upper <= lower):
                raise ConfigError(f"{where}: the cell's upper corner must lie above its lower "
                                  f"corner on every axis")
            return lower, upper, np.array(values[6:9] if len(values) == 9 else [0.0] * 3)
    raise ConfigError(f"{where}: no '# cell xlo ylo zlo xhi yhi zhi [xy xz yz]' line: a "
                      f"periodic run needs the packing's cell")


def worst_periodic_overlap(centres: np.ndarray, radii: np.ndarray, frame
                           ) -> tuple[float, int, int]:
    """``worst_overlap`` with the periodic images of the spheres within 2 R_max of a face of
    the cell ``frame`` (warpdem/cell.py ``CellFrame``): the overlaps across the faces count
    too (the pair's indices those of the spheres)."""
    inside = frame.wrapped(centres)
    s = frame.fractional(inside)
    reach = 2.0 * float(radii.max()) / frame.heights
    points, owners = [inside], [np.arange(len(radii))]
    for shift in np.array(np.meshgrid(*[(-1, 0, 1)] * 3, indexing="ij")).reshape(3, -1).T:
        if not shift.any():
            continue
        near = np.all(np.where(shift > 0, s < reach, True) & np.where(shift < 0, s > 1 - reach,
                                                                      True), axis=1)
        points.append(inside[near] + frame.offset(shift))
        owners.append(np.nonzero(near)[0])
    owner = np.concatenate(owners)
    overlap, i, j = worst_overlap(np.concatenate(points), radii[owner])
    return (overlap, int(owner[i]), int(owner[j])) if i >= 0 else (overlap, i, j)


MAX_IMPORT_OVERLAP = 0.05
"""Largest overlap of an imported pair over the smaller radius [-]: a consolidated packing at
500 kPa overlaps by about 1e-3 of a radius; 5 % means the file is not a packing."""


def worst_overlap(centres: np.ndarray, radii: np.ndarray,
                  chunk_pairs: int = 20_000_000) -> tuple[float, int, int]:
    """The largest (R_i + R_j - |x_i - x_j|) / min(R_i, R_j) over touching pairs, with its
    pair (0.0, -1, -1 when none overlap), from a cell grid of side 2 R_max. Stops at the first
    chunk of particles that holds an overlap above MAX_IMPORT_OVERLAP (reporting that chunk's
    worst), so a degenerate file costs little."""
    n = len(radii)
    side = 2.0 * float(radii.max())
    cell = np.floor((centres - centres.min(axis=0)) / side).astype(np.int64)
    dims = cell.max(axis=0) + 3
    key = ((cell[:, 0] + 1) * dims[1] + cell[:, 1] + 1) * dims[2] + cell[:, 2] + 1
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    offsets = np.array([(dx * dims[1] + dy) * dims[2] + dz for dx in (-1, 0, 1)
                        for dy in (-1, 0, 1) for dz in (-1, 0, 1)])
    occupancy = int(np.max(np.unique(sorted_key, return_counts=True)[1]))
    step = max(1, chunk_pairs // (27 * occupancy))
    best, pair = 0.0, (-1, -1)
    for start in range(0, n, step):
        rows = np.arange(start, min(n, start + step))
        near = key[rows][:, None] + offsets[None, :]
        lo = np.searchsorted(sorted_key, near, side="left")
        hi = np.searchsorted(sorted_key, near, side="right")
        slot = np.arange(occupancy)
        index = lo[:, :, None] + slot[None, None, :]
        valid = index < hi[:, :, None]
        other = order[np.where(valid, index, 0)]
        mine = np.broadcast_to(rows[:, None, None], other.shape)
        valid &= other > mine
        gap = np.linalg.norm(centres[other] - centres[mine], axis=-1)
        reach = radii[other] + radii[mine]
        depth = np.where(valid, (reach - gap) / np.minimum(radii[other], radii[mine]), -np.inf)
        k = int(np.argmax(depth))
        if depth.flat[k] > best:
            best, pair = float(depth.flat[k]), (int(mine.flat[k]), int(other.flat[k]))
        if best > MAX_IMPORT_OVERLAP:
            break
    return best, pair[0], pair[1]


def fitted_box(centres: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tightest axis-aligned box around the spheres."""
    return (centres - radii[:, None]).min(axis=0), (centres + radii[:, None]).max(axis=0)


def write_packing(path: str | Path, centres: np.ndarray, radii: np.ndarray,
                  cell: tuple | None = None) -> None:
    """Write 'x y z r' lines (readable by ``read_packing`` and YADE's ymport.text); ``cell``:
    (lower, upper, tilts) [m] of a periodic packing, written as its ``# cell`` line
    (``read_cell``)."""
    with open(path, "w") as f:
        f.write("# x y z r [m], warpdem\n")
        if cell is not None:
            lower, upper, tilt = (np.asarray(v, dtype=np.float64) for v in cell)
            f.write("# cell " + " ".join(repr(float(v)) for v in (*lower, *upper, *tilt))
                    + "\n")
        for x, r in zip(centres, radii):
            f.write(" ".join(repr(float(v)) for v in (*x, r)) + "\n")


MORTON_BITS = 21
"""Bits per axis of the Morton code (3 x 21 = 63 bits: one int64)."""


def morton_order(centres: np.ndarray) -> np.ndarray:
    """Indices that sort ``centres`` along a Morton (Z-order) curve of the bounding box: spheres
    close in space get close indices, so rows in pid order are close in memory. Ties (equal
    codes) keep their input order (a stable sort), so the order is a function of the
    positions alone."""
    low = centres.min(axis=0)
    span = np.maximum(centres.max(axis=0) - low, np.finfo(np.float64).tiny)
    cells = np.minimum(((centres - low) / span * (1 << MORTON_BITS)).astype(np.int64),
                       (1 << MORTON_BITS) - 1)
    code = np.zeros(len(centres), dtype=np.int64)
    for bit in range(MORTON_BITS):
        for axis in range(3):
            code |= ((cells[:, axis] >> bit) & 1) << (3 * bit + axis)
    return np.argsort(code, kind="stable")


def tile_packing(centres: np.ndarray, radii: np.ndarray, lower, lengths, copies: int,
                 mirror: bool = True):
    """``copies`` x ``copies`` x ``copies`` copies of a packing in the box [lower, lower +
    lengths] [m], filling [lower, lower + copies lengths]. ``mirror`` (a sample between
    walls): each copy is the mirror image of its neighbours across the planes where the walls
    were, copy c along an axis holding lower + c L + u for even c and lower + (c + 1) L - u
    for odd c, u = x - lower, so a sphere that touched a wall meets its own image there, at
    twice its wall overlap; translated copies would meet at random offsets and come apart
    under load (docs/performance.md "Tiles"). Without ``mirror`` (a periodic cell, its
    centres inside it) the copies are translated, lower + c L + u: the cell's own images.
    Centres [m] shape (copies^3 N, 3), radii [m] shape (copies^3 N,)."""
    lower = np.asarray(lower, dtype=float)
    lengths = np.asarray(lengths, dtype=float)
    offsets = centres - lower
    index = np.stack(np.meshgrid(*[np.arange(copies)] * 3, indexing="ij"), -1).reshape(-1, 3)
    mirrored = (mirror & (index % 2 == 1))[:, None, :]
    x = lower + np.where(mirrored, (index[:, None, :] + 1) * lengths - offsets[None],
                         index[:, None, :] * lengths + offsets[None])
    return x.reshape(-1, 3), np.tile(radii, len(index))
