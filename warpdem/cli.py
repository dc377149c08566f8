"""Command line: ``python -m warpdem {triax,sweep,calibrate,analyze,bench,info}``.

The only module that reads argv, configures logging, picks the device, names MPI.COMM_WORLD and
calls Abort. Bad input exits 2 with one line, before anything is simulated or written; an
unexpected exception on any rank is logged there and aborts the whole job (no hang).
"""

import argparse
import json
import logging
import sys
from pathlib import Path

from warpdem import __version__
from warpdem.config import PAIR_SUM_MODES, ConfigError
from warpdem.device import init_warp

log = logging.getLogger("warpdem")

EXIT_INPUT = 2


def _comm():
    from mpi4py import MPI

    return MPI.COMM_WORLD


def _setup_logging(rank: int, size: int, verbose: bool) -> None:
    level = (logging.DEBUG if verbose else logging.INFO) if rank == 0 else logging.WARNING
    logging.basicConfig(level=level, stream=sys.stderr,
                        format=f"[{rank}/{size}] %(message)s", force=True)
    if not verbose:
        # matplotlib's notes on building its font cache at its first use on a machine
        # ("generated new fontManager") are nothing a user can act on
        logging.getLogger("matplotlib").setLevel(logging.ERROR)


def _fail(message: str, code: int = EXIT_INPUT) -> int:
    print(f"warpdem: error: {message}", file=sys.stderr)
    return code


def _add_settings(parser: argparse.ArgumentParser) -> None:
    """The settings flags shared by triax, sweep and calibrate."""
    parser.add_argument("--config", help="TOML file of settings")
    parser.add_argument("--preset", help="starting settings: paper (default), quick, tiny")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override one setting (TOML value), e.g. test.mode=extension")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m warpdem", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"warpdem {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    triax = sub.add_parser("triax", help="run a numerical triaxial test")
    _add_settings(triax)
    triax.add_argument("--output-dir", help="where results go (default triax-out)")
    triax.add_argument("--resume", metavar="DIR",
                       help="continue the interrupted run in DIR from its last checkpoint")
    triax.add_argument("--overwrite", action="store_true",
                       help="remove an earlier run's files from --output-dir before starting")
    triax.add_argument("--verbose", action="store_true")

    bench = sub.add_parser("bench", help="time the full DEM step on a dense packing")
    bench.add_argument("--particles", type=int, default=10000)
    bench.add_argument("--steps", type=int, default=2000)
    bench.add_argument("--packing", help="'x y z r' text file to load instead of generating")
    bench.add_argument("--device", default="cpu")
    bench.add_argument("--seed", type=int, default=1)
    bench.add_argument("--pair-sum", default="auto", choices=PAIR_SUM_MODES,
                       help="how pair forces are summed (run.pair_sum)")
    bench.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override one of the bench's settings, e.g. "
                            "material.contact_law=hertz_mindlin or sample.spatial_order=false")
    bench.add_argument("--tile", type=int, default=1, metavar="K",
                       help="time K x K x K copies of the prepared sample (scale)")
    bench.add_argument("--profile", action="store_true",
                       help="also print the per-stage breakdown as a table on stderr")
    bench.add_argument("--verbose", action="store_true")

    sweep = sub.add_parser("sweep", help="run triaxial tests over values of config fields")
    _add_settings(sweep)
    sweep.add_argument("--vary", action="append", default=[], metavar="KEY=V1,V2,...",
                       required=True, help="values of one config field (repeat for a grid)")
    sweep.add_argument("--zip", action="store_true", help="pair the --vary lists instead of a grid")
    sweep.add_argument("--group-size", type=int, help="ranks per test (default: all ranks)")
    sweep.add_argument("--output-dir", default="sweep-out")
    sweep.add_argument("--overwrite", action="store_true",
                       help="remove an earlier study's tests and tables from --output-dir first")
    sweep.add_argument("--verbose", action="store_true")

    cal = sub.add_parser("calibrate", help="fit free parameters to targets at several "
                                           "confining pressures")
    _add_settings(cal)
    cal.add_argument("--target", action="append", default=[],
                     metavar="NAME[@PRESSURE]=VALUE[+-TOL]",
                     help="a wanted summary value (peak_friction_angle_deg, dilatancy_angle_deg,"
                          " young_modulus, young_modulus_50, poisson_ratio) at a confining "
                          "pressure [Pa] (default test.confining_pressure), with a tolerance")
    cal.add_argument("--free", action="append", default=[], metavar="KEY=LOW:HIGH",
                     help="a searched config key and its range (default phi in [10, 40] deg "
                          "and alpha_r in [0, 1.5])")
    cal.add_argument("--budget", type=int, default=40, help="most tests to run")
    cal.add_argument("--group-size", type=int, help="ranks per test (default: all ranks)")
    cal.add_argument("--output-dir", default="calibrate-out")
    cal.add_argument("--overwrite", action="store_true",
                     help="remove an earlier calibration's tests and tables from --output-dir "
                          "first")
    cal.add_argument("--verbose", action="store_true")

    analyze = sub.add_parser("analyze", help="recompute summary.json from DIR/results.h5")
    analyze.add_argument("directory")
    analyze.add_argument("--elastic-strain", type=float, default=None,
                         help="upper end of the E and nu fit range [-]")

    sub.add_parser("info", help="versions, devices and MPI")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.command == "info":
        return _info()
    comm = _comm()
    if args.command == "analyze":
        return _analyze(args, comm)
    _setup_logging(comm.rank, comm.size, getattr(args, "verbose", False))
    _warn_oversubscribed(comm)
    command = {"triax": _triax, "bench": _bench, "sweep": _sweep,
               "calibrate": _calibrate}[args.command]
    if args.command != "bench":
        from warpdem import stop

        stop.install()
    return guarded(comm, lambda: command(args, comm))


def guarded(comm, body) -> int:
    """Run ``body()`` on every rank: ConfigError (bad input, or an OutputError: a file that
    could not be written) -> exit 2, rank 0 prints it; a stop request -> one line, exit
    128 + the signal; an OSError on one rank -> one line there and every rank aborts with 2;
    any other exception is logged on its rank and aborts every rank, so a job never hangs."""
    from warpdem import stop

    try:
        return body()
    except ConfigError as error:
        return _fail(str(error)) if comm.rank == 0 else EXIT_INPUT
    except stop.Interrupted as interrupted:
        if comm.rank == 0:
            print(f"warpdem: stopped by {interrupted}; run the same command again to go on "
                  f"(finished tests are kept)", file=sys.stderr)
        return interrupted.exit_code
    except OSError as error:
        _fail(f"cannot write {str(error.filename or '')!r}: {error.strerror or error}")
        sys.stderr.flush()
        if comm.size > 1:
            comm.Abort(EXIT_INPUT)
        return EXIT_INPUT
    except Exception:
        log.exception("unexpected error on rank %d; aborting all ranks", comm.rank)
        sys.stderr.flush()
        if comm.size > 1:
            comm.Abort(1)
        return 1


def _info() -> int:
    init_warp("cpu", verbose=False)
    import warp as wp

    from warpdem.io.results import versions

    print(json.dumps({"warpdem": __version__, **versions(),
                      "devices": [str(d) for d in wp.get_devices()]}))
    return 0


def _triax(args, comm) -> int:
    from warpdem.apps.triax import check_plan
    from warpdem.config import build_config, config_to_toml, load_config
    from warpdem.io import outdir
    from warpdem.io.results import run_attrs

    checkpoint = None
    if args.resume is not None:
        import tomllib

        from warpdem.io.checkpoint import read_checkpoint

        if args.config or args.preset or args.set or args.overwrite or args.output_dir:
            raise ConfigError("--resume takes the settings and the directory of the "
                              "interrupted run: drop --config, --preset, --set, --overwrite "
                              "and --output-dir")
        out = Path(args.resume)
        outdir.verdict_on_rank0(comm, lambda: outdir.check_free(out, "--resume"))
        checkpoint = read_checkpoint(out)
        config = build_config(tomllib.loads(checkpoint["config"]))
        config_text = checkpoint["config"]
        run_id = checkpoint["run_id"]
        claim = outdir.verdict_on_rank0(comm, lambda: outdir.claim_resume(out, checkpoint))
    else:
        config = load_config(args.config, args.preset, args.set)
        if args.output_dir == "":
            raise ConfigError("--output-dir '': must name a directory")
        out = Path(args.output_dir or DEFAULT_OUTPUT_DIR)
        check_plan(config)
        config_text = config_to_toml(config)
        claim = outdir.verdict_on_rank0(
            comm, lambda: outdir.claim_new_run(out, args.overwrite, config_text))
        run_id = comm.bcast(outdir.new_run_id() if comm.rank == 0 else None, root=0)
    accepted = False
    try:
        init_warp(config.run.device, args.verbose)
        from warpdem.apps.triax import Triaxial
        from warpdem.phases import FINISHED

        finished = checkpoint is not None and checkpoint["state"]["phase"] == FINISHED
        test = Triaxial(config, comm, out) if finished else _start(config, comm, out,
                                                                    checkpoint)
        accepted = True
        if comm.rank == 0:
            claim.commit()
        if finished:
            if comm.rank == 0:
                print(f"the run in {out}/ is finished already: nothing to do")
            return 0
        return _run_accepted(test, checkpoint is not None, config_text,
                             run_attrs(config_text, comm.size) | {"run_id": run_id})
    finally:
        if comm.rank == 0:
            claim.release(refused=not accepted)


DEFAULT_OUTPUT_DIR = "triax-out"


def _start(config, comm, out: Path, checkpoint: dict | None):
    """The test, generated or restored from the checkpoint: the last checks of a run (a
    decomposition that does not fit, a cloud that cannot be placed) as ConfigErrors."""
    from warpdem.apps.triax import Triaxial
    from warpdem.parallel.domain import DecompositionError

    try:
        if checkpoint is not None:
            test = Triaxial.from_state(config, comm, out, checkpoint)
            test.sim.domain.check_width(test.sim.walls.lower, test.sim.walls.upper,
                                        test.sim.halo)
            log.info("resume: %s from step %d, phase %d, on %d ranks", out,
                     test.sim.step_count, test.phase, comm.size)
        else:
            test = Triaxial(config, comm, out)
            test.generate()
    except DecompositionError as error:
        raise ConfigError(str(error)) from None
    return test


def _run_accepted(test, resumed: bool, config_text: str, attrs: dict) -> int:
    """The run of an accepted test into its directory (collective): exit 0, 3 (unstable,
    records kept) or 128 + a signal (stopped, checkpoint written)."""
    from warpdem.apps.triax import print_table, run_test
    from warpdem.io.checkpoint import Checkpointer

    out, config = test.output_dir, test.config
    checkpoints = Checkpointer(out, test.comm, config.output.checkpoint_interval, config_text,
                               attrs)
    outcome = run_test(test, out, lambda: test.run(resume=resumed), config_text, attrs,
                       checkpoints)
    if test.comm.rank == 0:
        if outcome.line is not None:
            print(f"warpdem: {outcome.line}", file=sys.stderr)
        if outcome.code == 0:
            print_table(outcome.summary)
            print(f"results in {out}/")
    return outcome.code


def _sweep(args, comm) -> int:
    from warpdem.apps import sweep
    from warpdem.apps.triax import check_plan

    vary = sweep.parse_vary(args.vary)
    tests = sweep.plan({"config": args.config, "preset": args.preset, "set": args.set}, vary,
                       args.zip)
    for test in tests:
        check_plan(test["config"])
    if args.group_size is not None and not (1 <= args.group_size <= comm.size):
        raise ConfigError(f"--group-size {args.group_size}: must be in [1, {comm.size}]")
    out = Path(args.output_dir)

    def study(rows_of) -> int:
        rows = rows_of()
        keys = [k for k, _ in vary]
        if comm.rank == 0:
            sweep.write_table(out / "sweep.csv", rows, keys)
            sweep.write_sweep_plots(out, rows, keys)
            sweep.write_critical_state(out / "critical_state.json", rows)
            print(f"{len(rows)} tests; table in {out / 'sweep.csv'}")
        return _study_failures(comm, rows)

    return _own_study(comm, out, args, tests[0]["config"].run.device, study,
                      lambda: sweep.run_sweep(comm, tests, out, args.group_size),
                      lambda: sweep.check_reuse(out, tests))


def _own_study(comm, out: Path, args, device: str, body, rows_of, reuse_check=None) -> int:
    """Hold a study's directory (its lock; with --overwrite what an earlier study wrote is
    removed once the device is checked; without, ``reuse_check()`` refuses tests of other
    settings first), run ``body(rows_of)`` and release it."""
    from warpdem.apps.sweep import test_folders
    from warpdem.io import outdir

    def claim():
        held = outdir.claim_study(out, args.overwrite)
        if args.overwrite:
            held.remove += [name for name in test_folders(out) if name not in held.remove]
        elif reuse_check is not None:
            try:
                reuse_check()
            except ConfigError:
                held.release(refused=True)
                raise
        return held

    held = outdir.verdict_on_rank0(comm, claim)
    accepted = False
    try:
        init_warp(device, args.verbose)
        accepted = True
        if comm.rank == 0:
            held.commit()
        return body(rows_of)
    finally:
        if comm.rank == 0:
            held.release(refused=not accepted)


def _study_failures(comm, rows: list[dict]) -> int:
    """Print one line per failed test of a study (rank 0); exit 3 when there is one."""
    from warpdem.apps.sweep import failures
    from warpdem.apps.triax import EXIT_UNSTABLE

    lines = failures(rows)
    if comm.rank == 0:
        for line in lines:
            print(f"warpdem: error: {line}; its records are kept", file=sys.stderr)
    return EXIT_UNSTABLE if lines else 0


def _calibrate(args, comm) -> int:
    from warpdem.apps import calibrate
    from warpdem.apps.triax import check_plan
    from warpdem.config import config_to_toml, load_config

    base = load_config(args.config, args.preset, args.set)
    targets = calibrate.parse_targets(args.target, base.test.confining_pressure)
    calibrate.check_targets(targets, base.test)
    free = calibrate.parse_free(args.free)
    pressures = sorted({t.pressure for t in targets})
    if args.budget < len(pressures) * (len(free) + 1):
        raise ConfigError(f"--budget {args.budget}: the first design needs "
                          f"{len(pressures) * (len(free) + 1)} tests ({len(free) + 1} parameter "
                          f"sets at {len(pressures)} pressures)")
    size = args.group_size or comm.size
    if not (1 <= size <= comm.size) or comm.size % size:
        raise ConfigError(f"--group-size {args.group_size}: must divide the {comm.size} ranks")

    def configs(params: dict) -> list:
        """The test configs of one parameter set, one per target pressure (ascending)."""
        sets = [f"{k}={v!r}" for k, v in params.items()]
        return [load_config(args.config, args.preset, args.set + sets +
                            [f"test.confining_pressure={p!r}"]) for p in pressures]

    # every corner of the box must be a valid, usable test before anything runs
    for corner in ({p.key: p.low for p in free}, {p.key: p.high for p in free}):
        for config in configs(corner):
            check_plan(config)
    out = Path(args.output_dir)

    def study(result_of) -> int:
        result = result_of()
        if comm.rank == 0 and result["best"] is not None:
            best = load_config(args.config, args.preset, args.set + [
                f"{k}={v!r}" for k, v in result["values"].items()])
            (out / "calibrated.toml").write_text(config_to_toml(best))
            values = ", ".join(f"{k} = {v:.4g}" for k, v in result["values"].items())
            misses = ", ".join(f"{t.label} {result['best'][t.label]:.3g} (target {t.value:g} "
                               f"+- {t.tolerance:g})" for t in targets)
            print(f"{'converged' if result['converged'] else 'NOT converged'} "
                  f"({result['reason']}) after {result['tests']} tests: {values}; {misses}; "
                  f"settings in {out / 'calibrated.toml'}")
        if result["failed"]:
            _study_failures(comm, result["failed"])
        return 0 if result["converged"] else 4

    return _own_study(comm, out, args, base.run.device, study,
                      lambda: calibrate.run_calibration(comm, configs, targets, free,
                                                        args.budget, out, size))


def _warn_oversubscribed(comm) -> None:
    """Warn (rank 0) when this node runs more ranks than its ranks have cores."""
    from mpi4py import MPI

    from warpdem.parallel.domain import node_cores

    node = comm.Split_type(MPI.COMM_TYPE_SHARED)
    ranks, cores = node.size, node_cores(node)
    node.Free()
    if comm.rank == 0 and ranks > cores:
        log.warning("warning: %d ranks share %d cores on this node: the ranks wait for each "
                    "other at every step, so this runs slower than %d ranks would",
                    ranks, cores, cores)


def _analyze(args, comm) -> int:
    """Rank 0 does the work and prints; the other ranks of an ``mpiexec`` return its code."""
    code = _analyze_on_rank0(args) if comm.rank == 0 else None
    return comm.bcast(code, root=0)


def _analyze_on_rank0(args) -> int:
    import tomllib

    import numpy as np

    from warpdem.analysis import ELASTIC_STRAIN, analyze
    from warpdem.config import build_config
    from warpdem.io import results

    directory = Path(args.directory)
    path = directory / "results.h5"
    if not path.is_file():
        return _fail(f"analyze {str(directory)!r}: no results.h5 there")
    try:
        series, _, attrs = results.read_results(path)
        test = build_config(tomllib.loads(attrs["config"])).test
    except (OSError, KeyError, tomllib.TOMLDecodeError, ConfigError) as error:
        return _fail(f"analyze {str(path)!r}: not a warpdem results file ({error})")
    strain = args.elastic_strain if args.elastic_strain is not None else ELASTIC_STRAIN
    if not (0 < strain < 0.2):
        return _fail(f"--elastic-strain {strain!r}: must be in (0, 0.2)")
    from warpdem.phases import SHEAR

    shear_rows = int(np.sum(np.asarray(series.get("phase", [])) == SHEAR))
    if shear_rows < 2:
        return _fail(f"analyze {str(path)!r}: {shear_rows} shear rows: the run stopped before "
                     f"it sheared (nothing to analyze)")
    values = analyze(series, test, elastic_strain=strain)
    summary_path = directory / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    summary.update(values)
    results.write_json(summary_path, summary)
    print(json.dumps(results.plain(values)))
    return 0


def _bench(args, comm) -> int:
    if args.particles < 2 or args.steps < 1:
        raise ConfigError(f"bench: --particles {args.particles} --steps {args.steps}: need "
                          f">= 2 particles and >= 1 step")
    if not 1 <= args.tile <= 20:
        raise ConfigError(f"bench: --tile {args.tile}: must be an integer in [1, 20]")
    if args.packing:
        from warpdem.packing import read_packing

        try:
            read_packing(args.packing)
        except ConfigError as error:
            raise ConfigError(str(error).replace("sample.packing_file", "--packing")) from None
    from warpdem.apps.bench import bench_config, run_bench

    bench_config(args.particles, args.packing, args.device, args.seed, args.pair_sum,
                 args.set)  # the settings are checked before anything runs
    init_warp(args.device, args.verbose)

    result = run_bench(comm, args.particles, args.steps, args.packing, args.device, args.seed,
                       args.pair_sum, args.tile, args.set)
    if comm.rank == 0:
        print(json.dumps(result))
        if args.profile:
            stages = result["stage_seconds"]
            total = result["seconds"]
            print(f"{'stage':<10} {'us/step':>9} {'share':>7}  (slowest rank)", file=sys.stderr)
            for name, seconds in stages.items():
                print(f"{name:<10} {1e6 * seconds / args.steps:9.1f} {seconds / total:7.1%}",
                      file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
