"""The paper's triaxial compression of Chende sand (Table 1, 100 kPa), scripted.

    mpirun -n 2 python examples/paper_test.py              # 10,000 spheres, a few minutes
    python examples/paper_test.py --preset tiny            # 300 spheres, seconds
"""

import argparse

import numpy as np

import warpdem.api as dem


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--output-dir", default="paper-test-out")
    args = parser.parse_args()

    test = dem.TriaxialTest(dem.settings(args.preset), output_dir=args.output_dir)
    test.prepare()
    result = test.shear()
    test.save()

    strain = result.shear("axial_strain")
    q = result.shear("deviator_stress")
    peak = int(np.argmax(q))
    s = result.summary
    if test.comm.rank == 0:
        print(f"peak q {q[peak] / 1e3:.1f} kPa at {100 * strain[peak]:.2f} % axial strain; "
              f"E {s['young_modulus'] / 1e6:.1f} MPa, nu {s['poisson_ratio']:.3f}, "
              f"phi_m {s['peak_friction_angle_deg']:.2f} deg, "
              f"psi {s['dilatancy_angle_deg']:.2f} deg")


if __name__ == "__main__":
    main()
