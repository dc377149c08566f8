"""Loading protocols: the shear of a test as a sequence of stages (docs/protocols.md).

A stage says how each axis of the box is controlled and when the stage ends. It is written as
one line of ``name=value`` words, e.g. ``"x=stress:100e3 y=stress:100e3 z=rate:7.3
until=axial_strain:0.2"``; an axis a stage leaves out keeps the control of the stage before.

Axis controls (z is the axial axis, x and y the lateral ones):
- ``stress:P``       both walls servo-controlled to P [Pa] (YADE's servo, warpdem/walls/servo.py);
- ``rate:R``         both walls at a true strain rate R [1/s], positive shortens the axis;
- ``fixed``          the walls do not move;
- ``volume``         the axes marked so keep the box volume of the start of the stage (their
                     lengths scale together: the constant-volume, undrained test of DEM practice);
- ``mean_stress:P``  the axes marked so are servo-controlled to the one stress that makes the
                     mean stress (s_xx + s_yy + s_zz) / 3 equal P [Pa];
- ``b_value:B``      servo-controlled to s_3 + B (s_1 - s_3): s_1 the stress of the rate axis,
                     s_3 the goal of the stress axis (the true triaxial test's intermediate axis).
End conditions (``until``), read every check (warpdem/apps/triax.py):
- ``axial_strain:E`` the axial true strain since the start of shearing, ln(L_z0 / L_z) [-];
- ``axial_stress:S`` s_zz [Pa];  ``deviator_stress:Q`` q = s_zz - (s_xx + s_yy) / 2 [Pa];
- ``steps:N``        N steps since the start of the stage.
- ``shear_strain:G`` the shear strain gamma = tilt / L of the stage's shear component at a rate
                     (a sheared cell, below) [-];  ``shear_stress:T`` its shear stress tau [Pa].
A line ``repeat=KxN`` repeats the last K stages N more times (a user's cycles).
The axial conditions need z at a rate, the shear conditions exactly one shear component at a
rate: the stage ends when the value is crossed in the direction of that rate (at or above it
for a positive rate, at or below for a negative one).

Shear components (a periodic cell only, which then shears: docs/periodic.md "The sheared
cell"): ``xy=``, ``xz=``, ``yz=`` with
- ``rate:R``    the shear strain gamma = tilt / L (xy over L_y, xz and yz over L_z) at R [1/s],
                either sign, ramped like an axis (test.rate_ramp_steps);
- ``stress:T``  the shear stress tau (positive where a positive gamma loads it) servo-held at T
                [Pa], either sign;
- ``fixed``     gamma held.
A component no line names is fixed; once named, a later stage that leaves it out keeps it.

The named test modes (test.mode) are built here from the test settings, so every mode runs
through the same stage loop and restart logic.
"""

from dataclasses import dataclass

from warpdem.config import CONFIG_CHECKS, TEST_CHECKS, ConfigError, TestConfig

AXES = ("x", "y", "z")
AXIS_KINDS = ("stress", "rate", "fixed", "volume", "mean_stress", "b_value")
"""Axis controls; the last three couple an axis to the others."""
VALUED = {"stress", "rate", "mean_stress", "b_value"}
SHEARS = ("xy", "xz", "yz")
SHEAR_KINDS = ("stress", "rate", "fixed")
"""Shear component controls (a sheared cell)."""
UNTIL_KINDS = ("axial_strain", "axial_stress", "deviator_stress", "shear_strain",
               "shear_stress", "steps")
STRESS_CONDITIONS = {"axial_stress", "deviator_stress", "shear_stress"}
"""Conditions checked more often than a record (a stress moves fast per unit strain)."""
SHEAR_CONDITIONS = {"shear_strain", "shear_stress"}
"""Conditions on the stage's shear component at a rate."""


@dataclass(frozen=True)
class AxisRule:
    """The control of one axis."""

    kind: str
    value: float = 0.0
    """Stress [Pa], strain rate [1/s], mean stress [Pa] or b [-], by kind."""

    def text(self) -> str:
        return f"{self.kind}:{self.value!r}" if self.kind in VALUED else self.kind


@dataclass(frozen=True)
class Stage:
    """The controls of the three axes and the end condition of one stage."""

    axes: tuple[AxisRule, AxisRule, AxisRule]
    until: str
    value: float
    """Threshold of ``until`` (strain [-], stress [Pa] or steps)."""
    shear: tuple[AxisRule, AxisRule, AxisRule] | None = None
    """The controls of xy, xz, yz; None while no line has named one (no shear)."""

    @property
    def shear_component(self) -> int | None:
        """The shear component (0 xy, 1 xz, 2 yz) at a rate, when exactly one is."""
        rates = [c for c, rule in enumerate(self.shear or ()) if rule.kind == "rate"]
        return rates[0] if len(rates) == 1 else None

    @property
    def direction(self) -> float:
        """+1 when the threshold is reached from below (z shortens, or the shear component's
        strain grows), -1 otherwise."""
        rule = self.axes[2]
        if self.until in SHEAR_CONDITIONS:
            rule = self.shear[self.shear_component]
        return 1.0 if rule.kind != "rate" or rule.value > 0 else -1.0

    def text(self) -> str:
        axes = " ".join(f"{a}={rule.text()}" for a, rule in zip(AXES, self.axes))
        if self.shear is not None:
            axes += "".join(f" {c}={rule.text()}" for c, rule in zip(SHEARS, self.shear))
        value = int(self.value) if self.until == "steps" else repr(self.value)
        return f"{axes} until={self.until}:{value}"

    def check(self, where: str) -> None:
        """ConfigError when the controls cannot be run together."""
        kinds = [rule.kind for rule in self.axes]
        rates = [k for k in kinds if k == "rate"]
        if self.until in SHEAR_CONDITIONS:
            if self.shear_component is None:
                raise ConfigError(f"{where}: until={self.until} needs exactly one shear "
                                  f"component at a rate (xy, xz or yz = rate:R)")
        elif self.until != "steps" and self.axes[2].kind != "rate":
            raise ConfigError(f"{where}: until={self.until} needs z=rate:R (the condition is "
                              f"crossed in the direction of the axial rate)")
        if "volume" in kinds:
            if kinds.count("volume") == 3 or not rates:
                raise ConfigError(f"{where}: a constant-volume stage needs an axis at a rate "
                                  f"that the volume axes follow")
        if "mean_stress" in kinds:
            values = {rule.value for rule in self.axes if rule.kind == "mean_stress"}
            if len(values) > 1 or kinds.count("mean_stress") == 3:
                raise ConfigError(f"{where}: mean_stress axes must share one value and leave "
                                  f"one axis with another control")
        if "b_value" in kinds:
            if kinds.count("b_value") != 1 or len(rates) != 1 or kinds.count("stress") != 1:
                raise ConfigError(f"{where}: b_value needs exactly one rate axis (sigma_1) and "
                                  f"one stress axis (sigma_3) beside it")


def _number(text: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"{where}: {text!r} is not a number") from None
    if value != value or abs(value) == float("inf"):
        raise ConfigError(f"{where}: {text!r} must be finite")
    return value


def _parse_rule(text: str, where: str, kinds: tuple, what: str) -> AxisRule:
    """A control of one of ``kinds`` from ``kind[:value]``: a known kind, a value where the
    kind takes one (a number), a rate not zero."""
    kind, _, raw = text.partition(":")
    if kind not in kinds:
        raise ConfigError(f"{where}: unknown {what} control {kind!r}; choose from "
                          f"{', '.join(kinds)}")
    if (kind in VALUED) != bool(raw):
        need = "needs a value (kind:value)" if kind in VALUED else "takes no value"
        raise ConfigError(f"{where}: {kind} {need}")
    value = _number(raw, where) if raw else 0.0
    if kind == "rate" and value == 0:
        raise ConfigError(f"{where}: rate must be non-zero [1/s] (use fixed for no motion)")
    return AxisRule(kind, value)


def parse_shear(text: str, where: str) -> AxisRule:
    """A shear component's control from ``kind[:value]`` (see the module docstring; a shear
    stress may have either sign)."""
    return _parse_rule(text, where, SHEAR_KINDS, "shear")


def parse_axis(text: str, where: str) -> AxisRule:
    """An axis control from ``kind[:value]`` (see the module docstring)."""
    rule = _parse_rule(text, where, AXIS_KINDS, "axis")
    if rule.kind in ("stress", "mean_stress") and rule.value <= 0:
        raise ConfigError(f"{where}: {rule.kind} must be a positive stress [Pa]")
    if rule.kind == "b_value" and not 0 <= rule.value <= 1:
        raise ConfigError(f"{where}: b_value must be in [0, 1]")
    return rule


def parse_stage(text: str, previous: Stage | None, where: str) -> Stage:
    """A stage from its line; axes it leaves out keep ``previous``'s controls."""
    axes = dict(zip(AXES, previous.axes)) if previous is not None else {}
    shear = None
    if previous is not None and previous.shear is not None:
        shear = dict(zip(SHEARS, previous.shear))
    until = None
    named: set[str] = set()
    for word in text.split():
        name, eq, raw = word.partition("=")
        if not eq or name not in AXES + SHEARS + ("until",):
            raise ConfigError(f"{where}: {word!r} must be x=, y=, z=, xy=, xz=, yz= or until=")
        if name in named:
            raise ConfigError(f"{where}: {name}= is given twice in one stage")
        named.add(name)
        if name == "until":
            kind, _, number = raw.partition(":")
            if kind not in UNTIL_KINDS or not number:
                raise ConfigError(f"{where}: until={raw!r} must be one of "
                                  f"{', '.join(k + ':VALUE' for k in UNTIL_KINDS)}")
            value = _number(number, where)
            if kind == "steps" and (value < 1 or value != int(value)):
                raise ConfigError(f"{where}: until=steps needs a whole number >= 1")
            until = (kind, value)
        elif name in SHEARS:
            shear = shear or {c: AxisRule("fixed") for c in SHEARS}
            shear[name] = parse_shear(raw, where)
        else:
            axes[name] = parse_axis(raw, where)
    missing = [a for a in AXES if a not in axes]
    if missing:
        raise ConfigError(f"{where}: the first stage must control every axis "
                          f"(missing {', '.join(missing)})")
    if until is None:
        raise ConfigError(f"{where}: needs until=KIND:VALUE")
    stage = Stage(tuple(axes[a] for a in AXES), *until,
                  shear=None if shear is None else tuple(shear[c] for c in SHEARS))
    stage.check(where)
    return stage


MAX_STAGES = 100_000
"""Most stages a protocol may expand to (repeats included)."""


def _repeat(text: str, stages: list[Stage], where: str) -> list[Stage]:
    """The copies a ``repeat=KxN`` line adds: the last K stages, N more times."""
    count, x, times = text.partition("=")[2].partition("x")
    if not (x and count.isdigit() and times.isdigit() and int(count) >= 1 and int(times) >= 1):
        raise ConfigError(f"{where}: {text!r} must be repeat=KxN (the last K stages N more "
                          f"times, K and N whole numbers >= 1)")
    if int(count) > len(stages):
        raise ConfigError(f"{where}: {text!r} repeats {count} stages, only {len(stages)} "
                          f"come before it")
    if len(stages) + int(count) * int(times) > MAX_STAGES:
        raise ConfigError(f"{where}: {text!r} makes more than {MAX_STAGES} stages")
    return stages[-int(count):] * int(times)


def parse_stages(lines: list[str], previous: Stage | None = None) -> list[Stage]:
    """Stages from their lines (test.stages), each checked; a line ``repeat=KxN`` adds the
    last K stages N more times (cycles in a user's protocol). ``previous``: the stage the
    lines continue (its controls are the first line's defaults)."""
    stages: list[Stage] = []
    for k, text in enumerate(lines):
        where = f"test.stages[{k}]"
        if not isinstance(text, str):
            raise ConfigError(f"{where} = {text!r}: must be a string")
        if text.strip().startswith("repeat="):
            stages.extend(_repeat(text.strip(), stages, where))
        else:
            stages.append(parse_stage(text, stages[-1] if stages else previous, where))
    return stages


def stage_lines(test: TestConfig) -> list[str]:
    """The stage lines of the test mode (test.mode = 'stages': test.stages as written)."""
    sigma, rate = repr(test.confining_pressure), test.strain_rate
    lateral = ("x=volume y=volume" if test.drainage == "undrained"
               else f"x=stress:{sigma} y=stress:{sigma}")
    mode = test.mode
    if mode == "stages":
        return list(test.stages)
    if mode in ("compression", "extension"):
        sign = 1.0 if mode == "compression" else -1.0
        return [f"{lateral} z=rate:{sign * rate!r} until=axial_strain:{sign * test.axial_strain!r}"]
    if mode == "cyclic":
        a = test.cyclic_amplitude
        until = "axial_strain" if test.cyclic_control == "strain" else "deviator_stress"
        up, down = f"z=rate:{rate!r} until={until}:{a!r}", f"z=rate:{-rate!r} until={until}:{-a!r}"
        return ([f"{lateral} {up}"] + [down, up] * test.cycles
                + [f"z=rate:{-rate!r} until={until}:0.0"])
    if mode in ("simple_shear", "cyclic_simple_shear"):
        # the cell's lateral lengths held (the rigid rings of a DSS device); drained: the
        # vertical stress held, undrained: the height too (constant volume)
        z = "z=fixed" if test.drainage == "undrained" else f"z=stress:{sigma}"
        held = f"x=fixed y=fixed {z}"
        if mode == "simple_shear":
            return [f"{held} xz=rate:{rate!r} until=shear_strain:{test.shear_strain!r}"]
        if test.cyclic_control == "strain":
            until, a = "shear_strain", test.cyclic_amplitude
        else:
            until, a = "shear_stress", test.cyclic_stress_ratio * test.confining_pressure
        up = f"xz=rate:{rate!r} until={until}:{a!r}"
        down = f"xz=rate:{-rate!r} until={until}:{-a!r}"
        return ([f"{held} {up}"] + [down, up] * test.cycles
                + [f"xz=rate:{-rate!r} until={until}:0.0"])
    if mode == "oedometer":
        return [f"x=fixed y=fixed z=rate:{rate!r} until=axial_stress:{test.axial_stress_max!r}",
                f"z=rate:{-rate!r} until=axial_stress:{sigma}"]
    if mode == "true_triaxial":
        return [f"x=stress:{sigma} y=b_value:{test.b_value!r} z=rate:{rate!r} "
                f"until=axial_strain:{test.axial_strain!r}"]
    if mode == "constant_p":
        return [f"x=mean_stress:{sigma} y=mean_stress:{sigma} z=rate:{rate!r} "
                f"until=axial_strain:{test.axial_strain!r}"]
    raise ConfigError(f"test.mode = {mode!r}: no protocol")


def stages_for(test: TestConfig) -> list[Stage]:
    """The checked stages of a test."""
    stages = parse_stages(stage_lines(test))
    check_ends(test, stages)
    return stages


def check_ends(test: TestConfig, stages: list[Stage]) -> None:
    """ConfigError for a stage that would end at once or never, where its start is known
    before the run: the first stage starts from the consolidated state (zero axial and shear
    strain, s_zz = test.confining_pressure, q = 0, tau = 0), a stage after one that ended on a
    strain starts at that strain; an axial strain beyond test.axial_strain (a shear strain
    beyond test.shear_strain) is never reached (the shear ends there first)."""
    start = {"axial_strain": 0.0, "axial_stress": test.confining_pressure,
             "deviator_stress": 0.0, "shear_strain": 0.0, "shear_stress": 0.0}
    limits = {"axial_strain": ("test.axial_strain", test.axial_strain),
              "shear_strain": ("test.shear_strain", test.shear_strain)}
    for k, stage in enumerate(stages):
        where = f"stage {k + 1} ({stage.text()})"
        if stage.until in limits and abs(stage.value) > limits[stage.until][1]:
            name, limit = limits[stage.until]
            raise ConfigError(f"{where}: never ends: the shear stops at {name} = {limit!r} "
                              f"first")
        if stage.until in start and (start[stage.until] - stage.value) * stage.direction >= 0:
            driver = "the shear rate" if stage.until in SHEAR_CONDITIONS else "z's rate"
            raise ConfigError(f"{where}: ends at once: {stage.until} starts at "
                              f"{start[stage.until]!r}, already past {stage.value!r} in the "
                              f"direction of {driver}")
        start = {stage.until: stage.value} if stage.until in limits else {}


def axial_rate(stage: Stage) -> float:
    """|z's strain rate| of a stage [1/s] (0 when z is not at a rate)."""
    z = stage.axes[2]
    return abs(z.value) if z.kind == "rate" else 0.0


def driving_rate(stage: Stage) -> float:
    """|The strain rate| that brings a stage's end condition [1/s]: the shear component's for
    a shear condition, z's otherwise (0 when it is not at a rate)."""
    if stage.until in SHEAR_CONDITIONS:
        return abs(stage.shear[stage.shear_component].value)
    return axial_rate(stage)


def shear_rate(test: TestConfig, stages: list[Stage]) -> float:
    """The fastest strain rate of any axis or shear component in the stages [1/s]
    (test.strain_rate when none is at a rate): the rate of the shear's inertial number."""
    return max((abs(rule.value) for stage in stages for rule in stage.axes + (stage.shear or ())
                if rule.kind == "rate"), default=test.strain_rate)


def stages_shear(stages: list[Stage]) -> bool:
    """Whether any of ``stages`` controls a shear component."""
    return any(stage.shear is not None for stage in stages)


def shears(test: TestConfig) -> bool:
    """Whether a test's stages control a shear component (it then runs in a sheared
    cell)."""
    return stages_shear(stages_for(test))


def boundary_name(config) -> str:
    """The warpdem/boundary.py ``BOUNDARIES`` name of a test's boundary: sample.boundary, or
    'sheared' for a periodic cell whose test shears it."""
    if config.sample.boundary == "periodic" and shears(config.test):
        return "sheared"
    return config.sample.boundary


def stage_strains(test: TestConfig, stages: list[Stage]) -> list[float]:
    """Each stage's strain path [-] in its end condition's strain (axial, or shear for a
    shear condition): the distance from the threshold before it to its own,
    test.axial_strain (test.shear_strain) for a stage that ends on a stress or a step count
    (an upper bound: the shear also ends there)."""
    out, at = [], {"axial_strain": 0.0, "shear_strain": 0.0}
    for stage in stages:
        if stage.until in at:
            out.append(abs(stage.value - at[stage.until]))
            at[stage.until] = stage.value
        else:
            out.append(test.shear_strain if stage.until in SHEAR_CONDITIONS
                       else test.axial_strain)
    return out


def planned_steps(test: TestConfig, stages: list[Stage], dt: float) -> float:
    """An upper bound of the shear's steps with time step ``dt`` [s], the rate ramp aside:
    per stage its step count, or its strain path (``stage_strains``) at the rate that drives
    its end (``driving_rate``; every other end condition needs that rate, ``Stage.check``)."""
    total = 0.0
    for stage, strain in zip(stages, stage_strains(test, stages), strict=True):
        total += stage.value if stage.until == "steps" else strain / (driving_rate(stage) * dt)
    return total


def peak_stress(test: TestConfig, stages: list[Stage]) -> float:
    """The largest stress the test asks for [Pa]: the confining pressure, the stages' stress
    controls and stress end conditions."""
    values = [test.confining_pressure]
    for stage in stages:
        values += [rule.value for rule in stage.axes if rule.kind in ("stress", "mean_stress")]
        if stage.until in STRESS_CONDITIONS:
            values.append(abs(stage.value) + (test.confining_pressure
                                              if stage.until == "deviator_stress" else 0.0))
    return max(values)


def check_boundary(config) -> None:
    """ConfigError for a test that shears (a shear component in its stages) on walls."""
    if config.sample.boundary != "periodic" and shears(config.test):
        raise ConfigError(f"test.mode = {config.test.mode!r}: shear components (xy, xz, yz) "
                          f"need sample.boundary = 'periodic' (walls cannot shear)")


TEST_CHECKS.append(stages_for)  # every TestConfig's stage lines (warpdem/config.py)
CONFIG_CHECKS.append(check_boundary)
