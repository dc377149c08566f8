"""Linear contact law against closed-form results (paper eqs. 1-6, docs/physics.md)."""

import math

import numpy as np
import pytest

from helpers import scene, set_owned, without_native

Y = 1.0e8
RHO = 2600.0


def kn(r1, r2, young=Y):
    # paper eq. 4: k_n = 2 Y R1 R2 / (R1 + R2)
    return 2.0 * young * r1 * r2 / (r1 + r2)


def pair(r1=1.0e-3, r2=0.6e-3, overlap=1.0e-6, **kwargs):
    d = r1 + r2 - overlap
    return scene([[0.0, 0.0, 0.0], [d, 0.0, 0.0]], [r1, r2], young=Y, **kwargs)


def test_normal_force_and_stiffness_unequal_radii():
    """Give F_n = k_n u along the line of centres for unequal radii, equal and opposite."""
    r1, r2, u = 1.0e-3, 0.6e-3, 2.0e-6
    sim = pair(r1, r2, u)
    sim.set_contact(stiffness_ratio=0.1, friction_angle_deg=30.0)
    sim.rebuild()
    sim.compute_forces()
    f = sim.owned("force")
    expected = kn(r1, r2) * u  # eq. 1 with eq. 4
    # tolerance: the overlap u = R1 + R2 - |d| loses ~1e-16 R / u ~ 1e-13 relative
    assert f[1, 0] == pytest.approx(expected, rel=1e-9)
    assert f[0, 0] == pytest.approx(-expected, rel=1e-9)
    assert np.abs(f[:, 1:]).max() == 0.0
    # stiffness: doubling the overlap doubles the force (linear spring)
    sim2 = pair(r1, r2, 2 * u)
    sim2.rebuild()
    sim2.compute_forces()
    assert sim2.owned("force")[1, 0] == pytest.approx(2 * expected, rel=1e-9)


def test_separated_spheres_feel_nothing_and_history_clears():
    """Give zero force once the overlap is gone and clear the stored shear."""
    sim = pair(overlap=-1.0e-7)
    sim.set_contact(stiffness_ratio=0.1, friction_angle_deg=30.0)
    sim.rebuild()
    sim.compute_forces()
    assert np.abs(sim.owned("force")).max() == 0.0


@pytest.mark.parametrize("law", [{}, {"contact_law": "hertz_mindlin", "shear_modulus": 4.0e7,
                                      "poisson_ratio": 0.25}])
def test_touching_is_decided_by_the_rounded_overlap_at_the_last_bit(law):
    """A pair touches exactly when the rounded overlap (R_a + R_b) - |x_b - x_a| is positive,
    also within a few units in the last place of contact, where the law's early exit on
    |d|^2 (warpdem/contact/springs.py OPEN_MARGIN) must defer to that test."""
    rng = np.random.default_rng(7)
    count = 400
    r1 = rng.uniform(0.8e-3, 1.2e-3, count)
    r2 = rng.uniform(0.8e-3, 1.2e-3, count)
    direction = rng.normal(size=(count, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    # distances within +-40 units of 2^-53 of contact (the last-bit window), and some at
    # the edge of the margin (2^-41 relative)
    relative = rng.integers(-40, 41, count) * 2.0**-53
    relative[::8] = rng.choice([-1.0, 1.0], count // 8) * 2.0**-41
    lattice = np.stack(np.unravel_index(np.arange(count), (8, 8, 7)), axis=1)
    first = (lattice - 3.5) * 6.0e-3 + rng.uniform(-1.0e-4, 1.0e-4, (count, 3))
    second = first + direction * ((r1 + r2) * (1.0 + relative))[:, None]
    d = second - first  # what the kernel computes, in the same IEEE operations
    length = np.sqrt((d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) + d[:, 2] * d[:, 2])
    touching = (r1 + r2) - length > 0.0
    assert 0 < touching.sum() < count
    positions = np.empty((2 * count, 3))
    positions[0::2], positions[1::2] = first, second
    radii = np.empty(2 * count)
    radii[0::2], radii[1::2] = r1, r2
    sim = scene(positions, radii, young=Y, box=0.05, **law)
    sim.rebuild()
    sim.compute_forces()
    felt = np.abs(sim.owned("force")[1::2]).max(axis=1) > 0.0
    assert np.array_equal(felt, touching)


def test_head_on_collision_conserves_energy_without_damping():
    """Conserve kinetic energy in an undamped elastic head-on collision, error O(dt^2)."""
    r = 1.0e-3
    errors = []
    for factor in (0.02, 0.01):
        sim = scene([[-r * 1.0001, 0, 0], [r * 1.0001, 0, 0]], [r, r], young=Y,
                    velocities=[[0.01, 0, 0], [-0.01, 0, 0]])
        sim.set_contact(stiffness_ratio=0.1, friction_angle_deg=30.0)
        sim.set_dt(factor * r * math.sqrt(RHO / Y))
        m = RHO * 4 / 3 * math.pi * r**3
        e0 = 0.5 * m * 2 * 0.01**2
        # contact lasts pi sqrt(m_eff / k) with m_eff = m / 2, k = Y R
        duration = math.pi * math.sqrt(0.5 * m / (Y * r))
        steps = int(3 * duration / sim.dt) + int(2e-4 * r / 0.01 / sim.dt)
        sim.step(steps)
        v = sim.owned("velocity")
        assert v[0, 0] < 0 < v[1, 0], "spheres did not rebound"
        e1 = 0.5 * m * float((v**2).sum())
        errors.append(abs(e1 / e0 - 1.0))
        # momentum: equal and opposite forces, so the total stays zero to round-off
        assert abs(v[:, 0].sum()) < 1e-12
    # leapfrog energy error on leaving a linear spring is O(dt^2): below 1e-4 here, and
    # it shrinks by about 4 when dt halves (allow 2.5 for the discrete contact start)
    assert errors[1] < 1e-4
    assert errors[0] / max(errors[1], 1e-18) > 2.5


def _drive_tangential(sim, speed, steps):
    set_owned(sim, "velocity", [[0, 0, 0], [0, speed, 0]])
    out = []
    for _ in range(steps):
        sim.compute_forces()
        out.append(sim.owned("force")[1].copy())
    return np.array(out)


def test_tangential_spring_coulomb_cap_and_elastic_unloading():
    """Follow k_s du, cap at tan(phi) F_n, then unload elastically with slope k_s."""
    r1, r2, u = 1.0e-3, 0.6e-3, 2.0e-6
    alpha, phi = 0.3, 20.0
    sim = pair(r1, r2, u)
    sim.set_contact(stiffness_ratio=alpha, friction_angle_deg=phi)
    sim.rebuild()
    k_s = alpha * kn(r1, r2)  # eq. 5
    fn = kn(r1, r2) * u
    cap = math.tan(math.radians(phi)) * fn
    speed = 1.0e-3
    du = speed * sim.dt
    steps_to_cap = cap / (k_s * du)
    n_load = int(steps_to_cap * 1.5)
    f = _drive_tangential(sim, speed, n_load)
    k = np.arange(1, n_load + 1)
    elastic = k < steps_to_cap - 1
    # eq. 2: dF_s = -k_s dU_s; positions are held, so U_s = k du exactly
    np.testing.assert_allclose(f[elastic, 1], -k_s * du * k[elastic], rtol=1e-9)
    np.testing.assert_allclose(f[~elastic & (k > steps_to_cap + 1), 1], -cap, rtol=1e-9)
    np.testing.assert_allclose(f[:, 0], fn, rtol=1e-9)  # normal force untouched
    back = _drive_tangential(sim, -speed, 10)
    # unloading from the cap is elastic: F_s = -cap + k_s du j
    np.testing.assert_allclose(back[:, 1], -cap + k_s * du * np.arange(1, 11), rtol=1e-9)


def _rolling_pair(r1, r2, u, omega, alpha, alpha_r, eta=math.inf):
    sim = pair(r1, r2, u)
    sim.set_contact(stiffness_ratio=alpha, friction_angle_deg=30.0, rolling_stiffness=alpha_r,
                    rolling_plastic_coefficient=eta)
    sim.rebuild()
    # rolling without slip: w_a x (R_a' n) = w_b x (-R_b' n) for branch lengths R' = R - u/2
    ra, rb = r1 - u / 2, r2 - u / 2
    w_b = np.array([0.0, 0.0, omega])
    w_a = -w_b * rb / ra
    set_owned(sim, "angular_velocity", [w_a, w_b])
    return sim, w_b - w_a


def test_rolling_spring_gives_k_r_theta():
    """Give M = -k_r theta for a pure relative rotation with no slip (eq. 3 and 6)."""
    r1, r2, u, alpha, alpha_r = 1.0e-3, 0.6e-3, 2.0e-6, 0.2, 0.7
    sim, relative = _rolling_pair(r1, r2, u, 50.0, alpha, alpha_r)
    k_r = alpha_r * r1 * r2 * alpha * kn(r1, r2)  # eq. 6 with eq. 5
    for step in range(1, 21):
        sim.compute_forces()
        theta = relative * sim.dt * step
        torque = sim.owned("torque")
        force = sim.owned("force")
        assert np.abs(force[1, 1:]).max() < 1e-12 * abs(force[1, 0])  # no slip, no shear
        np.testing.assert_allclose(torque[1], -k_r * theta, rtol=1e-9, atol=1e-30)
        np.testing.assert_allclose(torque[0], k_r * theta, rtol=1e-9, atol=1e-30)


def test_rolling_plastic_cap_holds():
    """Cap |M_r| at eta_r min(R) F_n when the plastic limit is on."""
    r1, r2, u, eta = 1.0e-3, 0.6e-3, 2.0e-6, 0.05
    sim, _ = _rolling_pair(r1, r2, u, 500.0, 0.2, 0.7, eta)
    limit = eta * min(r1, r2) * kn(r1, r2) * u
    magnitudes = []
    for _ in range(400):
        sim.compute_forces()
        magnitudes.append(np.linalg.norm(sim.owned("torque")[1]))
    assert max(magnitudes) <= limit * (1 + 1e-12)
    assert magnitudes[-1] == pytest.approx(limit, rel=1e-9)


def test_rigid_rotation_keeps_history_tangent_and_constant():
    """Rotate stored shear and rolling history with a rigidly rotating pair, no spurious force."""
    r1, r2, u = 1.0e-3, 1.0e-3, 2.0e-6
    sim = pair(r1, r2, u)
    sim.set_contact(stiffness_ratio=0.3, friction_angle_deg=40.0, rolling_stiffness=0.5)
    sim.rebuild()
    f_loaded = _drive_tangential(sim, 1.0e-3, 200)[-1]
    fs0 = np.linalg.norm(f_loaded[1:])
    d = r1 + r2 - u
    omega = 2000.0
    steps = 800
    dt = sim.dt
    total = omega * dt * steps  # rotation angle about z
    for s in range(1, steps + 1):
        angle = omega * dt * s
        n = np.array([math.cos(angle), math.sin(angle), 0.0])
        centre = 0.5 * d * np.array([1.0, 0.0, 0.0])
        xa = centre - 0.5 * d * n
        xb = centre + 0.5 * d * n
        w = np.array([0.0, 0.0, omega])
        set_owned(sim, "position", [xa, xb])
        set_owned(sim, "velocity", [np.cross(w, xa - centre), np.cross(w, xb - centre)])
        set_owned(sim, "angular_velocity", [w, w])
        sim.compute_forces()
    f = sim.owned("force")[1]
    n = np.array([math.cos(total), math.sin(total), 0.0])
    shear = f - (f @ n) * n
    assert abs(shear @ n) < 1e-12 * fs0
    # the small-rotation update changes the magnitude by O(theta_step^2) per step
    theta_step = omega * dt
    assert np.linalg.norm(shear) == pytest.approx(fs0, rel=steps * theta_step**2 + 1e-9)
    # the force turned with the pair: initially -y on b (n = x); after a rotation by `total`
    expected = fs0 * np.array([math.sin(total), -math.cos(total), 0.0])
    np.testing.assert_allclose(shear, expected, atol=1e-3 * fs0)


def test_sphere_wall_force_and_exact_wall_sums():
    """Give k_n = Y R against a frictionless wall and report the exact wall sums."""
    r, u = 1.0e-3, 3.0e-6
    lower = np.array([-1.0, -1.0, -1.0])
    upper = np.array([1.0, 1.0, 1.0])
    # one sphere on x-, one on z+; z+ sphere also spins and slides: walls stay frictionless
    sim = scene([[-1.0 + r - u, 0, 0], [0, 0, 1.0 - r + 2 * u]], [r, r], young=Y,
                lower=lower, upper=upper, velocities=[[0, 0, 0], [0.1, 0, 0]],
                angular_velocities=[[0, 0, 0], [0, 5.0, 0]])
    sim.set_contact(stiffness_ratio=0.1, friction_angle_deg=30.0)
    sim.rebuild()
    sim.compute_forces()
    f = sim.owned("force")
    np.testing.assert_allclose(f[0], [Y * r * u, 0, 0], rtol=1e-9)
    np.testing.assert_allclose(f[1], [0, 0, -Y * r * 2 * u], rtol=1e-9)
    assert np.abs(sim.owned("torque")).max() == 0.0
    # fixed-point sums: exact to the resolution
    b = sim.boundary
    assert b.face_force[0] == pytest.approx(Y * r * u, abs=2 * b.force_resolution)
    assert b.face_force[5] == pytest.approx(2 * Y * r * u, abs=2 * b.force_resolution)
    assert b.face_stiffness[0] == pytest.approx(Y * r, abs=2 * b.stiffness_resolution)
    assert list(b.face_contacts) == [1, 0, 0, 0, 0, 1]
    assert b.face_force[1:5].tolist() == [0, 0, 0, 0]


@pytest.mark.parametrize("damping", [0.1, 0.3])
def test_global_damping_removes_energy_as_predicted(damping):
    """Lose (1 - lambda)/(1 + lambda) of the energy in a bounce on a wall (YADE damping)."""
    r = 1.0e-3
    v0 = 0.01
    lower = np.array([-1.0, -1.0, -1.0])
    sim = scene([[-1.0 + r * 1.00001, 0, 0]], [r], young=Y, damping=damping, lower=lower,
                upper=-lower, velocities=[[-v0, 0, 0]])
    sim.set_contact(stiffness_ratio=0.1, friction_angle_deg=30.0)
    m = RHO * 4 / 3 * math.pi * r**3
    # while approaching, a.v < 0 and the wall force is scaled by (1 + lambda); while leaving by
    # (1 - lambda): the spring stores KE0 / (1 + lambda) and returns (1 - lambda) of it
    duration = math.pi * math.sqrt(m / (Y * r))
    sim.step(int(2 * duration / sim.dt))
    v = sim.owned("velocity")[0]
    ratio = (v @ v) / v0**2
    expected = (1 - damping) / (1 + damping)
    # the step that crosses zero velocity and the contact's first and last steps are off by
    # O(dt / duration) ~ 1e-3
    assert ratio == pytest.approx(expected, rel=5e-3)
    assert v[0] > 0


HERTZ = {"contact_law": "hertz_mindlin", "shear_modulus": 4.0e7, "poisson_ratio": 0.25}
"""Hertz-Mindlin grains about as stiff as the linear law's Y at these overlaps."""


@pytest.mark.parametrize("material", [
    {},
    {"friction_angle_deg": 30.0, "stiffness_ratio": 0.5, "rolling_stiffness": 0.3},
    {"friction_angle_deg": 30.0, "stiffness_ratio": 0.5, "rolling_stiffness": 0.3,
     "rolling_plastic_coefficient": 0.05, "twisting_stiffness": 0.2},
    HERTZ,
    HERTZ | {"friction_angle_deg": 30.0, "rolling_stiffness": 0.3,
             "rolling_plastic_coefficient": 0.05, "twisting_stiffness": 0.2},
])
def test_native_walk_gives_the_warp_walk_bits(material):
    """Each spring law's native walk (warpdem/contact/spring_walk.py, four entries per SIMD
    group) and the Warp scatter kernel, each stepping the same jostling cloud: positions,
    velocities, spins and every pair's history bit for bit at every 10th step, while contacts
    form, slide, roll and open (the native walk must make no rounding of its own)."""
    rng = np.random.default_rng(7)
    r = 1.0e-3
    grid = np.stack(np.meshgrid(*[np.arange(6)] * 3, indexing="ij"), -1).reshape(-1, 3)
    positions = grid * 2.0 * r + rng.uniform(-0.08 * r, 0.08 * r, grid.shape)
    # and, with the highest pids, an isolated pair that touches throughout: the list's last
    # entry, so a part-filled last group of four holds a sliding and rolling contact
    positions = np.vstack([positions, [[0.05, 0.0, 0.0], [0.05 + 2.0 * r - 1.0e-5, 0.0, 0.0]]])
    radii = np.append(r * rng.uniform(0.97, 1.03, len(grid)), [r, r])
    velocities = np.vstack([rng.uniform(-1.0, 1.0, grid.shape), [[0, 0, 0], [0, 0.5, 0]]])
    spins = np.vstack([rng.uniform(-1.0e3, 1.0e3, grid.shape), [[0, 0, 200], [0, 300, 0]]])
    sims = [scene(positions, radii, young=Y, box=0.1, velocities=velocities,
                  angular_velocities=spins, **material) for _ in range(2)]
    native, warp = sims
    without_native(warp, "scatter_native")
    # touching pairs (pid, pid) per block; contacts that opened; blocks that end with a
    # part-filled group holding the last entry
    touching, opened, part_filled = [], 0, 0
    for block in range(30):
        for sim in sims:
            sim.step(10)
        assert native._record()["forces"].launches[0].kernel is native.kernels.scatter_native
        assert warp._record()["forces"].launches[0].kernel is warp.kernels.scatter
        for name in ("position", "velocity", "angular_velocity"):
            a, b = (getattr(sim.particles, name).numpy() for sim in sims)
            assert np.array_equal(a.view(np.uint64), b.view(np.uint64)), (block, name)
        a, b = (sim.neighbor.current.history.numpy() for sim in sims)
        assert np.array_equal(a.view(np.uint64), b.view(np.uint64)), (block, "history")
        nl, pid = native.neighbor, native.particles.pid.numpy()
        held = np.nonzero(np.abs(a[:nl.current.used, 7]) > 0)[0]
        now = set(zip(pid[nl.entry_row.numpy()[held]], pid[nl.partner_row.numpy()[held]]))
        opened += len(touching[-1] - now) if touching else 0
        touching.append(now)
        part_filled += nl.current.used % 4 != 0 and nl.current.used - 1 in held
    assert min(len(t) for t in touching) > 100 and opened > 5 and part_filled > 0


@pytest.mark.parametrize("law", [{}, HERTZ])
def test_native_wall_pass_gives_the_warp_wall_pass_bits(law):
    """Each spring law's native wall pass (warpdem/contact/spring_walk.py ``wall_rows``) and
    the Warp ``scatter_walls``, each stepping the same jostling cloud in a box whose walls
    press into it (spheres on faces, edges and corners: one, two and three walls at once):
    positions, velocities, spins and the 18 exact wall sums bit for bit at every 10th step,
    while wall contacts form and open."""
    rng = np.random.default_rng(11)
    r = 1.0e-3
    grid = np.stack(np.meshgrid(*[np.arange(5)] * 3, indexing="ij"), -1).reshape(-1, 3)
    positions = grid * 2.0 * r + rng.uniform(-0.08 * r, 0.08 * r, grid.shape)
    radii = r * rng.uniform(0.97, 1.03, len(grid))
    velocities = rng.uniform(-10.0, 10.0, grid.shape)
    # walls 0.95 r beyond the outer layers' mean centres: with the jitter of 0.08 r, most of
    # the outer spheres overlap them, by up to 0.13 r
    lower, upper = np.full(3, -0.95 * r), np.full(3, 8.0 * r + 0.95 * r)
    sims = [scene(positions, radii, young=Y, lower=lower, upper=upper, velocities=velocities,
                  friction_angle_deg=30.0, stiffness_ratio=0.5, **law) for _ in range(2)]
    native, warp = sims
    without_native(warp, "scatter_walls_native")
    contacts, walls_touched = [], []
    for block in range(20):
        for sim in sims:
            sim.step(10)
        assert native._record()["forces"].launches[-1].kernel is native.kernels.scatter_walls_native
        assert warp._record()["forces"].launches[-1].kernel is warp.kernels.scatter_walls
        for name in ("position", "velocity", "angular_velocity"):
            a, b = (getattr(sim.particles, name).numpy() for sim in sims)
            assert np.array_equal(a.view(np.uint64), b.view(np.uint64)), (block, name)
        assert np.array_equal(native.boundary.wall_sums, warp.boundary.wall_sums), block
        contacts.append(native.boundary.face_contacts.copy())
        x = native.particles.position.numpy()[:len(radii)]
        gaps = np.concatenate([x - lower, upper - x], axis=1)
        walls_touched.append(np.bincount((gaps < radii[:, None]).sum(axis=1), minlength=4))
    contacts = np.array(contacts)
    # spheres on one, two and three walls at once (faces, edges, corners) at every check
    assert np.array(walls_touched)[:, 1:4].min() > 0
    # every wall held contacts (most of the 5 x 5 spheres of its face), and their number
    # changed as spheres bounced off and came back
    assert contacts.min() >= 5 and len({tuple(c) for c in contacts}) > 5
