"""Write warpdem's generated cloud (the configured sample, before expansion), or with
--expanded the sample at the end of its expansion (at prepare.expand_stress, walls where the
expansion left them), as a cloud file for scripts/yade/prepare.py, so both codes take the same
spheres through the same phase:

    python scripts/yade/export_cloud.py OUT.txt [--expanded] [--preset paper] [--set KEY=VALUE ...]
"""

import argparse

from mpi4py import MPI

from warpdem.device import init_warp
from warpdem.apps.triax import Triaxial
from warpdem.config import load_config


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("out")
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--set", action="append", default=[])
    parser.add_argument("--expanded", action="store_true")
    args = parser.parse_args()
    config = load_config(None, args.preset, args.set)
    init_warp(config.run.device, verbose=False)
    test = Triaxial(config, MPI.COMM_WORLD)
    test.generate()
    if args.expanded:
        test.expand()
        d = test.record()
        print(f"expanded: step {test.sim.step_count}, porosity {d['porosity']:.4f}, "
              f"coordination {d['coordination_number']:.3f}")
    spheres = test.sim.gather(["position", "radius"])
    lower, upper = test.sim.walls.lower, test.sim.walls.upper
    with open(args.out, "w") as f:
        f.write("# box " + " ".join(f"{v:.17g}" for v in [*lower, *upper]) + "\n")
        for x, r in zip(spheres["position"], spheres["radius"]):
            f.write(f"{x[0]:.17g} {x[1]:.17g} {x[2]:.17g} {r:.17g}\n")


if __name__ == "__main__":
    main()
