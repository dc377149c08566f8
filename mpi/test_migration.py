"""MPI invariants: pid set and single ownership across migrations; history carried over."""

import numpy as np
from mpi4py import MPI

from warpdem.apps.triax import Triaxial
from warpdem.config import load_config
from helpers import assert_on_all_ranks, sheared_tiny_sample


def all_pids(comm, sim):
    return np.sort(np.concatenate(comm.allgather(sim.owned("pid"))))


def test_migration_keeps_each_pid_once():
    """Keep the global pid set and own every particle exactly once after every migration."""
    comm = MPI.COMM_WORLD
    config = load_config(preset="tiny", assignments=["test.axial_strain=0.01"])
    test = Triaxial(config, comm)
    test.generate()
    sim = test.sim
    expected = np.arange(300)
    test.expand()
    builds = sim.neighbor.builds
    for _ in range(40):
        sim.step(50)
        if sim.needs_rebuild:
            sim.rebuild()
            pids = all_pids(comm, sim)
            assert_on_all_ranks(comm, np.array_equal(pids, expected), "pid set changed")
    assert_on_all_ranks(comm, sim.neighbor.builds > builds, "no rebuild happened")
    migrated = comm.allreduce(sim.domain.migrated, op=MPI.SUM)
    ghosts = comm.allreduce(sim.particles.ghost_count, op=MPI.SUM)
    assert_on_all_ranks(comm, migrated > 0, "no particle migrated: the test shows nothing")
    assert_on_all_ranks(comm, ghosts > 0, "no ghosts")


def history_by_pair(sim):
    """{(pid, partner pid): history block} of every touching pair, gathered."""
    nl = sim.neighbor
    rows = nl.host_rows(np.arange(sim.particles.owned_count))
    out = {}
    for row, p in enumerate(sim.owned("pid")):
        for k in range(rows["partner_count"][row]):
            block = rows["history"][row, k]
            if np.any(block != 0):
                key = (int(p), int(rows["partner_pid"][row, k]))
                out[key] = tuple(block)
    merged = {}
    for part in sim.comm.allgather(out):
        merged.update(part)
    return merged


def test_history_of_migrating_particles_is_carried_over():
    """Keep contact history bit-identical to one rank while loaded particles change owner."""
    comm = MPI.COMM_WORLD
    parallel = sheared_tiny_sample(comm)
    moved = comm.allreduce(parallel.domain.migrated_with_history, op=MPI.SUM)
    assert_on_all_ranks(comm, comm.size == 1 or moved > 0,
                        "no particle with history migrated: the test shows nothing")
    serial = sheared_tiny_sample(MPI.COMM_SELF)
    a, b = history_by_pair(serial), history_by_pair(parallel)
    assert_on_all_ranks(comm, len(a) > 100, "too few loaded contacts")
    assert_on_all_ranks(comm, a == b, "contact history differs from the one-rank run")
    same = np.array_equal(serial.gather(["position"])["position"],
                          parallel.gather(["position"])["position"])
    assert_on_all_ranks(comm, same, "positions differ from the one-rank run")
