"""E, nu, phi_m and psi of triaxial compressions run in YADE (scripts/yade/shear.py's log.csv)
and in warpdem (a run's results.h5), all taken by warpdem's own estimator
(warpdem.analysis.triaxial_values) so the two codes are measured the same way:

    python scripts/yade/compare_shear.py RUN [RUN ...] [--rows-of RUN] [--csv OUT.csv [--append]]

RUN: a YADE output folder (with log.csv) or a warpdem output folder (with results.h5).
Prints one line per run; --csv writes them (--append: after the rows already there).
--rows-of: every run's curves interpolated (in axial strain) onto that run's rows first, so
the least-squares fits see the same strains: shear.py writes a row every 100 steps, warpdem
every output.strain_interval, and over the 0-0.2 % elastic range, where q bends as the walls'
rate ramps up, the fitted E depends on where the rows fall (4-5 % at 68.9 /s).
"""

import argparse
import csv
import math
from pathlib import Path

import numpy as np

from warpdem.analysis import ELASTIC_STRAIN, WINDOW_STRAIN, shear_curves, triaxial_values
from warpdem.io.results import read_results
from warpdem.phases import SHEAR

KEYS = ("young_modulus", "poisson_ratio", "peak_friction_angle_deg", "dilatancy_angle_deg",
        "axial_strain_at_peak", "peak_deviator_stress")


def yade_series(path: Path) -> dict:
    """A shear.py log as the series of a warpdem results.h5 that ``shear_curves`` reads: its
    rows from the last consolidation row (the shear's start) on, all marked as shear."""
    with open(path / "log.csv") as f:
        rows = list(csv.DictReader(f))
    start = max(k for k, r in enumerate(rows) if r["phase"] == "consolidate")
    col = {key: np.array([float(r[key]) for r in rows[start:]]) for key in rows[0]
           if key != "phase"}
    return {"phase": np.full(len(col["iteration"]), SHEAR),
            "wall_lower": np.stack([col[f"lower_{a}"] for a in "xyz"], axis=1),
            "wall_upper": np.stack([col[f"upper_{a}"] for a in "xyz"], axis=1),
            "stress_xx": col["s_xx"], "stress_yy": col["s_yy"], "stress_zz": col["s_zz"],
            "porosity": col["porosity"], "coordination_number": col["coordination"]}


CURVES = ("volumetric_strain", "axial_stress", "lateral_stress", "deviator_stress", "stress_xx",
          "stress_yy", "porosity", "coordination_number")


def resampled(c: dict, strain: np.ndarray) -> dict:
    """Curves ``c`` interpolated linearly at the axial strains ``strain`` (those inside c's
    range; compression: the axial strain grows row by row)."""
    ea = c["axial_strain"]
    strain = strain[(strain >= ea[0]) & (strain <= ea[-1])]
    return {"axial_strain": strain} | {k: np.interp(strain, ea, c[k]) for k in CURVES}


def curves(run: Path) -> tuple[str, dict]:
    if (run / "log.csv").exists():
        return "YADE", shear_curves(yade_series(run))
    return "warpdem", shear_curves(read_results(run / "results.h5")[0])


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--rows-of", type=Path)
    parser.add_argument("--csv", type=Path)
    parser.add_argument("--append", action="store_true")
    args = parser.parse_args()
    rows = curves(args.rows_of)[1]["axial_strain"] if args.rows_of else None
    lines = []
    for run in args.runs:
        code, c = curves(run)
        if rows is not None:
            c = resampled(c, rows)
        v = triaxial_values(c, 1.0, ELASTIC_STRAIN, WINDOW_STRAIN)
        line = {"run": run.name, "code": code,
                "rows_of": args.rows_of.name if args.rows_of else run.name,
                "porosity_initial": float(c["porosity"][0]),
                "coordination_initial": float(c["coordination_number"][0]),
                "strain_end": float(c["axial_strain"][-1])} | {k: v[k] for k in KEYS}
        lines.append(line)
        print(f"{run.name:24s} {code:8s} n0 {line['porosity_initial']:.4f} "
              f"Z0 {line['coordination_initial']:.3f} E {v['young_modulus'] / 1e6:7.2f} MPa "
              f"nu {v['poisson_ratio']:.3f} phi_m {v['peak_friction_angle_deg']:6.2f} "
              f"psi {v['dilatancy_angle_deg']:6.2f} deg, peak at "
              f"{100 * v['axial_strain_at_peak']:.2f} % (to {100 * line['strain_end']:.1f} %)")
    if args.csv:
        header = not (args.append and args.csv.exists())
        with open(args.csv, "w" if header else "a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(lines[0]))
            if header:
                writer.writeheader()
            for line in lines:
                writer.writerow({k: (f"{x:.6g}" if isinstance(x, float) and math.isfinite(x)
                                     else x) for k, x in line.items()})


if __name__ == "__main__":
    main()
