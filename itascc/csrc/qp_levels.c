/* The qp controller: one strictly convex QP a priority level and independent block, solved
 * exactly by the dense dual active-set solver of qp_dense.c, on the controller's own memory.
 *
 * Level l of a block over its joint rates x:
 *   min 1/2 x'(sum w_i a_i a_i' + reg W_q) x - (sum w_i b_i a_i)' x
 *   s.t. a_j x = a_j x_prev for the (weighted) equality rows of the levels above,
 *        K (lower - y) + ff <= a_i x <= K (upper - y) + ff for inequality rows up to l,
 *        max(-v_max, K_lim (q_lo - q)) <= x <= min(v_max, K_lim (q_hi - q)).
 * (The acceleration scheme solves the same levels over qdd, with the bounds of
 * itascc_setpoints_acc in rlo, rhi, xlo, xhi.)
 * Below the first level the QP is solved over the null space of the held rows
 * (qp_level_null: x = x_prev + N y, the held rows then met by construction, not added to the
 * active set each cycle), and over x where that does not apply or does not solve.
 * Work per level: O(n^2 m) to form it, then at most qp_max_iter active-set changes of
 * O(n^2) each after one O(n^3) Cholesky.
 */
#include "itascc_rt.h"

#define QP_NULL_RETRY 50  /* cycles of the QP over x after qp_level_null did not solve */

/* Level l > 0 in the null space of the rows the levels above hold: x = xprev + N y, N an
 * orthonormal basis of the null space of the held rows E (E x = E xprev for every such x),
 * and the QP over y alone: min 1/2 y' N'HN y + (N'(H xprev + g))' y subject to the
 * inequality rows and the joint bounds, each a general row C N y within its bounds less
 * C xprev. The same optimum as the QP over x with the held rows as equalities (the levels'
 * strict hierarchy), without adding each of them to the dual active set every cycle: the
 * paper task's second level has nine, on 12 joints (3 left). H, g, qC: the level's, formed
 * by qp_level, qC's rows those of rowsel[0..nd) (held rows, then inequality rows). Returns
 * ITASCC_QP_SOLVED; -1 where it does not apply (nothing held, nothing left, more rows than
 * the QP's work space holds), -2 where it did not solve: the QP over x then solves the
 * level, and reports it. (The start y = 0 is often a degenerate vertex: x_prev
 * has joints of the level above at their bounds, more of them than y has dimensions.) */
static int qp_level_null(itascc_controller* c, int n, const int* rowsel, int nd,
                         const double* xprev, double* x, int* iterations, int* hint,
                         int* hint_m) {
    const double* C = c->qC;  /* row i over the block's joints: C[i + j * QP_MAXM] */
    double* E = c->qE;  /* E' (n x held), column-major, then its QR */
    int held = 0, nineq = 0;
    for (int i = 0; i < nd; ++i) {
        int r = rowsel[i];
        if (c->kind[r] == ITASCC_ROW_INEQUALITY) { ++nineq; continue; }
        if (!(c->d.weight_used[r] > 0.0)) continue;
        if (held >= n) return -1;  /* more held rows than joints: the QP over x decides */
        for (int j = 0; j < n; ++j) E[j + (size_t)held * n] = C[i + (size_t)j * QP_MAXM];
        ++held;
    }
    const int m = nineq + n;  /* rows of the QP over y: the inequalities, then the bounds */
    if (held == 0 || m > QP_MAXM) return -1;
    double* N = c->qN;
    const int k = itascc_null_space(E, n, held, N, itascc_qp_work(c), itascc_qp_iwork(c));
    const int p = n - k;
    if (p == 0) return -1;
    /* Hy = N' H N, gy = N' (H xprev + g) */
    const double* H = c->qH;
    double *HN = c->qHN, *Hy = c->qHy;
    double gy[BLK_MAXQ + 1], hx[BLK_MAXQ + 1];
    for (int i = 0; i < n; ++i) hx[i] = c->qg[i];
    for (int j = 0; j < n; ++j) itascc_axpy(hx, H + (size_t)j * n, xprev[j], n);
    for (int b = 0; b < p; ++b) {
        const double* nb = N + (size_t)b * n;
        double* hb = HN + (size_t)b * n;
        for (int i = 0; i < n; ++i) hb[i] = 0.0;
        for (int j = 0; j < n; ++j) itascc_axpy(hb, H + (size_t)j * n, nb[j], n);
    }
    for (int b = 0; b < p; ++b) {  /* the lower triangle, mirrored: exactly symmetric */
        const double* nb = N + (size_t)b * n;
        gy[b] = itascc_dot(nb, hx, n);
        for (int a = 0; a <= b; ++a)
            Hy[b + (size_t)a * p] = Hy[a + (size_t)b * p] = itascc_dot(nb, HN + (size_t)a * n, n);
    }
    /* the rows: each inequality row C N within [rlo, rhi] - C xprev, then each joint's N row
     * within its bounds less xprev */
    int t = 0;
    for (int i = 0; i < nd; ++i) {
        int r = rowsel[i];
        if (c->kind[r] != ITASCC_ROW_INEQUALITY) continue;
        double ax = 0.0;
        for (int j = 0; j < n; ++j) ax += C[i + (size_t)j * QP_MAXM] * xprev[j];
        for (int b = 0; b < p; ++b) {
            const double* nb = N + (size_t)b * n;
            double s = 0.0;
            for (int j = 0; j < n; ++j) s += C[i + (size_t)j * QP_MAXM] * nb[j];
            c->qCy[t + (size_t)b * QP_MAXM] = s;
        }
        c->qloy[t] = c->rlo[r] - ax;
        c->qhiy[t] = c->rhi[r] - ax;
        ++t;
    }
    for (int j = 0; j < n; ++j, ++t) {
        for (int b = 0; b < p; ++b) c->qCy[t + (size_t)b * QP_MAXM] = N[j + (size_t)b * n];
        c->qloy[t] = c->qxlo[j] - xprev[j];
        c->qhiy[t] = c->qxhi[j] - xprev[j];
    }
    const int key = m + (QP_MAXM + 1) * p;  /* the hint's shape: rows and variables */
    double y[BLK_MAXQ + 1];
    int st = itascc_qp_solve_warm(p, m, Hy, gy, c->qCy, QP_MAXM, c->qloy, c->qhiy, NULL, NULL,
                                  itascc_task.qp_max_iter, *hint_m == key ? hint : NULL, y,
                                  c->qactive, NULL, iterations, itascc_qp_work(c),
                                  itascc_qp_iwork(c));
    if (st != ITASCC_QP_SOLVED) return -2;  /* the QP over x decides */
    memcpy(hint, c->qactive, sizeof(int) * (size_t)(m + p));
    *hint_m = key;
    for (int j = 0; j < n; ++j) {
        double s = xprev[j];
        for (int b = 0; b < p; ++b) s += N[j + (size_t)b * n] * y[b];
        x[j] = s < c->qxlo[j] ? c->qxlo[j] : s > c->qxhi[j] ? c->qxhi[j] : s;  /* rounding */
    }
    return st;
}

/* Level l of block k (joints qj[0..nq), rows yi[0..ny)) over its joint rates x. */
static int qp_level(itascc_controller* c, int blk, const int* qj, int nq, const int* yi, int ny,
                    int l, const double* xprev, double* x, int* iterations) {
    const int n = nq;
    const double* A = c->d.A;
    double* H = c->qH;
    double* g = c->qg;
    for (int k = 0; k < n * n; ++k) H[k] = 0.0;
    for (int j = 0; j < n; ++j) { H[j + j * n] = c->qp_reg * c->wq[qj[j]]; g[j] = 0.0; }
    for (int t = 0; t < ny; ++t) {
        int r = yi[t];
        if (c->lev_eff[r] != l || c->kind[r] == ITASCC_ROW_INEQUALITY
            || !(c->d.weight_used[r] > 0.0))
            continue;
        double w = c->d.weight_used[r];
        int nzi[BLK_MAXQ + 1], nnz = 0;  /* the row's nonzeros: a posture row has one */
        double nzv[BLK_MAXQ + 1];
        for (int j = 0; j < n; ++j) {
            double a = A[r + (size_t)qj[j] * NY];
            if (a != 0.0) { nzi[nnz] = j; nzv[nnz++] = a; }
        }
        if (nnz == n) {  /* a dense row (a task row on every joint): columns of lanes */
            for (int j = 0; j < n; ++j) {
                double aj = w * nzv[j];
                g[j] -= aj * c->d.b[r];
                itascc_axpy(H + (size_t)j * n, nzv, aj, j + 1);
            }
            continue;
        }
        for (int pj = 0; pj < nnz; ++pj) {
            int j = nzi[pj];
            double aj = w * nzv[pj];
            g[j] -= aj * c->d.b[r];
            for (int pi = 0; pi <= pj; ++pi) H[nzi[pi] + j * n] += aj * nzv[pi];
        }
    }
    for (int j = 0; j < n; ++j)
        for (int i = 0; i < j; ++i) H[j + i * n] = H[i + j * n];
    /* constraint rows: the equalities of the levels above, then the inequalities up to l */
    int rowsel[QP_MAXM + 1];
    int nd = 0;
    for (int pass = 0; pass < 2; ++pass)
        for (int t = 0; t < ny; ++t) {
            int r = yi[t];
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
            double a = A[r + (size_t)qj[j] * NY];
            c->qC[i + (size_t)j * QP_MAXM] = a;
            ax += a * xprev[j];
        }
        if (c->kind[r] != ITASCC_ROW_INEQUALITY) {
            /* held at the value the level above reached */
            if (c->d.weight_used[r] > 0.0) { c->qlo[i] = ax; c->qhi[i] = ax; }
            else { c->qlo[i] = -INFINITY; c->qhi[i] = INFINITY; }
        } else {
            c->qlo[i] = c->rlo[r];
            c->qhi[i] = c->rhi[r];
        }
    }
    /* nothing left to this level: the held rows of the levels above fix every joint of the
     * block (full column rank) and the level adds no inequality row */
    if (l > 0) {
        int held = 0, own_ineq = 0;
        for (int i = 0; i < nd; ++i) {
            int r = rowsel[i];
            if (c->kind[r] == ITASCC_ROW_INEQUALITY) { own_ineq |= c->level[r] == l; continue; }
            if (!(c->d.weight_used[r] > 0.0)) continue;
            for (int j = 0; j < n; ++j) c->qrank[held + (size_t)j * nd] = c->qC[i + (size_t)j * QP_MAXM];
            ++held;
        }
        if (!own_ineq && held >= n) {
            /* compact to leading dimension held */
            for (int j = 1; j < n; ++j)
                memmove(c->qrank + (size_t)j * held, c->qrank + (size_t)j * nd, sizeof(double) * held);
            if (itascc_rank(c->qrank, held, n, itascc_qp_work(c)) == n) {  /* work: free here */
                memcpy(x, xprev, sizeof(double) * n);
                *iterations = 0;
                return ITASCC_QP_SOLVED;
            }
        }
    }
    for (int t = 0; t < n; ++t) { c->qxlo[t] = c->xlo[qj[t]]; c->qxhi[t] = c->xhi[qj[t]]; }
    /* warm start: the active set this block's level ended with last cycle, if its rows are
     * the same (qhint_m: their count then; -1 none) */
    int* hint = c->qhint + (size_t)(blk * NLEV + l) * (QP_MAXM + BLK_MAXQ);
    int* hint_m = &c->qhint_m[blk * NLEV + l];
    int* skip = &c->qnull_skip[blk * NLEV + l];  /* cycles left without qp_level_null */
    if (l > 0 && *skip == 0) {
        int st = qp_level_null(c, n, rowsel, nd, xprev, x, iterations, hint, hint_m);
        if (st >= 0) return st;
        if (st == -2) *skip = QP_NULL_RETRY;  /* it did not solve: the QP over x, a while */
    } else if (*skip > 0) {
        --*skip;
    }
    int st = itascc_qp_solve_warm(n, nd, H, g, c->qC, QP_MAXM, c->qlo, c->qhi, c->qxlo,
                                  c->qxhi, itascc_task.qp_max_iter, *hint_m == nd ? hint : NULL,
                                  x, c->qactive, NULL, iterations, itascc_qp_work(c),
                                  itascc_qp_iwork(c));
    if (st == ITASCC_QP_SOLVED) {
        memcpy(hint, c->qactive, sizeof(int) * (size_t)(nd + n));
        *hint_m = nd;
    } else {
        *hint_m = -1;
    }
    return st;
}

/* After the solve: row i (with a x = ax) sets its binding flag (inequality rows) or adds to
 * its level's residual. */
static void finish_row(itascc_controller* c, int i, double ax) {
    if (c->kind[i] == ITASCC_ROW_INEQUALITY) {
        double lo = c->rlo[i], hi = c->rhi[i];
        double tol = 1e-6 * (1.0 + fabs(ax));
        c->d.active[i] = !(c->weight[i] > 0.0) ? 0
                         : (isfinite(c->lower[i]) && ax <= lo + tol) ? -1
                         : (isfinite(c->upper[i]) && ax >= hi - tol) ? 1 : 0;
        return;
    }
    int l = c->lev_eff[i];
    if (l < 0 || l >= NLEV || !(c->d.weight_used[i] > 0.0)) return;
    double e = ax - c->d.b[i];
    c->diag[l].residual += c->d.weight_used[i] * e * e;
    c->diag[l].rows++;
}

/* The levels in order, block by block (independent at every level). In a block, a failed
 * first level fails the cycle (safe command); a failed lower level keeps the solution of the
 * levels above it, which meets every hard constraint. Per level, qp_status is solved when
 * every block solved it, else the first failure's status (unsolved: not reached);
 * qp_iterations sums the blocks'. */
int itascc_solve_qp(itascc_controller* c) {
    const itascc_task_desc* T = &itascc_task;
    int nsolved[NLEV + 1];
    for (int l = 0; l < NLEV; ++l) {
        c->d.qp_status[l] = ITASCC_QP_UNSOLVED;
        c->d.qp_iterations[l] = 0;
        nsolved[l] = 0;
    }
    c->d.qp_failed_level = -1;
    if (!ITASCC_SCHEME_ACC) itascc_velocity_bounds(c);
    for (int j = 0; j < NQ; ++j) c->d.qdot[j] = 0.0;  /* joints that no row moves */
    for (int k = 0; k < NBLK; ++k) {
        const itascc_block bk = itascc_block_of(k);
        const int *qj = bk.q, *yi = bk.y;
        const int nq = bk.nq, ny = bk.ny;
        for (int j = 0; j < nq; ++j) c->bxprev[j] = 0.0;
        for (int l = 0; l < NLEV; ++l) {
            int iter = 0;
            int st = qp_level(c, k, qj, nq, yi, ny, l, c->bxprev, c->bx, &iter);
            c->d.qp_iterations[l] += iter;
            if (st != ITASCC_QP_SOLVED) {
                if (c->d.qp_status[l] == ITASCC_QP_UNSOLVED) c->d.qp_status[l] = st < 0 ? 0 : st;
                if (c->d.qp_failed_level < 0 || l < c->d.qp_failed_level) c->d.qp_failed_level = l;
                if (l == 0) return -1;
                break;
            }
            nsolved[l]++;
            memcpy(c->bxprev, c->bx, sizeof(double) * nq);
        }
        for (int j = 0; j < nq; ++j) c->d.qdot[qj[j]] = c->bxprev[j];
    }
    /* joints that no row moves: the rate nearest 0 within their velocity and position
     * limits (a joint beyond a limit is driven back, as the whole-problem QP did) */
    int in_block[NQ + 1];
    for (int j = 0; j < NQ; ++j) in_block[j] = 0;
    for (int t = 0; t < T->blk_q0[NBLK]; ++t) in_block[T->blk_q[t]] = 1;
    for (int j = 0; j < NQ; ++j) {
        if (in_block[j]) continue;
        double lo = c->xlo[j], hi = c->xhi[j];
        c->d.qdot[j] = lo > 0.0 ? lo : hi < 0.0 ? hi : 0.0;
    }
    for (int l = 0; l < NLEV; ++l) {
        if (nsolved[l] == NBLK) c->d.qp_status[l] = ITASCC_QP_SOLVED;
        c->diag[l].residual = 0.0;
        c->diag[l].rows = 0;
    }
    for (int k = 0; k < NBLK; ++k) {
        const itascc_block bk = itascc_block_of(k);
        const int *qj = bk.q, *yi = bk.y;
        const int nq = bk.nq, ny = bk.ny;
        if (BLK_WHOLE) {  /* every row in order: A qdot by columns, each sum in j's order */
            double ax[NY + 1];
            for (int t = 0; t < ny; ++t) ax[t] = 0.0;
            for (int j = 0; j < nq; ++j) itascc_axpy(ax, c->d.A + (size_t)qj[j] * NY, c->d.qdot[qj[j]], ny);
            for (int t = 0; t < ny; ++t) finish_row(c, t, ax[t]);
            continue;
        }
        for (int t = 0; t < ny; ++t) {
            double ax = 0.0;
            for (int j = 0; j < nq; ++j) ax += c->d.A[yi[t] + (size_t)qj[j] * NY] * c->d.qdot[qj[j]];
            finish_row(c, yi[t], ax);
        }
    }
    for (int f = 0; f < NFREE_Y; ++f) finish_row(c, T->free_y[f], 0.0);  /* rows on no joint */
    for (int l = 0; l < NLEV; ++l) c->diag[l].residual = sqrt(c->diag[l].residual);
    return 0;
}
