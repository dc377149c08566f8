// The lane types and vector operations shared by the native CPU snippets (warpdem/simd.py):
// four float64 lanes in clang's vector types, each operation as Warp's vec.h writes it.
    typedef double v4 __attribute__((vector_size(32)));
    typedef long long m4 __attribute__((vector_size(32)));
    // unaligned loads and stores of 4 and 2 doubles
    typedef double v4u __attribute__((vector_size(32), aligned(8)));
    typedef double v2u __attribute__((vector_size(16), aligned(8)));
    struct V3 { v4 x, y, z; };
    const v4 zero = {0.0, 0.0, 0.0, 0.0};
    const v4 one = {1.0, 1.0, 1.0, 1.0};
    auto splat = [](double s) { return v4{s, s, s, s}; };
    auto vadd = [](V3 a, V3 b) { return V3{a.x + b.x, a.y + b.y, a.z + b.z}; };
    auto vsub = [](V3 a, V3 b) { return V3{a.x - b.x, a.y - b.y, a.z - b.z}; };
    auto vscale = [](V3 a, v4 s) { return V3{a.x * s, a.y * s, a.z * s}; };
    // wp.dot, wp.cross and wp.length in the association of Warp's vec.h
    auto vdot = [](V3 a, V3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; };
    auto vcross = [](V3 a, V3 b) {
        return V3{a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x}; };
    auto vlength = [](V3 a) {
        v4 s = a.x * a.x; s += a.y * a.y; s += a.z * a.z;
        return __builtin_elementwise_sqrt(s); };
    auto vsel = [](m4 m, V3 a, V3 b) { return V3{m ? a.x : b.x, m ? a.y : b.y, m ? a.z : b.z}; };
    // all bits set in the lanes first .. first + 3 that lie before end, clear past it
    auto lane_mask = [](int first, int end) {
        return m4{first + 0 < end ? -1LL : 0LL, first + 1 < end ? -1LL : 0LL,
                  first + 2 < end ? -1LL : 0LL, first + 3 < end ? -1LL : 0LL}; };
    // the 3-vectors P[3 i .. 3 i + 2], i in I[0..3], in lanes ((x, y) pairs, then z); and back,
    // lane after lane (a lane that repeats an index stores the same values again)
    // two doubles at p, then two at q, in one register
    auto pairs = [](const double* p, const double* q) {
        return (v4)__builtin_shufflevector(*(const v2u*)p, *(const v2u*)q, 0, 1, 2, 3); };
    auto gather = [&](const double* P, const int* I) {
        v4 a = pairs(P + 3 * I[0], P + 3 * I[1]);
        v4 b = pairs(P + 3 * I[2], P + 3 * I[3]);
        return V3{__builtin_shufflevector(a, b, 0, 2, 4, 6),
                  __builtin_shufflevector(a, b, 1, 3, 5, 7),
                  v4{P[3 * I[0] + 2], P[3 * I[1] + 2], P[3 * I[2] + 2], P[3 * I[3] + 2]}}; };
    auto scatter = [](double* P, const int* I, V3 v) {
        v4 a = __builtin_shufflevector(v.x, v.y, 0, 4, 1, 5);
        v4 b = __builtin_shufflevector(v.x, v.y, 2, 6, 3, 7);
        *(v2u*)(P + 3 * I[0]) = __builtin_shufflevector(a, a, 0, 1); P[3 * I[0] + 2] = v.z[0];
        *(v2u*)(P + 3 * I[1]) = __builtin_shufflevector(a, a, 2, 3); P[3 * I[1] + 2] = v.z[1];
        *(v2u*)(P + 3 * I[2]) = __builtin_shufflevector(b, b, 0, 1); P[3 * I[2] + 2] = v.z[2];
        *(v2u*)(P + 3 * I[3]) = __builtin_shufflevector(b, b, 2, 3); P[3 * I[3] + 2] = v.z[3]; };
