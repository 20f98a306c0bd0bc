/* Small kernels shared by the runtime's units (the levels' object, which no task configures,
 * includes this alone).
 *
 * fmax and fmin inlined. glibc's are calls into libm (gcc inlines them only under
 * -ffinite-math-only, for their NaN rule): about 100 a cycle on the paper task, in the loops
 * over chi_f's coordinates and the rows' setpoints. The same results: NaN only if both are
 * NaN, else the larger (smaller) of the numbers; of two zeros, either.
 *
 * dot (a . b) and axpy (y += x a) over n doubles: the loops of the levels' Gram products,
 * triangular solves and Cholesky, and of the estimator's update. In lanes of two doubles
 * where the compiler has vector types (GCC and clang: SSE2 on every x86-64, NEON on
 * AArch64); axpy's results are the plain loop's, bit for bit (the same operations on each
 * entry), and the dot's two lanes of sums add in another order than the plain loop's, which
 * differs by rounding only. ITASCC_SCALAR_KERNELS: the plain loops. */
#ifndef ITASCC_MATH_H
#define ITASCC_MATH_H

#include <math.h>
#include <string.h>

#if defined(__GNUC__)
#define ITASCC_INLINE static inline __attribute__((always_inline))
#else
#define ITASCC_INLINE static inline
#endif

ITASCC_INLINE double itascc_fmax(double a, double b) { return (a > b || isnan(b)) ? a : b; }
ITASCC_INLINE double itascc_fmin(double a, double b) { return (a < b || isnan(b)) ? a : b; }

#if defined(__GNUC__) && !defined(ITASCC_SCALAR_KERNELS)
#define ITASCC_V2D 1  /* the lanes below: itascc_v2d and itascc_load2 */
typedef double itascc_v2d __attribute__((vector_size(16)));
ITASCC_INLINE itascc_v2d itascc_load2(const double* p) {
    itascc_v2d v;
    memcpy(&v, p, sizeof v);
    return v;
}
ITASCC_INLINE double itascc_dot(const double* a, const double* b, int n) {
    itascc_v2d s0 = {0.0, 0.0}, s1 = {0.0, 0.0};
    int t = 0;
    for (; t + 4 <= n; t += 4) {
        s0 += itascc_load2(a + t) * itascc_load2(b + t);
        s1 += itascc_load2(a + t + 2) * itascc_load2(b + t + 2);
    }
    if (t + 2 <= n) { s0 += itascc_load2(a + t) * itascc_load2(b + t); t += 2; }
    s0 += s1;
    double s = s0[0] + s0[1];
    if (t < n) s += a[t] * b[t];
    return s;
}
ITASCC_INLINE void itascc_axpy(double* y, const double* a, double x, int n) {
    const itascc_v2d xv = {x, x};
    int t = 0;
    for (; t + 2 <= n; t += 2) {
        const itascc_v2d v = itascc_load2(y + t) + itascc_load2(a + t) * xv;
        memcpy(y + t, &v, sizeof v);
    }
    if (t < n) y[t] += a[t] * x;
}
#else
ITASCC_INLINE double itascc_dot(const double* a, const double* b, int n) {
    double s = 0.0;
    for (int t = 0; t < n; ++t) s += a[t] * b[t];
    return s;
}
ITASCC_INLINE void itascc_axpy(double* y, const double* a, double x, int n) {
    for (int t = 0; t < n; ++t) y[t] += a[t] * x;
}
#endif

#endif
