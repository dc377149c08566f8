// The Verlet-list search, rows after rows (warpdem/neighbor/native.py): the body of a Warp
// native snippet.
    const double* X = (const double*)position.data;
    const double* R = (const double*)radius.data;
    const long long* P = (const long long*)pid.data;
    const int* cell = (const int*)cell_of.data;
    const int* start = (const int*)cell_start.data;
    const int* number = (const int*)cell_count.data;
    const int* items = (const int*)cell_items.data;
    const int* image_of = (const int*)self_row.data;
    int* rows = (int*)partner_row.data;
    long long* pids = (long long*)partner_pid.data;
    int* counts = (int*)partner_count.data;
    int* most = (int*)demand.data;
    const int slots = partner_row.shape[1];
    for (int i = i0; i < i1; ++i) {
        if (image_of[i] >= 0) { counts[i] = 0; continue; }
        const double x = X[3 * i], y = X[3 * i + 1], z = X[3 * i + 2], r = R[i];
        const long long p = P[i];
        const bool ghost = i >= owned_count;
        const int c = cell[i];
        const int cx = c % nx, cy = (c / nx) % ny, cz = c / (nx * ny);
        const int x_lo = cx - 1 > 0 ? cx - 1 : 0, x_hi = cx + 1 < nx - 1 ? cx + 1 : nx - 1;
        const int y_lo = cy - 1 > 0 ? cy - 1 : 0, y_hi = cy + 1 < ny - 1 ? cy + 1 : ny - 1;
        const int z_lo = cz - 1 > 0 ? cz - 1 : 0, z_hi = cz + 1 < nz - 1 ? cz + 1 : nz - 1;
        int* row = rows + (long long)i * slots;
        long long* row_pid = pids + (long long)i * slots;
        int count = 0;
        for (int zz = z_lo; zz <= z_hi; ++zz)
            for (int yy = y_lo; yy <= y_hi; ++yy) {
                const int first = (zz * ny + yy) * nx;
                const int q_end = start[first + x_hi] + number[first + x_hi];
                for (int q = start[first + x_lo]; q < q_end; ++q) {
                    const int j = items[q];
                    const long long pj = P[j];
                    if (pj <= p || (ghost && j >= owned_count)) continue;
                    const double dx = X[3 * j] - x, dy = X[3 * j + 1] - y, dz = X[3 * j + 2] - z;
                    const double reach = r + R[j] + skin;
                    if (dx * dx + dy * dy + dz * dz < reach * reach) {
                        if (count < slots) {
                            int k = count;
                            while (k > 0 && row_pid[k - 1] > pj) {
                                row_pid[k] = row_pid[k - 1];
                                row[k] = row[k - 1];
                                --k;
                            }
                            row_pid[k] = pj;
                            row[k] = j;
                        }
                        ++count;
                    }
                }
            }
        counts[i] = count;
        if (count > most[0]) most[0] = count;
    }
