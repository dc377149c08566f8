"""Size distributions, the random cloud and packing files."""

import numpy as np
import pytest

from warpdem.config import ConfigError, SampleConfig
from warpdem.packing import (box_for, morton_order, random_cloud, read_packing, sample_radii,
                             tile_packing, write_packing)


def test_uniform_radii_bounds_and_mean():
    """Draw uniform radii in [mean (1 - s), mean (1 + s)] with the configured mean."""
    sample = SampleConfig(particles=20000, radius_mean=0.09e-3, radius_spread=1 / 3)
    r = sample_radii(sample, np.random.default_rng(1))
    assert r.min() >= 0.06e-3 and r.max() <= 0.12e-3
    # standard error of the mean: 0.03e-3 / sqrt(3 * 20000) ~ 1.2e-7
    assert r.mean() == pytest.approx(0.09e-3, abs=5e-7)


def test_gradation_table_is_reproduced_by_mass():
    """Match the percent passing by mass of a gradation table at its diameters."""
    table = [[0.1e-3, 0.0], [0.15e-3, 30.0], [0.2e-3, 70.0], [0.3e-3, 100.0]]
    sample = SampleConfig(particles=40000, gradation=table)
    d = 2 * sample_radii(sample, np.random.default_rng(2))
    mass = d**3
    for diameter, percent in table[1:-1]:
        passing = 100 * mass[d <= diameter].sum() / mass.sum()
        # 40,000 draws: the sampling error of a mass fraction is well under 1 %
        assert passing == pytest.approx(percent, abs=1.5)
    assert d.min() >= 0.1e-3 and d.max() <= 0.3e-3


def test_random_cloud_has_no_overlap_and_stays_inside():
    """Place spheres without overlap, inside the walls, reproducibly for a seed."""
    sample = SampleConfig(particles=500)
    r = sample_radii(sample, np.random.default_rng(3)) * 0.6
    lower, upper = box_for(r / 0.6, 0.4)
    x = random_cloud(r, lower, upper, np.random.default_rng(4))
    d = np.linalg.norm(x[:, None] - x[None], axis=2) + np.eye(len(r)) * 1e9
    assert np.all(d >= r[:, None] + r[None, :])
    assert np.all(x - r[:, None] >= lower) and np.all(x + r[:, None] <= upper)
    again = random_cloud(r, lower, upper, np.random.default_rng(4))
    assert np.array_equal(x, again)


def _cloud_by_numpy(radii, lower, upper, rng):
    """The random cloud as numpy's operations define it: each candidate drawn with
    ``rng.uniform(lo, hi)``, tested against every placed sphere with the dot of the 3-vector
    d (brute force; no grid)."""
    centres = np.zeros((len(radii), 3))
    placed = []
    for index in np.argsort(-radii, kind="stable"):
        r = radii[index]
        while True:
            x = rng.uniform(lower + r, upper - r)
            if all((centres[o] - x) @ (centres[o] - x) >= (radii[o] + r) ** 2 for o in placed):
                centres[index] = x
                placed.append(index)
                break
    return centres


def test_random_cloud_is_the_cloud_numpy_operations_give():
    """The grid and Python floats of random_cloud decide every candidate as numpy's uniform
    draw and dot product do: the same centres to the bit, and the generator left where the
    same draws leave it."""
    sample = SampleConfig(particles=400)
    r = sample_radii(sample, np.random.default_rng(6)) * 0.8
    lower, upper = box_for(r / 0.8, 0.4)
    fast, reference = np.random.default_rng(7), np.random.default_rng(7)
    x = random_cloud(r, lower, upper, fast)
    assert x.tobytes() == _cloud_by_numpy(r, lower, upper, reference).tobytes()
    assert fast.random() == reference.random()


def test_packing_text_round_trip(tmp_path):
    """Write and read 'x y z r' lines exactly; '#' lines are ignored."""
    rng = np.random.default_rng(5)
    x, r = rng.normal(size=(10, 3)), rng.uniform(0.1, 0.2, 10)
    path = tmp_path / "p.txt"
    write_packing(path, x, r)
    x2, r2 = read_packing(path)
    assert np.array_equal(x, x2) and np.array_equal(r, r2)
    path.write_text("# only a comment\n")
    with pytest.raises(ConfigError, match="no spheres"):
        read_packing(path)


def test_morton_order_is_local_and_a_function_of_the_positions():
    """On an 8 x 8 x 8 lattice the Z-order visits each 2 x 2 x 2 block in 8 consecutive
    indices; a shuffled input gives the same ordered positions."""
    grid = np.stack(np.meshgrid(*[np.arange(8.0)] * 3, indexing="ij"), -1).reshape(-1, 3)
    ordered = grid[morton_order(grid)]
    blocks = (ordered // 2).reshape(-1, 8, 3)
    assert np.all(blocks == blocks[:, :1, :])
    shuffled = grid[np.random.default_rng(3).permutation(len(grid))]
    assert np.array_equal(shuffled[morton_order(shuffled)], ordered)


def test_tile_packing_mirrors_copies_across_the_walls():
    """Box [(-1, 0, 1), (0, 2, 4)]: the sphere at offsets u = (0.1, 0.2, 0.3) from the lower
    corner lies at c L + u in even copies c and at (c + 1) L - u in odd ones, per axis (and at
    c L + u in every copy without ``mirror``)."""
    lower, lengths = np.array([-1.0, 0.0, 1.0]), np.array([1.0, 2.0, 3.0])
    u = np.array([0.1, 0.2, 0.3])
    centres, radii = tile_packing((lower + u)[None], np.array([0.05]), lower, lengths, 3)
    assert len(radii) == 27 and np.all(radii == 0.05)
    along = [[c * length + v if c % 2 == 0 else (c + 1) * length - v for c in range(3)]
             for v, length in zip(u, lengths)]
    expected = {(lower[0] + a, lower[1] + b, lower[2] + c)
                for a in along[0] for b in along[1] for c in along[2]}
    assert {tuple(c) for c in centres} == expected
    # a periodic cell's copies are translated: lower + c L + u
    shifted, _ = tile_packing((lower + u)[None], np.array([0.05]), lower, lengths, 2,
                              mirror=False)
    expected = [lower + u + np.array([a, b, c]) * lengths
                for a in (0, 1) for b in (0, 1) for c in (0, 1)]  # the copies' order
    assert np.allclose(shifted, expected, rtol=0.0, atol=1e-12)
    # a sphere touching the upper x wall meets its own image in the next copy
    touching = (lower + np.array([lengths[0] - 0.04, 1.0, 1.0]))[None]
    pair, _ = tile_packing(touching, np.array([0.05]), lower, lengths, 2)
    assert np.allclose(np.linalg.norm(pair[4] - pair[0]), 0.08)
