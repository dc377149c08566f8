// The spring laws' wall pass over owned rows (warpdem/contact/spring_walk.py wall_rows): the
// body of a Warp native snippet; law 0 linear, 1 Hertz-Mindlin.
    const double* X = (const double*)position.data;
    const double* R = (const double*)radius.data;
    double* F = (double*)force.data;
    long long* S = (long long*)wall_sum.data;
    // kernels.py wall_plane: walls 0..5 = x-, x+, y-, y+, z-, z+
    const double plane[WALL_COUNT] = {wall_lo[0], wall_hi[0], wall_lo[1], wall_hi[1], wall_lo[2],
                             wall_hi[2]};
    const bool hertz = law == 1;
    const double four_thirds_modulus = 4.0 / 3.0 * wall_modulus;
    const double two_modulus = 2.0 * wall_modulus;
    for (int a = a0; a < a1; ++a) {
        const double* x = X + 3 * a;
        const double r = R[a];
        // laws.py wall_overlap of each wall; kernels.py wall_forces' early test (no wall
        // within reach) is the same as "no overlap positive", taken here without branches
        double u[WALL_COUNT];
        bool touches = false;
        for (int w = 0; w < WALL_COUNT; ++w) {
            u[w] = (w % 2 == 0 ? 1.0 : -1.0) * (plane[w] - x[w / 2]) + r;
            touches |= u[w] > 0.0;
        }
        if (!touches) continue;
        double out[3] = {0.0, 0.0, 0.0};
        for (int w = 0; w < WALL_COUNT; ++w) {
            const int axis = w / 2;
            const double side = w % 2 == 0 ? 1.0 : -1.0;
            if (u[w] > 0.0) {
                double fw, k_wall;
                if (hertz) {
                    // hertz_mindlin.py hertz_wall (wall_modulus E*_wall)
                    const double root = ::sqrt(r * u[w]);
                    fw = four_thirds_modulus * root * u[w];
                    k_wall = two_modulus * root;
                } else {
                    // linear.py linear_wall (wall_modulus Y)
                    k_wall = wall_modulus * r;
                    fw = k_wall * u[w];
                }
                double push[3] = {0.0, 0.0, 0.0};
                push[axis] = side * fw;
                out[0] = out[0] + push[0];
                out[1] = out[1] + push[1];
                out[2] = out[2] + push[2];
                S[w] += (long long)::round(fw / force_resolution);
                S[WALL_COUNT + w] += (long long)::round(k_wall / stiffness_resolution);
                S[2 * WALL_COUNT + w] += 1;
            }
        }
        if (out[0] * out[0] + out[1] * out[1] + out[2] * out[2] > 0.0) {
            double* f = F + 3 * a;
            f[0] = f[0] + out[0];
            f[1] = f[1] + out[1];
            f[2] = f[2] + out[2];
        }
    }
