"""``python -m warpdem calibrate``: one parameter set fitted to targets at several pressures.

Targets are summary values at confining pressures, each with a tolerance,
``NAME[@PRESSURE]=VALUE[+-TOLERANCE]`` (e.g. ``peak_friction_angle_deg@500e3=34.7+-1``); the
free parameters are config keys with ranges, ``KEY=LOW:HIGH`` (default
material.friction_angle_deg in [10, 40] and material.rolling_stiffness in [0, 1.5]).
The fit is the least-squares problem

    minimise S(x) = sum_k ((f_k(x) - t_k) / tol_k)^2 over the box of the free parameters,

converged when a tested x has every |f_k(x) - t_k| <= tol_k. A parameter set costs one test
per pressure named by the targets.

Search (a trust-region response-surface method with sequential design; no 1-D secant that
creeps): in unit coordinates u of the box,
1. the first design is the centre and one step of a quarter range along each axis (d + 1 sets);
2. every round each target's response f_k is fitted over all finished tests, by least squares
   weighted towards the best set so far (weight 1 / (1 + (|u - u_best| / rho)^2)): linear in
   u, quadratic (with cross terms) once there are twice as many sets as quadratic terms, so
   the fit also averages the sample-to-sample noise of the tests;
3. the model's S is minimised over the trust region |u - u_best|_inf <= rho (4,096 seeded
   random candidates and the best set); the next sets are its minimiser and, with several
   rank groups, the next minimisers at least rho / 2 apart (a batch that runs in parallel);
4. rho doubles (at most 0.5) when a round improves the best S and halves otherwise; the search
   stops converged, when the budget cannot pay another set, or when rho < 1e-3 (the best
   compromise: the targets cannot all be met in the box, or noise dominates).
Every test is a sweep test (warpdem/apps/sweep.py) named by its parameter values and pressure:
finished tests are read back (a calibration run again resumes where it stopped, because the
proposals are a deterministic function of the finished tests), tests whose preparation
agrees reuse one prepared sample, and ``--group-size`` runs tests on rank groups at once.
"""

import csv
import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from warpdem.config import ConfigError

log = logging.getLogger(__name__)

DEFAULT_TOLERANCES = {"young_modulus": ("relative", 0.05), "young_modulus_50": ("relative", 0.05),
                      "poisson_ratio": ("absolute", 0.02),
                      "peak_friction_angle_deg": ("absolute", 1.0),
                      "dilatancy_angle_deg": ("absolute", 1.0),
                      "peak_deviator_stress": ("relative", 0.05), "k0": ("absolute", 0.02),
                      "constrained_modulus": ("relative", 0.05),
                      "compression_index": ("relative", 0.1), "swelling_index": ("relative", 0.1),
                      "excess_pore_pressure_final": ("relative", 0.05),
                      "mean_effective_stress_final": ("relative", 0.05),
                      "phase_transformation_mean_stress": ("relative", 0.05)}
"""Tolerance of a target given without one."""
TARGET_RANGES = {"young_modulus": (0.0, math.inf), "young_modulus_50": (0.0, math.inf),
                 "poisson_ratio": (-1.0, 1.0), "peak_friction_angle_deg": (0.0, 90.0),
                 "dilatancy_angle_deg": (-90.0, 90.0), "peak_deviator_stress": (0.0, math.inf),
                 "k0": (0.0, math.inf), "constrained_modulus": (0.0, math.inf),
                 "compression_index": (0.0, math.inf), "swelling_index": (0.0, math.inf),
                 "excess_pore_pressure_final": (-math.inf, math.inf),
                 "mean_effective_stress_final": (0.0, math.inf),
                 "phase_transformation_mean_stress": (0.0, math.inf)}
"""Open interval of the values a target may take (the physical range of the quantity)."""
OEDOMETER_TARGETS = {"k0", "constrained_modulus", "compression_index", "swelling_index"}
UNDRAINED_TARGETS = {"excess_pore_pressure_final", "mean_effective_stress_final",
                     "phase_transformation_mean_stress"}
DEFAULT_FREE = ["material.friction_angle_deg=10:40", "material.rolling_stiffness=0:1.5"]
CANDIDATES = 4096
MIN_RADIUS = 1e-3


@dataclass(frozen=True)
class Target:
    """A summary value wanted at a confining pressure."""

    name: str
    pressure: float
    """Confining pressure [Pa]."""
    value: float
    tolerance: float

    @property
    def label(self) -> str:
        return f"{self.name}@{self.pressure / 1e3:g}kPa"


@dataclass(frozen=True)
class FreeParameter:
    """A config key searched over [low, high]."""

    key: str
    low: float
    high: float

    def value(self, u: float) -> float:
        return self.low + u * (self.high - self.low)


def parse_targets(items: list[str], default_pressure: float) -> list[Target]:
    """``NAME[@PRESSURE]=VALUE[+-TOLERANCE]`` items -> targets (ConfigError when malformed)."""
    if not items:
        raise ConfigError("--target: give at least one, e.g. peak_friction_angle_deg@100e3=36.2")
    targets = []
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--target {item!r}: must be NAME[@PRESSURE]=VALUE[+-TOLERANCE]")
        left, right = item.split("=", 1)
        name, _, pressure_text = left.partition("@")
        if name not in DEFAULT_TOLERANCES:
            raise ConfigError(f"--target {item!r}: NAME must be one of "
                              f"{', '.join(DEFAULT_TOLERANCES)}")
        value_text, _, tolerance_text = right.partition("+-")
        try:
            value = float(value_text)
            pressure = float(pressure_text) if pressure_text else default_pressure
            kind, default = DEFAULT_TOLERANCES[name]
            tolerance = float(tolerance_text) if tolerance_text else (
                default * abs(value) if kind == "relative" else default)
        except ValueError:
            raise ConfigError(f"--target {item!r}: VALUE, PRESSURE and TOLERANCE must be "
                              f"numbers") from None
        if not (math.isfinite(value) and pressure > 0 and math.isfinite(pressure)
                and tolerance > 0 and math.isfinite(tolerance)):
            raise ConfigError(f"--target {item!r}: needs a finite value, a pressure > 0 and a "
                              f"tolerance > 0")
        targets.append(Target(name, pressure, value, tolerance))
    labels = [t.label for t in targets]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"--target: {', '.join(labels)}: a value is given twice")
    return targets


def check_targets(targets: list[Target], test) -> None:
    """ConfigError for a target outside its quantity's physical range (TARGET_RANGES) or
    one the test mode does not report (docs/results.md)."""
    for t in targets:
        low, high = TARGET_RANGES[t.name]
        if not low < t.value < high:
            raise ConfigError(f"--target {t.name}@{t.pressure:g}={t.value:g}: must be in "
                              f"({low:g}, {high:g})")
        if t.name in OEDOMETER_TARGETS and test.mode != "oedometer":
            raise ConfigError(f"--target {t.name}: only an oedometer test reports it "
                              f"(test.mode = {test.mode!r})")
        if test.mode == "oedometer" and t.name not in OEDOMETER_TARGETS | UNDRAINED_TARGETS:
            raise ConfigError(f"--target {t.name}: an oedometer test does not report it; "
                              f"choose from {', '.join(sorted(OEDOMETER_TARGETS))}")
        if t.name in UNDRAINED_TARGETS and test.drainage != "undrained":
            raise ConfigError(f"--target {t.name}: only an undrained test reports it "
                              f"(test.drainage = {test.drainage!r})")


def parse_free(items: list[str]) -> list[FreeParameter]:
    """``KEY=LOW:HIGH`` items (default DEFAULT_FREE) -> free parameters."""
    free = []
    for item in items or DEFAULT_FREE:
        key, _, span = item.partition("=")
        low_text, _, high_text = span.partition(":")
        try:
            low, high = float(low_text), float(high_text)
        except ValueError:
            raise ConfigError(f"--free {item!r}: must be table.key=LOW:HIGH") from None
        if key.count(".") != 1 or not (math.isfinite(low) and math.isfinite(high) and
                                       low < high):
            raise ConfigError(f"--free {item!r}: must be table.key=LOW:HIGH with LOW < HIGH")
        free.append(FreeParameter(key, low, high))
    if len({p.key for p in free}) != len(free):
        raise ConfigError("--free: a key is given twice")
    return free


def _features(u: np.ndarray, quadratic: bool) -> np.ndarray:
    """Design matrix of the response surface: 1, u_i and, if quadratic, u_i u_j (i <= j)."""
    columns = [np.ones(len(u))] + [u[:, i] for i in range(u.shape[1])]
    if quadratic:
        d = u.shape[1]
        columns += [u[:, i] * u[:, j] for i in range(d) for j in range(i, d)]
    return np.stack(columns, axis=1)


def fit_surface(u: np.ndarray, f: np.ndarray, weights: np.ndarray):
    """Weighted least-squares response surface of the values ``f`` at points ``u``; returns a
    function of points. Quadratic once there are twice as many points as quadratic terms."""
    d = u.shape[1]
    quadratic = len(u) >= 2 * (1 + d + d * (d + 1) // 2)
    a = _features(u, quadratic)
    w = np.sqrt(weights)
    coef = np.linalg.lstsq(a * w[:, None], f * w, rcond=None)[0]
    return lambda points: _features(np.atleast_2d(points), quadratic) @ coef


class Search:
    """The sequential design: finished parameter sets in, next parameter sets out.

    Args:
        targets: the values to fit.
        dimensions: number of free parameters.
        batch: parameter sets proposed per round (the rank groups).
    """

    def __init__(self, targets: list[Target], dimensions: int, batch: int = 1):
        self.targets = targets
        self.d = dimensions
        self.batch = batch
        self.radius = 0.25
        self.points: list[np.ndarray] = []
        self.values: list[np.ndarray] = []
        self.best_score = math.inf
        self.rng = np.random.default_rng(12345)

    def initial(self) -> list[np.ndarray]:
        """The first design: the centre and a quarter-range step along each axis."""
        centre = np.full(self.d, 0.5)
        return [centre] + [centre + 0.25 * np.eye(self.d)[i] for i in range(self.d)]

    def errors(self, values: np.ndarray) -> np.ndarray:
        """(f_k - t_k) / tol_k of one set's values."""
        return np.array([(v - t.value) / t.tolerance for v, t in zip(values, self.targets)])

    def score(self, values: np.ndarray) -> float:
        """S of one set's values (inf when a value is undefined)."""
        e = self.errors(values)
        return float(np.sum(e * e)) if np.all(np.isfinite(e)) else math.inf

    def add(self, points: list[np.ndarray], values: list[np.ndarray]) -> None:
        """Account a finished round; adapt the trust radius."""
        self.points += points
        self.values += values
        best = min(self.score(v) for v in values)
        if self.best_score < math.inf:
            self.radius = min(0.5, 2 * self.radius) if best < self.best_score else (
                0.5 * self.radius)
        self.best_score = min(self.best_score, best)

    def best(self) -> int:
        return int(np.argmin([self.score(v) for v in self.values]))

    def converged(self) -> bool:
        return any(np.all(np.abs(self.errors(v)) <= 1.0) for v in self.values)

    def stalled(self) -> bool:
        return self.radius < MIN_RADIUS

    def propose(self) -> list[np.ndarray]:
        """The next round's parameter sets (unit coordinates)."""
        u = np.array(self.points)
        scores = np.array([self.score(v) for v in self.values])
        usable = np.isfinite(scores)
        centre = u[self.best()]
        distance = np.max(np.abs(u - centre), axis=1)
        weights = 1.0 / (1.0 + (distance / self.radius) ** 2)
        f = np.array(self.values)
        models = [fit_surface(u[usable], f[usable, k], weights[usable])
                  for k in range(len(self.targets))]
        lo = np.clip(centre - self.radius, 0.0, 1.0)
        hi = np.clip(centre + self.radius, 0.0, 1.0)
        candidates = np.vstack([centre, lo + self.rng.random((CANDIDATES, self.d)) * (hi - lo)])
        predicted = np.stack([m(candidates) for m in models], axis=1)
        tol = np.array([t.tolerance for t in self.targets])
        goal = np.array([t.value for t in self.targets])
        model_score = np.sum(((predicted - goal) / tol) ** 2, axis=1)
        chosen: list[np.ndarray] = []
        for index in np.argsort(model_score, kind="stable"):
            x = candidates[index]
            far = all(np.max(np.abs(x - c)) >= 0.5 * self.radius for c in chosen)
            new = np.min(np.max(np.abs(u - x), axis=1)) > 1e-9
            if far and new:
                chosen.append(x)
            if len(chosen) == self.batch:
                break
        if not chosen:  # the model's best is a finished set: shrink and look closer
            self.radius *= 0.5
        return chosen


def calibrate(targets: list[Target], free: list[FreeParameter], budget: int, evaluate,
              batch: int = 1) -> dict:
    """Run the search. ``evaluate(sets)`` runs the tests of a list of parameter-set dicts
    {key: value} and returns, per set, {target label: value}. Returns {'best', 'values',
    'history', 'converged', 'tests', 'reason'}."""
    pressures = sorted({t.pressure for t in targets})
    per_set = len(pressures)
    search = Search(targets, len(free), batch)
    history = []
    tests = 0
    proposal = search.initial()
    reason = "budget"
    while True:
        proposal = proposal[:(budget - tests) // per_set]
        if not proposal:
            break
        sets = [{p.key: p.value(float(x)) for p, x in zip(free, point)} for point in proposal]
        results = evaluate(sets)
        tests += per_set * len(sets)
        values = [np.array([r[t.label] for t in targets], dtype=float) for r in results]
        search.add(proposal, values)
        for params, v in zip(sets, values):
            history.append({**params, **{t.label: float(x) for t, x in zip(targets, v)},
                            "score": search.score(v)})
            log.info("calibrate: %s -> %s (S = %.3g, rho %.3g)",
                     {k.split(".")[1]: round(x, 5) for k, x in params.items()},
                     {t.label: round(float(x), 3) for t, x in zip(targets, v)},
                     search.score(v), search.radius)
        if search.converged():
            reason = "converged"
            break
        proposal = []
        while not proposal and not search.stalled():
            proposal = search.propose()
        if search.stalled():
            reason = "stalled"
            break
    best = search.best() if history else None
    return {"best": history[best] if best is not None else None, "history": history,
            "converged": reason == "converged", "tests": tests, "reason": reason,
            "values": None if best is None else {k: v for k, v in history[best].items()
                                                  if k in {p.key for p in free}}}


def run_calibration(comm, configs, targets: list[Target], free: list[FreeParameter],
                    budget: int, out: Path, group_size: int) -> dict:
    """The calibration as ``calibrate`` runs it (collective): every test a triaxial test in
    ``out/tests/<test_name>`` (finished ones with the same settings are read back, so a rerun
    resumes; a test that failed counts as undefined values, listed in ``failed``), on rank groups
    of ``group_size`` that keep their prepared samples across rounds; ``configs(params)``
    gives the test configs of a parameter set, one per target pressure in ascending order.
    Writes ``out/calibration.csv``; returns ``calibrate``'s result."""
    from warpdem.apps import sweep

    pressures = sorted({t.pressure for t in targets})
    runner = sweep.group_runner(comm, group_size)  # prepared samples kept across the rounds
    failed: list[dict] = []

    def evaluate(sets: list[dict]) -> list[dict]:
        tests = []
        for params in sets:
            for p, config in zip(pressures, configs(params), strict=True):
                tests.append({"name": test_name(params, p), "values": {}, "config": config})
        rows = {row["name"]: row for row in sweep.run_sweep(comm, tests, out / "tests",
                                                            group_size, runner)}
        failed.extend(row for row in rows.values() if row.get("status") != "finished")
        def value(row: dict, name: str) -> float:
            found = row.get(name)  # None: null in a summary read back (not defined there)
            return math.nan if found is None else float(found)

        return [{t.label: value(rows[test_name(params, t.pressure)], t.name) for t in targets}
                for params in sets]

    result = calibrate(targets, free, budget, evaluate, comm.size // group_size)
    runner.comm.Free()
    if comm.rank == 0 and result["best"] is not None:
        write_history(out / "calibration.csv", result["history"])
    return result | {"failed": failed}


def test_name(params: dict, pressure: float) -> str:
    """Directory name of one test: the free values (6 significant digits) and the pressure."""
    text = ",".join(f"{k.split('.')[1]}={v:.6g}" for k, v in params.items())
    return f"{text},p={pressure:g}"


def write_history(path: Path, history: list[dict]) -> None:
    """calibration.csv: one row per parameter set (free values, target values, S)."""
    if not history:
        return
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(history[0]))
        writer.writeheader()
        writer.writerows(history)
