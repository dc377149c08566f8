"""The critical state at the paper's conditions (docs/validation.md "Critical state at the
paper's conditions"): a dense, a medium and a loose 10,000-sphere periodic cell of the paper's
Table 1 parameters, prepared at 100, 300 and 500 kPa and sheared in drained triaxial
compression at 7.3 /s (I = 1e-4) to 40-50 % axial strain with ``warpdem sweep``; writes each
test's end-of-shear values and the critical-state test's window changes to
docs/runs/critical_state_paper.csv, the critical state line through every test that reached it
to docs/runs/critical_state_paper.json and the curves to docs/runs/critical_state_paper.png.

    .venv/bin/python scripts/critical_state_study.py [--out runs/critical_state] [--ranks 1]

Resumable: a sweep run again with the same settings skips the tests whose summary.json
exists, so running this again after an interruption continues where it stopped.
"""

import json
from pathlib import Path

import numpy as np
from study_runs import RUNS, arguments, sweep_and_analyze, write_table

from warpdem.analysis import shear_curves
from warpdem.apps.sweep import write_critical_state
from warpdem.critical import REFERENCE_PRESSURE, window_changes
from warpdem.io.results import read_results

COMMON = ["--preset", "paper", "--set", "sample.boundary='periodic'",
          "--set", "material.generation_friction_angle_deg=45.0",
          "--set", "material.generation_rolling_stiffness=0.3"]
"""The paper preset (Table 1, 7.3 /s) in a periodic cell, grown with 45 deg and alpha_r 0.3
(docs/triaxial.md "Aiming at a porosity")."""

PRESSURES = ["--vary", "test.confining_pressure=100e3,300e3,500e3"]

SAMPLES = {
    # grown to 10 kPa, consolidated and densified to the goal
    "dense": ["--set", "test.axial_strain=0.5", "--vary", "prepare.target_porosity=0.39",
              *PRESSURES],
    # denser than critical, as it turned out (it dilates)
    "medium": ["--set", "test.axial_strain=0.5", "--vary", "prepare.target_porosity=0.43",
               *PRESSURES],
    # grown slowly straight to sigma_r: the loosest the recipe gives (0.45 is met at once)
    "loose": ["--set", "prepare.max_multiplier=1.0005", "--set", "prepare.expand_stress=0.0",
              "--set", "test.axial_strain=0.4", "--vary", "prepare.target_porosity=0.45",
              *PRESSURES],
}
"""Each sample's settings: its preparation goal, its axial strain and its pressures."""


def main() -> None:
    args = arguments(__doc__.splitlines()[0], "critical_state")
    out = Path(args.out)
    rows, summaries, curves_of = [], [], {}
    for sample, settings in SAMPLES.items():
        tests = sweep_and_analyze([*COMMON, *settings], out / sample, args.ranks,
                                  "prepare.target_porosity=*")
        for test in tests:
            summary = json.loads((test / "summary.json").read_text())
            curves = shear_curves(read_results(test / "results.h5")[0])
            n_0 = summary["porosity_initial"]
            row = {"sample": sample, "confining_kpa": round(summary["confining_pressure"] / 1e3),
                   "porosity_initial": round(n_0, 4),
                   "void_ratio_initial": round(n_0 / (1.0 - n_0), 4),
                   "coordination_initial": round(summary["coordination_number_initial"], 2),
                   "axial_strain_end": round(float(abs(curves["axial_strain"][-1])), 3),
                   "peak_friction_angle_deg": round(summary["peak_friction_angle_deg"], 2),
                   "dilatancy_angle_deg": round(summary["dilatancy_angle_deg"], 2)}
            w = window_changes(curves["axial_strain"], curves["deviator_stress"],
                               curves["mean_stress"], curves["porosity"])
            row |= {"eta_mean_last_window": round(w["stress_ratio"], 4),
                    "eta_change": round(w["stress_ratio_change"] / w["stress_ratio"], 4),
                    "mean_stress_change": round(w["mean_stress_change"] / w["mean_stress"], 4),
                    "void_ratio_change": round(w["void_ratio_change"], 4),
                    "reached": summary["critical_state_reached"]}
            row |= {column: None if summary[key] is None else round(summary[key] / scale, 4)
                    for key, column, scale in (
                        ("critical_stress_ratio", "critical_stress_ratio", 1.0),
                        ("critical_mean_stress", "critical_mean_stress_kpa", 1e3),
                        ("critical_void_ratio", "critical_void_ratio", 1.0))}
            rows.append(row)
            summaries.append({"name": f"{sample}/{test.name}", **summary})
            curves_of[(sample, row["confining_kpa"])] = curves
    # the line, M and each test's psi as `sweep` writes them (critical_state.json)
    table = write_critical_state(RUNS / "critical_state_paper.json", summaries)
    for row, test in zip(rows, table["tests"]):
        psi = test["state_parameter"]
        row["state_parameter"] = None if psi is None else round(psi, 4)
    write_table("critical_state_paper.csv", rows)
    plot(curves_of, table)


def plot(curves_of: dict, line: dict) -> None:
    """q/p' and e against axial strain, and e against p' with the critical state ``line``
    (e_gamma and lambda, as critical_state.json has them)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    colors = {100: "tab:blue", 300: "tab:orange", 500: "tab:green"}
    for (sample, kpa), c in sorted(curves_of.items()):
        style = {"dense": "-", "medium": "--", "loose": ":"}[sample]
        strain = np.abs(c["axial_strain"])
        e = c["porosity"] / (1.0 - c["porosity"])
        label = f"{sample} {kpa} kPa"
        axes[0].plot(strain, c["deviator_stress"] / c["mean_stress"], style,
                     color=colors[kpa], label=label, lw=1)
        axes[1].plot(strain, e, style, color=colors[kpa], label=label, lw=1)
        axes[2].semilogx(c["mean_stress"] / 1e3, e, style, color=colors[kpa], label=label,
                         lw=1)
        axes[2].plot(c["mean_stress"][-1] / 1e3, e[-1], "o", color=colors[kpa])
    if line["e_gamma"] is not None:
        p = np.geomspace(80, 1200, 20)
        e_cs = line["e_gamma"] - line["lambda"] * np.log(p * 1e3 / REFERENCE_PRESSURE)
        axes[2].semilogx(p, e_cs, "k-", lw=2,
                         alpha=0.4, label="critical state line")
    axes[0].set(xlabel="axial strain", ylabel="q / p'")
    axes[1].set(xlabel="axial strain", ylabel="void ratio e")
    axes[2].set(xlabel="p' [kPa]", ylabel="void ratio e")
    axes[2].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(RUNS / "critical_state_paper.png", dpi=110)


if __name__ == "__main__":
    main()
