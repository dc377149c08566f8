"""``python -m warpdem sweep``: a set of triaxial tests over values of any config fields.

- Tests are the grid (default) or the zip (``--zip``) of the ``--vary key=v1,v2,...`` lists, on
  top of the base settings (preset, file, ``--set``). Each test has its own directory
  ``DIR/<key>=<value>[,...]`` with the usual triax outputs; ``DIR/sweep.csv`` tables the
  summary values of all tests.
- Tests whose preparation settings are equal share one prepared, consolidated sample: it is
  prepared once, captured in memory (the checkpoint contents) and restored for each test, whose
  own friction, rolling, mode, rate and target strain then apply. Keys that do not affect the
  preparation are PREPARATION_FREE.
- Resumable: a test whose summary.json exists is skipped and its values read back.
- With more ranks than ``--group-size``, the ranks split into groups (MPI communicator split)
  that run different tests at once; every group prepares its own copy of a shared sample (the
  same bits, since generation does not depend on ranks).
"""

import csv
import itertools
import json
import logging
import math
import time
from functools import partial
from pathlib import Path

import numpy as np

from warpdem.config import (ConfigError, config_to_dict, config_to_toml, load_config,
                            parse_assignment)
from warpdem.io import outdir
from warpdem.protocol import boundary_name

log = logging.getLogger(__name__)

PREPARATION_FREE = {"material.friction_angle_deg", "material.rolling_stiffness",
                    "material.rolling_plastic_coefficient", "material.twisting_stiffness",
                    "test.mode", "test.strain_rate", "test.axial_strain", "test.drainage",
                    "test.cyclic_control", "test.cyclic_amplitude", "test.cycles",
                    "test.axial_stress_max", "test.b_value", "test.stages",
                    "test.rate_ramp_steps", "test.shear_strain", "test.cyclic_stress_ratio"}
"""Keys that only act after consolidation (tables ``output`` too); the boundary a test runs
in (a sheared cell for a test that shears it) is part of the preparation key."""

TABLE_KEYS = ["young_modulus", "young_modulus_50", "poisson_ratio", "peak_friction_angle_deg",
              "dilatancy_angle_deg", "porosity_initial", "peak_deviator_stress",
              "inertial_number", "stiffness_number", "chang_young_modulus",
              "chang_poisson_ratio", "young_modulus_over_y", "particles", "steps",
              "wall_time_s"]
MODE_KEYS = ["drainage", "stages_completed", "mean_effective_stress_final",
             "deviator_stress_final", "excess_pore_pressure_final", "excess_pore_pressure_max",
             "phase_transformation_mean_stress", "phase_transformation_deviator_stress",
             "phase_transformation_axial_strain", "cycles_completed", "liquefaction_cycle",
             "shear_modulus", "peak_stress_ratio", "pore_pressure_ratio_max",
             "liquefaction_cycle_pore_pressure", "liquefaction_cycle_strain", "k0",
             "axial_stress_reached", "constrained_modulus", "compression_index",
             "swelling_index", "void_ratio_initial", "void_ratio_final", "b_value_at_peak",
             "lode_angle_deg", "mean_stress_deviation_max",
             "critical_state_reached", "critical_stress_ratio", "critical_mean_stress",
             "critical_void_ratio"]
"""Scalar summary keys of the loading protocols (docs/results.md), in sweep.csv when a test
has them."""


def split_values(text: str) -> list[str]:
    """The comma-separated values of a ``--vary`` list, commas inside brackets or quotes kept
    (``[1, 2],[3, 4]`` is two list values)."""
    parts, depth, quote, start = [], 0, "", 0
    for index, char in enumerate(text):
        if quote:
            quote = "" if char == quote else quote
        elif char in "\"'":
            quote = char
        elif char in "[{":
            depth += 1
        elif char in "]}":
            depth -= 1
        elif char == "," and depth == 0:
            parts.append(text[start:index])
            start = index + 1
    parts.append(text[start:])
    return parts


def parse_vary(items: list[str]) -> list[tuple[str, list]]:
    """``key=v1,v2`` -> [(key, [v1, v2])], values parsed as TOML (validated later); a key
    given twice or a value given twice in one list is refused."""
    out = []
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--vary {item!r}: must be key=v1,v2,...")
        key, raw = item.split("=", 1)
        key = key.strip()
        values = []
        for text in split_values(raw):
            if not text.strip():
                raise ConfigError(f"--vary {item!r}: an empty value")
            values.append(parse_assignment(f"{key}={text}")[key.split('.')[0]][key.split('.')[1]])
        if any(values[i] == values[j] for i in range(len(values)) for j in range(i)):
            raise ConfigError(f"--vary {item!r}: a value is given twice")
        if key in [k for k, _ in out]:
            raise ConfigError(f"--vary {item!r}: {key} is varied twice; give all its values "
                              f"in one --vary")
        out.append((key, values))
    return out


def plan(base_args: dict, vary: list[tuple[str, list]], zipped: bool) -> list[dict]:
    """Every test: name, overrides and validated config (raises ConfigError first)."""
    keys = [k for k, _ in vary]
    if zipped:
        lengths = {len(v) for _, v in vary}
        if len(lengths) != 1:
            raise ConfigError("--zip: every --vary list must have the same length")
        combos = list(zip(*[v for _, v in vary], strict=True))
    else:
        combos = list(itertools.product(*[v for _, v in vary]))
    tests = []
    for combo in combos:
        sets = [f"{k}={_toml(v)}" for k, v in zip(keys, combo, strict=True)]
        config = load_config(base_args["config"], base_args["preset"], base_args["set"] + sets)
        name = ",".join(f"{k}={v}" for k, v in zip(keys, combo, strict=True)).replace("/", "_")
        tests.append({"name": name, "values": dict(zip(keys, combo, strict=True)),
                      "config": config})
    return tests


def _toml(value) -> str:
    if isinstance(value, str):
        return '"' + value + '"'
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value)


def preparation_key(config) -> str:
    """Settings that decide the prepared sample (everything but PREPARATION_FREE and output)."""
    values = json.loads(json.dumps(config_to_dict(config), default=str))
    values.pop("output")
    for dotted in PREPARATION_FREE:
        table, key = dotted.split(".")
        values[table].pop(key)
    values["boundary"] = boundary_name(config)
    return json.dumps(values, sort_keys=True)


class TestRunner:
    """Runs single triaxial tests on a communicator, reusing prepared samples by preparation key.

    Args:
        comm: communicator of the ranks running each test.
    """

    def __init__(self, comm):
        self.comm = comm
        self.prepared: dict[str, dict] = {}
        self.preparations = 0

    def run(self, config, directory: Path) -> dict:
        """Run one test into ``directory`` (collective; apps/triax.py ``run_test``); returns
        its summary. A test that fails (unstable, or a preparation that does not reach its
        goal) keeps its records and returns a summary with ``status`` 'unstable' or
        'preparation failed' and the ``error`` line, so the study goes on with the other
        tests; the other tests of a sample that failed to prepare fail with it."""
        from warpdem.apps.triax import TestFailure, Triaxial, run_test
        from warpdem.io import results

        key = preparation_key(config)
        text = config_to_toml(config)
        prepared = self.prepared.get(key)
        if prepared is None:
            # the first test of a sample shears it where it was prepared: the same bits as
            # a restored copy (a resume is bit-identical); the preparation writes no frames
            test = Triaxial(config, self.comm)
            body = partial(self._prepare_and_shear, test, key, directory)
        elif isinstance(prepared, Exception):
            test = Triaxial(config, self.comm, directory)
            body = partial(_raise, prepared)
        else:
            test = Triaxial.from_state(config, self.comm, directory, prepared)
            test.sim.set_material(config.material)
            body = partial(_shear, test)
        outcome = run_test(test, directory, body, text,
                           results.run_attrs(text, self.comm.size))
        if outcome.code:
            self.prepared.setdefault(key, TestFailure(outcome.summary["status"],
                                                      outcome.summary["error"]))
        return outcome.summary

    def _prepare_and_shear(self, test, key: str, directory: Path) -> dict:
        test.prepare()
        self.prepared[key] = test.state()
        self.preparations += 1
        log.info("sweep: sample prepared for %s (reused by tests with the same "
                 "preparation)", directory.name)
        test.output_dir = directory
        return _shear(test)


def _shear(test) -> dict:
    test.shear()
    return test.summary()


def _raise(error: Exception):
    raise error


IDLE_POLL_S = 0.05
"""How often a rank that waits for other groups checks whether they are done [s]."""


def wait_for_all(comm) -> None:
    """A barrier that sleeps while it waits (collective): a group that ends its tests before
    the others would otherwise spin a core in the blocking collective (MPICH polls), taking
    it from the groups still running."""
    request = comm.Ibarrier()
    while not request.Test():
        time.sleep(IDLE_POLL_S)


def group_runner(comm, size: int) -> "TestRunner":
    """A TestRunner on this rank's group of ``size`` ranks (collective; the caller frees
    ``runner.comm`` when done)."""
    return TestRunner(comm.Split(comm.rank // size, comm.rank))


def run_sweep(comm, tests: list[dict], out: Path, group_size: int | None,
              runner: "TestRunner | None" = None) -> list[dict]:
    """Run (or skip) every test; returns the table rows on every rank of ``comm``. A
    ``runner`` from ``group_runner`` keeps its prepared samples across calls (calibrate's
    rounds); without one, the groups and their runner live for this call only."""
    size = group_size or comm.size
    if comm.size % size:
        raise ConfigError(f"--group-size {size}: must divide the {comm.size} ranks")
    groups = comm.size // size
    color = comm.rank // size
    outdir.verdict_on_rank0(comm, lambda: check_reuse(out, tests))
    own = runner is None
    if own:
        runner = group_runner(comm, size)
    group = runner.comm
    rows = []
    for index, test in enumerate(tests):
        directory = out / test["name"]
        if index % groups != color:
            continue
        summary_path = directory / "summary.json"
        if summary_path.is_file():
            if group.rank == 0:
                log.info("sweep: %s done already, skipped", test["name"])
            rows.append({"name": test["name"], **test["values"],
                         **json.loads(summary_path.read_text())})
            continue
        summary = runner.run(test["config"], directory)
        if summary["status"] == "finished":
            log.info("sweep: %s: phi_m %s deg, psi %s deg", test["name"],
                     _rounded(summary.get("peak_friction_angle_deg")),
                     _rounded(summary.get("dilatancy_angle_deg")))
        else:
            log.warning("sweep: %s: %s: %s", test["name"], summary["status"], summary["error"])
        rows.append({"name": test["name"], **test["values"], **summary})
    if own:
        group.Free()
    wait_for_all(comm)
    every = comm.allgather(rows if (comm.rank % size) == 0 else [])
    merged = {row["name"]: row for part in every for row in part}
    comm.Barrier()
    return [merged[t["name"]] for t in tests if t["name"] in merged]


def _rounded(value) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.2f}"


def check_reuse(out: Path, tests: list[dict]) -> None:
    """ConfigError naming the first test whose folder in ``out`` holds a run of other
    settings than the test asks (a finished test is reused only with its own settings)."""
    for test in tests:
        reason = outdir.stale_test(out / test["name"], config_to_toml(test["config"]))
        if reason is not None:
            raise ConfigError(f"--output-dir {str(out)!r}: test {test['name']!r} there was run "
                              f"with other settings ({reason}): pass --overwrite to start "
                              f"over, or choose another --output-dir")


def test_folders(out: Path) -> list[str]:
    """The folders of ``out`` that hold a test's run (config.toml and results.h5)."""
    if not out.is_dir():
        return []
    return [entry.name for entry in sorted(out.iterdir()) if entry.is_dir()
            and (entry / "config.toml").is_file() and (entry / "results.h5").is_file()]


def failures(rows: list[dict]) -> list[str]:
    """One line per failed test of a study's rows."""
    return [f"test {row['name']!r}: {row['status']}: {row.get('error')}" for row in rows
            if row.get("status", "finished") != "finished"]


def write_critical_state(path: Path, rows: list[dict]) -> dict:
    """critical_state.json: the critical state line through the finished tests that reached
    the critical state, M, and each test's state parameter (warpdem/critical.py); returns
    it."""
    from warpdem.critical import critical_state_line, state_parameter

    reached = [row for row in rows if row.get("critical_state_reached")]
    line = critical_state_line([row["critical_mean_stress"] for row in reached],
                               [row["critical_void_ratio"] for row in reached])
    ratios = [row["critical_stress_ratio"] for row in reached]
    tests = []
    for row in rows:
        n = row.get("porosity_initial")
        e_0 = n / (1.0 - n) if isinstance(n, float) else None
        tests.append({"name": row["name"], "critical_state_reached":
                      row.get("critical_state_reached"), "void_ratio_initial": e_0,
                      "confining_pressure": row.get("confining_pressure"),
                      "state_parameter": state_parameter(e_0, row["confining_pressure"], line)
                      if e_0 is not None and row.get("confining_pressure") else None})
    table = {"tests_at_critical_state": len(reached),
             "critical_stress_ratio": sum(ratios) / len(ratios) if ratios else None,
             **line, "reference_pressure": 1.0e3, "tests": tests}
    with outdir.atomic_path(path) as tmp:
        tmp.write_text(json.dumps(table, indent=2) + "\n")
    return table


def write_table(path: Path, rows: list[dict], keys: list[str]) -> None:
    """sweep.csv: one row per test, the varied values then the summary values."""
    columns = TABLE_KEYS + [k for k in MODE_KEYS if any(k in row for row in rows)] + ["status"]
    with outdir.atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["name", *keys, *columns])
        for row in rows:
            writer.writerow([row["name"], *[row.get(k) for k in keys],
                             *[row.get(k) for k in columns]])


def write_sweep_plots(out: Path, rows: list[dict], keys: list[str]) -> list[Path]:
    """Response curves of all tests; for one varied key the four values against it (with
    Chang's E and nu); for test.confining_pressure the Mohr circles at peak and the envelope."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from warpdem.analysis import shear_curves
    from warpdem.io.results import read_results

    rows = [row for row in rows if row.get("status", "finished") == "finished"]
    plots = out / "plots"
    plots.mkdir(parents=True, exist_ok=True)
    written = []
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(6, 7), sharex=True)
    for row in rows:
        series, _, _ = read_results(out / row["name"] / "results.h5")
        c = shear_curves(series)
        label = ", ".join(f"{k.split('.')[-1]}={row[k]}" for k in keys)
        top.plot(100 * c["axial_strain"], c["deviator_stress"] / 1e3, label=label)
        bottom.plot(100 * c["axial_strain"], 100 * c["volumetric_strain"])
    top.set_ylabel("q [kPa]")
    bottom.set_ylabel("volumetric strain [%]")
    bottom.set_xlabel("axial strain [%]")
    top.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(plots / "responses.png", dpi=110)
    plt.close(fig)
    written.append(plots / "responses.png")
    if len(keys) == 1:
        key = keys[0]
        x = [row[key] for row in rows]
        fig, axes = plt.subplots(2, 2, figsize=(9, 7))
        panels = [("young_modulus_over_y", "E / Y", "chang"), ("poisson_ratio", "nu", "chang_nu"),
                  ("peak_friction_angle_deg", "phi_m [deg]", None),
                  ("dilatancy_angle_deg", "psi [deg]", None)]
        for ax, (name, label, model) in zip(axes.flat, panels, strict=True):
            ax.plot(x, [row[name] if row[name] is not None else math.nan for row in rows],
                    "ko-", label="DEM")
            # (a value read back from a summary.json is None where it is undefined)
            chang = all(row[k] is not None for row in rows
                        for k in ("chang_young_modulus", "young_modulus", "young_modulus_over_y"))
            if model == "chang" and chang:
                ax.plot(x, [row["chang_young_modulus"] / row["young_modulus"]
                            * row["young_modulus_over_y"] for row in rows], "b--",
                        label="Chang eq. 13")
            if model == "chang_nu" and chang:
                ax.plot(x, [row["chang_poisson_ratio"] for row in rows], "b--",
                        label="Chang eq. 14")
            ax.set_xlabel(key)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(plots / "values.png", dpi=110)
        plt.close(fig)
        written.append(plots / "values.png")
    compression = all(row.get("mode") == "compression" for row in rows)
    if "test.confining_pressure" in keys and len(rows) >= 2 and compression:
        written.append(write_mohr(plots / "mohr.png", rows))
    return written


def mohr_envelope(rows: list[dict]) -> tuple[float, np.ndarray, np.ndarray]:
    """Cohesionless Mohr-Coulomb fit: s1 = K s3 by least squares, phi = asin((K-1)/(K+1))."""
    s3 = np.array([row["confining_pressure"] for row in rows], dtype=float)
    s1 = s3 + np.array([row["peak_deviator_stress"] for row in rows], dtype=float)
    k = float(s1 @ s3 / (s3 @ s3))
    return math.degrees(math.asin((k - 1.0) / (k + 1.0))), s1, s3


def write_mohr(path: Path, rows: list[dict]) -> Path:
    import matplotlib.pyplot as plt

    phi, s1, s3 = mohr_envelope(rows)
    fig, ax = plt.subplots(figsize=(7, 4))
    t = np.linspace(0, math.pi, 100)
    for a, b in zip(s1, s3, strict=True):
        centre, radius = 0.5 * (a + b) / 1e3, 0.5 * (a - b) / 1e3
        ax.plot(centre + radius * np.cos(t), radius * np.sin(t), "k-")
    sigma = np.linspace(0, s1.max() / 1e3 * 1.05, 10)
    ax.plot(sigma, sigma * math.tan(math.radians(phi)), "r--",
            label=f"Mohr-Coulomb, phi = {phi:.1f} deg")
    ax.set_xlabel("normal stress [kPa]")
    ax.set_ylabel("shear stress [kPa]")
    ax.set_aspect("equal")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
