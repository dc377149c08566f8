"""Tests needed to fit the synthetic Chende response: warpdem's search against GrainLearning's
iterative Bayesian filter (docs/calibrate.md).

    python -m venv /tmp/gl && /tmp/gl/bin/pip install grainlearning pytest -e .
    /tmp/gl/bin/python scripts/compare_grainlearning.py --truths 20

Both see the same synthetic response of tests/test_calibrate.py (phi_m and psi at 100/300/500
kPa from phi and alpha_r with the paper's trends) for random true parameters, and the same
targets (five angles, 1 deg tolerance). A parameter set costs 3 tests (one per pressure).
Counted: parameter sets until one has every angle within tolerance. GrainLearning is not a
dependency of warpdem; this script alone needs it.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_calibrate import synthetic, targets_from  # noqa: E402

from warpdem.apps.calibrate import calibrate, parse_free  # noqa: E402

KEYS = ["material.friction_angle_deg", "material.rolling_stiffness"]


def grainlearning_sets(targets, free, samples: int, iterations: int) -> int | None:
    """Parameter sets GrainLearning evaluates until one meets every tolerance (None: never)."""
    from grainlearning import BayesianCalibration
    from grainlearning.dynamic_systems import DynamicSystem

    count = {"sets": 0, "hit": None}

    def callback(calib):
        rows = []
        for params in calib.system.param_data:
            values = dict(zip(KEYS, params))
            result = [synthetic(values, t.pressure)[t.name] for t in targets]
            count["sets"] += 1
            if count["hit"] is None and all(abs(v - t.value) <= t.tolerance
                                            for v, t in zip(result, targets)):
                count["hit"] = count["sets"]
            rows.append([result])
        calib.system.set_sim_data(rows)

    calibration = BayesianCalibration.from_dict({
        "num_iter": iterations, "callback": callback, "save_fig": -1,
        "system": {"system_type": DynamicSystem, "param_names": KEYS,
                   "param_min": [p.low for p in free], "param_max": [p.high for p in free],
                   "num_samples": samples, "obs_names": ["angle"],
                   "obs_data": [[t.value for t in targets]],
                   "ctrl_data": list(range(len(targets))), "sim_name": "synthetic"},
        "inference": {"Bayes_filter": {"ess_target": 0.3},
                      "sampling": {"max_num_components": 2, "random_state": 0}},
    })
    calibration.run()
    return count["hit"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--truths", type=int, default=20)
    parser.add_argument("--samples", type=int, default=10, help="GrainLearning sets per iteration")
    parser.add_argument("--iterations", type=int, default=10)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    free = parse_free([])
    ours, theirs = [], []
    for _ in range(args.truths):
        truth = {KEYS[0]: float(rng.uniform(15, 38)), KEYS[1]: float(rng.uniform(0.05, 1.4))}
        targets = targets_from(truth)

        def evaluate(sets, targets=targets):
            return [{t.label: synthetic(s, t.pressure)[t.name] for t in targets} for s in sets]

        result = calibrate(targets, free, 300, evaluate)
        ours.append(result["tests"] // 3 if result["converged"] else None)
        theirs.append(grainlearning_sets(targets, free, args.samples, args.iterations))
        print(f"truth phi {truth[KEYS[0]]:.2f} alpha_r {truth[KEYS[1]]:.3f}: warpdem "
              f"{ours[-1]} sets, GrainLearning {theirs[-1]} sets", flush=True)

    def stats(counts):
        done = [c for c in counts if c is not None]
        return (f"{len(done)}/{len(counts)} reached, median {np.median(done):g} sets, "
                f"max {max(done)}" if done else "none reached")

    print(f"warpdem search: {stats(ours)}")
    print(f"GrainLearning IBF ({args.samples} sets per iteration): {stats(theirs)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
