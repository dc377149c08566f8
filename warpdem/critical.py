"""The critical state: whether a shear reached it, its values, and the critical state line of a
set of tests (docs/triaxial.md "Critical state").

A drained shear is at the critical state over its last CRITICAL_WINDOW of axial strain when,
from least-squares lines through the rows of that window against axial strain, the stress
ratio eta = q / p', the mean effective stress p' and the void ratio e each change across the
window by no more than their tolerance:

    |d eta / d eps_a| W <= ETA_TOLERANCE |mean eta|,
    |d p' / d eps_a| W  <= MEAN_STRESS_TOLERANCE mean p',
    |d e / d eps_a| W   <= VOID_RATIO_TOLERANCE,

W the window. The critical values are the window's means: M = mean eta (q / p' at the
critical state), p'_cs, e_cs. Across tests at several pressures the critical state line is the
least-squares fit e_cs = e_Gamma - lambda ln(p'_cs / 1 kPa) (Schofield and Wroth 1968; the
reference pressure 1 kPa, as in Been and Jefferies 1985), and each test's state parameter is
psi = e_0 - (e_Gamma - lambda ln(p'_0 / 1 kPa)) at the start of its shear (Been and Jefferies
1985): negative for a sample denser than critical, which dilates.
"""

import math

import numpy as np

CRITICAL_WINDOW = 0.05
"""Axial strain over which the shear's end must be steady [-]."""
ETA_TOLERANCE = 0.03
"""Largest relative change of q / p' across the window [-]."""
MEAN_STRESS_TOLERANCE = 0.03
"""Largest relative change of p' across the window [-]."""
VOID_RATIO_TOLERANCE = 0.003
"""Largest change of the void ratio across the window [-]."""
REFERENCE_PRESSURE = 1.0e3
"""The pressure of e_Gamma [Pa]."""

KEYS = ("critical_state_reached", "critical_stress_ratio", "critical_mean_stress",
        "critical_void_ratio")
"""The summary's critical-state keys (docs/results.md)."""


def _change(x: np.ndarray, y: np.ndarray) -> float:
    """The change of the least-squares line of ``y`` against ``x`` across the range of ``x``."""
    slope = np.polyfit(x, y, 1)[0]
    return float(slope * (x[-1] - x[0]))


def window_changes(axial_strain: np.ndarray, deviator: np.ndarray, mean_stress: np.ndarray,
                   porosity: np.ndarray, window: float = CRITICAL_WINDOW) -> dict | None:
    """The last ``window`` of axial strain of one shear's rows (|axial strain|, q [Pa], p' [Pa],
    porosity): the means of q/p', p' [Pa] and e over it and their changes across it, from
    least-squares lines against axial strain; None when the shear is shorter than the window
    or has fewer than four rows in it."""
    strain = np.abs(np.asarray(axial_strain, dtype=float))
    if len(strain) < 4 or strain[-1] - strain[0] < window:
        return None
    rows = strain >= strain[-1] - window
    if rows.sum() < 4:
        return None
    x = strain[rows]
    p = np.asarray(mean_stress, dtype=float)[rows]
    eta = np.asarray(deviator, dtype=float)[rows] / p
    n = np.asarray(porosity, dtype=float)[rows]
    e = n / (1.0 - n)
    return {"stress_ratio": float(eta.mean()), "mean_stress": float(p.mean()),
            "void_ratio": float(e.mean()), "stress_ratio_change": _change(x, eta),
            "mean_stress_change": _change(x, p), "void_ratio_change": _change(x, e)}


def critical_values(axial_strain: np.ndarray, deviator: np.ndarray, mean_stress: np.ndarray,
                    porosity: np.ndarray, window: float = CRITICAL_WINDOW) -> dict:
    """The critical-state summary of one shear from its rows (|axial strain|, q [Pa], p'
    [Pa], porosity): ``critical_state_reached`` and, when reached, M, p'_cs [Pa] and e_cs
    (None otherwise, and None for all when the shear is shorter than the window)."""
    out = dict.fromkeys(KEYS)
    w = window_changes(axial_strain, deviator, mean_stress, porosity, window)
    if w is None:
        return out
    eta_mean, p_mean, e_mean = w["stress_ratio"], w["mean_stress"], w["void_ratio"]
    reached = (abs(w["stress_ratio_change"]) <= ETA_TOLERANCE * abs(eta_mean)
               and abs(w["mean_stress_change"]) <= MEAN_STRESS_TOLERANCE * p_mean
               and abs(w["void_ratio_change"]) <= VOID_RATIO_TOLERANCE)
    out["critical_state_reached"] = bool(reached)
    if reached:
        out.update(critical_stress_ratio=eta_mean, critical_mean_stress=p_mean,
                   critical_void_ratio=e_mean)
    return out


def critical_state_line(mean_stress: list[float], void_ratio: list[float]) -> dict:
    """e_Gamma and lambda of e = e_Gamma - lambda ln(p' / 1 kPa) through critical states at
    ``mean_stress`` [Pa] and ``void_ratio`` (at least two pressures; None otherwise)."""
    p = np.asarray(mean_stress, dtype=float)
    e = np.asarray(void_ratio, dtype=float)
    if len(p) < 2 or np.ptp(np.log(p)) == 0.0:
        return {"e_gamma": None, "lambda": None}
    slope, intercept = np.polyfit(np.log(p / REFERENCE_PRESSURE), e, 1)
    return {"e_gamma": float(intercept), "lambda": float(-slope)}


def state_parameter(void_ratio: float, mean_stress: float, line: dict) -> float | None:
    """psi = e_0 - e_cs(p'_0) of a sample at ``void_ratio`` under ``mean_stress`` [Pa] against
    the critical state ``line`` (None without one)."""
    if line.get("e_gamma") is None:
        return None
    return float(void_ratio - (line["e_gamma"] - line["lambda"]
                               * math.log(mean_stress / REFERENCE_PRESSURE)))
