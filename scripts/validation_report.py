"""Chende sand validation report: every table and figure of docs/validation.md from real runs.

    mpirun -n 2 python scripts/validation_report.py --output-dir runs/validation \
        --report docs/validation.md

Runs, in-process on all ranks, each stage a set of triaxial tests in its own directory under
--output-dir, named as ``sweep`` names them (a finished test, one with summary.json, is read
back, so a rerun resumes and tests run by hand with the same settings count):
- table1/: the paper's Table 1 parameters (preset paper) at its conditions (10,000 particles,
  7.3 /s, I = 1.1e-4, to 20 %), compression and extension at 100, 300 and 500 kPa, and the
  Mohr-Coulomb envelope of the compression peaks (Figure 14);
- calibration/: phi and alpha_r against the experiment's five angles (phi_m at 100 and 500 kPa,
  psi at 100, 300 and 500 kPa; the experiment gives no E or nu, so alpha and Y keep their
  Table 1 values), one parameter set for all pressures (warpdem/apps/calibrate.py, as
  ``warpdem calibrate`` runs it: tests in calibration/tests/), 10,000 particles at I = 1.1e-3,
  a budget of 27 tests;
- verification/: the calibration's best set, rounded to 0.001 deg and 1e-4, at the paper's
  conditions in compression at 100, 300 and 500 kPa;
- studies/: the paper's parametric studies (Figures 6, 7, 9, 11) over Y/sigma_r, alpha, phi
  and alpha_r, at reduced resolution (preset quick: 2,000 particles, I = 1e-3);
then writes the tables and figures (``--report`` markdown, figures beside it in a folder).
``--preset tiny`` runs every stage at the tiny preset in about a minute (used in CI);
``--report-only`` writes the report from the tests finished so far (missing ones: n/a).
"""

import argparse
import json
import math
import sys
from pathlib import Path

REFERENCE = Path(__file__).resolve().parents[1] / "docs" / "reference" / "chende-sand.json"
"""The paper's Chende sand values (its Tables 1 and 3, section 5)."""
CALIBRATION_BUDGET = 27
"""Tests of the calibration stage (nine parameter sets at three pressures)."""
VERIFY_DECIMALS = {"material.friction_angle_deg": 3, "material.rolling_stiffness": 4}
"""Decimals the calibrated values keep in the verification tests."""
CHENDE_TARGETS = ["peak_friction_angle_deg@100e3=36.2", "peak_friction_angle_deg@500e3=34.7",
                  "dilatancy_angle_deg@100e3=12.8", "dilatancy_angle_deg@300e3=10.1",
                  "dilatancy_angle_deg@500e3=9.7"]
"""The experiment's five angles, each within the default 1 deg."""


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


STAGES = {
    "studies": ("quick", ["test.strain_rate=70.0"]),  # the rate the studies ran at
    "calibration": ("paper", ["test.strain_rate=73.0"]),
    "table1": ("paper", []),
    "verification": ("paper", []),
}
"""Per stage: (preset, settings) giving its resolution."""

MISSING = {"young_modulus": None, "young_modulus_over_y": None, "poisson_ratio": None,
           "chang_poisson_ratio": None, "peak_friction_angle_deg": None,
           "dilatancy_angle_deg": None, "porosity_initial": None, "peak_deviator_stress": None}
"""Values of a test not run yet (``--report-only``)."""


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", help="one preset for every stage instead of STAGES "
                        "(tiny: the CI check)")
    parser.add_argument("--report-only", action="store_true",
                        help="run nothing; report the tests finished so far")
    parser.add_argument("--output-dir", default="runs/validation")
    parser.add_argument("--report", help="markdown file to write (figures go beside it)")
    parser.add_argument("--set", action="append", default=[])
    args = parser.parse_args(argv)

    import warp as wp

    wp.config.quiet = True
    from mpi4py import MPI

    from warpdem.apps import calibrate, sweep
    from warpdem.cli import _setup_logging
    from warpdem.config import load_config

    comm = MPI.COMM_WORLD
    _setup_logging(comm.rank, comm.size, False)
    small = args.preset == "tiny"
    stages = {name: (args.preset, []) for name in STAGES} if args.preset else STAGES
    out = Path(args.output_dir)
    runner = sweep.group_runner(comm, comm.size)  # prepared samples shared by the stages
    base_sets = list(args.set)
    results: dict = {"preset": args.preset, "stages": stages, "ranks": comm.size,
                     "studies": {}}

    def stage_sets(stage: str) -> tuple[str, list[str]]:
        preset, sets = stages[stage]
        return preset, sets + base_sets

    def run_stage(stage: str, directory: str, sets: list[str], vary: list) -> list[dict]:
        """The tests of one stage (sweep naming), run unless --report-only; their rows."""
        preset, stage_set = stage_sets(stage)
        tests = sweep.plan({"config": None, "preset": preset, "set": stage_set + sets}, vary,
                           False)
        if not args.report_only:
            return sweep.run_sweep(comm, tests, out / directory, None, runner)
        rows = []
        for test in tests:
            path = out / directory / test["name"] / "summary.json"
            summary = json.loads(path.read_text()) if path.is_file() else dict(MISSING)
            rows.append({"name": test["name"], **test["values"], **summary})
        return rows

    reference = json.loads(REFERENCE.read_text()) if REFERENCE.is_file() else None
    preset, sets = stage_sets("calibration")
    start = load_config(None, preset, sets)
    calibration_dir = out / "calibration"
    saved = calibration_dir / "result.json"
    items = CHENDE_TARGETS[:1] + CHENDE_TARGETS[2:4] if small else CHENDE_TARGETS
    targets = calibrate.parse_targets(items, start.test.confining_pressure)
    free = calibrate.parse_free([])
    if args.report_only:
        results["calibration"] = json.loads(saved.read_text())
    else:
        pressures = sorted({t.pressure for t in targets})

        def configs(params: dict) -> list:
            assigned = [f"{k}={v!r}" for k, v in params.items()]
            return [load_config(None, preset, sets + assigned +
                                [f"test.confining_pressure={p!r}"]) for p in pressures]

        budget = len(pressures) * 3 if small else CALIBRATION_BUDGET
        cal = calibrate.run_calibration(comm, configs, targets, free, budget, calibration_dir,
                                        comm.size)
        results["calibration"] = {
            "targets": [vars(t) | {"label": t.label} for t in targets],
            "converged": cal["converged"], "reason": cal["reason"], "tests": cal["tests"],
            "history": cal["history"], **{k.split(".")[1]: v for k, v in cal["values"].items()}}
        if comm.rank == 0:
            saved.write_text(json.dumps(results["calibration"], indent=1, default=float))
    cal = results["calibration"]
    calibrated = [f"{key}={round(cal[key.split('.')[1]], decimals)!r}"
                  for key, decimals in VERIFY_DECIMALS.items()]
    results["calibrated_sets"] = calibrated
    pressures = [100e3, 300e3] if small else [100e3, 300e3, 500e3]
    p_vary = ("test.confining_pressure", pressures)
    rows = run_stage("table1", "table1", [], [("test.mode", ["compression", "extension"]),
                                               p_vary])
    for mode in ("compression", "extension"):
        results["studies"][f"table1_{mode}"] = {
            "key": "test.confining_pressure", "rows": [r for r in rows if r["test.mode"] == mode]}
    results["studies"]["verification"] = {
        "key": "test.confining_pressure",
        "rows": run_stage("verification", "verification", calibrated, [p_vary])}
    # the studies last: they are at reduced resolution
    for study, (key, values, fixed) in studies(small).items():
        sets = [f"{k}={v!r}" for k, v in fixed.items() if k != key]
        results["studies"][study] = {"key": key, "rows": run_stage(
            "studies", f"studies/{study}", sets, [(key, values)])}
    if comm.rank == 0:
        (out / "results.json").write_text(json.dumps(results, indent=1, default=float))
        if args.report:
            write_report(Path(args.report), out, results, reference, start)
    return 0


STUDY_DIRS = {"table1_compression": "table1", "table1_extension": "table1",
              "verification": "verification"}
"""Directories of the stages that are not under studies/."""


def _mega(value):
    return None if value is None else value / 1e6


def _fmt(value, digits=3):
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return f"{value:.{digits}g}"


def _beside(title: str, rows: list[dict], reference: dict) -> list[str]:
    """Compression angles of ``rows`` beside the paper's DEM and the experiment, and the
    Mohr-Coulomb angle of their peaks."""
    from warpdem.apps import sweep

    tc = {r["test.confining_pressure"]: r for r in rows}
    lines = [f"## {title}", "",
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
    done = [r for r in tc.values() if r["peak_deviator_stress"] is not None]
    if len(done) >= 2:
        phi, _, _ = sweep.mohr_envelope(done)
        mc = reference["triaxial_compression"]["mohr_coulomb_mean_friction_angle_deg"]
        lines += ["", f"Mohr-Coulomb envelope of the {len(done)} compression peaks here: "
                  f"{phi:.1f} deg (paper DEM {mc['paper_dem']}, experiment {mc['experiment']})."]
    return lines + [""]


def write_report(path: Path, out: Path, results: dict, reference, start) -> None:
    """Markdown tables and figures (PNG beside the report)."""
    from warpdem.apps import sweep

    figures = path.parent / (path.stem + "_figures")
    figures.mkdir(parents=True, exist_ok=True)
    from warpdem.config import load_config

    preset_flag = f" --preset {results['preset']}" if results["preset"] else ""
    lines = ["# Chende sand validation", "",
             f"Generated by `mpirun -n {results['ranks']} python scripts/validation_report.py"
             f"{preset_flag} --report {path}` (all runs of this page; rerun it to regenerate "
             "every table and figure; finished tests are reused).", "",
             "Resolution of each stage (the paper: 10,000 particles, I <= 1e-4):", "",
             "| stage | preset and settings | particles | strain rate | inertial number at "
             "100 kPa | axial strain |", "|---|---|---|---|---|---|"]
    for stage, (preset, sets) in results["stages"].items():
        c = load_config(None, preset, list(sets))
        inertial = c.test.strain_rate * math.sqrt(c.material.density * c.sample.radius_mean**2
                                                  / 1e5)
        lines.append(f"| {stage} | `{preset}` {' '.join(sets)} | {c.sample.particles} | "
                     f"{c.test.strain_rate:g} /s | {inertial:.1e} | "
                     f"{100 * c.test.axial_strain:g} % |")
    lines.append("")
    for study, data in results["studies"].items():
        key, rows = data["key"], data["rows"]
        sub = out / STUDY_DIRS.get(study, f"studies/{study}")
        done = [r for r in rows if r["peak_friction_angle_deg"] is not None]
        plots = sweep.write_sweep_plots(sub, done, [key]) if done and key != "none" else []
        lines += [f"## {study.replace('_', ' ')}", "",
                  f"| {key} | E [MPa] | E/Y | nu | Chang nu | phi_m [deg] | psi [deg] | "
                  "porosity |", "|---|---|---|---|---|---|---|---|"]
        for r in rows:
            lines.append(f"| {r[key]:g} | {_fmt(_mega(r['young_modulus']))} | "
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
        for stage, title in (("table1_compression", "Table 1 parameters beside the paper"),
                             ("verification", "The calibrated set beside the experiment")):
            lines += _beside(title, results["studies"][stage]["rows"], reference)
    cal = results["calibration"]
    labels = [t["label"] for t in cal["targets"]]
    lines += ["## Calibration against the experiment", "",
              "Targets (experiment, each within its tolerance): " + ", ".join(
                  f"{t['label']} = {t['value']:g} +- {t['tolerance']:g}" for t in cal["targets"])
              + "; free: phi in [10, 40] deg and alpha_r in [0, 1.5]; alpha and Y keep their "
              "Table 1 values (the experiment gives no E or nu). One parameter set for all "
              "pressures, searched by warpdem/apps/calibrate.py.",
              f"Result after {cal['tests']} tests: "
              f"{'converged' if cal['converged'] else 'not converged (' + cal['reason'] + ')'}"
              f", phi = {cal['friction_angle_deg']:.4g} deg, alpha_r = "
              f"{cal['rolling_stiffness']:.4g} (Table 1: 22 deg, 0.6); the verification tests "
              f"use {', '.join(results['calibrated_sets'])}.", "",
              "| phi [deg] | alpha_r | " + " | ".join(labels) + " | S |",
              "|---|---|" + "---|" * len(labels) + "---|"]
    for h in cal["history"]:
        lines.append(f"| {h['material.friction_angle_deg']:.4g} | "
                     f"{h['material.rolling_stiffness']:.4g} | "
                     + " | ".join(_fmt(h[label]) for label in labels)
                     + f" | {_fmt(h['score'])} |")
    lines.append("")
    discussion = Path(__file__).resolve().parents[1] / "docs" / "validation_discussion.md"
    if discussion.is_file() and results["preset"] != "tiny":
        lines += [discussion.read_text()]
    path.write_text("\n".join(lines))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
