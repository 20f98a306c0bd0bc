/* The kernels of the levels' solver (levels.c): small dense triangular and Gram-matrix
 * operations, and gram_level, the common well-conditioned level. Included by levels.c at any
 * size, and by levels_fixed.c with gram_level's sizes fixed to the task's largest block and
 * LEVEL_LOOP asking the compiler to unroll every loop (at 6 or 7 joints, the loop control of
 * these short loops costs more than their arithmetic). Not a public header. */
#ifndef ITASCC_LEVELS_KERNELS_H
#define ITASCC_LEVELS_KERNELS_H
#include <math.h>
#include <string.h>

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

/* y[0..n) = x[0..n): the vectors here have a few entries, where a loop beats a libc call */
KERNEL void copy(double* y, const double* x, int n) {
    LEVEL_LOOP
    for (int i = 0; i < n; ++i) y[i] = x[i];
}

/* Triangular solves with the k x k matrix S (column-major, ld k; d: the reciprocals of its
 * diagonal, so that no division sits on the dependency chain): lower or upper triangle;
 * trans: solve S' x = b instead of S x = b. x overwrites b. Each variant runs down columns. */
KERNEL void trsv(const double* S, const double* d, int k, int lower, int trans, double* x) {
    if (!trans) {
        if (lower) {
            LEVEL_LOOP
            for (int j = 0; j < k; ++j) {
                const double* sj = S + (size_t)j * k;
                double xj = x[j] *= d[j];
                LEVEL_LOOP
                for (int i = j + 1; i < k; ++i) x[i] -= sj[i] * xj;
            }
        } else {
            LEVEL_LOOP
            for (int j = k - 1; j >= 0; --j) {
                const double* sj = S + (size_t)j * k;
                double xj = x[j] *= d[j];
                LEVEL_LOOP
                for (int i = 0; i < j; ++i) x[i] -= sj[i] * xj;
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

/* The singular values of S (k x k, destroyed) by one-sided Jacobi; returns the smallest. */
static double jacobi_sigma_min(double* S, int k, int* sweeps) {
    int sw;
    LEVEL_LOOP
    for (sw = 0; sw < JACOBI_SWEEPS; ++sw) {
        int rotated = 0;
        LEVEL_LOOP
        for (int p = 0; p < k - 1; ++p)
            LEVEL_LOOP
            for (int q = p + 1; q < k; ++q) {
                double* sp = S + (size_t)p * k;
                double* sq = S + (size_t)q * k;
                double a = 0.0, b = 0.0, g = 0.0;
                LEVEL_LOOP
                for (int i = 0; i < k; ++i) { a += sp[i] * sp[i]; b += sq[i] * sq[i]; g += sp[i] * sq[i]; }
                if (fabs(g) <= 1e-15 * sqrt(a * b)) continue;
                rotated = 1;
                double zeta = (b - a) / (2.0 * g);
                double t = (zeta >= 0 ? 1.0 : -1.0) / (fabs(zeta) + sqrt(1.0 + zeta * zeta));
                double c = 1.0 / sqrt(1.0 + t * t), s = c * t;
                LEVEL_LOOP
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
    LEVEL_LOOP
    for (int p = 0; p < k; ++p) {
        double a = 0.0;
        LEVEL_LOOP
        for (int i = 0; i < k; ++i) a += S[i + (size_t)p * k] * S[i + (size_t)p * k];
        smin = fmin(smin, sqrt(a));
    }
    return smin;
}

/* ||S^-1||_F^-1 <= sigma_min(S) (the Frobenius norm bounds the largest singular value of
 * S^-1): a lower bound within sqrt(k) of it, by the k columns of the inverse. */
KERNEL double sigma_lower_bound(const double* S, const double* d, int k, int lower, double* col) {
    double f = 0.0;
    LEVEL_LOOP
    for (int j = 0; j < k; ++j) {  /* column j of S^-1: zero above (lower) or below (upper) j */
        if (lower) {
            LEVEL_LOOP
            for (int i = j; i < k; ++i) col[i] = 0.0;
            col[j] = 1.0;
            LEVEL_LOOP
            for (int c = j; c < k; ++c) {
                const double* sc = S + (size_t)c * k;
                double xc = col[c] *= d[c];
                LEVEL_LOOP
                for (int i = c + 1; i < k; ++i) col[i] -= sc[i] * xc;
                f += xc * xc;
            }
        } else {
            LEVEL_LOOP
            for (int i = 0; i <= j; ++i) col[i] = 0.0;
            col[j] = 1.0;
            LEVEL_LOOP
            for (int c = j; c >= 0; --c) {
                const double* sc = S + (size_t)c * k;
                double xc = col[c] *= d[c];
                LEVEL_LOOP
                for (int i = 0; i < c; ++i) col[i] -= sc[i] * xc;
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
KERNEL double sigma_min_of(const double* S, const double* d, int k, int lower, int warm, double eps, double lb,
                           double* x, double* u, double* col, double* Sc, int* iters) {
    if (k == 1) { x[0] = 1.0; return fabs(S[0]); }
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
        INNER_LOOP
        for (int j = 0; j < n; ++j) out[j] += zk[j] * tk;
    }
}

/* t (r) = G' x (x: m), G' = GT (r x m, column-major) */
KERNEL void gt_times(const double* GT, int r, int m, const double* x, double* t) {
    LEVEL_LOOP
    for (int k = 0; k < r; ++k) t[k] = 0.0;
    LEVEL_LOOP
    for (int i = 0; i < m; ++i) {
        const double* gi = GT + (size_t)i * r;
        LEVEL_LOOP
        for (int k = 0; k < r; ++k) t[k] += gi[k] * x[i];
    }
}

/* The Cholesky factor L (k x k, lower) of the Gram matrix of k vectors of length len, vector
 * i at GT[i * si + t * st] (G G': G's rows, GT's columns, si = r, st = 1; G'G: G's columns,
 * si = 1, st = r), written to out column-major as L (upper: as L', upper triangular), the
 * other triangle zero; gmax: the Gram matrix's largest diagonal. Returns 0 if a pivot is not
 * positive and finite. */
KERNEL int gram_cholesky(const double* GT, int k, int len, int si, int st, int upper,
                         double* out, double* gmax) {
#define L_(i, j) out[upper ? (j) + (size_t)(i) * k : (i) + (size_t)(j) * k]
    *gmax = 0.0;
    LEVEL_LOOP
    for (int j = 0; j < k; ++j) {  /* column by column */
        const double* gj = GT + (size_t)j * si;
        LEVEL_LOOP
        for (int i = j; i < k; ++i) {
            const double* gi = GT + (size_t)i * si;
            double s = 0.0;
            LEVEL_LOOP
            for (int t = 0; t < len; ++t) s += gi[(size_t)t * st] * gj[(size_t)t * st];
            if (i == j) *gmax = fmax(*gmax, s);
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
    return lb > RANK_RTOL * fmax(sqrt(gmax), 1.0);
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
    double* x1 = ws->xs + 2 * n;
    double* u1 = x1 + n;
    double* t = ws->t;
    int have = 0;
    if (wl != NULL) {  /* x1 = Q1' Z' warm = L^-1 G (Z' warm) */
        double nw = 0.0;
        LEVEL_LOOP
        for (int j = 0; j < n; ++j) nw += wl[j] * wl[j];
        have = nw > 0.5;
        if (have) {
            z_project(Z, n, r, z_identity, wl, t, ws->nz);
            LEVEL_LOOP
            for (int i = 0; i < m; ++i) {
                const double* gi = GT + (size_t)i * r;
                double s = 0.0;
                LEVEL_LOOP
                for (int k = 0; k < r; ++k) s += gi[k] * t[k];
                x1[i] = s;
            }
            trsv(L, dinv, m, 1, 0, x1);
        }
    }
    d->iterations = 0;
    double smin = sigma_min_of(L, dinv, m, 1, have, eps, lb, x1, u1, ws->bt, ws->Sc,
                               &d->iterations);
    if (wl != NULL) {  /* warm <- Z Q1 x1 = Z G' L^-T x1 */
        trsv(L, dinv, m, 1, 1, x1);
        gt_times(GT, r, m, x1, t);
        z_expand(Z, n, r, z_identity, t, wl, 0);
    }
    trsv(L, dinv, m, 1, 0, c);  /* c = L^-T L^-1 bt */
    trsv(L, dinv, m, 1, 1, c);
    gt_times(GT, r, m, c, t);
    z_expand(Z, n, r, z_identity, t, xs, 1);
    d->rank = m;
    d->sigma_min = smin;
    d->damping = 0.0;
    return 1;
}
#endif
