// The halo unpack (warpdem/parallel/kernels.py unpack_rows): the buffer's rows into the
// FORWARD fields from first_row on.
    double* fields[3] = {(double*)position.data, (double*)velocity.data,
                         (double*)angular_velocity.data};
    double* B = (double*)buffer.data;
    for (int q = q0; q < q1; ++q)
        for (int f = 0; f < 3; ++f)
            __builtin_memcpy(fields[f] + 3 * (first_row + q), B + HALO_FLOATS * q + 3 * f,
                             VECTOR_BYTES);
