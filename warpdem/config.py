"""Run configuration: one frozen dataclass per TOML table, validated before anything runs.

``load_config`` merges, in order: the preset (``paper`` by default: the Chende sand parameters of
the paper's Table 1), a TOML file, then ``--set key=value`` overrides (values parsed as TOML).
Unknown keys are rejected with a close-match hint; every rule names the dotted key and value.
"""

import dataclasses
import difflib
import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """Invalid configuration; the message is one line naming the key, the value and the rule."""


TEST_MODES = ("compression", "extension", "cyclic", "oedometer", "true_triaxial", "constant_p",
              "simple_shear", "cyclic_simple_shear", "stages")
"""Values of test.mode (warpdem/protocol.py builds each one's stages)."""
UNDRAINED_MODES = ("compression", "extension", "cyclic", "simple_shear", "cyclic_simple_shear")
"""Modes with a constant-volume (test.drainage = 'undrained') variant."""
PAIR_SUM_MODES = ("auto", "scatter", "gather")
"""Values of run.pair_sum (see RunConfig.pair_sum)."""
NATIVE_MODES = ("auto", "on", "off")
"""Values of run.native (see RunConfig.native)."""


def require(ok: bool, key: str, value: Any, rule: str) -> None:
    """Raise ConfigError ``key = value: must be rule`` unless ``ok``."""
    if not ok:
        raise ConfigError(f"{key} = {value!r}: must be {rule}")


def _finite(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


LAW_CHECKS: dict = {}
"""Each contact law's name and the check of its own material keys, run on every
MaterialConfig; filled by warpdem/contact/keys.py when the package is imported (the settings
import no law, protocol or Warp: those layers register their checks here)."""
TEST_CHECKS: list = []
"""Checks of a [test] table that need the protocol layer (its stage lines), run on every
TestConfig; filled by warpdem/protocol.py when the package is imported."""
CONFIG_CHECKS: list = []
"""Checks across tables that need the protocol layer (a shear on walls), run on every
Config ``build_config`` makes; filled by warpdem/protocol.py."""


@dataclass(frozen=True)
class MaterialConfig:
    contact_law: str = "linear"
    """Contact law: 'linear' (the paper's, eqs. 1-6) or 'hertz_mindlin' (docs/physics.md)."""
    young_modulus: float = 8.0e8
    """Contact Young's modulus Y [Pa] (paper eq. 4)."""
    stiffness_ratio: float = 0.1
    """alpha = k_s / k_n [-] (paper eq. 5)."""
    friction_angle_deg: float = 22.0
    """Inter-particle friction angle phi during the test [deg]."""
    rolling_stiffness: float = 0.6
    """alpha_r, k_r = alpha_r R_i R_j k_s [-] (paper eq. 6); 0 = no rolling resistance."""
    rolling_plastic_coefficient: float = math.inf
    """eta_r, |M_r| <= eta_r min(R_i, R_j) F_n [-]; inf = no cap (the paper's choice)."""
    twisting_stiffness: float = 0.0
    """alpha_tw, k_tw = alpha_tw R_i R_j k_s [-]; 0 = no twisting resistance (paper)."""
    density: float = 2600.0
    """Grain density rho [kg/m^3]."""
    generation_friction_angle_deg: float = 20.0
    """Friction angle during radius expansion and consolidation [deg]."""
    generation_rolling_stiffness: float = 0.0
    """alpha_r during radius expansion and consolidation [-] (0, the paper's: no rolling
    resistance then; a rolling resistance, with a high generation friction, prepares a looser
    sample: docs/triaxial.md "Aiming at a porosity")."""
    shear_modulus: float = 29.0e9
    """Grain shear modulus G [Pa] (hertz_mindlin; quartz)."""
    poisson_ratio: float = 0.25
    """Grain Poisson's ratio nu [-] (hertz_mindlin)."""

    def __post_init__(self) -> None:
        require(self.contact_law in LAW_CHECKS, "material.contact_law", self.contact_law,
                f"one of {', '.join(repr(n) for n in LAW_CHECKS)}"
                f"{_hint(str(self.contact_law), list(LAW_CHECKS))}")
        for check in LAW_CHECKS.values():
            check(self)  # each law checks its own keys
        for key in ("friction_angle_deg", "generation_friction_angle_deg"):
            value = getattr(self, key)
            require(_finite(value) and 0 <= value < 90, f"material.{key}", value, "in [0, 90)")
        require(_finite(self.rolling_stiffness) and self.rolling_stiffness >= 0,
                "material.rolling_stiffness", self.rolling_stiffness, ">= 0")
        require(_finite(self.generation_rolling_stiffness)
                and self.generation_rolling_stiffness >= 0,
                "material.generation_rolling_stiffness", self.generation_rolling_stiffness,
                ">= 0")
        require(isinstance(self.rolling_plastic_coefficient, int | float)
                and self.rolling_plastic_coefficient >= 0,
                "material.rolling_plastic_coefficient", self.rolling_plastic_coefficient,
                ">= 0 (inf = no cap)")
        require(_finite(self.twisting_stiffness) and self.twisting_stiffness >= 0,
                "material.twisting_stiffness", self.twisting_stiffness, ">= 0")
        require(_finite(self.density) and self.density > 0, "material.density", self.density,
                "a positive number [kg/m^3]")


@dataclass(frozen=True)
class SampleConfig:
    particles: int = 10000
    """Number of spheres generated [-]."""
    seed: int = 1
    """Seed of the random cloud [-]."""
    radius_mean: float = 0.09e-3
    """Mean radius of the uniform size distribution [m]."""
    radius_spread: float = 1.0 / 3.0
    """Uniform radii in [mean (1 - spread), mean (1 + spread)] [-]."""
    gradation: list = field(default_factory=list)
    """Optional size distribution as [[diameter_m, percent_passing_by_mass], ...], increasing;
    replaces the uniform distribution when given."""
    packing_file: str = ""
    """Import spheres instead of generating: text 'x y z r' lines or an earlier results.h5;
    with sample.boundary = 'periodic' the file gives its cell too (a '# cell' line, or the
    results of a periodic run: docs/periodic.md "An imported packing")."""
    box_porosity: float = 0.40
    """Porosity the (cubic) box is sized for with the nominal radii [-]."""
    cloud_porosity: float = 0.70
    """Porosity of the loose random cloud (radii shrunk to fit) before expansion [-]."""
    aspect_ratio: float = 1.0
    """Box height over width, z over x and y [-]."""
    boundary: str = "walls"
    """'walls': six frictionless servo-controlled walls (the paper's apparatus); 'periodic': a
    periodic cell whose lengths the same servo drives from the cell's contact stress, so no
    sphere sits at a wall (docs/periodic.md)."""
    spatial_order: bool = True
    """Number the spheres (their pids, and so their rows) along a Morton curve of their starting
    positions, generated or imported, so spheres close in space are close in memory (faster,
    most at scale: docs/performance.md "Spatial order"); false: the generation order or the
    file's row order."""

    def __post_init__(self) -> None:
        require(isinstance(self.spatial_order, bool), "sample.spatial_order", self.spatial_order,
                "true or false")
        require(self.boundary in ("walls", "periodic"), "sample.boundary", self.boundary,
                "'walls' or 'periodic'")
        require(isinstance(self.particles, int) and not isinstance(self.particles, bool)
                and 2 <= self.particles <= 50_000_000, "sample.particles", self.particles,
                "an integer in [2, 5e7]")
        require(isinstance(self.seed, int) and self.seed >= 0, "sample.seed", self.seed,
                "a non-negative integer")
        require(_finite(self.radius_mean) and self.radius_mean > 0, "sample.radius_mean",
                self.radius_mean, "a positive radius [m]")
        require(_finite(self.radius_spread) and 0 <= self.radius_spread < 1,
                "sample.radius_spread", self.radius_spread, "in [0, 1)")
        require(_finite(self.box_porosity) and 0 < self.box_porosity < 1, "sample.box_porosity",
                self.box_porosity, "in (0, 1)")
        require(_finite(self.cloud_porosity) and self.box_porosity < self.cloud_porosity < 1,
                "sample.cloud_porosity", self.cloud_porosity, "in (sample.box_porosity, 1)")
        require(_finite(self.aspect_ratio) and 0.2 <= self.aspect_ratio <= 5,
                "sample.aspect_ratio", self.aspect_ratio, "in [0.2, 5]")
        if self.gradation:
            ok = isinstance(self.gradation, list) and all(
                isinstance(row, list) and len(row) == 2 and all(_finite(v) for v in row)
                for row in self.gradation)
            require(ok and len(self.gradation) >= 2, "sample.gradation", self.gradation,
                    "a list of at least two [diameter_m, percent_passing] pairs")
            d = [row[0] for row in self.gradation]
            p = [row[1] for row in self.gradation]
            require(all(v > 0 for v in d) and all(b > a for a, b in zip(d, d[1:])),
                    "sample.gradation", self.gradation, "positive, increasing diameters")
            require(all(b >= a for a, b in zip(p, p[1:])) and p[0] >= 0 and p[-1] == 100,
                    "sample.gradation", self.gradation,
                    "percent passing non-decreasing from >= 0 to 100")


@dataclass(frozen=True)
class PrepareConfig:
    expand_target: str = "stress"
    """Radius expansion goal: 'stress' (mean wall stress) or 'porosity'."""
    expand_stress: float = 10.0e3
    """Mean wall stress that ends expansion [Pa]; 0 = test.confining_pressure. Consolidation
    then takes the sample to sigma_r (the reference preparation expands to 10 kPa)."""
    expand_porosity: float = 0.40
    """Porosity that ends expansion when expand_target = 'porosity' [-]."""
    target_porosity: float = 0.0
    """Densification during consolidation (YADE's triax-tutorial procedure): while the porosity
    is above this value, the sphere friction, starting at the generation friction, is lowered
    by 1 % every check_interval steps (about 5 % per 500 steps), with the walls servo-held at
    sigma_r; 0 = off (the porosity is what expansion and consolidation give) [-]."""
    max_multiplier: float = 1.0025
    """Fast radius multiplier per growth update, while the mean stress is below
    slow_stress_fraction of the goal (scaled by (goal - p) / goal); it sets the porosity
    (docs/validation.md: 1.0025 gives the reference preparation's 0.413 at 100 kPa on 10,000
    spheres, YADE's 1.003 gives 0.402-0.405 here) [-]."""
    final_max_multiplier: float = 1.000025
    """Slow radius multiplier per growth update, while the mean stress is at or above
    slow_stress_fraction of the goal (scaled by (goal - p) / goal) [-]."""
    slow_stress_fraction: float = 0.5
    """Share of the expansion goal stress at and above which growth is slow [-]."""
    growth_stiffness_cap: float = -1.0
    """Cap on one growth update as a fraction of the growth that would cancel the stress error,
    (goal - p) / K_p, with K_p = dp / d ln R estimated from the contact stiffness at the walls
    or, in a periodic cell, of the whole cell (warpdem/apps/expansion.py); a value caps every
    update; 0 = off; -1 = automatic: 0.5 on the slow updates only with walls, 0.5 on every
    update in a periodic cell (docs/triaxial.md "The growth cap") [-]."""
    growth_interval: int = 10
    """Steps between radius growth updates (YADE radiusControlInterval) [-]."""
    check_interval: int = 100
    """Steps between stop-criterion checks [-]."""
    max_steps: int = 2_000_000
    """Step budget of each preparation phase; a phase that runs out stops with an error [-]."""

    def __post_init__(self) -> None:
        require(self.expand_target in ("stress", "porosity"), "prepare.expand_target",
                self.expand_target, "'stress' or 'porosity'")
        require(_finite(self.expand_stress) and self.expand_stress >= 0, "prepare.expand_stress",
                self.expand_stress, ">= 0 [Pa]")
        require(_finite(self.expand_porosity) and 0 < self.expand_porosity < 1,
                "prepare.expand_porosity", self.expand_porosity, "in (0, 1)")
        require(_finite(self.target_porosity) and 0 <= self.target_porosity < 1,
                "prepare.target_porosity", self.target_porosity, "in [0, 1) (0 = off)")
        require(_finite(self.max_multiplier) and 1 < self.max_multiplier <= 1.1,
                "prepare.max_multiplier", self.max_multiplier, "in (1, 1.1]")
        require(_finite(self.final_max_multiplier)
                and 1 < self.final_max_multiplier <= self.max_multiplier,
                "prepare.final_max_multiplier", self.final_max_multiplier,
                "in (1, prepare.max_multiplier]")
        require(_finite(self.slow_stress_fraction) and 0 < self.slow_stress_fraction <= 1,
                "prepare.slow_stress_fraction", self.slow_stress_fraction, "in (0, 1]")
        require(_finite(self.growth_stiffness_cap) and (0 <= self.growth_stiffness_cap <= 1
                                                        or self.growth_stiffness_cap == -1),
                "prepare.growth_stiffness_cap", self.growth_stiffness_cap,
                "in [0, 1] (0 = off), or -1 (automatic)")
        require(isinstance(self.growth_interval, int) and 1 <= self.growth_interval,
                "prepare.growth_interval", self.growth_interval, "an integer >= 1")
        require(isinstance(self.check_interval, int) and self.check_interval >= 1,
                "prepare.check_interval", self.check_interval, "an integer >= 1")
        require(isinstance(self.max_steps, int) and self.max_steps >= 1, "prepare.max_steps",
                self.max_steps, "an integer >= 1")


@dataclass(frozen=True)
class ServoConfig:
    stress_damping: float = 0.25
    """Share of the stress correction withheld per step (YADE stressDamping) [-]."""
    memory: float = 0.8
    """Weight of the previous wall displacement in the new one [-]."""
    max_velocity: float = 1.0
    """Largest servo wall speed [m/s]."""
    stress_tolerance: float = 0.01
    """Relative stress error every face must be within to end consolidation [-]."""
    unbalanced_limit: float = 0.01
    """Unbalanced-force ratio below which a preparation phase may end [-]."""

    def __post_init__(self) -> None:
        require(_finite(self.stress_damping) and 0 <= self.stress_damping < 1,
                "servo.stress_damping", self.stress_damping, "in [0, 1)")
        require(_finite(self.memory) and 0 <= self.memory < 1, "servo.memory", self.memory,
                "in [0, 1)")
        require(_finite(self.max_velocity) and self.max_velocity > 0, "servo.max_velocity",
                self.max_velocity, "a positive speed [m/s]")
        require(_finite(self.stress_tolerance) and 0 < self.stress_tolerance < 1,
                "servo.stress_tolerance", self.stress_tolerance, "in (0, 1)")
        require(_finite(self.unbalanced_limit) and 0 < self.unbalanced_limit < 1,
                "servo.unbalanced_limit", self.unbalanced_limit, "in (0, 1)")


@dataclass(frozen=True)
class TestConfig:
    mode: str = "compression"
    """Loading protocol of the shear (warpdem/protocol.py, docs/protocols.md): 'compression'
    (axial walls move in), 'extension' (out), 'cyclic', 'oedometer', 'true_triaxial',
    'constant_p', 'simple_shear', 'cyclic_simple_shear' (a periodic cell sheared in xz,
    docs/periodic.md), or 'stages' (test.stages as written)."""
    drainage: str = "drained"
    """'drained' (lateral walls servo-held at sigma_r) or 'undrained' (constant volume: the
    lateral walls follow the axial one so the box volume stays that of the start of shearing);
    for compression, extension and cyclic; in simple shear drained holds the vertical stress
    at sigma_r, undrained the height (the lateral lengths held either way)."""
    confining_pressure: float = 100.0e3
    """Lateral (and consolidation) stress sigma_r [Pa]."""
    strain_rate: float = 7.3
    """True axial strain rate of the shear, in either direction [1/s]."""
    axial_strain: float = 0.20
    """Target |axial strain| (logarithmic) of compression, extension, true triaxial and
    constant-p tests; in every test that does not shear a cell the shear ends when |axial
    strain| reaches it [-]."""
    max_steps: int = 100_000_000
    """Largest planned number of shear steps; a test planning more is refused before it
    starts (the paper's test plans about 1.1e6) [-]."""
    allow_dynamic: bool = False
    """Accept a planned inertial number above 1e-2, ten times the paper's quasi-static limit
    (a dynamic test; its E, nu and angles are not those of the quasi-static response)."""
    cyclic_control: str = "strain"
    """Cyclic tests: 'strain' (reversal at +-cyclic_amplitude axial strain) or 'stress' (at
    +-cyclic_amplitude deviator stress), the axial wall at test.strain_rate either way; cyclic
    simple shear: 'strain' (at +-cyclic_amplitude shear strain) or 'stress' (at tau = +-CSR
    sigma_r, CSR test.cyclic_stress_ratio), the shear at test.strain_rate."""
    cyclic_amplitude: float = 0.0
    """Cyclic tests: the single amplitude, axial strain [-] in (0, 0.05] or deviator stress
    [Pa] in (0, sigma_r), by test.cyclic_control; cyclic simple shear with 'strain': the shear
    strain [-], at most half test.shear_strain."""
    cyclic_stress_ratio: float = 0.0
    """Cyclic simple shear with cyclic_control 'stress': CSR = tau / sigma'_v0 in (0, 1), the
    reversals at tau = +-CSR test.confining_pressure [-]."""
    shear_strain: float = 0.20
    """Target |shear strain| gamma of simple shear; in every test that shears a cell the shear
    ends when |gamma| of a component reaches it [-]."""
    cycles: int = 10
    """Cyclic tests: number of full cycles [-]."""
    axial_stress_max: float = 0.0
    """Oedometer: the axial stress the loading reaches before the unloading to sigma_r [Pa]
    (above sigma_r)."""
    b_value: float = 0.5
    """True triaxial: b = (sigma_2 - sigma_3) / (sigma_1 - sigma_3) held by the y walls [-]."""
    stages: list = field(default_factory=list)
    """test.mode = 'stages': one line per stage, e.g. "x=stress:1e5 y=stress:1e5 z=rate:7.3
    until=axial_strain:0.02" (grammar: docs/protocols.md)."""
    rate_ramp_steps: float = 100.0
    """Time constant of a strain-rate wall's start from rest and of its reversals [steps]:
    each step the rate moves by (target - rate) / rate_ramp_steps (YADE strainDamping 0.99 =
    100); 0 = the target rate at once."""

    def __post_init__(self) -> None:
        require(self.mode in TEST_MODES, "test.mode", self.mode,
                " or ".join(repr(m) for m in TEST_MODES))
        require(self.drainage in ("drained", "undrained"), "test.drainage", self.drainage,
                "'drained' or 'undrained'")
        require(self.drainage == "drained" or self.mode in UNDRAINED_MODES, "test.drainage",
                self.drainage, f"'drained' with test.mode = {self.mode!r} (undrained is the "
                f"constant-volume shear of {', '.join(UNDRAINED_MODES)}; a stages test "
                f"writes x=volume y=volume)")
        require(self.cyclic_control in ("strain", "stress"), "test.cyclic_control",
                self.cyclic_control, "'strain' or 'stress'")
        require(isinstance(self.cycles, int) and 1 <= self.cycles <= 10_000, "test.cycles",
                self.cycles, "an integer in [1, 10000]")
        require(_finite(self.b_value) and 0 <= self.b_value <= 1, "test.b_value", self.b_value,
                "in [0, 1]")
        require(_finite(self.axial_stress_max) and self.axial_stress_max >= 0,
                "test.axial_stress_max", self.axial_stress_max, ">= 0 [Pa]")
        require(_finite(self.cyclic_amplitude) and self.cyclic_amplitude >= 0,
                "test.cyclic_amplitude", self.cyclic_amplitude, ">= 0")
        if self.mode == "cyclic":
            if self.cyclic_control == "strain":
                require(0 < self.cyclic_amplitude <= min(0.05, 0.5 * self.axial_strain),
                        "test.cyclic_amplitude", self.cyclic_amplitude,
                        "an axial strain in (0, 0.05] and at most half test.axial_strain (the "
                        "shear's strain limit)")
            else:
                require(0 < self.cyclic_amplitude < self.confining_pressure,
                        "test.cyclic_amplitude", self.cyclic_amplitude,
                        "a deviator stress in (0, test.confining_pressure) [Pa] (in the "
                        "extension half q cannot fall below -sigma_r)")
        require(_finite(self.shear_strain) and 0 < self.shear_strain <= 2, "test.shear_strain",
                self.shear_strain, "in (0, 2]")
        require(_finite(self.cyclic_stress_ratio) and self.cyclic_stress_ratio >= 0,
                "test.cyclic_stress_ratio", self.cyclic_stress_ratio, "in (0, 1)")
        if self.mode == "cyclic_simple_shear":
            if self.cyclic_control == "strain":
                require(0 < self.cyclic_amplitude <= 0.5 * self.shear_strain,
                        "test.cyclic_amplitude", self.cyclic_amplitude,
                        "a shear strain in (0, test.shear_strain / 2] with test.mode = "
                        "'cyclic_simple_shear'")
            else:
                require(0 < self.cyclic_stress_ratio < 1, "test.cyclic_stress_ratio",
                        self.cyclic_stress_ratio, "in (0, 1) with test.mode = "
                        "'cyclic_simple_shear' and test.cyclic_control = 'stress'")
        if self.mode == "oedometer":
            require(self.axial_stress_max > self.confining_pressure, "test.axial_stress_max",
                    self.axial_stress_max, "above test.confining_pressure with test.mode = "
                    "'oedometer' (the loading starts at sigma_r)")
        require(self.mode == "stages" or not self.stages, "test.stages", self.stages,
                "empty unless test.mode = 'stages'")
        require(self.mode != "stages" or bool(self.stages), "test.stages", self.stages,
                "a list of stage lines with test.mode = 'stages'")
        require(_finite(self.confining_pressure) and self.confining_pressure > 0,
                "test.confining_pressure", self.confining_pressure, "a positive stress [Pa]")
        require(_finite(self.strain_rate) and self.strain_rate > 0, "test.strain_rate",
                self.strain_rate, "> 0 [1/s]")
        require(_finite(self.axial_strain) and 0 < self.axial_strain < 1, "test.axial_strain",
                self.axial_strain, "in (0, 1)")
        require(isinstance(self.max_steps, int) and self.max_steps >= 1, "test.max_steps",
                self.max_steps, "an integer >= 1")
        require(isinstance(self.allow_dynamic, bool), "test.allow_dynamic", self.allow_dynamic,
                "true or false")
        require(_finite(self.rate_ramp_steps) and (self.rate_ramp_steps == 0
                                                   or self.rate_ramp_steps >= 1),
                "test.rate_ramp_steps", self.rate_ramp_steps, "0 (off) or >= 1 [steps]")
        for check in TEST_CHECKS:
            check(self)  # the protocol's: every stage line, one error line for a bad one


@dataclass(frozen=True)
class RunConfig:
    device: str = "cpu"
    """Warp device: 'cpu' or 'cuda:N'."""
    dt_factor: float = 0.5
    """dt = dt_factor times the contact law's step scale [-]: linear min(R) sqrt(rho / Y) (0.5: the
    paper's half P-wave time), hertz_mindlin the Rayleigh time (docs/physics.md)."""
    damping: float = 0.2
    """Global damping lambda [-] (YADE NewtonIntegrator)."""
    skin_factor: float = 0.1
    """Verlet skin over the mean radius [-]."""
    progress_interval: int = 5000
    """Steps between progress lines [-]."""
    pair_sum: str = "auto"
    """How pair forces are summed per particle: 'scatter' (one pass, relies on the CPU's serial
    launch order), 'gather' (per-pair results then one thread per particle: deterministic on
    any device, same bits as the scatter on the CPU) or 'auto' (scatter on the CPU, gather on
    a GPU)."""
    native: str = "auto"
    """The CPU's native code (the contact laws' walk and wall pass, the leapfrog, the list
    search, the halo copies; the same bits as the Warp kernels they replace, docs/design.md):
    'auto' (on the CPU where a law has it), 'on' (the same, and the device must be the CPU)
    or 'off' (the Warp kernels everywhere)."""

    def __post_init__(self) -> None:
        require(self.pair_sum in PAIR_SUM_MODES, "run.pair_sum", self.pair_sum,
                "'auto', 'scatter' or 'gather'")
        require(self.native in NATIVE_MODES, "run.native", self.native, "'auto', 'on' or 'off'")
        require(self.native != "on" or self.device == "cpu", "run.native", self.native,
                "'on' needs run.device = 'cpu' (the native code runs on the CPU only)")
        ok = self.device == "cpu" or (self.device.startswith("cuda:")
                                      and self.device[5:].isdigit())
        require(ok, "run.device", self.device, "'cpu' or 'cuda:N'")
        require(_finite(self.dt_factor) and 0 < self.dt_factor <= 1, "run.dt_factor",
                self.dt_factor, "in (0, 1]")
        require(_finite(self.damping) and 0 <= self.damping < 1, "run.damping", self.damping,
                "in [0, 1)")
        require(_finite(self.skin_factor) and 0 < self.skin_factor <= 2, "run.skin_factor",
                self.skin_factor, "in (0, 2]")
        require(isinstance(self.progress_interval, int) and self.progress_interval >= 1,
                "run.progress_interval", self.progress_interval, "an integer >= 1")


@dataclass(frozen=True)
class OutputConfig:
    record_interval: int = 500
    """Steps between recorded rows of the time series [-]."""
    strain_interval: float = 1.0e-4
    """Axial strain between recorded rows during shear (at most record_interval steps) [-]."""
    network_interval: int = 10
    """Shear rows between the rows that take the contact network's values (fabric, force
    anisotropies, rattlers: docs/triaxial.md "Fabric and networks"; NaN on the others); the
    first and last row of each stage take them too [-]."""
    vtk_interval: int = 0
    """Steps between VTU frames; 0 = off."""
    plots: bool = True
    """Write plots/*.png with matplotlib."""
    checkpoint_interval: int = 50000
    """Steps between checkpoints (and live rewrites of results.h5); 0 = only at the end."""

    def __post_init__(self) -> None:
        require(isinstance(self.record_interval, int) and self.record_interval >= 1,
                "output.record_interval", self.record_interval, "an integer >= 1")
        require(_finite(self.strain_interval) and 0 < self.strain_interval <= 0.05,
                "output.strain_interval", self.strain_interval, "in (0, 0.05]")
        require(isinstance(self.network_interval, int) and self.network_interval >= 1,
                "output.network_interval", self.network_interval, "an integer >= 1")
        require(isinstance(self.vtk_interval, int) and self.vtk_interval >= 0,
                "output.vtk_interval", self.vtk_interval, "an integer >= 0")
        require(isinstance(self.plots, bool), "output.plots", self.plots, "true or false")
        require(isinstance(self.checkpoint_interval, int) and self.checkpoint_interval >= 0,
                "output.checkpoint_interval", self.checkpoint_interval, "an integer >= 0")


@dataclass(frozen=True)
class Config:
    material: MaterialConfig = field(default_factory=MaterialConfig)
    sample: SampleConfig = field(default_factory=SampleConfig)
    prepare: PrepareConfig = field(default_factory=PrepareConfig)
    servo: ServoConfig = field(default_factory=ServoConfig)
    test: TestConfig = field(default_factory=TestConfig)
    run: RunConfig = field(default_factory=RunConfig)
    output: OutputConfig = field(default_factory=OutputConfig)


TABLES = {f.name: f.type for f in fields(Config)}

PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "paper": {},
    "quick": {
        "sample": {"particles": 2000},
        "test": {"strain_rate": 68.9, "axial_strain": 0.15},
        "output": {"record_interval": 250},
    },
    "tiny": {
        "sample": {"particles": 300},
        "test": {"strain_rate": 400.0, "axial_strain": 0.05},
        "prepare": {"final_max_multiplier": 1.001, "expand_stress": 0.0},
        "servo": {"stress_tolerance": 0.02, "unbalanced_limit": 0.02},
        "output": {"record_interval": 100, "plots": False},
    },
}
"""Named starting points: 'paper' = Table 1 of the paper (Chende sand, 10,000 particles);
'quick' = 2,000 particles at the paper's quasi-static limit, an inertial number of 1e-3
(planned from sample.radius_mean; under a minute on 2 cores); 'tiny' = a few
hundred particles for tests, expanded straight to sigma_r with a fast slow multiplier
(1.001: fewer steps; warpdem/apps/expansion.py)."""


def _hint(word: str, options: list[str]) -> str:
    close = difflib.get_close_matches(word, options, n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _merge(base: dict, update: dict, where: str = "") -> dict:
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in base.items()}
    for key, value in update.items():
        dotted = f"{where}{key}"
        if not where:
            if key not in TABLES:
                raise ConfigError(f"{dotted}: unknown table{_hint(key, list(TABLES))}")
            if not isinstance(value, dict):
                raise ConfigError(f"{dotted} = {value!r}: must be a table")
            out[key] = _merge(out.get(key, {}), value, f"{key}.")
        else:
            table = where[:-1]
            names = [f.name for f in fields(TABLES[table])]
            if key not in names:
                raise ConfigError(f"{dotted}: unknown key{_hint(key, names)}")
            out[key] = value
    return out


def _coerce(table: str, values: dict) -> dict:
    """Accept ints for float fields (TOML '1' for 1.0) and reject wrong types clearly."""
    out = {}
    for f in fields(TABLES[table]):
        if f.name not in values:
            continue
        value = values[f.name]
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if type(default) is not type(value) and not (isinstance(default, list)
                                                     and isinstance(value, list)):
            raise ConfigError(f"{table}.{f.name} = {value!r}: must be of type "
                              f"{type(default).__name__}")
        out[f.name] = value
    return out


def parse_assignment(text: str) -> dict:
    """``a.b=value`` (value as TOML, bare words as strings) -> {'a': {'b': value}}."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: must be key=value")
    key, raw = (s.strip() for s in text.split("=", 1))
    parts = key.split(".")
    if len(parts) != 2 or not all(parts):
        raise ConfigError(f"--set {key!r}: must name table.key, e.g. test.mode")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return {parts[0]: {parts[1]: value}}


def with_assignments(values: dict, assignments: list[str]) -> dict:
    """Nested tables ``values`` with ``key=value`` overrides applied (as ``--set`` does)."""
    for text in assignments:
        values = _merge(values, parse_assignment(text))
    return values


def build_config(values: dict) -> Config:
    """Config from a nested dict of tables (missing keys take their defaults)."""
    merged = _merge({}, values)
    kwargs = {name: TABLES[name](**_coerce(name, merged.get(name, {}))) for name in TABLES}
    config = Config(**kwargs)
    for check in CONFIG_CHECKS:
        check(config)
    if config.prepare.expand_target == "porosity":
        require(config.prepare.expand_porosity > config.sample.box_porosity - 0.3,
                "prepare.expand_porosity", config.prepare.expand_porosity,
                "reachable from sample.box_porosity")
    return config


def load_config(path: str | Path | None = None, preset: str | None = None,
                assignments: list[str] | None = None) -> Config:
    """Preset, then TOML file, then ``key=value`` overrides -> validated Config."""
    name = preset or "paper"
    if name not in PRESETS:
        raise ConfigError(f"--preset {name!r}: unknown preset{_hint(name, list(PRESETS))}; "
                          f"choose from {', '.join(PRESETS)}")
    values = _merge({}, PRESETS[name])
    if path is not None:
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"--config {str(path)!r}: file not found")
        try:
            data = tomllib.loads(path.read_text())
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
            raise ConfigError(f"--config {str(path)!r}: malformed TOML: {error}") from None
        values = _merge(values, data)
    return build_config(with_assignments(values, assignments or []))


def config_to_dict(config: Config) -> dict:
    """Nested plain dict of a Config (for TOML and HDF5 attributes)."""
    return dataclasses.asdict(config)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


def config_to_toml(config: Config) -> str:
    """Fully resolved TOML text of a Config (loads back to an equal Config)."""
    lines = []
    for table, values in config_to_dict(config).items():
        lines.append(f"[{table}]")
        lines.extend(f"{key} = {_toml_value(value)}" for key, value in values.items())
        lines.append("")
    return "\n".join(lines)
