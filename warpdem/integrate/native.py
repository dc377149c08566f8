"""The walled leapfrog on the CPU in native code (a Warp native snippet), four spheres at a time
in SIMD lanes: the same bits as ``integrate_leapfrog`` of warpdem/integrate/kernels.py.

Every value is computed with the same IEEE operations in the same order as the Warp kernel
(each lane as the scalar code), and Warp's CPU compiler contracts nothing into FMA, here or
there (docs/design.md). The six divisions per sphere (force by mass, torque by inertia), which
a scalar loop issues one by one, and the damping's signs, chosen by selects, are where the
lanes pay. The largest squared displacement is a maximum (order-free: the values are >= +0)
and the non-finite flag an or. A last group's unused lanes repeat its last sphere and store
the same values again. ``tests/test_integrate.py`` checks the bits against the Warp kernel.
A periodic cell (its stress sums) and other devices run the Warp kernel.
"""

import warp as wp

from warpdem.types import Real, Vec3

SPHERES_PER_THREAD = wp.constant(256)
"""Consecutive spheres one thread advances (the CPU runs the threads in order)."""

_SNIPPET = r"""
#if defined(__CUDA_ARCH__)
    // CPU only: record_integrate (warpdem/integrate/kernels.py) never launches it elsewhere
#else
    typedef double v4 __attribute__((vector_size(32)));
    typedef long long m4 __attribute__((vector_size(32)));
    typedef double v2u __attribute__((vector_size(16), aligned(8)));
    struct V3 { v4 x, y, z; };
    const v4 zero = {0.0, 0.0, 0.0, 0.0};
    const v4 one = {1.0, 1.0, 1.0, 1.0};
    const v4 minus_one = {-1.0, -1.0, -1.0, -1.0};
    // the vectors P[3 i], i in I, in lanes; and back
    auto gather = [](const double* P, const int* I) {
        v4 a = __builtin_shufflevector(*(const v2u*)(P + 3 * I[0]), *(const v2u*)(P + 3 * I[1]), 0, 1, 2, 3);
        v4 b = __builtin_shufflevector(*(const v2u*)(P + 3 * I[2]), *(const v2u*)(P + 3 * I[3]), 0, 1, 2, 3);
        return V3{__builtin_shufflevector(a, b, 0, 2, 4, 6), __builtin_shufflevector(a, b, 1, 3, 5, 7),
                  v4{P[3 * I[0] + 2], P[3 * I[1] + 2], P[3 * I[2] + 2], P[3 * I[3] + 2]}}; };
    auto scatter = [](double* P, const int* I, V3 v) {
        v4 a = __builtin_shufflevector(v.x, v.y, 0, 4, 1, 5);
        v4 b = __builtin_shufflevector(v.x, v.y, 2, 6, 3, 7);
        // lanes in order: a repeated last sphere stores the same values again
        *(v2u*)(P + 3 * I[0]) = __builtin_shufflevector(a, a, 0, 1); P[3 * I[0] + 2] = v.z[0];
        *(v2u*)(P + 3 * I[1]) = __builtin_shufflevector(a, a, 2, 3); P[3 * I[1] + 2] = v.z[1];
        *(v2u*)(P + 3 * I[2]) = __builtin_shufflevector(b, b, 0, 1); P[3 * I[2] + 2] = v.z[2];
        *(v2u*)(P + 3 * I[3]) = __builtin_shufflevector(b, b, 2, 3); P[3 * I[3] + 2] = v.z[3]; };
    // warpdem/contact/laws.py true_sign: 1, -1, or 0 (also for NaN)
    auto true_sign = [&](v4 s) { return (s > zero) ? one : ((s < zero) ? minus_one : zero); };
    // kernels.py damp, per component: a (1 - lambda sign(a (v + dt a / 2)))
    const double half_dt = 0.5 * dt;
    auto damp1 = [&](v4 a, v4 v) { return a * (one - damping * true_sign(a * (v + half_dt * a))); };
    auto damp = [&](V3 a, V3 v) { return V3{damp1(a.x, v.x), damp1(a.y, v.y), damp1(a.z, v.z)}; };
    auto dot = [](V3 a, V3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; };

    const double* Fp = (const double*)force.data;
    const double* Tp = (const double*)torque.data;
    const double* M = (const double*)mass.data;
    const double* J = (const double*)inertia.data;
    const double* Xr = (const double*)position_ref.data;
    double* X = (double*)position.data;
    double* V = (double*)velocity.data;
    double* W = (double*)angular_velocity.data;
    v4 largest = zero;
    m4 finite = ~(m4)zero;
    for (int i = i0; i < i1; i += 4) {
        int I[4];
        for (int l = 0; l < 4; ++l) I[l] = i + l < i1 ? i + l : i1 - 1;
        V3 f = gather(Fp, I), v = gather(V, I), w = gather(W, I);
        v4 m = {M[I[0]], M[I[1]], M[I[2]], M[I[3]]};
        v4 j = {J[I[0]], J[I[1]], J[I[2]], J[I[3]]};
        V3 a = damp(V3{f.x / m, f.y / m, f.z / m}, v);
        V3 t = gather(Tp, I);
        V3 alpha = damp(V3{t.x / j, t.y / j, t.z / j}, w);
        v = V3{v.x + a.x * dt, v.y + a.y * dt, v.z + a.z * dt};
        w = V3{w.x + alpha.x * dt, w.y + alpha.y * dt, w.z + alpha.z * dt};
        V3 x_old = gather(X, I);
        V3 x = V3{x_old.x + v.x * dt, x_old.y + v.y * dt, x_old.z + v.z * dt};
        scatter(V, I, v);
        scatter(W, I, w);
        scatter(X, I, x);
        V3 r = gather(Xr, I);
        V3 d = V3{x.x - r.x, x.y - r.y, x.z - r.z};
        v4 dd = dot(d, d);
        // wp.max of float64 (fmax: a NaN loses)
        largest = (largest >= dd) ? largest : ((dd == dd) ? dd : largest);
        v4 check = dot(x, x) + dot(v, v) + dot(w, w);
        finite &= (check - check == zero);
    }
    double top = status.data[0];
    for (int l = 0; l < 4; ++l)
        top = (top >= largest[l]) ? top : ((largest[l] == largest[l]) ? largest[l] : top);
    status.data[0] = top;
    if (!(finite[0] & finite[1] & finite[2] & finite[3])) status.data[1] = 1.0;
#endif
"""


@wp.func_native(_SNIPPET)
def advance_spheres(i0: int, i1: int, force: wp.array(dtype=Vec3),
                    torque: wp.array(dtype=Vec3), mass: wp.array(dtype=Real),
                    inertia: wp.array(dtype=Real), position_ref: wp.array(dtype=Vec3),
                    damping: Real, dt: Real, position: wp.array(dtype=Vec3),
                    velocity: wp.array(dtype=Vec3), angular_velocity: wp.array(dtype=Vec3),
                    status: wp.array(dtype=Real)):
    """Spheres [i0, i1) one leapfrog step (see the module notes). Arrays contiguous."""
    ...


@wp.kernel(enable_backward=False)
def integrate_leapfrog_native(force: wp.array(dtype=Vec3), torque: wp.array(dtype=Vec3),
                              mass: wp.array(dtype=Real), inertia: wp.array(dtype=Real),
                              position_ref: wp.array(dtype=Vec3), damping: Real, dt: Real,
                              count: int, position: wp.array(dtype=Vec3),
                              velocity: wp.array(dtype=Vec3),
                              angular_velocity: wp.array(dtype=Vec3),
                              status: wp.array(dtype=Real)):
    """``integrate_leapfrog`` of warpdem/integrate/kernels.py for walls, SPHERES_PER_THREAD
    owned rows per thread of ``count``, in native code (the same bits)."""
    i0 = wp.tid() * SPHERES_PER_THREAD
    advance_spheres(i0, wp.min(i0 + SPHERES_PER_THREAD, count), force, torque, mass, inertia,
                    position_ref, damping, dt, position, velocity, angular_velocity, status)
