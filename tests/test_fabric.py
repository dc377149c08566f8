"""Guards warpdem/fabric.py against closed forms: the fabric of a cubic lattice, the
anisotropies of known normal and force distributions, the stress-force-fabric relation, and
rattler removal on a hand-built network."""

import numpy as np
import pytest

from warpdem import fabric


def fibonacci_normals(count: int) -> np.ndarray:
    """``count`` nearly uniform unit vectors (the Fibonacci sphere): moments of degree 2 and 4
    match the uniform sphere's to O(1 / count)."""
    k = np.arange(count) + 0.5
    z = 1.0 - 2.0 * k / count
    phi = np.pi * (1.0 + 5.0**0.5) * k
    r = np.sqrt(1.0 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


ANISOTROPY = np.diag([-0.06, -0.03, 0.09])
"""A traceless second-order coefficient, small enough that second-order terms (a^2 ~ 1e-2)
stay below the tolerances used with it."""


def test_cubic_lattice_fabric_is_isotropic():
    """Six normals +-x, +-y, +-z: phi = I / 3 exactly, a_c = 0, no anisotropy."""
    normals = np.vstack([np.eye(3), -np.eye(3)])
    phi = fabric.fabric_tensor(normals)
    assert np.array_equal(phi, np.eye(3) / 3.0)
    assert fabric.scalar(fabric.DEVIATOR_FACTOR * fabric.deviator(phi)) == 0.0


def test_fabric_of_a_known_normal_density():
    """Normals drawn with density (1 + a : n n) / 4 pi (rejection from uniform ones): phi =
    I/3 + 2/15 a, so a_c = 15/2 phi' recovers a; 400,000 draws, sampling error about 2e-3."""
    rng = np.random.default_rng(3)
    n = rng.normal(size=(400_000, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    density = 1.0 + np.einsum("ci,ij,cj->c", n, ANISOTROPY, n)
    kept = n[rng.uniform(0.0, 1.2, len(n)) < density]
    values = fabric.anisotropies(kept, np.ones(len(kept)), np.zeros_like(kept))
    assert np.allclose(values["a_c"], ANISOTROPY, atol=0.01)
    assert fabric.scalar(values["a_c"]) == pytest.approx(fabric.scalar(ANISOTROPY), abs=0.01)
    # the direction's sampling error: off-diagonal noise (~4e-4) over the eigenvalue gap
    # between z and y (2/15 * 0.12 = 0.016), about 1.5 deg
    assert fabric.major_direction_deg(values["fabric"]) < 3.0


def test_force_anisotropies_and_the_stress_force_fabric_relation():
    """Uniform normals (a_c = 0 to O(1/N)), normal force f_0 (1 + a_n : n n) and tangential
    force f_0 (A n - (A : n n) n): a_n recovered, a_t = 3/2 A, and the contact stress
    sigma = sum sym(f (x) n) satisfies sigma / p - I = 2/5 (a_n + a_t), exactly to the
    quadrature error of the point set (terms of the product of anisotropies vanish with
    a_c = 0)."""
    n = fibonacci_normals(200_000)
    a_n = ANISOTROPY
    big_a = np.diag([0.04, -0.02, -0.02])
    f_0 = 3.0
    f_n = f_0 * (1.0 + np.einsum("ci,ij,cj->c", n, a_n, n))
    along = n @ big_a
    f_t = f_0 * (along - np.einsum("ci,ci->c", along, n)[:, None] * n)
    values = fabric.anisotropies(n, f_n, f_t)
    assert np.allclose(values["a_c"], 0.0, atol=1e-4)
    assert values["mean_normal_force"] == pytest.approx(f_0, rel=1e-4)
    assert np.allclose(values["a_n"], a_n, atol=1e-4)
    assert np.allclose(values["a_t"], 1.5 * big_a, atol=1e-4)
    force = f_n[:, None] * n + f_t
    sigma = force.T @ n / len(n)
    sigma = 0.5 * (sigma + sigma.T)
    p = np.trace(sigma) / 3.0
    assert np.allclose(sigma / p - np.eye(3), 0.4 * (values["a_n"] + values["a_t"]), atol=1e-4)


def test_scalar_anisotropy_takes_the_sign_of_the_axial_deviator():
    """sqrt(3/2 a : a), negative where a_zz < (a_xx + a_yy) / 2, as q is in extension."""
    a = np.diag([-0.1, -0.1, 0.2])
    assert fabric.scalar(a) == pytest.approx(0.3)
    assert fabric.scalar(-a) == pytest.approx(-0.3)


def test_rattlers_are_removed_recursively():
    """A triangle 0-1-2 with a chain 2-3-4-5 hanging off it and a free sphere 6: 5 has one
    contact, then 4, then 3 (Thornton's one-pass count would flag only 5 and 6); the
    mechanical coordination number is the triangle's, 2."""
    pairs = np.array([[0, 1], [1, 2], [0, 2], [2, 3], [3, 4], [4, 5]])
    rattler = fabric.rattlers(pairs[:, 0], pairs[:, 1], 7)
    assert rattler.tolist() == [False, False, False, True, True, True, True]
    normals = np.tile([0.0, 0.0, 1.0], (len(pairs), 1))
    values = fabric.network_values(pairs[:, 0], pairs[:, 1], normals, np.ones(len(pairs)),
                                   np.zeros_like(normals), 7)
    assert values["rattler_fraction"] == pytest.approx(4 / 7)
    assert values["mechanical_coordination_number"] == 2.0
    assert set(values) == set(fabric.NETWORK_SERIES)


def test_strong_and_weak_networks_split_at_the_mean_normal_force():
    """Strong contacts along z (force 3), weak ones along x and y (force 1): the strong
    network's fabric is all z (a_c = 15/2 (1 - 1/3) along z: scalar 7.5), the weak one
    oriented the other way (negative: more across z than along it)."""
    normals = np.array([[0, 0, 1.0], [0, 0, -1.0], [1.0, 0, 0], [0, 1.0, 0]])
    forces = np.array([3.0, 3.0, 1.0, 1.0])
    values = fabric.network_values(np.array([0, 1, 2, 3]), np.array([1, 2, 3, 0]), normals,
                                   forces, np.zeros_like(normals), 4)
    assert values["strong_contact_fraction"] == 0.5
    assert values["strong_fabric_anisotropy"] == pytest.approx(7.5)
    assert values["weak_fabric_anisotropy"] < 0.0


def test_sphere_stresses_sum_to_the_sample_contact_stress():
    """On the tiny preset after its expansion (walls, 300 spheres): sum over spheres of
    V_p sigma_p (Love-Weber per sphere, contacts split at their contact points) equals V times
    the sample's contact stress (warpdem/diagnostics.py contact_stress, both from the same
    contact forces; 1e-9 relative: two summation orders of 10^3 terms)."""
    from mpi4py import MPI

    from warpdem.apps.triax import Triaxial
    from warpdem.config import load_config
    from warpdem.diagnostics import contact_stress, gathered_contacts, sphere_stresses

    test = Triaxial(load_config(preset="tiny"), MPI.COMM_WORLD)
    test.generate()
    test.expand()
    sim = test.sim
    stress = sphere_stresses(sim, gathered_contacts(sim))
    volume = 4.0 / 3.0 * np.pi * sim.owned("radius") ** 3
    total = np.einsum("p,pij->ij", volume, stress)
    expected = contact_stress(sim) * float(np.prod(sim.walls.lengths))
    assert np.allclose(np.diag(total), expected, rtol=1e-9, atol=0.0)
    assert np.all(np.diag(total) > 0.0)  # compression positive


def test_rose_of_isotropic_and_of_axial_normals():
    """Nearly uniform normals have density 1 in every bin of the rose (per unit solid angle,
    relative to isotropy; the Fibonacci set's error is O(1/N) per bin, the smallest bin
    holding 760 of 200,000 points) and a uniform force 1 in every bin; normals along +-z
    fill the first bin only, at 1 / (1 - cos 5 deg)."""
    n = fibonacci_normals(200_000)
    density, force = fabric.rose(n, np.full(len(n), 2.0))
    assert np.allclose(density, 1.0, atol=0.01) and np.allclose(force, 1.0)
    axial = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    density, force = fabric.rose(axial, np.ones(2))
    assert density[0] == pytest.approx(1.0 / (1.0 - np.cos(np.radians(5.0))))
    assert np.all(density[1:] == 0.0) and np.isnan(force[1:]).all()


def test_non_affine_motion_of_an_affine_and_of_a_local_displacement():
    """D2_min (Falk and Langer) of the tiny preset's expanded packing deformed affinely
    (x -> c + F (x - c), 0.5-1 % compressions and shears, positions set directly) is zero to
    rounding (1e-12 of R^2: sum |d|^2 - tr(X Y^-1 X^T) cancels terms of about 4 R^2 per
    contact, against D2 ~ 1e-5 for the local motion below); moving one sphere
    by 1 % of the mean radius gives it and its partners a positive D2_min, the others none."""
    from mpi4py import MPI

    from warpdem.apps.triax import Triaxial
    from warpdem.config import load_config
    from warpdem.diagnostics import gathered_contacts, non_affine_motion

    test = Triaxial(load_config(preset="tiny"), MPI.COMM_WORLD)
    test.generate()
    test.expand()
    sim = test.sim
    sim.mark_shear_start()
    x0 = sim.owned("position").copy()
    lengths = sim.walls.lengths.copy()
    centre = 0.5 * (sim.walls.lower + sim.walls.upper)
    # compression on every axis, so the contacts stay touching
    f = np.array([[0.99, 0.004, 0.0], [0.0, 0.995, 0.003], [0.002, 0.0, 0.99]])
    sim.particles.set_rows("position", centre + (x0 - centre) @ f.T)
    d2 = non_affine_motion(sim, gathered_contacts(sim), lengths)
    assert np.nanmax(d2) < 1e-12 and np.isfinite(d2).sum() > 150
    moved = x0.copy()
    r_mean = float(np.mean(sim.owned("radius")))
    sim.particles.set_rows("position", x0)
    contacts = gathered_contacts(sim)
    pid = sim.owned("pid")
    count = np.bincount(np.concatenate([contacts["pid_a"], contacts["pid_b"]]),
                        minlength=len(pid))[pid]
    row = int(np.argmax(count))  # a sphere with many partners (J fits any three exactly)
    moved[row] += [0.01 * r_mean, 0.0, 0.0]
    sim.particles.set_rows("position", moved)
    contacts = gathered_contacts(sim)
    d2 = non_affine_motion(sim, contacts, lengths)
    partners = set(contacts["pid_b"][contacts["pid_a"] == pid[row]]) | set(
        contacts["pid_a"][contacts["pid_b"] == pid[row]])
    touched = np.isin(pid, list(partners | {pid[row]}))
    assert count[row] >= 5 and d2[row] > 1e-6
    assert np.nanmax(d2[~touched]) < 1e-12
