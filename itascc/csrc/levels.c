/* The prioritised weighted damped least-squares solver of the pinv controller.
 *
 * Level l's rows, scaled (sqrt(w_i) a_i W_q^(-1/2)) and restricted to the null space Z of the
 * levels above (n x r, orthonormal columns), give G = A_l Z (m x r). A Householder QR with
 * column pivoting of G' reveals the rank k:  G' P = Q [R1; 0],  R1 (k x m) upper trapezoidal.
 * The level's solution lies in the row space Z Q[:, :k]; the rest, Z Q[:, k:], is the null
 * space handed to the next level. On the row space the problem is a k x k triangular system
 * S w = c with the singular values of G (S = R1' when m == k, else the triangle of a second QR,
 * of R1'); near a singularity (sigma_min < eps) it is damped as before:
 *     (S'S + lambda^2 I) w = S'c,   lambda^2 = lam_max^2 (1 - (sigma_min / eps)^2),
 * the same filter sigma / (sigma^2 + lambda^2) on every singular value as the SVD gives.
 * sigma_min comes from inverse iteration on S'S through the two triangles (the condition of
 * S, not of S'S), with a one-sided Jacobi SVD of S as the fallback when it converges slowly.
 * Cost per level: O(m^2 r) for the QR, O(k n r) for the next null space, O(k^3) for the lower
 * bound on sigma_min and O(k^2) per inverse iteration (k the rank: at most the level's rows). */
#include "itascc_rt.h"

#define RANK_RTOL 1e-10   /* |R_kk| below this times max(|R_00|, 1): numerically zero */
/* The Gram paths square the level's condition: they are taken only where sigma_min is at
 * least this times the largest row (or column) norm of G, a condition of at most 1e4 (the
 * Gram matrix's 1e8 costs no more than 1e-8 relative; a rank-deficient level, or one with eps
 * 0, goes to the rank-revealing QR) */
#define GRAM_RTOL 1e-4
#define INV_ITER_MAX 24
#define JACOBI_SWEEPS 40

/* The small kernels below are inlined into gram_level, which runs once more with its sizes
 * fixed to the task's largest block (BLK_MAXQ, known when the task's runtime is compiled):
 * a block of independent arms then has its loops unrolled at that size. */
#if defined(__GNUC__)
#define KERNEL static inline __attribute__((always_inline))
#else
#define KERNEL static inline
#endif

/* y[0..n) = x[0..n): the vectors here have a few entries, where a loop beats a libc call */
KERNEL void copy(double* y, const double* x, int n) {
    for (int i = 0; i < n; ++i) y[i] = x[i];
}

/* Householder reflector H = I - beta v v' with v[0] = 1 (v[1..len) overwrites x[1..len)) such
 * that H x = alpha e_0; returns alpha and sets beta (0: no reflection). */
static double house(double* x, int len, double* beta) {
    double s = 0.0;
    for (int i = 1; i < len; ++i) s += x[i] * x[i];
    double x0 = x[0];
    if (s == 0.0) { *beta = 0.0; return x0; }
    double mu = sqrt(x0 * x0 + s);
    double alpha = x0 <= 0.0 ? mu : -mu;
    double v0 = x0 - alpha;
    for (int i = 1; i < len; ++i) x[i] /= v0;
    *beta = 2.0 * v0 * v0 / (v0 * v0 + s);
    return alpha;
}

/* y[0..len) <- H y for the reflector (v, beta) stored as above (v[0] = 1 implicit) */
static void apply_house(const double* v, double beta, int len, double* y, int stride) {
    if (beta == 0.0) return;
    double d = y[0];
    for (int i = 1; i < len; ++i) d += v[i] * y[(size_t)i * stride];
    d *= beta;
    y[0] -= d;
    for (int i = 1; i < len; ++i) y[(size_t)i * stride] -= d * v[i];
}

/* Triangular solves with the k x k matrix S (column-major, ld k; d: the reciprocals of its
 * diagonal, so that no division sits on the dependency chain): lower or upper triangle;
 * trans: solve S' x = b instead of S x = b. x overwrites b. Each variant runs down columns. */
KERNEL void trsv(const double* S, const double* d, int k, int lower, int trans, double* x) {
    if (!trans) {
        if (lower) {
            for (int j = 0; j < k; ++j) {
                const double* sj = S + (size_t)j * k;
                double xj = x[j] *= d[j];
                for (int i = j + 1; i < k; ++i) x[i] -= sj[i] * xj;
            }
        } else {
            for (int j = k - 1; j >= 0; --j) {
                const double* sj = S + (size_t)j * k;
                double xj = x[j] *= d[j];
                for (int i = 0; i < j; ++i) x[i] -= sj[i] * xj;
            }
        }
    } else if (lower) {  /* S' upper: back substitution with the columns of S */
        for (int i = k - 1; i >= 0; --i) {
            const double* si = S + (size_t)i * k;
            double s = x[i];
            for (int j = i + 1; j < k; ++j) s -= si[j] * x[j];
            x[i] = s * d[i];
        }
    } else {  /* S' lower */
        for (int i = 0; i < k; ++i) {
            const double* si = S + (size_t)i * k;
            double s = x[i];
            for (int j = 0; j < i; ++j) s -= si[j] * x[j];
            x[i] = s * d[i];
        }
    }
}

/* The singular values of S (k x k, destroyed) by one-sided Jacobi; returns the smallest. */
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
        smin = fmin(smin, sqrt(a));
    }
    return smin;
}

/* ||S^-1||_F^-1 <= sigma_min(S) (the Frobenius norm bounds the largest singular value of
 * S^-1): a lower bound within sqrt(k) of it, by the k columns of the inverse. */
KERNEL double sigma_lower_bound(const double* S, const double* d, int k, int lower, double* col) {
    double f = 0.0;
    for (int j = 0; j < k; ++j) {  /* column j of S^-1: zero above (lower) or below (upper) j */
        if (lower) {
            for (int i = j; i < k; ++i) col[i] = 0.0;
            col[j] = 1.0;
            for (int c = j; c < k; ++c) {
                const double* sc = S + (size_t)c * k;
                double xc = col[c] *= d[c];
                for (int i = c + 1; i < k; ++i) col[i] -= sc[i] * xc;
                f += xc * xc;
            }
        } else {
            for (int i = 0; i <= j; ++i) col[i] = 0.0;
            col[j] = 1.0;
            for (int c = j; c >= 0; --c) {
                const double* sc = S + (size_t)c * k;
                double xc = col[c] *= d[c];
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
 * SVD of S takes over when the iteration is slow there (close singular values).
 * u, col: k doubles of work; Sc: k x k work. */
KERNEL double sigma_min_of(const double* S, const double* d, int k, int lower, int warm, double eps, double lb,
                           double* x, double* u, double* col, double* Sc, int* iters) {
    if (k == 1) { x[0] = 1.0; return fabs(S[0]); }
    double nx0 = 0.0;
    if (warm) for (int i = 0; i < k; ++i) nx0 += x[i] * x[i];
    if (!(nx0 > 1e-6)) {  /* a start with a component along every direction */
        nx0 = 0.0;
        for (int i = 0; i < k; ++i) { x[i] = 1.0 + 0.5 * (double)((i * 5 + 3) % 7) / 7.0; nx0 += x[i] * x[i]; }
    }
    for (int i = 0; i < k; ++i) x[i] /= sqrt(nx0);
    if (lb < 0.0) lb = sigma_lower_bound(S, d, k, lower, col);  /* lb < 0: not known yet */
    int exact = !(lb >= eps);  /* the damping may depend on it */
    double rtol = exact ? 1e-14 : 1e-8;
    double mu_prev = 0.0;
    for (int it = 1; it <= INV_ITER_MAX; ++it) {
        copy(u, x, k);
        trsv(S, d, k, lower, 1, u);   /* u = S^-T x */
        double mu = 0.0;
        for (int i = 0; i < k; ++i) mu += u[i] * u[i];
        *iters = it;
        if (!(mu < INFINITY)) return 0.0;  /* S singular to rounding */
        if (fabs(mu - mu_prev) <= rtol * mu) return 1.0 / sqrt(mu);
        mu_prev = mu;
        copy(x, u, k);
        trsv(S, d, k, lower, 0, x);   /* x = S^-1 u */
        double nx = 0.0;
        for (int i = 0; i < k; ++i) nx += x[i] * x[i];
        nx = sqrt(nx);
        if (!(nx > 0.0 && nx < INFINITY)) return 0.0;
        for (int i = 0; i < k; ++i) x[i] /= nx;
    }
    if (!exact) return 1.0 / sqrt(mu_prev);  /* settled to 1e-5 or better at this point */
    memcpy(Sc, S, sizeof(double) * k * k);
    return jacobi_sigma_min(Sc, k, iters);
}

/* out (r) = Z' x (x: n), Z n x r with orthonormal columns (identity: out = x) */
KERNEL void z_project(const double* Z, int n, int r, int identity, const double* x, double* out,
                      int* nz) {
    if (identity) { copy(out, x, n); return; }
    int m = 0;  /* x's nonzeros (nz: n ints of work): a posture row has one */
    for (int j = 0; j < n; ++j) if (x[j] != 0.0) nz[m++] = j;
    for (int k = 0; k < r; ++k) {
        const double* zk = Z + (size_t)k * n;
        double g = 0.0;
        for (int t = 0; t < m; ++t) g += zk[nz[t]] * x[nz[t]];
        out[k] = g;
    }
}

/* out (n) = Z t (t: r), or out += Z t with add (identity: Z = I) */
KERNEL void z_expand(const double* Z, int n, int r, int identity, const double* t, double* out,
                     int add) {
    if (!add) for (int j = 0; j < n; ++j) out[j] = 0.0;
    if (identity) { for (int j = 0; j < n; ++j) out[j] += t[j]; return; }
    for (int k = 0; k < r; ++k) {
        const double* zk = Z + (size_t)k * n;
        double tk = t[k];
        if (tk != 0.0) for (int j = 0; j < n; ++j) out[j] += zk[j] * tk;
    }
}

/* Householder QR with column pivoting of M (rows x cols, column-major, leading dimension
 * rows), in place, up to kmax columns: the reflectors below the diagonal (v[0] = 1 implicit),
 * R on and above it. The pivot is the column of largest trailing norm, downdated after each
 * step and recomputed where it cancels; a pivot below RANK_RTOL times max(its first, 1)
 * stops it. tau (the reflectors' beta) and perm (the columns' order) may be NULL; cn: 2 cols
 * doubles of work. Returns the rank. */
static int pivoted_qr(double* M, int rows, int cols, int kmax, double* tau, int* perm,
                      double* cn) {
    double* cn0 = cn + cols;  /* the norms^2 when last computed exactly */
    for (int j = 0; j < cols; ++j) {
        if (perm) perm[j] = j;
        const double* cj = M + (size_t)j * rows;
        double s2 = 0.0;
        for (int i = 0; i < rows; ++i) s2 += cj[i] * cj[i];
        cn[j] = cn0[j] = s2;
    }
    int k;
    double tol = 0.0;
    for (k = 0; k < kmax; ++k) {
        int p = k;
        double best = -1.0;
        for (int j = k; j < cols; ++j) {
            if (k > 0) {  /* downdate by the row just eliminated; recompute on cancellation */
                double g = M[(k - 1) + (size_t)j * rows];
                cn[j] -= g * g;
                if (!(cn[j] > 1e-6 * cn0[j])) {
                    const double* cj = M + (size_t)j * rows;
                    double s2 = 0.0;
                    for (int i = k; i < rows; ++i) s2 += cj[i] * cj[i];
                    cn[j] = cn0[j] = s2;
                }
            }
            if (cn[j] > best) { best = cn[j]; p = j; }
        }
        if (k == 0) tol = RANK_RTOL * fmax(sqrt(best), 1.0);
        if (!(sqrt(best) > tol)) break;
        if (p != k) {
            double* a = M + (size_t)k * rows;
            double* c2 = M + (size_t)p * rows;
            for (int i = 0; i < rows; ++i) { double t = a[i]; a[i] = c2[i]; c2[i] = t; }
            if (perm) { int t = perm[k]; perm[k] = perm[p]; perm[p] = t; }
            double cs = cn[k]; cn[k] = cn[p]; cn[p] = cs;
            cs = cn0[k]; cn0[k] = cn0[p]; cn0[p] = cs;
        }
        double* ck = M + (size_t)k * rows + k;
        double beta;
        double alpha = house(ck, rows - k, &beta);
        for (int j = k + 1; j < cols; ++j) apply_house(ck, beta, rows - k, M + (size_t)j * rows + k, 1);
        ck[0] = alpha;
        if (tau) tau[k] = beta;
    }
    return k;
}

/* t (r) <- Q t with Q = H_0 ... H_{k-1}, the first k reflectors of pivoted_qr on the r-row
 * matrix QR (the last one applied first); with transpose, t <- Q' t. */
static void apply_q(const double* QR, int r, const double* tau, int k, double* t, int transpose) {
    if (transpose)
        for (int j = 0; j < k; ++j) apply_house(QR + (size_t)j * r + j, tau[j], r - j, t + j, 1);
    else
        for (int j = k - 1; j >= 0; --j) apply_house(QR + (size_t)j * r + j, tau[j], r - j, t + j, 1);
}

/* The numerical rank of M (rows x cols, column-major, leading dimension rows; destroyed), at
 * the levels' tolerance; work: 2 cols doubles. */
int itascc_rank(double* M, int rows, int cols, double* work) {
    return pivoted_qr(M, rows, cols, rows < cols ? rows : cols, NULL, NULL, work);
}

size_t itascc_level_work_doubles(int m, int n) {
    return (size_t)ITASCC_LEVEL_WORK((size_t)m, (size_t)n);
}

/* Lay the work out in p (itascc_level_work_doubles(m, n) doubles; ints in the last mr). */
void itascc_level_work_carve(itascc_level_work* ws, double* p, int m, int n) {
    size_t nn = (size_t)n, mr = (size_t)(m > n ? m : n);
    ws->Z = p; p += nn * nn;
    ws->S = p; p += nn * nn;
    ws->Sc = p; p += nn * nn;
    ws->GT = p; p += mr * nn;
    ws->T = p; p += mr * nn;
    ws->bt = p; p += mr + nn;
    ws->tau = p; p += mr + nn;
    ws->v = p; p += 2 * mr + nn;
    ws->xs = p; p += 4 * nn;
    ws->as = p; p += 2 * nn;
    ws->t = p; p += nn;
    ws->Zn = p; p += nn * nn;
    ws->perm = (int*)(void*)p;
    ws->nz = ws->perm + mr;
}

/* t (r) = G' x (x: m), G' = GT (r x m, column-major) */
KERNEL void gt_times(const double* GT, int r, int m, const double* x, double* t) {
    for (int k = 0; k < r; ++k) t[k] = 0.0;
    for (int i = 0; i < m; ++i) {
        const double* gi = GT + (size_t)i * r;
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
    for (int j = 0; j < k; ++j) {  /* column by column */
        const double* gj = GT + (size_t)j * si;
        for (int i = j; i < k; ++i) {
            const double* gi = GT + (size_t)i * si;
            double s = 0.0;
            for (int t = 0; t < len; ++t) s += gi[(size_t)t * st] * gj[(size_t)t * st];
            if (i == j) *gmax = fmax(*gmax, s);
            for (int t = 0; t < j; ++t) s -= L_(i, t) * L_(j, t);
            if (i == j) {
                if (!(s > 0.0 && s < INFINITY)) return 0;
                L_(j, j) = sqrt(s);
            } else {
                L_(i, j) = s / L_(j, j);
            }
        }
        for (int i = 0; i < j; ++i) L_(i, j) = 0.0;
    }
#undef L_
    return 1;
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
    for (int i = 0; i < m; ++i) dinv[i] = 1.0 / L[i + (size_t)i * m];
    double* c = ws->v + m;  /* bt, kept: sigma_min_of works in ws->bt */
    copy(c, ws->bt, m);
    double lb = sigma_lower_bound(L, dinv, m, 1, ws->v);
    if (!(lb >= eps) || !(lb >= GRAM_RTOL * sqrt(gmax))) return 0;
    double* x1 = ws->xs + 2 * n;
    double* u1 = x1 + n;
    double* t = ws->t;
    int have = 0;
    if (wl != NULL) {  /* x1 = Q1' Z' warm = L^-1 G (Z' warm) */
        double nw = 0.0;
        for (int j = 0; j < n; ++j) nw += wl[j] * wl[j];
        have = nw > 0.5;
        if (have) {
            z_project(Z, n, r, z_identity, wl, t, ws->nz);
            for (int i = 0; i < m; ++i) {
                const double* gi = GT + (size_t)i * r;
                double s = 0.0;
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

/* The last level with more rows than freedom left (m > r: a posture level in the null space
 * of the task above), of full column rank and well conditioned: the Gram matrix the other
 * way round, G'G = S'S (Cholesky, S upper r x r), has the singular values of G (G = Q1 S,
 * Q1 = G S^-1 with orthonormal columns) and the same right singular vectors, and the least-
 * squares solution is x' += Z S^-1 S^-T G' bt. As gram_level: taken only when the lower bound
 * on sigma_min is at least eps (no damping) and GRAM_RTOL times G's largest column norm;
 * otherwise it returns 0 having changed nothing but work, and the QR path solves the level. */
static int gram_level_tall(itascc_level_work* ws, const double* Z, int n, int r, int z_identity,
                           int m, double eps, double* wl, double* xs, itascc_level_diag* d) {
    const double* GT = ws->GT;
    double* S = ws->S;
    double gmax;  /* G'G = S'S (S = L'): its largest diagonal is G's largest column norm squared */
    if (!gram_cholesky(GT, r, m, 1, r, 1, S, &gmax)) return 0;
    double* dinv = ws->tau;
    for (int i = 0; i < r; ++i) dinv[i] = 1.0 / S[i + (size_t)i * r];
    double lb = sigma_lower_bound(S, dinv, r, 0, ws->v);
    if (!(lb >= eps) || !(lb >= GRAM_RTOL * sqrt(gmax))) return 0;
    double* c = ws->v + r;  /* G' bt, before sigma_min_of takes bt as work */
    gt_times(GT, r, m, ws->bt, c);
    double* x1 = ws->xs + 2 * n;
    double* u1 = x1 + n;
    int have = 0;
    if (wl != NULL) {  /* x1 = Z' warm: G's right singular vectors are S's */
        double nw = 0.0;
        for (int j = 0; j < n; ++j) nw += wl[j] * wl[j];
        have = nw > 0.5;
        if (have) z_project(Z, n, r, z_identity, wl, x1, ws->nz);
    }
    d->iterations = 0;
    double smin = sigma_min_of(S, dinv, r, 0, have, eps, lb, x1, u1, ws->bt, ws->Sc,
                               &d->iterations);
    if (wl != NULL) z_expand(Z, n, r, z_identity, x1, wl, 0);  /* warm <- Z x1 */
    trsv(S, dinv, r, 0, 1, c);  /* c = S^-1 S^-T G' bt */
    trsv(S, dinv, r, 0, 0, c);
    z_expand(Z, n, r, z_identity, c, xs, 1);
    d->rank = r;
    d->sigma_min = smin;
    d->damping = 0.0;
    return 1;
}

/* gram_level, at the sizes of the task's largest block when the level fills it (a square
 * first level: every arm of a task of independent arms), else at any size */
#if BLK_MAXQ <= 12
#define GRAM_FIXED BLK_MAXQ
#else
#define GRAM_FIXED 0
#endif
static int gram_level_dispatch(itascc_level_work* ws, const double* Z, int n, int r,
                               int z_identity, int m, double eps, double* wl, double* xs,
                               itascc_level_diag* d) {
    if (GRAM_FIXED > 0 && z_identity && n == GRAM_FIXED && r == GRAM_FIXED && m == GRAM_FIXED)
        return gram_level(ws, Z, GRAM_FIXED, GRAM_FIXED, 1, GRAM_FIXED, eps, wl, xs, d);
    return gram_level(ws, Z, n, r, z_identity, m, eps, wl, xs, d);
}

/* The prioritised weighted damped least-squares solution (eq. 22 generalised to any number
 * of levels). A: rows x n, column-major with leading dimension lda; lev[i] in [0, nlev) or
 * < 0 (row unused); w[i] >= 0 row weights; wq[j] > 0 joint weights. Level l's rows are solved
 * in the null space of the levels before it; singular values below eps are damped with
 * lambda^2 = lam_max^2 (1 - (sigma/eps)^2). warm (nlev x n, or NULL): per level the right
 * singular vector of its sigma_min in joint coordinates, read as the start of the next cycle's
 * estimate and written back (zeros: none yet). */
void itascc_solve_levels(const double* A, int lda, int rows, int n, const double* b,
                         const int* lev, const double* w, int nlev, const double* wq,
                         double lam_max, double eps, double* qdot, double* warm,
                         itascc_level_diag* diag, itascc_level_work* ws) {
    double* Z = ws->Z;
    int r = n, z_identity = 1;  /* Z = I until a level has reduced it */
    double* xs = ws->xs;        /* scaled solution x' = W_q^(1/2) qdot */
    double* isq = ws->as + n;   /* W_q^(-1/2) */
    for (int j = 0; j < n; ++j) { xs[j] = 0.0; isq[j] = 1.0 / sqrt(wq[j]); }
    int last = -1;  /* the last level with rows: no null space is needed after it */
    for (int i = 0; i < rows; ++i)
        if (lev[i] >= 0 && lev[i] < nlev && w[i] > 0.0 && lev[i] > last) last = lev[i];
    for (int l = 0; l < nlev; ++l) {
        itascc_level_diag* d = &diag[l];
        d->rank = 0; d->rows = 0; d->iterations = 0; d->sigma_min = 0.0; d->damping = 0.0;
        d->residual = 0.0;
        /* G' (r x m): column i = Z' (scaled row i); bt = sqrt(w) b - (scaled row) x' */
        double* GT = ws->GT;
        int m = 0;
        if (r == 0) {  /* no freedom left: the level's rows are only counted */
            for (int i = 0; i < rows; ++i) d->rows += lev[i] == l && w[i] > 0.0;
            continue;
        }
        for (int i = 0; i < rows; ++i) {
            if (lev[i] != l || !(w[i] > 0.0)) continue;
            double sw = sqrt(w[i]);
            double* as = ws->as;
            double ax = 0.0;
            for (int j = 0; j < n; ++j) { as[j] = sw * A[i + (size_t)j * lda] * isq[j]; ax += as[j] * xs[j]; }
            ws->bt[m] = sw * b[i] - ax;
            z_project(Z, n, r, z_identity, as, GT + (size_t)m * r, ws->nz);
            ++m;
        }
        d->rows = m;
        if (m == 0 || r == 0) continue;
        if (m <= r && (m == r || l >= last)
            && gram_level_dispatch(ws, Z, n, r, z_identity, m, eps,
                                   warm != NULL ? warm + (size_t)l * n : NULL, xs, d)) {
            r = 0;  /* full row rank: nothing of this level's space is left, or no level after it */
            continue;
        }
        if (m > r && l >= last
            && gram_level_tall(ws, Z, n, r, z_identity, m, eps,
                               warm != NULL ? warm + (size_t)l * n : NULL, xs, d)) {
            r = 0;  /* full column rank, and no level after it */
            continue;
        }
        /* Householder QR of G' with column (row-of-G) pivoting */
        int* perm = ws->perm;
        const int rank = pivoted_qr(GT, r, m, m < r ? m : r, ws->tau, perm, ws->v);
        d->rank = rank;
        if (rank == 0) continue;
        /* bp = P' bt; S w = c on the row space */
        double* c = ws->v + m;
        double* S = ws->S;
        int lower;
        for (int j = 0; j < m; ++j) c[j] = ws->bt[perm[j]];
        if (rank == m) {  /* G' P = Q [R11; 0]: S = R11' (lower), c = bp */
            lower = 1;
            for (int j = 0; j < rank; ++j)
                for (int i = 0; i < rank; ++i)
                    S[i + (size_t)j * rank] = i >= j ? GT[j + (size_t)i * r] : 0.0;
        } else {  /* QR of R1' (m x rank): S = its triangle (upper), c = its Q' bp */
            lower = 0;
            double* T = ws->T;
            for (int j = 0; j < rank; ++j)
                for (int i = 0; i < m; ++i)
                    T[i + (size_t)j * m] = i >= j ? GT[j + (size_t)i * r] : 0.0;
            for (int j = 0; j < rank; ++j) {
                double* tj = T + (size_t)j * m + j;
                double beta;
                double alpha = house(tj, m - j, &beta);
                for (int jj = j + 1; jj < rank; ++jj) apply_house(tj, beta, m - j, T + (size_t)jj * m + j, 1);
                apply_house(tj, beta, m - j, c + j, 1);
                tj[0] = alpha;
            }
            for (int j = 0; j < rank; ++j)
                for (int i = 0; i < rank; ++i)
                    S[i + (size_t)j * rank] = i <= j ? T[i + (size_t)j * m] : 0.0;
        }
        double* wv = ws->xs + n;        /* w (rank) */
        double* x1 = wv + n;            /* work (rank) */
        double* u1 = x1 + n;            /* work (rank) */
        double* wl = warm != NULL ? warm + (size_t)l * n : NULL;
        int have = 0;
        if (wl != NULL) {  /* x1 = (Q' Z' warm)[:rank] */
            double* t = ws->t;
            double nw = 0.0;
            for (int j = 0; j < n; ++j) nw += wl[j] * wl[j];
            have = nw > 0.5;
            if (have) {
                z_project(Z, n, r, z_identity, wl, t, ws->nz);
                apply_q(GT, r, ws->tau, rank, t, 1);
                copy(x1, t, rank);
            }
        }
        double* dinv = ws->tau + rank;  /* reciprocals of S's diagonal */
        for (int i = 0; i < rank; ++i) dinv[i] = 1.0 / S[i + (size_t)i * rank];
        double smin = sigma_min_of(S, dinv, rank, lower, have, eps, -1.0, x1, u1, ws->bt, ws->Sc,
                                   &d->iterations);
        if (wl != NULL) {  /* warm <- Z Q [x1; 0] */
            double* t = ws->t;
            for (int i = 0; i < r; ++i) t[i] = i < rank ? x1[i] : 0.0;
            apply_q(GT, r, ws->tau, rank, t, 0);
            z_expand(Z, n, r, z_identity, t, wl, 0);
        }
        double lam2 = 0.0;
        if (smin < eps) lam2 = lam_max * lam_max * (1.0 - (smin / eps) * (smin / eps));
        d->sigma_min = smin;
        d->damping = sqrt(lam2);
        if (lam2 == 0.0) {
            copy(wv, c, rank);
            trsv(S, dinv, rank, lower, 0, wv);
        } else {  /* (S'S + lambda^2 I) w = S'c by Cholesky */
            double* M = ws->Sc;
            for (int j = 0; j < rank; ++j)
                for (int i = 0; i <= j; ++i) {
                    double s = 0.0;
                    for (int t = 0; t < rank; ++t) s += S[t + (size_t)i * rank] * S[t + (size_t)j * rank];
                    M[i + (size_t)j * rank] = s + (i == j ? lam2 : 0.0);
                }
            for (int i = 0; i < rank; ++i) {
                double s = 0.0;
                for (int t = 0; t < rank; ++t) s += S[t + (size_t)i * rank] * c[t];
                wv[i] = s;
            }
            for (int j = 0; j < rank; ++j) {  /* M = U'U, U upper, in place */
                double s = M[j + (size_t)j * rank];
                for (int t = 0; t < j; ++t) s -= M[t + (size_t)j * rank] * M[t + (size_t)j * rank];
                double ujj = sqrt(fmax(s, 0.0));
                M[j + (size_t)j * rank] = ujj;
                for (int i = j + 1; i < rank; ++i) {
                    double s2 = M[j + (size_t)i * rank];
                    for (int t = 0; t < j; ++t) s2 -= M[t + (size_t)j * rank] * M[t + (size_t)i * rank];
                    M[j + (size_t)i * rank] = s2 / ujj;
                }
            }
            for (int i = 0; i < rank; ++i) dinv[i] = 1.0 / M[i + (size_t)i * rank];
            trsv(M, dinv, rank, 0, 1, wv);
            trsv(M, dinv, rank, 0, 0, wv);
        }
        /* v = Q [w; 0] (r), x' += Z v; the next null space Z Q[:, rank:] */
        int need_null = rank < r && l < last;
        double* v = ws->v;
        for (int i = 0; i < r; ++i) v[i] = i < rank ? wv[i] : 0.0;
        apply_q(GT, r, ws->tau, rank, v, 0);
        z_expand(Z, n, r, z_identity, v, xs, 1);
        if (need_null) {  /* Z <- Z Q[:, rank:r], the columns Q e_i by the reflectors */
            double* Zn = ws->Zn;
            double* t = ws->t;
            for (int cidx = 0; cidx < r - rank; ++cidx) {
                for (int i = 0; i < r; ++i) t[i] = 0.0;
                t[rank + cidx] = 1.0;
                apply_q(GT, r, ws->tau, rank, t, 0);
                z_expand(Z, n, r, z_identity, t, Zn + (size_t)cidx * n, 0);
            }
            memcpy(Z, Zn, sizeof(double) * n * (size_t)(r - rank));
            z_identity = 0;
        }
        r -= rank;
        if (!need_null) r = 0;
    }
    for (int j = 0; j < n; ++j) qdot[j] = xs[j] * isq[j];
    double* e = ws->bt;  /* A qdot - b, column by column */
    for (int i = 0; i < rows; ++i) e[i] = -b[i];
    for (int j = 0; j < n; ++j) {
        const double* aj = A + (size_t)j * lda;
        double qj = qdot[j];
        for (int i = 0; i < rows; ++i) e[i] += aj[i] * qj;
    }
    for (int i = 0; i < rows; ++i)
        if (lev[i] >= 0 && lev[i] < nlev && w[i] > 0.0) diag[lev[i]].residual += w[i] * e[i] * e[i];
    for (int l = 0; l < nlev; ++l) diag[l].residual = sqrt(diag[l].residual);
}
