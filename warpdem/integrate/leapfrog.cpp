// The leapfrog of four spheres at a time (warpdem/integrate/native.py): the body of a Warp
// native snippet.
    const v4 minus_one = {-1.0, -1.0, -1.0, -1.0};
    const v4 half = splat(0.5);
    const v4 dt4 = splat(dt);
    // warpdem/contact/laws.py true_sign: 1, -1, or 0 (also for NaN)
    auto true_sign = [&](v4 s) { return (s > zero) ? one : ((s < zero) ? minus_one : zero); };
    // kernels.py damp, per component: a (1 - lambda sign(a (v + dt a / 2)))
    const double half_dt = 0.5 * dt;
    auto damp1 = [&](v4 a, v4 v) { return a * (one - damping * true_sign(a * (v + half_dt * a))); };
    auto damp = [&](V3 a, V3 v) { return V3{damp1(a.x, v.x), damp1(a.y, v.y), damp1(a.z, v.z)}; };
    auto per = [](V3 a, v4 s) { return V3{a.x / s, a.y / s, a.z / s}; };

    const double* F = (const double*)force.data;
    const double* T = (const double*)torque.data;
    const double* M = (const double*)mass.data;
    const double* J = (const double*)inertia.data;
    const double* X_ref = (const double*)position_ref.data;
    double* X = (double*)position.data;
    double* V = (double*)velocity.data;
    double* W = (double*)angular_velocity.data;
    // a periodic cell: its lower corner c (motion 6-8) and stress sums (warpdem/cell.py)
    const double* motion = (const double*)cell_motion.data;
    const V3 corner = {splat(motion[6]), splat(motion[7]), splat(motion[8])};
    const v4 units = splat(stress_units);
    const bool shear = periodic && shear_wanted.data[0] == 1;
    m4 stress[6] = {};
    // cell.py add_fixed: value * units truncated toward zero, in the lanes used
    auto add_fixed = [&](int index, v4 value, m4 used) {
        stress[index] += __builtin_convertvector(value * units, m4) & used; };
    v4 largest = zero;
    m4 finite = ~(m4)zero;
    for (int i = i0; i < i1; i += 4) {
        int I[4];
        for (int l = 0; l < 4; ++l) I[l] = i + l < i1 ? i + l : i1 - 1;
        V3 v = gather(V, I), w = gather(W, I);
        V3 f = gather(F, I);
        v4 m = {M[I[0]], M[I[1]], M[I[2]], M[I[3]]};
        V3 a = damp(per(f, m), v);
        V3 alpha = damp(per(gather(T, I), v4{J[I[0]], J[I[1]], J[I[2]], J[I[3]]}), w);
        v = vadd(v, vscale(a, dt4));
        w = vadd(w, vscale(alpha, dt4));
        V3 x_old = gather(X, I);
        V3 x = vadd(x_old, vscale(v, dt4));
        scatter(V, I, v);
        scatter(W, I, w);
        scatter(X, I, x);
        if (periodic) {
            // cell.py add_sphere_stress: F (x) (x_old - c) + m v (x) v, symmetric parts
            m4 used = lane_mask(i, i1);
            V3 arm = vsub(x_old, corner);
            V3 mv = vscale(v, m);
            add_fixed(0, f.x * arm.x + mv.x * v.x, used);
            add_fixed(1, f.y * arm.y + mv.y * v.y, used);
            add_fixed(2, f.z * arm.z + mv.z * v.z, used);
            if (shear) {
                add_fixed(3, half * (f.x * arm.y + f.y * arm.x) + half * (mv.x * v.y + mv.y * v.x),
                          used);
                add_fixed(4, half * (f.x * arm.z + f.z * arm.x) + half * (mv.x * v.z + mv.z * v.x),
                          used);
                add_fixed(5, half * (f.y * arm.z + f.z * arm.y) + half * (mv.y * v.z + mv.z * v.y),
                          used);
            }
        }
        V3 d = vsub(x, gather(X_ref, I));
        v4 dd = vdot(d, d);
        // wp.max of float64 (fmax: a NaN loses)
        largest = (largest >= dd) ? largest : ((dd == dd) ? dd : largest);
        v4 check = vdot(x, x) + vdot(v, v) + vdot(w, w);
        finite &= (check - check == zero);
    }
    double top = status.data[0];
    for (int l = 0; l < 4; ++l)
        top = (top >= largest[l]) ? top : ((largest[l] == largest[l]) ? largest[l] : top);
    status.data[0] = top;
    if (!(finite[0] & finite[1] & finite[2] & finite[3])) status.data[1] = 1.0;
    if (periodic) {
        long long* sums = (long long*)cell_sum.data;
        for (int j = 0; j < 6; ++j)
            sums[j] += stress[j][0] + stress[j][1] + stress[j][2] + stress[j][3];
    }
