// The halo pack (warpdem/parallel/kernels.py pack_rows): the FORWARD fields of rows into the
// buffer, 3 doubles a field, HALO_FLOATS a row (filled in from kernels.py).
    double* fields[3] = {(double*)position.data, (double*)velocity.data,
                         (double*)angular_velocity.data};
    double* B = (double*)buffer.data;
    const int* R = (const int*)rows.data;
    for (int q = q0; q < q1; ++q)
        for (int f = 0; f < 3; ++f)
            __builtin_memcpy(B + HALO_FLOATS * q + 3 * f, fields[f] + 3 * R[q], VECTOR_BYTES);
