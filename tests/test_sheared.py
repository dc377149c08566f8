"""The sheared periodic cell (warpdem/cell.py CellFrame, warpdem/boundary.py ShearedCell,
docs/periodic.md "The sheared cell") against closed forms, and its test modes' bad input."""

import subprocess
import sys

import numpy as np
import pytest

from helpers import scene
from test_periodic import CELL as ORTHOGONAL_CELL
from test_periodic import L, R, assert_same_pair, kn
from warpdem.analysis import simple_shear_values
from warpdem.cell import CellFrame, flipped_tilt
from warpdem.config import load_config
from warpdem.walls.servo import AxisControl

CELL = ORTHOGONAL_CELL | {"boundary": "sheared"}


def frame_of(sim) -> CellFrame:
    return CellFrame(sim.walls.lower, sim.walls.lengths, sim.walls.tilt)


def test_the_frame_maps_images_and_reference_coordinates_of_a_tilted_cell():
    """H has the edges a = (L_x, 0, 0), b = (xy, L_y, 0), c = (xz, yz, L_z); the heights are
    V over the areas of the faces (V / |b x c|, V / |c x a|, L_z); an image x + H k has the
    fractional coordinates s + k; reference coordinates move by h k; flipping a tilt past
    half its edge gives the same lattice of images (H' = H M, M integer, det 1)."""
    tilt = np.array([0.2, 0.45, -0.3]) * L
    frame = CellFrame([-L / 2] * 3, [L, 1.1 * L, 0.9 * L], tilt)
    a, b, c = frame.matrix.T
    volume = L * 1.1 * L * 0.9 * L
    assert np.linalg.det(frame.matrix) == pytest.approx(volume, rel=1e-14)
    assert frame.heights == pytest.approx([volume / np.linalg.norm(np.cross(b, c)),
                                           volume / np.linalg.norm(np.cross(c, a)), 0.9 * L],
                                          rel=1e-14)
    rng = np.random.default_rng(1)
    x = rng.uniform(-2 * L, 2 * L, (50, 3))
    k = rng.integers(-2, 3, (50, 3))
    assert np.allclose(frame.fractional(x + frame.offset(k)), frame.fractional(x) + k,
                       atol=1e-12)
    assert np.allclose(frame.reference(x, k), frame.reference(x) + frame.heights * k,
                       atol=1e-15)
    inside = frame.fractional(frame.wrapped(x))
    assert inside.min() >= -1e-12 and inside.max() < 1 + 1e-12
    flipped = flipped_tilt(frame.lengths, [0.2 * L, 0.7 * L, -0.6 * L])
    assert np.all(np.abs(flipped) <= 0.5 * frame.lengths[[0, 0, 1]] + 1e-15)
    other = CellFrame(frame.lower, frame.lengths, flipped)
    change = np.linalg.solve(CellFrame(frame.lower, frame.lengths,
                                       [0.2 * L, 0.7 * L, -0.6 * L]).matrix, other.matrix)
    assert np.allclose(change, np.rint(change), atol=1e-12)
    assert np.linalg.det(np.rint(change)) == pytest.approx(1.0)


def test_an_affine_simple_shear_of_a_lattice_follows_the_cell_matrix():
    """Spheres on a lattice, not touching, at rest, in a cell sheared in xz at a rate with no
    ramp: after N steps gamma = rate N dt, every sphere keeps its fractional coordinates
    H^-1 (x - c) to 1e-12, the velocities stay exactly zero, and the contacts would see the
    velocity gradient L_xz = rate."""
    grid = np.arange(4) * (L / 4) - L / 2 + L / 8
    points = np.array([[x, y, z] for x in grid for y in grid for z in grid])
    sim = scene(points, np.full(len(points), R / 4), **CELL)
    rate, steps = 2.0e3, 500
    sim.walls.set_shear(1, AxisControl.STRAIN_RATE, rate)
    start = frame_of(sim).fractional(sim.owned("position"))
    sim.step(steps)
    assert sim.walls.shear_strain[1] == pytest.approx(rate * steps * sim.dt, rel=1e-12)
    assert sim.walls.shear_strain[[0, 2]].tolist() == [0.0, 0.0]
    now = frame_of(sim).fractional(sim.owned("position"))
    assert np.abs(now - start).max() < 1e-12
    assert np.abs(sim.owned("velocity")).max() == 0.0
    assert sim.boundary.shear_rate[1] == pytest.approx(rate, rel=1e-9)


def test_the_same_pair_across_a_tilted_face_and_inside_the_cell_evolves_alike():
    """A sliding, rolling pair placed across the tilted z faces (b stored as the image of a +
    d moved down by the edge c = (xz, 0, L_z)) and the same pair inside the cell, while the
    cell shears in xz: the same forces and history after 80 steps with a rebuild half-way;
    the difference is the rounding of positions offset by an edge (~1e-16 L / u ~ 1e-12)."""
    u = 2.0e-6
    common = dict(friction_angle_deg=30.0, stiffness_ratio=0.5, rolling_stiffness=0.5)
    velocities = [[0, 0, 0], [0.01, 0.02, 0.0]]
    spins = [[0, 5.0, 0], [0, 0, 0]]
    tilt = [0.0, 0.3 * L, 0.0]
    d = (2 * R - u) * np.array([0.6, 0.0, 0.8])
    a_in = np.array([0.0, 0.0, -R])
    a_across = np.array([0.1 * L, 0.0, L / 2 - 0.9 * R])
    edge = np.array([tilt[1], 0.0, L])
    inside = scene([a_in, a_in + d], [R, R], velocities=velocities, angular_velocities=spins,
                   tilt=tilt, **CELL, **common)
    across = scene([a_across, a_across + d - edge], [R, R], velocities=velocities,
                   angular_velocities=spins, tilt=tilt, **CELL, **common)
    for sim in (inside, across):
        sim.walls.set_shear(1, AxisControl.STRAIN_RATE, 50.0)
        sim.step(40)
        sim.rebuild()
        sim.step(40)
    assert across.walls.tilt[1] > 0.3 * L
    assert_same_pair(inside, across)


def tilted_lattice(seed: int, tilt):
    """A 5 x 5 x 5 lattice of touching spheres in the fractional coordinates of a tilted cell
    (jittered; positions, radii): every sphere touches partners through the tilted faces."""
    rng = np.random.default_rng(seed)
    n = 5
    frame = CellFrame([-L / 2] * 3, [L] * 3, tilt)
    s = (np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
         + 0.5) / n
    positions = frame.lower + s @ frame.matrix.T + rng.normal(0.0, 0.02 * L / n, s.shape)
    return positions, 0.5 * (L / n) * rng.uniform(1.01, 1.06, len(positions))


def test_the_stress_of_a_sheared_lattice_is_its_pair_by_pair_closed_form():
    """Frictionless spheres on a jittered lattice in a cell tilted on all three components:
    the cell's full stress tensor equals (1/V) sum f_b (x) d over the touching pairs, each
    pair's d the minimum image H (s - round(s)) of its fractional difference s and f_b =
    k_n u d / |d| (paper eqs. 1, 4), summed here in numpy; tau = -sigma off the diagonal. The
    fixed-point unit is 2^-40 of a typical f |d|: 1e-9 of the stress is far above it."""
    tilt = [0.1 * L, -0.2 * L, 0.15 * L]
    positions, radii = tilted_lattice(2, tilt)
    sim = scene(positions, radii, tilt=tilt, **CELL)
    sim.rebuild()
    sim.compute_forces()
    frame = frame_of(sim)
    expected = np.zeros((3, 3))
    touching = 0
    for i in range(len(radii)):
        d = positions[i + 1:] - positions[i]
        s = d @ frame.inverse.T
        d = (s - np.rint(s)) @ frame.matrix.T
        distance = np.linalg.norm(d, axis=1)
        u = radii[i] + radii[i + 1:] - distance
        on = u > 0
        touching += on.sum()
        f = (kn(radii[i], radii[i + 1:][on]) * u[on] / distance[on])[:, None] * d[on]
        expected += (f[:, :, None] * d[on][:, None, :]).sum(axis=0)
    expected /= L**3
    assert touching > 200
    assert np.all(np.abs(expected[~np.eye(3, dtype=bool)]) > 1e-3 * expected[0, 0])
    scale = np.abs(expected).max()
    assert np.allclose(sim.boundary.stress, expected, rtol=0.0, atol=1e-9 * scale)
    assert np.allclose(sim.boundary.shear_stresses(),
                       -expected[[0, 0, 1], [1, 2, 2]], rtol=0.0, atol=1e-9 * scale)


def test_a_flip_past_half_an_edge_keeps_the_forces():
    """A cell tilted to xz = 0.7 L is flipped at its first build to xz = -0.3 L (the same
    lattice of images; the servo keeps the physical tilt, so gamma = 0.7): the contact forces
    and the stress are those of the cell built at -0.3 L from the start, to the rounding of
    the flipped tilt."""
    positions, radii = tilted_lattice(4, [0.0, 0.7 * L, 0.0])
    sims = [scene(positions, radii, tilt=[0.0, t, 0.0], **CELL) for t in (0.7 * L, -0.3 * L)]
    for sim in sims:
        sim.rebuild()
        sim.compute_forces()
    flipped, built = sims
    assert flipped.boundary.flips == 1 and built.boundary.flips == 0
    assert flipped.boundary.tilt()[1] == pytest.approx(-0.3 * L, rel=1e-12)
    assert flipped.walls.shear_strain[1] == pytest.approx(0.7)
    assert flipped.boundary.lattice.tolist() == [0, -1, 0]
    f = built.owned("force")
    assert np.abs(f).max() > 0
    assert np.allclose(flipped.owned("force"), f, rtol=0.0, atol=1e-9 * np.abs(f).max())
    scale = np.abs(built.boundary.stress).max()
    assert np.allclose(flipped.boundary.stress, built.boundary.stress, rtol=0.0,
                       atol=1e-9 * scale)


def test_simple_shear_values_of_a_series_with_known_answers():
    """A drained simple shear with tau = G gamma up to gamma = 0.002, then a plateau at
    tau / sigma_v = 0.6 and a dilation d eps_v / d gamma = -0.25: G, atan(0.6) and
    atan(0.25); an undrained cyclic series whose r_u reaches 0.95 in cycle 2 and whose
    double amplitude (0.02, 0.04, 0.06, 0.08) passes 7.5 % in cycle 4: both cycles
    reported."""
    gamma = np.linspace(0.0, 0.1, 1001)
    tau = np.minimum(30e6 * gamma, 60e3)
    ev = np.where(gamma > 0.01, -0.25 * (gamma - 0.01), 0.0)
    c = {"shear_strain": gamma, "shear_stress": tau, "axial_stress": np.full_like(gamma, 1e5),
         "volumetric_strain": ev, "stage": np.zeros(len(gamma), int)}
    test = load_config(preset="tiny", assignments=["sample.boundary='periodic'",
                                                   "test.mode='simple_shear'"]).test
    out = simple_shear_values(c, test)
    assert out["shear_modulus"] == pytest.approx(30e6, rel=1e-9)
    assert out["peak_friction_angle_deg"] == pytest.approx(np.degrees(np.arctan(0.6)))
    assert out["dilatancy_angle_deg"] == pytest.approx(np.degrees(np.arctan(0.25)), rel=1e-6)
    # cycles: stage 0 up to +a, then (down, up) per cycle, amplitudes and r_u growing
    amplitude = [0.01, 0.01, 0.02, 0.03, 0.04]  # cycle k's half amplitude after stage 0
    ru_end = [0.3, 0.6, 0.96, 0.97, 0.98]
    g, s, ru, stage = [0.0], [0.0], [0.0], [0]
    for k in range(9):
        a = amplitude[(k + 1) // 2]
        target = a if k % 2 == 0 else -a
        for t in np.linspace(0, 1, 11)[1:]:
            g.append(g[-1] + (target - g[-1]) * t)
            s.append(np.sign(target) * 1e4)
            ru.append(ru_end[(k + 1) // 2] * t + ru[-1] * (1 - t))
            stage.append(k)
    ru = np.array(ru)
    c = {"shear_strain": np.array(g), "shear_stress": np.array(s),
         "axial_stress": 1e5 * (1.0 - ru), "volumetric_strain": np.zeros(len(g)),
         "stage": np.array(stage)}
    test = load_config(preset="tiny", assignments=[
        "sample.boundary='periodic'", "test.mode='cyclic_simple_shear'",
        "test.drainage='undrained'", "test.cyclic_control='stress'",
        "test.cyclic_stress_ratio=0.1", "test.cycles=4"]).test
    out = simple_shear_values(c, test)
    assert out["liquefaction_cycle_pore_pressure"] == 2
    assert out["liquefaction_cycle_strain"] == 4
    assert [row["double_amplitude_strain"] for row in out["cycles"][:2]] == pytest.approx(
        [0.02, 0.04])


@pytest.mark.parametrize("assignments, fragment", [
    (["test.mode='simple_shear'"], "need sample.boundary = 'periodic'"),
    (["test.mode='stages'", "test.stages=['x=fixed y=fixed z=fixed xz=rate:1 "
      "until=steps:10']"], "need sample.boundary = 'periodic'"),
    (["sample.boundary='periodic'", "test.mode='cyclic_simple_shear'",
      "test.cyclic_control='stress'", "test.cyclic_stress_ratio=1.2"], "cyclic_stress_ratio"),
    (["sample.boundary='periodic'", "test.mode='stages'",
      "test.stages=['x=fixed y=fixed z=fixed xz=rate until=steps:10']"], "needs a value"),
    (["sample.boundary='periodic'", "test.mode='stages'",
      "test.stages=['x=fixed y=fixed z=fixed xz=volume until=steps:10']"], "shear control"),
    (["sample.boundary='periodic'", "test.mode='stages'",
      "test.stages=['x=fixed y=fixed z=stress:1e5 xz=stress:1e4 until=shear_strain:0.1']"],
     "exactly one shear"),
    (["sample.boundary='periodic'", "test.mode='stages'",
      "test.stages=['x=fixed y=fixed z=fixed xz=rate:1 xz=fixed until=steps:10']"],
     "given twice"),
])
def test_bad_shear_settings_exit_2_with_one_line(tmp_path, assignments, fragment):
    command = [sys.executable, "-m", "warpdem", "triax", "--preset", "tiny", "--output-dir",
               str(tmp_path / "out")]
    for text in assignments:
        command += ["--set", text]
    result = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], result.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.integration  # a whole run: left out by run_tests.sh --fast
def test_vtu_frames_of_a_sheared_cell_draw_the_tilted_cell_with_the_spheres_inside(tmp_path):
    """A tiny simple shear to gamma = 0.2 writes cell frames whose corners are c + H s (a
    parallelepiped: the top face shifted by xz in x), the sphere centres inside it (fractional
    coordinates in [0, 1)) and every contact line no longer than two radii."""
    import meshio

    result = subprocess.run(
        [sys.executable, "-m", "warpdem", "triax", "--preset", "tiny", "--set",
         "sample.boundary='periodic'", "--set", "test.mode='simple_shear'", "--set",
         "test.shear_strain=0.2", "--set", "output.vtk_interval=100000", "--output-dir",
         str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    vtk = tmp_path / "vtk"
    last = sorted(vtk.glob("contacts_*_0000.vtu"))[-1]
    frame = last.name.split("_")[1]
    corners = meshio.read(vtk / f"cell_{frame}.vtu").points
    edges = np.array([corners[1] - corners[0], corners[2] - corners[0],
                      corners[4] - corners[0]]).T
    assert edges[1, 0] == 0.0 and edges[2, 0] == 0.0 and edges[2, 1] == 0.0
    # xz / L_z = gamma: 0.2, passed by at most a check interval
    assert edges[0, 2] / edges[2, 2] == pytest.approx(0.2, rel=1e-3)
    particles = meshio.read(vtk / f"particles_{frame}_0000.vtu")
    s = np.linalg.solve(edges, (particles.points - corners[0]).T).T
    assert s.min() >= -1e-12 and s.max() < 1.0 + 1e-12
    net = meshio.read(last)
    ends = net.points[net.cells_dict["line"]]
    length = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1)
    assert len(length) > 100 and length.max() < 2.0 * particles.point_data["radius"].max()
    # VTK's own reader (what ParaView uses) reads the tilted cell as six quads
    from vtk_helpers import load

    cell = load(vtk / f"cell_{frame}.vtu")
    assert cell.GetNumberOfPoints() == 8 and cell.GetNumberOfCells() == 6


@pytest.mark.integration  # whole runs: left out by run_tests.sh --fast
def test_a_periodic_packing_imported_with_its_cell_starts_a_periodic_run(tmp_path):
    """The consolidated tiny cell, imported from its results.h5 and from a text file with its
    '# cell' line, starts a periodic run that consolidates at once (its first row, 100 steps
    in, at 100 kPa with the source's contacts); a cell
    5 % too short overlaps across its faces and a file without a cell line is refused, each
    with exit 2 and one line."""
    from warpdem.io.results import read_results
    from warpdem.packing import write_packing

    def triax(out, *settings):
        return subprocess.run([sys.executable, "-m", "warpdem", "triax", "--preset", "tiny",
                               "--set", "sample.boundary='periodic'", "--set",
                               "test.axial_strain=0.002", *settings, "--output-dir", str(out)],
                              capture_output=True, text=True, timeout=300)

    source = tmp_path / "source"
    assert triax(source).returncode == 0
    series, final, _ = read_results(source / "results.h5")
    lower, upper = series["wall_lower"][-1], series["wall_upper"][-1]
    text = tmp_path / "cell.txt"
    write_packing(text, final["position"], final["radius"], cell=(lower, upper, np.zeros(3)))
    for name, path in (("from_h5", source / "results.h5"), ("from_text", text)):
        result = triax(tmp_path / name, "--set", f"sample.packing_file='{path}'")
        assert result.returncode == 0, result.stderr[-2000:]
        imported, _, _ = read_results(tmp_path / name / "results.h5")
        # the servo holds the packing as it came: 100 kPa after its first 100 steps, the
        # contacts through the faces kept (a cell with a gap would lose them)
        assert imported["mean_stress"][0] == pytest.approx(1e5, rel=0.05)
        assert imported["coordination_number"][0] > 0.9 * series["coordination_number"][-1]
    short = tmp_path / "short.txt"
    write_packing(short, final["position"], final["radius"],
                  cell=(lower, lower + 0.95 * (upper - lower), np.zeros(3)))
    bare = tmp_path / "bare.txt"
    write_packing(bare, final["position"], final["radius"])
    for path, fragment in ((short, "across the cell's faces"), (bare, "no '# cell")):
        result = triax(tmp_path / path.stem, "--set", f"sample.packing_file='{path}'")
        assert result.returncode == 2, result.stderr[-2000:]
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and fragment in lines[0], result.stderr
        assert not (tmp_path / path.stem).exists()


@pytest.mark.integration  # a whole run: left out by run_tests.sh --fast
def test_the_shear_stress_servo_holds_its_goal(tmp_path):
    """A stage ``xz=stress:2e4`` on the tiny cell (the vertical stress held at 100 kPa, the
    lateral lengths fixed): tau_xz from its consolidated value to 20 kPa, held there to 0.5 %
    over the last half of the stage's 4,000 steps, the shear strain it took recorded."""
    from warpdem.io.results import read_results

    result = subprocess.run(
        [sys.executable, "-m", "warpdem", "triax", "--preset", "tiny", "--set",
         "sample.boundary='periodic'", "--set", "test.mode='stages'", "--set",
         "test.stages=['x=fixed y=fixed z=stress:1e5 xz=stress:2e4 until=steps:4000']",
         "--output-dir", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    series, _, _ = read_results(tmp_path / "results.h5")
    shear = series["phase"] == 3
    tau = series["shear_stress"][shear][:, 1]
    late = tau[len(tau) // 2:]
    assert np.all(np.abs(late - 2e4) < 0.005 * 2e4)
    assert series["shear_strain"][shear][-1, 1] > 0.0
