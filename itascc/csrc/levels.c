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
#include "levels_kernels.h"  /* and levels.h: no task configuration (one object for every task) */

/* Householder reflector H = I - beta v v' with v[0] = 1 (v[1..len) overwrites x[1..len)) such
 * that H x = alpha e_0; returns alpha and sets beta (0: no reflection). */
static double house(double* x, int len, double* beta) {
    double s = 0.0;
    INNER_LOOP
    for (int i = 1; i < len; ++i) s += x[i] * x[i];
    double x0 = x[0];
    if (s == 0.0) { *beta = 0.0; return x0; }
    double mu = sqrt(x0 * x0 + s);
    double alpha = x0 <= 0.0 ? mu : -mu;
    double v0 = x0 - alpha;
    INNER_LOOP
    for (int i = 1; i < len; ++i) x[i] /= v0;
    *beta = 2.0 * v0 * v0 / (v0 * v0 + s);
    return alpha;
}

/* y[0..len) <- H y for the reflector (v, beta) stored as above (v[0] = 1 implicit); inlined
 * (the null space's and the QR's loops over columns call it a few dozen times a cycle) */
ITASCC_INLINE void apply_house(const double* v, double beta, int len, double* y) {
    if (beta == 0.0) return;
    double d = y[0];
    INNER_LOOP
    for (int i = 1; i < len; ++i) d += v[i] * y[i];
    d *= beta;
    y[0] -= d;
    itascc_axpy(y + 1, v + 1, -d, len - 1);  /* y - d v, bit for bit */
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
        INNER_LOOP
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
                    INNER_LOOP
                    for (int i = k; i < rows; ++i) s2 += cj[i] * cj[i];
                    cn[j] = cn0[j] = s2;
                }
            }
            if (cn[j] > best) { best = cn[j]; p = j; }
        }
        if (k == 0) tol = RANK_RTOL * itascc_fmax(sqrt(best), 1.0);
        if (!(sqrt(best) > tol)) break;
        if (p != k) {
            double* a = M + (size_t)k * rows;
            double* c2 = M + (size_t)p * rows;
            INNER_LOOP
            for (int i = 0; i < rows; ++i) { double t = a[i]; a[i] = c2[i]; c2[i] = t; }
            if (perm) { int t = perm[k]; perm[k] = perm[p]; perm[p] = t; }
            double cs = cn[k]; cn[k] = cn[p]; cn[p] = cs;
            cs = cn0[k]; cn0[k] = cn0[p]; cn0[p] = cs;
        }
        double* ck = M + (size_t)k * rows + k;
        double beta;
        double alpha = house(ck, rows - k, &beta);
        for (int j = k + 1; j < cols; ++j) apply_house(ck, beta, rows - k, M + (size_t)j * rows + k);
        ck[0] = alpha;
        if (tau) tau[k] = beta;
    }
    return k;
}

/* t (r) <- Q t with Q = H_0 ... H_{k-1}, the first k reflectors of pivoted_qr on the r-row
 * matrix QR (the last one applied first); with transpose, t <- Q' t. */
static void apply_q(const double* QR, int r, const double* tau, int k, double* t, int transpose) {
    if (transpose)
        for (int j = 0; j < k; ++j) apply_house(QR + (size_t)j * r + j, tau[j], r - j, t + j);
    else
        for (int j = k - 1; j >= 0; --j) apply_house(QR + (size_t)j * r + j, tau[j], r - j, t + j);
}

/* t (r) <- Q e_col, column col of Q = H_0 ... H_{k-1} (as apply_q) */
static void q_column(const double* QR, int r, const double* tau, int k, int col, double* t) {
    for (int i = 0; i < r; ++i) t[i] = 0.0;
    t[col] = 1.0;
    apply_q(QR, r, tau, k, t, 0);
}

/* The numerical rank of M (rows x cols, column-major, leading dimension rows; destroyed), at
 * the levels' tolerance; work: 2 cols doubles. */
int itascc_rank(double* M, int rows, int cols, double* work) {
    return pivoted_qr(M, rows, cols, rows < cols ? rows : cols, NULL, NULL, work);
}

/* An orthonormal basis N (rows x (rows - k), column-major) of the null space of M' (M: rows
 * x cols, column-major, destroyed by its pivoted QR; k its numerical rank at the levels'
 * tolerance, returned): N = Q[:, k:] of M P = Q R. work: 3 cols doubles; perm: cols ints. */
int itascc_null_space(double* M, int rows, int cols, double* N, double* work, int* perm) {
    double* tau = work;
    const int k = pivoted_qr(M, rows, cols, rows < cols ? rows : cols, tau, perm, work + cols);
    /* the columns k.. of Q as q_column gives each, the reflectors applied to all at once */
    const int p = rows - k;
    for (int c = 0; c < p; ++c) {
        double* t = N + (size_t)c * rows;
        for (int i = 0; i < rows; ++i) t[i] = 0.0;
        t[k + c] = 1.0;
    }
    for (int j = k - 1; j >= 0; --j)
        for (int c = 0; c < p; ++c)
            apply_house(M + (size_t)j * rows + j, tau[j], rows - j, N + (size_t)c * rows + j);
    return k;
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
    /* the QR on G' would find full rank: its floor scales with G's largest row norm (rmax,
     * squared), and its pivots, each the largest column norm of a trailing block of G', are
     * at least sigma_min / sqrt(m) (m > r rows: unlike the wide levels', the pivots of this
     * trapezoid can fall below sigma_min, many small rows making a larger one together) */
    double rmax = 0.0;
    for (int i = 0; i < m; ++i) {
        const double* gi = GT + (size_t)i * r;
        double s2 = 0.0;
        for (int t = 0; t < r; ++t) s2 += gi[t] * gi[t];
        rmax = itascc_fmax(rmax, s2);
    }
    if (!gram_rank_full(lb / sqrt((double)m), rmax)) return 0;
    double* c = ws->v + r;  /* G' bt, before sigma_min_of takes bt as work */
    gt_times(GT, r, m, ws->bt, c);
    double* x1 = ws->xs + 2 * n;
    double* u1 = x1 + n;
    int have = 0;
    if (wl != NULL) {  /* x1 = Z' warm: G's right singular vectors are S's */
        have = holds_vector(wl, n);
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

/* levels_met_exactly's parts for a posture whose M is not uniform (levels_kernels.h) */
int itascc_exact_weighted_gram(itascc_level_work* ws, int n, int mup, const double* Md,
                               double* LK, double* dkk) {
    const double* GT = ws->GT;
    double* GK = ws->T;  /* (G M^-1/2)' */
    for (int i = 0; i < mup; ++i) {
        const double* gi = GT + (size_t)i * n;
        double* ki = GK + (size_t)i * n;
        LEVEL_LOOP
        for (int j = 0; j < n; ++j) ki[j] = gi[j] / sqrt(Md[j]);
    }
    double kmax;
    if (!gram_cholesky(GK, mup, n, n, 1, 0, LK, &kmax)) return 0;
    for (int i = 0; i < mup; ++i) dkk[i] = 1.0 / LK[i + (size_t)i * mup];
    const double lbk = sigma_lower_bound(LK, dkk, mup, 1, ws->v);
    if (!(lbk >= GRAM_RTOL * sqrt(kmax)) || !gram_rank_full(lbk, kmax)) return 0;
    return 1;
}

int itascc_exact_posture_sigma(itascc_level_work* ws, int n, int mup, const double* Md,
                               const double* LK, const double* dkk, double eps, double* wl2,
                               double* smin2, int* iters2) {
    const double* GT = ws->GT;
    double* v = ws->as;      /* n: the iterate */
    double* y = ws->t;       /* n */
    double* t = ws->v + mup; /* mup */
    double* gtt = ws->Z;     /* n: G' t */
    if (wl2 != NULL && holds_vector(wl2, n)) copy(v, wl2, n);
    else for (int j = 0; j < n; ++j) v[j] = 1.0 + 0.5 * (double)((j * 5 + 3) % 7) / 7.0;
    double nu = 0.0;
    int done = 0;
    for (int it = 0; it <= INV_ITER_MAX && !done; ++it) {
        LEVEL_LOOP
        for (int j = 0; j < n; ++j) y[j] = v[j] / Md[j];
        g_times(GT, n, mup, y, t);
        trsv(LK, dkk, mup, 1, 0, t);
        trsv(LK, dkk, mup, 1, 1, t);
        gt_times(GT, n, mup, t, gtt);
        double vy = 0.0, yy = 0.0, vv = 0.0;
        LEVEL_LOOP
        for (int j = 0; j < n; ++j) {
            y[j] -= gtt[j] / Md[j];
            vy += v[j] * y[j]; yy += y[j] * y[j]; vv += v[j] * v[j];
        }
        if (!(yy > 0.0 && yy < INFINITY && vy > 0.0)) return 0;
        if (it > 0) {  /* v in the null space: mu = v'Pv / v'v <= nu <= 1 / sigma^2 */
            *iters2 = it;
            const double mu = vy / vv;
            nu = yy / vy;
            if (nu - mu <= 1e-8 * nu) done = 1;
        }
        const double ny = sqrt(yy);
        LEVEL_LOOP
        for (int j = 0; j < n; ++j) v[j] = y[j] / ny;
    }
    if (done) {
        *smin2 = 1.0 / sqrt(nu);
        if (wl2 != NULL) copy(wl2, v, n);
    } else {  /* slow (the two smallest close): from a basis N of the null space, the
               * singular values of D N (D = M^1/2) as gram_level_tall's, with its Jacobi
               * fallback; L, LK and their work are free by now */
        double* C = ws->T;
        memcpy(C, GT, sizeof(double) * (size_t)n * mup);
        double* N = ws->Zn;
        if (itascc_null_space(C, n, mup, N, ws->v, ws->perm) != mup) return 0;
        const int r = n - mup;
        for (int c = 0; c < r; ++c)
            for (int j = 0; j < n; ++j) C[j + (size_t)c * n] = sqrt(Md[j]) * N[j + (size_t)c * n];
        double* R = ws->S;  /* R'R = C'C, R upper */
        double cmax;
        if (!gram_cholesky(C, r, n, n, 1, 1, R, &cmax)) return 0;
        double* dr = ws->tau;
        for (int c = 0; c < r; ++c) dr[c] = 1.0 / R[c + (size_t)c * r];
        double* x1 = ws->Z;
        *iters2 = 0;
        *smin2 = sigma_min_of(R, dr, r, 0, 0, eps, -1.0, x1, x1 + r, ws->bt, ws->Sc, iters2);
        *iters2 += INV_ITER_MAX;
        if (wl2 != NULL) z_expand(N, n, r, 0, x1, wl2, 0);
    }
    return 1;
}

/* gram_level, at the sizes of the task's largest block when the level fills it (a square
 * first level: every arm of a task of independent arms), else at any size */
static int gram_level_dispatch(itascc_level_work* ws, const double* Z, int n, int r,
                               int z_identity, int m, double eps, double* wl, double* xs,
                               itascc_level_diag* d) {
    const int nf = itascc_gram_fixed_n;
    if (nf > 0 && z_identity && n == nf && r == nf && m == nf) {
        const int done = itascc_gram_level_fixed(ws, Z, eps, wl, xs, d);
        if (done >= 0) return done;  /* -1: not compiled for this task */
    }
    return gram_level(ws, Z, n, r, z_identity, m, eps, wl, xs, d);
}

static void clear_diag(itascc_level_diag* diag, int nlev) {
    for (int l = 0; l < nlev; ++l) {
        itascc_level_diag* d = &diag[l];
        d->rank = 0; d->rows = 0; d->iterations = 0; d->sigma_min = 0.0; d->damping = 0.0;
        d->residual = 0.0;
    }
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
    int x_zero = 1;             /* x' = 0 until a level has solved */
    double* xs = ws->xs;        /* scaled solution x' = W_q^(1/2) qdot */
    double* isq = ws->as + n;   /* W_q^(-1/2) */
    for (int j = 0; j < n; ++j) isq[j] = 1.0 / sqrt(wq[j]);
    clear_diag(diag, nlev);
    /* the rows per level (in perm: nlev <= max(rows, n) ints), the first and last levels with
     * rows (no null space is needed after the last) */
    int first = -1, last = -1, nl = 0;
    int* cnt = nlev <= (rows > n ? rows : n) ? ws->perm : NULL;
    if (cnt != NULL) {
        for (int l = 0; l < nlev; ++l) cnt[l] = 0;
        for (int i = 0; i < rows; ++i)
            if (lev[i] >= 0 && lev[i] < nlev && w[i] > 0.0) ++cnt[lev[i]];
        for (int l = 0; l < nlev; ++l)
            if (cnt[l] > 0) { first = first < 0 ? l : first; last = l; ++nl; }
    } else {
        for (int i = 0; i < rows; ++i)
            if (lev[i] >= 0 && lev[i] < nlev && w[i] > 0.0 && lev[i] > last) last = lev[i];
    }
    /* the levels met exactly, where they are: two levels
     * with rows or more, the first fewer than n; where not, the general path below, from zero
     * diagnostics and x' = 0 (the attempt used both as work) */
    if (cnt != NULL && nl >= 2 && cnt[first] < n) {
        const int nf = itascc_gram_fixed_n;
        /* the spec's own shape, unrolled at its sizes (the task's largest block), else here */
        int done = nf > 0 && n == nf
            ? itascc_levels_exact_nominal(ws, A, lda, rows, b, lev, w, nlev, isq, eps, xs, qdot,
                                          warm, diag, last)
            : -1;
        if (done < 0)
            done = levels_met_exactly(ws, A, lda, rows, n, b, lev, w, nlev, isq, eps, xs, qdot,
                                      warm, diag, last, NULL, 0, 0, 0);
        if (done > 0) return;
        clear_diag(diag, nlev);
    }
    for (int j = 0; j < n; ++j) xs[j] = 0.0;
    for (int l = 0; l < nlev; ++l) {
        itascc_level_diag* d = &diag[l];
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
            if (x_zero)  /* no level solved yet: x' = 0 */
                for (int j = 0; j < n; ++j) as[j] = sw * A[i + (size_t)j * lda] * isq[j];
            else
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
            x_zero = 0;
            continue;
        }
        if (m > r && l >= last
            && gram_level_tall(ws, Z, n, r, z_identity, m, eps,
                               warm != NULL ? warm + (size_t)l * n : NULL, xs, d)) {
            r = 0;  /* full column rank, and no level after it */
            x_zero = 0;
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
                for (int jj = j + 1; jj < rank; ++jj) apply_house(tj, beta, m - j, T + (size_t)jj * m + j);
                apply_house(tj, beta, m - j, c + j);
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
            have = holds_vector(wl, n);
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
                double ujj = sqrt(itascc_fmax(s, 0.0));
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
        x_zero = 0;
        if (need_null) {  /* Z <- Z Q[:, rank:r] */
            const size_t by_columns = (size_t)(r - rank) * (size_t)(2 * rank + n) * (size_t)r;
            if (!z_identity && (size_t)2 * n * rank * r < by_columns) {
                /* few rows in a null space already reduced: Z H_0 ... H_{rank-1}, each
                 * reflector applied from the right, Z H = Z - beta (Z v) v' (Z's columns j..) */
                double* zv = ws->t;
                for (int j = 0; j < rank; ++j) {
                    const double beta = ws->tau[j];
                    if (beta == 0.0) continue;
                    const double* v = GT + (size_t)j * r + j;  /* v[0] = 1 implicit */
                    double* zj = Z + (size_t)j * n;
                    copy(zv, zj, n);
                    for (int i = 1; i < r - j; ++i) {
                        const double* zc = zj + (size_t)i * n;
                        const double vi = v[i];
                        INNER_LOOP
                        for (int a = 0; a < n; ++a) zv[a] += vi * zc[a];
                    }
                    INNER_LOOP
                    for (int a = 0; a < n; ++a) { zv[a] *= beta; zj[a] -= zv[a]; }
                    for (int i = 1; i < r - j; ++i) {
                        double* zc = zj + (size_t)i * n;
                        const double vi = v[i];
                        INNER_LOOP
                        for (int a = 0; a < n; ++a) zc[a] -= zv[a] * vi;
                    }
                }
                memmove(Z, Z + (size_t)rank * n, sizeof(double) * n * (size_t)(r - rank));
            } else {  /* the columns Q e_i by the reflectors, then Z times each */
                double* Zn = ws->Zn;
                double* t = ws->t;
                for (int cidx = 0; cidx < r - rank; ++cidx) {
                    q_column(GT, r, ws->tau, rank, rank + cidx, t);
                    z_expand(Z, n, r, z_identity, t, Zn + (size_t)cidx * n, 0);
                }
                memcpy(Z, Zn, sizeof(double) * n * (size_t)(r - rank));
            }
            z_identity = 0;
        }
        r -= rank;
        if (!need_null) r = 0;
    }
    for (int j = 0; j < n; ++j) qdot[j] = xs[j] * isq[j];
    double* e = ws->bt;  /* A qdot - b, column by column */
    for (int i = 0; i < rows; ++i) e[i] = -b[i];
    for (int j = 0; j < n; ++j) axpy(e, A + (size_t)j * lda, qdot[j], rows);
    for (int i = 0; i < rows; ++i)
        if (lev[i] >= 0 && lev[i] < nlev && w[i] > 0.0) diag[lev[i]].residual += w[i] * e[i] * e[i];
    for (int l = 0; l < nlev; ++l) diag[l].residual = sqrt(diag[l].residual);
}
