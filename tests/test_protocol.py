"""Loading protocols: stage lines, the coupled servo axes and the per-mode analysis against
closed forms (warpdem/protocol.py, warpdem/walls/servo.py, warpdem/analysis.py)."""

import math

import numpy as np
import pytest

from warpdem.analysis import cyclic_values, lode_values, oedometer_values, undrained_values
from warpdem.config import ConfigError
from warpdem.config import TestConfig as Settings
from warpdem.protocol import parse_stages, stage_lines, stage_strains, stages_for
from warpdem.walls.servo import AxisControl, WallServo


def test_named_modes_are_stage_lists():
    """Build each mode's stages from its keys: the cyclic test has 2 cycles + 2 stages."""
    cyclic = Settings(mode="cyclic", cyclic_amplitude=0.01, cycles=3, drainage="undrained")
    stages = stages_for(cyclic)
    assert len(stages) == 2 * 3 + 2
    assert [s.value for s in stages] == [0.01, -0.01, 0.01, -0.01, 0.01, -0.01, 0.01, 0.0]
    assert all(rule.kind == "volume" for rule in stages[0].axes[:2])
    assert [s.direction for s in stages[:3]] == [1.0, -1.0, 1.0]
    # path: 0 -> 0.01, 3 x (0.02 + 0.02), back to 0
    assert sum(stage_strains(cyclic, stages)) == pytest.approx(0.01 + 3 * 0.04 + 0.01)
    oedo = stages_for(Settings(mode="oedometer", axial_stress_max=4e5))
    assert [r.kind for r in oedo[0].axes] == ["fixed", "fixed", "rate"]
    assert (oedo[1].until, oedo[1].value, oedo[1].direction) == ("axial_stress", 1e5, -1.0)
    true = stages_for(Settings(mode="true_triaxial", b_value=0.3))[0]
    assert [r.kind for r in true.axes] == ["stress", "b_value", "rate"]
    line = stage_lines(Settings(mode="constant_p"))[0]
    assert parse_stages([line])[0].text() == line.replace("1e5", "100000.0")


def test_stage_lines_keep_the_controls_they_leave_out():
    stages = parse_stages(["x=stress:1e5 y=stress:1e5 z=rate:7.3 until=axial_strain:0.01",
                           "z=rate:-7.3 until=deviator_stress:0", "y=fixed until=steps:10"])
    assert stages[1].axes[:2] == stages[0].axes[:2]
    assert [r.kind for r in stages[2].axes] == ["stress", "fixed", "rate"]
    assert stages[2].axes[2].value == -7.3


def test_repeat_lines_make_cycles():
    """repeat=2x3 adds the two stages before it three more times: 1 + 2 x 4 stages."""
    stages = parse_stages(["x=stress:1e5 y=stress:1e5 z=rate:7.3 until=axial_strain:0.005",
                           "z=rate:-7.3 until=axial_strain:-0.005",
                           "z=rate:7.3 until=axial_strain:0.005", "repeat=2x3"])
    assert len(stages) == 1 + 2 * 4
    assert [s.value for s in stages[1:]] == [-0.005, 0.005] * 4
    for bad, message in (("repeat=3x2", "only 2 come before it"), ("repeat=2", "repeat=KxN"),
                         ("repeat=0x4", "repeat=KxN"), ("repeat=1x200000", "more than")):
        with pytest.raises(ConfigError, match=message):
            parse_stages(["x=stress:1e5 y=stress:1e5 z=rate:7.3 until=axial_strain:0.005",
                          "z=rate:-7.3 until=axial_strain:-0.005", bad])


@pytest.mark.parametrize("lines, message", [
    (["x=stress:1e5 y=stress:1e5 until=steps:10"], "must control every axis (missing z)"),
    (["x=stress:1e5 y=stress:1e5 z=rate:1"], "needs until=KIND:VALUE"),
    (["x=stress y=stress:1e5 z=rate:1 until=steps:1"], "stress needs a value"),
    (["x=stress:-1 y=stress:1e5 z=rate:1 until=steps:1"], "positive stress"),
    (["x=push:1 y=stress:1e5 z=rate:1 until=steps:1"], "unknown axis control 'push'"),
    (["x=stress:1e5 y=stress:1e5 z=rate:0 until=steps:1"], "rate must be non-zero"),
    (["x=stress:1e5 y=stress:1e5 z=stress:1e5 until=axial_strain:0.1"], "needs z=rate:R"),
    (["x=volume y=volume z=fixed until=steps:5"], "needs an axis at a rate"),
    (["x=stress:1e5 y=b_value:1.5 z=rate:1 until=steps:5"], "b_value must be in [0, 1]"),
    (["x=fixed y=b_value:0.5 z=rate:1 until=steps:5"], "one stress axis"),
    (["x=mean_stress:1e5 y=mean_stress:2e5 z=rate:1 until=steps:5"], "share one value"),
    (["x=stress:1e5 y=stress:1e5 z=rate:1 until=steps:2.5"], "whole number"),
    (["x=stress:1e5 y=stress:1e5 z=rate:1 until=time:1"], "until='time:1' must be one of"),
    (["x=stress:1e5 y=stress:1e5 z=rate:1 when=steps:1"], "'when=steps:1' must be x=, y=,"),
])
def test_bad_stage_lines_give_one_error_line(lines, message):
    with pytest.raises(ConfigError) as error:
        Settings(mode="stages", stages=lines)
    assert message in str(error.value) and "\n" not in str(error.value)
    assert str(error.value).startswith("test.stages[0]")


@pytest.mark.parametrize("settings, message", [
    ({"mode": "cyclic"}, "test.cyclic_amplitude = 0.0: must be an axial strain in (0, 0.05]"),
    ({"mode": "cyclic", "cyclic_amplitude": 0.2}, "an axial strain in (0, 0.05]"),
    ({"mode": "cyclic", "cyclic_control": "stress", "cyclic_amplitude": 2e5},
     "a deviator stress in (0, test.confining_pressure)"),
    ({"mode": "cyclic", "cyclic_amplitude": 0.01, "cycles": 0}, "test.cycles = 0"),
    ({"mode": "oedometer", "axial_stress_max": 5e4}, "above test.confining_pressure"),
    ({"mode": "oedometer", "axial_stress_max": 5e5, "drainage": "undrained"},
     "test.drainage = 'undrained': must be 'drained' with test.mode = 'oedometer'"),
    ({"mode": "true_triaxial", "b_value": -0.1}, "test.b_value = -0.1: must be in [0, 1]"),
    ({"mode": "stages"}, "test.stages = []: must be a list of stage lines"),
    ({"mode": "compression", "stages": ["z=rate:1 until=steps:1"]}, "empty unless"),
    ({"drainage": "partly"}, "'drained' or 'undrained'"),
    ({"mode": "cyclic", "cyclic_amplitude": 0.01, "cyclic_control": "time"},
     "'strain' or 'stress'"),
])
def test_bad_protocol_keys_give_one_error_line(settings, message):
    with pytest.raises(ConfigError) as error:
        Settings(**settings)
    assert message in str(error.value) and "\n" not in str(error.value)


def _servo(control, coupling=0.0):
    servo = WallServo(np.zeros(3), np.array([1.0e-3, 1.2e-3, 1.5e-3]), max_velocity=10.0)
    servo.set_stress((0,), 1e5)
    servo.set_strain_rate(2, 50.0)
    servo.set_coupled(1, control, coupling)
    return servo


def test_volume_axes_keep_the_box_volume():
    """x and y follow a z at 50 /s so that Lx Ly Lz stays V0 to rounding, their ratio too."""
    servo = WallServo(np.zeros(3), np.array([1.0e-3, 1.2e-3, 1.5e-3]))
    servo.set_strain_rate(2, 50.0)
    for axis in (0, 1):
        servo.set_coupled(axis, AxisControl.VOLUME)
    v0 = servo.volume
    for _ in range(1000):
        servo.advance(np.zeros(6), np.zeros(6), 1e-5)
    lengths = servo.lengths
    assert lengths[2] == pytest.approx(1.5e-3 * math.exp(-50.0 * 1e-2), rel=1e-12)
    assert np.prod(lengths) == pytest.approx(v0, rel=1e-13)
    assert lengths[1] / lengths[0] == pytest.approx(1.2, rel=1e-13)


def test_mean_stress_and_b_value_goals():
    """Goals from the wall stresses: (3 p - s_x - s_z) for one mean-stress axis; s_3 + b (s_1 -
    s_3) for the b axis (s_3 the goal of the stress axis, s_1 the stress of the rate axis)."""
    forces = np.array([1.0, 1.0, 2.0, 2.0, 3.0, 3.0])
    servo = _servo(AxisControl.MEAN_STRESS, 2e5)
    areas = np.repeat(servo.areas(), 2)
    stress = forces / areas
    servo.advance(forces, np.ones(6), 1e-9)
    assert servo.goal[1] == pytest.approx(3 * 2e5 - stress[0] - stress[4], rel=1e-14)
    servo = _servo(AxisControl.B_VALUE, 0.25)
    servo.advance(forces, np.ones(6), 1e-9)
    assert servo.goal[1] == pytest.approx(1e5 + 0.25 * (stress[4] - 1e5), rel=1e-14)


def test_stress_servo_law_and_its_clamp():
    """warpdem/walls/servo.py's law per wall, with A the face area and v_max dt the step limit:
    delta = clamp((sigma A - F) / K, -v_max dt, v_max dt) (sign(sigma A - F) v_max dt when
    K = 0), T = (1 - stress_damping) delta + memory T_prev, the lower wall moved up by T and the
    upper one down by T. Four walls: a small error, a large one either way (clamped), no
    contact; a non-finite force moves its wall to NaN (the step's stability check stops it)."""
    damping, memory, v_max, dt, goal = 0.25, 0.8, 2.0, 1e-6, 1e5
    upper = np.array([1.0e-3, 1.2e-3, 1.5e-3])
    servo = WallServo(np.zeros(3), upper, stress_damping=damping, memory=memory,
                      max_velocity=v_max)
    servo.set_stress((0, 1), goal)
    servo.previous[:] = [1e-9, -2e-9, 3e-9, 0.0, 5e-9, 6e-9]
    area_x, area_y = upper[1] * upper[2], upper[0] * upper[2]
    stiffness = np.array([1e6, 1e6, 1e6, 0.0, 1e6, 1e6])
    force = np.array([goal * area_x - 1e-4, goal * area_x + 1e3, goal * area_y - 1e3,
                      goal * area_y + 1.0, 0.0, 0.0])
    limit = v_max * dt
    delta = [1e-4 / 1e6, -limit, limit, -limit]
    expected = [(1 - damping) * d + memory * t for d, t in zip(delta, servo.previous[:4])]
    servo.advance(force, stiffness, dt)
    assert servo.lower[:2] == pytest.approx([expected[0], expected[2]], rel=1e-12)
    assert upper[:2] - servo.upper[:2] == pytest.approx([expected[1], expected[3]], rel=1e-12)
    assert servo.lower[2] == 0.0 and servo.upper[2] == upper[2]  # z fixed
    assert servo.previous[4:].tolist() == [5e-9, 6e-9]
    force[0] = math.nan
    servo.advance(force, stiffness, dt)
    assert math.isnan(servo.lower[0]) and math.isfinite(servo.upper[0])


def test_a_rate_axis_turns_smoothly_and_starts_from_rest():
    servo = WallServo(np.zeros(3), np.ones(3))
    servo.set_strain_rate(2, 10.0, ramp_steps=100)
    assert servo.current_rate[2] == 0.0
    for _ in range(500):
        servo.advance(np.zeros(6), np.zeros(6), 1e-6)
    rate = servo.current_rate[2]
    servo.set_strain_rate(2, -10.0, ramp_steps=100)
    assert servo.current_rate[2] == rate  # kept: the reversal is ramped from the last rate


def _curves(ea, q, **extra):
    n = len(ea)
    c = {"axial_strain": np.asarray(ea, float), "deviator_stress": np.asarray(q, float),
         "volumetric_strain": np.zeros(n), "lateral_stress": np.full(n, 1e5),
         "stage": np.zeros(n, int)}
    c.update({k: np.asarray(v) for k, v in extra.items()})
    return c


def test_cyclic_damping_of_a_viscoelastic_loop():
    """eps = a sin t, q = E eps + eta a cos t (a Kelvin-Voigt loop): the reversals are at
    q = +-E a, W_loop = pi eta a^2 and W_s = E a^2 / 2, so D = eta / (2 E) and E_sec = E.
    Sampled with 2,000 rows per cycle: the trapezoid rule's error is below 1e-5."""
    a, young, eta = 0.005, 50e6, 10e6
    t = np.concatenate([np.linspace(0, math.pi / 2, 500, endpoint=False),
                        math.pi / 2 + np.linspace(0, 4 * math.pi, 4000, endpoint=False),
                        [4.5 * math.pi]])
    # a stage ends on its reversal row (t = pi/2 + k pi), as the stage loop records it
    stage = np.clip(np.ceil((t - math.pi / 2) / math.pi - 1e-9), 0, 4).astype(int)
    ea = a * np.sin(t)
    c = _curves(ea, young * ea + eta * a * np.cos(t), stage=stage)
    test = Settings(mode="cyclic", cyclic_amplitude=a, cycles=2)
    rows = cyclic_values(c, test)["cycles"]
    assert [r["complete"] for r in rows] == [True, False]
    assert rows[0]["damping_ratio"] == pytest.approx(eta / (2 * young), rel=1e-4)
    assert rows[0]["secant_modulus"] == pytest.approx(young, rel=1e-5)
    assert rows[0]["double_amplitude_strain"] == pytest.approx(2 * a, rel=1e-5)


def test_liquefaction_onset_from_the_pore_pressure_ratio():
    n = 9
    lateral = 1e5 - np.array([0, 2e4, 4e4, 6e4, 8e4, 9e4, 9.6e4, 9.8e4, 9.9e4])
    c = _curves(np.zeros(n), np.zeros(n), lateral_stress=lateral,
                stage=np.array([0, 1, 2, 3, 4, 5, 6, 7, 8]))
    out = cyclic_values(c, Settings(mode="cyclic", cyclic_amplitude=0.01, cycles=4,
                                      drainage="undrained"))
    # cycle 3 spans the ends of stages 4..6: r_u reaches 0.96 there
    assert out["liquefaction_cycle"] == 3 and out["cycles_completed"] == 3


def test_oedometer_values_of_a_linear_path():
    """sigma_v = 1e5 + M eps_a with sigma_h = K0 sigma_v and e = e0 - Cc log10(sigma_v / 1e5)
    on loading, then back along e = e_top + Cs log10(sigma_top / sigma_v)."""
    m, k0, cc, cs = 80e6, 0.45, 0.02, 0.005
    load = np.linspace(0, 0.004, 41)
    sv_load = 1e5 + m * load
    sv_unload = np.linspace(sv_load[-1], 1e5, 30)[1:]
    sv = np.concatenate([sv_load, sv_unload])
    e_load = 0.7 - cc * np.log10(sv_load / 1e5)
    e = np.concatenate([e_load, e_load[-1] + cs * np.log10(sv_load[-1] / sv_unload)])
    ea = np.concatenate([load, load[-1] - (sv_load[-1] - sv_unload) / (5 * m)])
    c = {"axial_stress": sv, "lateral_stress": k0 * sv, "axial_strain": ea,
         "porosity": e / (1 + e)}
    out = oedometer_values(c)
    assert out["k0"] == pytest.approx(k0, rel=1e-12)
    assert out["constrained_modulus"] == pytest.approx(m, rel=1e-9)
    assert out["compression_index"] == pytest.approx(cc, rel=1e-9)
    assert out["swelling_index"] == pytest.approx(cs, rel=1e-9)


def test_phase_transformation_is_the_minimum_of_p():
    p = np.array([1e5, 9e4, 8e4, 8.5e4, 1.2e5])
    c = {"mean_stress": p, "deviator_stress": np.array([0, 1e4, 3e4, 5e4, 9e4]),
         "lateral_stress": 1e5 - np.array([0, 1e4, 2e4, 1e4, -1e4]),
         "axial_strain": np.array([0, 0.001, 0.002, 0.003, 0.004])}
    out = undrained_values(c, 1e5)
    assert out["phase_transformation_mean_stress"] == 8e4
    assert out["phase_transformation_axial_strain"] == 0.002
    assert out["excess_pore_pressure_final"] == -1e4 and out["excess_pore_pressure_max"] == 2e4
    monotonic = dict(c, mean_stress=np.array([1e5, 1.1e5, 1.2e5, 1.3e5, 1.4e5]))
    assert math.isnan(undrained_values(monotonic, 1e5)["phase_transformation_mean_stress"])


@pytest.mark.parametrize("b, lode", [(0.0, -30.0), (0.5, 0.0), (1.0, 30.0)])
def test_lode_angle(b, lode):
    s1, s3 = 3e5, 1e5
    c = {"stress_xx": np.array([1e5, s3]), "stress_yy": np.array([1e5, s3 + b * (s1 - s3)]),
         "axial_stress": np.array([1e5, s1])}
    out = lode_values(c)
    assert out["b_value_at_peak"] == pytest.approx(b)
    assert out["lode_angle_deg"] == pytest.approx(lode, abs=1e-9)
