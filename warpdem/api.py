"""The Python API: build settings, prepare a sample, run any test mode or stage list, read the
recorded series and the summary as numpy arrays and dicts, continue a test with new stages,
run studies (docs/api.md).

Every call is collective over the test's communicator (default MPI.COMM_WORLD): a script run
as ``mpirun -n 2 python study.py`` makes the same calls on every rank, and every rank gets the
same series and summary (they are reduced exactly, docs/design.md invariant 4); rank 0 writes
the files. Errors in the settings raise ``ConfigError`` with the one line the CLI prints.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from warpdem.config import Config, ConfigError, build_config, load_config

__all__ = ["Config", "ConfigError", "Result", "TriaxialTest", "build_config", "load_config",
           "settings", "sweep"]


def settings(preset: str | None = None, path: str | Path | None = None,
             values: dict | None = None, **tables) -> Config:
    """A validated Config: the preset (default 'paper'), then the TOML file ``path``, then
    ``values``, a dict of dotted keys (``{"test.mode": "extension"}``), then whole tables as
    keyword arguments (``material={"friction_angle_deg": 30.0}``)."""
    assignments = [f"{key}={_toml(value)}" for key, value in (values or {}).items()]
    for table, entries in tables.items():
        if not isinstance(entries, dict):
            raise ConfigError(f"{table} = {entries!r}: a table is a dict of keys and values")
        assignments += [f"{table}.{key}={_toml(value)}" for key, value in entries.items()]
    return load_config(path, preset, assignments)


def _toml(value) -> str:
    from warpdem.config import _toml_value

    return _toml_value(value)


@dataclass(frozen=True)
class Result:
    """What a test recorded: ``series`` maps each recorded quantity to a numpy array, one row
    per record (docs/results.md); ``summary`` the summary values (None where a value is not
    defined, as in summary.json)."""

    series: dict
    summary: dict

    def shear(self, name: str) -> np.ndarray:
        """The shear rows of one series."""
        from warpdem.phases import SHEAR

        return self.series[name][self.series["phase"] == SHEAR]


class TriaxialTest:
    """One triaxial test: ``prepare()``, then ``shear()`` (the config's mode), any number of
    ``continue_shear(lines)``, and ``save()``.

    Args:
        config: validated settings (``settings``, ``load_config``, ``build_config``).
        comm: the ranks running the test (default MPI.COMM_WORLD).
        output_dir: where ``save`` and the VTU frames go (None: nothing is written).
    """

    def __init__(self, config: Config, comm=None, output_dir: str | Path | None = None):
        from mpi4py import MPI

        from warpdem.apps.triax import Triaxial, check_plan

        self.config = config
        self.comm = MPI.COMM_WORLD if comm is None else comm
        check_plan(config)
        _init_warp(config.run.device)
        self.output_dir = None if output_dir is None else Path(output_dir)
        self._test = Triaxial(config, self.comm, self.output_dir)
        self._summary = None

    def prepare(self) -> None:
        """Generate (or import) the sample, expand it unless imported, consolidate it to
        test.confining_pressure."""
        self._test.prepare()

    def shear(self, stages: list[str] | None = None) -> Result:
        """Shear the prepared sample with the stages of test.mode, or with the stage lines
        ``stages`` (docs/protocols.md: the test then runs as test.mode = 'stages', checked as
        the CLI checks it); the result so far."""
        import dataclasses

        from warpdem.apps.triax import check_plan
        from warpdem.phases import FINISHED
        from warpdem.protocol import stages_for

        if stages is not None:
            test = dataclasses.replace(self.config.test, mode="stages", stages=list(stages))
            config = dataclasses.replace(self.config, test=test)
            check_plan(config)
            self.config = self._test.config = config
            self._test.stages = stages_for(config.test)
        self._test.shear()
        self._test.phase = FINISHED
        return self.result()

    def continue_shear(self, lines: list[str]) -> Result:
        """Shear on with more stages (the stage grammar of docs/protocols.md; a first line
        that leaves out an axis keeps that axis's last control). Strains are counted from
        the start of the shear, and the shear still ends at test.axial_strain."""
        self._test.continue_shear(lines)
        return self.result()

    def result(self) -> Result:
        """The series and summary of what has run (collective)."""
        from warpdem.io.results import plain

        self._summary = self._test.summary() if self._test.info.get("radius_mean") else None
        return Result(self._test.recorder.series(),
                      plain(self._summary) if self._summary is not None else {})

    def save(self) -> None:
        """Write config.toml, results.h5, curves.csv and summary.json into output_dir
        (collective; an OutputError when a file cannot be written)."""
        from warpdem.config import config_to_toml
        from warpdem.io import outdir, results

        if self.output_dir is None:
            raise ConfigError("TriaxialTest.save: this test has no output_dir")
        text = config_to_toml(self.config)
        out = self.output_dir
        outdir.rank0_writes(self.comm, lambda: results.write_config(out, text))
        results.write_outputs(self._test, out, self._summary,
                              results.run_attrs(text, self.comm.size))


def sweep(base: Config, vary: dict[str, list], output_dir: str | Path, comm=None,
          group_size: int | None = None) -> list[dict]:
    """Run a grid of tests, ``vary`` mapping dotted keys to value lists, on top of the
    settings ``base``, into ``output_dir`` as ``sweep`` does (finished tests of the same
    settings reused); the rows of sweep.csv as dicts, on every rank."""
    from mpi4py import MPI

    from warpdem.apps import sweep as studies
    from warpdem.apps.triax import check_plan
    from warpdem.config import config_to_dict

    comm = MPI.COMM_WORLD if comm is None else comm
    base_values = config_to_dict(base)
    sets = [f"{table}.{key}={_toml(value)}" for table, entries in base_values.items()
            for key, value in entries.items()]
    keys = list(vary)
    tests = studies.plan({"config": None, "preset": None, "set": sets},
                         [(key, list(values)) for key, values in vary.items()], False)
    for test in tests:
        check_plan(test["config"])
    _init_warp(base.run.device)
    out = Path(output_dir)
    rows = studies.run_sweep(comm, tests, out, group_size)
    if comm.rank == 0:
        studies.write_table(out / "sweep.csv", rows, keys)
    return rows


def _init_warp(device: str) -> None:
    from warpdem.device import init_warp

    init_warp(device, verbose=False)
