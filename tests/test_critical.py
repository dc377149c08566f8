"""Guards warpdem/critical.py: the steady-state test on shears that do and do not reach it, and
the critical state line and state parameter against points on a known line."""

import math

import numpy as np
import pytest

from warpdem import critical


def shear(strain_end: float, decay: float):
    """Rows of a drained shear that approaches q / p' = 1.2 at p' = 150 kPa and e = 0.70 as
    exp(-eps_a / decay) (a dense sample: dilating towards e_cs)."""
    ea = np.linspace(0.0, strain_end, 400)
    approach = np.exp(-ea / decay)
    p = 150e3 * (1.0 - 0.3 * approach)
    q = 1.2 * p * (1.0 - 0.5 * approach)
    e = 0.70 - 0.05 * approach
    return ea, q, p, e / (1.0 + e)


def test_a_shear_at_its_plateau_reaches_the_critical_state():
    """After 20 decay lengths every quantity is steady to 1e-8: reached, with the plateau's
    values to that accuracy."""
    values = critical.critical_values(*shear(0.4, 0.01))
    assert values["critical_state_reached"] is True
    assert values["critical_stress_ratio"] == pytest.approx(1.2, rel=1e-6)
    assert values["critical_mean_stress"] == pytest.approx(150e3, rel=1e-6)
    assert values["critical_void_ratio"] == pytest.approx(0.70, rel=1e-6)


def test_a_shear_still_changing_does_not():
    """Decay length 0.1 over 0.2 of strain: the void ratio still changes by about
    0.05 (e^-1.5 - e^-2) = 4.4e-3 over the last window, above the 3e-3 tolerance."""
    values = critical.critical_values(*shear(0.2, 0.1))
    assert values["critical_state_reached"] is False
    assert values["critical_void_ratio"] is None
    # and a shear shorter than the window is not judged at all
    assert critical.critical_values(*shear(0.03, 0.1))["critical_state_reached"] is None


def test_critical_state_line_and_state_parameter():
    """Critical states on e = 0.9 - 0.03 ln(p' / 1 kPa) give back e_Gamma and lambda; a sample
    at e_0 = 0.65 under 100 kPa has psi = 0.65 - (0.9 - 0.03 ln 100)."""
    p = np.array([100e3, 300e3, 500e3])
    e = 0.9 - 0.03 * np.log(p / 1e3)
    line = critical.critical_state_line(list(p), list(e))
    assert line["e_gamma"] == pytest.approx(0.9, rel=1e-12)
    assert line["lambda"] == pytest.approx(0.03, rel=1e-12)
    psi = critical.state_parameter(0.65, 100e3, line)
    assert psi == pytest.approx(0.65 - (0.9 - 0.03 * math.log(100.0)), rel=1e-12)
    assert critical.critical_state_line([100e3], [0.7]) == {"e_gamma": None, "lambda": None}


def test_a_sweep_writes_the_line_through_its_critical_states(tmp_path):
    """critical_state.json from a sweep's rows: the line through the tests that reached the
    critical state, M their mean ratio, psi for every test (None for a failed one)."""
    import json

    from warpdem.apps.sweep import write_critical_state

    rows = [{"name": f"p={p:g}", "critical_state_reached": True, "critical_stress_ratio": m,
             "critical_mean_stress": p * 1.3, "critical_void_ratio":
             0.9 - 0.03 * math.log(p * 1.3 / 1e3), "porosity_initial": 0.4,
             "confining_pressure": p} for p, m in ((100e3, 1.20), (300e3, 1.22))]
    rows.append({"name": "failed", "status": "unstable", "confining_pressure": 500e3})
    table = write_critical_state(tmp_path / "critical_state.json", rows)
    assert json.loads((tmp_path / "critical_state.json").read_text()) == table
    assert table["tests_at_critical_state"] == 2
    assert table["critical_stress_ratio"] == pytest.approx(1.21)
    assert table["lambda"] == pytest.approx(0.03) and table["e_gamma"] == pytest.approx(0.9)
    e_0 = 0.4 / 0.6
    assert table["tests"][0]["state_parameter"] == pytest.approx(
        e_0 - (0.9 - 0.03 * math.log(100.0)))
    assert table["tests"][2]["state_parameter"] is None
