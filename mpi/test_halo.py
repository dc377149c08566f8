"""MPI invariant of the ghost refresh: the shared window and the messages give the same bits."""

import numpy as np
from mpi4py import MPI

from warpdem.apps.triax import Triaxial
from warpdem.config import load_config
from helpers import assert_on_all_ranks


def compressed_sample(comm, shared_window: bool):
    """Tiny sample: 1,000 expansion steps, then 1,000 steps of fast frictional compression,
    its ghosts refreshed through the shared window or by messages."""
    test = Triaxial(load_config(preset="tiny"), comm)
    test.generate()
    sim = test.sim
    sim.domain.shared_window = shared_window
    for _ in range(1000):
        sim.scale_radii(1.0 + (1e5 - float(np.mean(test.stresses()))) / 1e5 * 1e-3)
        sim.step()
    sim.set_contact(stiffness_ratio=0.1, friction_angle_deg=30.0, rolling_stiffness=0.6)
    sim.walls.set_stress((0, 1), 1e5)
    sim.walls.set_strain_rate(2, 2000.0)
    sim.step(1000)
    return sim


def test_messages_give_the_shared_window_s_bits():
    """The same positions and velocities, bit for bit, whichever way the ghosts travel; with
    several ranks on one node the first run used the window (forced, also with more ranks
    than cores) and the second none."""
    comm = MPI.COMM_WORLD
    runs = []
    for shared in (True, False):
        sim = compressed_sample(comm, shared)
        used = sim.domain._ready.size > 0
        assert_on_all_ranks(comm, used == (shared and comm.size > 1),
                            f"shared_window={shared}: the window was {'' if used else 'not '}used")
        runs.append(sim.gather(["position", "velocity", "angular_velocity"]))
    for name in runs[0]:
        same = np.array_equal(runs[0][name].view(np.uint64), runs[1][name].view(np.uint64))
        assert_on_all_ranks(comm, same, f"{name} differs between the window and the messages")
