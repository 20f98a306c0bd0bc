/* The kernels of the levels' solver (levels.c): small dense triangular and Gram-matrix
 * operations, gram_level, the common well-conditioned level, and levels_met_exactly, the
 * levels that together have full row rank (with a posture below them: the common task).
 * Included by levels.c at any size, by levels_fixed.c with gram_level's sizes fixed to the
 * task's largest block and LEVEL_LOOP asking the compiler to unroll every loop (at 6 or 7
 * joints, the loop control of these short loops costs more than their arithmetic), and by
 * levels_exact_nominal.c with levels_met_exactly's sizes fixed to the spec's own (the rows
 * of each stacked level: lm_fix) and unrolled too. Not a public header. */
#ifndef ITASCC_LEVELS_KERNELS_H
#define ITASCC_LEVELS_KERNELS_H
#include <math.h>
#include <string.h>

#include "itascc_math.h"
#include "levels.h"

/* INNER_LOOP: on the innermost loops that run over a column (a few to a dozen entries, where
 * their control costs about as much as their arithmetic): unrolled by 4, or as LEVEL_LOOP
 * where the includer sets that. Not on every loop: the triangular solves and Gram products
 * run slower unrolled (their trip counts are mostly below 4). */
#ifdef LEVEL_LOOP
#define INNER_LOOP LEVEL_LOOP
#elif defined(__clang__)
#define INNER_LOOP _Pragma("clang loop unroll_count(4)")
#elif defined(__GNUC__) && __GNUC__ >= 8
#define INNER_LOOP _Pragma("GCC unroll 4")
#else
#define INNER_LOOP
#endif
#ifndef LEVEL_LOOP
#define LEVEL_LOOP
/* run-time sizes (levels.c): the column updates of the triangular solves and of L^-1's
 * columns in lanes (axpy), the same operations on each entry, bit for bit; at the fixed
 * sizes the includers unroll them instead (lanes there measured 1.07 to 1.16 times the
 * time) */
#define LEVELS_LANES 1
#endif
/* y[i0..i1) -= a[i0..i1) x */
#ifdef LEVELS_LANES
#define COLUMN_UPDATE(y, a, x, i0, i1) axpy((y) + (i0), (a) + (i0), -(x), (i1) - (i0))
#else
#define COLUMN_UPDATE(y, a, x, i0, i1) \
    do { LEVEL_LOOP for (int i_ = (i0); i_ < (i1); ++i_) (y)[i_] -= (a)[i_] * (x); } while (0)
#endif

#define RANK_RTOL 1e-10   /* |R_kk| below this times max(|R_00|, 1): numerically zero */
/* The Gram paths square the level's condition: they are taken only where sigma_min is at
 * least this times the largest row (or column) norm of G, a condition of at most 1e4 (the
 * Gram matrix's 1e8 costs no more than 1e-8 relative), and above the QR's rank floor
 * (gram_rank_full): a rank-deficient level goes to the rank-revealing QR */
#define GRAM_RTOL 1e-4
#define INV_ITER_MAX 24
#define JACOBI_SWEEPS 40

#if defined(__GNUC__)
#define KERNEL static inline __attribute__((always_inline))
#else
#define KERNEL static inline
#endif
/* HEAVY: the kernels of many loops (the triangular solves, the Cholesky, sigma_min): inlined
 * as KERNEL, or where the includer sets it (levels_exact_nominal.c: functions of their own,
 * specialised by gcc to the sizes their callers pass) */
#ifndef HEAVY
#define HEAVY KERNEL
#endif

/* dot and axpy: itascc_math.h's, in lanes of two doubles */
KERNEL double dot(const double* a, const double* b, int n) { return itascc_dot(a, b, n); }
KERNEL void axpy(double* y, const double* a, double x, int n) { itascc_axpy(y, a, x, n); }

/* y[0..n) = x[0..n): the vectors here have a few entries, where a loop beats a libc call */
KERNEL void copy(double* y, const double* x, int n) {
    LEVEL_LOOP
    for (int i = 0; i < n; ++i) y[i] = x[i];
}

/* whether w (n) holds a warm vector (a unit one; zeros: none yet) */
KERNEL int holds_vector(const double* w, int n) {
    double s = 0.0;
    LEVEL_LOOP
    for (int j = 0; j < n; ++j) s += w[j] * w[j];
    return s > 0.5;
}

/* Triangular solves with the k x k matrix S (column-major, ld k; d: the reciprocals of its
 * diagonal, so that no division sits on the dependency chain): lower or upper triangle;
 * trans: solve S' x = b instead of S x = b. x overwrites b. Each variant runs down columns. */
HEAVY void trsv(const double* S, const double* d, int k, int lower, int trans, double* x) {
    if (!trans) {
        if (lower) {
            LEVEL_LOOP
            for (int j = 0; j < k; ++j) {
                const double* sj = S + (size_t)j * k;
                double xj = x[j] *= d[j];
                COLUMN_UPDATE(x, sj, xj, j + 1, k);
            }
        } else {
            LEVEL_LOOP
            for (int j = k - 1; j >= 0; --j) {
                const double* sj = S + (size_t)j * k;
                double xj = x[j] *= d[j];
                COLUMN_UPDATE(x, sj, xj, 0, j);
            }
        }
    } else if (lower) {  /* S' upper: back substitution with the columns of S */
        LEVEL_LOOP
        for (int i = k - 1; i >= 0; --i) {
            const double* si = S + (size_t)i * k;
            double s = x[i];
            LEVEL_LOOP
            for (int j = i + 1; j < k; ++j) s -= si[j] * x[j];
            x[i] = s * d[i];
        }
    } else {  /* S' lower */
        LEVEL_LOOP
        for (int i = 0; i < k; ++i) {
            const double* si = S + (size_t)i * k;
            double s = x[i];
            LEVEL_LOOP
            for (int j = 0; j < i; ++j) s -= si[j] * x[j];
            x[i] = s * d[i];
        }
    }
}

/* The singular values of S (k x k, destroyed) by one-sided Jacobi; returns the smallest. The
 * fallback of a slow iteration: its loops not unrolled where the includer asks for that. */
static double jacobi_sigma_min(double* S, int k, int* sweeps) {
    int sw;
    for (sw = 0; sw < JACOBI_SWEEPS; ++sw) {
        int rotated = 0;
        for (int p = 0; p < k - 1; ++p)
            for (int q = p + 1; q < k; ++q) {
                double* sp = S + (size_t)p * k;
                double* sq = S + (size_t)q * k;
                double a = 0.0, b = 0.0, g = 0.0;
                for (int i = 0; i < k; ++i) { a += sp[i] * sp[i]; b += sq[i] * sq[i]; g += sp[i] * sq[i]; }
                if (fabs(g) <= 1e-15 * sqrt(a * b)) continue;
                rotated = 1;
                double zeta = (b - a) / (2.0 * g);
                double t = (zeta >= 0 ? 1.0 : -1.0) / (fabs(zeta) + sqrt(1.0 + zeta * zeta));
                double c = 1.0 / sqrt(1.0 + t * t), s = c * t;
                for (int i = 0; i < k; ++i) {
                    double x = sp[i], y = sq[i];
                    sp[i] = c * x - s * y;
                    sq[i] = s * x + c * y;
                }
            }
        if (!rotated) break;
    }
    *sweeps += sw;
    double smin = INFINITY;
    for (int p = 0; p < k; ++p) {
        double a = 0.0;
        for (int i = 0; i < k; ++i) a += S[i + (size_t)p * k] * S[i + (size_t)p * k];
        smin = itascc_fmin(smin, sqrt(a));
    }
    return smin;
}

/* col[j..k) <- column j of L^-1, L lower triangular (k x k, d its diagonal's reciprocals):
 * zero above j (col[0..j) is not written) */
KERNEL void lower_inverse_column(const double* L, const double* d, int k, int j, double* col) {
    LEVEL_LOOP
    for (int i = j; i < k; ++i) col[i] = 0.0;
    col[j] = 1.0;
    LEVEL_LOOP
    for (int c = j; c < k; ++c) {
        const double* sc = L + (size_t)c * k;
        double xc = col[c] *= d[c];
        COLUMN_UPDATE(col, sc, xc, c + 1, k);
    }
}

#ifdef LEVELS_LANES
/* columns j .. j + 3 of L^-1 (j + 3 < k) into X (4 k doubles, interleaved: row i of column
 * j + b at X[4 i + b]), as lower_inverse_column gives each: one pass with four independent
 * chains (a column's substitution is a chain of a multiply and a subtraction a row, so that
 * one column alone runs at the machine's latency, not its throughput), a row's four entries
 * in two lanes of two. Bit for bit lower_inverse_column's: column j + b is zero in rows
 * j .. j + b - 1, where its updates subtract zeros (L finite). */
KERNEL void lower_inverse_column4(const double* L, const double* d, int k, int j, double* X) {
    for (int i = 4 * j; i < 4 * k; ++i) X[i] = 0.0;
    X[4 * j] = X[4 * (j + 1) + 1] = X[4 * (j + 2) + 2] = X[4 * (j + 3) + 3] = 1.0;
    for (int c = j; c < k; ++c) {
        const double* sc = L + (size_t)c * k;
        double* xc = X + 4 * (size_t)c;
        for (int b = 0; b < 4; ++b) xc[b] *= d[c];
#ifdef ITASCC_V2D
        const itascc_v2d d01 = itascc_load2(xc), d23 = itascc_load2(xc + 2);
        for (int i = c + 1; i < k; ++i) {
            const itascc_v2d l = {sc[i], sc[i]};
            double* xi = X + 4 * (size_t)i;
            const itascc_v2d v01 = itascc_load2(xi) - l * d01, v23 = itascc_load2(xi + 2) - l * d23;
            memcpy(xi, &v01, sizeof v01);
            memcpy(xi + 2, &v23, sizeof v23);
        }
#else
        for (int i = c + 1; i < k; ++i)
            for (int b = 0; b < 4; ++b) X[4 * (size_t)i + b] -= sc[i] * xc[b];
#endif
    }
}
#endif

/* sigma_lower_bound of a lower triangular L (k x k, d its diagonal's reciprocals) and, in the
 * same pass, of each diagonal block L_bb (m[b] rows and columns each, in order, covering L):
 * L is block lower triangular, so (L^-1)_bb = L_bb^-1, and the entries of a column of L^-1
 * in its own block are computed by the same operations, in the same order, as that column
 * of L_bb^-1 alone: each block's bound (lbb[b]) is the one sigma_lower_bound below gives L_bb,
 * bit for bit, without the blocks' own O(m^3) passes (on a level of 18 rows above one of 2: 40 %
 * of the work). Returns L's. */
HEAVY double sigma_lower_bounds_blocked(const double* L, const double* d, int k, int nb,
                                        const int* m, double* col, double* lbb) {
    double f = 0.0;
#ifdef LEVELS_LANES
    double X[4 * k + 4];  /* four columns at a time (lower_inverse_column4) */
#endif
    for (int b = 0, start = 0; b < nb; start += m[b++]) {
        const int end = start + m[b];
        double fb = 0.0;
        int j = start;
#ifdef LEVELS_LANES
        for (; j + 3 < end; j += 4) {  /* the columns' sums in the same order as one by one */
            lower_inverse_column4(L, d, k, j, X);
            for (int e = 0; e < 4; ++e) {
                const double* xe = X + e;  /* column j + e, row c at xe[4 c] */
                for (int c = j + e; c < end; ++c) {
                    f += xe[4 * c] * xe[4 * c];
                    fb += xe[4 * c] * xe[4 * c];
                }
                for (int c = end; c < k; ++c) f += xe[4 * c] * xe[4 * c];
            }
        }
#endif
        for (; j < end; ++j) {
            lower_inverse_column(L, d, k, j, col);
            for (int c = j; c < end; ++c) { f += col[c] * col[c]; fb += col[c] * col[c]; }
            for (int c = end; c < k; ++c) f += col[c] * col[c];
        }
        lbb[b] = fb > 0.0 && fb < INFINITY ? 1.0 / sqrt(fb) : 0.0;
    }
    return f > 0.0 && f < INFINITY ? 1.0 / sqrt(f) : 0.0;
}

/* ||S^-1||_F^-1 <= sigma_min(S) (the Frobenius norm bounds the largest singular value of
 * S^-1): a lower bound within sqrt(k) of it, by the k columns of the inverse. */
HEAVY double sigma_lower_bound(const double* S, const double* d, int k, int lower, double* col) {
    double f = 0.0;
#ifdef LEVELS_LANES
    if (lower) {  /* one block: sigma_lower_bounds_blocked's pass, four columns at a time */
        double block;  /* the one block's bound: the same */
        return sigma_lower_bounds_blocked(S, d, k, 1, &k, col, &block);
    }
#endif
    LEVEL_LOOP
    for (int j = 0; j < k; ++j) {  /* column j of S^-1: zero above (lower) or below (upper) j */
        if (lower) {
            lower_inverse_column(S, d, k, j, col);
            LEVEL_LOOP
            for (int c = j; c < k; ++c) f += col[c] * col[c];
        } else {
            LEVEL_LOOP
            for (int i = 0; i <= j; ++i) col[i] = 0.0;
            col[j] = 1.0;
            LEVEL_LOOP
            for (int c = j; c >= 0; --c) {
                const double* sc = S + (size_t)c * k;
                double xc = col[c] *= d[c];
                COLUMN_UPDATE(col, sc, xc, 0, c);
                f += xc * xc;
            }
        }
    }
    return f > 0.0 && f < INFINITY ? 1.0 / sqrt(f) : 0.0;
}

/* The smallest singular value of the triangular S (k x k) and its right singular vector x:
 * inverse iteration on S'S, x <- S^-1 S^-T x, whose Rayleigh quotient ||S^-T x||^2 rises to
 * 1 / sigma_min^2 (so the estimate is an upper bound), from x as given (warm: the last cycle's
 * vector) or a generic start. It stops when the quotient settles to rtol; rtol is tightened
 * to rounding when sigma_min may be below eps (the damping needs it), and a one-sided Jacobi
 * SVD of S takes over when the iteration is slow (close singular values).
 * u, col: k doubles of work; Sc: k x k work. */
HEAVY double sigma_min_of(const double* S, const double* d, int k, int lower, int warm, double eps, double lb,
                           double* x, double* u, double* col, double* Sc, int* iters) {
    if (k == 1) { x[0] = 1.0; return fabs(S[0]); }
    if (k == 2) {  /* in closed form: the inverse iteration crawls where the two are close */
        (void)d; (void)lower; (void)warm; (void)eps; (void)lb; (void)u; (void)col; (void)Sc;
        /* S / c (c its largest entry: the squares below neither overflow nor underflow) */
        const double c = itascc_fmax(itascc_fmax(fabs(S[0]), fabs(S[1])), itascc_fmax(fabs(S[2]), fabs(S[3])));
        if (!(c > 0.0 && c < INFINITY)) { x[0] = 1.0; x[1] = 0.0; return 0.0; }
        const double s0 = S[0] / c, s1 = S[1] / c, s2 = S[2] / c, s3 = S[3] / c;
        const double p = s0 * s0 + s1 * s1, r = s2 * s2 + s3 * s3;
        const double q = s0 * s2 + s1 * s3;  /* (S'S) / c^2 = [p q; q r] */
        const double h = 0.5 * (p - r);
        const double lmax = 0.5 * (p + r) + sqrt(h * h + q * q);
        const double det = fabs(s0 * s3 - s2 * s1);
        const double smin = det / sqrt(lmax);  /* of S / c: lmax >= 1/2 */
        const double lmin = smin * smin;
        /* its eigenvector: (q, lmin - p) or (lmin - r, q), the longer of the two */
        double x0 = q, x1 = lmin - p;
        const double y0 = lmin - r, y1 = q;
        if (y0 * y0 + y1 * y1 > x0 * x0 + x1 * x1) { x0 = y0; x1 = y1; }
        const double nx = sqrt(x0 * x0 + x1 * x1);
        if (nx > 0.0) { x[0] = x0 / nx; x[1] = x1 / nx; }
        else { x[0] = p <= r ? 1.0 : 0.0; x[1] = p <= r ? 0.0 : 1.0; }  /* S'S = p I */
        return smin * c;
    }
    double nx0 = 0.0;
    if (warm) for (int i = 0; i < k; ++i) nx0 += x[i] * x[i];
    if (!(nx0 > 1e-6)) {  /* a start with a component along every direction */
        nx0 = 0.0;
        LEVEL_LOOP
        for (int i = 0; i < k; ++i) { x[i] = 1.0 + 0.5 * (double)((i * 5 + 3) % 7) / 7.0; nx0 += x[i] * x[i]; }
    }
    LEVEL_LOOP
    for (int i = 0; i < k; ++i) x[i] /= sqrt(nx0);
    if (lb < 0.0) lb = sigma_lower_bound(S, d, k, lower, col);  /* lb < 0: not known yet */
    int exact = !(lb >= eps);  /* the damping may depend on it */
    double rtol = exact ? 1e-14 : 1e-8;
    double mu_prev = 0.0;
    LEVEL_LOOP
    for (int it = 1; it <= INV_ITER_MAX; ++it) {
        copy(u, x, k);
        trsv(S, d, k, lower, 1, u);   /* u = S^-T x */
        double mu = 0.0;
        LEVEL_LOOP
        for (int i = 0; i < k; ++i) mu += u[i] * u[i];
        *iters = it;
        if (!(mu < INFINITY)) return 0.0;  /* S singular to rounding */
        if (exact && fabs(mu - mu_prev) <= rtol * mu) return 1.0 / sqrt(mu);
        mu_prev = mu;
        copy(x, u, k);
        trsv(S, d, k, lower, 0, x);   /* x = S^-1 u */
        double nx2 = 0.0;
        LEVEL_LOOP
        for (int i = 0; i < k; ++i) nx2 += x[i] * x[i];
        double nx = sqrt(nx2);
        if (!(nx > 0.0 && nx < INFINITY)) return 0.0;
        LEVEL_LOOP
        for (int i = 0; i < k; ++i) x[i] /= nx;
        if (!exact) {  /* nu = ||M x||^2 / x'Mx (M = (S'S)^-1, x before this step): between mu
                        * and 1 / sigma_min^2; its distance to mu bounds its own error (times
                        * lambda_2 / (lambda_1 - lambda_2) of M), one step before mu settles */
            double nu = nx2 / mu;
            if (nu - mu <= rtol * nu) return 1.0 / sqrt(nu);
        }
    }
    /* slow (sigma_min and the next close together): the singular values themselves, whether
     * the damping depends on sigma_min or only the diagnostic does */
    memcpy(Sc, S, sizeof(double) * k * k);
    return jacobi_sigma_min(Sc, k, iters);
}

/* out (r) = Z' x (x: n), Z n x r with orthonormal columns (identity: out = x) */
KERNEL void z_project(const double* Z, int n, int r, int identity, const double* x, double* out,
                      int* nz) {
    if (identity) { copy(out, x, n); return; }
    int m = 0;  /* x's nonzeros (nz: n ints of work): a posture row has one */
    LEVEL_LOOP
    for (int j = 0; j < n; ++j) if (x[j] != 0.0) nz[m++] = j;
    LEVEL_LOOP
    for (int k = 0; k < r; ++k) {
        const double* zk = Z + (size_t)k * n;
        double g = 0.0;
        LEVEL_LOOP
        for (int t = 0; t < m; ++t) g += zk[nz[t]] * x[nz[t]];
        out[k] = g;
    }
}

/* out (n) = Z t (t: r), or out += Z t with add (identity: Z = I) */
KERNEL void z_expand(const double* Z, int n, int r, int identity, const double* t, double* out,
                     int add) {
    if (!add) for (int j = 0; j < n; ++j) out[j] = 0.0;
    if (identity) { for (int j = 0; j < n; ++j) out[j] += t[j]; return; }
    LEVEL_LOOP
    for (int k = 0; k < r; ++k) {
        const double* zk = Z + (size_t)k * n;
        double tk = t[k];
        if (tk == 0.0) continue;
        axpy(out, zk, tk, n);
    }
}

/* t (r) = G' x (x: m), G' = GT (r x m, column-major) */
KERNEL void gt_times(const double* GT, int r, int m, const double* x, double* t) {
    LEVEL_LOOP
    for (int k = 0; k < r; ++k) t[k] = 0.0;
    LEVEL_LOOP
    for (int i = 0; i < m; ++i) axpy(t, GT + (size_t)i * r, x[i], r);
}

/* out (m) = G t (t: r), G' = GT (r x m, column-major): out_i = (column i of GT) . t */
KERNEL void g_times(const double* GT, int r, int m, const double* t, double* out) {
    LEVEL_LOOP
    for (int i = 0; i < m; ++i) out[i] = dot(GT + (size_t)i * r, t, r);
}

/* The Cholesky factor L (k x k, lower) of the Gram matrix of k vectors of length len, vector
 * i at GT[i * si + t * st] (G G': G's rows, GT's columns, si = r, st = 1; G'G: G's columns,
 * si = 1, st = r), written to out column-major as L (upper: as L', upper triangular), the
 * other triangle zero; gmax: the Gram matrix's largest diagonal. Returns 0 if a pivot is not
 * positive and finite. */
HEAVY int gram_cholesky(const double* GT, int k, int len, int si, int st, int upper,
                         double* out, double* gmax) {
    *gmax = 0.0;
    if (st == 1 && !upper) {  /* G G' into L lower: its rows' dot products, then column j
                               * less its products with the columns before, each in order */
        LEVEL_LOOP
        for (int j = 0; j < k; ++j) {
            double* lj = out + (size_t)j * k;
            const double* gj = GT + (size_t)j * si;
            LEVEL_LOOP
            for (int i = 0; i < j; ++i) lj[i] = 0.0;
            LEVEL_LOOP
            for (int i = j; i < k; ++i) lj[i] = dot(GT + (size_t)i * si, gj, len);
            if (lj[j] > *gmax) *gmax = lj[j];
            LEVEL_LOOP
            for (int t = 0; t < j; ++t)
                axpy(lj + j, out + (size_t)t * k + j, -out[j + (size_t)t * k], k - j);
            const double s = lj[j];
            if (!(s > 0.0 && s < INFINITY)) return 0;
            lj[j] = sqrt(s);
            LEVEL_LOOP
            for (int i = j + 1; i < k; ++i) lj[i] /= lj[j];
        }
        return 1;
    }
#define L_(i, j) out[upper ? (j) + (size_t)(i) * k : (i) + (size_t)(j) * k]
    LEVEL_LOOP
    for (int j = 0; j < k; ++j) {  /* column by column */
        const double* gj = GT + (size_t)j * si;
        LEVEL_LOOP
        for (int i = j; i < k; ++i) {
            const double* gi = GT + (size_t)i * si;
            double s = 0.0;
            LEVEL_LOOP
            for (int t = 0; t < len; ++t) s += gi[(size_t)t * st] * gj[(size_t)t * st];
            if (i == j) *gmax = itascc_fmax(*gmax, s);
            LEVEL_LOOP
            for (int t = 0; t < j; ++t) s -= L_(i, t) * L_(j, t);
            if (i == j) {
                if (!(s > 0.0 && s < INFINITY)) return 0;
                L_(j, j) = sqrt(s);
            } else {
                L_(i, j) = s / L_(j, j);
            }
        }
        LEVEL_LOOP
        for (int i = 0; i < j; ++i) L_(i, j) = 0.0;
    }
#undef L_
    return 1;
}

/* The Gram paths' rank test, the QR's: sigma_min's lower bound lb above RANK_RTOL times
 * max(G's largest row norm, 1) (gmax: its square; the QR runs on G'), where the pivoted QR
 * would find full rank. Without
 * its absolute floor a level whose rows the levels above already span, projected to rounding
 * noise, passed the relative tests with eps 0 and was solved as full rank (a command of 1e15). */
KERNEL int gram_rank_full(double lb, double gmax) {
    return lb > RANK_RTOL * itascc_fmax(sqrt(gmax), 1.0);
}

/* sigma_min of a level solved through the Gram matrix G G' = L L' of its rows and those of
 * the levels before it (G: mall x r, GT = G' in ws, the level's rows o..o+m; dinv: the
 * reciprocals of L's diagonal; Lk, dk: L's diagonal block of the level, its triangle, and
 * their reciprocals; lb: the lower bound on its sigma_min): the inverse iteration on Lk,
 * warm from wl (n, in joint coordinates: x1 = block o of L^-1 G Z' wl) and written back
 * there (wl <- Z G' L^-T [0; x1; 0]; wl NULL: a cold start, nothing kept). One level alone
 * (o = 0, m = mall, Lk = L) is gram_level's. y: mall doubles of work (unused when m = mall),
 * x1: 2 m, Sc: m x m; ws->t and ws->bt are used too. */
HEAVY double gram_sigma_min(itascc_level_work* ws, const double* Z, int n, int r, int z_identity,
                             int mall, const double* L, const double* dinv, int o, int m,
                             const double* Lk, const double* dk, double eps, double lb,
                             double* wl, double* y, double* x1, double* Sc, int* iters) {
    const double* GT = ws->GT;
    double* u1 = x1 + m;
    double* t = ws->t;
    double* yy = m == mall ? x1 : y;  /* L^-1 G Z' wl, of which x1 is block o */
    int have = 0;
    if (wl != NULL) {
        have = holds_vector(wl, n);
        if (have) {
            z_project(Z, n, r, z_identity, wl, t, ws->nz);
            g_times(GT, r, mall, t, yy);
            trsv(L, dinv, mall, 1, 0, yy);
            if (yy != x1) copy(x1, yy + o, m);
        }
    }
    double smin = sigma_min_of(Lk, dk, m, 1, have, eps, lb, x1, u1, ws->bt, Sc, iters);
    if (wl != NULL) {
        if (yy != x1) {
            for (int i = 0; i < mall; ++i) yy[i] = 0.0;
            copy(yy + o, x1, m);
        }
        trsv(L, dinv, mall, 1, 1, yy);
        gt_times(GT, r, mall, yy, t);
        z_expand(Z, n, r, z_identity, t, wl, 0);
    }
    return smin;
}

/* The common level: G (m x r, m <= r; GT = G' as itascc_solve_levels builds it) of full row
 * rank and well conditioned, with no null space needed after it (m == r, or the last level).
 * Then G G' = L L' (Cholesky, L lower m x m) gives what the pivoted QR would, for less: the
 * singular values of L are those of G (G = L Q1', Q1 = G' L^-T with orthonormal columns), so
 * sigma_min is the same inverse iteration on L, and the solution is x' += Z G' L^-T L^-1 bt
 * (the least-norm one, in G's row space). Taken only when the lower bound on sigma_min is at
 * least eps, where no damping applies, and at least GRAM_RTOL times G's largest row norm (the
 * Gram matrix squares the condition); otherwise (near a singularity, rank deficient) it returns 0
 * having changed nothing but work, and the QR path solves the level exactly as before. */
KERNEL int gram_level(itascc_level_work* ws, const double* Z, int n, int r, int z_identity,
                      int m, double eps, double* wl, double* xs, itascc_level_diag* d) {
    const double* GT = ws->GT;
    double* L = ws->S;
    double gmax;  /* G G' = L L': its largest diagonal is G's largest row norm squared */
    if (!gram_cholesky(GT, m, r, r, 1, 0, L, &gmax)) return 0;
    double* dinv = ws->tau;
    LEVEL_LOOP
    for (int i = 0; i < m; ++i) dinv[i] = 1.0 / L[i + (size_t)i * m];
    double* c = ws->v + m;  /* bt, kept: sigma_min_of works in ws->bt */
    copy(c, ws->bt, m);
    double lb = sigma_lower_bound(L, dinv, m, 1, ws->v);
    if (!(lb >= eps) || !(lb >= GRAM_RTOL * sqrt(gmax)) || !gram_rank_full(lb, gmax)) return 0;
    d->iterations = 0;
    double smin = gram_sigma_min(ws, Z, n, r, z_identity, m, L, dinv, 0, m, L, dinv, eps, lb, wl,
                                 NULL, ws->xs + 2 * n, ws->Sc, &d->iterations);
    double* t = ws->t;
    trsv(L, dinv, m, 1, 0, c);  /* c = L^-T L^-1 bt */
    trsv(L, dinv, m, 1, 1, c);
    gt_times(GT, r, m, c, t);
    z_expand(Z, n, r, z_identity, t, xs, 1);
    d->rank = m;
    d->sigma_min = smin;
    d->damping = 0.0;
    return 1;
}
/* Lk (m x m) and dk <- the diagonal block rows and columns o..o+m of L (mall x mall) and
 * of dinv, its diagonal's reciprocals */
KERNEL void diagonal_block(const double* L, const double* dinv, int mall, int o, int m,
                           double* Lk, double* dk) {
    for (int j = 0; j < m; ++j)
        memcpy(Lk + (size_t)j * m, L + o + (size_t)(o + j) * mall, sizeof(double) * (size_t)m);
    memcpy(dk, dinv + o, sizeof(double) * (size_t)m);
}

/* the first row of stacked level k: the rows of the levels before it (lm: rows per level) */
KERNEL int fixed_offset(const int* lm, int k) {
    int o = 0;
    for (int i = 0; i < k; ++i) o += lm[i];
    return o;
}

/* levels_met_exactly's parts for a posture whose M is not uniform (levels.c, at run-time
 * sizes for every includer: rarer than the uniform posture, and larger code than is worth
 * unrolling): the Cholesky LK LK' = G M^-1 G' (GT: G' n x mup in ws; dkk: the reciprocals
 * of its diagonal; its conditioning tested as gram_level's), and the posture's sigma_min
 * with its vector in wl2 (NULL: none). Each returns 0 where levels_met_exactly gives up. */
int itascc_exact_weighted_gram(itascc_level_work* ws, int n, int mup, const double* Md,
                               double* LK, double* dkk);
int itascc_exact_posture_sigma(itascc_level_work* ws, int n, int mup, const double* Md,
                               const double* LK, const double* dkk, double eps, double* wl2,
                               double* smin2, int* iters2);

/* The levels met exactly: every level with rows but a last joint-space one (a posture) of
 * full row rank in the null space of the ones above and well conditioned there, together at
 * most n rows. Then each of them is met exactly, and the hierarchy is the constrained least
 * squares of the posture, min ||G2 x - bt2|| s.t. G x = bt (G: the levels above it stacked),
 * by its KKT system
 *     x = p + M^-1 G' lambda,   (G M^-1 G') lambda = bt - G p,   p = M^-1 G2' bt2,
 * where the posture's rows each have one nonzero, so that M = G2'G2 is diagonal; it must be
 * positive on every joint with sqrt(min M) >= eps (no damping: G2 Z's singular values, Z the
 * null space of G, lie in [d_min, d_max]). Without such a posture the last level is stacked
 * too and x = G' (G G')^-1 bt, the least-norm solution meeting them all. One Cholesky
 * G G' = L L' (and G M^-1 G''s unless M is a multiple of I), no QR and no null space.
 * L is block lower triangular by levels, and its diagonal block L_kk is the Cholesky factor
 * of (G_k Z_k)(G_k Z_k)', level k's Gram matrix in the null space Z_k of the levels above it
 * (the Schur complement): its sigma_min, rank and damping test are gram_level's on L_kk, the
 * right singular vector in joint coordinates Q_k v = G' L^-T [0; v; 0] (Q' = L^-1 G has
 * orthonormal rows, Q_k' its block k). The posture's sigma_min is d when M = d^2 I, else the
 * inverse iteration of (Z'MZ)^-1 through the same KKT solve, warm from the last cycle's
 * vector, and where that is slow (its two smallest close) the singular values of M^1/2 N, N
 * a basis of the null space, with gram_level_tall's Jacobi fallback. The positivity of M
 * (NaN excluded), its spread (at most 1e8) and G M^-1 G''s conditioning are tested too.
 * Writes qdot and the levels' diagnostics (diag zeroed by the caller) and returns 1;
 * returns 0 where any condition fails, having changed nothing but work, xs, qdot and diag
 * (the caller zeroes them again; past the solution, in a failure that cannot happen with
 * M positive, also the stacked levels' warm vectors, their singular vectors): the general
 * path solves the levels then. Two or more levels with rows; the first level square with a
 * posture after it is gram_level's (nothing left for the posture) and not taken here: the
 * caller has counted each level's rows into perm (nlev ints), found `last`, the last level
 * with rows, and checked that two levels have rows and the first fewer than n.
 * Work: xs[0..4n), as[0..n) (isq at as + n is read), t, v, bt, tau, GT, S, Sc, T (the
 * posture rows' joints while G is built), Z, Zn, perm (nlev ints), nz (3 ints a level).
 * lm_fix (nup_fix levels, mup_fix rows in all) and post_fix, where nup_fix > 0: the shape
 * the caller compiled the kernel for (constants, so that every size below is the
 * compiler's: levels_exact_nominal.c; mup_fix is lm_fix's sum, passed as a literal: derived
 * here from lm_fix, gcc knew it too late to specialise the HEAVY kernels to it, 5 % more
 * instructions on two_arm_carry's two stacked levels); any other shape returns -1, having
 * changed no more than work (xs and T: the posture's test).
 * nup_fix 0: any shape. */
KERNEL int levels_met_exactly(itascc_level_work* ws, const double* A, int lda, int rows, int n,
                              const double* b, const int* lev, const double* w, int nlev,
                              const double* isq, double eps, double* xs, double* qdot,
                              double* warm, itascc_level_diag* diag, int last,
                              const int* lm_fix, int nup_fix, int mup_fix, int post_fix) {
    if (n < 3) return 0;  /* post needs 3 doubles a row */
    int* cnt = ws->perm;  /* rows per level (the caller's), then each level's next place in G */
    if (nup_fix > 0) {  /* the kernel at fixed sizes: the rows per level it was compiled for
                         * (the last one the posture, if it has one, tested below), else -1 */
        int k = 0;
        for (int l = 0; l < nlev; ++l) {
            if (cnt[l] == 0 || (post_fix && l == last)) continue;
            if (k >= nup_fix || cnt[l] != lm_fix[k]) return -1;
            ++k;
        }
        if (k != nup_fix) return -1;
    }
    /* the last level a posture: each row on one joint at most (its joint kept in T), every
     * joint on one of them (else it is stacked as any other level) */
    int posture = 1, mpost = 0;
    double* pj = ws->T;
    double* Md = xs + n;  /* M's diagonal (n); first, the joints the last level covers */
    LEVEL_LOOP
    for (int j = 0; j < n; ++j) Md[j] = 0.0;
    for (int i = 0; i < rows && posture; ++i) {
        if (lev[i] != last || !(w[i] > 0.0)) continue;
        int nnz = 0, jn = -1;
        LEVEL_LOOP
        for (int j = 0; j < n; ++j)
            if (A[i + (size_t)j * lda] != 0.0) { ++nnz; jn = j; }
        posture = nnz <= 1;
        pj[mpost++] = (double)jn;
        if (jn >= 0) Md[jn] = 1.0;
    }
    LEVEL_LOOP
    for (int j = 0; j < n; ++j) posture &= Md[j] > 0.0;
    double* g = Md + n;   /* G2' bt2 (n), then p */
    double* x = g + n;    /* the solution (n) */
    double mmin = 1.0, mmax = 1.0;
    if (posture) {
        LEVEL_LOOP
        for (int j = 0; j < n; ++j) { Md[j] = 0.0; g[j] = 0.0; }
    }
    /* the stacked levels' places: level by level, each level's rows in their order */
    int* lv = ws->nz;      /* per stacked level: its level, first row in G, rows */
    int* lo = lv + n;
    int* lm = lo + n;
    if (nup_fix > 0) {  /* the kernel at fixed sizes: this shape, or -1 before any change */
        if (posture != post_fix) return -1;
        posture = post_fix;  /* from here on the sizes are the compiler's constants */
    }
    int nup = 0, mup = 0;
    for (int l = 0; l < nlev; ++l) {
        if (cnt[l] == 0 || (posture && l == last)) continue;
        if (mup + cnt[l] > n) return 0;  /* more rows than joints: not all met exactly */
        lv[nup] = l; lo[nup] = mup; lm[nup] = cnt[l];
        mup += cnt[l];
        cnt[l] = lo[nup++];
    }
    if (nup_fix > 0) { nup = nup_fix; mup = mup_fix; }
#define LO_(k) (nup_fix > 0 ? fixed_offset(lm_fix, k) : lo[k])
#define LM_(k) (nup_fix > 0 ? lm_fix[k] : lm[k])
    if (posture && mup >= n) return 0;  /* nothing left for the posture: gram_level's case */
    double* GT = ws->GT;                 /* G' (n x mup) */
    double* post = GT + (size_t)mup * n; /* per posture row: its joint, scaled entry, sqrt(w) b */
    double* bt = ws->bt;                 /* bt (mup) */
    mpost = 0;
    for (int i = 0; i < rows; ++i) {
        if (!(lev[i] >= 0 && lev[i] < nlev && w[i] > 0.0)) continue;
        const double sw = sqrt(w[i]);
        if (!(posture && lev[i] == last)) {
            const int at = cnt[lev[i]]++;
            double* gi = GT + (size_t)at * n;
            LEVEL_LOOP
            for (int j = 0; j < n; ++j) gi[j] = sw * A[i + (size_t)j * lda] * isq[j];
            bt[at] = sw * b[i];
            continue;
        }
        double* pk = post + 3 * (size_t)mpost;
        const int jn = (int)pj[mpost++];
        pk[0] = (double)jn;
        pk[1] = jn >= 0 ? sw * A[i + (size_t)jn * lda] * isq[jn] : 0.0;
        pk[2] = sw * b[i];
        if (jn < 0) continue;
        Md[jn] += pk[1] * pk[1];
        g[jn] += pk[1] * pk[2];
    }
    if (posture) {
        mmin = Md[0]; mmax = Md[0];
        int finite = 1;
        LEVEL_LOOP
        for (int j = 0; j < n; ++j) {
            mmin = Md[j] < mmin ? Md[j] : mmin;
            mmax = Md[j] > mmax ? Md[j] : mmax;
            finite &= Md[j] < INFINITY;  /* false for NaN too */
        }
        if (!finite || !(mmin > 0.0) || !(sqrt(mmin) >= eps)
            || !(mmin >= GRAM_RTOL * GRAM_RTOL * mmax) || !gram_rank_full(sqrt(mmin), mmax))
            return 0;
    }
    const int uniform = mmin == mmax;
    /* G G' = L L'; with several levels, L's own lower bound (their coupling's conditioning) */
    double* L = ws->S;
    double gmax;
    if (!gram_cholesky(GT, mup, n, n, 1, 0, L, &gmax)) return 0;
    double* dinv = ws->tau;
    for (int i = 0; i < mup; ++i) dinv[i] = 1.0 / L[i + (size_t)i * mup];
    if (nup > 1) {  /* and each level's block's bound, into xs[k] (where the loop keeps it) */
        const double lb = sigma_lower_bounds_blocked(L, dinv, mup, nup,
                                                     nup_fix > 0 ? lm_fix : lm, ws->v, xs);
        if (!(lb >= GRAM_RTOL * sqrt(gmax)) || !gram_rank_full(lb, gmax)) return 0;
    }
    /* each level's block L_kk: gram_level's tests (lower bound in xs[k], kept for sigma_min) */
    double* Lk = nup > 1 ? ws->T : L;  /* one level: its block is L */
    double* dk = nup > 1 ? ws->Z + 2 * n : dinv;
    LEVEL_LOOP
    for (int k = 0; k < nup; ++k) {
        const int o = LO_(k), m = LM_(k);
        double bmax = gmax;
        if (nup > 1) {  /* the block's Gram matrix L_kk L_kk': its largest diagonal */
            diagonal_block(L, dinv, mup, o, m, Lk, dk);
            bmax = 0.0;
            for (int i = 0; i < m; ++i) {
                double s2 = 0.0;
                for (int j = 0; j <= i; ++j) s2 += Lk[i + (size_t)j * m] * Lk[i + (size_t)j * m];
                bmax = s2 > bmax ? s2 : bmax;
            }
        }
        const double lb = nup > 1 ? xs[k] : sigma_lower_bound(Lk, dk, m, 1, ws->v);
        if (!(lb >= eps) || !(lb >= GRAM_RTOL * sqrt(bmax)) || !gram_rank_full(lb, bmax))
            return 0;
        xs[k] = lb;
    }
    /* K = G M^-1 G' = LK LK' (uniform M = c I: K = L L' / c, and c cancels from x) */
    double* LK = L;
    double* dkk = dinv;
    if (!uniform) {
        LK = ws->Sc;
        dkk = ws->tau + mup;
        if (!itascc_exact_weighted_gram(ws, n, mup, Md, LK, dkk)) return 0;
    }
    /* lambda' = K^-1 (bt - G p), p = M^-1 G2' bt2 (0 without a posture); x = p + M^-1 G' lambda' */
    if (posture) {
        LEVEL_LOOP
        for (int j = 0; j < n; ++j) g[j] /= Md[j];
    } else {
        LEVEL_LOOP
        for (int j = 0; j < n; ++j) g[j] = 0.0;
    }
    double* lam = ws->v;  /* mup */
    g_times(GT, n, mup, g, lam);
    for (int i = 0; i < mup; ++i) lam[i] = bt[i] - lam[i];
    trsv(LK, dkk, mup, 1, 0, lam);
    trsv(LK, dkk, mup, 1, 1, lam);
    gt_times(GT, n, mup, lam, x);  /* G' lambda' */
    if (uniform) {  /* K = L L' = c G M^-1 G': x = p + G' (G G')^-1 (bt - G p) */
        LEVEL_LOOP
        for (int j = 0; j < n; ++j) x[j] += g[j];
    } else {
        LEVEL_LOOP
        for (int j = 0; j < n; ++j) x[j] = g[j] + x[j] / Md[j];
    }
    /* the residuals, sqrt(sum w e^2) with e = A qdot - b: sqrt(w) e = g_i x - sqrt(w) b */
    double* e1 = ws->v + mup;  /* mup */
    g_times(GT, n, mup, x, e1);
    LEVEL_LOOP
    for (int k = 0; k < nup; ++k) {
        double r2 = 0.0;
        for (int i = LO_(k); i < LO_(k) + LM_(k); ++i) r2 += (e1[i] - bt[i]) * (e1[i] - bt[i]);
        diag[lv[k]].residual = sqrt(r2);
    }
    if (posture) {
        double r2 = 0.0;
        for (int k = 0; k < mpost; ++k) {
            const double* pk = post + 3 * (size_t)k;
            const int jn = (int)pk[0];
            const double s = (jn >= 0 ? pk[1] * x[jn] : 0.0) - pk[2];
            r2 += s * s;
        }
        diag[last].residual = sqrt(r2);
    }
    LEVEL_LOOP
    for (int j = 0; j < n; ++j) qdot[j] = x[j] * isq[j];
    /* each stacked level's sigma_min on L_kk, warm from and back to Q_k' and Q_k (above) */
    LEVEL_LOOP
    for (int k = 0; k < nup; ++k) {
        const int o = LO_(k), m = LM_(k);
        itascc_level_diag* d = &diag[lv[k]];
        if (nup > 1) diagonal_block(L, dinv, mup, o, m, Lk, dk);  /* T held GK since */
        d->iterations = 0;
        d->sigma_min = gram_sigma_min(ws, NULL, n, n, 1, mup, L, dinv, o, m, Lk, dk, eps, xs[k],
                                      warm != NULL ? warm + (size_t)lv[k] * n : NULL, ws->v,
                                      ws->Z, ws->Zn, &d->iterations);
        d->rows = m; d->rank = m; d->damping = 0.0;
    }
    /* the posture's sigma_min: d, or the inverse iteration of (Z'MZ)^-1, applied as
     * y = M^-1 v - M^-1 G' K^-1 G M^-1 v (it maps onto the null space of G) */
    double smin2 = sqrt(mmin);
    int iters2 = 0;
    double* wl2 = warm != NULL && posture ? warm + (size_t)last * n : NULL;
    if (posture && !uniform) {
        if (!itascc_exact_posture_sigma(ws, n, mup, Md, LK, dkk, eps, wl2, &smin2, &iters2))
            return 0;
    } else if (wl2 != NULL) {  /* every vector of the null space is one: none kept */
        LEVEL_LOOP
        for (int j = 0; j < n; ++j) wl2[j] = 0.0;
    }
    if (posture) {
        itascc_level_diag* d2 = &diag[last];
        d2->rows = mpost; d2->rank = n - mup; d2->sigma_min = smin2; d2->iterations = iters2;
    }
    return 1;
#undef LO_
#undef LM_
}
#endif
