"""Step speed of the sheared periodic cell against the orthogonal one, in one process each
(docs/performance_log.md "The sheared cell"): prepare the bench's periodic sample (``bench
--set sample.boundary=periodic``), then time 1,000 steps of triaxial compression, in the
orthogonal cell also with its off-diagonal stress summed at every step, in the sheared cell
with a simple shear in xz beside it.

    .venv/bin/python scripts/sheared_cell_speed.py cell|sheared [PARTICLES]
"""

import sys
import time

from mpi4py import MPI

from warpdem.apps.bench import bench_config
from warpdem.apps.triax import Triaxial
from warpdem.walls.servo import AxisControl

mode = sys.argv[1]
particles = int(sys.argv[2]) if len(sys.argv) > 2 else 10000
sets = ["sample.boundary=periodic"] + (["test.mode=simple_shear"] if mode == "sheared" else [])
config = bench_config(particles, None, "cpu", 1, assignments=sets)
test = Triaxial(config, MPI.COMM_WORLD)
test.prepare()
sim = test.sim
sim.walls.set_stress((0, 1), config.test.confining_pressure)
sim.walls.set_strain_rate(2, config.test.strain_rate)
if mode == "sheared":
    sim.walls.set_shear(1, AxisControl.STRAIN_RATE, config.test.strain_rate)
sim.step(10)
for flag in ([False, True] if mode == "cell" else [True]):
    if mode == "cell":
        sim.boundary.shear_stress = flag
    for key in sim.timers:
        sim.timers[key] = 0.0
    tick = time.perf_counter()
    sim.step(1000)
    elapsed = time.perf_counter() - tick
    print(f"{mode} shear_stress={flag} {particles * 1000 / elapsed:.3g} particle-steps/s",
          {key: round(value, 3) for key, value in sim.timers.items()}, flush=True)
