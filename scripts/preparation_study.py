"""Porosity and coordination of prepared samples (generate, expand, consolidate), one JSON line
per sample: the preparation measurement of docs/validation.md.

    mpiexec -n 2 .venv/bin/python scripts/preparation_study.py --seeds 1 2 3 \
        --pressures 100e3 300e3 500e3 [--preset paper] [--set KEY=VALUE ...]

Each seed is expanded once; the consolidated state at each pressure (in increasing order)
starts from the previous one, as a user's stage-by-stage consolidation would.
"""

import argparse
import json
import logging
import sys
import time

from mpi4py import MPI

from warpdem.apps.triax import Triaxial
from warpdem.device import init_warp
from warpdem.config import load_config


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--set", action="append", default=[])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1])
    parser.add_argument("--pressures", type=float, nargs="+", default=[100e3])
    args = parser.parse_args()
    comm = MPI.COMM_WORLD
    logging.basicConfig(level=logging.INFO if comm.rank == 0 else logging.WARNING,
                        stream=sys.stderr, format="%(message)s")
    for seed in args.seeds:
        config = load_config(None, args.preset, args.set + [f"sample.seed={seed}"])
        init_warp(config.run.device, verbose=False)
        test = Triaxial(config, comm)
        tick = time.perf_counter()
        test.generate()
        test.expand()
        expanded = test.recorder.rows
        row = {"seed": seed, "particles": config.sample.particles,
               "expand_steps": test.sim.step_count,
               "porosity_expanded": float(expanded["porosity"][-1]),
               "coordination_expanded": float(expanded["coordination_number"][-1])}
        for pressure in sorted(args.pressures):
            test.config = load_config(None, args.preset, args.set + [
                f"sample.seed={seed}", f"test.confining_pressure={pressure}"])
            test.consolidate()
            key = f"{pressure / 1e3:g}kPa"
            row[f"porosity_{key}"] = test.info["porosity_initial"]
            row[f"porosity_interior_{key}"] = test.info["porosity_interior"]
            row[f"coordination_{key}"] = test.info["coordination_number_initial"]
            row[f"steps_{key}"] = test.sim.step_count
        row["seconds"] = time.perf_counter() - tick
        if comm.rank == 0:
            print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
