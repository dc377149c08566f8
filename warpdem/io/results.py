"""results.h5, curves.csv, summary.json and plots (rank 0 only; h5py/matplotlib imported inside).

results.h5 layout:
- ``series/<name>``: one dataset per recorded quantity, one row per record (docs/results.md);
- ``final/<field>``: pid-sorted particle arrays at the end (pid, position, velocity,
  angular_velocity, radius);
- attributes: ``config`` (resolved TOML), ``warpdem_version``, ``warp_version``, ``versions``
  (JSON: the dependencies' versions, ``versions``), ``ranks``, and a triax run's ``run_id``.
Files are written to a temporary name and renamed, so a reader never sees a half file.
"""

import json
import math
from pathlib import Path

import numpy as np

from warpdem.io.outdir import atomic_path

CURVE_COLUMNS = ["step", "time", "phase", "stage", "axial_strain", "volumetric_strain",
                 "stress_xx",
                 "stress_yy", "stress_zz", "deviator_stress", "mean_stress", "porosity",
                 "coordination_number", "unbalanced_force", "fabric_anisotropy",
                 "normal_force_anisotropy", "tangential_force_anisotropy", "stress_force_fabric",
                 "rattler_fraction", "mechanical_coordination_number"]


def versions() -> dict:
    """The versions of warpdem's dependencies in this process (``info``, results.h5)."""
    from importlib.metadata import version

    from mpi4py import MPI

    names = {"warp": "warp-lang", "numpy": "numpy", "mpi4py": "mpi4py", "h5py": "h5py",
             "meshio": "meshio", "matplotlib": "matplotlib"}
    return {key: version(name) for key, name in names.items()} | {
        "mpi": MPI.Get_library_version().splitlines()[0].strip()}


def run_attrs(config_text: str, ranks: int) -> dict:
    """results.h5's attributes of a run of ``config_text`` on ``ranks`` ranks."""
    from warpdem import __version__

    found = versions()
    return {"config": config_text, "warpdem_version": __version__,
            "warp_version": found["warp"], "versions": json.dumps(found), "ranks": ranks}


def write_config(directory: Path, text: str) -> None:
    """``directory``/config.toml: a run's resolved settings (the directory made if missing)."""
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "config.toml").write_text(text)


def write_results(path: Path, series: dict, final: dict | None, attrs: dict) -> None:
    """Write results.h5 atomically."""
    import h5py

    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        group = f.create_group("series")
        for name, values in series.items():
            group.create_dataset(name, data=np.asarray(values))
        if final is not None:
            group = f.create_group("final")
            for name, values in final.items():
                group.create_dataset(name, data=np.asarray(values))
        for key, value in attrs.items():
            f.attrs[key] = value


def read_results(path: Path) -> tuple[dict, dict, dict]:
    """(series, final, attrs) of a results.h5."""
    import h5py

    with h5py.File(path, "r") as f:
        series = {k: np.asarray(v) for k, v in f["series"].items()}
        final = {k: np.asarray(v) for k, v in f["final"].items()} if "final" in f else {}
    return series, final, read_attrs(path)


def read_attrs(path: Path) -> dict:
    """The attributes of a results.h5 (strings decoded)."""
    import h5py

    with h5py.File(path, "r") as f:
        return {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}


SHEAR_CURVE_COLUMNS = ("shear_strain_xy", "shear_strain_xz", "shear_strain_yz",
                       "shear_stress_xy", "shear_stress_xz", "shear_stress_yz")
"""The columns curves.csv adds for a test that shears its cell (gamma [-], tau [Pa])."""


def write_curves(path: Path, series: dict) -> None:
    """curves.csv: the main curves, one row per record (and the shear strains and stresses of a
    sheared cell)."""
    names = list(CURVE_COLUMNS)
    columns = [np.asarray(series[name]) for name in CURVE_COLUMNS]
    if "shear_strain" in series:
        names += SHEAR_CURVE_COLUMNS
        columns += list(np.asarray(series["shear_strain"]).T)
        columns += list(np.asarray(series["shear_stress"]).T)
    with atomic_path(path) as tmp, open(tmp, "w") as f:
        f.write(",".join(names) + "\n")
        for row in zip(*columns):
            f.write(",".join(repr(float(v)) if not isinstance(v, np.integer) else str(v)
                             for v in row) + "\n")


def plain(value):
    """``value`` with NumPy scalars as Python ones and NaN as None, in nested dicts and
    lists (JSON has no NaN)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, np.generic):
        return plain(value.item())
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    return value


def write_json(path: Path, data: dict) -> None:
    """JSON with NaN written as null."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(plain(data), indent=2) + "\n")


def write_outputs(test, out: Path, summary: dict | None, attrs: dict) -> None:
    """results.h5, curves.csv and, for a finished test, summary.json and plots (collective:
    gathers the final state; rank 0 writes)."""
    from warpdem.io.outdir import rank0_writes

    final = test.final_state() if test.sim is not None else None
    rank0_writes(test.comm, lambda: _write_outputs(test, out, summary, attrs, final))


def _write_outputs(test, out: Path, summary: dict | None, attrs: dict, final) -> None:
    out.mkdir(parents=True, exist_ok=True)
    series = test.recorder.series()
    write_results(out / "results.h5", series, final, attrs)
    if "step" in series:
        write_curves(out / "curves.csv", series)
    if summary is not None:
        write_json(out / "summary.json", summary)
        if test.config.output.plots and summary["status"] == "finished":
            from warpdem.analysis import shear_curves
            from warpdem.io.plots import write_plots

            write_plots(out / "plots", shear_curves(series), summary, test.config.test)
