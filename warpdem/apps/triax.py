"""The numerical triaxial apparatus (paper section 2.2; docs/triaxial.md).

Phases, each with its stop criterion (logged when it ends):
0 generate     random loose cloud (or an imported packing, box fitted around it);
1 expand       walls fixed, friction phi_gen, no rolling; radii multiplied every
               growth_interval steps by the rule of warpdem/apps/expansion.py (fast growth below
               half the goal stress, slow above, chosen afresh each update); ends when
               |sigma_mean - goal| <= tol goal and the unbalanced force < limit (target
               'stress'), or when the porosity reaches the goal and the sample settled;
2 consolidate  all six walls servo-controlled to sigma_r; with prepare.target_porosity > 0 the
               friction is lowered 1 % per check while the porosity is above it (YADE's
               triax-tutorial densification); ends when every face is within tol of sigma_r,
               the unbalanced force < limit and the porosity reached (if set); then
               friction -> phi, rolling on;
3 shear        axial walls at a true strain rate (in for compression, out for extension) that
               starts from rest and reaches the target with test.rate_ramp_steps as time
               constant; lateral walls servo-held at sigma_r; ends at the target |axial strain|.
The same code runs on any communicator: all decisions use exact or correctly rounded global sums.
"""

import dataclasses
import logging
import math
import sys
import time

import numpy as np
from mpi4py import MPI

from warpdem import stop
from warpdem.analysis import SIMPLE_SHEAR_MODES, analyze, chang_model, dimensionless_numbers
from warpdem.apps.expansion import ExpansionControl
from warpdem.cell import CellFrame
from warpdem.config import Config, ConfigError, MaterialConfig
from warpdem.contact.registry import LAWS
from warpdem.diagnostics import (contact_stress, diagnostics, escaped, measure_contacts,
                                 network)
from warpdem.fabric import missing_row
from warpdem.packing import (MAX_IMPORT_OVERLAP, box_for, fitted_box, morton_order,
                             random_cloud, read_cell, read_packing, sample_radii,
                             worst_periodic_overlap)
from warpdem.phases import CONSOLIDATE, EXPAND, FINISHED, GENERATE, PHASE_NAMES, SHEAR
from warpdem.porosity import interior_porosity
from warpdem.protocol import (SHEAR_CONDITIONS, STRESS_CONDITIONS, parse_stages, peak_stress,
                               planned_steps, shear_rate, shears, stages_for, stages_shear)
from warpdem.recorder import Recorder
from warpdem.parallel.domain import DecompositionError
from warpdem.simulation import Simulation, UnstableError
from warpdem.walls.servo import AxisControl, WallServo

log = logging.getLogger(__name__)

INTERIOR_MARGIN_DIAMETERS = 2.0
"""Distance from the walls, in mean diameters, of the box whose porosity is
``porosity_interior`` [-]."""
MIN_DENSIFY_FRICTION_DEG = 0.01
"""Densification gives up once the friction is below this and the sample has settled."""


MIN_SPHERES = 100
"""Fewest spheres of a triaxial test: below this the box edge is under about five mean
diameters, so nothing of the sample lies two diameters from every wall (the interior box of
``porosity_interior`` is empty) and each wall stress rests on a handful of contacts."""
MAX_OVERLAP_RATIO = 0.1
"""Largest estimated mean overlap over the radius at the test's largest stress
(warpdem/contact/model.py MEAN_FORCE_FACTOR): past it the soft-contact model no longer
describes grains (docs/triaxial.md "Checks before a run")."""
MAX_INERTIAL_NUMBER = 1e-2
"""Largest planned inertial number accepted without test.allow_dynamic: ten times the
paper's quasi-static limit (its Figure 4)."""


def imported_cell(config: Config, centres: np.ndarray, radii: np.ndarray) -> tuple:
    """((lower, upper), tilts) [m] of an imported periodic packing's cell (warpdem/packing.py
    ``read_cell``), checked: no overlap across its faces beyond MAX_IMPORT_OVERLAP (a cell that
    does not fit the packing), and a tilted cell only for a test that shears it."""
    path = config.sample.packing_file
    lower, upper, tilt = read_cell(path)
    where = f"sample.packing_file = {str(path)!r}"
    if np.any(tilt != 0.0) and not shears(config.test):
        raise ConfigError(f"{where}: a tilted cell (xy xz yz = {' '.join(map(str, tilt))}) "
                          f"needs a test that shears it (shear components in its stages)")
    overlap, i, j = worst_periodic_overlap(centres, radii, CellFrame(lower, upper - lower, tilt))
    if overlap > MAX_IMPORT_OVERLAP:
        raise ConfigError(f"{where}: spheres {i} and {j} (0-based) overlap by {overlap:.3g} of "
                          f"the smaller radius across the cell's faces, more than "
                          f"{MAX_IMPORT_OVERLAP:g}: the cell does not fit the packing")
    return (lower, upper), tilt


def check_plan(config: Config) -> None:
    """ConfigError for a test that cannot give usable values, before anything runs: too few
    spheres, too many planned shear steps, a dynamic inertial number, or a stress the grains
    cannot carry; an imported packing (sample.packing_file) is read for its radii, and in a
    periodic run for its cell (a ConfigError when it is unusable)."""
    radii = None
    if config.sample.packing_file:
        centres, radii = read_packing(config.sample.packing_file)
        if config.sample.boundary == "periodic":
            imported_cell(config, centres, radii)
    s, t, m = config.sample, config.test, config.material
    if radii is not None:
        count, r_min, r_mean = len(radii), float(radii.min()), float(radii.mean())
        where = f"sample.packing_file = {s.packing_file!r}"
    elif s.gradation:
        table = np.asarray(s.gradation, dtype=np.float64)
        count, r_min = s.particles, 0.5 * float(table[0, 0])
        r_mean = 0.5 * float(np.interp(50.0, table[:, 1], table[:, 0]))
        where = f"sample.particles = {s.particles}"
    else:
        count, r_min = s.particles, s.radius_mean * (1.0 - s.radius_spread)
        r_mean = s.radius_mean
        where = f"sample.particles = {s.particles}"
    if count < MIN_SPHERES:
        raise ConfigError(f"{where}: a triaxial test needs at least {MIN_SPHERES} spheres "
                          f"(with fewer, no sphere lies two diameters from every wall)")
    law = LAWS[m.contact_law]
    dt = law.time_step(m, r_min, config.run.dt_factor)
    stages = stages_for(t)
    rate = shear_rate(t, stages)
    key = "test.strain_rate" if t.mode != "stages" else "test.stages"
    steps = planned_steps(t, stages, dt)
    if steps > t.max_steps:
        raise ConfigError(f"{key}: the shear plans {steps:.3g} steps (dt {dt:.3g} s), more than "
                          f"test.max_steps = {t.max_steps}: raise the strain rate, lower the "
                          f"strains or raise test.max_steps")
    inertial = rate * r_mean * math.sqrt(m.density / t.confining_pressure)
    if inertial > MAX_INERTIAL_NUMBER and not t.allow_dynamic:
        raise ConfigError(f"{key}: a strain rate of {rate!r} /s gives an inertial number "
                          f"{inertial:.3g} > {MAX_INERTIAL_NUMBER:g}, a dynamic test, not a "
                          f"quasi-static one: lower the rate or set test.allow_dynamic = true")
    stress = max(peak_stress(t, stages), config.prepare.expand_stress)
    overlap = law.overlap_ratio(m, stress)
    if overlap > MAX_OVERLAP_RATIO:
        raise ConfigError(f"test.confining_pressure = {t.confining_pressure!r}: at {stress:.3g} "
                          f"Pa the mean contact overlaps {overlap:.3g} of the radius, more than "
                          f"{MAX_OVERLAP_RATIO:g}: this material is too soft for that stress "
                          f"(stiffer grains or a lower stress)")


class PhaseBudgetError(RuntimeError):
    """A preparation phase did not reach its criterion within prepare.max_steps."""


class TestFailure(Exception):
    """A test that could not give its values (raised on every rank together: global
    criteria): ``status`` 'unstable' or 'preparation failed', and the error's ``message``.
    ``of`` makes one from the errors a run raises (``FAILURES``)."""

    def __init__(self, status: str, message: str):
        super().__init__(f"{status}: {message}")
        self.status, self.message = status, message

    @classmethod
    def of(cls, error: Exception) -> "TestFailure":
        if isinstance(error, TestFailure):
            return error
        if isinstance(error, PhaseBudgetError):
            return cls("preparation failed", str(error))
        if isinstance(error, DecompositionError):
            return cls("unstable", f"the box shrank below the ranks' halo widths ({error})")
        return cls("unstable", str(error))

    @property
    def line(self) -> str:
        """The failure as the CLI prints it ('unstable run: ...', 'preparation failed: ...')."""
        what = "unstable run" if self.status == "unstable" else self.status
        return f"{what}: {self.message}"


FAILURES = (UnstableError, PhaseBudgetError, DecompositionError, TestFailure)
"""What ends a test without its values (exit 3, records kept)."""

EXIT_UNSTABLE = 3
"""The exit code of a test that ended without its values (FAILURES)."""


@dataclasses.dataclass(frozen=True)
class Outcome:
    """How a test run ended: ``code`` 0 (finished), EXIT_UNSTABLE (failed, records kept) or
    128 + a signal (stopped); ``summary`` what summary.json got (None when stopped);
    ``line`` the one line a CLI prints for it (None when finished)."""

    code: int
    summary: dict | None
    line: str | None


def run_test(test, out, body, config_text: str, attrs: dict, checkpoints=None) -> Outcome:
    """Run ``body()`` (the test's work; returns its summary) into ``out``: the one run policy
    of triax, sweep and calibrate (collective; docs/results.md "How a run ends"). config.toml is
    written first; results.h5 and curves.csv always, whatever the end. A test that fails
    (FAILURES) keeps its records and writes a summary.json of its ``status`` and ``error``.
    A test stopped by a signal writes no summary.json; with ``checkpoints`` (a Checkpointer)
    it writes the checkpoint to resume from, once it has begun (phase > 0); without, the stop
    is raised on once the records are written (a study's test reruns whole)."""
    from warpdem.io import outdir, results

    outdir.rank0_writes(test.comm, lambda: results.write_config(out, config_text))
    test.checkpoints = checkpoints
    try:
        summary = body()
        if checkpoints is not None:
            checkpoints.write(test)
        outcome = Outcome(0, summary, None)
    except FAILURES as error:
        failure = TestFailure.of(error)
        rows = len(test.recorder.rows.get("step", []))
        outcome = Outcome(EXIT_UNSTABLE, {"status": failure.status, "error": failure.message},
                          f"error: {failure.line}; keeping the {rows} recorded rows")
    except stop.Interrupted as interrupted:
        if checkpoints is None:
            results.write_outputs(test, out, None, attrs)
            raise
        step = test.sim.step_count
        if test.phase > 0:
            checkpoints.write(test)
            line = f"stopped at step {step} by {interrupted}; resume with --resume {out}"
        else:
            line = f"stopped at step {step} by {interrupted}, before anything to resume"
        outcome = Outcome(interrupted.exit_code, None, line)
    results.write_outputs(test, out, outcome.summary, attrs)
    return outcome


def preparation_material(material: MaterialConfig, friction_deg: float) -> MaterialConfig:
    """The material of expansion and consolidation: friction ``friction_deg``, the rolling
    stiffness ``generation_rolling_stiffness``, no twisting resistance."""
    return dataclasses.replace(material, friction_angle_deg=friction_deg,
                               rolling_stiffness=material.generation_rolling_stiffness,
                               twisting_stiffness=0.0)


class Triaxial:
    """One triaxial test on a communicator.

    Args:
        config: validated configuration.
        comm: communicator of the ranks running this test.
    """

    def __init__(self, config: Config, comm: MPI.Comm, output_dir=None):
        self.config = config
        self.comm = comm
        self.output_dir = output_dir
        self.vtu = None
        self.next_frame = 0
        self.loop: dict = {}
        self.checkpoints = None
        self.timing = {"wall_time_s": 0.0, "shear_steps": 0, "shear_seconds": 0.0,
                       "network_seconds": 0.0}
        """Totals of the earlier segments of this run (restored from its checkpoint)."""
        self._shear_from: tuple[int, float] | None = None
        self.recorder = Recorder()
        self.phase = GENERATE
        self.stages = stages_for(config.test)
        """The shear's stages (warpdem/protocol.py)."""
        self.shears = stages_shear(self.stages)
        """Whether the stages shear the cell (test.shear_strain then ends the shear)."""
        self.sim: Simulation | None = None
        self.start_time = time.perf_counter()
        self.info: dict = {}
        self.imported = False
        self._last_step, self._last_time = 0, time.perf_counter()

    # ---- set-up ---------------------------------------------------------------------------

    def generate(self, packing: tuple | None = None, box: tuple | None = None) -> None:
        """Phase 0: the particle set and the box; builds the Simulation. ``packing``: (centres,
        radii) [m] to use instead of the configured sample (as an import), in the tightest box
        around it or in ``box`` (lower, upper) [m]."""
        c = self.config
        rng = np.random.default_rng(c.sample.seed)
        sigma = c.test.confining_pressure
        tilt = np.zeros(3)
        if packing is None and c.sample.packing_file:
            packing = read_packing(c.sample.packing_file)
            if c.sample.boundary == "periodic":
                box, tilt = imported_cell(c, *packing)
        if packing is not None:
            centres, radii = packing
            if box is None:
                lower, upper = fitted_box(centres, radii)
            else:
                lower, upper = (np.asarray(v, dtype=float) for v in box)
            self.imported = True
        else:
            nominal = sample_radii(c.sample, rng)
            lower, upper = box_for(nominal, c.sample.box_porosity, c.sample.aspect_ratio)
            shrink = ((1.0 - c.sample.cloud_porosity) / (1.0 - c.sample.box_porosity)) ** (1 / 3)
            radii = nominal * shrink
            centres = random_cloud(radii, lower, upper, rng)
            self.imported = False
        if c.sample.spatial_order:
            order = morton_order(centres)
            centres, radii = centres[order], radii[order]
        area = float((upper - lower)[0] * (upper - lower)[1])
        servo = WallServo(lower, upper, c.servo.stress_damping, c.servo.memory,
                          c.servo.max_velocity)
        servo.tilt[:] = tilt
        material = preparation_material(c.material, c.material.generation_friction_angle_deg)
        sim = Simulation.for_config(c, self.comm, servo, float(np.mean(radii)), material,
                                    force_scale=sigma * area)
        sim.load(np.arange(len(radii), dtype=np.int64), centres, radii)
        self.sim = sim
        sim.domain.check_width(lower, upper, sim.halo)
        self._set_dt()
        log.info("generate: %d spheres, box %.4g x %.4g x %.4g mm, %s, dt %.3g s, %d ranks %s",
                 len(radii), *(1e3 * (upper - lower)),
                 "imported" if self.imported else "random cloud", sim.dt, self.comm.size,
                 sim.domain.dims)

    def _set_dt(self) -> None:
        c = self.config
        r_min = self.comm.allreduce(float(self.sim.owned("radius").min(initial=math.inf)),
                                    op=MPI.MIN)
        self.sim.set_dt(self.sim.law.time_step(c.material, r_min, c.run.dt_factor))

    # ---- measurements ---------------------------------------------------------------------

    def stresses(self) -> np.ndarray:
        """Wall stresses of the last step [Pa], shape (6,)."""
        return self.sim.walls.stresses(self.sim.boundary.face_force)

    def axis_stresses(self) -> np.ndarray:
        """sigma_xx, sigma_yy, sigma_zz of the last step [Pa] (each the mean of two walls)."""
        return self.sim.walls.axis_stresses(self.sim.boundary.face_force)

    def record(self, network: bool = False) -> dict:
        """Append one row to the series (collective); with ``network`` a shear row that takes
        the contact network's values."""
        sim = self.sim
        d = diagnostics(sim)
        sxx, syy, szz = self.axis_stresses()
        volume = float(np.prod(sim.walls.lengths))
        porosity = 1.0 - d["solid_volume"] / volume
        self.recorder.add(
            step=sim.step_count, time=sim.time, phase=self.phase,
            stage=self.loop.get("stage", -1) if self.phase == SHEAR else -1,
            stress_xx=sxx, stress_yy=syy,
            stress_zz=szz, deviator_stress=szz - 0.5 * (sxx + syy),
            mean_stress=(sxx + syy + szz) / 3.0, porosity=porosity,
            coordination_number=d["coordination_number"], unbalanced_force=d["unbalanced_force"],
            kinetic_energy=d["kinetic_energy"], wall_lower=sim.walls.lower.copy(),
            wall_upper=sim.walls.upper.copy(), wall_force=sim.boundary.face_force.copy(),
            wall_stiffness=sim.boundary.face_stiffness.copy(), **sim.boundary.record_fields(),
            **self._network_row(network))
        self._check_sanity(d, volume)
        d["porosity"] = porosity
        return d

    def _network_row(self, take: bool) -> dict:
        """The contact network's values of a row that takes them (warpdem/fabric.py;
        collective), NaN on the others (docs/triaxial.md "Fabric and networks")."""
        if not take:
            return missing_row()
        start = time.perf_counter()
        row = network(self.sim)
        self.timing["network_seconds"] = (self.timing.get("network_seconds", 0.0)
                                          + time.perf_counter() - start)
        return row

    def _check_sanity(self, d: dict, volume: float) -> None:
        sim = self.sim
        where = f"step {sim.step_count}, phase {PHASE_NAMES[self.phase]}"
        if not math.isfinite(d["kinetic_energy"]):
            raise UnstableError(f"non-finite kinetic energy at {where}")
        if d["kinetic_energy"] > self.config.test.confining_pressure * volume:
            raise UnstableError(f"kinetic energy blew up ({d['kinetic_energy']:.3g} J) at {where}")
        lost = escaped(sim, 2.0 * d["radius_max"])
        if lost:
            raise UnstableError(f"{lost} particles left the walls at {where}")

    def _progress(self, label: str, extra: str = "") -> None:
        sim = self.sim
        now = time.perf_counter()
        rate = (sim.step_count - self._last_step) / max(now - self._last_time, 1e-9)
        self._last_step, self._last_time = sim.step_count, now
        text = "%-11s step %8d  sxx %8.1f syy %8.1f szz %8.1f kPa  %6.0f steps/s %s" % (
            label, sim.step_count, *(1e-3 * self.axis_stresses()), rate, extra)
        if self.comm.rank == 0 and sys.stderr.isatty():
            # a live, self-overwriting line on a terminal; plain log lines otherwise
            sys.stderr.write("\r" + text[:150].ljust(150))
            sys.stderr.flush()
        else:
            log.info("%s", text)

    def frame(self, force: bool = False) -> None:
        """Write a VTU frame when one is due (every output.vtk_interval steps) or ``force``."""
        interval = self.config.output.vtk_interval
        if interval == 0 or self.output_dir is None:
            return
        if not force and self.sim.step_count < self.next_frame:
            return
        if self.vtu is None:
            from warpdem.io.vtu import VtuWriter

            self.vtu = VtuWriter(self.output_dir, self.comm)
        measure_contacts(self.sim)  # fills the per-particle contact numbers
        self.vtu.write(self.sim, self.stresses(),
                       self.info.get("box_initial") if self.phase == SHEAR else None)
        self.next_frame = (self.sim.step_count // interval + 1) * interval

    def _end_line(self) -> None:
        if self.comm.rank == 0 and sys.stderr.isatty():
            sys.stderr.write("\n")

    # ---- phases ---------------------------------------------------------------------------

    def _phase_budget(self, name: str) -> None:
        if self.sim.step_count - self.loop["start"] >= self.config.prepare.max_steps:
            raise PhaseBudgetError(f"{name} did not reach its goal in prepare.max_steps = "
                                   f"{self.config.prepare.max_steps} steps")

    def expansion_control(self) -> ExpansionControl:
        """The radius growth rule of phase 1 from the config (warpdem/apps/expansion.py)."""
        p = self.config.prepare
        by_stress = p.expand_target == "stress"
        goal = (p.expand_stress or self.config.test.confining_pressure) if by_stress else 0.0
        return ExpansionControl(goal_stress=goal,
                                goal_porosity=0.0 if by_stress else p.expand_porosity,
                                fast=p.max_multiplier, slow=p.final_max_multiplier,
                                slow_fraction=p.slow_stress_fraction,
                                **self.growth_cap())

    def growth_cap(self) -> dict:
        """prepare.growth_stiffness_cap resolved (ExpansionControl's growth_cap and
        fast_capped): a value caps every update; automatic (-1) is 0.5 on every update in a
        periodic cell, where the whole packing jams at once (no compliant wall layer) and
        uncapped growth swings between jam and collapse (docs/periodic.md), and 0.5 on the slow
        updates only with walls (docs/triaxial.md "The growth cap")."""
        cap = self.config.prepare.growth_stiffness_cap
        if cap == -1.0:
            return {"growth_cap": 0.5,
                    "fast_capped": self.config.sample.boundary == "periodic"}
        return {"growth_cap": cap, "fast_capped": True}

    def expand(self, resume: bool = False) -> None:
        """Phase 1: radius expansion with fixed walls."""
        c = self.config
        sim = self.sim
        control = self.expansion_control()
        if control.growth_cap > 0.0:
            # the cap reads the cell's stiffness at each growth: a fresh one, every step (a
            # held one, up to 4 steps old, let the quick cell grow denser and stronger:
            # docs/periodic.md "How it works")
            sim.boundary.take_stiffness_every_step(True)
        if not resume:
            self.phase = EXPAND
            sim.walls.fix()
            self.loop = {"start": sim.step_count, "porosity": 1.0, "radius_mean": 0.0}
        loop = self.loop
        check = c.prepare.check_interval
        growth = c.prepare.growth_interval
        while True:
            self._phase_budget("expand")
            stepped = 0
            while stepped < check:
                since_start = sim.step_count - loop["start"]
                if since_start % growth == 0:
                    stiffness = (sim.boundary.packing_stiffness(loop["radius_mean"])
                                 if control.growth_cap > 0.0 else 0.0)
                    factor = control.multiplier(float(np.mean(self.stresses())),
                                                loop["porosity"], stiffness)
                    if factor != 1.0:
                        sim.scale_radii(factor)
                        if loop["porosity"] < 1.0:
                            # the solid volume grew as factor^3 in the fixed box
                            loop["porosity"] = 1.0 - (1.0 - loop["porosity"]) * factor**3
                # the steps up to the next growth in one call, so that on several ranks each
                # step's collective completes behind the next step's ghost refresh
                count = min(check - stepped, growth - since_start % growth)
                sim.step(count)
                stepped += count
            d = self.record()
            loop["porosity"] = d["porosity"]
            loop["radius_mean"] = d["radius_mean"]
            sigma = float(np.mean(self.stresses()))
            if (sim.step_count - loop["start"]) % c.run.progress_interval < check:
                self._progress("expand", f"n {d['porosity']:.4f} unb {d['unbalanced_force']:.3g}")
            if control.reached(sigma, d["porosity"], c.servo.stress_tolerance) and \
                    d["unbalanced_force"] < c.servo.unbalanced_limit:
                break
            self.after_record()
        sim.boundary.take_stiffness_every_step(False)
        self._set_dt()
        self.frame(force=True)
        self._end_line()
        log.info("expand: done at step %d: mean stress %.4g Pa, porosity %.4f, unbalanced %.3g",
                 sim.step_count, sigma, d["porosity"], d["unbalanced_force"])

    def consolidate(self, resume: bool = False) -> None:
        """Phase 2: isotropic servo consolidation to sigma_r."""
        c = self.config
        sim = self.sim
        sigma_r = c.test.confining_pressure
        target = c.prepare.target_porosity
        m = c.material
        if not resume:
            self.phase = CONSOLIDATE
            sim.walls.set_stress((0, 1, 2), sigma_r)
            self.loop = {"start": sim.step_count, "friction": m.generation_friction_angle_deg}
        loop = self.loop
        check = c.prepare.check_interval
        while True:
            self._phase_budget("consolidate")
            sim.step(check)
            d = self.record()
            error = float(np.max(np.abs(self.stresses() - sigma_r))) / sigma_r
            dense = target == 0.0 or d["porosity"] <= target
            if (sim.step_count - loop["start"]) % c.run.progress_interval < check:
                self._progress("consolidate", f"err {error:.3g} unb {d['unbalanced_force']:.3g}"
                               f" n {d['porosity']:.4f} phi {loop['friction']:.3g}")
            settled = d["unbalanced_force"] < c.servo.unbalanced_limit
            if error <= c.servo.stress_tolerance and settled and dense:
                break
            if not dense:
                if loop["friction"] < MIN_DENSIFY_FRICTION_DEG and settled and \
                        error <= c.servo.stress_tolerance:
                    raise PhaseBudgetError(
                        f"consolidate: porosity {d['porosity']:.4f} stays above "
                        f"prepare.target_porosity = {target} with the friction lowered to "
                        f"{loop['friction']:.2g} deg: this sample cannot be that dense")
                loop["friction"] *= 0.99
                sim.set_material(preparation_material(m, loop["friction"]))
            self.after_record()
        self.frame(force=True)
        if target:
            log.info("consolidate: porosity %.4f <= %.4f with friction %.3g deg", d["porosity"],
                     target, loop["friction"])
        sim.set_material(m)
        self.info["porosity_initial"] = d["porosity"]
        self.info["porosity_interior"] = self.interior_porosity(d["radius_mean"])
        self.info["stress_initial"] = [float(v) for v in self.axis_stresses()]
        self.info["contact_stress_initial"] = [float(v) for v in contact_stress(sim)]
        self.info["coordination_number_initial"] = d["coordination_number"]
        self.info["radius_mean"] = d["radius_mean"]
        self.info["box_initial"] = [float(v) for v in sim.walls.lengths]
        self._end_line()
        log.info("consolidate: done at step %d: max face error %.3g, unbalanced %.3g, porosity "
                 "%.4f (interior %.4f), coordination %.2f; friction -> %g deg, rolling "
                 "alpha_r -> %g", sim.step_count, error, d["unbalanced_force"], d["porosity"],
                 self.info["porosity_interior"], d["coordination_number"],
                 m.friction_angle_deg, m.rolling_stiffness)

    def interior_porosity(self, radius_mean: float) -> float:
        """Porosity inside the box shrunk by INTERIOR_MARGIN_DIAMETERS mean diameters on every
        side (collective; warpdem/porosity.py)."""
        spheres = self.sim.gather(["position", "radius"])
        margin = INTERIOR_MARGIN_DIAMETERS * 2.0 * radius_mean
        return interior_porosity(self.sim.boundary.wrapped(spheres["position"]),
                                 spheres["radius"], self.sim.walls.lower,
                                 self.sim.walls.upper, margin)

    def record_interval(self) -> tuple[int, int]:
        """(steps between recorded rows, steps between checks of the stage's end) of the
        shear: a row every output.strain_interval of axial strain (at most record_interval
        steps; a cyclic strain test at least 50 rows per amplitude), and for stages that end
        on a stress a check 20 times per row (a stress moves fast per unit strain)."""
        c = self.config
        strain = c.output.strain_interval
        if c.test.mode in ("cyclic", "cyclic_simple_shear") and c.test.cyclic_control == "strain":
            strain = min(strain, c.test.cyclic_amplitude / 50.0)
        rate = shear_rate(c.test, self.stages)
        interval = max(1, min(c.output.record_interval, int(strain / (rate * self.sim.dt))))
        check = interval
        if any(stage.until in STRESS_CONDITIONS for stage in self.stages):
            check = max(1, interval // 20)
            interval = check * max(1, interval // check)
        return interval, check

    def begin_stage(self, index: int) -> None:
        """Set the walls to the axis controls of stage ``index`` (warpdem/protocol.py)."""
        walls = self.sim.walls
        ramp = self.config.test.rate_ramp_steps
        coupled = {"volume": AxisControl.VOLUME, "mean_stress": AxisControl.MEAN_STRESS,
                   "b_value": AxisControl.B_VALUE}
        stage = self.stages[index]
        for axis, rule in enumerate(stage.axes):
            if rule.kind == "stress":
                walls.set_stress((axis,), rule.value)
            elif rule.kind == "rate":
                walls.set_strain_rate(axis, rule.value, ramp)
            elif rule.kind == "fixed":
                walls.fix((axis,))
            else:
                walls.set_coupled(axis, coupled[rule.kind], rule.value)
        shear = {"stress": AxisControl.STRESS, "rate": AxisControl.STRAIN_RATE,
                 "fixed": AxisControl.FIXED}
        for component, rule in enumerate(stage.shear or ()):
            walls.set_shear(component, shear[rule.kind], rule.value, ramp)

    def stage_ended(self, strain: float) -> bool:
        """Whether the current stage's end condition holds (``strain``: axial true strain
        since the start of shearing)."""
        stage = self.stages[self.loop["stage"]]
        if stage.until == "steps":
            return self.sim.step_count - self.loop["stage_start"] >= stage.value
        if stage.until in SHEAR_CONDITIONS:
            gamma, tau = self.sim.boundary.shear_state()
            value = (gamma if stage.until == "shear_strain" else tau)[stage.shear_component]
            return (value - stage.value) * stage.direction >= 0.0
        sxx, syy, szz = self.axis_stresses()
        values = {"axial_strain": strain, "axial_stress": szz,
                  "deviator_stress": szz - 0.5 * (sxx + syy)}  # as recorded
        return (values[stage.until] - stage.value) * stage.direction >= 0.0

    def shear(self, resume: bool = False) -> None:
        """Phase 3: the stages of the loading protocol (warpdem/protocol.py), until the last
        ends or |axial strain| reaches test.axial_strain."""
        c = self.config
        sim = self.sim
        limit = c.test.axial_strain
        steps_total = int(math.ceil(planned_steps(c.test, self.stages, sim.dt)
                                    + c.test.rate_ramp_steps))
        if not resume:
            self.phase = SHEAR
            interval, check = self.record_interval()
            self.loop = {"start": sim.step_count, "length0": float(sim.walls.lengths[2]),
                         "interval": interval, "check": check, "stage": 0,
                         "stage_start": sim.step_count,
                         "next_progress": sim.step_count + c.run.progress_interval}
            self.begin_stage(0)
            sim.mark_shear_start()
            self.record(network=True)
            log.info("shear: %s, %d stage(s), at %g 1/s: about %d steps, a row every %d",
                     c.test.mode, len(self.stages), shear_rate(c.test, self.stages),
                     steps_total, interval)
        loop = self.loop
        self._shear_from = (sim.step_count, time.perf_counter())
        while True:
            sim.step(loop["check"])
            strain = math.log(loop["length0"] / float(sim.walls.lengths[2]))
            ended = self.stage_ended(strain)
            gamma = float(np.max(np.abs(sim.boundary.shear_state()[0])))
            # a test that shears the cell ends on its shear strain, the others on the axial
            at_limit = gamma >= c.test.shear_strain if self.shears else abs(strain) >= limit
            due = (sim.step_count - loop["start"]) % loop["interval"] == 0
            if due or ended or at_limit:
                loop["rows"] = loop.get("rows", 0) + 1
                self.record(network=ended or at_limit
                            or loop["rows"] % c.output.network_interval == 0)
            if sim.step_count >= loop["next_progress"]:
                loop["next_progress"] += c.run.progress_interval
                done = sim.step_count - loop["start"]
                elapsed = time.perf_counter() - self._shear_from[1]
                timed = sim.step_count - self._shear_from[0]
                left = elapsed / max(timed, 1) * max(steps_total - done, 0)
                self._progress("shear", f"stage {loop['stage'] + 1}/{len(self.stages)}  "
                               f"eps_a {strain:.4f}  gamma {gamma:.4f}  left {left:.0f} s")
            if ended:
                loop["stage"] += 1
                if loop["stage"] == len(self.stages):
                    break
                loop["stage_start"] = sim.step_count
                self.begin_stage(loop["stage"])
            if at_limit:
                if len(self.stages) > 1 or not ended:
                    reached = ("|shear strain| reached test.shear_strain = %g"
                               % c.test.shear_strain if self.shears else
                               "|axial strain| reached test.axial_strain = %g" % limit)
                    log.warning("shear: %s in stage %d of %d: the shear ends here", reached,
                                min(loop["stage"] + 1, len(self.stages)), len(self.stages))
                break
            if due or ended:
                self.after_record()
        self.info["stages_completed"] = loop["stage"]
        self.timing = self.totals()
        self.start_time = time.perf_counter()
        self._shear_from = None
        self.frame(force=True)
        self._end_line()
        log.info("shear: done at step %d, axial strain %.4f", sim.step_count, strain)

    def continue_shear(self, lines: list[str]) -> None:
        """Shear on with the stages of ``lines`` (docs/protocols.md) after the shear ended:
        they follow the last stage (its controls are the first line's defaults), strains
        count from the start of the shear, and test.axial_strain still ends it."""
        if self.phase not in (SHEAR, FINISHED) or "stage" not in self.loop:
            raise ConfigError("continue_shear: the test has not sheared yet (call shear first)")
        first = len(self.stages)
        more = parse_stages(lines, self.stages[-1])
        if stages_shear(more) and not self.sim.boundary.sheared:
            raise ConfigError("continue_shear: shear components (xy, xz, yz) need a test that "
                              "shears its periodic cell from its first stage")
        self.stages = self.stages + more
        self.phase = SHEAR
        self.loop["stage"] = first
        self.loop["stage_start"] = self.sim.step_count
        self.begin_stage(first)
        self.shear(resume=True)
        self.phase = FINISHED

    def after_record(self) -> None:
        """A stop request from any rank (warpdem/stop.py), then the frames and checkpoints
        that are due at this record (collective)."""
        stop.check(self.comm)
        self.frame()
        if self.checkpoints is not None:
            self.checkpoints.maybe_write(self)

    def prepare(self) -> None:
        """Phases 0-2: generate (or import), expand unless imported, consolidate."""
        self.generate()
        if not self.imported:
            self.expand()
        self.consolidate()

    # ---- whole test -----------------------------------------------------------------------

    def run(self, resume: bool = False) -> dict:
        """All phases (or the rest of them after ``restore``); returns the summary."""
        phases = [(EXPAND, self.expand), (CONSOLIDATE, self.consolidate), (SHEAR, self.shear)]
        if not resume:
            if self.sim is None:
                self.generate()
            if self.imported:
                phases = phases[1:]
        for phase, body in phases:
            if resume and phase < self.phase:
                continue
            body(resume=resume and phase == self.phase)
        self.phase = FINISHED
        return self.summary()

    def totals(self) -> dict:
        """Wall time [s] of the whole run and the shear's steps and seconds, over all its
        segments (earlier ones from the checkpoint) up to now."""
        now = time.perf_counter()
        steps, seconds = 0, 0.0
        if self._shear_from is not None:
            steps = self.sim.step_count - self._shear_from[0]
            seconds = now - self._shear_from[1]
        return {"wall_time_s": self.timing["wall_time_s"] + now - self.start_time,
                "shear_steps": self.timing["shear_steps"] + steps,
                "shear_seconds": self.timing["shear_seconds"] + seconds,
                # a checkpoint written before the network timer has none
                "network_seconds": self.timing.get("network_seconds", 0.0)}

    def summary(self) -> dict:
        c = self.config
        sim = self.sim
        series = self.recorder.series()
        values = analyze(series, c.test)
        totals = self.totals()
        wall_time = totals["wall_time_s"]
        shear_time = totals["shear_seconds"]
        shear_steps = totals["shear_steps"]
        n = sim.global_count()
        r_mean = self.info["radius_mean"]
        box = np.asarray(self.info["box_initial"])
        numbers = dimensionless_numbers(c, r_mean, float(np.min(box)),
                                        shear_rate(c.test, self.stages))
        contacts_per_volume = 0.5 * self.info["coordination_number_initial"] * n / float(
            np.prod(box))
        chang_e = chang_nu = stiffness_number = e_over_y = None
        springs = sim.law.mean_pair_stiffness
        if springs is not None:  # a linear law: Chang's model and the paper's E / Y apply
            kn, alpha = springs(c.material, r_mean)
            chang_e, chang_nu = chang_model(kn, alpha, r_mean, contacts_per_volume)
            stiffness_number = numbers["stiffness_number"]
            e_over_y = values["young_modulus"] / c.material.young_modulus
        summary = {
            "status": "finished", "mode": c.test.mode, "drainage": c.test.drainage,
            "confining_pressure": c.test.confining_pressure,
            "stages_completed": self.info.get("stages_completed"),
            "stages": len(self.stages), "particles": n, "ranks": self.comm.size,
            "steps": sim.step_count,
            "wall_time_s": wall_time, "network_seconds": totals["network_seconds"],
            "porosity_initial": self.info["porosity_initial"],
            "porosity_interior": self.info["porosity_interior"],
            "stress_initial": self.info.get("stress_initial"),
            "contact_stress_initial": self.info.get("contact_stress_initial"),
            **values,
            "inertial_number": numbers["inertial_number"],
            "stiffness_number": stiffness_number,
            "particle_steps_per_second": n * shear_steps / max(shear_time, 1e-9),
            "radius_over_box": numbers["radius_over_box"],
            "coordination_number_initial": self.info["coordination_number_initial"],
            "chang_young_modulus": chang_e, "chang_poisson_ratio": chang_nu,
            "young_modulus_over_y": e_over_y,
            "dt": sim.dt,
        }
        if numbers["inertial_number"] > 1e-3 and self.comm.rank == 0:
            log.warning("inertial number %.3g > 1e-3: the test is not quasi-static "
                        "(paper Figure 4)", numbers["inertial_number"])
        return summary

    def state(self) -> dict:
        """Everything a restart needs, in memory, on every rank (collective; what a checkpoint
        holds, warpdem/io/checkpoint.py): ``state`` (JSON: the phase and its loop, the
        test's info and timing so far, the frames, the StepState, dt, the material of the
        phase, the walls with their servo), ``particles`` (``particle_state``) and
        ``series`` (the recorded rows)."""
        import json

        from warpdem.io.checkpoint import particle_state

        sim = self.sim
        state = {
            "phase": self.phase, "loop": self.loop, "info": self.info, "timing": self.totals(),
            "imported": self.imported, "next_frame": self.next_frame,
            "frames": self.vtu.frames if self.vtu is not None else [],
            "step_state": dataclasses.asdict(sim.state()), "dt": sim.dt,
            "material": dataclasses.asdict(sim.material),
            "walls": {k: np.asarray(v).tolist() for k, v in sim.walls.state().items()},
        }
        return {"state": json.loads(json.dumps(state)), "particles": particle_state(sim),
                "series": self.recorder.series()}

    @classmethod
    def from_state(cls, config: Config, comm: MPI.Comm, output_dir, data: dict) -> "Triaxial":
        """The test ``state()`` gave (or a checkpoint read back), on ``comm``, writing into
        ``output_dir`` (collective): the servo, the Simulation and its particles through
        their constructors, then the test's own state."""
        from warpdem.io.checkpoint import load_particles
        from warpdem.simulation import StepState

        test = cls(config, comm, output_dir)
        state, part = data["state"], data["particles"]
        servo = WallServo.from_state(state["walls"], config.servo.stress_damping,
                                     config.servo.memory, config.servo.max_velocity)
        sim = Simulation.for_config(config, comm, servo, float(np.mean(part["radius"])),
                                    MaterialConfig(**state["material"]),
                                    resume=StepState(**state["step_state"]))
        sim.set_dt(state["dt"])
        load_particles(sim, part)
        test.sim = sim
        test.phase = state["phase"]
        test.loop = state["loop"]
        test.info = state["info"]
        test.timing = state["timing"]
        test.imported = state["imported"]
        test.next_frame = state["next_frame"]
        test.recorder = Recorder.from_series(data["series"])
        if state["frames"] and output_dir is not None and config.output.vtk_interval:
            from warpdem.io.vtu import VtuWriter

            test.vtu = VtuWriter(output_dir, comm)
            test.vtu.frames = [tuple(f) for f in state["frames"]]
        return test

    def final_state(self) -> dict:
        """pid-sorted particle arrays (collective); positions inside a periodic cell."""
        state = self.sim.gather(["position", "velocity", "angular_velocity", "radius"])
        state["position"] = self.sim.boundary.wrapped(state["position"])
        return state


def print_table(summary: dict, stream=sys.stdout) -> None:
    """Short end-of-run table."""
    if summary["mode"] in SIMPLE_SHEAR_MODES:
        ru = summary["pore_pressure_ratio_max"]
        cycles = [("cycles to r_u >= 0.95", summary["liquefaction_cycle_pore_pressure"], ""),
                  ("cycles to 7.5 % double amplitude", summary["liquefaction_cycle_strain"], "")
                  ] if summary["mode"] == "cyclic_simple_shear" else []
        loading = [("shear modulus G", summary["shear_modulus"] / 1e6, "MPa"),
                   ("peak tau / sigma_v", summary["peak_stress_ratio"], ""),
                   ("friction angle atan(tau/sigma_v)", summary["peak_friction_angle_deg"],
                    "deg"),
                   ("dilatancy angle psi", summary["dilatancy_angle_deg"], "deg"),
                   ("r_u max", ru, "")] + [(n, float(v) if v is not None else math.nan, u)
                                           for n, v, u in cycles]
    else:
        loading = [("Young's modulus E", summary["young_modulus"] / 1e6, "MPa"),
                   ("E50", summary["young_modulus_50"] / 1e6, "MPa"),
                   ("Poisson's ratio nu", summary["poisson_ratio"], ""),
                   ("peak friction angle phi_m", summary["peak_friction_angle_deg"], "deg"),
                   ("dilatancy angle psi", summary["dilatancy_angle_deg"], "deg")]
    rows = loading + [
        ("initial porosity", summary["porosity_initial"], ""),
        ("interior porosity", summary["porosity_interior"], ""),
        ("Chang E / nu", (summary["chang_young_modulus"] or math.nan) / 1e6,
         f"MPa / {summary['chang_poisson_ratio'] or math.nan:.3f}"),
        ("inertial number I", summary["inertial_number"], ""),
        ("particle-steps/s (shear)", summary["particle_steps_per_second"], ""),
        ("wall time", summary["wall_time_s"], "s"),
    ]
    test = "simple shear" if summary["mode"] in SIMPLE_SHEAR_MODES else "triaxial"
    print(f"{test} {summary['mode']} at {summary['confining_pressure'] / 1e3:g} kPa, "
          f"{summary['particles']} particles, {summary['ranks']} ranks, {summary['steps']} steps",
          file=stream)
    for name, value, unit in rows:
        text = f"{value:.4g}" if isinstance(value, float) and math.isfinite(value) else "n/a"
        print(f"  {name:<28} {text:>12} {unit}", file=stream)
