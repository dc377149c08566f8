// The spring laws' walk over a thread's entries (warpdem/contact/spring_walk.py): the body of
// a Warp native snippet, inlined once per boundary, step kind and law with its flags constant
// (periodic, stiffness, hertz, sheared). Upper-case names are filled in from the Python
// declarations at import (spring_walk.py LAYOUT), which checks them.
    const v4 negative_zero = splat(-0.0);
    const v4 half = splat(0.5);
    struct Q { v4 c0, c1, c2, c3; };
    auto transpose = [](v4 r0, v4 r1, v4 r2, v4 r3) {
        v4 t0 = __builtin_shufflevector(r0, r1, 0, 4, 2, 6);
        v4 t1 = __builtin_shufflevector(r0, r1, 1, 5, 3, 7);
        v4 t2 = __builtin_shufflevector(r2, r3, 0, 4, 2, 6);
        v4 t3 = __builtin_shufflevector(r2, r3, 1, 5, 3, 7);
        return Q{__builtin_shufflevector(t0, t2, 0, 1, 4, 5),
                 __builtin_shufflevector(t1, t3, 0, 1, 4, 5),
                 __builtin_shufflevector(t0, t2, 2, 3, 6, 7),
                 __builtin_shufflevector(t1, t3, 2, 3, 6, 7)}; };
    // warpdem/contact/laws.py capped and rotate_history
    auto capped = [&](V3 v, v4 limit) {
        v4 magnitude = vlength(v);
        m4 slides = (magnitude > limit) & (magnitude > zero);
        return vsel(slides, vscale(v, limit / magnitude), v); };
    auto rotate = [&](V3 v, V3 n_old, V3 n, v4 spin_dt) {
        v = vsub(v, vcross(v, vcross(n_old, n)));
        v = vsub(v, vcross(v, vscale(n, spin_dt)));
        return vsub(v, vscale(n, vdot(v, n))); };

    const int* row = (const int*)entry_row.data;
    // entries that may be read ahead (every array at least this long)
    int entries = entry_row.shape[0];
    if (partner_row.shape[0] < entries) entries = partner_row.shape[0];
    if (history.shape[0] < entries) entries = history.shape[0];
    const int* partner = (const int*)partner_row.data;
    // a periodic cell (warpdem/cell.py): each entry's packed image difference, the cell's
    // lengths L (motion 0-2) and deformation rate D (motion 3-5), its stress sums
    const int* image = (const int*)entry_image.data;
    const double* motion = (const double*)cell_motion.data;
    long long* stress = (long long*)cell_sum.data;
    // the steps that take the cell's stiffness: each owned row's terms and touching pairs
    double* row_terms = (double*)row_stiffness.data;
    int* row_pairs = (int*)row_touching.data;
    // cell.py image_shift: one axis of (k_b - k_a) L for a packed image difference; in a
    // sheared cell cell.py sheared_shift, H (k_b - k_a) with the tilts (motion 9-11)
    auto component = [&](int code, int axis) {
        return (double)(((code >> (IMAGE_BITS * axis)) & IMAGE_MASK) - IMAGE_BIAS); };
    auto shift = [&](int code, int axis) {
        if (sheared) {
            if (axis == 0)
                return component(code, 0) * motion[0] + component(code, 1) * motion[9]
                       + component(code, 2) * motion[10];
            if (axis == 1) return component(code, 1) * motion[1] + component(code, 2) * motion[11];
        }
        return component(code, axis) * motion[axis]; };
    const double* X = (const double*)position.data;
    const double* V = (const double*)velocity.data;
    const double* W = (const double*)angular_velocity.data;
    const double* R = (const double*)radius.data;
    // history blocks of 10 doubles (springs.py SpringHistory): shear force 0-2, rolling
    // moment 3-5, twisting moment 6, last normal 7-9
    double* H = (double*)history.data;
    double* F = (double*)force.data;
    double* T = (double*)torque.data;
#define HISTORY(j) v4{h[0][j], h[1][j], h[2][j], h[3][j]}

    // pass 1: which entries touch (listed in order), and the history of those that opened
    int listed[LIST_SIZE], list_a[LIST_SIZE], list_b[LIST_SIZE], list_code[LIST_SIZE];
    double list_dx[LIST_SIZE], list_dy[LIST_SIZE], list_dz[LIST_SIZE], list_distance[LIST_SIZE];
    int count = 0;
    for (int k = k0; k < k1; k += 4) {
        int K[4], A[4], B[4];
        for (int l = 0; l < 4; ++l) {
            K[l] = k + l < k1 ? k + l : k1 - 1;
            A[l] = row[K[l]];
            B[l] = partner[K[l]];
        }
        V3 d = vsub(gather(X, B), gather(X, A));
        int C[4] = {SAME_IMAGE, SAME_IMAGE, SAME_IMAGE, SAME_IMAGE};
        if (periodic) {
            // kernels.py to_image: the offset is added for a pair through a face only
            for (int l = 0; l < 4; ++l) C[l] = image[K[l]];
            m4 face = {C[0] != SAME_IMAGE ? -1LL : 0LL, C[1] != SAME_IMAGE ? -1LL : 0LL,
                       C[2] != SAME_IMAGE ? -1LL : 0LL, C[3] != SAME_IMAGE ? -1LL : 0LL};
            if ((face[0] | face[1] | face[2] | face[3]) != 0) {
                V3 offset;
                for (int l = 0; l < 4; ++l) {
                    offset.x[l] = shift(C[l], 0);
                    offset.y[l] = shift(C[l], 1);
                    offset.z[l] = shift(C[l], 2);
                }
                d = vsel(face, vadd(d, offset), d);
            }
        }
        v4 reach = v4{R[A[0]], R[A[1]], R[A[2]], R[A[3]]} + v4{R[B[0]], R[B[1]], R[B[2]], R[B[3]]};
        v4 distance = vlength(d);
        // requested now (no effect on values): the partners' positions and radii and the
        // history blocks of the entries 32 ahead, and what pass 2 reads and adds of these
        // partners (on samples larger than the caches the walk waited for them:
        // docs/performance.md "Prefetch")
        for (int l = 0; l < 4; ++l) {
            int ahead = k + 32 + l < entries ? k + 32 + l : entries - 1;
            __builtin_prefetch(X + 3 * partner[ahead]);
            __builtin_prefetch(R + partner[ahead]);
            __builtin_prefetch(H + HISTORY_WIDTH * ahead, 1);
            __builtin_prefetch(H + HISTORY_WIDTH * ahead + 8, 1);
            __builtin_prefetch(V + 3 * B[l]);
            __builtin_prefetch(W + 3 * B[l]);
            __builtin_prefetch(F + 3 * B[l], 1);
            __builtin_prefetch(T + 3 * B[l], 1);
        }
        // lanes past k1 repeat entry k1 - 1: they neither list nor clear it
        m4 inside = lane_mask(k, k1);
        m4 touching = (reach - distance > zero) & inside;
        const double* h[4] = {H + HISTORY_WIDTH * K[0], H + HISTORY_WIDTH * K[1], H + HISTORY_WIDTH * K[2], H + HISTORY_WIDTH * K[3]};
        // a stored normal marks last step's contact (springs.py forget)
        m4 opened = ((HISTORY(NORMAL_OFFSET) != zero) | (HISTORY(NORMAL_OFFSET + 1) != zero)
                    | (HISTORY(NORMAL_OFFSET + 2) != zero))
                    & ~touching & inside;
        if (__builtin_expect((opened[0] | opened[1] | opened[2] | opened[3]) != 0, 0)) {
            for (int l = 0; l < 4; ++l)
                if (opened[l])
                    for (int j = 0; j < HISTORY_WIDTH; ++j) H[HISTORY_WIDTH * K[l] + j] = 0.0;
        }
#pragma clang loop unroll(full)
        for (int l = 0; l < 4; ++l) {
            listed[count] = K[l]; list_a[count] = A[l]; list_b[count] = B[l];
            list_code[count] = C[l];
            list_dx[count] = d.x[l]; list_dy[count] = d.y[l]; list_dz[count] = d.z[l];
            list_distance[count] = distance[l];
            count -= (int)touching[l];
        }
    }

    // pass 2: the law on the touching entries, four at a time; adds in list order
    const double two_law_a = 2.0 * law_a;
    const double four_thirds_law_a = 4.0 / 3.0 * law_a;
    const double eight_law_b = 8.0 * law_b;
    const double half_dt = 0.5 * dt;
    const v4 dt4 = splat(dt);
    for (int g = 0; g < count; g += 4) {
        int L[4], A[4], B[4];
        double* h[4];
        for (int l = 0; l < 4; ++l) {
            L[l] = g + l < count ? g + l : count - 1;
            A[l] = list_a[L[l]];
            B[l] = list_b[L[l]];
            h[l] = H + HISTORY_WIDTH * listed[L[l]];
        }
        V3 d = V3{v4{list_dx[L[0]], list_dx[L[1]], list_dx[L[2]], list_dx[L[3]]},
                  v4{list_dy[L[0]], list_dy[L[1]], list_dy[L[2]], list_dy[L[3]]},
                  v4{list_dz[L[0]], list_dz[L[1]], list_dz[L[2]], list_dz[L[3]]}};
        v4 distance = {list_distance[L[0]], list_distance[L[1]], list_distance[L[2]],
                       list_distance[L[3]]};
        v4 ra = {R[A[0]], R[A[1]], R[A[2]], R[A[3]]};
        v4 rb = {R[B[0]], R[B[1]], R[B[2]], R[B[3]]};
        v4 overlap = (ra + rb) - distance;
        // the four history blocks, transposed into lanes
        auto load4 = [](const double* p) { return (v4)*(const v4u*)p; };
        Q h03 = transpose(load4(h[0]), load4(h[1]), load4(h[2]), load4(h[3]));
        Q h47 = transpose(load4(h[0] + 4), load4(h[1] + 4), load4(h[2] + 4), load4(h[3] + 4));
        v4 h89a = pairs(h[0] + 8, h[1] + 8);
        v4 h89b = pairs(h[2] + 8, h[3] + 8);
        V3 n_old = V3{h47.c3, __builtin_shufflevector(h89a, h89b, 0, 2, 4, 6),
                      __builtin_shufflevector(h89a, h89b, 1, 3, 5, 7)};
        V3 n = vscale(d, one / distance);
        v4 fn, ks;
        if (hertz) {
            // hertz_mindlin.py hertz_stiffness (law_a E*, law_b G*): root = sqrt(R* u),
            // F_n = 4/3 E* root u, k_t = 8 G* root
            v4 root = __builtin_elementwise_sqrt(ra * rb / (ra + rb) * overlap);
            fn = four_thirds_law_a * root * overlap;
            ks = eight_law_b * root;
        } else {
            // linear.py linear_stiffness (law_a Y, law_b alpha): k_n = 2 Y R_a R_b / (R_a + R_b),
            // F_n = k_n u, k_s = alpha k_n
            v4 kn = two_law_a * ra * rb / (ra + rb);
            fn = kn * overlap;
            ks = law_b * kn;
        }
        V3 v_a = gather(V, A), v_b = gather(V, B);
        if (periodic)  // kernels.py evaluate: b's velocity plus the cell's affine part D d
            v_b = vadd(v_b, V3{splat(motion[3]) * d.x, splat(motion[4]) * d.y,
                               splat(motion[5]) * d.z});
        if (sheared)  // and cell.py affine_shear, the off-diagonal gradient (motion 12-14)
            v_b = vadd(v_b, V3{splat(motion[12]) * d.y + splat(motion[13]) * d.z,
                               splat(motion[14]) * d.z, zero});
        V3 w_a = gather(W, A), w_b = gather(W, B);
        V3 branch_a = vscale(n, ra - half * overlap);
        V3 branch_b = vscale(n, -(rb - half * overlap));
        V3 v_rel = vsub(vadd(v_b, vcross(w_b, branch_b)), vadd(v_a, vcross(w_a, branch_a)));
        V3 du = vscale(vsub(v_rel, vscale(n, vdot(v_rel, n))), dt4);
        v4 spin_dt = half_dt * vdot(vadd(w_a, w_b), n);
        V3 fs_old = V3{h03.c0, h03.c1, h03.c2};
        V3 mr_old = V3{h03.c3, h47.c0, h47.c1};
        m4 carried = vdot(n_old, n_old) > zero;
        fs_old = vsel(carried, rotate(fs_old, n_old, n, spin_dt), fs_old);
        mr_old = vsel(carried, rotate(mr_old, n_old, n, spin_dt), mr_old);
        V3 fs = capped(vsub(fs_old, vscale(du, ks)), tan_friction * fn);
        V3 rotation = vscale(vsub(w_b, w_a), dt4);
        v4 twist_angle = vdot(rotation, n);
        V3 moment = V3{zero, zero, zero};
        v4 mt = zero;
        if (rolling_stiffness > 0.0) {
            v4 kr = rolling_stiffness * ra * rb * ks;
            V3 m = vsub(mr_old, vscale(vsub(rotation, vscale(n, twist_angle)), kr));
            moment = m;
            if (rolling_plastic >= 0.0) {
                v4 limit = rolling_plastic * (ra < rb ? ra : rb) * fn;
                moment = vsel(limit >= zero, capped(m, limit), m);
            }
        }
        if (twisting_stiffness > 0.0) {
            v4 ktw = twisting_stiffness * ra * rb * ks;
            mt = h47.c2 - ktw * twist_angle;
        }
        V3 f_b = vadd(vscale(n, fn), fs);
        V3 m_total = vadd(moment, vscale(n, mt));
        V3 f_a = V3{-f_b.x, -f_b.y, -f_b.z};
        V3 t_a = vsub(vcross(branch_a, f_a), m_total);
        V3 t_b = vadd(vcross(branch_b, f_b), m_total);
        m4 used = lane_mask(g, count);
        if (stiffness) {
            // cell.py pair_axis_stiffness, k_n d_i^4 / |d|^2 with k_n = F_n / u, added in the
            // row's order (its entries are walked in order: kernels.py scatter_rows' sum)
            V3 d2 = {d.x * d.x, d.y * d.y, d.z * d.z};
            v4 factor = fn / (overlap * vdot(d, d));
            V3 term = {factor * (d2.x * d2.x), factor * (d2.y * d2.y), factor * (d2.z * d2.z)};
            for (int l = 0; l < 4 && g + l < count; ++l) {
                if (A[l] >= owned_count) continue;
                double* row_term = row_terms + 3 * A[l];
                row_term[0] += term.x[l];
                row_term[1] += term.y[l];
                row_term[2] += term.z[l];
                row_pairs[A[l]] += 1;
            }
        }
        if (periodic) {
            // kernels.py add_face_moment: an owned row's pair through a face adds the
            // symmetric part of f_b (x) (k_b - k_a) L to the stress sums (cell.py add_moment,
            // fixed point truncated toward zero as add_fixed; integer sums, so in any order)
            for (int l = 0; l < 4 && g + l < count; ++l) {
                int code = list_code[L[l]];
                if (code == SAME_IMAGE || A[l] >= owned_count) continue;
                double f0 = f_b.x[l], f1 = f_b.y[l], f2 = f_b.z[l];
                double s0 = shift(code, 0), s1 = shift(code, 1), s2 = shift(code, 2);
                stress[0] += (long long)(f0 * s0 * stress_units);
                stress[1] += (long long)(f1 * s1 * stress_units);
                stress[2] += (long long)(f2 * s2 * stress_units);
                if (shear_wanted.data[0] == 1) {
                    stress[3] += (long long)(0.5 * (f0 * s1 + f1 * s0) * stress_units);
                    stress[4] += (long long)(0.5 * (f0 * s2 + f2 * s0) * stress_units);
                    stress[5] += (long long)(0.5 * (f1 * s2 + f2 * s1) * stress_units);
                }
            }
        }
        V3 nothing = V3{negative_zero, negative_zero, negative_zero};
        f_a = vsel(used, f_a, nothing);
        f_b = vsel(used, f_b, nothing);
        t_a = vsel(used, t_a, nothing);
        t_b = vsel(used, t_b, nothing);
        Q b03 = transpose(fs.x, fs.y, fs.z, moment.x);
        Q b47 = transpose(moment.y, moment.z, mt, n.x);
        v4 b89a = __builtin_shufflevector(n.y, n.z, 0, 4, 1, 5);
        v4 b89b = __builtin_shufflevector(n.y, n.z, 2, 6, 3, 7);
        Q fa = transpose(f_a.x, f_a.y, f_a.z, zero), ta = transpose(t_a.x, t_a.y, t_a.z, zero);
        Q fb = transpose(f_b.x, f_b.y, f_b.z, zero), tb = transpose(t_b.x, t_b.y, t_b.z, zero);
        const v4* block03 = &b03.c0;
        const v4* block47 = &b47.c0;
        const v4* lane_fa = &fa.c0;
        const v4* lane_ta = &ta.c0;
        const v4* lane_fb = &fb.c0;
        const v4* lane_tb = &tb.c0;
#pragma clang loop unroll(full)
        for (int l = 0; l < 4; ++l) {
            double* hk = h[l];
            *(v4u*)hk = block03[l];
            *(v4u*)(hk + 4) = block47[l];
            v4 b89 = l < 2 ? b89a : b89b;
            *(v2u*)(hk + 8) = l % 2 == 0 ? __builtin_shufflevector(b89, b89, 0, 1)
                                         : __builtin_shufflevector(b89, b89, 2, 3);
            // the same per-component adds as three scalar ones
            double* f = F + 3 * A[l];
            double* t = T + 3 * A[l];
            v2u fxy = *(v2u*)f, txy = *(v2u*)t;
            *(v2u*)f = fxy + __builtin_shufflevector(lane_fa[l], lane_fa[l], 0, 1);
            f[2] += lane_fa[l][2];
            *(v2u*)t = txy + __builtin_shufflevector(lane_ta[l], lane_ta[l], 0, 1);
            t[2] += lane_ta[l][2];
            f = F + 3 * B[l];
            t = T + 3 * B[l];
            fxy = *(v2u*)f;
            txy = *(v2u*)t;
            *(v2u*)f = fxy + __builtin_shufflevector(lane_fb[l], lane_fb[l], 0, 1);
            f[2] += lane_fb[l][2];
            *(v2u*)t = txy + __builtin_shufflevector(lane_tb[l], lane_tb[l], 0, 1);
            t[2] += lane_tb[l][2];
        }
    }
#undef HISTORY
