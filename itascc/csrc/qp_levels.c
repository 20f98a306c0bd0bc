/* The qp controller: one strictly convex QP a priority level, solved exactly by the dense
 * dual active-set solver of qp_dense.c, on the controller's own memory.
 *
 * Level l over x = qdot:
 *   min 1/2 x'(sum w_i a_i a_i' + reg W_q) x - (sum w_i b_i a_i)' x
 *   s.t. a_j x = a_j x_prev for the (weighted) equality rows of the levels above,
 *        K (lower - y) + ff <= a_i x <= K (upper - y) + ff for inequality rows up to l,
 *        max(-v_max, K_lim (q_lo - q)) <= x <= min(v_max, K_lim (q_hi - q)).
 * Work per level: O(n^2 m) to form it, then at most qp_max_iter active-set changes of
 * O(n^2) each after one O(n^3) Cholesky.
 */
#include "itascc_rt.h"

static int qp_level(itascc_controller* c, int l, const double* xprev, double* x) {
    const int n = NQ;
    double* H = c->qH;
    double* g = c->qg;
    for (int k = 0; k < n * n; ++k) H[k] = 0.0;
    for (int j = 0; j < n; ++j) { H[j + j * n] = c->qp_reg * c->wq[j]; g[j] = 0.0; }
    for (int r = 0; r < NY; ++r) {
        if (c->lev_eff[r] != l || c->kind[r] == ITASCC_ROW_INEQUALITY
            || !(c->d.weight_used[r] > 0.0))
            continue;
        double w = c->d.weight_used[r];
        for (int j = 0; j < n; ++j) {
            double aj = w * c->d.A[r + (size_t)j * NY];
            g[j] -= aj * c->d.b[r];
            for (int i = 0; i <= j; ++i) H[i + j * n] += aj * c->d.A[r + (size_t)i * NY];
        }
    }
    for (int j = 0; j < n; ++j)
        for (int i = 0; i < j; ++i) H[j + i * n] = H[i + j * n];
    /* constraint rows: the equalities of the levels above, then the inequalities up to l */
    int rowsel[QP_MAXM + 1];
    int nd = 0;
    for (int pass = 0; pass < 2; ++pass)
        for (int r = 0; r < NY; ++r) {
            int take = pass == 0 ? (c->kind[r] != ITASCC_ROW_INEQUALITY
                                    && c->kind[r] != ITASCC_ROW_NONE && c->level[r] < l)
                                 : (c->kind[r] == ITASCC_ROW_INEQUALITY && c->level[r] <= l);
            if (!take) continue;
            if (nd >= QP_MAXM) return -1;
            rowsel[nd++] = r;
        }
    for (int i = 0; i < nd; ++i) {
        int r = rowsel[i];
        double ax = 0.0;
        for (int j = 0; j < n; ++j) {
            double a = c->d.A[r + (size_t)j * NY];
            c->qC[i + (size_t)j * QP_MAXM] = a;
            ax += a * xprev[j];
        }
        if (c->kind[r] != ITASCC_ROW_INEQUALITY) {
            /* held at the value the level above reached */
            if (c->d.weight_used[r] > 0.0) { c->qlo[i] = ax; c->qhi[i] = ax; }
            else { c->qlo[i] = -INFINITY; c->qhi[i] = INFINITY; }
        } else {
            double ff = 0.0;
            for (int j = 0; j < NU; ++j) ff += c->d.B[r + (size_t)j * NY] * c->chi_u_dot[j];
            int on = c->weight[r] > 0.0;
            c->qlo[i] = (on && isfinite(c->lower[r]))
                            ? c->gain[r] * (c->lower[r] - c->d.y[r]) + fmax(ff, 0.0) : -INFINITY;
            c->qhi[i] = (on && isfinite(c->upper[r]))
                            ? c->gain[r] * (c->upper[r] - c->d.y[r]) + fmin(ff, 0.0) : INFINITY;
        }
    }
    for (int j = 0; j < n; ++j) {
        double lo = c->v_max[j] > 0.0 ? -c->v_max[j] : -INFINITY;
        double hi = c->v_max[j] > 0.0 ? c->v_max[j] : INFINITY;
        if (isfinite(c->q_lo[j])) lo = fmax(lo, c->limit_gain * (c->q_lo[j] - c->m.q[j]));
        if (isfinite(c->q_hi[j])) hi = fmin(hi, c->limit_gain * (c->q_hi[j] - c->m.q[j]));
        if (lo > hi) lo = hi = 0.5 * (lo + hi);
        c->qxlo[j] = lo;
        c->qxhi[j] = hi;
    }
    int iter = 0;
    int st = itascc_qp_solve(n, nd, H, g, c->qC, QP_MAXM, c->qlo, c->qhi, c->qxlo, c->qxhi,
                             itascc_task.qp_max_iter, x, c->qactive, NULL, &iter, itascc_qp_work(c),
                             itascc_qp_iwork(c));
    c->d.qp_status[l] = st;
    c->d.qp_iterations[l] = iter;
    return st == ITASCC_QP_SOLVED ? 0 : -1;
}

/* The levels in order. A failed first level fails the cycle (safe command); a failed lower
 * level keeps the solution of the levels above it, which meets every hard constraint. */
int itascc_solve_qp(itascc_controller* c) {
    double xprev[NQ + 1];
    for (int j = 0; j < NQ; ++j) xprev[j] = 0.0;
    for (int l = 0; l < NLEV; ++l) { c->d.qp_status[l] = 0; c->d.qp_iterations[l] = 0; }
    c->d.qp_failed_level = -1;
    for (int l = 0; l < NLEV; ++l) {
        if (qp_level(c, l, xprev, c->qx) < 0) {
            c->d.qp_failed_level = l;
            if (l == 0) return -1;
            break;
        }
        memcpy(xprev, c->qx, sizeof(double) * NQ);
    }
    memcpy(c->d.qdot, xprev, sizeof(double) * NQ);
    for (int i = 0; i < NY; ++i) {  /* the binding inequality rows */
        if (c->kind[i] != ITASCC_ROW_INEQUALITY) continue;
        double ax = 0.0, ff = 0.0;
        for (int j = 0; j < NQ; ++j) ax += c->d.A[i + (size_t)j * NY] * c->d.qdot[j];
        for (int j = 0; j < NU; ++j) ff += c->d.B[i + (size_t)j * NY] * c->chi_u_dot[j];
        double lo = c->gain[i] * (c->lower[i] - c->d.y[i]) + fmax(ff, 0.0);
        double hi = c->gain[i] * (c->upper[i] - c->d.y[i]) + fmin(ff, 0.0);
        double tol = 1e-6 * (1.0 + fabs(ax));
        c->d.active[i] = !(c->weight[i] > 0.0) ? 0
                         : (isfinite(c->lower[i]) && ax <= lo + tol) ? -1
                         : (isfinite(c->upper[i]) && ax >= hi - tol) ? 1 : 0;
    }
    for (int l = 0; l < NLEV; ++l) {
        double res = 0.0;
        int rows = 0;
        for (int i = 0; i < NY; ++i) {
            if (c->lev_eff[i] != l || c->kind[i] == ITASCC_ROW_INEQUALITY
                || !(c->d.weight_used[i] > 0.0))
                continue;
            double e = -c->d.b[i];
            for (int j = 0; j < NQ; ++j) e += c->d.A[i + (size_t)j * NY] * c->d.qdot[j];
            res += c->d.weight_used[i] * e * e;
            ++rows;
        }
        c->diag[l].residual = sqrt(res);
        c->diag[l].rows = rows;
    }
    return 0;
}
