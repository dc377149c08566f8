"""Radius expansion control (phase 1 of the triaxial apparatus, docs/triaxial.md).

The procedure of YADE's TriaxialStressController with internalCompaction, as the reference run
of the paper's preparation used it: every ``growth_interval`` steps every radius is multiplied
by

    m = 1 + (sigma_goal - p) / sigma_goal * (m_rate - 1),

p the mean wall stress of the last step, with the growth rate chosen afresh at every update
from the current stress, never latched:

    m_rate = fast multiplier  while p <  slow_fraction * sigma_goal,
    m_rate = slow multiplier  while p >= slow_fraction * sigma_goal.

Far from the goal the cloud grows quickly; near it slowly enough for the packing to settle at
each increment; above the goal m < 1 shrinks the radii back. A collision transient that lifts
p above the switch slows one update only (YADE's own engine latches the slow rate for good on
the first reading above the goal: in a loose cloud that is a collision spike, and the sample
comes out much looser). The phase ends when |p - sigma_goal| <= tolerance sigma_goal and the
unbalanced force is below its limit, checked every check_interval steps; ``prepare.max_steps``
bounds it.

The fast rate sets the porosity: the faster the cloud grows into its jammed state, the more
it is agitated and compacted on the way (docs/validation.md measures the porosity against it).
The wall stress of a growing cloud includes a collision pressure that grows with the rate.
Near the goal an uncapped slow update can grow the radii by more than the overlap the goal
makes, and the stress then jumps across the goal at every update without settling (a small
sample at a low goal with a large slow multiplier: the growth cap below, docs/triaxial.md "The
growth cap").

With a porosity goal the radii grow by the fast multiplier while the porosity is above the
goal, by just what reaches it at the last update (in the fixed box the solid volume grows as
m^3, so the porosity after an update is 1 - (1 - n) m^3: the caller carries it from one
update to the next between records), and not at all once it is reached; the phase ends when
the sample has settled. (Growing at the fast rate until a record showed the goal overshot it:
a cell grown to 0.39, checked every 100 steps, reached 0.366 at 7.5 MPa; docs/validation.md.)

Stiffness cap (``growth_cap``, prepare.growth_stiffness_cap, docs/triaxial.md "The growth
cap"): an update's growth m - 1 is limited in size to
growth_cap |sigma_goal - p| / K_p, a fraction of the growth that would cancel the stress error,
with K_p = dp / d ln R of the packing estimated at the walls, the mean over the six walls of
K_w R_mean / A (K_w the exact sum of the normal stiffnesses of the wall's contacts, A its
area): the wall servo's rule (delta = error / stiffness) applied to the radii, so the loop
gain of the stress feedback is at most growth_cap. Without wall contacts (K_p = 0) there is no
cap, so the loose cloud grows at its rate. With ``fast_capped`` False the cap acts on the slow
updates only (near the goal, where an uncapped slow update can exceed the overlap at the goal
and keep the sample agitated for good), and the fast growth that sets the porosity keeps its
rate.
"""

from dataclasses import dataclass


@dataclass(frozen=True)
class ExpansionControl:
    """Radius multiplier of one growth update.

    Args:
        goal_stress: sigma_goal [Pa] (stress goal) or 0 for a porosity goal.
        goal_porosity: porosity that ends growth [-] (porosity goal) or 0.
        fast: multiplier per update far from the goal [-] (> 1).
        slow: multiplier per update near the goal [-] (in (1, fast]).
        slow_fraction: share of sigma_goal at and above which the slow rate applies [-].
    """

    goal_stress: float
    goal_porosity: float
    fast: float
    slow: float
    slow_fraction: float
    growth_cap: float = 0.0
    """Fraction of (goal - p) / K_p an update may grow by; 0 = no cap [-]."""
    fast_capped: bool = True
    """Whether the cap acts on the fast updates too (else on the slow ones only)."""

    def multiplier(self, mean_stress: float, porosity: float, stiffness: float = 0.0) -> float:
        """Radius factor of the next update from the last step's mean wall stress [Pa], the
        porosity now [-] (1 before the first record) and the packing's K_p [Pa] (used by the
        cap only)."""
        if self.goal_stress == 0.0:
            if porosity <= self.goal_porosity:
                return 1.0
            if porosity >= 1.0:
                return self.fast  # not yet recorded
            return min(self.fast, ((1.0 - self.goal_porosity) / (1.0 - porosity)) ** (1.0 / 3.0))
        rate = self.fast if mean_stress < self.slow_fraction * self.goal_stress else self.slow
        error = self.goal_stress - mean_stress
        growth = error / self.goal_stress * (rate - 1.0)
        capped = self.fast_capped or rate == self.slow
        if self.growth_cap > 0.0 and stiffness > 0.0 and capped:
            limit = self.growth_cap * abs(error) / stiffness
            growth = max(-limit, min(limit, growth))
        return 1.0 + growth

    def reached(self, mean_stress: float, porosity: float, tolerance: float) -> bool:
        """Whether the goal is met (the caller checks the unbalanced force)."""
        if self.goal_stress == 0.0:
            return porosity <= self.goal_porosity
        return abs(mean_stress - self.goal_stress) <= tolerance * self.goal_stress
