"""Macroscopic values of a triaxial test from its recorded series (paper section 3, Figure 3).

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
    """Strains and stresses of the shear rows, relative to the first shear row."""
    phase = np.asarray(series["phase"])
    rows = phase == SHEAR
    lower = np.asarray(series["wall_lower"])[rows]
    upper = np.asarray(series["wall_upper"])[rows]
    length = upper - lower
    strain = np.log(length[0] / length)
    sxx, syy, szz = (np.asarray(series[k])[rows] for k in ("stress_xx", "stress_yy", "stress_zz"))
    lateral = 0.5 * (sxx + syy)
    return {"axial_strain": strain[:, 2], "volumetric_strain": strain.sum(axis=1),
            "axial_stress": szz, "lateral_stress": lateral, "deviator_stress": szz - lateral,
            "porosity": np.asarray(series["porosity"])[rows],
            "coordination_number": np.asarray(series["coordination_number"])[rows]}




def analyze(series: dict, mode: str, elastic_strain: float = ELASTIC_STRAIN,
            window_strain: float = WINDOW_STRAIN) -> dict:
    """E, E50, nu, phi_m, psi of the shear rows of ``series`` (see the module docstring)."""
    c = shear_curves(series)
    ea = np.abs(c["axial_strain"])
    ev = c["volumetric_strain"]
    q = c["deviator_stress"]
    sign = 1.0 if mode == "compression" else -1.0
    q_drive = sign * q
    elastic = ea <= elastic_strain
    young = _slope(ea[elastic], q_drive[elastic])
    dv = _slope(ea[elastic], ev[elastic])
    # nu = -eps_r / eps_a with eps_v = eps_a + 2 eps_r; dv is taken against |eps_a|
    poisson = 0.5 * (1.0 - sign * dv) if math.isfinite(dv) else math.nan
    peak = int(np.argmax(q_drive)) if len(q_drive) else 0
    q_peak = float(q_drive[peak]) if len(q_drive) else math.nan
    young50 = secant_modulus_50(ea[: peak + 1], q_drive[: peak + 1]) if len(q_drive) else math.nan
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


def chang_model(kn: float, alpha: float, radius_mean: float, contacts_per_volume: float):
    """Chang's micromechanical E [Pa] and nu [-] (paper eqs. 13-14) of linear contacts of
    normal stiffness ``kn`` [N/m] and stiffness ratio ``alpha``."""
    diameter = 2.0 * radius_mean
    e = 5.0 * kn * contacts_per_volume * diameter**2 * alpha / (3.0 * (2.0 + 3.0 * alpha))
    return e, (1.0 - alpha) / (2.0 + 3.0 * alpha)


def dimensionless_numbers(config, radius_mean: float, box_size: float) -> dict:
    """The paper's groups (eq. 8): Y/sigma_r, alpha, phi, alpha_r, I, R/H."""
    m, t = config.material, config.test
    inertial = t.strain_rate * math.sqrt(m.density * radius_mean**2 / t.confining_pressure)
    return {"stiffness_number": m.young_modulus / t.confining_pressure,
            "stiffness_ratio": m.stiffness_ratio, "friction_angle_deg": m.friction_angle_deg,
            "rolling_stiffness": m.rolling_stiffness, "inertial_number": inertial,
            "radius_over_box": radius_mean / box_size}
