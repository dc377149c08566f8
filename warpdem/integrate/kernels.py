"""Leapfrog integration with YADE's global (Cundall) damping, radius scaling and diagnostics.

Status array layout (float64): [0] largest squared displacement since the last neighbour-list
build [m^2], [1] 1 when a non-finite position or velocity was produced.
"""

import warp as wp

from warpdem.cell import Cell, add_sphere_stress
from warpdem.contact.laws import true_sign
from warpdem.integrate.native import SPHERES_PER_THREAD, integrate_leapfrog_native
from warpdem.simd import require_contiguous
from warpdem.types import Real, Vec3


def _cpu_compiler_flags() -> str:
    """Warp's CPU flags (``wp.config.cpu_compiler_flags``; None means host features with
    LLVM's defaults) plus ``-fno-slp-vectorize``: with LLVM's SLP vectoriser, which packs
    pairs of this kernel's scalar float64 operations into 2-wide ones, the leapfrog ran about
    twice as slow in some processes, the cause not isolated (docs/performance.md "Compile
    flags"). It changes no result: the same IEEE operations either way."""
    flags = wp.config.cpu_compiler_flags
    return ("-march=native" if flags is None else flags) + " -fno-slp-vectorize"


wp.set_module_options({"cpu_compiler_flags": _cpu_compiler_flags()})


@wp.func
def damp(acceleration: Vec3, velocity: Vec3, damping: Real, dt: Real) -> Vec3:
    """a_k <- a_k (1 - lambda sign(a_k (v_k + dt a_k / 2))) per component (YADE Newton)."""
    out = acceleration
    for c in range(3):
        a = acceleration[c]
        out[c] = a * (Real(1.0) - damping * true_sign(a * (velocity[c] + Real(0.5) * dt * a)))
    return out


@wp.kernel(enable_backward=False)
def integrate_leapfrog(
    force: wp.array(dtype=Vec3),
    torque: wp.array(dtype=Vec3),
    mass: wp.array(dtype=Real),
    inertia: wp.array(dtype=Real),
    position_ref: wp.array(dtype=Vec3),
    damping: Real,
    dt: Real,
    cell: Cell,
    # outputs
    position: wp.array(dtype=Vec3),
    velocity: wp.array(dtype=Vec3),
    angular_velocity: wp.array(dtype=Vec3),
    status: wp.array(dtype=Real),
    cell_sum: wp.array(dtype=wp.int64),
):
    """One leapfrog step of an owned row; in a periodic cell also its part of the stress sums
    (contact moment and kinetic, warpdem/cell.py)."""
    i = wp.tid()
    f = force[i]
    v = velocity[i]
    w = angular_velocity[i]
    a = damp(f / mass[i], v, damping, dt)
    alpha = damp(torque[i] / inertia[i], w, damping, dt)
    v = v + a * dt
    w = w + alpha * dt
    x_old = position[i]
    x = x_old + v * dt
    velocity[i] = v
    angular_velocity[i] = w
    position[i] = x
    if cell.periodic == 1:
        add_sphere_stress(cell, f, x_old, mass[i], v, cell_sum)
    d = x - position_ref[i]
    wp.atomic_max(status, 0, wp.dot(d, d))
    check = wp.dot(x, x) + wp.dot(v, v) + wp.dot(w, w)
    if not wp.isfinite(check):
        status[1] = Real(1.0)


@wp.kernel(enable_backward=False)
def scale_radii(
    factor: Real,
    # outputs
    radius: wp.array(dtype=Real),
    mass: wp.array(dtype=Real),
    inertia: wp.array(dtype=Real),
):
    """Radius expansion: R *= m, mass *= m^3, inertia *= m^5 (density kept)."""
    i = wp.tid()
    radius[i] = radius[i] * factor
    mass[i] = mass[i] * factor * factor * factor
    inertia[i] = inertia[i] * factor * factor * factor * factor * factor


def record_integrate(p, damping: float, dt: float, status: wp.array, cell: Cell,
                     cell_sum: wp.array, native: bool):
    """The recorded leapfrog launch over the owned rows of the particles ``p``; ``status``
    receives the largest squared displacement and the non-finite flag, ``cell_sum`` the
    spheres' stress sums in a periodic ``cell``. With ``native`` (warpdem/device.py
    use_native) the CPU runs the native twin of the kernel (warpdem/integrate/native.py, the
    same bits)."""
    common = [p.force, p.torque, p.mass, p.inertia, p.position_ref, Real(damping), Real(dt),
              cell]
    outputs = [p.position, p.velocity, p.angular_velocity, status, cell_sum]
    if native:
        require_contiguous([*common[:5], *outputs, cell.motion], "the native leapfrog")
        return wp.launch(integrate_leapfrog_native,
                         dim=max(1, -(-p.owned_count // SPHERES_PER_THREAD)),
                         inputs=common + [p.owned_count], outputs=outputs, device=p.device,
                         record_cmd=True)
    return wp.launch(integrate_leapfrog, dim=p.owned_count, inputs=common, outputs=outputs,
                     device=p.device, record_cmd=True)
