"""Radius expansion control: the growth rule, its convergence on a small sample, bad settings."""

import math

import numpy as np
import pytest
from mpi4py import MPI

from warpdem.apps.expansion import ExpansionControl
from warpdem.cell import CELL_STIFFNESS_INTERVAL
from warpdem.apps.triax import Triaxial
from warpdem.phases import EXPAND
from warpdem.config import ConfigError, load_config

RULE = ExpansionControl(goal_stress=10e3, goal_porosity=0.0, fast=1.003, slow=1.000025,
                        slow_fraction=0.5)


def test_growth_rate_follows_the_current_stress_and_never_latches():
    """m = 1 + (goal - p) / goal (m_rate - 1) with m_rate fast below half the goal and slow at
    or above it; a transient above the switch slows that update only."""
    assert RULE.multiplier(0.0, 1.0) == pytest.approx(1.003)
    assert RULE.multiplier(4e3, 1.0) == pytest.approx(1.0 + 0.6 * 0.003)
    assert RULE.multiplier(6e3, 1.0) == pytest.approx(1.0 + 0.4 * 0.000025)
    transient = [RULE.multiplier(p, 1.0) for p in (0.0, 1e3, 9e3, 1e3, 0.0)]
    assert transient[2] < 1.0001 and transient[3] == pytest.approx(1.0 + 0.9 * 0.003)
    assert transient[4] == pytest.approx(1.003)
    # above the goal the radii shrink, in proportion to the excess
    assert RULE.multiplier(20e3, 1.0) == pytest.approx(1.0 - 0.000025)


def test_stiffness_cap_limits_an_update_to_a_fraction_of_the_cancelling_growth():
    """With K_p = dp / d ln R the growth that cancels the error is (goal - p) / K_p; the cap
    keeps |m - 1| <= cap |goal - p| / K_p, on both sides of the goal; no wall contacts
    (K_p = 0) or a weaker rule leave the rule as it is."""
    capped = ExpansionControl(goal_stress=10e3, goal_porosity=0.0, fast=1.003, slow=1.000025,
                              slow_fraction=0.5, growth_cap=0.5)
    k_p = 1e8  # Pa
    assert capped.multiplier(2e3, 1.0, k_p) == pytest.approx(1.0 + 0.5 * 8e3 / k_p, rel=1e-12)
    assert capped.multiplier(60e3, 1.0, k_p) == pytest.approx(1.0 - 0.000025 * 5.0)
    assert capped.multiplier(60e3, 1.0, 1e11) == pytest.approx(1.0 - 0.5 * 50e3 / 1e11)
    assert capped.multiplier(2e3, 1.0, 0.0) == RULE.multiplier(2e3, 1.0)
    assert RULE.multiplier(2e3, 1.0, k_p) == RULE.multiplier(2e3, 1.0)


def test_cap_on_the_slow_updates_only_leaves_the_fast_growth_alone():
    """With ``fast_capped`` False (walls, automatic cap) an update at the fast rate (p below
    half the goal) grows as uncapped, one at the slow rate is capped as before."""
    slow_only = ExpansionControl(goal_stress=10e3, goal_porosity=0.0, fast=1.003, slow=1.000025,
                                 slow_fraction=0.5, growth_cap=0.5, fast_capped=False)
    k_p = 1e8  # Pa
    assert slow_only.multiplier(2e3, 1.0, k_p) == RULE.multiplier(2e3, 1.0)
    # above half the goal: the slow rate would grow 0.000025 * 0.4 = 1e-5, the cap allows
    # 0.5 * 4e3 / 1e9 = 2e-6
    assert slow_only.multiplier(6e3, 1.0, 1e9) == pytest.approx(1.0 + 0.5 * 4e3 / 1e9,
                                                               rel=1e-12)
    assert slow_only.multiplier(6e3, 1.0, k_p) == RULE.multiplier(6e3, 1.0)


def test_porosity_goal_grows_until_reached():
    """With a porosity goal: fast growth while the porosity is above it, none after."""
    rule = ExpansionControl(goal_stress=0.0, goal_porosity=0.4, fast=1.002, slow=1.0001,
                            slow_fraction=0.5)
    assert rule.multiplier(1e9, 0.5) == 1.002 and rule.multiplier(0.0, 0.39) == 1.0
    assert rule.reached(0.0, 0.4, 0.01) and not rule.reached(0.0, 0.41, 0.01)


@pytest.mark.parametrize("settings", [[], ["prepare.expand_stress=1e4"],
                                      ["material.contact_law='hertz_mindlin'"]],
                         ids=["default", "10kPa", "hertz"])
def test_expansion_meets_its_stop_rule_on_a_small_sample(settings):
    """The tiny preset's expansion ends at the goal stress (within the tolerance) with the
    unbalanced force below its limit, well inside the step budget: at its defaults, at a
    10 kPa goal (15 times the overlap per slow update, which hovered before the slow updates
    were capped) and with Hertz-Mindlin (docs/triaxial.md "The growth cap")."""
    config = load_config(preset="tiny", assignments=settings)
    test = Triaxial(config, MPI.COMM_WORLD)
    test.generate()
    test.expand()
    rows = test.recorder.series()
    assert np.all(rows["phase"] == EXPAND)
    goal = config.prepare.expand_stress or config.test.confining_pressure
    assert abs(rows["mean_stress"][-1] - goal) <= config.servo.stress_tolerance * goal
    assert rows["unbalanced_force"][-1] < config.servo.unbalanced_limit
    assert test.sim.step_count < config.prepare.max_steps / 10


def test_a_capped_cell_expansion_reads_a_fresh_stiffness_at_every_step():
    """The growth cap of a cell's expansion reads the cell's stiffness (``packing_stiffness``):
    there every step takes the stiffness sums, not every CELL_STIFFNESS_INTERVAL-th as the
    servo's gain alone does (warpdem/cell.py); the interval is back once it ends."""
    config = load_config(preset="tiny", assignments=['sample.boundary="periodic"'])
    test = Triaxial(config, MPI.COMM_WORLD)
    test.generate()
    sim = test.sim
    taken = []
    step = sim.step

    def step_and_note(count: int = 1) -> None:
        step(count)
        taken.append(sim.boundary._takes_stiffness)

    sim.step = step_and_note
    test.expand()
    assert len(taken) > 100 and all(taken)
    assert sim.boundary.stiffness_interval == CELL_STIFFNESS_INTERVAL > 1


@pytest.mark.parametrize("key, value", [("prepare.slow_stress_fraction", 0.0),
                                        ("prepare.slow_stress_fraction", 1.5),
                                        ("prepare.growth_interval", 0),
                                        ("prepare.final_max_multiplier", 1.01),
                                        ("test.rate_ramp_steps", 0.5)])
def test_bad_expansion_and_ramp_settings_are_refused(key, value):
    """Refuse out-of-range growth and ramp settings with the key in the message."""
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_config(preset="tiny", assignments=[f"{key}={value}"])


def test_a_porosity_goal_is_met_by_the_last_update_without_overshoot():
    """Between records the porosity after a growth m is 1 - (1 - n) m^3 (fixed box); the rule
    grows at the fast rate and then by just what reaches the goal, so the carried porosity
    stops at the goal (to rounding) instead of passing it by up to a record interval of fast
    updates."""
    rule = ExpansionControl(goal_stress=0.0, goal_porosity=0.4, fast=1.002, slow=1.0001,
                            slow_fraction=0.5)
    porosity, updates = 0.45, 0
    while True:
        m = rule.multiplier(0.0, porosity)
        if m == 1.0:
            break
        assert 1.0 < m <= 1.002
        porosity = 1.0 - (1.0 - porosity) * m**3
        updates += 1
    # 1.002^3 per update from solid fraction 0.55 to 0.60: ln(0.6 / 0.55) / (3 ln 1.002), and
    # at most one more of the size of a rounding error
    fast_updates = math.ceil(math.log(0.6 / 0.55) / (3 * math.log(1.002)))
    assert fast_updates <= updates <= fast_updates + 1
    assert porosity == pytest.approx(0.4, abs=1e-12)
    assert rule.multiplier(0.0, 1.0) == 1.002  # nothing recorded yet


def test_a_periodic_cell_grown_to_a_porosity_goal_stops_there():
    """The tiny preset in a periodic cell grown to porosity 0.40 (denser than the cell's
    stress-goal 0.413): the expansion ends at the goal, not past it."""
    config = load_config(preset="tiny", assignments=[
        'sample.boundary="periodic"', 'prepare.expand_target="porosity"',
        "prepare.expand_porosity=0.40"])
    test = Triaxial(config, MPI.COMM_WORLD)
    test.generate()
    test.expand()
    porosity = test.recorder.series()["porosity"]
    assert porosity[-1] == pytest.approx(0.40, abs=1e-9)
    assert porosity.min() >= 0.40 - 1e-9
