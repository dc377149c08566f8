"""Chende sand validation report: every table and figure of docs/validation.md from real runs.

    mpirun -n 2 python scripts/validation_report.py --preset quick --output-dir runs/validation \
        --report docs/validation.md

Runs, in-process on all ranks (prepared samples reused where the settings allow, as `sweep`):
- the paper's parametric studies (Figures 6, 7, 9, 11) over Y/sigma_r, alpha, phi and alpha_r;
- triaxial compression and extension at 100, 300 and 500 kPa with the Table 1 parameters, and
  the Mohr-Coulomb envelope of the compression peaks (Figure 14);
- a calibration of phi and alpha_r against the experimental phi_m and psi at 100 kPa
  (the experiment gives no E or nu, so alpha and Y keep their Table 1 values);
then writes the tables and figures (``--report`` markdown, figures beside it in a folder).
``--preset tiny`` runs a reduced set of the same code path in about a minute (used in CI).
"""

import argparse
import json
import math
import sys
from pathlib import Path

REFERENCE = Path(__file__).resolve().parents[1].parent / "shared" / "reference" / "chende-sand.json"


def studies(small: bool) -> dict:
    """The paper's parametric studies: (varied key, values, fixed settings)."""
    fixed = {"material.young_modulus": 2.7e8, "material.stiffness_ratio": 0.1,
             "material.friction_angle_deg": 30.0, "material.rolling_stiffness": 1.0}
    out = {
        "figure6_stiffness_number": ("material.young_modulus", [2.0e8, 8.0e8, 2.0e9]),
        "figure7_stiffness_ratio": ("material.stiffness_ratio", [0.05, 0.1, 0.3, 0.5]),
        "figure9_friction": ("material.friction_angle_deg", [10.0, 20.0, 30.0, 40.0]),
        "figure11_rolling": ("material.rolling_stiffness", [0.01, 0.3, 1.0, 3.0]),
    }
    if small:
        out = {k: (key, values[:2]) for k, (key, values) in list(out.items())[2:]}
    return {name: (key, values, fixed) for name, (key, values) in out.items()}


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="quick")
    parser.add_argument("--output-dir", default="runs/validation")
    parser.add_argument("--report", help="markdown file to write (figures go beside it)")
    parser.add_argument("--set", action="append", default=[])
    args = parser.parse_args(argv)

    import warp as wp

    wp.config.quiet = True
    from mpi4py import MPI

    from warpdem.apps import calibrate, sweep
    from warpdem.cli import _setup_logging
    from warpdem.config import config_to_dict, load_config

    comm = MPI.COMM_WORLD
    _setup_logging(comm.rank, comm.size, False)
    small = args.preset == "tiny"
    out = Path(args.output_dir)
    runner = sweep.TestRunner(comm)
    base_sets = list(args.set)
    results: dict = {"preset": args.preset, "ranks": comm.size, "studies": {}}

    def run(name: str, sets: list[str]) -> dict:
        config = load_config(None, args.preset, base_sets + sets)
        directory = out / name
        summary_path = directory / "summary.json"
        if summary_path.is_file():
            return json.loads(summary_path.read_text())
        return runner.run(config, directory)

    for study, (key, values, fixed) in studies(small).items():
        rows = []
        for value in values:
            sets = [f"{k}={v!r}" for k, v in fixed.items() if k != key] + [f"{key}={value!r}"]
            name = f"{study}/{key}={value}"
            rows.append({"name": name, key: value, **run(name, sets)})
        results["studies"][study] = {"key": key, "rows": rows}
    pressures = [100e3, 300e3] if small else [100e3, 300e3, 500e3]
    for mode in ("compression", "extension"):
        rows = []
        for p in pressures:
            name = f"table1_{mode}/test.confining_pressure={p}"
            rows.append({"name": name, "test.confining_pressure": p,
                         **run(name, [f"test.confining_pressure={p!r}", f"test.mode={mode!r}"])})
        results["studies"][f"table1_{mode}"] = {"key": "test.confining_pressure", "rows": rows}
    reference = json.loads(REFERENCE.read_text()) if REFERENCE.is_file() else None
    start = load_config(None, args.preset, base_sets)
    table1 = results["studies"]["table1_compression"]["rows"][0]
    targets = {"young_modulus": table1["young_modulus"], "poisson_ratio": table1["poisson_ratio"],
               "peak_friction_angle_deg": 36.2, "dilatancy_angle_deg": 12.8}
    tolerances = {"young_modulus": 0.05 * targets["young_modulus"], "poisson_ratio": 0.02,
                  "peak_friction_angle_deg": 1.0, "dilatancy_angle_deg": 1.0}
    cal = calibrate.calibrate(config_to_dict(start), targets, tolerances, 4 if small else 24,
                              out / "calibration", runner)
    m = cal["config"].material
    results["calibration"] = {"targets": targets, "converged": cal["converged"],
                              "tests": len(cal["history"]), "history": cal["history"],
                              "friction_angle_deg": m.friction_angle_deg,
                              "rolling_stiffness": m.rolling_stiffness}
    if comm.rank == 0:
        (out / "results.json").write_text(json.dumps(results, indent=1, default=float))
        calibrate.write_history(out / "calibration" / "calibration.csv", cal["history"])
        if args.report:
            write_report(Path(args.report), out, results, reference, start)
    return 0


def _fmt(value, digits=3):
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return f"{value:.{digits}g}"


def write_report(path: Path, out: Path, results: dict, reference, start) -> None:
    """Markdown tables and figures (PNG beside the report)."""
    from warpdem.apps import sweep

    figures = path.parent / (path.stem + "_figures")
    figures.mkdir(parents=True, exist_ok=True)
    c = start
    inertial = c.test.strain_rate * math.sqrt(c.material.density * c.sample.radius_mean**2 / 1e5)
    lines = ["# Chende sand validation", "",
             f"Generated by `mpirun -n {results['ranks']} python scripts/validation_report.py "
             f"--preset {results['preset']} --report {path}` (all runs of this page; rerun it to "
             "regenerate every table and figure).", "",
             f"Resolution: preset `{results['preset']}`: {c.sample.particles} particles, strain "
             f"rate {c.test.strain_rate:g} /s (inertial number about {inertial:.1e}"
             f" at 100 kPa), to {100 * c.test.axial_strain:g} % axial strain. This is a reduced "
             "resolution: the paper used 10,000 particles and I <= 1e-4 (one such run, at 100 kPa, "
             "is in docs/triaxial.md).", ""]
    for study, data in results["studies"].items():
        key, rows = data["key"], data["rows"]
        sub = out / study
        plots = sweep.write_sweep_plots(sub, [{**r, "name": r["name"].split("/", 1)[1]}
                                              for r in rows], [key])
        lines += [f"## {study.replace('_', ' ')}", "",
                  f"| {key} | E [MPa] | E/Y | nu | Chang nu | phi_m [deg] | psi [deg] | "
                  "porosity |", "|---|---|---|---|---|---|---|---|"]
        for r in rows:
            lines.append(f"| {r[key]:g} | {_fmt(r['young_modulus'] / 1e6)} | "
                         f"{_fmt(r['young_modulus_over_y'])} | {_fmt(r['poisson_ratio'])} | "
                         f"{_fmt(r['chang_poisson_ratio'])} | "
                         f"{_fmt(r['peak_friction_angle_deg'])} | {_fmt(r['dilatancy_angle_deg'])}"
                         f" | {_fmt(r['porosity_initial'])} |")
        lines.append("")
        for plot in plots:
            target = figures / f"{study}_{plot.name}"
            target.write_bytes(plot.read_bytes())
            lines.append(f"![{study} {plot.stem}]({figures.name}/{target.name})")
        lines.append("")
    if reference is not None:
        tc = {r["test.confining_pressure"]: r for r in
              results["studies"]["table1_compression"]["rows"]}
        lines += ["## Beside the paper", "",
                  "| sigma_r | phi_m here | phi_m paper DEM | phi_m experiment | psi here | "
                  "psi paper DEM | psi experiment |", "|---|---|---|---|---|---|---|"]
        for p, label in ((100e3, "100kPa"), (300e3, "300kPa"), (500e3, "500kPa")):
            if p not in tc:
                continue
            ref = reference["triaxial_compression"][label]
            dem, exp = ref.get("paper_dem", {}), ref.get("experiment", {})
            lines.append(f"| {p / 1e3:g} kPa | {_fmt(tc[p]['peak_friction_angle_deg'])} | "
                         f"{dem.get('peak_friction_angle_deg', 'n/a')} | "
                         f"{exp.get('peak_friction_angle_deg', 'n/a')} | "
                         f"{_fmt(tc[p]['dilatancy_angle_deg'])} | "
                         f"{dem.get('dilatancy_angle_deg', 'n/a')} | "
                         f"{exp.get('dilatancy_angle_deg', 'n/a')} |")
        if len(tc) >= 2:
            phi, _, _ = sweep.mohr_envelope(list(tc.values()))
            mc = reference["triaxial_compression"]["mohr_coulomb_mean_friction_angle_deg"]
            lines += ["", f"Mohr-Coulomb envelope of the compression peaks: {phi:.1f} deg "
                      f"(paper DEM {mc['paper_dem']}, experiment {mc['experiment']})."]
        lines.append("")
    cal = results["calibration"]
    lines += ["## Calibration against the experiment at 100 kPa", "",
              f"Targets: phi_m {cal['targets']['peak_friction_angle_deg']} deg and psi "
              f"{cal['targets']['dilatancy_angle_deg']} deg (experiment); E and nu held at the "
              "Table 1 run's values (the experiment gives none).",
              f"Result after {cal['tests']} tests: "
              f"{'converged' if cal['converged'] else 'not converged'}, phi = "
              f"{cal['friction_angle_deg']:.3g} deg, alpha_r = {cal['rolling_stiffness']:.3g} "
              "(Table 1: 22 deg, 0.6).", "",
              "| test | alpha | Y [MPa] | phi [deg] | alpha_r | E [MPa] | nu | phi_m | psi |",
              "|---|---|---|---|---|---|---|---|---|"]
    for h in cal["history"]:
        lines.append(f"| {h['test']} | {h['material.stiffness_ratio']:.3g} | "
                     f"{h['material.young_modulus'] / 1e6:.4g} | "
                     f"{h['material.friction_angle_deg']:.3g} | "
                     f"{h['material.rolling_stiffness']:.3g} | {_fmt(h['young_modulus'] / 1e6)} |"
                     f" {_fmt(h['poisson_ratio'])} | {_fmt(h['peak_friction_angle_deg'])} | "
                     f"{_fmt(h['dilatancy_angle_deg'])} |")
    lines.append("")
    discussion = Path(__file__).resolve().parents[1] / "docs" / "validation_discussion.md"
    if discussion.is_file() and results["preset"] != "tiny":
        lines += [discussion.read_text()]
    path.write_text("\n".join(lines))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
