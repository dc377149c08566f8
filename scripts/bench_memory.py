"""Bytes per particle of one rank: Warp arrays after a rebuild and a few steps, and the growth
of the process's resident memory, on a jittered cubic lattice of N spheres (no preparation),
or, with ``--tile FILE``, on copies of a dense 'x y z r' packing (for example a consolidated
bench sample) stacked k x k x k for the smallest k giving at least N spheres.

    python scripts/bench_memory.py 10000 1000000
    python scripts/bench_memory.py --tile bench10000.txt 10000 1000000
"""

import json
import resource
import sys
from pathlib import Path

import numpy as np


def lattice(n: int, seed: int = 1):
    side = int(round(n ** (1 / 3)))
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.06e-3, 0.12e-3, side**3)
    spacing = 0.235e-3
    grid = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = grid * spacing + rng.uniform(-5e-6, 5e-6, grid.shape)
    return x - x.mean(axis=0), r


def tiled(path: str, n: int):
    from warpdem.packing import read_packing, tile_packing

    x0, r0 = read_packing(path)
    # a file has no walls: its box is the extent of the spheres
    lower = x0.min(axis=0) - r0.max()
    period = x0.max(axis=0) - x0.min(axis=0) + 2.0 * r0.max()
    k = 1
    while k**3 * len(r0) < n:
        k += 1
    x, r = tile_packing(x0, r0, lower, period, k)
    return x - x.mean(axis=0), r


def main(sizes: list[int], tile: str | None = None) -> None:
    import warp as wp

    wp.config.quiet = True
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from helpers import scene

    for n in sizes:
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        x, r = tiled(tile, n) if tile else lattice(n)
        sim = scene(x, r, young=8e8, lower=x.min(0) - 0.2e-3, upper=x.max(0) + 0.2e-3,
                    skin_ratio=0.1)
        sim.set_contact(stiffness_ratio=0.1, friction_angle_deg=22.0, rolling_stiffness=0.6)
        sim.step(3)
        after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        count = len(r)
        pairs = int(sim.neighbor.partner_count.numpy()[:count].sum())
        print(json.dumps({"particles": count, "slots": sim.neighbor.slots,
                          "listed_pairs_per_particle": pairs / count,
                          "array_bytes_per_particle": sim.memory_bytes() / count,
                          "peak_rss_growth_bytes_per_particle": (after - before) * 1024 / count}))
        del sim


if __name__ == "__main__":
    args = sys.argv[1:]
    tile = None
    if args[:1] == ["--tile"]:
        tile, args = args[1], args[2:]
    main([int(v) for v in args] or [10000, 1000000], tile)
