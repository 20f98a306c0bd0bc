/* Setpoints of the constraint rows: the desired-value profiles, the right-hand sides
 *     b_i = ydot_d,i + K_i (y_d,i - y_i) + (B chi_u_dot)_i      (rate rows: no feedback term)
 * the inequality rows switched with hysteresis (pinv), and the uniform velocity scaling. */
#include "itascc_rt.h"

void itascc_profile_eval(const itascc_controller* c, int i, double t, double* v, double* dv) {
    const double* pp = c->prof_par + 4 * i;
    switch (c->prof[i]) {
    case ITASCC_PROFILE_RAMP:
        *v = pp[0] + pp[1] * t; *dv = pp[1];
        break;
    case ITASCC_PROFILE_SINE: {
        double om = 2.0 * M_PI * pp[2];
        *v = pp[0] + pp[1] * sin(om * t + pp[3]);
        *dv = pp[1] * om * cos(om * t + pp[3]);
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

/* Right-hand sides b_i and the rows in play this cycle (pinv: inequality rows switched on
 * and off with a hysteresis band, as in the paper). */
void itascc_setpoints(itascc_controller* c, double t) {
    for (int i = 0; i < NY; ++i) {
        double ff = 0.0;  /* (B chi_u_dot)_i */
        for (int j = 0; j < NU; ++j) ff += c->d.B[i + (size_t)j * NY] * c->chi_u_dot[j];
        double y = c->d.y[i], v, dv;
        c->lev_eff[i] = c->level[i];
        c->d.weight_used[i] = c->weight[i];
        c->d.y_d[i] = NAN;
        c->d.ydot_d[i] = NAN;
        switch (c->kind[i]) {
        case ITASCC_ROW_EQUAL: {
            itascc_profile_eval(c, i, t, &v, &dv);
            c->d.y_d[i] = v; c->d.ydot_d[i] = dv;
            double fb = c->gain[i] * (v - y);
            /* a sudden error (the closest person switched) is closed at a bounded rate */
            if (c->max_rate[i] > 0.0) fb = fmax(-c->max_rate[i], fmin(c->max_rate[i], fb));
            c->d.b[i] = dv + fb + ff;
            break;
        }
        case ITASCC_ROW_RATE:
            itascc_profile_eval(c, i, t, &v, &dv);
            c->d.ydot_d[i] = v;
            c->d.b[i] = v + ff;
            break;
        case ITASCC_ROW_INEQUALITY: {
            int a = c->d.active[i];
            double lo = c->lower[i], hi = c->upper[i];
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
            double ffi = a < 0 ? fmax(ff, 0.0) : fmin(ff, 0.0);
            double fb = c->gain[i] * (target - y);
            if (c->max_rate[i] > 0.0) fb = fmax(-c->max_rate[i], fmin(c->max_rate[i], fb));
            c->d.b[i] = a != 0 ? fb + ffi : 0.0;
            c->d.y_d[i] = a != 0 ? target : NAN;
            if (c->solver == ITASCC_SOLVER_PINV && a == 0) c->d.weight_used[i] = 0.0;
            break;
        }
        default:
            c->d.b[i] = 0.0;
            c->d.weight_used[i] = 0.0;
            c->lev_eff[i] = -1;
        }
    }
}

void itascc_limit_velocity(itascc_controller* c) {
    double s = 1.0;
    for (int j = 0; j < NQ; ++j)
        if (c->v_max[j] > 0.0) s = fmax(s, fabs(c->d.qdot[j]) / c->v_max[j]);
    c->d.velocity_scaled = s > 1.0;
    c->d.velocity_scale = 1.0 / s;
    if (s > 1.0) for (int j = 0; j < NQ; ++j) c->d.qdot[j] /= s;
}
