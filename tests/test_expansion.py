"""Radius expansion control: the growth rule, its convergence on a small sample, bad settings."""

import numpy as np
import pytest
from mpi4py import MPI

from warpdem.apps.expansion import ExpansionControl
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


def test_porosity_goal_grows_until_reached():
    """With a porosity goal: fast growth while the porosity is above it, none after."""
    rule = ExpansionControl(goal_stress=0.0, goal_porosity=0.4, fast=1.002, slow=1.0001,
                            slow_fraction=0.5)
    assert rule.multiplier(1e9, 0.5) == 1.002 and rule.multiplier(0.0, 0.39) == 1.0
    assert rule.reached(0.0, 0.4, 0.01) and not rule.reached(0.0, 0.41, 0.01)


def test_expansion_meets_its_stop_rule_on_a_small_sample():
    """The tiny preset's expansion ends at the goal stress (within the tolerance) with the
    unbalanced force below its limit, well inside the step budget."""
    config = load_config(preset="tiny")
    test = Triaxial(config, MPI.COMM_WORLD)
    test.generate()
    test.expand()
    rows = test.recorder.series()
    assert np.all(rows["phase"] == EXPAND)
    goal = config.prepare.expand_stress or config.test.confining_pressure
    assert abs(rows["mean_stress"][-1] - goal) <= config.servo.stress_tolerance * goal
    assert rows["unbalanced_force"][-1] < config.servo.unbalanced_limit
    assert test.sim.step_count < config.prepare.max_steps / 10


@pytest.mark.parametrize("key, value", [("prepare.slow_stress_fraction", 0.0),
                                        ("prepare.slow_stress_fraction", 1.5),
                                        ("prepare.growth_interval", 0),
                                        ("prepare.final_max_multiplier", 1.01),
                                        ("test.rate_ramp_steps", 0.5)])
def test_bad_expansion_and_ramp_settings_are_refused(key, value):
    """Refuse out-of-range growth and ramp settings with the key in the message."""
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_config(preset="tiny", assignments=[f"{key}={value}"])
