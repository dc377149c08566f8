"""Bytes per particle of one rank: Warp arrays after a rebuild and a few steps, and the growth
of the process's resident memory, on a jittered cubic lattice of N spheres (no preparation).

    python scripts/bench_memory.py 10000 1000000
"""

import json
import resource
import sys

import numpy as np


def lattice(n: int, seed: int = 1):
    side = int(round(n ** (1 / 3)))
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.06e-3, 0.12e-3, side**3)
    spacing = 0.235e-3
    grid = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = grid * spacing + rng.uniform(-5e-6, 5e-6, grid.shape)
    return x - x.mean(axis=0), r


def main(sizes: list[int]) -> None:
    import warp as wp

    wp.config.quiet = True
    from warpdem.testing import scene

    for n in sizes:
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        x, r = lattice(n)
        sim = scene(x, r, young=8e8, lower=x.min(0) - 0.2e-3, upper=x.max(0) + 0.2e-3,
                    skin_ratio=0.1)
        sim.set_contact(0.1, 22.0, rolling=0.6)
        sim.step(3)
        after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        count = len(r)
        print(json.dumps({"particles": count, "slots": sim.neighbor.slots,
                          "array_bytes_per_particle": sim.memory_bytes() / count,
                          "peak_rss_growth_bytes_per_particle": (after - before) * 1024 / count}))
        del sim


if __name__ == "__main__":
    main([int(v) for v in sys.argv[1:]] or [10000, 1000000])
