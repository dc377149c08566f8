"""A custom stress path: drained compression to 1 % axial strain, unloading to half the
deviator stress, then an undrained (constant-volume) reload, on one prepared sample.

    python examples/stress_path.py --preset quick
    python examples/stress_path.py --preset tiny
"""

import argparse

import warpdem.api as dem


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="quick")
    parser.add_argument("--output-dir", default="stress-path-out")
    args = parser.parse_args()

    config = dem.settings(args.preset, values={"test.axial_strain": 0.03})
    sigma = config.test.confining_pressure
    rate = config.test.strain_rate
    test = dem.TriaxialTest(config, output_dir=args.output_dir)
    test.prepare()
    result = test.shear(stages=[
        f"x=stress:{sigma} y=stress:{sigma} z=rate:{rate} until=axial_strain:0.01"])
    q_peak = float(result.shear("deviator_stress").max())
    result = test.continue_shear([
        f"z=rate:{-rate} until=deviator_stress:{0.5 * q_peak}",
        f"x=volume y=volume z=rate:{rate} until=axial_strain:0.02"])
    test.save()
    stage = result.shear("stage")
    p = result.shear("mean_stress")
    q = result.shear("deviator_stress")
    if test.comm.rank == 0:
        for k in range(int(stage.max()) + 1):
            rows = stage == k
            print(f"stage {k}: p' {p[rows][0] / 1e3:.1f} -> {p[rows][-1] / 1e3:.1f} kPa, "
                  f"q {q[rows][0] / 1e3:.1f} -> {q[rows][-1] / 1e3:.1f} kPa")


if __name__ == "__main__":
    main()
