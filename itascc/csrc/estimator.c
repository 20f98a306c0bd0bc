/* Model update and estimation: the "M+E" block of the iTASC scheme, in the same cycle as the
 * control law.
 *   predict   chi_u with each group's motion model (constant: random walk; constant velocity:
 *             chi_u_dot a random walk), P <- F P F' + Q;
 *   correct   with the measurements present this cycle (NaN: no row), z_hat = h(q, chi_f, chi_u)
 *             and H_u = dh/dchi_u - dh/dchi_f J_f^-1 J_u from the generated functions; rows whose
 *             innovation exceeds their Mahalanobis gate are rejected; Joseph-form update.
 * (The re-closure of the loops and the contour frames' absorption are in controller.c.)
 * A group that no used measurement informed for reset_after seconds returns to its prior.
 * Work: O(NX^3 + NX^2 NZ) flops a correction, no iteration.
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

/* x <- (L L')^-1 x */
static void chol_solve(const double* L, int m, double* x) {
    for (int i = 0; i < m; ++i) {
        double s = x[i];
        for (int k = 0; k < i; ++k) s -= L[i + k * m] * x[k];
        x[i] = s / L[i + i * m];
    }
    for (int i = m - 1; i >= 0; --i) {
        double s = x[i];
        for (int k = i + 1; k < m; ++k) s -= L[k + i * m] * x[k];
        x[i] = s / L[i + i * m];
    }
}

/* The correction with the rows of z that are present and pass their gate. e->zhat and e->H
 * hold h and H_u at the predicted state. Returns -1 if S is not positive definite. */
int itascc_est_correct(itascc_estimator* e, double* chi_u, const double* z, double t) {
    int rows[NZ + 1];
    int m = 0;
    e->nis = 0.0;
    for (int i = 0; i < NZ; ++i) {  /* re-acquisition after a run of gated cycles */
        if (isnan(z[i]) || e->regain <= 0 || e->gated_run[i] < e->regain) continue;
        for (int b = 0; b < NU; ++b)
            if (e->H[i + (size_t)b * NZ] != 0.0) itascc_est_inflate(e, itascc_task.group_of[b]);
    }
    for (int i = 0; i < NZ; ++i) {
        e->innov[i] = NAN;
        if (isnan(z[i])) { e->used[i] = 0; continue; }
        double nu = z[i] - e->zhat[i];
        if (itascc_task.z_angle[i]) nu = itascc_wrap(nu);
        double s = e->z_sigma[i] * e->z_sigma[i];
        for (int a = 0; a < NU; ++a)
            for (int b = 0; b < NU; ++b)
                s += e->H[i + (size_t)a * NZ] * e->P[a + (size_t)b * NX] * e->H[i + (size_t)b * NZ];
        e->innov[i] = nu;
        if (nu * nu > e->z_gate[i] * e->z_gate[i] * s
            && (e->regain <= 0 || e->gated_run[i] < e->regain)) {
            e->used[i] = 2;
            e->gated_run[i]++;
            continue;
        }
        e->gated_run[i] = 0;
        e->used[i] = 1;
        rows[m++] = i;
    }
    e->n_used = m;
    if (m == 0) return 0;
    /* PHt = P H_m' (NX x m); S = H_m P H_m' + R */
    double PHt[NX * NZ + 1], S[NZ * NZ + 1], L[NZ * NZ + 1], K[NX * NZ + 1], nu[NZ + 1];
    for (int k = 0; k < m; ++k)
        for (int a = 0; a < NX; ++a) {
            double s = 0.0;
            for (int b = 0; b < NU; ++b) s += e->P[a + (size_t)b * NX] * e->H[rows[k] + (size_t)b * NZ];
            PHt[a + (size_t)k * NX] = s;
        }
    for (int k = 0; k < m; ++k)
        for (int l = 0; l < m; ++l) {
            double s = (k == l) ? e->z_sigma[rows[k]] * e->z_sigma[rows[k]] : 0.0;
            for (int b = 0; b < NU; ++b) s += e->H[rows[k] + (size_t)b * NZ] * PHt[b + (size_t)l * NX];
            S[k + l * m] = s;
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
    chol_solve(L, m, w);
    for (int k = 0; k < m; ++k) e->nis += nu[k] * w[k];
    /* K = PHt S^-1, row by row */
    for (int a = 0; a < NX; ++a) {
        double r[NZ + 1];
        for (int k = 0; k < m; ++k) r[k] = PHt[a + (size_t)k * NX];
        chol_solve(L, m, r);
        for (int k = 0; k < m; ++k) K[a + (size_t)k * NX] = r[k];
    }
    for (int a = 0; a < NX; ++a) {
        double dx = 0.0;
        for (int k = 0; k < m; ++k) dx += K[a + (size_t)k * NX] * nu[k];
        if (a < NU) chi_u[a] += dx;
        else for (int i = 0; i < NU; ++i) if (itascc_task.vel_index[i] == a) e->xv[i] += dx;
    }
    /* Joseph form: P <- (I - K H) P (I - K H)' + K R K' */
    double IKH[NX * NX + 1], T[NX * NX + 1];
    for (int a = 0; a < NX; ++a)
        for (int b = 0; b < NX; ++b) {
            double s = (a == b) ? 1.0 : 0.0;
            if (b < NU)
                for (int k = 0; k < m; ++k) s -= K[a + (size_t)k * NX] * e->H[rows[k] + (size_t)b * NZ];
            IKH[a + (size_t)b * NX] = s;
        }
    for (int a = 0; a < NX; ++a)
        for (int b = 0; b < NX; ++b) {
            double s = 0.0;
            for (int k = 0; k < NX; ++k) s += IKH[a + (size_t)k * NX] * e->P[k + (size_t)b * NX];
            T[a + (size_t)b * NX] = s;
        }
    for (int a = 0; a < NX; ++a)
        for (int b = 0; b <= a; ++b) {
            double s = 0.0;
            for (int k = 0; k < NX; ++k) s += T[a + (size_t)k * NX] * IKH[b + (size_t)k * NX];
            for (int k = 0; k < m; ++k) {
                double r2 = e->z_sigma[rows[k]] * e->z_sigma[rows[k]];
                s += K[a + (size_t)k * NX] * r2 * K[b + (size_t)k * NX];
            }
            e->P[a + (size_t)b * NX] = s;
            e->P[b + (size_t)a * NX] = s;
        }
    /* which groups this correction informed */
    for (int k = 0; k < m; ++k)
        for (int b = 0; b < NU; ++b)
            if (e->H[rows[k] + (size_t)b * NZ] != 0.0) e->last_info[itascc_task.group_of[b]] = t;
    return 0;
}
