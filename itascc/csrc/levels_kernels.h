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

/* out (m) = G t (t: r), G' = GT (r x m, column-major): out_i = (column i of GT) . t */
KERNEL void g_times(const double* GT, int r, int m, const double* t, double* out) {
    LEVEL_LOOP
    for (int i = 0; i < m; ++i) {
        const double* gi = GT + (size_t)i * r;
        double s = 0.0;
        LEVEL_LOOP
        for (int k = 0; k < r; ++k) s += gi[k] * t[k];
        out[i] = s;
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

/* sigma_min of a level solved through its Gram matrix G G' = L L' (G: m x r, GT = G' in ws;
 * dinv: the reciprocals of L's diagonal; lb: the lower bound on sigma_min): the inverse
 * iteration on L, warm from wl (n, in joint coordinates: x1 = Q1' Z' wl = L^-1 G Z' wl) and
 * written back there (wl <- Z Q1 x1 = Z G' L^-T x1; wl NULL: a cold start, nothing kept).
 * x1: 2 m doubles of work, Sc: m x m; ws->t and ws->bt are used too. */
KERNEL double gram_sigma_min(itascc_level_work* ws, const double* Z, int n, int r, int z_identity,
                             int m, const double* L, const double* dinv, double eps, double lb,
                             double* wl, double* x1, double* Sc, int* iters) {
    const double* GT = ws->GT;
    double* u1 = x1 + m;
    double* t = ws->t;
    int have = 0;
    if (wl != NULL) {
        double nw = 0.0;
        LEVEL_LOOP
        for (int j = 0; j < n; ++j) nw += wl[j] * wl[j];
        have = nw > 0.5;
        if (have) {
            z_project(Z, n, r, z_identity, wl, t, ws->nz);
            g_times(GT, r, m, t, x1);
            trsv(L, dinv, m, 1, 0, x1);
        }
    }
    double smin = sigma_min_of(L, dinv, m, 1, have, eps, lb, x1, u1, ws->bt, Sc, iters);
    if (wl != NULL) {
        trsv(L, dinv, m, 1, 1, x1);
        gt_times(GT, r, m, x1, t);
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
    double smin = gram_sigma_min(ws, Z, n, r, z_identity, m, L, dinv, eps, lb, wl, ws->xs + 2 * n,
                                 ws->Sc, &d->iterations);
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
/* Two levels with rows, the last of them a joint-space level (a posture): every row of it has
 * one nonzero, so that its Gram matrix M = G2'G2 is diagonal, positive on every joint, and
 * its smallest root d_min at least eps (no damping: G2 Z's singular values, Z the null space
 * of the first level, lie in [d_min, d_max]); the first level wide (m1 < n) and well
 * conditioned as gram_level takes it. Then the exact hierarchy is the constrained least
 * squares  min ||G2 x - bt2||  s.t.  G1 x = bt1, by its KKT system
 *     x = p + M^-1 G1' lambda,   (G1 M^-1 G1') lambda = bt1 - G1 p,   p = M^-1 G2' bt2,
 * one m1 x m1 Cholesky (G1 G1''s when M is a multiple of I, as a uniform posture's is), no
 * QR and no null space: the levels of a task and its posture, the common case, without the
 * reflectors. The first level's sigma_min is gram_level's; the second's, the smallest
 * singular value of G2 on the null space, is d when M = d^2 I, else the inverse iteration of
 * (Z'MZ)^-1 by the same KKT solve, warm from the last cycle's vector. Writes qdot and every
 * level's diagnostics (diag zeroed by the caller) and returns 1; returns 0 where any
 * condition fails, having changed nothing but work: the general path solves the levels then.
 * Work: xs + n .. 4n, as[0..n) (isq at as + n is read), t, v, bt, tau, GT, S, Sc, T, Z, Zn. */
KERNEL int two_level_diagonal(itascc_level_work* ws, const double* A, int lda, int rows, int n,
                              const double* b, const int* lev, const double* w, int nlev,
                              const double* isq, double eps, double* xs, double* qdot,
                              double* warm, itascc_level_diag* diag) {
    if (n < 3) return 0;  /* the posture's record below needs 3 doubles per row in GT's rest */
    int l1 = nlev, l2 = -1, m1 = 0, m2 = 0;  /* the first and last levels with rows */
    for (int i = 0; i < rows; ++i)
        if (lev[i] >= 0 && lev[i] < nlev && w[i] > 0.0) {
            l1 = lev[i] < l1 ? lev[i] : l1;
            l2 = lev[i] > l2 ? lev[i] : l2;
        }
    for (int i = 0; i < rows; ++i) {
        if (!(lev[i] >= 0 && lev[i] < nlev && w[i] > 0.0)) continue;
        if (lev[i] == l1) ++m1;
        else if (lev[i] == l2) ++m2;
        else return 0;  /* a third level */
    }
    if (m2 == 0 || m1 >= n) return 0;
    double* GT = ws->GT;              /* G1' (n x m1) */
    double* post = GT + (size_t)m1 * n;  /* per posture row: its joint, scaled entry, sqrt(w) b */
    double* bt = ws->bt;              /* bt1 (m1) */
    double* Md = xs + n;              /* M's diagonal (n) */
    double* g = Md + n;               /* G2' bt2 (n), then p */
    double* x = g + n;                /* the solution (n) */
    LEVEL_LOOP
    for (int j = 0; j < n; ++j) { Md[j] = 0.0; g[j] = 0.0; }
    int i1 = 0, i2 = 0;
    for (int i = 0; i < rows; ++i) {
        if (!(lev[i] >= 0 && lev[i] < nlev && w[i] > 0.0)) continue;
        const double sw = sqrt(w[i]);
        if (lev[i] == l1) {
            double* gi = GT + (size_t)i1 * n;
            LEVEL_LOOP
            for (int j = 0; j < n; ++j) gi[j] = sw * A[i + (size_t)j * lda] * isq[j];
            bt[i1++] = sw * b[i];
            continue;
        }
        int jn = -1, nnz = 0;
        LEVEL_LOOP
        for (int j = 0; j < n; ++j)
            if (A[i + (size_t)j * lda] != 0.0) { jn = j; ++nnz; }
        if (nnz > 1) return 0;  /* a row on two joints: M not diagonal */
        double* pk = post + 3 * (size_t)i2++;
        pk[0] = (double)jn;
        pk[1] = 0.0;
        pk[2] = sw * b[i];
        if (jn < 0) continue;
        const double a = sw * A[i + (size_t)jn * lda] * isq[jn];
        pk[1] = a;
        Md[jn] += a * a;
        g[jn] += a * pk[2];
    }
    double mmin = Md[0], mmax = Md[0];
    LEVEL_LOOP
    for (int j = 1; j < n; ++j) {
        mmin = Md[j] < mmin ? Md[j] : mmin;
        mmax = Md[j] > mmax ? Md[j] : mmax;
    }
    if (!(mmin > 0.0 && mmax < INFINITY) || !(sqrt(mmin) >= eps)
        || !(mmin >= GRAM_RTOL * GRAM_RTOL * mmax) || !gram_rank_full(sqrt(mmin), mmax))
        return 0;
    const int uniform = mmin == mmax;
    /* the first level: its Cholesky G1 G1' = L L', sigma_min and warm vector as gram_level's */
    double* L = ws->S;
    double gmax;
    if (!gram_cholesky(GT, m1, n, n, 1, 0, L, &gmax)) return 0;
    double* dinv = ws->tau;
    for (int i = 0; i < m1; ++i) dinv[i] = 1.0 / L[i + (size_t)i * m1];
    double lb = sigma_lower_bound(L, dinv, m1, 1, ws->v);
    if (!(lb >= eps) || !(lb >= GRAM_RTOL * sqrt(gmax)) || !gram_rank_full(lb, gmax)) return 0;
    /* K = G1 M^-1 G1' = LK LK' (uniform M = c I: K = L L' / c, and c cancels from x) */
    double* LK = L;
    double* dk = dinv;
    if (!uniform) {
        double* GK = ws->T;  /* (G1 M^-1/2)' */
        for (int i = 0; i < m1; ++i) {
            const double* gi = GT + (size_t)i * n;
            double* ki = GK + (size_t)i * n;
            LEVEL_LOOP
            for (int j = 0; j < n; ++j) ki[j] = gi[j] / sqrt(Md[j]);
        }
        LK = ws->Sc;
        double kmax;
        if (!gram_cholesky(GK, m1, n, n, 1, 0, LK, &kmax)) return 0;
        dk = ws->tau + m1;
        for (int i = 0; i < m1; ++i) dk[i] = 1.0 / LK[i + (size_t)i * m1];
        double lbk = sigma_lower_bound(LK, dk, m1, 1, ws->v);
        if (!(lbk >= GRAM_RTOL * sqrt(kmax)) || !gram_rank_full(lbk, kmax)) return 0;
    }
    /* lambda' = K^-1 (bt1 - G1 p), p = M^-1 G2' bt2; x = p + M^-1 G1' lambda' */
    LEVEL_LOOP
    for (int j = 0; j < n; ++j) g[j] /= Md[j];
    double* lam = ws->v;  /* m1 */
    g_times(GT, n, m1, g, lam);
    for (int i = 0; i < m1; ++i) lam[i] = bt[i] - lam[i];
    trsv(LK, dk, m1, 1, 0, lam);
    trsv(LK, dk, m1, 1, 1, lam);
    gt_times(GT, n, m1, lam, x);  /* G1' lambda' */
    if (uniform) {  /* K = L L' = c G1 M^-1 G1': x = p + G1' (G1 G1')^-1 (bt1 - G1 p) */
        LEVEL_LOOP
        for (int j = 0; j < n; ++j) x[j] += g[j];
    } else {
        LEVEL_LOOP
        for (int j = 0; j < n; ++j) x[j] = g[j] + x[j] / Md[j];
    }
    /* the residuals, sqrt(sum w e^2) with e = A qdot - b: sqrt(w) e = g_i x - sqrt(w) b */
    double r1 = 0.0, r2 = 0.0;
    double* e1 = ws->v + m1;  /* m1 */
    g_times(GT, n, m1, x, e1);
    for (int i = 0; i < m1; ++i) r1 += (e1[i] - bt[i]) * (e1[i] - bt[i]);
    for (int k = 0; k < m2; ++k) {
        const double* pk = post + 3 * (size_t)k;
        const int jn = (int)pk[0];
        const double s = (jn >= 0 ? pk[1] * x[jn] : 0.0) - pk[2];
        r2 += s * s;
    }
    /* the second level's sigma_min: d, or the inverse iteration of (Z'MZ)^-1, applied as
     * y = M^-1 v - M^-1 G1' K^-1 G1 M^-1 v (it maps onto the null space of G1) */
    double smin2 = sqrt(mmin);
    int iters2 = 0;
    double* wl2 = warm != NULL ? warm + (size_t)l2 * n : NULL;
    if (!uniform) {
        double* v = ws->as;  /* n: the iterate */
        double* y = ws->t;   /* n */
        double* t = ws->v + m1;  /* m1 */
        double* gtt = ws->Z;     /* n: G1' t */
        int have = 0;
        if (wl2 != NULL) {
            double nv = 0.0;
            LEVEL_LOOP
            for (int j = 0; j < n; ++j) nv += wl2[j] * wl2[j];
            have = nv > 0.5;
        }
        if (have) copy(v, wl2, n);
        else for (int j = 0; j < n; ++j) v[j] = 1.0 + 0.5 * (double)((j * 5 + 3) % 7) / 7.0;
        double nu = 0.0;
        int done = 0;
        for (int it = 0; it <= INV_ITER_MAX && !done; ++it) {
            LEVEL_LOOP
            for (int j = 0; j < n; ++j) y[j] = v[j] / Md[j];
            g_times(GT, n, m1, y, t);
            trsv(LK, dk, m1, 1, 0, t);
            trsv(LK, dk, m1, 1, 1, t);
            gt_times(GT, n, m1, t, gtt);
            LEVEL_LOOP
            for (int j = 0; j < n; ++j) y[j] -= gtt[j] / Md[j];
            double vy = 0.0, yy = 0.0, vv = 0.0;
            LEVEL_LOOP
            for (int j = 0; j < n; ++j) { vy += v[j] * y[j]; yy += y[j] * y[j]; vv += v[j] * v[j]; }
            if (!(yy > 0.0 && yy < INFINITY && vy > 0.0)) return 0;
            if (it > 0) {  /* v in the null space: mu = v'Pv / v'v <= nu <= 1 / sigma^2 */
                iters2 = it;
                const double mu = vy / vv;
                nu = yy / vy;
                if (nu - mu <= 1e-8 * nu) done = 1;
            }
            const double ny = sqrt(yy);
            LEVEL_LOOP
            for (int j = 0; j < n; ++j) v[j] = y[j] / ny;
        }
        if (!done) return 0;
        smin2 = 1.0 / sqrt(nu);
        if (wl2 != NULL) copy(wl2, v, n);
    }
    /* the first level's sigma_min and warm vector, as gram_level's (Z = I: ws->Z is free) */
    itascc_level_diag* d1 = &diag[l1];
    itascc_level_diag* d2 = &diag[l2];
    d1->iterations = 0;
    const double smin1 = gram_sigma_min(ws, ws->Z, n, n, 1, m1, L, dinv, eps, lb,
                                        warm != NULL ? warm + (size_t)l1 * n : NULL, ws->Z,
                                        ws->Zn, &d1->iterations);
    d1->rows = m1; d1->rank = m1; d1->sigma_min = smin1; d1->residual = sqrt(r1);
    d2->rows = m2; d2->rank = n - m1; d2->sigma_min = smin2; d2->residual = sqrt(r2);
    d2->iterations = iters2;
    LEVEL_LOOP
    for (int j = 0; j < n; ++j) qdot[j] = x[j] * isq[j];
    return 1;
}
#endif
