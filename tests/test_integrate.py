"""The native leapfrog (warpdem/integrate/native.py) against the Warp kernel it replaces on
the CPU (warpdem/integrate/kernels.py): the same bits."""

import numpy as np
import pytest
import warp as wp

from warpdem.cell import cell_struct
from warpdem.integrate.kernels import integrate_leapfrog
from warpdem.integrate.native import SPHERES_PER_THREAD, integrate_leapfrog_native
from warpdem.types import Real, Vec3

DT = 5e-8


@pytest.mark.parametrize("count", [1, 7, SPHERES_PER_THREAD, 2 * SPHERES_PER_THREAD + 5])
def test_native_leapfrog_gives_the_warp_bits(count):
    """Random spheres, forces and spins, with damping, some exact zeros, and velocities at
    which the damping's sign is that of 0 (which is 0, warpdem/contact/laws.py): positions,
    velocities, spins and the largest squared displacement bit for bit over 10 steps, the
    part-filled last group of four included; a NaN sets the non-finite flag."""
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
    cell = cell_struct(False, wp.zeros(3, dtype=Vec3), wp.zeros(1, dtype=wp.int32), 1.0, 1.0)
    runs = []
    for native in (True, False):
        arrays = {k: wp.array(v, dtype=Vec3) for k, v in host.items()}
        m, j = wp.array(mass, dtype=Real), wp.array(inertia, dtype=Real)
        status = wp.zeros(2, dtype=Real)
        for _ in range(10):
            common = [arrays["force"], arrays["torque"], m, j, arrays["position_ref"],
                      Real(0.2), Real(DT)]
            outputs = [arrays["position"], arrays["velocity"], arrays["angular_velocity"],
                       status]
            if native:
                wp.launch(integrate_leapfrog_native, dim=-(-count // SPHERES_PER_THREAD),
                          inputs=common + [count], outputs=outputs)
            else:
                wp.launch(integrate_leapfrog, dim=count, inputs=common + [cell],
                          outputs=outputs[:3] + [status, wp.zeros(16, dtype=wp.int64)])
        runs.append([arrays[k].numpy() for k in ("position", "velocity", "angular_velocity")]
                    + [status.numpy()])
    for a, b in zip(*runs):
        assert np.array_equal(a.view(np.uint64), b.view(np.uint64))
    assert runs[0][3][0] > 0 and runs[0][3][1] == 0
    force = host["force"].copy()
    force[count - 1, 0] = np.nan
    status = wp.zeros(2, dtype=Real)
    wp.launch(integrate_leapfrog_native, dim=-(-count // SPHERES_PER_THREAD),
              inputs=[wp.array(force, dtype=Vec3), wp.array(host["torque"], dtype=Vec3),
                      wp.array(mass, dtype=Real), wp.array(inertia, dtype=Real),
                      wp.array(host["position_ref"], dtype=Vec3), Real(0.2), Real(DT), count],
              outputs=[wp.array(host["position"], dtype=Vec3),
                       wp.array(host["velocity"], dtype=Vec3),
                       wp.array(host["angular_velocity"], dtype=Vec3), status])
    assert status.numpy()[1] == 1.0
