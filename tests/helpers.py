"""Helpers shared by tests/, mpi/ and the developer scripts: tiny scenes and collective
assertions (not shipped in the package)."""

import dataclasses

import numpy as np
from mpi4py import MPI

from warpdem.config import MaterialConfig
from warpdem.simulation import Simulation


def scene(positions, radii, young=1.0e8, density=2600.0, box=1.0, skin_ratio=0.2,
          damping=0.0, comm=None, slots=16, velocities=None, angular_velocities=None,
          lower=None, upper=None, pair_sum="auto", boundary="walls", tilt=None,
          **material) -> Simulation:
    """A Simulation of the given spheres in a box (far walls unless ``lower``/``upper``; a
    periodic cell with ``boundary="periodic"``, a sheared one with ``"sheared"`` and its
    ``tilt`` (xy, xz, yz) [m]); frictionless springs without rolling resistance unless
    ``material`` keys say otherwise."""
    radii = np.asarray(radii, dtype=np.float64)
    positions = np.asarray(positions, dtype=np.float64)
    lower = -np.full(3, box) if lower is None else np.asarray(lower, dtype=np.float64)
    upper = np.full(3, box) if upper is None else np.asarray(upper, dtype=np.float64)
    keys = {"young_modulus": young, "density": density, "stiffness_ratio": 0.0,
            "friction_angle_deg": 0.0, "rolling_stiffness": 0.0, **material}
    sim = Simulation(comm or MPI.COMM_SELF, MaterialConfig(**keys), lower, upper,
                     skin=skin_ratio * float(radii.mean()), damping=damping, slots=slots,
                     force_scale=young * float(radii.mean()) ** 2, pair_sum=pair_sum,
                     boundary=boundary)
    if tilt is not None:
        sim.walls.tilt[:] = tilt
    sim.load(np.arange(len(radii), dtype=np.int64), positions, radii,
             None if velocities is None else np.asarray(velocities, dtype=np.float64),
             None if angular_velocities is None else np.asarray(angular_velocities,
                                                                dtype=np.float64))
    sim.set_dt(0.01 * float(radii.min()) * np.sqrt(density / young))
    return sim


def set_owned(sim: Simulation, name: str, values) -> None:
    """Overwrite a field of the owned rows (host-side, for kinematic tests)."""
    sim.particles.set_rows(name, np.asarray(values, dtype=np.float64))


def assert_on_all_ranks(comm: MPI.Comm, ok: bool, message: str) -> None:
    """Collective assertion: fails on every rank when it fails on one."""
    oks = comm.allgather(bool(ok))
    if not all(oks):
        failed = [i for i, v in enumerate(oks) if not v]
        raise AssertionError(f"{message} (failed on ranks {failed})")


def sheared_tiny_sample(comm, steps: int = 2000, shared_window: bool | None = None):
    """The tiny preset's sample after ``steps`` radius-expansion steps toward 100 kPa, then
    ``steps`` steps of fast frictional compression (2,000 /s axially, 100 kPa laterally);
    ``shared_window`` as ``Domain.shared_window`` (warpdem/parallel/domain.py)."""
    from warpdem.apps.triax import Triaxial
    from warpdem.config import load_config

    test = Triaxial(load_config(preset="tiny"), comm)
    test.generate()
    sim = test.sim
    sim.domain.shared_window = shared_window
    for _ in range(steps):
        sim.scale_radii(1.0 + (1e5 - float(np.mean(test.stresses()))) / 1e5 * 1e-3)
        sim.step()
    sim.set_contact(stiffness_ratio=0.1, friction_angle_deg=30.0, rolling_stiffness=0.6)
    sim.walls.set_stress((0, 1), 1e5)
    sim.walls.set_strain_rate(2, 2000.0)
    sim.step(steps)
    return sim


def without_native(sim, field: str) -> None:
    """Make ``sim`` launch the Warp kernel where its kernels have the native ``field``
    (``scatter_native``, ``scatter_walls_native``): the A/B of a native walk."""
    sim._kernel_sets = {name: dataclasses.replace(kernels, **{field: None})
                        for name, kernels in sim._kernel_sets.items()}
    sim.kernels = sim._kernel_sets["forces"]
