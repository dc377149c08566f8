"""A small study: peak friction and dilatancy angles against the particle friction angle (the
paper's Figures 8-9), one prepared sample shared by the tests, as ``sweep`` runs them.

    mpirun -n 2 python examples/friction_study.py --preset quick
    python examples/friction_study.py --preset tiny
"""

import argparse

from mpi4py import MPI

import warpdem.api as dem


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="quick")
    parser.add_argument("--output-dir", default="friction-study-out")
    args = parser.parse_args()

    base = dem.settings(args.preset)
    rows = dem.sweep(base, {"material.friction_angle_deg": [10.0, 20.0, 30.0]},
                     args.output_dir)
    if MPI.COMM_WORLD.rank == 0:
        print("phi_mu [deg]  phi_m [deg]  psi [deg]")
        for row in rows:
            print(f"{row['material.friction_angle_deg']:12.1f} "
                  f"{row['peak_friction_angle_deg']:12.2f} {row['dilatancy_angle_deg']:10.2f}")


if __name__ == "__main__":
    main()
