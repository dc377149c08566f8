"""The native leapfrog (warpdem/integrate/native.py) against the Warp kernel it replaces on
the CPU (warpdem/integrate/kernels.py), with walls and in a periodic cell: the same bits."""

import numpy as np
import pytest
import warp as wp

from warpdem.cell import cell_struct
from warpdem.integrate.kernels import integrate_leapfrog
from warpdem.integrate.native import SPHERES_PER_THREAD, integrate_leapfrog_native
from warpdem.types import Real, Vec3

DT = 5e-8


@pytest.mark.parametrize("periodic", [False, True])
@pytest.mark.parametrize("count", [1, 7, SPHERES_PER_THREAD, 2 * SPHERES_PER_THREAD + 5])
def test_native_leapfrog_gives_the_warp_bits(count, periodic):
    """Random spheres, forces and spins, with damping, some exact zeros, and velocities at
    which the damping's sign is that of 0 (which is 0, warpdem/contact/laws.py): positions,
    velocities, spins and the largest squared displacement bit for bit over 10 steps, the
    part-filled last group of four included, and in a periodic cell the spheres' stress sums
    (all six components; the unit is 2^-40 of a typical |F| |x - c|, so every term carries
    40 bits); a NaN sets the non-finite flag."""
    rng = np.random.default_rng(count)
    vec = lambda scale: rng.normal(0.0, scale, (count, 3))  # noqa: E731
    host = {"force": vec(1e-2), "torque": vec(1e-6), "velocity": vec(1e-2),
            "angular_velocity": vec(10.0), "position": vec(1e-3)}
    host["force"][::3, 1] = 0.0
    host["velocity"][::4, 2] = 0.0
    mass = rng.uniform(1e-9, 2e-9, count)
    inertia = 4e-16 * mass
    # v = -dt a / 2 exactly: the damping's sign argument is 0 there
    host["velocity"][::5, 0] = -((0.5 * DT) * (host["force"][::5, 0] / mass[::5]))
    host["position_ref"] = host["position"] + vec(1e-6)
    # the cell's lengths, deformation rate and lower corner; its off-diagonal sums wanted
    motion = wp.array([[4e-3, 4e-3, 4e-3], [0.0, 0.0, -1.0], [-2e-3, -2.1e-3, -1.9e-3]],
                      dtype=Vec3)
    cell = cell_struct(periodic, motion, wp.array([1], dtype=wp.int32), 1e-5 * 2.0**-40, 1.0)
    runs = []
    for native in (True, False):
        arrays = {k: wp.array(v, dtype=Vec3) for k, v in host.items()}
        m, j = wp.array(mass, dtype=Real), wp.array(inertia, dtype=Real)
        status = wp.zeros(2, dtype=Real)
        sums = wp.zeros(16, dtype=wp.int64)
        for _ in range(10):
            common = [arrays["force"], arrays["torque"], m, j, arrays["position_ref"],
                      Real(0.2), Real(DT), cell]
            outputs = [arrays["position"], arrays["velocity"], arrays["angular_velocity"],
                       status, sums]
            if native:
                wp.launch(integrate_leapfrog_native, dim=-(-count // SPHERES_PER_THREAD),
                          inputs=common + [count], outputs=outputs)
            else:
                wp.launch(integrate_leapfrog, dim=count, inputs=common, outputs=outputs)
        runs.append([arrays[k].numpy() for k in ("position", "velocity", "angular_velocity")]
                    + [status.numpy(), sums.numpy()])
    for a, b in zip(*runs):
        assert np.array_equal(a.view(np.uint64), b.view(np.uint64))
    assert np.count_nonzero(runs[0][4][:6]) == (6 if periodic else 0)
    assert runs[0][3][0] > 0 and runs[0][3][1] == 0
    force = host["force"].copy()
    force[count - 1, 0] = np.nan
    status = wp.zeros(2, dtype=Real)
    wp.launch(integrate_leapfrog_native, dim=-(-count // SPHERES_PER_THREAD),
              inputs=[wp.array(force, dtype=Vec3), wp.array(host["torque"], dtype=Vec3),
                      wp.array(mass, dtype=Real), wp.array(inertia, dtype=Real),
                      wp.array(host["position_ref"], dtype=Vec3), Real(0.2), Real(DT), cell,
                      count],
              outputs=[wp.array(host["position"], dtype=Vec3),
                       wp.array(host["velocity"], dtype=Vec3),
                       wp.array(host["angular_velocity"], dtype=Vec3), status,
                       wp.zeros(16, dtype=wp.int64)])
    assert status.numpy()[1] == 1.0
