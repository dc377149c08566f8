"""``python -m warpdem calibrate``: the paper's calibration procedure (section 4.5), automated.

Given target E, nu, phi_m and psi at one confining pressure:
1. alpha (material.stiffness_ratio) for nu (nu falls with alpha);
2. Y (material.young_modulus) for E (E is about proportional to Y: a scaling step, then a
   secant search);
3. phi (material.friction_angle_deg) for psi, then alpha_r (material.rolling_stiffness) for
   phi_m (both responses grow with their parameter), looping over 3 and 4 until all four values
   are within tolerance or the test budget is spent.
Each step is a 1-D search: bracket the target by stepping from the current value, then secant
steps safeguarded by bisection. Steps 3-4 change only post-consolidation settings, so they
reuse one prepared sample (see apps/sweep.py); steps 1-2 prepare anew for each test.
Failure modes, detected and logged: a response that does not bracket the target within the
parameter's range (target unreachable, or the response is not monotonic there), and a
bracket whose ends contradict the expected direction (noise from the random sample larger than
the effect): the search then keeps the best test so far and says so.
"""

import csv
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

from warpdem.config import ConfigError, build_config, config_to_toml

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Knob:
    """One calibrated parameter and the value it controls."""

    key: str
    target: str
    increasing: bool
    """True if the response grows with the parameter."""
    low: float
    high: float
    multiplicative: bool


KNOBS = {
    "poisson_ratio": Knob("material.stiffness_ratio", "poisson_ratio", False, 0.01, 2.0, True),
    "young_modulus": Knob("material.young_modulus", "young_modulus", True, 1e6, 1e12, True),
    "dilatancy_angle_deg": Knob("material.friction_angle_deg", "dilatancy_angle_deg", True,
                                1.0, 80.0, False),
    "peak_friction_angle_deg": Knob("material.rolling_stiffness", "peak_friction_angle_deg",
                                    True, 0.0, 5.0, False),
}
TARGET_NAMES = list(KNOBS)


@dataclass
class Calibration:
    """State of one calibration run."""

    values: dict
    """Current config as a nested dict."""
    targets: dict
    tolerances: dict
    budget: int
    out: Path
    runner: object
    history: list = field(default_factory=list)
    cache: dict = field(default_factory=dict)
    """Summaries by resolved config: a parameter set is never run twice."""

    def config(self, overrides: dict | None = None):
        values = {t: dict(v) for t, v in self.values.items()}
        for dotted, value in (overrides or {}).items():
            table, key = dotted.split(".")
            values[table][key] = value
        return build_config(values)

    def evaluate(self, overrides: dict) -> dict:
        config = self.config(overrides)
        key = config_to_toml(config)
        if key in self.cache:
            return self.cache[key]
        if len(self.history) >= self.budget:
            raise BudgetSpent()
        index = len(self.history)
        summary = self.runner.run(config, self.out / f"test{index:03d}")
        self.cache[key] = summary
        row = {"test": index, **{k: self._get(config, k) for k in
                                 (kn.key for kn in KNOBS.values())},
               **{name: summary[name] for name in TARGET_NAMES}}
        self.history.append(row)
        log.info("calibrate: test %d %s -> %s", index,
                 {k.split(".")[1]: v for k, v in overrides.items()},
                 {n: round(summary[n], 4) if summary[n] == summary[n] else None
                  for n in TARGET_NAMES})
        return summary

    @staticmethod
    def _get(config, dotted: str):
        table, key = dotted.split(".")
        return getattr(getattr(config, table), key)

    def error(self, name: str, value: float) -> float:
        """Signed error over tolerance (|e| <= 1 is within tolerance)."""
        return (value - self.targets[name]) / self.tolerances[name]

    def within(self, summary: dict, names) -> bool:
        return all(abs(self.error(n, summary[n])) <= 1.0 for n in names)

    def set(self, dotted: str, value) -> None:
        table, key = dotted.split(".")
        self.values[table][key] = value


class BudgetSpent(RuntimeError):
    """The test budget is used up."""


def search(cal: Calibration, knob: Knob, start: float, current: dict | None = None) -> dict:
    """Move ``knob`` until its target is within tolerance; returns the best summary."""
    name = knob.target
    x0 = start
    f0 = cal.evaluate({knob.key: x0}) if current is None else current
    best = (abs(cal.error(name, f0[name])), x0, f0)
    if abs(cal.error(name, f0[name])) <= 1.0:
        return f0
    # bracket: step in the direction that reduces the error
    direction = 1.0 if (f0[name] < cal.targets[name]) == knob.increasing else -1.0
    step = 2.0 if knob.multiplicative else max(0.25 * (knob.high - knob.low) / 4, 1e-6)
    a, fa = x0, f0[name]
    b, fb = None, None
    x = x0
    for _ in range(6):
        x = x * step ** direction if knob.multiplicative else x + direction * step
        x = min(max(x, knob.low), knob.high)
        summary = cal.evaluate({knob.key: x})
        if abs(cal.error(name, summary[name])) < best[0]:
            best = (abs(cal.error(name, summary[name])), x, summary)
        if abs(cal.error(name, summary[name])) <= 1.0:
            cal.set(knob.key, x)
            return summary
        if (summary[name] - cal.targets[name]) * (fa - cal.targets[name]) < 0:
            b, fb = x, summary[name]
            break
        moved_right_way = (summary[name] - fa) * direction * (1 if knob.increasing else -1) > 0
        if not moved_right_way:
            log.warning("calibrate: %s did not move %s as expected between %.4g and %.4g "
                        "(non-monotonic response, or sample noise larger than the effect)",
                        name, "up" if direction * (1 if knob.increasing else -1) > 0 else "down",
                        a, x)
        a, fa = x, summary[name]
        if x in (knob.low, knob.high):
            break
    if b is None:
        log.warning("calibrate: could not bracket %s = %g with %s in [%g, %g]; keeping the "
                    "best test", name, cal.targets[name], knob.key, knob.low, knob.high)
        cal.set(knob.key, best[1])
        return best[2]
    # secant (in log space for multiplicative knobs), safeguarded by bisection
    for _ in range(8):
        ta, tb = (math.log(a), math.log(b)) if knob.multiplicative else (a, b)
        t = tb - (fb - cal.targets[name]) * (tb - ta) / (fb - fa) if fb != fa else 0.5 * (ta + tb)
        if not (min(ta, tb) < t < max(ta, tb)):
            t = 0.5 * (ta + tb)
        x = math.exp(t) if knob.multiplicative else t
        summary = cal.evaluate({knob.key: x})
        value = summary[name]
        if abs(cal.error(name, value)) < best[0]:
            best = (abs(cal.error(name, value)), x, summary)
        if abs(cal.error(name, value)) <= 1.0:
            break
        if (value - cal.targets[name]) * (fa - cal.targets[name]) < 0:
            b, fb = x, value
        else:
            a, fa = x, value
    cal.set(knob.key, best[1])
    return best[2]


def calibrate(base: dict, targets: dict, tolerances: dict, budget: int, out: Path, runner,
              loops: int = 4) -> dict:
    """Run the procedure; returns {'config', 'summary', 'history', 'converged'}."""
    cal = Calibration(base, targets, tolerances, budget, out, runner)
    summary = None
    converged = False
    try:
        for name in ("poisson_ratio", "young_modulus"):
            knob = KNOBS[name]
            summary = search(cal, knob, cal._get(cal.config(), knob.key), summary)
        for _ in range(loops):
            for name in ("dilatancy_angle_deg", "peak_friction_angle_deg"):
                knob = KNOBS[name]
                summary = search(cal, knob, cal._get(cal.config(), knob.key), summary)
            if cal.within(summary, TARGET_NAMES):
                converged = True
                break
    except BudgetSpent:
        log.warning("calibrate: budget of %d tests spent before every value was within "
                    "tolerance", budget)
    if summary is not None and cal.within(summary, TARGET_NAMES):
        converged = True
    return {"config": cal.config(), "summary": summary, "history": cal.history,
            "converged": converged}


def parse_targets(items: list[str]) -> dict:
    """``name=value`` pairs for the four targets."""
    targets = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--target {item!r}: must be name=value")
        name, raw = item.split("=", 1)
        if name not in KNOBS:
            raise ConfigError(f"--target {name!r}: must be one of {', '.join(TARGET_NAMES)}")
        try:
            targets[name] = float(raw)
        except ValueError:
            raise ConfigError(f"--target {item!r}: the value must be a number") from None
    missing = [n for n in TARGET_NAMES if n not in targets]
    if missing:
        raise ConfigError(f"--target: missing {', '.join(missing)}")
    return targets


def write_history(path: Path, history: list[dict]) -> None:
    if not history:
        return
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(history[0]))
        writer.writeheader()
        writer.writerows(history)

