"""Cyclic liquefaction in constant-volume cyclic simple shear (docs/validation.md "Cyclic
liquefaction in simple shear"): a loose and a dense 10,000-sphere periodic cell of the paper's
Chende sand parameters, each prepared once and sheared at several cyclic stress ratios with
``warpdem sweep``; writes the tested values to docs/runs/liquefaction.csv and each cycle's r_u
and double amplitude to docs/runs/liquefaction_cycles.csv.

    .venv/bin/python scripts/liquefaction_study.py [--out runs/liquefaction] [--ranks 1]

Resumable: a sweep run again with the same settings skips the tests whose summary.json
exists, so running this again after an interruption continues where it stopped.
"""

import json
from pathlib import Path

from study_runs import ROOT, RUNS, arguments, sweep_and_analyze, write_table

COMMON = ["--preset", "paper", "--set", "sample.boundary='periodic'",
          "--set", "test.mode='cyclic_simple_shear'", "--set", "test.drainage='undrained'",
          "--set", "test.cyclic_control='stress'", "--set", "test.cycles=40",
          "--set", "test.strain_rate=68.9", "--set", "test.shear_strain=0.1",
          "--set", "output.record_interval=2000"]
"""Undrained (constant volume) stress-controlled cycles at tau = +-CSR sigma'_v0 (100 kPa), at
the quick preset's shear rate (inertial number 1e-3), up to 40 cycles or |gamma| = 10 %."""

SAMPLES = {
    # loose: high friction and a rolling resistance while the radii grow (docs/triaxial.md
    # "Aiming at a porosity"), then densified to the goal by lowering the friction
    "loose": (["--set", "material.generation_friction_angle_deg=45.0",
               "--set", "material.generation_rolling_stiffness=0.3",
               "--set", "prepare.target_porosity=0.42"], "0.15,0.2,0.25,0.3"),
    # dense: the paper's preparation densified to 0.39 (docs/periodic.md "Measured")
    "dense": (["--set", "prepare.target_porosity=0.39"], "0.2,0.25"),
}


def main() -> None:
    args = arguments(__doc__.splitlines()[0], "liquefaction")
    out = Path(args.out)
    rows, cycles = [], []
    for sample, (settings, ratios) in SAMPLES.items():
        tests = sweep_and_analyze([*COMMON, *settings, "--vary",
                                   f"test.cyclic_stress_ratio={ratios}"], out / sample,
                                  args.ranks, "test.cyclic_stress_ratio=*")
        for test in tests:
            summary = json.loads((test / "summary.json").read_text())
            ratio = float(test.name.split("=")[1])
            rows.append({
                "sample": sample, "porosity": summary["porosity_initial"],
                "coordination_number": summary["coordination_number_initial"],
                "cyclic_stress_ratio": ratio, "cycles_completed": summary["cycles_completed"],
                "liquefaction_cycle_pore_pressure": summary["liquefaction_cycle_pore_pressure"],
                "liquefaction_cycle_strain": summary["liquefaction_cycle_strain"],
                "pore_pressure_ratio_max": summary["pore_pressure_ratio_max"],
                "shear_modulus": summary["shear_modulus"], "steps": summary["steps"],
                "wall_time_s": summary["wall_time_s"]})
            for row in summary["cycles"]:
                cycles.append({"sample": sample, "cyclic_stress_ratio": ratio,
                               "cycle": row["cycle"], "complete": row["complete"],
                               "pore_pressure_ratio_max": row["pore_pressure_ratio_max"],
                               "double_amplitude_strain": row["double_amplitude_strain"],
                               "secant_shear_modulus": row.get("secant_shear_modulus"),
                               "damping_ratio": row.get("damping_ratio")})
    write_table("liquefaction.csv", rows)
    write_table("liquefaction_cycles.csv", cycles)
    plot(rows, cycles, RUNS / "liquefaction.png")


def plot(rows: list, cycles: list, path: Path) -> None:
    """The cyclic resistance (CSR against the cycles to r_u >= 0.95; a test that did not
    liquefy drawn at its last cycle with an arrow) and r_u per cycle of every test."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.5))
    for sample, marker in (("loose", "o"), ("dense", "s")):
        mine = [r for r in rows if r["sample"] == sample]
        porosity = mine[0]["porosity"] if mine else float("nan")
        done = [r for r in mine if r["liquefaction_cycle_pore_pressure"] is not None]
        left.semilogx([r["liquefaction_cycle_pore_pressure"] for r in done],
                      [r["cyclic_stress_ratio"] for r in done], "k" + marker + "-",
                      label=f"{sample}, n = {porosity:.3f}", mfc="k" if sample == "loose"
                      else "w")
        for r in mine:
            if r["liquefaction_cycle_pore_pressure"] is None:
                left.annotate("", xy=(1.6 * r["cycles_completed"], r["cyclic_stress_ratio"]),
                              xytext=(r["cycles_completed"], r["cyclic_stress_ratio"]),
                              arrowprops={"arrowstyle": "->"})
                left.plot([r["cycles_completed"]], [r["cyclic_stress_ratio"]], "k" + marker,
                          mfc="w")
        for r in mine:
            mine_cycles = [c for c in cycles if c["sample"] == sample
                           and c["cyclic_stress_ratio"] == r["cyclic_stress_ratio"]]
            right.plot([c["cycle"] for c in mine_cycles],
                       [c["pore_pressure_ratio_max"] for c in mine_cycles],
                       "-" if sample == "loose" else "--",
                       label=f"{sample}, CSR {r['cyclic_stress_ratio']:g}")
    left.set_xlim(2, 100)
    left.set_xlabel("cycles to r_u >= 0.95 (open: not liquefied in the cycles run)")
    left.set_ylabel("CSR = tau / sigma'_v0")
    left.set_title("cyclic resistance, constant-volume DSS, 10,000 spheres")
    left.legend()
    right.axhline(0.95, color="0.6", ls=":")
    right.set_xlabel("cycle")
    right.set_ylabel("largest r_u in the cycle")
    right.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    print(f"wrote {path.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
