"""The periodic cell (warpdem/cell.py, docs/periodic.md) against closed forms."""

import subprocess
import sys

import numpy as np
import pytest

from helpers import scene, without_native
from warpdem.cell import SAME_IMAGE, restored_sums
from warpdem.diagnostics import touching_pairs
from warpdem.walls.servo import AxisControl

Y = 1.0e8
R = 1.0e-3
L = 10.0e-3
CELL = {"lower": [-L / 2] * 3, "upper": [L / 2] * 3, "boundary": "periodic"}


def kn(r1, r2, young=Y):
    # paper eq. 4: k_n = 2 Y R1 R2 / (R1 + R2)
    return 2.0 * young * r1 * r2 / (r1 + r2)


def test_a_pair_through_a_face_gives_the_contact_stress_of_its_closed_form():
    """Two spheres touching through the x faces: equal and opposite forces k_n u pushing them
    apart through the face, and sigma_xx = F_n |d| / V, all other components zero."""
    u = 2.0e-6
    xa, xb = L / 2 - R + u / 2, -L / 2 + R - u / 2  # 2R - u apart through the face
    sim = scene([[xa, 0, 0], [xb, 0, 0]], [R, R], **CELL)
    sim.rebuild()
    sim.compute_forces()
    f = sim.owned("force")
    force = kn(R, R) * u  # eq. 1 with eq. 4
    # the overlap R1 + R2 - |d| loses ~1e-16 R / u ~ 1e-13 relative
    assert f[0, 0] == pytest.approx(-force, rel=1e-9)
    assert f[1, 0] == pytest.approx(force, rel=1e-9)
    # Love-Weber: sigma = (1/V) f (x) d; the fixed-point unit is 2^-40 of a typical f |d|
    expected = np.zeros((3, 3))
    expected[0, 0] = force * (2 * R - u) / L**3
    assert np.allclose(sim.boundary.stress, expected, rtol=1e-9, atol=1e-9 * expected[0, 0])
    # the servo sees it as six walls: sigma_xx A on both x faces
    assert sim.walls.stresses(sim.boundary.face_force)[:2] == pytest.approx([expected[0, 0]] * 2)


def test_the_same_pair_across_a_face_and_inside_the_cell_evolves_alike():
    """A sliding, rolling pair placed across the x faces, b crossing the y faces as it slides,
    and the same pair inside the cell: the same forces and history after 80 steps with a
    rebuild (a re-wrap of b's image) half-way; the relative difference is the rounding of
    positions offset by L (~1e-16 L / u ~ 1e-12)."""
    u = 2.0e-6
    common = dict(friction_angle_deg=30.0, stiffness_ratio=0.5, rolling_stiffness=0.5)
    velocities = [[0, 0, 0], [0, 0.02, 0.01]]
    spins = [[0, 0, 5.0], [0, 0, 0]]
    y = L / 2 - 2.0e-8  # b reaches the y face after about 20 steps, before the pair opens
    inside = scene([[-R, y - L / 2, 0], [R - u, y - L / 2, 0]], [R, R], velocities=velocities,
                   angular_velocities=spins, **CELL, **common)
    across = scene([[L / 2 - R, y, 0], [-L / 2 + R - u, y, 0]], [R, R], velocities=velocities,
                   angular_velocities=spins, **CELL, **common)
    for sim in (inside, across):
        sim.step(40)
        sim.rebuild()
        sim.step(40)
    assert across.owned("position")[1, 1] > L / 2  # b went through the y face
    assert across.particles.host("image")[1, 1] == -1  # and was re-wrapped at the rebuild
    assert_same_pair(inside, across)


def assert_same_pair(inside, across) -> None:
    """The pair of ``inside`` and that of ``across`` carry the same forces and shear history
    (non-zero) to 1e-9, the rounding of positions offset by a cell edge."""
    fa, fb = inside.owned("force"), across.owned("force")
    assert np.linalg.norm(fa[0]) > 0
    assert np.allclose(fa, fb, rtol=1e-9, atol=1e-9 * np.abs(fa).max())
    ha = inside.neighbor.history("shear")[0, 0]
    hb = across.neighbor.history("shear")[0, 0]
    assert np.linalg.norm(ha) > 0
    assert np.allclose(ha, hb, rtol=1e-9, atol=1e-9 * np.linalg.norm(ha))


def test_an_affine_deformation_of_a_lattice_gives_the_prescribed_strain():
    """Spheres on a lattice, not touching, at rest, in a cell compressed on z at a true strain
    rate with no ramp: after N steps L_z = L_0 exp(-rate N dt), every sphere keeps its
    fractional position, and the velocities stay exactly zero."""
    grid = np.arange(4) * (L / 4) - L / 2 + L / 8
    points = np.array([[x, y, z] for x in grid for y in grid for z in grid])
    sim = scene(points, np.full(len(points), R / 4), **CELL)
    rate, steps = 2.0e4, 500
    sim.walls.set_strain_rate(2, rate)
    start = (sim.owned("position") - sim.walls.lower) / sim.walls.lengths
    sim.step(steps)
    assert sim.walls.control[2] == AxisControl.STRAIN_RATE
    lz = sim.walls.lengths[2]
    assert np.log(lz / L) == pytest.approx(-rate * steps * sim.dt, rel=1e-12)
    now = (sim.owned("position") - sim.walls.lower) / sim.walls.lengths
    # each step remaps x -> lower' + (x - lower) L' / L: the fraction keeps to rounding
    assert np.abs(now - start).max() < 1e-13
    assert np.abs(sim.owned("velocity")).max() == 0.0
    # the deformation rate the contacts see: d ln L / dt of the last step
    assert sim.boundary.rate[2] == pytest.approx(np.expm1(-rate * sim.dt) / sim.dt, rel=1e-9)


def test_a_cell_shorter_than_two_halos_is_refused():
    """A periodic cell shorter than twice the halo (2 R_max + skin) raises the decomposition
    error: a sphere would meet two images of one neighbour."""
    from warpdem.parallel.domain import DecompositionError

    short = {"lower": [-1.5 * R] * 3, "upper": [1.5 * R] * 3, "boundary": "periodic"}
    sim = scene([[0, 0, 0]], [R], **short)
    with pytest.raises(DecompositionError, match="shorter than twice the halo"):
        sim.rebuild()


@pytest.mark.parametrize("assignment, fragment", [
    ('sample.boundary="box"', "sample.boundary = 'box': must be 'walls' or 'periodic'"),
    ('sample.packing_file="x.txt"', "sample.packing_file = 'x.txt': file not found"),
    ("servo.max_velocity=0.0", "servo.max_velocity = 0.0: must be a positive speed"),
])
def test_bad_periodic_settings_exit_2_with_one_line(tmp_path, assignment, fragment):
    """Refuse bad periodic settings before anything runs: exit 2, one line, no directory."""
    out = tmp_path / "out"
    result = subprocess.run(
        [sys.executable, "-m", "warpdem", "triax", "--preset", "tiny", "--set",
         'sample.boundary="periodic"', "--set", assignment, "--output-dir", str(out)],
        capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr[-2000:]
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and fragment in lines[0], result.stderr
    assert not out.exists()


def test_vtu_frames_of_a_periodic_cell_draw_the_cell_and_short_chains(tmp_path):
    """A periodic tiny run writes cell.pvd (no walls.pvd), particles inside the cell, and every
    contact line no longer than the two radii (a contact through a face runs to the image)."""
    import meshio

    result = subprocess.run(
        [sys.executable, "-m", "warpdem", "triax", "--preset", "tiny", "--set",
         'sample.boundary="periodic"', "--set", "test.axial_strain=0.005", "--set",
         "output.vtk_interval=100000", "--output-dir", str(tmp_path)],
        capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    vtk = tmp_path / "vtk"
    assert (vtk / "cell.pvd").exists() and not (vtk / "walls.pvd").exists()
    last = sorted(vtk.glob("contacts_*_0000.vtu"))[-1]
    frame = last.name.split("_")[1]
    cell = meshio.read(vtk / f"cell_{frame}.vtu").points
    lower, upper = cell.min(axis=0), cell.max(axis=0)
    particles = meshio.read(vtk / f"particles_{frame}_0000.vtu")
    r_max = particles.point_data["radius"].max()
    assert np.all(particles.points >= lower) and np.all(particles.points < upper)
    net = meshio.read(last)
    ends = net.points[net.cells_dict["line"]]
    length = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1)
    assert len(length) > 100 and length.max() < 2.0 * r_max
    # some chains cross a face: their far end lies outside the cell
    outside = np.any((ends[:, 1] < lower) | (ends[:, 1] > upper), axis=1)
    assert outside.any()


def love_weber(sim) -> np.ndarray:
    """(1/V) sum over touching pairs of the symmetric part of f_b (x) d, pair by pair
    (warpdem/diagnostics.py's touching pairs: each pair's force from the law, its branch
    vector to the partner's image)."""
    pairs = touching_pairs(sim)
    moment = pairs["force"][:, :, None] * pairs["branch"][:, None, :]
    return 0.5 * (moment.sum(axis=0) + moment.sum(axis=0).T) / float(np.prod(sim.walls.lengths))


def jittered_lattice(seed: int):
    """A 5 x 5 x 5 lattice packed through every face, jittered (positions, radii)."""
    rng = np.random.default_rng(seed)
    n = 5
    spacing = L / n
    grid = (np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
            + 0.5) * spacing - L / 2
    positions = grid + rng.normal(0.0, 0.02 * spacing, grid.shape)
    return positions, 0.5 * spacing * rng.uniform(1.01, 1.06, len(positions))


def test_the_cell_stress_sums_equal_the_pair_by_pair_contact_stress():
    """The cell sums take the contact stress as sum F_i (x) (x_i - c) over spheres plus
    f_b (x) (k_b - k_a) L over the pairs through a face (warpdem/cell.py); on a jittered
    lattice packed through every face, with some spheres stored one cell length away
    (unwrapped, k != 0 on owned rows), that equals the pair-by-pair sum of f_b (x) d. Forces
    alone (``compute_forces``) and after one step (contacts at the step's start plus the
    kinetic m v (x) v); the fixed-point unit is 2^-40 of a typical f |d|, the float sums
    round at 1e-16 of |F_i| L: 1e-9 of the stress is far above both."""
    positions, radii = jittered_lattice(3)
    rng = np.random.default_rng(30)
    moved = rng.random(len(positions)) < 0.2
    positions[moved] += L * rng.choice([-1.0, 1.0], size=(moved.sum(), 3))
    sim = scene(positions, radii, **CELL, friction_angle_deg=30.0, stiffness_ratio=0.5)
    sim.rebuild()
    sim.compute_forces()
    expected = love_weber(sim)
    assert np.count_nonzero(np.diag(expected)) == 3
    scale = np.abs(expected).max()
    assert np.allclose(sim.boundary.stress, expected, rtol=0.0, atol=1e-9 * scale)
    sim.boundary.shear_stress = True
    sim.step(1)
    v = sim.owned("velocity")
    kinetic = (sim.owned("mass")[:, None, None] * v[:, :, None] * v[:, None, :]).sum(axis=0)
    assert np.abs(kinetic).max() > 0.0
    total = expected + kinetic / float(np.prod(sim.walls.lengths))
    assert np.allclose(sim.boundary.stress, total, rtol=0.0, atol=1e-9 * scale)


@pytest.mark.parametrize("sheared", [False, True])
@pytest.mark.parametrize("law", [{}, {"contact_law": "hertz_mindlin", "shear_modulus": 4.0e7,
                                      "poisson_ratio": 0.25}])
def test_native_walk_in_a_cell_gives_the_warp_walk_bits(law, sheared):
    """Each spring law's native walk (warpdem/contact/spring_walk.py) and the Warp scatter
    kernel, each stepping the same jittered lattice packed through every face, some spheres
    stored a cell length away, while the cell shortens at a set rate (the affine velocity
    D d) and sums its off-diagonal stress: positions, velocities, spins, every pair's history
    and the cell's fixed-point sums (the face moments f_b (x) (k_b - k_a) L among them) bit
    for bit at every 10th step; on the steps that take the stiffness sums (a row's terms summed
    before rounding) the native walk and its row pass against the rows' Warp kernel. Also in
    a sheared cell, tilted on all three components and shearing in xz and yz (the tilted
    offsets H k and the off-diagonal affine velocity)."""
    positions, radii = jittered_lattice(5)
    rng = np.random.default_rng(50)
    moved = rng.random(len(positions)) < 0.2
    positions[moved] += L * rng.choice([-1.0, 1.0], size=(moved.sum(), 3))
    velocities = rng.uniform(-0.05, 0.05, positions.shape)
    spins = rng.uniform(-50.0, 50.0, positions.shape)
    cell = CELL | ({"boundary": "sheared", "tilt": [0.1 * L, 0.2 * L, -0.1 * L]}
                   if sheared else {})
    sims = [scene(positions, radii, **cell, velocities=velocities, angular_velocities=spins,
                  friction_angle_deg=30.0, stiffness_ratio=0.5, rolling_stiffness=0.3,
                  rolling_plastic_coefficient=0.05, twisting_stiffness=0.2, **law)
            for _ in range(2)]
    native, warp = sims
    without_native(warp, "scatter_native")
    for sim in sims:
        sim.boundary.shear_stress = True
        sim.walls.set_strain_rate(2, 20.0)  # compression positive: the cell shortens
        if sheared:
            sim.walls.set_shear(1, AxisControl.STRAIN_RATE, 30.0)
            sim.walls.set_shear(2, AxisControl.STRAIN_RATE, -20.0)
    face_pairs = 0
    for block in range(20):
        for sim in sims:
            sim.step(10)
        launches = [sim._record()["forces_stiffness"].launches[0].kernel for sim in sims]
        assert launches == [native._kernel_sets["forces_stiffness"].scatter_native,
                            warp._kernel_sets["forces_stiffness"].scatter_rows]
        assert native._record()["forces"].launches[0].kernel is native.kernels.scatter_native
        assert warp._record()["forces"].launches[0].kernel is warp.kernels.scatter
        for name in ("position", "velocity", "angular_velocity"):
            a, b = (sim.owned(name) for sim in sims)
            assert np.array_equal(a.view(np.uint64), b.view(np.uint64)), (block, name)
        assert np.array_equal(native.boundary.stiffness, warp.boundary.stiffness), block
        used = native.neighbor.current.used
        a, b = (sim.neighbor.current.history.numpy()[:used] for sim in sims)
        assert np.array_equal(a.view(np.uint64), b.view(np.uint64)), (block, "history")
        assert np.array_equal(native.boundary.sums, warp.boundary.sums), (block, "cell sums")
        touching = np.abs(a[:, 7]) > 0
        face_pairs += np.count_nonzero(
            touching & (native.neighbor.entry_image.numpy()[:used] != int(SAME_IMAGE)))
    assert native.boundary.rate[2] < 0.0 and face_pairs > 1000


def test_steps_take_the_stiffness_every_fifth_step_and_the_shear_stress_where_asked():
    """The cell's stiffness sums are taken at steps 0, 5, 10, ... (warpdem/cell.py,
    CELL_STIFFNESS_INTERVAL) and held in between; the off-diagonal stress only with
    ``cell_shear_stress`` (NaN otherwise). Neither changes a bit of the motion or of the
    diagonal stress."""
    positions, radii = jittered_lattice(4)
    runs = []
    for shear in (False, True):
        sim = scene(positions, radii, **CELL, friction_angle_deg=30.0, stiffness_ratio=0.5)
        sim.boundary.shear_stress = shear
        stiffness, diagonal, off_diagonal = [], [], []
        for _ in range(12):
            sim.step(1)
            stiffness.append(sim.boundary.stiffness.copy())
            diagonal.append(np.diag(sim.boundary.stress).copy())
            off_diagonal.append(sim.boundary.stress[0, 1])
        runs.append((np.array(stiffness), np.array(diagonal), np.array(off_diagonal),
                     sim.owned("position")))
    (stiffness, diagonal, off_diagonal, position), shear_run = runs
    assert np.isnan(off_diagonal).all() and np.isfinite(shear_run[2]).all()
    assert np.array_equal(diagonal, shear_run[1]) and np.array_equal(position, shear_run[3])
    assert np.array_equal(stiffness, shear_run[0])
    # row k: after the step counted k from 0; a new value at 0, 5 and 10 only
    assert (stiffness > 0.0).all()
    changed = [k for k in range(1, 12) if not np.array_equal(stiffness[k], stiffness[k - 1])]
    assert changed == [5, 10]


def test_cell_sums_of_a_version_5_checkpoint_fold_their_kinetic_part():
    """Version 5 checkpoints stored 16 cell sums (kinetic m v (x) v apart in 10-15); they
    restore as the 10 sums of today (warpdem/cell.py), kinetic folded into the stress."""
    old = np.arange(16, dtype=np.int64) * 1000
    sums = restored_sums(old.tolist())
    assert sums.tolist() == [10000, 12000, 14000, 16000, 18000, 20000, 6000, 7000, 8000, 9000]
    assert restored_sums(sums.tolist()).tolist() == sums.tolist()
