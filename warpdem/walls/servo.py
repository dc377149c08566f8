"""Wall motion: YADE's TriaxialStressController servo law and constant-strain-rate walls.

Walls 0..5 are x-, x+, y-, y+, z-, z+; wall w lies on axis w // 2, lower for even w. Positions
are kept on the host (they are a few scalars) and passed to the kernels by value.

Servo, per stress-controlled wall, with F the compressive force on it, K the sum of the k_n of
its contacts and A its current area (compression positive):
    delta = (sigma_goal A - F) / K      inward displacement that would cancel the error
    delta = clamp(delta, -v_max dt, v_max dt)
    T = (1 - stress_damping) delta + memory T_prev,    wall moves inward by T (speed T / dt).
With no contact (K = 0) the wall moves inward at v_max. The inputs F and K are exact sums, so
the servo takes the same decisions on any number of ranks.

Coupled axes (warpdem/protocol.py), computed from this step's wall stresses s (exact sums):
    MEAN_STRESS  goal = (3 p - sum of s over the other axes) / (number of MEAN_STRESS axes)
    B_VALUE      goal = goal_3 + b (s_1 - goal_3), s_1 of the STRAIN_RATE axis, goal_3 the goal
                 of the STRESS axis
and then servo-controlled as STRESS axes; VOLUME axes scale their lengths by one factor after
the other axes moved, so that the box volume stays the one ``set_coupled`` recorded.

A sheared periodic cell also has three tilts (xy, xz, yz) [m] (warpdem/cell.py ``CellFrame``),
each with the shear strain gamma = tilt / L of the edge it leans over (xy: L_y; xz, yz: L_z).
``advance_shear`` moves them after ``advance`` has moved the lengths, per component:
    FIXED        gamma held (the tilt follows its edge's length);
    STRAIN_RATE  gamma += rate dt, the rate ramped from rest like an axis's;
    STRESS       dgamma = (1 - stress_damping) (tau_goal - tau) / G + memory dgamma_prev,
                 clamped to max_velocity dt / L, G the gain handed in (the mean axis stiffness
                 of the cell: at least the shear stiffness of its normal springs, three times
                 that of an isotropic fabric, so the correction undershoots rather than
                 overshoots; docs/periodic.md "The sheared cell").

Strain-rate walls start from rest; each step their rate approaches the target by
    rate += (target - rate) / ramp_steps
(YADE TriaxialStressController's strainDamping = 1 - 1 / ramp_steps; 0 = the target at once),
so a shear starts without the jump of a wall set to full speed at once.
"""

import enum

import numpy as np

from warpdem.walls.layout import face_areas


class AxisControl(enum.IntEnum):
    """How the two walls of an axis move."""

    NONE = 0
    FIXED = 1
    """Walls do not move."""
    STRESS = 2
    """Each wall servo-controlled to the goal stress."""
    STRAIN_RATE = 3
    """Both walls move at a true strain rate (positive = compression) that approaches its
    target exponentially from rest (ramp_steps, YADE's strainDamping)."""
    VOLUME = 4
    """Lengths scaled with the other VOLUME axes to keep the box volume."""
    MEAN_STRESS = 5
    """Servo-controlled to the stress that makes the mean stress the coupling value."""
    B_VALUE = 6
    """Servo-controlled to sigma_3 + b (sigma_1 - sigma_3), b the coupling value."""


SERVOED = (AxisControl.STRESS, AxisControl.MEAN_STRESS, AxisControl.B_VALUE)
"""Controls moved by the stress servo."""
SHEAR_EDGE = (1, 2, 2)
"""The axis of the edge each shear component's tilt leans over (xy: y, xz and yz: z)."""
SHEAR_STATE = ("tilt", "shear_goal", "shear_target", "shear_current", "shear_ramp",
               "shear_previous")
"""The shear components' arrays a checkpoint keeps."""

# the members ``advance`` compares with at every step, as module names (an enum member's
# lookup through its class is slower: docs/performance.md "Host work")
_STRAIN_RATE, _VOLUME, _STRESS = AxisControl.STRAIN_RATE, AxisControl.VOLUME, AxisControl.STRESS
_MEAN_STRESS, _B_VALUE = AxisControl.MEAN_STRESS, AxisControl.B_VALUE


class WallServo:
    """Positions and motion of the six walls.

    Args:
        lower: lower wall positions (x-, y-, z-) [m], shape (3,).
        upper: upper wall positions (x+, y+, z+) [m], shape (3,).
        stress_damping: YADE stressDamping [-].
        memory: weight of the previous displacement [-].
        max_velocity: largest servo speed [m/s].
    """

    def __init__(self, lower, upper, stress_damping: float = 0.25, memory: float = 0.8,
                 max_velocity: float = 1.0):
        self.lower = np.array(lower, dtype=np.float64)
        self.upper = np.array(upper, dtype=np.float64)
        self.stress_damping = float(stress_damping)
        self.memory = float(memory)
        self.max_velocity = float(max_velocity)
        self.control = [AxisControl.FIXED] * 3
        self.goal = np.zeros(3)
        self.strain_rate = np.zeros(3)
        """Target true strain rates of STRAIN_RATE axes [1/s]."""
        self.current_rate = np.zeros(3)
        """Strain rates of the last step, on their way to the targets [1/s]."""
        self.ramp_steps = np.zeros(3)
        """Time constants of the rate ramps [steps]; 0 = no ramp."""
        self.coupling = np.zeros(3)
        """Mean stress [Pa] of MEAN_STRESS axes, b [-] of a B_VALUE axis."""
        self.volume = 0.0
        """Box volume kept by VOLUME axes [m^3]."""
        self.previous = np.zeros(6)
        self.tilt = np.zeros(3)
        """The tilts (xy, xz, yz) of a sheared cell [m] (zero otherwise)."""
        self.shear_control = [AxisControl.FIXED] * 3
        """FIXED, STRAIN_RATE or STRESS per shear component (xy, xz, yz)."""
        self.shear_goal = np.zeros(3)
        """Goal shear stresses tau of STRESS components [Pa]."""
        self.shear_target = np.zeros(3)
        """Target shear strain rates of STRAIN_RATE components [1/s]."""
        self.shear_current = np.zeros(3)
        """Shear strain rates of the last step, on their way to the targets [1/s]."""
        self.shear_ramp = np.zeros(3)
        """Time constants of the shear rate ramps [steps]; 0 = no ramp."""
        self.shear_previous = np.zeros(3)
        """The STRESS components' last strain increments [-]."""

    @property
    def lengths(self) -> np.ndarray:
        """Box edge lengths [m], shape (3,)."""
        return self.upper - self.lower

    def box_volume(self) -> float:
        """Box volume [m^3]."""
        length = self.upper - self.lower
        return float(length[0] * length[1] * length[2])

    def areas(self) -> np.ndarray:
        """Face area of each axis's walls [m^2], shape (3,)."""
        return np.array(face_areas(*self.lengths.tolist()))

    def stresses(self, wall_force: np.ndarray) -> np.ndarray:
        """Normal stress on each wall [Pa], shape (6,): force / current face area."""
        return wall_force / np.repeat(self.areas(), 2)

    def axis_stresses(self, wall_force: np.ndarray) -> np.ndarray:
        """Stress of each axis [Pa], shape (3,): the mean of its two walls' stresses."""
        s = self.stresses(wall_force)
        return 0.5 * (s[0::2] + s[1::2])

    def set_stress(self, axes, goal: float) -> None:
        """Servo-control the walls of ``axes`` to ``goal`` [Pa]."""
        for axis in axes:
            self.control[axis] = AxisControl.STRESS
            self.goal[axis] = goal

    def set_strain_rate(self, axis: int, rate: float, ramp_steps: float = 0.0) -> None:
        """Move both walls of ``axis`` at true strain rate ``rate`` [1/s] (positive shortens),
        reached from rest with the time constant ``ramp_steps`` [steps] (0 = at once)."""
        moving = self.control[axis] == AxisControl.STRAIN_RATE
        self.control[axis] = AxisControl.STRAIN_RATE
        self.strain_rate[axis] = rate
        self.ramp_steps[axis] = ramp_steps
        if ramp_steps == 0:
            self.current_rate[axis] = rate
        elif not moving:
            self.current_rate[axis] = 0.0  # from rest; an axis already moving turns smoothly

    def set_coupled(self, axis: int, control: AxisControl, value: float = 0.0) -> None:
        """Couple ``axis`` to the others: VOLUME (the volume of now), MEAN_STRESS (``value``
        the mean stress [Pa]) or B_VALUE (``value`` = b)."""
        self.control[axis] = control
        self.coupling[axis] = value
        if control == AxisControl.VOLUME:
            self.volume = self.box_volume()

    def coupled_goals(self, stress: np.ndarray) -> None:
        """Goals of the MEAN_STRESS and B_VALUE axes from the axis stresses ``stress`` [Pa]."""
        mean_axes = [a for a in range(3) if self.control[a] == AxisControl.MEAN_STRESS]
        if mean_axes:
            others = sum(stress[a] for a in range(3) if a not in mean_axes)
            goal = (3.0 * self.coupling[mean_axes[0]] - others) / len(mean_axes)
            self.goal[mean_axes] = goal
        for axis in range(3):
            if self.control[axis] == AxisControl.B_VALUE:
                major = self.control.index(AxisControl.STRAIN_RATE)
                minor = self.control.index(AxisControl.STRESS)
                self.goal[axis] = self.goal[minor] + self.coupling[axis] * (
                    stress[major] - self.goal[minor])

    @property
    def shear_strain(self) -> np.ndarray:
        """gamma_xy, gamma_xz, gamma_yz = tilt / L of the edge each leans over [-]."""
        return self.tilt / self.lengths[list(SHEAR_EDGE)]

    def set_shear(self, component: int, control: AxisControl, value: float = 0.0,
                  ramp_steps: float = 0.0) -> None:
        """Control shear ``component`` (0 xy, 1 xz, 2 yz): FIXED, STRAIN_RATE at ``value``
        [1/s] ramped from rest over ``ramp_steps`` (an already moving one turns smoothly), or
        STRESS to the goal tau = ``value`` [Pa]."""
        moving = self.shear_control[component] == AxisControl.STRAIN_RATE
        self.shear_control[component] = control
        self.shear_previous[component] = 0.0
        if control == AxisControl.STRAIN_RATE:
            self.shear_target[component] = value
            self.shear_ramp[component] = ramp_steps
            if ramp_steps == 0:
                self.shear_current[component] = value
            elif not moving:
                self.shear_current[component] = 0.0
        elif control == AxisControl.STRESS:
            self.shear_goal[component] = value
        if control != AxisControl.STRAIN_RATE:
            self.shear_current[component] = 0.0

    def advance_shear(self, shear_stress, stiffness: float, before: np.ndarray,
                      dt: float) -> None:
        """Move the tilts by one step (after ``advance``: they follow the new lengths) from
        this step's shear stresses tau (xy, xz, yz) [Pa], the servo gain ``stiffness`` [Pa]
        and the lengths ``before`` that step's ``advance`` [m] (the strains the tilts hold)."""
        # (Python floats, as ``advance``)
        before, after = before.tolist(), self.lengths.tolist()
        tilt = self.tilt.tolist()
        gamma = [tilt[c] / before[SHEAR_EDGE[c]] for c in range(3)]
        for c, mode in enumerate(self.shear_control):
            if mode == _STRAIN_RATE:
                rate = float(self.shear_current[c])
                ramp = float(self.shear_ramp[c])
                if ramp > 0:
                    rate += (float(self.shear_target[c]) - rate) / ramp
                    self.shear_current[c] = rate
                gamma[c] += rate * dt
            elif mode == _STRESS:
                limit = self.max_velocity * dt / after[SHEAR_EDGE[c]]
                error = float(self.shear_goal[c]) - float(shear_stress[c])
                if stiffness > 0.0:
                    delta = error / stiffness
                else:
                    delta = limit if error > 0 else -limit if error < 0 else 0.0
                delta = min(max(delta, -limit), limit)
                step = ((1.0 - self.stress_damping) * delta
                        + self.memory * float(self.shear_previous[c]))
                self.shear_previous[c] = step
                gamma[c] += step
        self.tilt[:] = [gamma[c] * after[SHEAR_EDGE[c]] for c in range(3)]

    def fix(self, axes=(0, 1, 2)) -> None:
        """Stop the walls of ``axes``."""
        for axis in axes:
            self.control[axis] = AxisControl.FIXED
            self.previous[2 * axis: 2 * axis + 2] = 0.0

    def advance(self, wall_force: np.ndarray, wall_stiffness: np.ndarray, dt: float) -> None:
        """Move the walls by one step from the forces [N] and stiffnesses [N/m] of this step.

        (Arithmetic on Python floats, read from the arrays once and written back once, with
        the three axes and the clamp written out: the same IEEE operations as numpy's on these
        few numbers, at a fraction of numpy's per-call and per-index cost and of a loop's or a
        comprehension's, which a step pays every time: docs/performance.md "Host work"). The
        exponential stays numpy's, so its last bit cannot differ from the one earlier runs
        used.)"""
        lower, upper = self.lower.tolist(), self.upper.tolist()
        lx, ly, lz = lengths = [upper[0] - lower[0], upper[1] - lower[1], upper[2] - lower[2]]
        areas = face_areas(lx, ly, lz)
        force = wall_force.tolist()
        stiffness = wall_stiffness.tolist()
        previous = self.previous.tolist()
        step_limit = self.max_velocity * dt
        keep = 1.0 - self.stress_damping
        memory = self.memory
        inward = [0.0] * 6
        control = self.control
        if _MEAN_STRESS in control or _B_VALUE in control:
            self.coupled_goals(self.axis_stresses(wall_force))
        volume_axes = []
        for axis, mode in enumerate(control):
            if mode == _STRAIN_RATE:
                rate = float(self.current_rate[axis])
                ramp = float(self.ramp_steps[axis])
                if ramp > 0:
                    rate += (float(self.strain_rate[axis]) - rate) / ramp
                    self.current_rate[axis] = rate
                # d ln L = -rate dt, shared between the two walls
                shift = 0.5 * lengths[axis] * (1.0 - float(np.exp(-rate * dt)))
                inward[2 * axis] = inward[2 * axis + 1] = shift
            elif mode in SERVOED:
                goal_force = float(self.goal[axis]) * areas[axis]
                for w in (2 * axis, 2 * axis + 1):
                    error = goal_force - force[w]
                    if stiffness[w] > 0.0:
                        delta = error / stiffness[w]
                    else:
                        delta = float(np.sign(error)) * step_limit
                    # min(max(delta, -step_limit), step_limit), NaN kept as they keep it
                    if delta < -step_limit:
                        delta = -step_limit
                    if step_limit < delta:
                        delta = step_limit
                    inward[w] = previous[w] = keep * delta + memory * previous[w]
            elif mode == _VOLUME:
                volume_axes.append(axis)
        if volume_axes:
            moved = [lengths[a] - inward[2 * a] - inward[2 * a + 1] for a in range(3)]
            fixed_part = np.prod([moved[a] for a in range(3) if a not in volume_axes])
            free_part = np.prod([lengths[a] for a in volume_axes])
            scale = (self.volume / (fixed_part * free_part)) ** (1.0 / len(volume_axes))
            for a in volume_axes:
                inward[2 * a] = inward[2 * a + 1] = float(0.5 * lengths[a] * (1.0 - scale))
        self.previous[:] = previous
        self.lower[:] = [lower[0] + inward[0], lower[1] + inward[2], lower[2] + inward[4]]
        self.upper[:] = [upper[0] - inward[1], upper[1] - inward[3], upper[2] - inward[5]]

    @classmethod
    def from_state(cls, state: dict, stress_damping: float, memory: float,
                   max_velocity: float) -> "WallServo":
        """The servo a ``state()`` describes (a restart), with these settings."""
        servo = cls(state["lower"], state["upper"], stress_damping, memory, max_velocity)
        for name in ("previous", "goal", "strain_rate", "current_rate", "ramp_steps",
                     "coupling"):
            getattr(servo, name)[:] = state[name]
        servo.volume = float(state["volume"])
        servo.control = [AxisControl(int(v)) for v in state["control"]]
        if "tilt" in state:  # a sheared cell's (older checkpoints have none: zero tilts)
            for name in SHEAR_STATE:
                getattr(servo, name)[:] = state[name]
            servo.shear_control = [AxisControl(int(v)) for v in state["shear_control"]]
        return servo

    def state(self) -> dict:
        """Servo state for checkpoints."""
        return {"lower": self.lower.copy(), "upper": self.upper.copy(),
                "previous": self.previous.copy(), "goal": self.goal.copy(),
                "strain_rate": self.strain_rate.copy(),
                "current_rate": self.current_rate.copy(), "ramp_steps": self.ramp_steps.copy(),
                "coupling": self.coupling.copy(), "volume": self.volume,
                "control": np.array([int(c) for c in self.control]),
                **{name: getattr(self, name).copy() for name in SHEAR_STATE},
                "shear_control": np.array([int(c) for c in self.shear_control])}
