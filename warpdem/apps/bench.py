"""``python -m warpdem bench``: throughput of the full DEM step on a dense, consolidated sample.

The sample is prepared with the triaxial phases (Chende sand parameters, uniform radii of mean
0.09 mm, radius expansion and servo consolidation to 100 kPa with loose criteria), or loaded from
a packing file and consolidated, and with ``--tile K`` copied K x K x K times; then ``steps`` steps
of triaxial compression are timed (in a cell that a test shears, ``--set test.mode=simple_shear``,
with a simple shear in xz at the same rate). Only those steps count; preparation and kernel
compilation are excluded.
"""

import time

import numpy as np
from mpi4py import MPI

from warpdem.config import build_config, with_assignments
from warpdem.types import DTYPE_NAME
from warpdem.walls.servo import AxisControl


def bench_config(particles: int, packing: str | None, device: str, seed: int,
                 pair_sum: str = "auto", assignments: list[str] | None = None):
    """The bench's settings, then ``assignments`` (``--set key=value``)."""
    return build_config(with_assignments({
        "sample": {"particles": particles, "seed": seed, "packing_file": packing or ""},
        "servo": {"stress_tolerance": 0.05, "unbalanced_limit": 0.05},
        "run": {"device": device, "progress_interval": 10**9, "pair_sum": pair_sum},
        "output": {"plots": False},
        "test": {"strain_rate": 7.3},
    }, assignments or []))


MAX_TILED_PARTICLES = 20_000_000
"""Largest tiled sample (about 1.1 kB of arrays per particle: docs/performance.md "Tiles")."""


def run_bench(comm: MPI.Comm, particles: int, steps: int, packing: str | None, device: str,
              seed: int = 1, pair_sum: str = "auto", tile: int = 1,
              assignments: list[str] | None = None) -> dict:
    """Prepare a sample and time ``steps`` shear steps; returns the JSON record. ``tile`` > 1:
    the prepared sample is copied tile x tile x tile times (mirrored across its walls, or
    translated in a periodic cell: ``tile_packing``) into a box tile times as long, and the
    copies are timed without further preparation."""
    from warpdem.apps.triax import Triaxial
    from warpdem.config import ConfigError
    from warpdem.diagnostics import diagnostics
    from warpdem.packing import tile_packing

    config = bench_config(particles, packing, device, seed, pair_sum, assignments)
    test = Triaxial(config, comm)
    tick = time.perf_counter()
    test.prepare()
    if tile > 1:
        count = tile**3 * test.sim.global_count()
        if count > MAX_TILED_PARTICLES:
            raise ConfigError(f"bench: --tile {tile}: {count} particles, more than "
                              f"{MAX_TILED_PARTICLES}")
        prepared = test.sim
        spheres = prepared.gather(["position", "radius"])
        lower, lengths = prepared.walls.lower.copy(), prepared.walls.lengths.copy()
        test = Triaxial(config, comm)
        test.generate(packing=tile_packing(prepared.boundary.wrapped(spheres["position"]),
                                           spheres["radius"], lower, lengths, tile,
                                           mirror=not prepared.boundary.periodic),
                      box=(lower, lower + tile * lengths))
    prepare_time = time.perf_counter() - tick
    sim = test.sim
    sim.walls.set_stress((0, 1), config.test.confining_pressure)
    sim.walls.set_strain_rate(2, config.test.strain_rate)
    if sim.boundary.sheared:  # a test that shears the cell: simple shear in xz besides
        sim.walls.set_shear(1, AxisControl.STRAIN_RATE, config.test.strain_rate)
    sim.step(10)  # settle the first rebuild of the new phase
    for key in sim.timers:
        sim.timers[key] = 0.0
    builds = sim.neighbor.builds
    comm.Barrier()
    tick = time.perf_counter()
    sim.step(steps)
    comm.Barrier()
    elapsed = time.perf_counter() - tick
    elapsed = comm.allreduce(elapsed, op=MPI.MAX)
    d = diagnostics(sim)
    n = d["particles"]
    timers = {k: comm.allreduce(v, op=MPI.MAX) for k, v in sim.timers.items()}
    other = max(0.0, elapsed - sum(timers.values()))
    ghosts = comm.allgather(sim.particles.ghost_count)
    owned = comm.allgather(sim.particles.owned_count)
    memory = comm.allreduce(sim.memory_bytes(), op=MPI.SUM)
    force_seconds = comm.allgather(round(sim.timers["forces"], 4))
    return {
        "particles": n, "tile": tile, "ranks": comm.size, "steps": steps, "dtype": DTYPE_NAME,
        "pair_sum": "gather" if sim.pair_gather else "scatter",
        "device": device,
        "particle_steps_per_second": n * steps / elapsed,
        "contacts_per_particle": d["coordination_number"],
        "porosity": 1.0 - d["solid_volume"] / float(np.prod(sim.walls.lengths)),
        "seconds": elapsed, "prepare_seconds": prepare_time,
        "rebuilds": sim.neighbor.builds - builds,
        "slots_per_particle": sim.neighbor.slots,
        "array_bytes_per_particle": memory / n,
        "ghosts_per_rank": ghosts, "owned_per_rank": owned,
        "force_seconds_per_rank": force_seconds,
        "stage_seconds": {k: round(v, 4) for k, v in timers.items()} | {"other": round(other, 4)},
    }
