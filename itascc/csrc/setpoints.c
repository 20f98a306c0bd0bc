/* Setpoints of the constraint rows: the desired-value profiles, the right-hand sides
 *     b_i = ydot_d,i + K_i (y_d,i - y_i) + (B chi_u_dot)_i      (rate rows: no feedback term)
 * the inequality rows switched with hysteresis (pinv), and the uniform velocity scaling. */
#include "itascc_rt.h"

/* The profile's value, rate and second derivative (a table's is 0 between its points). */
void itascc_profile_eval2(const itascc_controller* c, int i, double t, double* v, double* dv,
                          double* ddv) {
    const double* pp = c->prof_par + 4 * i;
    *ddv = 0.0;
    switch (c->prof[i]) {
    case ITASCC_PROFILE_RAMP:
        *v = pp[0] + pp[1] * t; *dv = pp[1];
        break;
    case ITASCC_PROFILE_SINE: {
        double om = 2.0 * M_PI * pp[2];
        *v = pp[0] + pp[1] * sin(om * t + pp[3]);
        *dv = pp[1] * om * cos(om * t + pp[3]);
        *ddv = -om * om * (*v - pp[0]);
        break;
    }
    case ITASCC_PROFILE_TABLE: {
        int n = c->tab_len[i];
        if (n < 2 || c->tab_off[i] < 0 || c->tab_off[i] + n > TAB_MAX) {  /* never read past */
            *v = NAN; *dv = NAN;
            break;
        }
        const double* T = c->tab + 2 * c->tab_off[i];
        if (t <= T[0]) { *v = T[1]; *dv = 0.0; }
        else if (t >= T[2 * (n - 1)]) { *v = T[2 * n - 1]; *dv = 0.0; }
        else {
            int k = 0;
            while (k < n - 2 && t >= T[2 * (k + 1)]) ++k;
            double s = (T[2 * k + 3] - T[2 * k + 1]) / (T[2 * k + 2] - T[2 * k]);
            *v = T[2 * k + 1] + s * (t - T[2 * k]);
            *dv = s;
        }
        break;
    }
    default:
        *v = pp[0]; *dv = 0.0;
    }
}

/* The profile's value and rate (itascc_profile_eval2's; a constant's, the common case,
 * without the call) */
static inline void profile_eval(const itascc_controller* c, int i, double t, double* v,
                                double* dv) {
    double ddv;
    if (c->prof[i] == ITASCC_PROFILE_CONSTANT) { *v = c->prof_par[4 * i]; *dv = 0.0; }
    else itascc_profile_eval2(c, i, t, v, dv, &ddv);
}

/* The uncertainty coordinates that move (chi_u_dot nonzero: few, often none) into nz;
 * returns their count. */
static int moving_u(const itascc_controller* c, int* nz) {
    int n = 0;
    for (int j = 0; j < NU; ++j) if (c->chi_u_dot[j] != 0.0) nz[n++] = j;
    return n;
}

/* (B chi_u_dot)_i over the moving coordinates nz[0..n) (the others' terms are zero) */
static double b_udot(const itascc_controller* c, int i, const int* nz, int n) {
    double ff = 0.0;
    for (int k = 0; k < n; ++k) ff += c->d.B[i + (size_t)nz[k] * NY] * c->chi_u_dot[nz[k]];
    return ff;
}

/* Row i in play at its level and weight, no desired value yet. */
static void row_start(itascc_controller* c, int i) {
    c->lev_eff[i] = c->level[i];
    c->d.weight_used[i] = c->weight[i];
    c->d.y_d[i] = NAN;
    c->d.ydot_d[i] = NAN;
}

/* Row i out of play (no kind). */
static void row_off(itascc_controller* c, int i) {
    c->d.b[i] = 0.0;
    c->d.weight_used[i] = 0.0;
    c->lev_eff[i] = -1;
}

/* An output as its bounds read it: an angle's representative within pi of its bound (of
 * the middle of its band, with both), where its value may lie turns away (a feature that the
 * loop closure took round, an angle that rotated through pi); anything else as it is. */
static double bound_view(const itascc_controller* c, int i, double y) {
    if (!itascc_task.y_angle[i] || !isfinite(y)) return y;  /* inf, NaN: as they are */
    const double lo = c->lower[i], hi = c->upper[i];
    const double ref = isfinite(lo) && isfinite(hi) ? 0.5 * (lo + hi)
                       : isfinite(lo) ? lo : isfinite(hi) ? hi : y;
    return ref + itascc_wrap(y - ref);
}

/* Right-hand sides b_i and the rows in play this cycle (pinv: inequality rows switched on
 * and off with a hysteresis band, as in the paper). */
void itascc_setpoints(itascc_controller* c, double t) {
    int nzu[NU + 1] = {0};  /* written before read; zeroed for gcc's flow analysis under -fsanitize */
    const int nu = moving_u(c, nzu);
    for (int i = 0; i < NY; ++i) {
        double ff = b_udot(c, i, nzu, nu);  /* (B chi_u_dot)_i */
        double y = c->d.y[i], v, dv;
        row_start(c, i);
        switch (c->kind[i]) {
        case ITASCC_ROW_EQUAL: {
            profile_eval(c, i, t, &v, &dv);
            c->d.y_d[i] = v; c->d.ydot_d[i] = dv;
            double e = itascc_task.y_angle[i] ? itascc_wrap(v - y) : v - y;
            double fb = c->gain[i] * e;
            /* a sudden error (the closest person switched) is closed at a bounded rate */
            if (c->max_rate[i] > 0.0) fb = itascc_fmax(-c->max_rate[i], itascc_fmin(c->max_rate[i], fb));
            c->d.b[i] = dv + fb + ff;
            break;
        }
        case ITASCC_ROW_RATE:
            profile_eval(c, i, t, &v, &dv);
            c->d.ydot_d[i] = v;
            c->d.b[i] = v + ff;
            break;
        case ITASCC_ROW_INEQUALITY: {
            int a = c->d.active[i];
            double lo = c->lower[i], hi = c->upper[i];
            y = bound_view(c, i, y);
            if (isfinite(lo) && y < lo) a = -1;
            else if (isfinite(hi) && y > hi) a = 1;
            else if (a == -1 && y > lo + c->band[i]) a = 0;
            else if (a == 1 && y < hi - c->band[i]) a = 0;
            if (!(c->weight[i] > 0.0)) a = 0;
            c->d.active[i] = a;
            double target = a < 0 ? lo : hi;
            /* the feed-forward only resists the environment pushing y through its bound: a
             * person walking away must be let go, or the row would hold y at the bound and
             * never release */
            double ffi = a < 0 ? itascc_fmax(ff, 0.0) : itascc_fmin(ff, 0.0);
            double fb = c->gain[i] * (target - y);
            if (c->max_rate[i] > 0.0) fb = itascc_fmax(-c->max_rate[i], itascc_fmin(c->max_rate[i], fb));
            c->d.b[i] = a != 0 ? fb + ffi : 0.0;
            c->d.y_d[i] = a != 0 ? target : NAN;
            if (c->solver == ITASCC_SOLVER_PINV && a == 0) c->d.weight_used[i] = 0.0;
            break;
        }
        default:
            row_off(c, i);
        }
    }
}

/* The velocity pinv's bounds: the joints' velocity limits. (Its position limits stay the
 * plant's: held at K_lim (q_lim - q) by the pinv, a joint at its limit that the rows need
 * left them near singular over the other joints, whose solution then swung them at up to
 * their velocity limits from cycle to cycle; the QP keeps them as bounds.) */
void itascc_pinv_velocity_bounds(itascc_controller* c) {
    for (int j = 0; j < NQ; ++j) {
        c->xlo[j] = c->v_max[j] > 0.0 ? -c->v_max[j] : -INFINITY;
        c->xhi[j] = c->v_max[j] > 0.0 ? c->v_max[j] : INFINITY;
    }
}

/* The velocity scheme's QP bounds: each joint's rate within its velocity limit (the pinv's
 * bounds) and its position limits as K_lim (q_lim - q); each inequality row's a_i x within
 * K (bound - y) + ff, the feed-forward only resisting the environment pushing y through the
 * bound. */
void itascc_velocity_bounds(itascc_controller* c) {
    itascc_pinv_velocity_bounds(c);
    for (int j = 0; j < NQ; ++j) {
        double lo = c->xlo[j], hi = c->xhi[j];
        if (isfinite(c->q_lo[j])) lo = itascc_fmax(lo, c->limit_gain * (c->q_lo[j] - c->m.q[j]));
        if (isfinite(c->q_hi[j])) hi = itascc_fmin(hi, c->limit_gain * (c->q_hi[j] - c->m.q[j]));
        if (lo > hi) lo = hi = 0.5 * (lo + hi);
        c->xlo[j] = lo;
        c->xhi[j] = hi;
    }
    int nzu[NU + 1] = {0};  /* written before read; zeroed for gcc's flow analysis under -fsanitize */
    const int nu = moving_u(c, nzu);
    for (int r = 0; r < NY; ++r) {
        if (c->kind[r] != ITASCC_ROW_INEQUALITY) continue;
        double ff = b_udot(c, r, nzu, nu);
        int on = c->weight[r] > 0.0;
        const double y = bound_view(c, r, c->d.y[r]);
        c->rlo[r] = (on && isfinite(c->lower[r]))
                        ? c->gain[r] * (c->lower[r] - y) + itascc_fmax(ff, 0.0) : -INFINITY;
        c->rhi[r] = (on && isfinite(c->upper[r]))
                        ? c->gain[r] * (c->upper[r] - y) + itascc_fmin(ff, 0.0) : INFINITY;
    }
}

void itascc_limit_velocity(itascc_controller* c) {
    double s = 1.0;
    for (int j = 0; j < NQ; ++j)
        if (c->v_max[j] > 0.0) s = itascc_fmax(s, fabs(c->d.qdot[j]) / c->v_max[j]);
    c->d.velocity_scaled = s > 1.0;
    c->d.velocity_scale = 1.0 / s;
    if (s > 1.0) for (int j = 0; j < NQ; ++j) c->d.qdot[j] /= s;
}

/* The acceleration scheme's right-hand sides: with ydot = A qdot - B chi_u_dot (the velocity
 * loop closure at the measured qdot) and ydd = A qdd + adq, per row
 *     equal:      A_i qdd = ydd_d + kd (ydot_d - ydot) + kp (y_d - y) - adq_i
 *                 (kp (y_d - y) + kd (...) as kd times a rate bounded by the row's max_rate)
 *     rate:       A_i qdd = d/dt ydot_d + kd (ydot_d - ydot) - adq_i
 *     inequality: switched on where y is beyond its bound or will be within the braking time
 *                 kd / kp (y + ydot kd / kp), held there by the same PD on the bound with
 *                 ydot_d = 0; off again past the hysteresis band and moving away.
 * The QP's inequality rows bound A_i qdd between the PD of each bound: kp (lower - y) -
 * kd ydot - adq_i <= A_i qdd <= kp (upper - y) - kd ydot - adq_i. The joints' bounds on qdd
 * come from their acceleration limits, their velocity limits (reached in one limit_gain
 * time constant) and their position limits (a PD with the braking time of the velocity
 * limit). */
/* Row i's PD on the error e and the rate error de: kp e + kd de, written kd ((kp / kd) e + de)
 * with the rate (kp / kd) e bounded by the row's max_rate (a sudden error, the closest person
 * switched, is closed at a bounded rate, as in the velocity scheme). */
static double pd(const itascc_controller* c, int i, double e, double de) {
    double kp = c->kp[i], kd = c->kd[i];
    if (!(kd > 0.0)) return kp * e;
    double r = kp / kd * e;
    if (c->max_rate[i] > 0.0) r = itascc_fmax(-c->max_rate[i], itascc_fmin(c->max_rate[i], r));
    return kd * (r + de);
}

void itascc_setpoints_acc(itascc_controller* c, double t) {
    for (int i = 0; i < NY; ++i) {
        double yd = 0.0;
        for (int j = 0; j < NQ; ++j) yd += c->d.A[i + (size_t)j * NY] * c->qd_in[j];
        for (int j = 0; j < NU; ++j) yd -= c->d.B[i + (size_t)j * NY] * c->chi_u_dot[j];
        double y = c->d.y[i], v, dv, ddv, kp = c->kp[i], kd = c->kd[i];
        row_start(c, i);
        c->rlo[i] = -INFINITY;
        c->rhi[i] = INFINITY;
        switch (c->kind[i]) {
        case ITASCC_ROW_EQUAL: {
            itascc_profile_eval2(c, i, t, &v, &dv, &ddv);
            c->d.y_d[i] = v; c->d.ydot_d[i] = dv;
            double e = itascc_task.y_angle[i] ? itascc_wrap(v - y) : v - y;
            c->d.b[i] = ddv + pd(c, i, e, dv - yd) - c->adq[i];
            break;
        }
        case ITASCC_ROW_RATE:
            itascc_profile_eval2(c, i, t, &v, &dv, &ddv);
            c->d.ydot_d[i] = v;
            c->d.b[i] = dv + kd * (v - yd) - c->adq[i];
            break;
        case ITASCC_ROW_INEQUALITY: {
            int a = c->d.active[i];
            double lo = c->lower[i], hi = c->upper[i];
            double tb = kp > 0.0 ? kd / kp : 0.0;  /* the PD's braking time */
            y = bound_view(c, i, y);
            double yb = y + yd * tb;
            if (isfinite(lo) && (y < lo || (yd < 0.0 && yb < lo))) a = -1;
            else if (isfinite(hi) && (y > hi || (yd > 0.0 && yb > hi))) a = 1;
            else if (a == -1 && y > lo + c->band[i] && yd >= 0.0) a = 0;
            else if (a == 1 && y < hi - c->band[i] && yd <= 0.0) a = 0;
            if (!(c->weight[i] > 0.0)) a = 0;
            c->d.active[i] = a;
            double target = a < 0 ? lo : hi;
            c->d.b[i] = a != 0 ? pd(c, i, target - y, -yd) - c->adq[i] : 0.0;
            c->d.y_d[i] = a != 0 ? target : NAN;
            int on = c->weight[i] > 0.0;
            if (on && isfinite(lo)) c->rlo[i] = pd(c, i, lo - y, -yd) - c->adq[i];
            if (on && isfinite(hi)) c->rhi[i] = pd(c, i, hi - y, -yd) - c->adq[i];
            if (c->solver == ITASCC_SOLVER_PINV && a == 0) c->d.weight_used[i] = 0.0;
            break;
        }
        default:
            row_off(c, i);
        }
    }
    for (int j = 0; j < NQ; ++j) {
        double qd = c->qd_in[j], k = c->limit_gain;
        double lo = c->a_max[j] > 0.0 ? -c->a_max[j] : -INFINITY;
        double hi = c->a_max[j] > 0.0 ? c->a_max[j] : INFINITY;
        if (c->v_max[j] > 0.0) {
            lo = itascc_fmax(lo, k * (-c->v_max[j] - qd));
            hi = itascc_fmin(hi, k * (c->v_max[j] - qd));
        }
        /* position limits: a critically damped approach at gain k (rate k (q_lim - q) at most) */
        if (isfinite(c->q_lo[j])) lo = itascc_fmax(lo, k * k * (c->q_lo[j] - c->m.q[j]) - 2.0 * k * qd);
        if (isfinite(c->q_hi[j])) hi = itascc_fmin(hi, k * k * (c->q_hi[j] - c->m.q[j]) - 2.0 * k * qd);
        if (lo > hi) lo = hi = 0.5 * (lo + hi);
        c->xlo[j] = lo;
        c->xhi[j] = hi;
    }
}

/* The pinv solution within the joints' qdd bounds: scaled uniformly where the bounds hold 0
 * (the direction of the task's acceleration kept), clipped where a bound excludes 0 (a joint
 * past its limit is driven back). */
void itascc_limit_accel(itascc_controller* c) {
    double s = 1.0;
    for (int j = 0; j < NQ; ++j) {
        double x = c->d.qdot[j];
        if (x > c->xhi[j] && c->xhi[j] > 0.0) s = itascc_fmax(s, x / c->xhi[j]);
        if (x < c->xlo[j] && c->xlo[j] < 0.0) s = itascc_fmax(s, x / c->xlo[j]);
    }
    c->d.velocity_scaled = s > 1.0;
    c->d.velocity_scale = 1.0 / s;
    for (int j = 0; j < NQ; ++j)
        c->d.qdot[j] = itascc_fmin(c->xhi[j], itascc_fmax(c->xlo[j], c->d.qdot[j] / s));
}
