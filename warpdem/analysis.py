"""Macroscopic values of a test from its recorded series (paper section 3, Figure 3), and the
values of each loading protocol (undrained path, cycles, oedometer, Lode angle; definitions in
docs/protocols.md).

Conventions: compression positive; strains logarithmic, eps_i = ln(L_i0 / L_i) from the start
of shear; axial = z; q = sigma_a - sigma_r with sigma_r the mean lateral wall stress.
Definitions (docs/analysis.md gives the same with their fit ranges):
- E: least-squares slope of q against eps_a over 0 <= |eps_a| <= elastic_strain;
- nu = (1 - d eps_v / d eps_a) / 2 with the slope fitted over the same range;
- E50: secant modulus from the start of shear to where q first reaches half its rise to the
  peak, the crossing interpolated between rows (``secant_modulus_50``);
- phi_m = asin((s1 - s3) / (s1 + s3)) at the peak of that ratio;
- psi = asin(-r / (2 - r)) with r = d eps_v / d|eps_a| at the maximum dilation rate (most
  negative r), r from least-squares slopes over sliding windows of ``window_strain``;
- Chang's model (paper eqs. 13-14): E = 5 k_n N0 D^2 alpha / (3 (2 + 3 alpha)),
  nu = (1 - alpha) / (2 + 3 alpha), k_n = Y R_mean, N0 contacts per unit volume, D mean diameter.
"""

import math

import numpy as np

from warpdem.critical import KEYS as CRITICAL_KEYS
from warpdem.critical import critical_values
from warpdem.fabric import NETWORK_SERIES
from warpdem.phases import SHEAR

ELASTIC_STRAIN = 0.002
"""Default upper end of the elastic fit range [-]."""
WINDOW_STRAIN = 0.01
"""Default width of the sliding window of the dilation rate [-]."""


def _slope(x: np.ndarray, y: np.ndarray) -> float:
    if len(x) < 2 or np.ptp(x) == 0:
        return math.nan
    return float(np.polyfit(x, y, 1)[0])


def secant_modulus_50(ea: np.ndarray, q: np.ndarray) -> float:
    """E50 [Pa]: the secant from the first row to where q first reaches half its rise to the
    peak, q0 + (q_peak - q0) / 2, with the crossing strain interpolated linearly between the
    bracketing rows; ``ea`` |axial strain| and ``q`` the deviator (driving sign) up to the
    peak. NaN without a rise."""
    if len(q) < 2:
        return math.nan
    rise = float(q[-1] - q[0])
    if not rise > 0:
        return math.nan
    half = q[0] + 0.5 * rise
    k = int(np.nonzero(q >= half)[0][0])
    e50 = float(np.interp(half, [q[k - 1], q[k]], [ea[k - 1], ea[k]])) - float(ea[0])
    return 0.5 * rise / e50 if e50 > 0 else math.nan


def shear_curves(series: dict) -> dict:
    """Strains and stresses of the shear rows, relative to the first shear row, and the
    network series where the run recorded them (NaN on rows that did not take them)."""
    phase = np.asarray(series["phase"])
    rows = phase == SHEAR
    lower = np.asarray(series["wall_lower"])[rows]
    upper = np.asarray(series["wall_upper"])[rows]
    length = upper - lower
    strain = np.log(length[0] / length)
    sxx = np.asarray(series["stress_xx"])[rows]
    syy = np.asarray(series["stress_yy"])[rows]
    szz = np.asarray(series["stress_zz"])[rows]
    lateral = 0.5 * (sxx + syy)
    stage = np.asarray(series["stage"])[rows] if "stage" in series else np.zeros(len(sxx), int)
    network = {name: np.asarray(series[name], dtype=float)[rows] for name in NETWORK_SERIES
               if name in series}
    if "shear_strain" in series:  # a sheared cell: the xz component of simple shear
        network |= {"shear_strain": np.asarray(series["shear_strain"], dtype=float)[rows, 1],
                    "shear_stress": np.asarray(series["shear_stress"], dtype=float)[rows, 1]}
    return network | {"axial_strain": strain[:, 2], "volumetric_strain": strain.sum(axis=1),
            "axial_stress": szz, "lateral_stress": lateral, "deviator_stress": szz - lateral,
            "stress_xx": sxx, "stress_yy": syy, "mean_stress": (sxx + syy + szz) / 3.0,
            "porosity": np.asarray(series["porosity"])[rows],
            "coordination_number": np.asarray(series["coordination_number"])[rows],
            "stage": stage}


TRIAXIAL_KEYS = ("young_modulus", "young_modulus_50", "poisson_ratio", "peak_friction_angle_deg",
                 "dilatancy_angle_deg", "peak_deviator_stress", "axial_strain_at_peak",
                 "max_dilation_rate")
"""Keys of ``triaxial_values`` (null in an oedometer test, where they do not apply)."""


def shear_sign(test) -> float:
    """+1 when the shear first shortens the axial axis (compression-like), -1 otherwise."""
    if test.mode == "extension":
        return -1.0
    if test.mode == "stages":
        from warpdem.protocol import stages_for

        return stages_for(test)[0].direction
    return 1.0


def analyze(series: dict, test, elastic_strain: float = ELASTIC_STRAIN,
            window_strain: float = WINDOW_STRAIN) -> dict:
    """Summary values of the shear rows of ``series`` for the test settings ``test`` (a
    TestConfig): the triaxial values below and those of the mode (docs/results.md)."""
    c = shear_curves(series)
    sign = shear_sign(test)
    values = triaxial_values(c, sign, elastic_strain, window_strain,
                             principal=test.mode == "true_triaxial")
    first = c["stage"] == 0
    if not first.all():
        # the elastic fits (and a cyclic test's E50) belong to the first loading: a later
        # stage can come back into the fit range (a reversal, a cycle)
        initial = triaxial_values({k: v[first] for k, v in c.items()}, sign, elastic_strain,
                                  window_strain)
        keys = ["young_modulus", "poisson_ratio"] + (["young_modulus_50"]
                                                     if test.mode == "cyclic" else [])
        values |= {k: initial[k] for k in keys}
    if test.mode == "oedometer":
        values = dict.fromkeys(TRIAXIAL_KEYS, math.nan) | oedometer_values(c)
    if test.mode in SIMPLE_SHEAR_MODES:
        values = dict.fromkeys(TRIAXIAL_KEYS, math.nan) | simple_shear_values(c, test)
        return values | dict.fromkeys(CRITICAL_KEYS) | network_summary(series, c, math.nan)
    if test.drainage == "undrained":
        values |= undrained_values(c, test.confining_pressure)
    if test.mode == "cyclic":
        values |= cyclic_values(c, test)
    if test.mode == "true_triaxial":
        values |= lode_values(c)
    if test.mode == "constant_p" and len(c["mean_stress"]):
        deviation = np.abs(c["mean_stress"] - test.confining_pressure) / test.confining_pressure
        values["mean_stress_deviation_max"] = float(deviation.max())
    if test.drainage == "drained" and test.mode != "cyclic":
        values |= critical_values(c["axial_strain"], c["deviator_stress"], c["mean_stress"],
                                  c["porosity"])
    else:
        values |= dict.fromkeys(CRITICAL_KEYS)
    return values | network_summary(series, c, values.get("axial_strain_at_peak", math.nan))


NETWORK_SUMMARY = ("fabric_anisotropy", "strong_fabric_anisotropy", "normal_force_anisotropy",
                   "tangential_force_anisotropy", "stress_force_fabric", "rattler_fraction",
                   "mechanical_coordination_number")
"""The network series the summary gives at the start, the peak and the end of the shear."""


def network_summary(series: dict, c: dict, peak_strain: float) -> dict:
    """``NAME_initial``, ``NAME_peak``, ``NAME_final`` of each NETWORK_SUMMARY series, and the
    stress ratio q / p there (``stress_ratio_...``, to compare with stress_force_fabric): the
    first and last shear rows that took the network's values, and the one of them nearest the
    peak's axial strain; null without any (docs/results.md)."""
    out = {}
    names = [*NETWORK_SUMMARY, "stress_ratio"]
    rows = np.asarray(series["phase"]) == SHEAR
    taken = np.isfinite(np.asarray(series.get("fabric_anisotropy", np.full(len(rows), np.nan)),
                                   dtype=float)[rows])
    where = np.nonzero(taken)[0]
    if not len(where):
        return {f"{name}_{when}": None for name in names
                for when in ("initial", "peak", "final")}
    p = np.where(c["mean_stress"] != 0.0, c["mean_stress"], np.nan)
    columns = {name: np.asarray(series[name], dtype=float)[rows] for name in NETWORK_SUMMARY}
    columns["stress_ratio"] = c["deviator_stress"] / p
    strain = c["axial_strain"][where]
    nearest = where[int(np.argmin(np.abs(strain - peak_strain)))] if math.isfinite(
        peak_strain) else where[-1]
    for when, row in (("initial", where[0]), ("peak", nearest), ("final", where[-1])):
        for name in names:
            out[f"{name}_{when}"] = float(columns[name][row])
    return out


def principal_stresses(c: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(sigma_1, sigma_2, sigma_3) per row from the three axis stresses (the frictionless
    walls are principal planes) [Pa]."""
    s = np.sort(np.stack([c["stress_xx"], c["stress_yy"], c["axial_stress"]]), axis=0)
    return s[2], s[1], s[0]


def triaxial_values(c: dict, sign: float, elastic_strain: float, window_strain: float,
                    principal: bool = False) -> dict:
    """E, E50, nu, phi_m, psi of shear curves ``c`` (see the module docstring); ``sign`` +1
    for compression, -1 for extension; ``principal``: phi_m from the largest and smallest of
    the three axis stresses (true triaxial) instead of the axial and mean lateral ones."""
    ea = np.abs(c["axial_strain"])
    ev = c["volumetric_strain"]
    q = c["deviator_stress"]
    q_drive = sign * q
    elastic = ea <= elastic_strain
    young = _slope(ea[elastic], q_drive[elastic])
    dv = _slope(ea[elastic], ev[elastic])
    # nu = -eps_r / eps_a with eps_v = eps_a + 2 eps_r; dv is taken against |eps_a|
    poisson = 0.5 * (1.0 - sign * dv) if math.isfinite(dv) else math.nan
    peak = int(np.argmax(q_drive)) if len(q_drive) else 0
    q_peak = float(q_drive[peak]) if len(q_drive) else math.nan
    young50 = secant_modulus_50(ea[: peak + 1], q_drive[: peak + 1]) if len(q_drive) else math.nan
    if principal:
        s1, _, s3 = principal_stresses(c)
    else:
        s1 = np.maximum(c["axial_stress"], c["lateral_stress"])
        s3 = np.minimum(c["axial_stress"], c["lateral_stress"])
    ratio = (s1 - s3) / np.where(s1 + s3 > 0, s1 + s3, np.inf)
    phi = math.degrees(math.asin(min(1.0, float(ratio.max())))) if len(ratio) else math.nan
    rate = math.nan
    if len(ea) > 3 and ea[-1] > window_strain:
        rates = []
        for k in range(len(ea)):
            window = (ea >= ea[k]) & (ea <= ea[k] + window_strain)
            if ea[k] + window_strain > ea[-1]:
                break
            rates.append(_slope(ea[window], ev[window]))
        rates = [r for r in rates if math.isfinite(r)]
        rate = min(rates) if rates else math.nan
    psi = math.nan
    if math.isfinite(rate):
        psi = math.degrees(math.asin(max(-1.0, min(1.0, -rate / (2.0 - rate)))))
    return {"young_modulus": young, "young_modulus_50": young50, "poisson_ratio": poisson,
            "peak_friction_angle_deg": phi, "dilatancy_angle_deg": psi,
            "peak_deviator_stress": sign * q_peak,
            "axial_strain_at_peak": float(c["axial_strain"][peak]) if len(ea) else math.nan,
            "max_dilation_rate": rate}


def pore_pressure(c: dict, confining_pressure: float) -> np.ndarray:
    """Excess pore pressure of a constant-volume test [Pa]: u = sigma_c - sigma'_h, the cell
    pressure at the start of shearing less the effective lateral stress (sigma_c - sigma'_3
    in compression; the total lateral stress of the undrained test it stands for stays
    sigma_c)."""
    return confining_pressure - c["lateral_stress"]


def undrained_values(c: dict, confining_pressure: float) -> dict:
    """The effective stress path of a constant-volume test: the state at the end and the
    phase-transformation point (the minimum of p' inside the path, where the response turns
    from contractive to dilative; null when p' has no such minimum)."""
    p, q = c["mean_stress"], c["deviator_stress"]
    u = pore_pressure(c, confining_pressure)
    out = {"mean_effective_stress_final": float(p[-1]), "deviator_stress_final": float(q[-1]),
           "excess_pore_pressure_final": float(u[-1]),
           "excess_pore_pressure_max": float(u.max()),
           "phase_transformation_mean_stress": math.nan,
           "phase_transformation_deviator_stress": math.nan,
           "phase_transformation_axial_strain": math.nan}
    k = int(np.argmin(p))
    if 0 < k < len(p) - 1 and p[k] < p[0] - 0.01 * confining_pressure:
        out |= {"phase_transformation_mean_stress": float(p[k]),
                "phase_transformation_deviator_stress": float(q[k]),
                "phase_transformation_axial_strain": float(c["axial_strain"][k])}
    return out


def stage_ends(stage: np.ndarray) -> dict:
    """Row index of the last row of each stage present in ``stage`` (a stage's end row)."""
    return {int(s): int(np.nonzero(stage == s)[0][-1]) for s in np.unique(stage)}


LIQUEFACTION_PORE_PRESSURE_RATIO = 0.95
LIQUEFACTION_DOUBLE_AMPLITUDE = 0.05


def cyclic_values(c: dict, test) -> dict:
    """Per-cycle values of a cyclic test (docs/results.md). Cycle k (1-based) runs from the
    end of stage 2k - 2 (a positive reversal) through stage 2k - 1 (to the negative one) to
    the end of stage 2k; stage 0 is the first loading, the last stage the return to zero.
    Secant modulus E_sec = delta q / delta eps_a between the two reversals; damping ratio
    D = W_loop / (4 pi W_s), W_loop = |closed integral of q d eps_a| over the loop and
    W_s = (delta q / 2)(delta eps_a / 2) / 2 the energy stored at the peak."""
    undrained = test.drainage == "undrained"
    ru = pore_pressure(c, test.confining_pressure) / test.confining_pressure
    cycles = loop_values(c["axial_strain"], c["deviator_stress"], c["volumetric_strain"], ru,
                         c["stage"], test.cycles, undrained, "secant_modulus")
    onset = next((row["cycle"] for row in cycles
                  if row["double_amplitude_strain"] >= LIQUEFACTION_DOUBLE_AMPLITUDE
                  or (undrained and row["pore_pressure_ratio_max"]
                      >= LIQUEFACTION_PORE_PRESSURE_RATIO)), None)
    return {"cycles": cycles, "cycles_completed": sum(r["complete"] for r in cycles),
            "liquefaction_cycle": onset}


SIMPLE_SHEAR_MODES = ("simple_shear", "cyclic_simple_shear")
"""Test modes analysed in gamma_xz and tau_xz (``simple_shear_values``)."""
SIMPLE_SHEAR_DOUBLE_AMPLITUDE = 0.075
"""Double-amplitude shear strain of liquefaction in cyclic simple shear [-] (7.5 %)."""


def simple_shear_values(c: dict, test) -> dict:
    """Values of a simple shear in xz (docs/results.md "Simple shear"), from gamma = xz / L_z,
    tau = tau_xz and sigma_v = sigma_zz of the shear rows:
    - shear_modulus G: least-squares slope of tau against gamma over 0 <= gamma <=
      ELASTIC_STRAIN of the first loading;
    - peak_stress_ratio max |tau| / sigma_v and its friction angle atan of it, the shear strain
      there;
    - dilatancy angle psi = atan(max(-d eps_v / d|gamma|)) over sliding windows of
      WINDOW_STRAIN (drained; eps_v compression positive, so dilation is positive);
    - pore_pressure_ratio r_u = 1 - sigma'_v / sigma'_v0 (undrained: its maximum and final);
    - cyclic: per cycle the secant shear modulus, the damping ratio, the double-amplitude
      shear strain and r_u (``loop_values``), and the first cycle where r_u >= 0.95 and where
      the double amplitude reaches 7.5 %, each reported (null when not reached)."""
    gamma, tau, sv = c["shear_strain"], c["shear_stress"], c["axial_stress"]
    ev = c["volumetric_strain"]
    undrained = test.drainage == "undrained"
    ru = vertical_pore_pressure_ratio(c)
    first = c["stage"] == 0
    elastic = first & (np.abs(gamma) <= ELASTIC_STRAIN) & np.isfinite(tau)
    ratio = np.abs(tau) / np.where(sv > 0, sv, np.nan)
    k = int(np.nanargmax(ratio)) if np.isfinite(ratio).any() else 0
    out = {"shear_modulus": _slope(gamma[elastic], tau[elastic]) if elastic.sum() >= 3
           else math.nan,
           "peak_stress_ratio": float(ratio[k]),
           "peak_friction_angle_deg": math.degrees(math.atan(float(ratio[k]))),
           "shear_strain_at_peak": float(gamma[k]),
           "shear_stress_final": float(tau[-1]), "vertical_stress_final": float(sv[-1]),
           "dilatancy_angle_deg": math.nan,
           "pore_pressure_ratio_max": float(ru.max()) if undrained else math.nan,
           "pore_pressure_ratio_final": float(ru[-1]) if undrained else math.nan}
    if not undrained and test.mode == "simple_shear":
        rate = sliding_slope(np.abs(gamma), -ev, WINDOW_STRAIN)
        if np.isfinite(rate).any():
            out["dilatancy_angle_deg"] = math.degrees(math.atan(float(np.nanmax(rate))))
    if test.mode == "cyclic_simple_shear":
        loops = loop_values(gamma, tau, ev, ru, c["stage"], test.cycles, undrained,
                            "secant_shear_modulus")
        out |= {"cycles": loops,
                "cycles_completed": sum(row["complete"] for row in loops),
                "liquefaction_cycle_pore_pressure": next(
                    (row["cycle"] for row in loops if undrained and row["pore_pressure_ratio_max"]
                     >= LIQUEFACTION_PORE_PRESSURE_RATIO), None),
                "liquefaction_cycle_strain": next(
                    (row["cycle"] for row in loops
                     if row["double_amplitude_strain"] >= SIMPLE_SHEAR_DOUBLE_AMPLITUDE), None)}
    return out


def vertical_pore_pressure_ratio(c: dict) -> np.ndarray:
    """r_u = 1 - sigma'_v / sigma'_v0 of the shear rows (sigma'_v0 at the shear's start): the
    excess pore pressure ratio of a constant-volume simple shear [-]."""
    sv = c["axial_stress"]
    return 1.0 - sv / sv[0]


def sliding_slope(x: np.ndarray, y: np.ndarray, width: float) -> np.ndarray:
    """Least-squares slope dy/dx over the rows within ``width`` of x after each row (NaN
    where fewer than 3 rows)."""
    out = np.full(len(x), np.nan)
    for i in range(len(x)):
        window = (x >= x[i]) & (x <= x[i] + width)
        if window.sum() >= 3:
            out[i] = _slope(x[window], y[window])
    return out


def loop_values(strain: np.ndarray, stress: np.ndarray, ev: np.ndarray, ru: np.ndarray,
                stage: np.ndarray, cycles: int, undrained: bool, modulus: str) -> list:
    """Per-cycle rows of a cyclic loading of ``stress`` against ``strain`` (``cyclic_values``'
    cycles, stages and formulas): cycle k runs from the end of stage 2k - 2 through stage
    2k - 1 to the end of stage 2k; ``modulus`` names its secant modulus."""
    ends = stage_ends(stage)
    rows = []
    for k in range(1, cycles + 1):
        if 2 * k - 2 not in ends:
            break
        first = ends[2 * k - 2]
        complete = max(ends) > 2 * k
        last = ends[2 * k] if complete else len(strain) - 1
        loop = slice(first, last + 1)
        row = {"cycle": k, "complete": complete,
               "double_amplitude_strain": float(np.ptp(strain[loop])),
               "pore_pressure_ratio_max": float(ru[loop].max()) if undrained else math.nan}
        if complete:
            low = ends[2 * k - 1]
            d_eps, d_s = float(strain[last] - strain[low]), float(stress[last] - stress[low])
            w_loop = abs(float(np.sum(0.5 * (stress[first + 1: last + 1] + stress[first: last])
                                      * np.diff(strain[loop]))))
            stored = 0.5 * (0.5 * d_s) * (0.5 * d_eps)
            row |= {modulus: d_s / d_eps if d_eps > 0 else math.nan,
                    "damping_ratio": w_loop / (4.0 * math.pi * stored) if stored > 0 else math.nan,
                    "volumetric_strain": math.nan if undrained else float(ev[last]),
                    "pore_pressure_ratio": float(ru[last]) if undrained else math.nan}
        rows.append(row)
    return rows


def _log_slope(stress: np.ndarray, void_ratio: np.ndarray) -> float:
    """-d e / d log10(sigma) by least squares [-]."""
    ok = stress > 0
    return -_slope(np.log10(stress[ok]), void_ratio[ok])


def oedometer_values(c: dict) -> dict:
    """K0 = sigma'_h / sigma'_v at the largest axial stress, the constrained modulus
    M = d sigma'_v / d eps_a and the compression index C_c = -d e / d log10 sigma'_v, both
    fitted over the upper half of the loading (sigma'_v from the middle of its range to its
    largest value), and the swelling index C_s fitted over the whole unloading; e = n / (1 - n)
    with n the box porosity."""
    sv, sh, ea = c["axial_stress"], c["lateral_stress"], c["axial_strain"]
    e = c["porosity"] / (1.0 - c["porosity"])
    top = int(np.argmax(sv))
    load = slice(0, top + 1)
    upper = np.zeros(len(sv), bool)
    upper[load] = sv[load] >= 0.5 * (sv[0] + sv[top])
    unload = slice(top, len(sv))
    return {"k0": float(sh[top] / sv[top]), "axial_stress_reached": float(sv[top]),
            "constrained_modulus": _slope(ea[upper], sv[upper]),
            "compression_index": _log_slope(sv[upper], e[upper]),
            "swelling_index": _log_slope(sv[unload], e[unload]) if len(sv) - top > 2 else math.nan,
            "void_ratio_initial": float(e[0]), "void_ratio_final": float(e[-1])}


def lode_values(c: dict) -> dict:
    """b = (s2 - s3) / (s1 - s3) and the Lode angle theta = atan((2 b - 1) / sqrt(3)) (-30 deg
    in triaxial compression, +30 in extension) at the peak of (s1 - s3) / (s1 + s3)."""
    s1, s2, s3 = principal_stresses(c)
    peak = int(np.argmax((s1 - s3) / np.where(s1 + s3 > 0, s1 + s3, np.inf)))
    b = float((s2[peak] - s3[peak]) / (s1[peak] - s3[peak])) if s1[peak] > s3[peak] else math.nan
    return {"b_value_at_peak": b,
            "lode_angle_deg": math.degrees(math.atan((2.0 * b - 1.0) / math.sqrt(3.0)))}


def chang_model(kn: float, alpha: float, radius_mean: float, contacts_per_volume: float):
    """Chang's micromechanical E [Pa] and nu [-] (paper eqs. 13-14) of linear contacts of
    normal stiffness ``kn`` [N/m] and stiffness ratio ``alpha``."""
    diameter = 2.0 * radius_mean
    e = 5.0 * kn * contacts_per_volume * diameter**2 * alpha / (3.0 * (2.0 + 3.0 * alpha))
    return e, (1.0 - alpha) / (2.0 + 3.0 * alpha)


def dimensionless_numbers(config, radius_mean: float, box_size: float,
                          strain_rate: float | None = None) -> dict:
    """The paper's groups (eq. 8): Y/sigma_r, alpha, phi, alpha_r, I, R/H; I at
    ``strain_rate`` [1/s] (default test.strain_rate; a run passes its stages' fastest rate,
    warpdem/protocol.py ``shear_rate``)."""
    m, t = config.material, config.test
    rate = t.strain_rate if strain_rate is None else strain_rate
    inertial = rate * math.sqrt(m.density * radius_mean**2 / t.confining_pressure)
    return {"stiffness_number": m.young_modulus / t.confining_pressure,
            "stiffness_ratio": m.stiffness_ratio, "friction_angle_deg": m.friction_angle_deg,
            "rolling_stiffness": m.rolling_stiffness, "inertial_number": inertial,
            "radius_over_box": radius_mean / box_size}
