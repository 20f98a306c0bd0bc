/* The prioritised weighted damped least-squares solver of the pinv controller. */
#include "itascc_rt.h"

#define SVD_SWEEPS 40

/* One-sided (Hestenes) Jacobi SVD: orthogonalise the r columns of G (m x r, column-major)
 * by plane rotations, accumulated into V (r x r): afterwards G_in V = G, the columns of G are
 * U Sigma. Returns the number of sweeps. */
static int jacobi_svd(double* G, int m, int r, double* V) {
    double scale = 0.0;
    for (int k = 0; k < m * r; ++k) scale = fmax(scale, fabs(G[k]));
    /* columns below this norm are numerically zero (null-space directions): rotating them
     * gains nothing, and their random directions would keep the sweeps from converging */
    double tiny = (1e-13 * scale) * (1e-13 * scale) * (double)m;
    int sweep;
    for (sweep = 0; sweep < SVD_SWEEPS; ++sweep) {
        int rotated = 0;
        for (int p = 0; p < r - 1; ++p) {
            for (int q = p + 1; q < r; ++q) {
                double* gp = G + (size_t)p * m;
                double* gq = G + (size_t)q * m;
                double a = 0.0, b = 0.0, g = 0.0;
                for (int k = 0; k < m; ++k) { a += gp[k] * gp[k]; b += gq[k] * gq[k]; g += gp[k] * gq[k]; }
                if (a <= tiny || b <= tiny || fabs(g) <= 1e-14 * sqrt(a * b)) continue;
                rotated = 1;
                double zeta = (b - a) / (2.0 * g);
                double t = (zeta >= 0 ? 1.0 : -1.0) / (fabs(zeta) + sqrt(1.0 + zeta * zeta));
                double c = 1.0 / sqrt(1.0 + t * t), s = c * t;
                for (int k = 0; k < m; ++k) {
                    double x = gp[k], y = gq[k];
                    gp[k] = c * x - s * y;
                    gq[k] = s * x + c * y;
                }
                double* vp = V + (size_t)p * r;
                double* vq = V + (size_t)q * r;
                for (int k = 0; k < r; ++k) {
                    double x = vp[k], y = vq[k];
                    vp[k] = c * x - s * y;
                    vq[k] = s * x + c * y;
                }
            }
        }
        if (!rotated) break;
    }
    return sweep;
}

/* The prioritised weighted damped least-squares solution (eq. 22 generalised to any number
 * of levels). A: rows x n, column-major with leading dimension lda; lev[i] in [0, nlev) or
 * < 0 (row unused); w[i] >= 0 row weights; wq[j] > 0 joint weights. Level l's rows are solved
 * in the null space of the levels before it; singular values below eps are damped with
 * lambda^2 = lam_max^2 (1 - (sigma/eps)^2). vwarm (n x n), if not NULL, warm-starts and
 * receives the level-0 right singular vectors. */
void itascc_solve_levels(const double* A, int lda, int rows, int n, const double* b,
                         const int* lev, const double* w, int nlev, const double* wq,
                         double lam_max, double eps, double* qdot, double* vwarm,
                         int* have_warm, itascc_level_diag* diag, itascc_level_work* ws) {
    double* Z = ws->Z;
    int r = n;
    for (int i = 0; i < n * n; ++i) Z[i] = 0.0;
    for (int j = 0; j < n; ++j) Z[j * n + j] = 1.0;
    double* xs = ws->xs;  /* scaled solution x' = W_q^(1/2) qdot */
    for (int j = 0; j < n; ++j) xs[j] = 0.0;
    for (int l = 0; l < nlev; ++l) {
        itascc_level_diag* d = &diag[l];
        d->rank = 0; d->rows = 0; d->sweeps = 0; d->sigma_min = 0.0; d->damping = 0.0;
        int m = 0;
        for (int i = 0; i < rows; ++i) {
            if (lev[i] != l || !(w[i] > 0.0)) continue;
            double sw = sqrt(w[i]);
            double* as = ws->as;  /* scaled row: sqrt(w) A_i W_q^(-1/2) */
            double ax = 0.0;
            for (int j = 0; j < n; ++j) { as[j] = sw * A[i + (size_t)j * lda] / sqrt(wq[j]); ax += as[j] * xs[j]; }
            ws->bt[m] = sw * b[i] - ax;
            for (int k = 0; k < r; ++k) {
                double g = 0.0;
                for (int j = 0; j < n; ++j) g += as[j] * Z[(size_t)k * n + j];
                ws->G[m + (size_t)k * rows] = g;
            }
            ++m;
        }
        d->rows = m;
        if (m == 0 || r == 0) continue;
        /* compact G to leading dimension m */
        double* G = ws->G;
        for (int k = 1; k < r; ++k) memmove(G + (size_t)k * m, G + (size_t)k * rows, sizeof(double) * m);
        double* V = ws->V;
        int warm = (l == 0 && r == n && vwarm != NULL && have_warm != NULL && *have_warm);
        if (warm) {  /* G <- G Vwarm, V <- Vwarm */
            double* tmp = ws->Znew;
            for (int k = 0; k < r; ++k)
                for (int i = 0; i < m; ++i) {
                    double g = 0.0;
                    for (int j = 0; j < r; ++j) g += G[i + (size_t)j * m] * vwarm[j + (size_t)k * r];
                    tmp[i + (size_t)k * m] = g;
                }
            memcpy(G, tmp, sizeof(double) * m * r);
            memcpy(V, vwarm, sizeof(double) * r * r);
        } else {
            for (int i = 0; i < r * r; ++i) V[i] = 0.0;
            for (int k = 0; k < r; ++k) V[k * r + k] = 1.0;
        }
        d->sweeps = jacobi_svd(G, m, r, V);
        if (l == 0 && r == n && vwarm != NULL && have_warm != NULL) {
            memcpy(vwarm, V, sizeof(double) * n * n);
            *have_warm = 1;
        }
        double smax = 0.0;
        double* sig = ws->v + n;  /* r singular values */
        for (int k = 0; k < r; ++k) {
            double s2 = 0.0;
            for (int i = 0; i < m; ++i) s2 += G[i + (size_t)k * m] * G[i + (size_t)k * m];
            sig[k] = sqrt(s2);
            smax = fmax(smax, sig[k]);
        }
        double tol = 1e-10 * fmax(smax, 1.0);
        double smin = INFINITY;
        int rank = 0;
        for (int k = 0; k < r; ++k) if (sig[k] > tol) { ++rank; smin = fmin(smin, sig[k]); }
        double lam2 = 0.0;
        if (rank > 0 && smin < eps) lam2 = lam_max * lam_max * (1.0 - (smin / eps) * (smin / eps));
        d->rank = rank;
        d->sigma_min = rank > 0 ? smin : 0.0;
        d->damping = sqrt(lam2);
        /* v = sum_k V_k (G_k . bt) / (sigma_k^2 + lambda^2); x' += Z v */
        double* v = ws->v;
        for (int j = 0; j < r; ++j) v[j] = 0.0;
        for (int k = 0; k < r; ++k) {
            if (!(sig[k] > tol)) continue;
            double gb = 0.0;
            for (int i = 0; i < m; ++i) gb += G[i + (size_t)k * m] * ws->bt[i];
            double coef = gb / (sig[k] * sig[k] + lam2);
            for (int j = 0; j < r; ++j) v[j] += coef * V[j + (size_t)k * r];
        }
        for (int jn = 0; jn < n; ++jn) {
            double dx = 0.0;
            for (int k = 0; k < r; ++k) dx += Z[jn + (size_t)k * n] * v[k];
            xs[jn] += dx;
        }
        /* the null space left to the next levels: Z V_k for the zero singular values */
        int rn = 0;
        double* Zn = ws->Znew;
        for (int k = 0; k < r; ++k) {
            if (sig[k] > tol) continue;
            for (int jn = 0; jn < n; ++jn) {
                double z = 0.0;
                for (int j = 0; j < r; ++j) z += Z[jn + (size_t)j * n] * V[j + (size_t)k * r];
                Zn[jn + (size_t)rn * n] = z;
            }
            ++rn;
        }
        memcpy(Z, Zn, sizeof(double) * n * rn);
        r = rn;
    }
    for (int j = 0; j < n; ++j) qdot[j] = xs[j] / sqrt(wq[j]);
    for (int l = 0; l < nlev; ++l) {
        double res = 0.0;
        for (int i = 0; i < rows; ++i) {
            if (lev[i] != l || !(w[i] > 0.0)) continue;
            double e = -b[i];
            for (int j = 0; j < n; ++j) e += A[i + (size_t)j * lda] * qdot[j];
            res += w[i] * e * e;
        }
        diag[l].residual = sqrt(res);
    }
}
