"""Sphere-box intersection volumes and the interior porosity against closed forms."""

import math

import numpy as np
import pytest

from warpdem.porosity import interior_porosity, volume_in_box

BALL = 4.0 / 3.0 * math.pi
INF = math.inf


def cap(h: float) -> float:
    """Volume of the unit ball beyond the plane at distance h: pi (1 - h)^2 (2 + h) / 3."""
    return math.pi * (1.0 - h) ** 2 * (2.0 + h) / 3.0


@pytest.mark.parametrize("h", [-0.9, -0.3, 0.0, 0.01, 0.25, 0.5, 0.99])
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_plane_cut_is_a_spherical_cap(h, axis):
    """One face through the ball leaves a cap (Archimedes); each axis alike. The quadrature
    error is below 1e-11 of the ball (module docstring), so 1e-10 relative is a real bound."""
    lower = np.full(3, -10.0)
    upper = np.full(3, 10.0)
    lower[axis] = h
    inside = volume_in_box(np.zeros((1, 3)), np.ones(1), lower, upper)[0]
    expected = cap(h) if h >= 0 else BALL - cap(-h)
    assert inside == pytest.approx(expected, rel=1e-10)


def test_octants_and_wedges_are_fractions_of_the_ball():
    """Planes through the centre: a half, a quarter and an eighth of the ball."""
    centre = np.zeros((1, 3))
    r = np.ones(1)
    for upper, share in (((INF, INF, 0.0), 0.5), ((INF, 0.0, 0.0), 0.25), ((0.0, 0.0, 0.0), 0.125)):
        v = volume_in_box(centre, r, (-INF, -INF, -INF), upper)[0]
        assert v == pytest.approx(share * BALL, rel=1e-12)


def test_random_box_against_monte_carlo():
    """A box cutting the ball on five faces: within 4 standard errors of a 2e6-point estimate."""
    lower, upper = (-0.5, -0.2, -2.0), (0.6, 2.0, 0.3)
    v = volume_in_box(np.zeros((1, 3)), np.ones(1), lower, upper)[0]
    rng = np.random.default_rng(4)
    p = rng.uniform(-1.0, 1.0, (2_000_000, 3))
    hit = (np.sum(p * p, axis=1) <= 1) & np.all((p >= lower) & (p <= upper), axis=1)
    share = hit.mean()
    assert v == pytest.approx(8.0 * share, abs=4 * 8.0 * math.sqrt(share * (1 - share) / len(p)))


def test_interior_porosity_of_a_simple_cubic_lattice():
    """Spheres of radius a/2 on a cubic lattice of spacing a fill pi/6 of any box whose faces
    lie on lattice planes through centres or midway between them (by symmetry), so the
    interior porosity is 1 - pi/6 for margins of a whole or half spacing, cutting spheres."""
    a = 1.0
    grid = np.arange(10) * a + 0.5 * a
    centres = np.stack(np.meshgrid(grid, grid, grid, indexing="ij"), axis=-1).reshape(-1, 3)
    radii = np.full(len(centres), 0.5 * a)
    for margin in (a, 1.5 * a, 2.5 * a):
        n = interior_porosity(centres, radii, (0, 0, 0), (10 * a,) * 3, margin)
        assert n == pytest.approx(1.0 - math.pi / 6.0, abs=1e-12)
