/* Model update and estimation: the "M+E" block of the iTASC scheme, in the same cycle as the
 * control law.
 *   predict   chi_u with each group's motion model (constant: random walk; constant velocity:
 *             chi_u_dot a random walk), P <- F P F' + Q;
 *   correct   with the measurements present this cycle (NaN: no row), z_hat = h(q, chi_f, chi_u)
 *             and H_u = dh/dchi_u - dh/dchi_f J_f^-1 J_u from the generated functions; rows whose
 *             innovation exceeds their Mahalanobis gate are rejected; Joseph-form update;
 *             a row gated for its regain_after cycles is re-acquired if it agrees with the
 *             cycle's other rows (itascc_est_correct).
 * (The re-closure of the loops and the contour frames' absorption are in controller.c.)
 * A group that no used measurement informed for reset_after seconds returns to its prior.
 * Work: O(NX^2 NZ + NZ^3) flops a correction, no iteration.
 */
#include "itascc_rt.h"

/* The rates of a group (-1: all groups) restart from zero and its covariance from the prior,
 * its mean staying where it is. Also what a group whose measurement came back after a run of
 * gated cycles gets: the world jumped (the closest person switched), and keeping the mean (h
 * and H_u were evaluated there) the correction takes the new value as it is instead of
 * reading the jump as a velocity. */
void itascc_est_inflate(itascc_estimator* e, int group) {
    for (int i = 0; i < NU; ++i) {
        if (group >= 0 && itascc_task.group_of[i] != group) continue;
        e->xv[i] = 0.0;
        int a[2] = {i, itascc_task.vel_index[i]};
        for (int k = 0; k < 2; ++k) {
            if (a[k] < 0) continue;
            for (int j = 0; j < NX; ++j) { e->P[a[k] + (size_t)j * NX] = 0.0; e->P[j + (size_t)a[k] * NX] = 0.0; }
            e->P[a[k] + (size_t)a[k] * NX] = e->sigma0[i] * e->sigma0[i];
        }
    }
}

/* A group (-1: all groups) back on its prior: mean0, zero rates, sigma0. */
void itascc_est_prior(itascc_estimator* e, double* chi_u, int only_group) {
    for (int i = 0; i < NU; ++i)
        if (only_group < 0 || itascc_task.group_of[i] == only_group) chi_u[i] = e->mean0[i];
    itascc_est_inflate(e, only_group);
}

/* x <- F x + dt u, P <- F P F' + Q with F = I + dt E, E: rate -> value; u: the known rates
 * of constant-model coordinates (the curvature feed-forward), zero elsewhere */
void itascc_est_predict(itascc_estimator* e, double* chi_u, double dt, const double* u) {
    if (dt <= 0.0) return;
    for (int i = 0; i < NU; ++i) {
        int v = itascc_task.vel_index[i];
        chi_u[i] += dt * (v >= 0 ? e->xv[i] : u[i]);
    }
    for (int i = 0; i < NU; ++i) {  /* rows: P <- F P */
        int v = itascc_task.vel_index[i];
        if (v < 0) continue;
        for (int j = 0; j < NX; ++j) e->P[i + (size_t)j * NX] += dt * e->P[v + (size_t)j * NX];
    }
    for (int i = 0; i < NU; ++i) {  /* columns: P <- P F' */
        int v = itascc_task.vel_index[i];
        if (v < 0) continue;
        for (int j = 0; j < NX; ++j) e->P[j + (size_t)i * NX] += dt * e->P[j + (size_t)v * NX];
    }
    for (int i = 0; i < NU; ++i) {
        double q2 = e->qn[i] * e->qn[i];
        int v = itascc_task.vel_index[i];
        if (v < 0) {
            e->P[i + (size_t)i * NX] += q2 * dt;
        } else {  /* white noise on the rate: the discretised constant-velocity model */
            e->P[i + (size_t)i * NX] += q2 * dt * dt * dt / 3.0;
            e->P[i + (size_t)v * NX] += q2 * dt * dt / 2.0;
            e->P[v + (size_t)i * NX] += q2 * dt * dt / 2.0;
            e->P[v + (size_t)v * NX] += q2 * dt;
        }
    }
}

/* Cholesky of the m x m SPD matrix A (column-major) in place; 0 on success. */
static int chol(double* A, int m) {
    for (int j = 0; j < m; ++j) {
        double d = A[j + j * m];
        for (int k = 0; k < j; ++k) d -= A[j + k * m] * A[j + k * m];
        if (!(d > 0.0)) return -1;
        d = sqrt(d);
        A[j + j * m] = d;
        for (int i = j + 1; i < m; ++i) {
            double s = A[i + j * m];
            for (int k = 0; k < j; ++k) s -= A[i + k * m] * A[j + k * m];
            A[i + j * m] = s / d;
        }
    }
    return 0;
}

/* X <- (L L')^-1 X for p right-hand sides, entry (i, a) at X[a + i ld] (a vector: p = ld =
 * 1), the right-hand sides innermost: each solved by the same operations in the same order
 * as alone */
static void chol_solve(const double* L, int m, double* X, int ld, int p) {
    for (int i = 0; i < m; ++i) {  /* L Y = X */
        double* xi = X + (size_t)i * ld;
        for (int k = 0; k < i; ++k) itascc_axpy(xi, X + (size_t)k * ld, -L[i + k * m], p);
        const double lii = L[i + i * m];
        for (int a = 0; a < p; ++a) xi[a] /= lii;
    }
    for (int i = m - 1; i >= 0; --i) {  /* L' X = Y */
        double* xi = X + (size_t)i * ld;
        for (int k = i + 1; k < m; ++k) itascc_axpy(xi, X + (size_t)k * ld, -L[k + i * m], p);
        const double lii = L[i + i * m];
        for (int a = 0; a < p; ++a) xi[a] /= lii;
    }
}

/* The innovation variance of row i at the current P: H_i P H_i' + R_i. */
static double row_var(const itascc_estimator* e, int i) {
    double s = e->z_sigma[i] * e->z_sigma[i];
    const int* nz = e->hnz + (size_t)i * NU;
    for (int ka = 0; ka < e->hn[i]; ++ka) {
        const int a = nz[ka];
        for (int kb = 0; kb < e->hn[i]; ++kb) {
            const int b = nz[kb];
            s += e->H[i + (size_t)a * NZ] * e->P[a + (size_t)b * NX] * e->H[i + (size_t)b * NZ];
        }
    }
    return s;
}

/* Each row's nonzero columns of H (a measurement reads a few of chi_u): the products with H
 * below run over them alone, the same sums without their zero terms. */
static void h_pattern(itascc_estimator* e) {
    for (int i = 0; i < NZ; ++i) {
        int n = 0;
        for (int b = 0; b < NU; ++b)
            if (e->H[i + (size_t)b * NZ] != 0.0) e->hnz[(size_t)i * NU + n++] = b;
        e->hn[i] = n;
    }
}

/* Whether rows i and j inform a common group (nonzero H_u columns of the same group). */
static int share_group(const itascc_estimator* e, int i, int j) {
    const int *ni = e->hnz + (size_t)i * NU, *nj = e->hnz + (size_t)j * NU;
    for (int ka = 0; ka < e->hn[i]; ++ka)
        for (int kb = 0; kb < e->hn[j]; ++kb)
            if (itascc_task.group_of[ni[ka]] == itascc_task.group_of[nj[kb]]) return 1;
    return 0;
}

static void inflate_row_groups(itascc_estimator* e, int i) {
    for (int kb = 0; kb < e->hn[i]; ++kb)
        itascc_est_inflate(e, itascc_task.group_of[e->hnz[(size_t)i * NU + kb]]);
}

static int update_rows(itascc_estimator* e, double* chi_u, const int* rows, int m, double t);

/* The correction with the rows of z that are present and pass their gate. e->zhat and e->H
 * hold h and H_u at the predicted state. Returns -1 if S is not positive definite.
 *
 * Re-acquisition: a row gated for its regain_after consecutive cycles (the measurement's own,
 * else the task's) is a candidate: a persistent innovation may mean the world moved (the
 * closest person switched) or that the sensor is wrong (a drifting bias). A candidate that
 * shares no uncertainty group with this cycle's used rows has nothing to be checked against
 * and is taken, its groups' covariance restarted (the world jumped: the new value as it is,
 * not read as a velocity). One that shares a group with used rows is checked against them:
 * its groups restarted, the used rows correct the state, and if they determine the
 * candidate's prediction (its variance H_i P H_i' at least halved by them; else it is taken,
 * as with nothing to check against) the candidate's innovation against that state
 * (linearised: nu - H_i dchi) must be within its gate under the corrected covariance. Taken: the cycle's correction is the used rows with the candidate, from the
 * predicted state with its groups restarted. Refused: the candidate stays gated (its run
 * goes on, it is checked again next cycle) and the state is corrected by the used rows
 * alone, as if it had not been a candidate. */
int itascc_est_correct(itascc_estimator* e, double* chi_u, const double* z, double t) {
    int rows[NZ + 1], cand[NZ + 1];
    int m = 0, nc = 0;
    e->nis = 0.0;
    h_pattern(e);
    for (int i = 0; i < NZ; ++i) {
        e->innov[i] = NAN;
        if (isnan(z[i])) { e->used[i] = 0; continue; }
        double nu = z[i] - e->zhat[i];
        if (itascc_task.z_angle[i]) nu = itascc_wrap(nu);
        double s = row_var(e, i);
        e->innov[i] = nu;
        if (nu * nu > e->z_gate[i] * e->z_gate[i] * s) {
            int regain = itascc_task.z_regain[i] >= 0 ? itascc_task.z_regain[i] : e->regain;
            e->used[i] = 2;
            if (regain > 0 && e->gated_run[i] >= regain) cand[nc++] = i;
            else e->gated_run[i]++;
            continue;
        }
        e->gated_run[i] = 0;
        e->used[i] = 1;
        rows[m++] = i;
    }
    if (nc > 0) {
        int take[NZ + 1], nt = 0, checked[NZ + 1], nk = 0;
        for (int c = 0; c < nc; ++c) {
            int i = cand[c], shared = 0;
            for (int k = 0; k < m && !shared; ++k) shared = share_group(e, i, rows[k]);
            if (shared) checked[nk++] = i;
            else take[nt++] = i;
        }
        if (nk > 0) {  /* the check: the used rows from the state with its groups restarted */
            double u0[NU + 1], xv0[NU + 1], P0[NX * NX + 1], last0[NGROUPS + 1];
            int used0[NZ + 1];
            memcpy(used0, e->used, sizeof(int) * NZ);
            memcpy(u0, chi_u, sizeof(double) * NU);
            memcpy(xv0, e->xv, sizeof(double) * NU);
            memcpy(P0, e->P, sizeof(double) * NX * NX);
            memcpy(last0, e->last_info, sizeof(double) * NGROUPS);
            for (int c = 0; c < nk; ++c) inflate_row_groups(e, checked[c]);
            double prior[NZ + 1];  /* H_i P H_i' with the groups restarted, before the rows */
            for (int c = 0; c < nk; ++c) prior[c] = row_var(e, checked[c]) - e->z_sigma[checked[c]] * e->z_sigma[checked[c]];
            int ok = update_rows(e, chi_u, rows, m, t) == 0;
            for (int c = 0; c < nk; ++c) {
                int i = checked[c];
                double r2 = e->z_sigma[i] * e->z_sigma[i], s = row_var(e, i);
                if (!(s - r2 < 0.5 * prior[c])) { take[nt++] = i; continue; }  /* not informed */
                double nu = e->innov[i];
                for (int a = 0; a < NU; ++a) nu -= e->H[i + (size_t)a * NZ] * (chi_u[a] - u0[a]);
                if (itascc_task.z_angle[i]) nu = itascc_wrap(nu);
                if (ok && nu * nu <= e->z_gate[i] * e->z_gate[i] * s) take[nt++] = i;
                else { e->gated_run[i]++; e->refused++; }
            }
            memcpy(chi_u, u0, sizeof(double) * NU);
            memcpy(e->xv, xv0, sizeof(double) * NU);
            memcpy(e->P, P0, sizeof(double) * NX * NX);
            memcpy(e->last_info, last0, sizeof(double) * NGROUPS);
            memcpy(e->used, used0, sizeof(int) * NZ);
            e->nis = 0.0;
        }
        for (int c = 0; c < nt; ++c) {
            int i = take[c];
            inflate_row_groups(e, i);
            e->gated_run[i] = 0;
            e->used[i] = 1;
            e->reacquired++;
        }
        /* the rows in z's order again, the re-acquired among them */
        m = 0;
        for (int i = 0; i < NZ; ++i) if (e->used[i] == 1) rows[m++] = i;
        /* the innovations of the re-acquired rows are unchanged (h, H at the prediction) */
    }
    return update_rows(e, chi_u, rows, m, t);
}

/* The Kalman update with the given rows (innovations in e->innov). */
static int update_rows(itascc_estimator* e, double* chi_u, const int* rows, int m, double t) {
    if (m <= 0 || m > NZ) m = 0;
    e->n_used = m;
    if (m == 0) return 0;
    /* PHt = P H_m' (NX x m); S = H_m P H_m' + R */
    double PHt[NX * NZ + 1], S[NZ * NZ + 1], L[NZ * NZ + 1], K[NX * NZ + 1], nu[NZ + 1];
    for (int k = 0; k < m; ++k) {  /* by columns of P: the sums' order as by rows */
        const int i = rows[k], *nz = e->hnz + (size_t)i * NU;
        double* pk = PHt + (size_t)k * NX;
        for (int a = 0; a < NX; ++a) pk[a] = 0.0;
        for (int kb = 0; kb < e->hn[i]; ++kb)
            itascc_axpy(pk, e->P + (size_t)nz[kb] * NX, e->H[i + (size_t)nz[kb] * NZ], NX);
    }
    for (int k = 0; k < m; ++k) {
        const int i = rows[k], *nz = e->hnz + (size_t)i * NU;
        for (int l = 0; l < m; ++l) {
            double s = (k == l) ? e->z_sigma[i] * e->z_sigma[i] : 0.0;
            for (int kb = 0; kb < e->hn[i]; ++kb) {
                const int b = nz[kb];
                s += e->H[i + (size_t)b * NZ] * PHt[b + (size_t)l * NX];
            }
            S[k + l * m] = s;
        }
    }
    memcpy(e->S, S, sizeof(double) * m * m);
    memcpy(L, S, sizeof(double) * m * m);
    if (chol(L, m) < 0) {
        for (int k = 0; k < m; ++k) e->used[rows[k]] = 0;  /* nothing applied */
        return -1;
    }
    for (int k = 0; k < m; ++k) nu[k] = e->innov[rows[k]];
    double w[NZ + 1];
    memcpy(w, nu, sizeof(double) * m);
    chol_solve(L, m, w, 1, 1);
    for (int k = 0; k < m; ++k) e->nis += nu[k] * w[k];
    /* K = PHt S^-1, S K' = PHt': the NX right-hand sides (PHt's rows) at once */
    memcpy(K, PHt, sizeof(double) * NX * (size_t)m);
    chol_solve(L, m, K, NX, NX);
    double dx[NX + 1];
    for (int a = 0; a < NX; ++a) dx[a] = 0.0;
    for (int k = 0; k < m; ++k) itascc_axpy(dx, K + (size_t)k * NX, nu[k], NX);
    for (int a = 0; a < NU; ++a) chi_u[a] += dx[a];
    for (int i = 0; i < NU; ++i)
        if (itascc_task.vel_index[i] >= 0) e->xv[i] += dx[itascc_task.vel_index[i]];
    /* Joseph form: P <- (I - K H) P (I - K H)' + K R K', with I - K H the identity less a
     * rank-m term: T = (I - K H) P = P - K (P H')' and T (I - K H)' = T - (T H') K', each an
     * O(NX^2 m) update where the full products were O(NX^3) */
    double T[NX * NX + 1], TH[NX * NZ + 1];
    for (int b = 0; b < NX; ++b) {  /* column by column, each entry's sum in k's order */
        double* tb = T + (size_t)b * NX;
        const double* pb = e->P + (size_t)b * NX;
        for (int a = 0; a < NX; ++a) tb[a] = pb[a];
        for (int k = 0; k < m; ++k) itascc_axpy(tb, K + (size_t)k * NX, -PHt[b + (size_t)k * NX], NX);
    }
    for (int l = 0; l < m; ++l) {
        const int i = rows[l], *nz = e->hnz + (size_t)i * NU;
        double* tl = TH + (size_t)l * NX;
        for (int a = 0; a < NX; ++a) tl[a] = 0.0;
        for (int kb = 0; kb < e->hn[i]; ++kb)
            itascc_axpy(tl, T + (size_t)nz[kb] * NX, e->H[i + (size_t)nz[kb] * NZ], NX);
    }
    double KR[NX * NZ + 1];  /* K R - T H' */
    for (int k = 0; k < m; ++k) {
        const double r2 = e->z_sigma[rows[k]] * e->z_sigma[rows[k]];
        for (int a = 0; a < NX; ++a)
            KR[a + (size_t)k * NX] = K[a + (size_t)k * NX] * r2 - TH[a + (size_t)k * NX];
    }
    for (int b = 0; b < NX; ++b) {  /* the lower triangle by columns, mirrored */
        double* pb = e->P + (size_t)b * NX;
        const double* tb = T + (size_t)b * NX;
        for (int a = b; a < NX; ++a) pb[a] = tb[a];
        for (int k = 0; k < m; ++k) itascc_axpy(pb + b, KR + (size_t)k * NX + b, K[b + (size_t)k * NX], NX - b);
        for (int a = b + 1; a < NX; ++a) e->P[b + (size_t)a * NX] = pb[a];
    }
    /* which groups this correction informed */
    for (int k = 0; k < m; ++k)
        for (int kb = 0; kb < e->hn[rows[k]]; ++kb)
            e->last_info[itascc_task.group_of[e->hnz[(size_t)rows[k] * NU + kb]]] = t;
    return 0;
}
