/* The controller: one cycle of the iTASC control and estimation loop, and its C API.
 *
 * step(q, z, t): predict chi_f by extrapolating the last two cycles' solutions, run the
 * estimator (predict, correct with the measurements present, re-close the loops, absorb the
 * contour frames), evaluate y, A, B, form the setpoints and solve the priority levels (pinv:
 * prioritised damped least squares; qp: one exact QP a level), scale to the velocity limits.
 *
 * Worst-case work per cycle (fixed by the task's dimensions, no allocation):
 *   Gauss-Newton: at most 3 closures a cycle, each at most GN_MAX_ITER + 1 evaluations of gn;
 *   pinv: per level one one-sided Jacobi SVD of at most SVD_SWEEPS (40) sweeps, O(m n^2) each;
 *   qp: per level one Cholesky O(n^3) and at most qp_max_iter active-set changes O(n^2) each;
 *   estimator: one correction O(NX^2 NZ + NZ^3).
 */
#include "itascc_rt.h"

/* One control cycle: predict chi_f by extrapolating the last two cycles' solutions (a
 * control loop moves smoothly: Gauss-Newton then starts within O(dt^2) of the solution), close
 * the loops, evaluate y, A, B, form the setpoints, solve. */
#define PRED_MAX_STEP 0.05  /* no extrapolation past jumps larger than this (rad or m) */
/* chi_f from the last three cycles' solutions, extrapolated quadratically (linearly while only
 * two are known): the residual that Gauss-Newton starts from is O(dt^3), below GN_ACCEPT at
 * control rates, so one evaluation of gn closes the loops. */
static void predict_features(itascc_controller* c) {
    itascc_model* s = &c->m;
    c->extrapolated = 0;
    int moved = memcmp(s->q, s->solved_q, sizeof(double) * NQ) != 0
                || memcmp(c->chi_u, s->solved_u, sizeof(double) * NU) != 0;
    if (!c->have_pred) {
        memcpy(c->f_pred, s->chi_f, sizeof(double) * NF);
        c->have_pred = 1;
    } else if (moved) {
        double big = 0.0;
        for (int i = 0; i < NF; ++i) {
            big = itascc_fmax(big, fabs(s->chi_f[i] - c->f_pred[i]));
            if (c->have_pred > 1) big = itascc_fmax(big, fabs(c->f_pred[i] - c->f_pred2[i]));
        }
        int quad = c->have_pred > 1;
        for (int i = 0; i < NF; ++i) {
            double x = s->chi_f[i];
            if (big < PRED_MAX_STEP)
                s->chi_f[i] = quad ? 3.0 * (x - c->f_pred[i]) + c->f_pred2[i] : 2.0 * x - c->f_pred[i];
            c->f_pred2[i] = c->f_pred[i];
            c->f_pred[i] = x;
        }
        c->extrapolated = big < PRED_MAX_STEP;
        c->have_pred = big < PRED_MAX_STEP ? 2 : 1;
    }
}

/* The velocity-level feature frames absorb, in chain order, their slide along the tangent
 * (the arc-length feature coordinate) and the estimated contour error; these restart from
 * zero and the loop stays closed exactly. The frame's origin is appended to the trail. */
#define S_RATE_TAU 0.25  /* s, time constant of the slide rate that the feed-forward uses */
static void absorb_contours(itascc_controller* c, double dt) {
    if (NCONT == 0) return;
    itascc_model* s = &c->m;
    itascc_estimator* e = &c->est;
    for (int k = 0; k < NCONT; ++k) {
        double* p = s->p + itascc_task.cont_p[k];
        double ds = s->chi_f[itascc_task.cont_along[k]];
        if (dt > 0.0)  /* the slide rate, low-passed: each correction also slides the frame */
            c->s_rate[k] += dt / (dt + S_RATE_TAU) * (ds / dt - c->s_rate[k]);
        p[0] += ds * cos(p[2]);
        p[1] += ds * sin(p[2]);
        s->chi_f[itascc_task.cont_along[k]] = 0.0;
        for (int a = 0; a < itascc_task.cont_nabs[k]; ++a) {
            int u = itascc_task.cont_abs_u[k][a];
            double v = c->chi_u[u];
            if (itascc_task.cont_abs_kind[k][a] == 0) { p[0] += v * cos(p[2]); p[1] += v * sin(p[2]); }
            else if (itascc_task.cont_abs_kind[k][a] == 1) { p[0] -= v * sin(p[2]); p[1] += v * cos(p[2]); }
            else p[2] += v;
            c->chi_u[u] = 0.0;
        }
        e->s_total[k] += ds;
        if (k == 0 && (e->trail_n == 0 || fabs(e->s_total[0] - e->trail_last) >= e->trail_ds)
            && e->trail_n < TRAIL_MAX) {
            double* row = e->trail + 4 * e->trail_n++;
            row[0] = e->s_total[0]; row[1] = p[0]; row[2] = p[1]; row[3] = p[2];
            e->trail_last = e->s_total[0];
        }
    }
    /* the closure holds as before: mark it solved for the new (p, chi_u) */
    memcpy(s->chi_u, c->chi_u, sizeof(double) * NU);
    itascc_model_mark_solved(s);
}

/* The curvature feed-forward: a contour's rotation coordinate turns at kappa * s_dot (the
 * slide rate of the last cycle), which the prediction integrates and B carries into the
 * setpoint of the tangent-angle output. */
static void feedforward_rates(itascc_controller* c) {
    for (int i = 0; i < NU; ++i) c->ff_rate[i] = 0.0;
    for (int k = 0; k < NCONT; ++k) {
        int u = itascc_task.cont_ff_u[k];
        if (u < 0) continue;
        c->ff_rate[u] = isfinite(c->curv[k]) ? c->curv[k] * c->s_rate[k] : 0.0;
    }
}

/* Whether a closure's step of the last cycle (off) repeats that of the cycle before (prev):
 * finite, below PRED_MAX_STEP, and changed by at most half of it. */
static int steady_offset(const double* off, const double* prev) {
    double big = 0.0, change = 0.0;
    int finite = 1;
    for (int i = 0; i < NF; ++i) {
        finite &= isfinite(off[i]) && isfinite(prev[i]);
        big = itascc_fmax(big, fabs(off[i]));
        change = itascc_fmax(change, fabs(off[i] - prev[i]));
    }
    return finite && big < PRED_MAX_STEP && change <= 0.5 * big;
}

/* The estimator's second closure where correction_start gives no start (no factors, or no
 * correction), from chi_f (saved in base) plus off, the same closure's
 * step of the last cycle, where that step repeats (within half of it, the cycle before).
 * Steps repeat from cycle to cycle where the extrapolation cannot see them: a contour frame
 * that absorbed its slide and its estimated error at the end of the last cycle is, at the
 * first closure, where the correction will move it again, and the second closure follows
 * that correction (on the paper task's kinematic loop about 7e-5 each: the start is 1e-7
 * off instead, one Newton step less a closure). Steps driven by measurement noise do not
 * repeat and are not added. The offset is used only from a steady extrapolation and where
 * a closure is needed; a failed closure restores chi_f to base + off. */
static int close_with_offset(itascc_controller* c, const double* off, const double* prev,
                             double* base) {
    itascc_model* s = &c->m;
    memcpy(base, s->chi_f, sizeof(double) * NF);
    if (c->have_off > 1 && c->have_pred == 2 && !itascc_model_is_closed(s)
        && steady_offset(off, prev))
        for (int i = 0; i < NF; ++i) s->chi_f[i] += off[i];
    return itascc_model_close(s);
}

/* x (NF) <- -J_f^-1 J_u (chi_u - u_from): the first-order step of chi_f that chi_u's change
 * from u_from asks for, J_u from Hu (c->ju: where H_u was evaluated last) and J_f factored
 * at the last Newton step. 0 (x zero) where there are no factors, or the step is not finite
 * or larger than PRED_MAX_STEP. */
static int chi_u_step(itascc_controller* c, const double* u_from, double* x) {
    itascc_model* s = &c->m;
    for (int i = 0; i < NF; ++i) x[i] = 0.0;
    if (NU == 0 || !s->jlu_valid) return 0;
    for (int j = 0; j < NU; ++j) {
        const double du = s->chi_u[j] - u_from[j];
        if (du != 0.0) itascc_axpy(x, c->ju + (size_t)j * NF, -du, NF);
    }
    int ok = itascc_model_solve_jf(s, x);
    for (int i = 0; i < NF; ++i) ok &= fabs(x[i]) < PRED_MAX_STEP;
    if (!ok) for (int i = 0; i < NF; ++i) x[i] = 0.0;
    return ok;
}

/* The estimator's first closure, from the loops' last solution (saved in base; not
 * predict_features' extrapolation of the solutions, whose steps include the corrections',
 * noise that a quadratic extrapolation triples) moved by up, the first-order step of chi_u's
 * prediction (chi_u_step), and by the same closure's steps less their chi_u part (q's motion and
 * a contour frame's slide: smooth from cycle to cycle) of the last two cycles, extrapolated
 * linearly (a steady extrapolation only, where q moved). On the paper task with noisy
 * measurements its start is 2e-7 off (it was 1e-3): below GN_TRUST, so the closure's one
 * Newton step is taken deferred, checked by Hu's r (itascc_model_call_checked), and one gn
 * evaluation closes the loops, where it took two. The caller records this cycle's step less
 * up in f_off1. */
static int close_first(itascc_controller* c, double* base, double* up, int* clean) {
    itascc_model* s = &c->m;
    for (int i = 0; i < NF; ++i) up[i] = 0.0;
    if (c->extrapolated) memcpy(s->chi_f, c->f_pred, sizeof(double) * NF);  /* the solution */
    memcpy(base, s->chi_f, sizeof(double) * NF);
    const int closed = itascc_model_is_closed(s);
    *clean = closed;  /* this cycle's step less up is q's part alone (none, if closed) */
    if (c->have_off > 0 && !closed) {
        *clean = s->solved && chi_u_step(c, s->solved_u, up);  /* from the last solution */
        if (*clean)
            for (int i = 0; i < NF; ++i) s->chi_f[i] += up[i];
        /* the last two steps, each less its own up, extrapolated linearly; the last alone
         * while the one before is not known so (a step recorded without its up holds chi_u's
         * part too: not used) */
        const double *off = c->f_off1, *prev = c->f_off1_prev;
        if (c->extrapolated && c->off1_clean[0]) {
            if (c->have_off > 1 && c->off1_clean[1] && steady_offset(off, prev))
                for (int i = 0; i < NF; ++i) s->chi_f[i] += 2.0 * off[i] - prev[i];
            else if (steady_offset(off, off))
                for (int i = 0; i < NF; ++i) s->chi_f[i] += off[i];
        }
    }
    return itascc_model_close_deferred(s);
}

/* The start of the closure after the estimator's correction moved chi_u from u_pred: the
 * first-order step chi_f - J_f^-1 J_u (chi_u - u_pred), J_u from Hu's evaluation at the first
 * closure's solution and J_f factored at its last Newton step. The step is the correction's
 * own (a noise-driven one does not repeat: the offsets of close_with_offset cannot follow
 * it), and it leaves the closure its second-order error: on the paper task below GN_ACCEPT,
 * so one Newton step instead of two. base <- chi_f before it. 0 (chi_f unchanged) where there
 * are no factors, or the step is not finite or larger than PRED_MAX_STEP. */
static int correction_start(itascc_controller* c, const double* u_pred, double* base) {
    itascc_model* s = &c->m;
    memcpy(base, s->chi_f, sizeof(double) * NF);
    double d[NF + 1];
    if (!chi_u_step(c, u_pred, d)) return 0;
    for (int i = 0; i < NF; ++i) s->chi_f[i] += d[i];
    return 1;
}

/* Predict, correct, re-close the loops, absorb the contour frames. */
static int estimate_cycle(itascc_controller* c, const double* z, double t) {
    itascc_estimator* e = &c->est;
    itascc_model* s = &c->m;
    e->closure_steps[0] = e->closure_steps[1] = -1;
    if (!e->enabled) return 0;
    if (NZ == 0 && NU == 0 && NCONT == 0) return 0;  /* nothing to estimate or absorb */
    if (!e->have_t) {
        for (int g = 0; g < NGROUPS; ++g) e->last_info[g] = t;
        e->t_prev = t;
        e->have_t = 1;
    }
    double dt = t - e->t_prev;
    e->t_prev = t;
    feedforward_rates(c);
    itascc_est_predict(e, c->chi_u, dt, c->ff_rate);
    for (int g = 0; g < NGROUPS; ++g)
        if (e->reset_after[g] > 0.0 && t - e->last_info[g] > e->reset_after[g]) {
            itascc_est_prior(e, c->chi_u, g);
            e->last_info[g] = t;
            e->resets++;
            c->have_off = 0;
        }
    memcpy(s->chi_u, c->chi_u, sizeof(double) * NU);
    double base[NF + 1], up[NF + 1];
    int was_closed = itascc_model_is_closed(s);
    /* the first closure's start on the floor is its own, not the control closure's */
    const int floor_control = s->start_on_floor;
    s->start_on_floor = c->floor_first;
    int clean1;
    int err = close_first(c, base, up, &clean1);
    if (err == 0) {  /* H_u and J_u there, and Hu's r the check of a deferred last step */
        s->res[0] = e->H;
        s->res[1] = c->ju;
        err = itascc_model_call_checked(s, ITASCC_FN_HU, 2);
    }
    c->floor_first = s->start_on_floor;
    s->start_on_floor = floor_control;
    e->closure_steps[0] = was_closed ? 0 : s->gn_iterations;
    if (err != 0) return err;
    double off1[NF + 1];  /* this closure's step less up, kept for the next cycle's start */
    for (int i = 0; i < NF; ++i) off1[i] = s->chi_f[i] - base[i] - up[i];
    s->res[0] = e->zhat;
    if (itascc_model_call(s, ITASCC_FN_Z) != 0) return ITASCC_E_FUNCTION;
    double u_pred[NU + 1], xv_pred[NU + 1], P_pred[NX * NX + 1];
    memcpy(u_pred, c->chi_u, sizeof(double) * NU);
    memcpy(xv_pred, e->xv, sizeof(double) * NU);
    memcpy(P_pred, e->P, sizeof(double) * NX * NX);
    if (itascc_est_correct(e, c->chi_u, z, t) < 0) e->n_used = -1;  /* S singular: prediction only */
    memcpy(s->chi_u, c->chi_u, sizeof(double) * NU);
    double sol1[NF + 1];
    was_closed = itascc_model_is_closed(s);
    const int closed2 = correction_start(c, u_pred, sol1)
                            ? itascc_model_close(s)
                            : close_with_offset(c, c->f_off2, c->f_off2_prev, sol1);
    e->closure_steps[1] = was_closed ? 0 : s->gn_iterations;
    if (closed2 < 0) {
        /* the correction took chi_u where the loops do not close (an outlier taken again after
         * a run of gated cycles): undo it and keep the prediction, or the controller would
         * stay on the safe command with every later measurement unused */
        memcpy(c->chi_u, u_pred, sizeof(double) * NU);
        memcpy(e->xv, xv_pred, sizeof(double) * NU);
        memcpy(e->P, P_pred, sizeof(double) * NX * NX);
        for (int i = 0; i < NZ; ++i)
            if (e->used[i] == 1) { e->used[i] = 2; e->gated_run[i] = 1; }
        e->n_used = 0;
        e->undone++;
        memcpy(s->chi_u, c->chi_u, sizeof(double) * NU);
        memcpy(s->chi_f, sol1, sizeof(double) * NF);
        err = itascc_model_close(s);
        if (err != 0) return err;
    }
    memcpy(c->f_off1_prev, c->f_off1, sizeof(double) * NF);
    memcpy(c->f_off2_prev, c->f_off2, sizeof(double) * NF);
    for (int i = 0; i < NF; ++i) { c->f_off1[i] = off1[i]; c->f_off2[i] = s->chi_f[i] - sol1[i]; }
    c->off1_clean[1] = c->off1_clean[0];
    c->off1_clean[0] = clean1;
    if (c->have_off < 2) c->have_off++;
    for (int i = 0; i < NU; ++i)
        if (itascc_task.vel_index[i] >= 0) c->chi_u_dot[i] = e->xv[i];
    for (int k = 0; k < NCONT; ++k) {
        int u = itascc_task.cont_ff_u[k];
        if (u >= 0) c->chi_u_dot[u] = c->ff_rate[u];
    }
    absorb_contours(c, dt);
    return 0;
}

/* The joint of x furthest beyond its bound, by more than tol, held there (held, fixed): its
 * index, or -1 if none is. (The saturation in the null space of both schemes.) */
static int hold_worst(const itascc_controller* c, const int* qj, int nq, int* held, double* fixed,
                      const double* x, double tol) {
    int worst = -1;
    double most = tol;
    for (int j = 0; j < nq; ++j) {
        if (held[j]) continue;
        double lo = c->xlo[qj[j]], hi = c->xhi[qj[j]];
        double v = x[j] > hi ? x[j] - hi : x[j] < lo ? lo - x[j] : 0.0;
        if (v > most) { most = v; worst = j; }
    }
    if (worst >= 0) {
        held[worst] = 1;
        fixed[worst] = x[worst] > c->xhi[qj[worst]] ? c->xhi[qj[worst]] : c->xlo[qj[worst]];
    }
    return worst;
}

/* sigma_min's vectors from cycle to cycle (w: a block's, NLEV x n; wp: the cycle's before,
 * the same layout; f: per level, 1 where w holds a vector a solve wrote, 2 where wp does):
 * the start is their linear extrapolation 2 w - wp, the singular vectors turning with the
 * rows (from the last vector alone the inverse iteration takes two more steps to its
 * tolerance); st keeps w. A level of rank 0 (no rows, no freedom left: itascc_solve_levels
 * writes the vector of every level of positive rank) gets w back (warm_settle); one of
 * positive rank moves w to wp. */
static void warm_extrapolate(double* st, double* w, const double* wp, const int* f, int n) {
    for (int l = 0; l < NLEV; ++l) {
        if (!(f[l] & 1)) continue;
        double* wl = w + (size_t)l * n;
        double* sl = st + (size_t)l * n;
        const double* pl = wp + (size_t)l * n;
        memcpy(sl, wl, sizeof(double) * (size_t)n);
        if (f[l] == 3)
            for (int j = 0; j < n; ++j) wl[j] = 2.0 * wl[j] - pl[j];
    }
}

static void warm_settle(const double* st, double* w, double* wp, int* f,
                        const itascc_level_diag* d, int n) {
    for (int l = 0; l < NLEV; ++l) {
        const size_t o = (size_t)l * n;
        if (d[l].rank > 0) {
            if (f[l] & 1) memcpy(wp + o, st + o, sizeof(double) * (size_t)n);
            f[l] = 1 | (f[l] & 1) << 1;
        } else if (f[l] == 3) {
            memcpy(w + o, st + o, sizeof(double) * (size_t)n);
        }
    }
}

#if ITASCC_SCHEME_ACC
/* The acceleration scheme's joint bounds in the pinv solution (Flacco, De Luca, Khatib:
 * saturation in the null space, one joint at a time): the joint furthest beyond its qdd
 * bound is fixed at the bound, its column's share moved into the right-hand sides, and the
 * levels solved again over the other joints, until none is beyond its bound (at most once
 * per joint). So a joint at its limit (the probe's wrist at the end of its turn) hands its
 * motion to the others, where clipping would drop it and break the rows it served. */
static void saturate_in_null_space(itascc_controller* c, const int* qj, int nq, int ny, int k,
                                   itascc_level_work* ws) {
    int sat[BLK_MAXQ + 1];
    double fixed[BLK_MAXQ + 1];
    for (int j = 0; j < nq; ++j) sat[j] = 0;
    for (int it = 0; it < nq; ++it) {
        int worst = hold_worst(c, qj, nq, sat, fixed, c->bx, 1e-9);
        if (worst < 0) break;
        double* col = c->bA + (size_t)worst * ny;
        for (int i = 0; i < ny; ++i) { c->bb[i] -= col[i] * fixed[worst]; col[i] = 0.0; }
        itascc_solve_levels(c->bA, ny, ny, nq, c->bb, c->blev, c->bw, NLEV, c->bwq, c->lam_max,
                            c->eps_sigma, c->bx, c->warm + (size_t)k * NLEV * BLK_MAXQ, c->bdiag,
                            ws);
        for (int j = 0; j < nq; ++j)
            if (sat[j]) c->bx[j] = fixed[j];
    }
}
#endif

#if !ITASCC_SCHEME_ACC
/* The velocity pinv within the joints' bounds, the lowest level giving way first (issue 18):
 * saturation in the null space after Flacco, De Luca and Khatib (ICRA 2012, IJRR 2015),
 * level by level, only when the unbounded solution leaves a bound. Per level l, from the
 * highest, with H the joints held at a bound so far (their motion moved into the right-hand
 * sides):
 *   x1 = the levels 1..l solved over the joints not held, x0 = the levels 1..l-1 so. If x1 is
 *   within the bounds, level l is kept whole. Else, while level l is still met over the
 *   joints not held as it is without bounds and the levels above as they were: the largest
 *   s in [0, 1] with x0 + s (x1 - x0) within the bounds is a candidate, and the joint of x1
 *   furthest beyond its bound is held there (H grows) and x0, x1 solved again. A held set
 *   with x1 within the bounds keeps level l whole (its motion moved to the other joints).
 *   Else the better for level l (the levels above as met as before) of: the best candidate,
 *   level l executed exactly in direction at the share s of its motion, the levels below
 *   giving way entirely (scale 0); or level l in least squares over the joints left when
 *   those beyond their bounds are held one by one (a held joint that every share needs:
 *   s = 0, where the other joints nearly do it), the levels below solved on.
 * The levels above a level that gives way keep their rows, where uniform scaling
 * gave up every level at once. The cost: at most two solves of the block per held joint and
 * level, in the cycles where a bound binds. */
static int within_bounds(const itascc_controller* c, const int* qj, int nq, const double* x) {
    for (int j = 0; j < nq; ++j) {
        double lo = c->xlo[qj[j]], hi = c->xhi[qj[j]], tol = 1e-12 * (1.0 + fabs(x[j]));
        if (!(x[j] >= lo - tol && x[j] <= hi + tol)) return 0;
    }
    return 1;
}

/* Level l's weighted residual at x on the block's problem (bA, bb as gathered). */
static double block_residual(const itascc_controller* c, int ny, int nq, int l, const double* x) {
    double r2 = 0.0;
    for (int i = 0; i < ny; ++i) {
        if (c->blev[i] != l || !(c->bw[i] > 0.0)) continue;
        double e = -c->bb[i];
        for (int j = 0; j < nq; ++j) e += c->bA[i + (size_t)j * ny] * x[j];
        r2 += c->bw[i] * e * e;
    }
    return sqrt(r2);
}

/* The levels 0..l of block k solved into x with the joints in sat held at fixed, starting
 * sigma_min's estimates from the block's vectors (left as they are). */
static void solve_held(itascc_controller* c, int ny, int nq, int k, int l, const int* sat,
                       const double* fixed, double* x, itascc_level_work* ws) {
    memcpy(c->sA, c->bA, sizeof(double) * (size_t)ny * nq);
    memcpy(c->sb, c->bb, sizeof(double) * ny);
    for (int j = 0; j < nq; ++j) {
        if (!sat[j]) continue;
        double* col = c->sA + (size_t)j * ny;
        for (int i = 0; i < ny; ++i) { c->sb[i] -= col[i] * fixed[j]; col[i] = 0.0; }
    }
    for (int i = 0; i < ny; ++i) c->slev[i] = c->blev[i] <= l ? c->blev[i] : -1;
    memcpy(c->swarm, c->warm + (size_t)k * NLEV * BLK_MAXQ, sizeof(double) * NLEV * BLK_MAXQ);
    itascc_solve_levels(c->sA, ny, ny, nq, c->sb, c->slev, c->bw, NLEV, c->bwq, c->lam_max,
                        c->eps_sigma, x, c->swarm, c->sdiag, ws);
    for (int j = 0; j < nq; ++j)
        if (sat[j]) x[j] = fixed[j];
}

/* s in [0, 1], the largest with x0 + s (x1 - x0) within the bounds; -1 if x0 is not. */
static double largest_share(const itascc_controller* c, const int* qj, int nq, const double* x0,
                            const double* x1) {
    if (!within_bounds(c, qj, nq, x0)) return -1.0;
    double s = 1.0;
    for (int j = 0; j < nq; ++j) {
        double d = x1[j] - x0[j], lo = c->xlo[qj[j]], hi = c->xhi[qj[j]];
        if (d > 0.0 && x0[j] + s * d > hi) s = itascc_fmax(0.0, (hi - x0[j]) / d);
        if (d < 0.0 && x0[j] + s * d < lo) s = itascc_fmax(0.0, (lo - x0[j]) / d);
    }
    return s;
}

static int no_worse(double r, double before) { return r <= before + 1e-9 * (1.0 + before); }

static void limits_in_priority(itascc_controller* c, const int* qj, int nq, int ny, int k,
                               itascc_level_work* ws) {
    int sat[BLK_MAXQ + 1], held[BLK_MAXQ + 1], best_held[BLK_MAXQ + 1];
    double fixed[BLK_MAXQ + 1], fixedh[BLK_MAXQ + 1];
    double met[NLEV + 1], x0[BLK_MAXQ + 1], best0[BLK_MAXQ + 1], best1[BLK_MAXQ + 1];
    double *x1 = c->sx, *xacc = c->sxacc;
    int top = -1;
    for (int i = 0; i < ny; ++i)
        if (c->blev[i] >= 0 && c->blev[i] < NLEV && c->bw[i] > 0.0 && c->blev[i] > top)
            top = c->blev[i];
    for (int j = 0; j < nq; ++j) {  /* nothing held yet: the bounds, +-v_max, hold 0 */
        sat[j] = 0;
        fixed[j] = xacc[j] = 0.0;
    }
    for (int l = 0; l < NLEV; ++l) met[l] = 0.0;
    for (int l = 0; l <= top; ++l) {
        solve_held(c, ny, nq, k, l, sat, fixed, x1, ws);
        if (within_bounds(c, qj, nq, x1)) { memcpy(xacc, x1, sizeof(double) * nq); continue; }
        for (int m = 0; m < l; ++m) met[m] = block_residual(c, ny, nq, m, xacc);
        double free_res = block_residual(c, ny, nq, l, x1);  /* level l without its bounds */
        memcpy(held, sat, sizeof held);
        memcpy(fixedh, fixed, sizeof fixedh);
        memcpy(x0, xacc, sizeof(double) * nq);
        double best = -1.0;
        int whole = 0;
        for (int it = 0; it <= nq; ++it) {
            int exact = no_worse(block_residual(c, ny, nq, l, x1), free_res);
            for (int m = 0; m < l && exact; ++m)
                exact = no_worse(block_residual(c, ny, nq, m, x0), met[m]);
            if (!exact) break;
            if (within_bounds(c, qj, nq, x1)) { whole = 1; break; }
            double s = largest_share(c, qj, nq, x0, x1);
            if (s > best) {
                best = s;
                memcpy(best_held, held, sizeof held);
                memcpy(best0, x0, sizeof(double) * nq);
                memcpy(best1, x1, sizeof(double) * nq);
            }
            if (hold_worst(c, qj, nq, held, fixedh, x1, 0.0) < 0) break;
            solve_held(c, ny, nq, k, l, held, fixedh, x1, ws);
            if (l > 0) solve_held(c, ny, nq, k, l - 1, held, fixedh, x0, ws);
            else for (int j = 0; j < nq; ++j) x0[j] = held[j] ? fixedh[j] : 0.0;
        }
        if (whole) {  /* level l whole, its motion moved off the held joints */
            memcpy(sat, held, sizeof sat);
            memcpy(fixed, fixedh, sizeof fixed);
            memcpy(xacc, x1, sizeof(double) * nq);
            continue;
        }
        /* the best share of level l exactly in direction (or none: on the levels above) */
        double s = best, *xs = x0;
        if (best >= 0.0) {
            for (int j = 0; j < nq; ++j) xs[j] = best0[j] + s * (best1[j] - best0[j]);
        } else {
            solve_held(c, ny, nq, k, l, sat, fixed, x1, ws);
            s = itascc_fmax(0.0, largest_share(c, qj, nq, xacc, x1));
            for (int j = 0; j < nq; ++j) xs[j] = xacc[j] + s * (x1[j] - xacc[j]);
        }
        /* against level l in least squares over the joints left when those beyond their
         * bounds are held (one by one, the furthest first): taken if it meets the level
         * better and leaves the levels above as met (e.g. a held joint that the level's
         * exact direction needs: no share of it fits, the other joints nearly do it) */
        memcpy(held, sat, sizeof held);
        memcpy(fixedh, fixed, sizeof fixedh);
        solve_held(c, ny, nq, k, l, held, fixedh, x1, ws);
        for (int it = 0; it < nq && hold_worst(c, qj, nq, held, fixedh, x1, 0.0) >= 0; ++it)
            solve_held(c, ny, nq, k, l, held, fixedh, x1, ws);
        int ok = within_bounds(c, qj, nq, x1);
        for (int m = 0; m < l && ok; ++m) ok = no_worse(block_residual(c, ny, nq, m, x1), met[m]);
        if (ok && block_residual(c, ny, nq, l, x1) < block_residual(c, ny, nq, l, xs)) {
            memcpy(sat, held, sizeof sat);
            memcpy(fixed, fixedh, sizeof fixed);
            memcpy(xacc, x1, sizeof(double) * nq);
            continue;
        }
        memcpy(xacc, xs, sizeof(double) * nq);
        if (best >= 0.0) memcpy(sat, best_held, sizeof sat);
        c->level_scale[l] = itascc_fmin(c->level_scale[l], s);
        for (int m = l + 1; m <= top; ++m) c->level_scale[m] = 0.0;
        break;
    }
    for (int j = 0; j < nq; ++j) {
        c->n_saturated += sat[j];
        c->bx[j] = xacc[j];
    }
}
#endif

/* Block k's problem into bA (ny x nq, column-major), bb, blev, bw and bwq: its rows and
 * joints of A, b, the rows' levels and weights in play and the joints' weights. */
static void gather_block(itascc_controller* c, int k) {
    const itascc_block bk = itascc_block_of(k);
    const int *qj = bk.q, *yi = bk.y;
    const int nq = bk.nq, ny = bk.ny;
    for (int i = 0; i < ny; ++i) {
        int r = yi[i];
        c->bb[i] = c->d.b[r];
        c->blev[i] = c->lev_eff[r];
        c->bw[i] = c->d.weight_used[r];
    }
    for (int j = 0; j < nq; ++j) {  /* A's block, by the runs of its rows */
        const double* col = c->d.A + (size_t)qj[j] * NY;
        double* dst = c->bA + (size_t)j * ny;
        for (int r = c->brun0[k]; r < c->brun0[k + 1]; ++r)
            memcpy(dst + c->brun_dst[r], col + c->brun_src[r],
                   sizeof(double) * (size_t)c->brun_len[r]);
        c->bwq[j] = c->wq[qj[j]];
    }
}

/* The pinv levels, block by block (the blocks are independent at every level): each block's
 * rows and joints gathered, solved, its joint rates scattered back; the diagnostics of a
 * level sum its rows and ranks over the blocks, its sigma_min is the smallest of any block
 * and its damping the largest. A block near a singularity is damped alone. */
static void pinv_blocks(itascc_controller* c) {
    const itascc_task_desc* T = &itascc_task;
    double res2[NLEV + 1];
    for (int l = 0; l < NLEV; ++l) {
        itascc_level_diag* g = &c->diag[l];
        g->rank = 0; g->rows = 0; g->iterations = 0;
        g->sigma_min = INFINITY; g->damping = 0.0; g->residual = 0.0;
        res2[l] = 0.0;
    }
    for (int j = 0; j < NQ; ++j) c->d.qdot[j] = 0.0;  /* joints that no row moves */
    itascc_level_work ws;
    itascc_level_work_carve(&ws, c->lw, BLK_MAXY, BLK_MAXQ);
    for (int k = 0; k < NBLK; ++k) {
        const itascc_block bk = itascc_block_of(k);
        const int* qj = bk.q;
        const int nq = bk.nq, ny = bk.ny;
        /* the block's problem gathered (bA, bb, blev, bw, bwq); a block that is the whole
         * problem, its rows and joints in order (BLK_WHOLE: one block), is solved in place and
         * gathered only for the limits' passes */
        if (!BLK_WHOLE) gather_block(c, k);
        double* wk = c->warm + (size_t)k * NLEV * BLK_MAXQ;
        double* wp = c->warm_prev + (size_t)k * NLEV * BLK_MAXQ;
        int* wf = c->warm_flags + (size_t)k * NLEV;
        warm_extrapolate(c->swarm, wk, wp, wf, nq);
        itascc_solve_levels(BLK_WHOLE ? c->d.A : c->bA, ny, ny, nq, BLK_WHOLE ? c->d.b : c->bb,
                            BLK_WHOLE ? c->lev_eff : c->blev,
                            BLK_WHOLE ? c->d.weight_used : c->bw, NLEV,
                            BLK_WHOLE ? c->wq : c->bwq, c->lam_max, c->eps_sigma, c->bx, wk,
                            c->bdiag, &ws);
        warm_settle(c->swarm, wk, wp, wf, c->bdiag, nq);
#if ITASCC_SCHEME_ACC
        if (BLK_WHOLE) gather_block(c, k);
        saturate_in_null_space(c, qj, nq, ny, k, &ws);
#else
        if (!within_bounds(c, qj, nq, c->bx)) {
            if (BLK_WHOLE) gather_block(c, k);
            limits_in_priority(c, qj, nq, ny, k, &ws);
            for (int l = 0; l < NLEV; ++l)  /* the residuals of the command given */
                c->bdiag[l].residual = block_residual(c, ny, nq, l, c->bx);
        }
#endif
        for (int j = 0; j < nq; ++j) c->d.qdot[qj[j]] = c->bx[j];
        for (int l = 0; l < NLEV; ++l) {
            const itascc_level_diag* b = &c->bdiag[l];
            itascc_level_diag* g = &c->diag[l];
            g->rows += b->rows;
            g->rank += b->rank;
            g->iterations += b->iterations;
            if (b->rank > 0) g->sigma_min = itascc_fmin(g->sigma_min, b->sigma_min);
            g->damping = itascc_fmax(g->damping, b->damping);
            res2[l] += b->residual * b->residual;
        }
    }
    for (int f = 0; f < NFREE_Y; ++f) {  /* rows on no joint: nothing can reduce them */
        int r = T->free_y[f], l = c->lev_eff[r];
        if (l < 0 || l >= NLEV || !(c->d.weight_used[r] > 0.0)) continue;
        c->diag[l].rows++;
        res2[l] += c->d.weight_used[r] * c->d.b[r] * c->d.b[r];
    }
    for (int l = 0; l < NLEV; ++l) {
        itascc_level_diag* g = &c->diag[l];
        if (g->rank == 0) g->sigma_min = 0.0;
        g->residual = sqrt(res2[l]);
    }
}

/* The loops closed at the estimate, and y, A, B there. */
static int outputs_and_jacobians(itascc_controller* c) {
    itascc_model* s = &c->m;
    memcpy(s->chi_u, c->chi_u, sizeof(double) * NU);
    int err = itascc_model_close_deferred(s);  /* its last step checked by yAB's r */
    if (err != 0) return err;
    /* d.A and d.B: zero since init (memset) but where yAB writes its structural nonzeros */
    return itascc_model_yab(s, c->d.y, c->d.A, c->d.B);
}

/* The levels solved (pinv or qp) into d.qdot (the solved variable); the status says whether
 * the solution is usable. */
static void solve_levels(itascc_controller* c) {
    c->d.status = ITASCC_CYCLE_OK;
    for (int l = 0; l < NLEV; ++l) c->level_scale[l] = 1.0;
    c->n_saturated = 0;
    if (c->solver == ITASCC_SOLVER_PINV) {
        if (!ITASCC_SCHEME_ACC) itascc_pinv_velocity_bounds(c);
        pinv_blocks(c);
    } else if (itascc_solve_qp(c) < 0) {
        c->d.status = ITASCC_CYCLE_SOLVER_FAILED;
    }
    for (int j = 0; j < NQ; ++j)
        if (!isfinite(c->d.qdot[j])) { c->d.status = ITASCC_CYCLE_SOLVER_FAILED; break; }
}

#if !ITASCC_SCHEME_ACC
static int controller_cycle(itascc_controller* c, double t) {
    int err = outputs_and_jacobians(c);
    if (err != 0) return err;
    c->d.t = t;
    itascc_setpoints(c, t);
    solve_levels(c);
    if (c->d.status != ITASCC_CYCLE_OK) {
        for (int j = 0; j < NQ; ++j) c->d.qdot[j] = c->safe_last ? c->qdot_good[j] : 0.0;
    } else {
        itascc_limit_velocity(c);  /* a safety net: the pinv's limits in priority leave none */
        double keep = 1.0;
        for (int l = 0; l < NLEV; ++l) keep = itascc_fmin(keep, c->level_scale[l]);
        c->d.velocity_scaled = c->d.velocity_scaled || keep < 1.0 || c->n_saturated > 0;
        c->d.velocity_scale *= keep;
        memcpy(c->qdot_good, c->d.qdot, sizeof(double) * NQ);
    }
    c->d.steps++;
    return 0;
}
#endif

#if ITASCC_SCHEME_ACC
/* tau = M qdd + h, with qdd scaled back (by the largest s in [0, 1]) where a torque limit
 * binds: each joint's torque h_j + s (M qdd)_j is linear in s. A torque beyond its limit at
 * s = 0 (h alone: gravity and Coriolis) is clipped. */
static void torques(itascc_controller* c) {
    double Mx[NQ + 1], s = 1.0;
    for (int i = 0; i < NQ; ++i) {
        double v = 0.0;
        for (int j = 0; j < NQ; ++j) v += c->Mq[i + (size_t)j * NQ] * c->d.qdd[j];
        Mx[i] = v;
    }
    for (int i = 0; i < NQ; ++i) {
        double lim = c->tau_max[i], h = c->hq[i], m = Mx[i];
        if (!(lim > 0.0) || !isfinite(lim) || fabs(h + m) <= lim) continue;
        if (fabs(h) >= lim) continue;  /* clipped below */
        double si = m > 0.0 ? (lim - h) / m : (-lim - h) / m;
        s = itascc_fmin(s, itascc_fmax(si, 0.0));
    }
    c->d.torque_scale = s;
    c->d.torque_limited = 0;
    for (int i = 0; i < NQ; ++i) {
        c->d.qdd[i] *= s;
        double tau = c->hq[i] + s * Mx[i], lim = c->tau_max[i];
        if (lim > 0.0 && isfinite(lim) && fabs(tau) > lim) {
            tau = copysign(lim, tau);
            c->d.torque_limited = 1;
        }
        c->d.tau[i] = tau;
    }
    c->d.torque_limited |= s < 1.0;
}

/* One cycle of the acceleration scheme: y, A, B and d/dt (A qdot - B chi_u_dot) at the
 * measured qdot, M and h; the levels solved for qdd (in d.qdot's place: the solvers are the
 * velocity scheme's, over another variable); the torques. On a failed solve, the safe
 * command brakes: qdd = -limit_gain qdot, with gravity held (tau = M qdd + h). */
static int controller_cycle_acc(itascc_controller* c, double t) {
    itascc_model* s = &c->m;
    int err = outputs_and_jacobians(c);
    if (err != 0) return err;
    if (itascc_model_kin(s) != 0) return ITASCC_E_FUNCTION;
    itascc_model_args(s);
    s->arg[6] = c->qd_in;
    s->arg[7] = c->chi_u_dot;
    s->arg[8] = c->wrench;
    s->res[0] = c->adq;
    if (ITASCC_FN_ACC(s->arg, s->res, s->iw, s->w, 0) != 0) return ITASCC_E_FUNCTION;
    s->res[0] = c->Mq;
    s->res[1] = c->hq;
    if (ITASCC_FN_DYN(s->arg, s->res, s->iw, s->w, 0) != 0) return ITASCC_E_FUNCTION;
    c->d.t = t;
    itascc_setpoints_acc(c, t);
    solve_levels(c);
    if (c->d.status != ITASCC_CYCLE_OK) {
        for (int j = 0; j < NQ; ++j) c->d.qdot[j] = -c->limit_gain * c->qd_in[j];
    } else if (c->solver == ITASCC_SOLVER_PINV) {
        itascc_limit_accel(c);
    }
    memcpy(c->d.qdd, c->d.qdot, sizeof(double) * NQ);
    memcpy(c->d.qdot, c->qd_in, sizeof(double) * NQ);
    torques(c);
    c->d.steps++;
    return 0;
}
#endif


/* ------------------------------------------------------------------ memory and set-up */

#define QP_WORK_D() itascc_qp_work_doubles(BLK_MAXQ, QP_MAXM)
#define QP_WORK_I() itascc_qp_work_ints(BLK_MAXQ, QP_MAXM)

size_t ITASCC_API(memory_size)(void) {
    return sizeof(itascc_controller) + sizeof(double) * QP_WORK_D() + sizeof(int) * QP_WORK_I();
}

static int valid(const itascc_controller* c) { return c != NULL && c->magic == ITASCC_MAGIC; }

static void set_scalars(itascc_controller* c, const double* v) {
    c->lam_max = v[ITASCC_SCALAR_LAM_MAX];
    c->eps_sigma = v[ITASCC_SCALAR_EPS_SIGMA];
    c->limit_gain = v[ITASCC_SCALAR_LIMIT_GAIN];
    c->qp_reg = v[ITASCC_SCALAR_QP_REG];
    c->safe_last = v[ITASCC_SCALAR_SAFE_LAST] != 0.0;
    int on = v[ITASCC_SCALAR_ESTIMATION] != 0.0;
    if (on && !c->est.enabled) c->est.have_t = 0;  /* no prediction across the time off */
    c->est.enabled = on;
    c->est.trail_ds = v[ITASCC_SCALAR_TRAIL_DS];
    double r = v[ITASCC_SCALAR_REGAIN_AFTER];
    c->est.regain = r < 0.0 ? 0 : r > 1e9 ? 1000000000 : (int)r;
}

double itascc_scalar(const itascc_controller* c, int k) {
    switch (k) {
    case ITASCC_SCALAR_LAM_MAX: return c->lam_max;
    case ITASCC_SCALAR_EPS_SIGMA: return c->eps_sigma;
    case ITASCC_SCALAR_LIMIT_GAIN: return c->limit_gain;
    case ITASCC_SCALAR_QP_REG: return c->qp_reg;
    case ITASCC_SCALAR_SAFE_LAST: return c->safe_last;
    case ITASCC_SCALAR_ESTIMATION: return c->est.enabled;
    case ITASCC_SCALAR_TRAIL_DS: return c->est.trail_ds;
    case ITASCC_SCALAR_REGAIN_AFTER: return c->est.regain;
    default: return NAN;
    }
}

/* Each block's rows as runs of consecutive rows of A (pinv_blocks copies a run at once) */
static void block_runs(itascc_controller* c) {
    int n = 0;
    for (int k = 0; k < NBLK; ++k) {
        const itascc_block bk = itascc_block_of(k);
        c->brun0[k] = n;
        for (int i = 0; i < bk.ny; ++i) {
            if (i > 0 && bk.y[i] == bk.y[i - 1] + 1) { c->brun_len[n - 1]++; continue; }
            c->brun_src[n] = bk.y[i];
            c->brun_dst[n] = i;
            c->brun_len[n] = 1;
            ++n;
        }
    }
    c->brun0[NBLK] = n;
}

ITASCC_CONTROLLER_T* ITASCC_API(init)(void* mem, size_t size, int solver) {
    if (mem == NULL || size < ITASCC_API(memory_size)() || ((size_t)mem) % sizeof(double) != 0)
        return NULL;
    if (solver != ITASCC_SOLVER_PINV && solver != ITASCC_SOLVER_QP) return NULL;
    itascc_controller* c = (itascc_controller*)mem;
    const itascc_task_desc* T = &itascc_task;
    memset(c, 0, sizeof *c);
    c->magic = ITASCC_MAGIC;
    c->solver = solver;
    block_runs(c);
    itascc_model_reset(&c->m);
    memcpy(c->kind, T->kind, sizeof c->kind);
    memcpy(c->level, T->level, sizeof c->level);
    memcpy(c->prof, T->prof, sizeof c->prof);
    memcpy(c->tab_off, T->tab_off, sizeof c->tab_off);
    memcpy(c->tab_len, T->tab_len, sizeof c->tab_len);
    memcpy(c->gain, T->gain, sizeof c->gain);
    memcpy(c->weight, T->weight, sizeof c->weight);
    memcpy(c->lower, T->lower, sizeof c->lower);
    memcpy(c->upper, T->upper, sizeof c->upper);
    memcpy(c->band, T->band, sizeof c->band);
    memcpy(c->max_rate, T->max_rate, sizeof c->max_rate);
    memcpy(c->prof_par, T->prof_par, sizeof c->prof_par);
    memcpy(c->tab, T->tab, sizeof c->tab);
    memcpy(c->wq, T->wq, sizeof c->wq);
    memcpy(c->q_lo, T->q_lo, sizeof c->q_lo);
    memcpy(c->q_hi, T->q_hi, sizeof c->q_hi);
    memcpy(c->v_max, T->v_max, sizeof c->v_max);
    memcpy(c->kp, T->kp, sizeof c->kp);
    memcpy(c->kd, T->kd, sizeof c->kd);
    memcpy(c->a_max, T->a_max, sizeof c->a_max);
    memcpy(c->tau_max, T->tau_max, sizeof c->tau_max);
    itascc_estimator* e = &c->est;
    memcpy(e->mean0, T->u_mean0, sizeof e->mean0);
    memcpy(e->sigma0, T->u_sigma0, sizeof e->sigma0);
    memcpy(e->qn, T->u_qn, sizeof e->qn);
    memcpy(e->reset_after, T->reset_after, sizeof e->reset_after);
    memcpy(e->z_sigma, T->z_sigma, sizeof e->z_sigma);
    memcpy(e->z_gate, T->z_gate, sizeof e->z_gate);
    e->enabled = 1;
    set_scalars(c, T->scalars);
    c->d.qp_failed_level = -1;
    c->d.velocity_scale = 1.0;
    c->d.torque_scale = 1.0;
    if (ITASCC_API(reset)(c, T->q_nominal) != 0) {
        c->magic = 0;
        return NULL;
    }
    return c;
}

int ITASCC_API(reset)(ITASCC_CONTROLLER_T* c, const double* q0) {
    if (!valid(c) || q0 == NULL || itascc_check_vec(q0, NQ, 0) >= 0) return ITASCC_E_ARGUMENT;
    itascc_model_reset(&c->m);
    memcpy(c->m.q, q0, sizeof(double) * NQ);
    for (int i = 0; i < NY; ++i) c->d.active[i] = 0;
    for (int j = 0; j < NQ; ++j) { c->d.qdot[j] = 0.0; c->qdot_good[j] = 0.0; }
    c->have_pred = 0;
    c->have_off = 0;
    c->floor_first = 0;
    for (size_t i = 0; i < sizeof c->warm / sizeof c->warm[0]; ++i) c->warm[i] = 0.0;
    for (size_t i = 0; i < sizeof c->warm_prev / sizeof c->warm_prev[0]; ++i) c->warm_prev[i] = 0.0;
    for (size_t i = 0; i < sizeof c->warm_flags / sizeof c->warm_flags[0]; ++i) c->warm_flags[i] = 0;
    for (size_t i = 0; i < sizeof c->qhint_m / sizeof c->qhint_m[0]; ++i) c->qhint_m[i] = -1;
    memset(c->qnull_skip, 0, sizeof c->qnull_skip);
    c->d.steps = 0;
    c->d.status = ITASCC_CYCLE_OK;
    itascc_estimator* e = &c->est;
    itascc_est_prior(e, c->chi_u, -1);
    for (int i = 0; i < NU; ++i) { c->chi_u_dot[i] = 0.0; c->ff_rate[i] = 0.0; }
    for (int k = 0; k < NCONT + 1; ++k) { c->curv[k] = NAN; c->s_rate[k] = 0.0; }
    e->have_t = 0;
    e->n_used = 0;
    e->resets = 0;
    e->undone = 0;
    e->closure_steps[0] = e->closure_steps[1] = -1;
    e->reacquired = 0;
    e->refused = 0;
    e->nis = 0.0;
    e->trail_n = 0;
    for (int k = 0; k < NCONT + 1; ++k) e->s_total[k] = 0.0;
    for (int i = 0; i < NZ; ++i) { e->used[i] = 0; e->innov[i] = NAN; e->gated_run[i] = 0; }
    memcpy(c->m.chi_u, c->chi_u, sizeof(double) * NU);
    return itascc_model_close(&c->m);
}

/* ------------------------------------------------------------------ the cycle */

static void publish(itascc_controller* c) {
    ITASCC_DIAGNOSTICS_T* d = &c->d;
    for (int l = 0; l < NLEV; ++l) {
        d->level_residual[l] = c->diag[l].residual;
        d->level_sigma_min[l] = c->diag[l].sigma_min;
        d->level_damping[l] = c->diag[l].damping;
        d->level_rank[l] = c->diag[l].rank;
        d->level_rows[l] = c->diag[l].rows;
        d->level_iterations[l] = c->diag[l].iterations;
        d->level_scale[l] = c->level_scale[l];
    }
    d->joints_saturated = c->n_saturated;
    d->gn_iterations = c->m.gn_iterations;
    d->gn_residual = c->m.gn_residual;
}

/* One cycle at c->m.q (and c->qd_in): predict chi_f, estimate, control. A cycle that cannot
 * close the loops commands the safe command: the velocity scheme's (zero or the last good
 * qdot), or the acceleration scheme's brake, qdd = -limit_gain qdot with gravity held by the
 * last M and h. Returns the cycle's status, or a C API error (< 0). */
static int run_cycle(itascc_controller* c, const double* z, double t) {
    predict_features(c);
    int err = estimate_cycle(c, z, t);
#if ITASCC_SCHEME_ACC
    if (err == 0) err = controller_cycle_acc(c, t);
#else
    if (err == 0) err = controller_cycle(c, t);
#endif
    if (err != 0) {
        if (c->have_pred) memcpy(c->m.chi_f, c->f_pred, sizeof(double) * NF);  /* last solution */
        c->m.solved = 0;
        c->m.start_on_floor = 0;  /* the next start is the last solution: gn first */
        c->floor_first = 0;
        c->have_pred = 0;
        c->have_off = 0;
        if (err != ITASCC_E_CLOSURE) { publish(c); return err; }
        c->d.status = ITASCC_CYCLE_CLOSURE_FAILED;
#if ITASCC_SCHEME_ACC
        for (int j = 0; j < NQ; ++j) c->d.qdd[j] = -c->limit_gain * c->qd_in[j];
        torques(c);
#else
        for (int j = 0; j < NQ; ++j) c->d.qdot[j] = c->safe_last ? c->qdot_good[j] : 0.0;
#endif
    }
    publish(c);
    return c->d.status;
}

int ITASCC_API(step)(ITASCC_CONTROLLER_T* c, const double* q, const double* z, double t,
                     double* qdot) {
    if (ITASCC_SCHEME_ACC) return ITASCC_E_UNSUPPORTED;  /* step_acc: from q and qdot */
    if (!valid(c) || q == NULL || qdot == NULL || (NZ > 0 && z == NULL)) return ITASCC_E_ARGUMENT;
    /* z: NaN marks a measurement absent this cycle */
    if (itascc_check_vec(q, NQ, 0) >= 0 || (NZ > 0 && itascc_check_vec(z, NZ, 1) >= 0)
        || !(fabs(t) <= ITASCC_MAX_INPUT))
        return ITASCC_E_ARGUMENT;
    memcpy(c->m.q, q, sizeof(double) * NQ);
    int r = run_cycle(c, z, t);
    if (r >= 0) memcpy(qdot, c->d.qdot, sizeof(double) * NQ);
    return r;
}

int ITASCC_API(step_acc)(ITASCC_CONTROLLER_T* c, const double* q, const double* qdot,
                         const double* z, double t, double* tau) {
    if (!ITASCC_SCHEME_ACC) return ITASCC_E_UNSUPPORTED;  /* step: from q alone */
    if (!valid(c) || q == NULL || qdot == NULL || tau == NULL || (NZ > 0 && z == NULL))
        return ITASCC_E_ARGUMENT;
    if (itascc_check_vec(q, NQ, 0) >= 0 || itascc_check_vec(qdot, NQ, 0) >= 0
        || (NZ > 0 && itascc_check_vec(z, NZ, 1) >= 0) || !(fabs(t) <= ITASCC_MAX_INPUT))
        return ITASCC_E_ARGUMENT;
    memcpy(c->m.q, q, sizeof(double) * NQ);
    memcpy(c->qd_in, qdot, sizeof(double) * NQ);
    int r = run_cycle(c, z, t);
    if (r >= 0) memcpy(tau, c->d.tau, sizeof(double) * NQ);
    return r;
}

/* ------------------------------------------------------------------ settings */

/* The array behind a setting (doubles or ints); NULL for the special ones. Its length is
 * SETTING_LENGTH's (one table, from itascc/contract.py). */
static double* setting_dbl(itascc_controller* c, int k) {
    itascc_estimator* e = &c->est;
    switch (k) {
    case ITASCC_SET_GAIN: return c->gain;
    case ITASCC_SET_WEIGHT: return c->weight;
    case ITASCC_SET_LOWER: return c->lower;
    case ITASCC_SET_UPPER: return c->upper;
    case ITASCC_SET_BAND: return c->band;
    case ITASCC_SET_MAX_RATE: return c->max_rate;
    case ITASCC_SET_PROF_PAR: return c->prof_par;
    case ITASCC_SET_TAB: return c->tab;
    case ITASCC_SET_WQ: return c->wq;
    case ITASCC_SET_Q_LO: return c->q_lo;
    case ITASCC_SET_Q_HI: return c->q_hi;
    case ITASCC_SET_V_MAX: return c->v_max;
    case ITASCC_SET_CHI_U: return c->chi_u;
    case ITASCC_SET_CHI_U_DOT: return c->chi_u_dot;
    case ITASCC_SET_P: return c->m.p;
    case ITASCC_SET_U_MEAN0: return e->mean0;
    case ITASCC_SET_U_SIGMA0: return e->sigma0;
    case ITASCC_SET_U_QN: return e->qn;
    case ITASCC_SET_RESET_AFTER: return e->reset_after;
    case ITASCC_SET_Z_SIGMA: return e->z_sigma;
    case ITASCC_SET_Z_GATE: return e->z_gate;
    case ITASCC_SET_P_COV: return e->P;
    case ITASCC_SET_KP: return c->kp;
    case ITASCC_SET_KD: return c->kd;
    case ITASCC_SET_A_MAX: return c->a_max;
    case ITASCC_SET_TAU_MAX: return c->tau_max;
    case ITASCC_SET_WRENCH: return c->wrench;
    default: return NULL;
    }
}

static int* setting_int(itascc_controller* c, int k) {
    switch (k) {
    case ITASCC_SET_KIND: return c->kind;
    case ITASCC_SET_LEVEL: return c->level;
    case ITASCC_SET_PROF: return c->prof;
    case ITASCC_SET_TAB_OFF: return c->tab_off;
    case ITASCC_SET_TAB_LEN: return c->tab_len;
    default: return NULL;
    }
}

static const int SETTING_LENGTH[ITASCC_N_SETTINGS] = ITASCC_SETTING_LENGTHS;
static const int SETTING_BOUND[ITASCC_N_SETTINGS] = ITASCC_SETTING_BOUNDS;

int ITASCC_API(setting_length)(int setting) {
    return setting >= 0 && setting < ITASCC_N_SETTINGS ? SETTING_LENGTH[setting] : -1;
}

/* bounds may be infinite (no bound) */
static int is_bound(int k) { return k >= 0 && k < ITASCC_N_SETTINGS && SETTING_BOUND[k]; }

int ITASCC_API(set)(ITASCC_CONTROLLER_T* c, int setting, const double* v, int n, int* bad) {
    if (bad) *bad = -1;
    if (!valid(c) || (n > 0 && v == NULL)) return ITASCC_E_ARGUMENT;
    int len = ITASCC_API(setting_length)(setting);
    int up_to = setting == ITASCC_SET_TAB;
    if (len < 0 || setting_int(c, setting) != NULL) return ITASCC_E_ARGUMENT;
    if (n < 0 || n > len || (!up_to && n != len)) return ITASCC_E_ARGUMENT;
    /* bounds may be infinite (no bound); everything else finite and in range */
    for (int i = 0; i < n; ++i)
        if (isnan(v[i]) || (!is_bound(setting) && !(fabs(v[i]) <= ITASCC_MAX_INPUT))) {
            if (bad) *bad = i;
            return ITASCC_E_ARGUMENT;
        }
    switch (setting) {  /* those that move chi_u, p or the estimate: the closures' steps change */
    case ITASCC_SET_CHI_U: case ITASCC_SET_CHI_U_DOT: case ITASCC_SET_P: case ITASCC_SET_U_MEAN0:
    case ITASCC_SET_U_SIGMA0: case ITASCC_SET_P_COV: case ITASCC_SET_SCALARS:
    case ITASCC_SET_RESTART: case ITASCC_SET_CURVATURE:
        c->have_off = 0;
        c->floor_first = 0;
        break;
    default: break;
    }
    itascc_estimator* e = &c->est;
    switch (setting) {
    case ITASCC_SET_SCALARS:
        set_scalars(c, v);
        return 0;
    case ITASCC_SET_RESTART: {  /* (group): its rates zero, its covariance sigma0 */
        if (!(v[0] >= 0 && v[0] < NGROUPS)) { if (bad) *bad = 0; return ITASCC_E_ARGUMENT; }
        itascc_est_inflate(e, (int)v[0]);
        for (int i = 0; i < NZ; ++i) e->gated_run[i] = 0;
        return 0;
    }
    case ITASCC_SET_CURVATURE:  /* (kappa..., on...) a contour; off: no feed-forward */
        for (int k = 0; k < NCONT; ++k) c->curv[k] = v[NCONT + k] != 0.0 ? v[k] : NAN;
        return 0;
    default: break;
    }
    double* dst = setting_dbl(c, setting);
    if (n > 0) memcpy(dst, v, sizeof(double) * (size_t)n);
    if (setting == ITASCC_SET_P) c->m.solved = 0;
    if (setting == ITASCC_SET_CHI_U_DOT)  /* the estimator's rates too */
        for (int i = 0; i < NU; ++i) if (itascc_task.vel_index[i] >= 0) e->xv[i] = c->chi_u_dot[i];
    if (setting == ITASCC_SET_U_MEAN0 || setting == ITASCC_SET_U_SIGMA0)
        itascc_est_prior(e, c->chi_u, -1);  /* a new prior restarts the estimate */
    return 0;
}

int ITASCC_API(set_int)(ITASCC_CONTROLLER_T* c, int setting, const int* v, int n, int* bad) {
    if (bad) *bad = -1;
    int len = ITASCC_API(setting_length)(setting);
    int* dst = valid(c) ? setting_int(c, setting) : NULL;
    if (dst == NULL || v == NULL || n != len) return ITASCC_E_ARGUMENT;
    for (int i = 0; i < n; ++i) {
        int x = v[i], ok = 1;
        switch (setting) {
        case ITASCC_SET_KIND: ok = x >= ITASCC_ROW_NONE && x <= ITASCC_ROW_INEQUALITY; break;
        case ITASCC_SET_LEVEL: ok = x >= 0 && x < NLEV; break;
        case ITASCC_SET_PROF: ok = x >= ITASCC_PROFILE_CONSTANT && x <= ITASCC_PROFILE_TABLE; break;
        default: ok = x >= 0 && x <= 2 * TAB_MAX; break;  /* table offsets and lengths */
        }
        if (!ok) { if (bad) *bad = i; return ITASCC_E_ARGUMENT; }
    }
    memcpy(dst, v, sizeof(int) * (size_t)n);
    return 0;
}

int ITASCC_API(get)(const ITASCC_CONTROLLER_T* c, int setting, double* out, int n) {
    if (!valid(c)) return ITASCC_E_ARGUMENT;
    itascc_controller* cc = (itascc_controller*)c;  /* read only: the look-up is shared */
    const double* src = setting_dbl(cc, setting);
    const int* isrc = src ? NULL : setting_int(cc, setting);
    int len = setting == ITASCC_SET_CURVATURE ? NCONT  /* (kappa, on) is set, kappa is read */
              : setting == ITASCC_SET_RESTART ? -1 : ITASCC_API(setting_length)(setting);
    if (len < 0 || out == NULL || n < len) return ITASCC_E_ARGUMENT;
    for (int i = 0; i < len; ++i)
        out[i] = src ? src[i] : isrc ? (double)isrc[i]
                 : setting == ITASCC_SET_SCALARS ? itascc_scalar(c, i) : c->curv[i];
    return len;
}

/* ------------------------------------------------------------------ named settings by index */

static int row_ok(const itascc_controller* c, int row) { return valid(c) && row >= 0 && row < NY; }
static int num_ok(double v, double lo) { return v >= lo && v <= ITASCC_MAX_INPUT; }

int ITASCC_API(set_weight)(ITASCC_CONTROLLER_T* c, int row, double w) {
    if (!row_ok(c, row) || !num_ok(w, 0.0)) return ITASCC_E_ARGUMENT;
    c->weight[row] = w;
    return 0;
}

int ITASCC_API(set_gain)(ITASCC_CONTROLLER_T* c, int row, double k) {
    if (!row_ok(c, row) || !num_ok(k, 0.0)) return ITASCC_E_ARGUMENT;
    c->gain[row] = k;
    return 0;
}

int ITASCC_API(set_max_rate)(ITASCC_CONTROLLER_T* c, int row, double rate) {
    if (!row_ok(c, row) || !num_ok(rate, 0.0)) return ITASCC_E_ARGUMENT;
    c->max_rate[row] = rate;
    return 0;
}

int ITASCC_API(set_bounds)(ITASCC_CONTROLLER_T* c, int row, double lower, double upper) {
    if (!row_ok(c, row) || c->kind[row] != ITASCC_ROW_INEQUALITY || isnan(lower) || isnan(upper)
        || lower > upper || lower == INFINITY || upper == -INFINITY)
        return ITASCC_E_ARGUMENT;
    c->lower[row] = lower;
    c->upper[row] = upper;
    return 0;
}

int ITASCC_API(set_target)(ITASCC_CONTROLLER_T* c, int row, int profile, const double* params) {
    if (!row_ok(c, row) || c->kind[row] == ITASCC_ROW_INEQUALITY || params == NULL
        || profile < ITASCC_PROFILE_CONSTANT || profile >= ITASCC_PROFILE_TABLE
        || itascc_check_vec(params, 4, 0) >= 0)
        return ITASCC_E_ARGUMENT;
    c->prof[row] = profile;
    memcpy(c->prof_par + 4 * row, params, sizeof(double) * 4);
    return 0;
}

int ITASCC_API(set_joint_limits)(ITASCC_CONTROLLER_T* c, int joint, double lower, double upper,
                                 double velocity) {
    if (!valid(c) || joint < 0 || joint >= NQ || isnan(lower) || isnan(upper) || lower > upper
        || !(velocity > 0.0))
        return ITASCC_E_ARGUMENT;
    c->q_lo[joint] = lower;
    c->q_hi[joint] = upper;
    c->v_max[joint] = velocity;
    return 0;
}

int ITASCC_API(set_joint_weight)(ITASCC_CONTROLLER_T* c, int joint, double w) {
    if (!valid(c) || joint < 0 || joint >= NQ || !(w >= 1.0 / ITASCC_MAX_INPUT)
        || !(w <= ITASCC_MAX_INPUT))
        return ITASCC_E_ARGUMENT;
    c->wq[joint] = w;
    return 0;
}

int ITASCC_API(set_damping)(ITASCC_CONTROLLER_T* c, double lam_max, double sigma_threshold) {
    if (!valid(c) || !num_ok(lam_max, 0.0) || !num_ok(sigma_threshold, 0.0))
        return ITASCC_E_ARGUMENT;
    c->lam_max = lam_max;
    c->eps_sigma = sigma_threshold;
    return 0;
}

int ITASCC_API(set_measurement_sigma)(ITASCC_CONTROLLER_T* c, int k, double sigma) {
    if (!valid(c) || k < 0 || k >= NZ || !num_ok(sigma, 0.0) || !(sigma * sigma > 0.0))
        return ITASCC_E_ARGUMENT;
    c->est.z_sigma[k] = sigma;
    return 0;
}

int ITASCC_API(set_curvature)(ITASCC_CONTROLLER_T* c, int contour, double kappa) {
    if (!valid(c) || contour < 0 || contour >= NCONT || itascc_task.cont_ff_u[contour] < 0
        || !(isnan(kappa) || fabs(kappa) <= ITASCC_MAX_INPUT))
        return ITASCC_E_ARGUMENT;
    c->curv[contour] = kappa;
    return 0;
}

int ITASCC_API(set_uncertainty)(ITASCC_CONTROLLER_T* c, const double* chi_u,
                                const double* chi_u_dot) {
    if (!valid(c) || (NU > 0 && chi_u == NULL)) return ITASCC_E_ARGUMENT;
    if (NU == 0) return 0;
    if (ITASCC_API(set)(c, ITASCC_SET_CHI_U, chi_u, NU, NULL) != 0
        || (chi_u_dot != NULL && itascc_check_vec(chi_u_dot, NU, 0) >= 0))
        return ITASCC_E_ARGUMENT;
    return chi_u_dot ? ITASCC_API(set)(c, ITASCC_SET_CHI_U_DOT, chi_u_dot, NU, NULL) : 0;
}

int ITASCC_API(restart_uncertainty)(ITASCC_CONTROLLER_T* c, int group) {
    double g = group;
    return ITASCC_API(set)(c, ITASCC_SET_RESTART, &g, 1, NULL);
}

int ITASCC_API(set_estimation)(ITASCC_CONTROLLER_T* c, int enabled) {
    if (!valid(c)) return ITASCC_E_ARGUMENT;
    if (enabled && !c->est.enabled) { c->est.have_t = 0; c->have_off = 0; c->floor_first = 0; }
    c->est.enabled = enabled != 0;
    return 0;
}

/* ------------------------------------------------------------------ names, once at set-up */

int ITASCC_API(find)(int kind, const char* name) {
    const char* const* names;
    int n;
    switch (kind) {
    case ITASCC_NAME_Q: names = itascc_task.names_q; n = NQ; break;
    case ITASCC_NAME_Y: names = itascc_task.names_y; n = NY; break;
    case ITASCC_NAME_Z: names = itascc_task.names_z; n = NZ; break;
    case ITASCC_NAME_CHI_U: names = itascc_task.names_u; n = NU; break;
    case ITASCC_NAME_GROUP: names = itascc_task.names_group; n = NGROUPS_NAMED; break;
    case ITASCC_NAME_LOOP: names = itascc_task.loop_names; n = NLOOPS; break;
    default: return -1;
    }
    if (name == NULL) return -1;
    for (int i = 0; i < n; ++i)
        if (strcmp(names[i], name) == 0) return i;
    return -1;
}

const char* ITASCC_API(name)(int kind, int index) {
    int n = kind == ITASCC_NAME_Q ? NQ : kind == ITASCC_NAME_Y ? NY : kind == ITASCC_NAME_Z ? NZ
            : kind == ITASCC_NAME_CHI_U ? NU : kind == ITASCC_NAME_GROUP ? NGROUPS_NAMED
            : kind == ITASCC_NAME_LOOP ? NLOOPS : 0;
    if (index < 0 || index >= n) return NULL;
    switch (kind) {
    case ITASCC_NAME_Q: return itascc_task.names_q[index];
    case ITASCC_NAME_Y: return itascc_task.names_y[index];
    case ITASCC_NAME_Z: return itascc_task.names_z[index];
    case ITASCC_NAME_CHI_U: return itascc_task.names_u[index];
    case ITASCC_NAME_GROUP: return itascc_task.names_group[index];
    default: return itascc_task.loop_names[index];
    }
}

/* ------------------------------------------------------------------ reading the state */

const ITASCC_DIAGNOSTICS_T* ITASCC_API(diagnostics)(const ITASCC_CONTROLLER_T* c) {
    return valid(c) ? &c->d : NULL;
}

const double* ITASCC_API(chi_f)(const ITASCC_CONTROLLER_T* c) { return valid(c) ? c->m.chi_f : NULL; }

int ITASCC_API(estimate)(const ITASCC_CONTROLLER_T* c, ITASCC_ESTIMATE_T* out) {
    if (!valid(c) || out == NULL) return ITASCC_E_ARGUMENT;
    const itascc_estimator* e = &c->est;
    memset(out, 0, sizeof *out);
    memcpy(out->chi_u, c->chi_u, sizeof(double) * NU);
    /* the rates the control law uses: estimated or set */
    for (int i = 0; i < NU; ++i)
        out->chi_u_dot[i] = itascc_task.vel_index[i] >= 0 ? e->xv[i] : c->chi_u_dot[i];
    memcpy(out->P, e->P, sizeof(double) * NX * NX);
    memcpy(out->z_hat, e->zhat, sizeof(double) * NZ);
    memcpy(out->H_u, e->H, sizeof(double) * NZ * NU);
    memcpy(out->innovation, e->innov, sizeof(double) * NZ);
    int m = e->n_used > 0 ? e->n_used : 0;
    memcpy(out->S, e->S, sizeof(double) * (size_t)(m * m));
    out->nis = e->nis;
    memcpy(out->used, e->used, sizeof(int) * NZ);
    out->n_used = e->n_used;
    out->resets = e->resets;
    out->undone = e->undone;
    out->reacquired = e->reacquired;
    out->refused = e->refused;
    out->closure_steps[0] = e->closure_steps[0];
    out->closure_steps[1] = e->closure_steps[1];
    memcpy(out->s_total, e->s_total, sizeof(double) * NCONT);
    memcpy(out->curvature, c->curv, sizeof(double) * NCONT);
    memcpy(out->s_rate, c->s_rate, sizeof(double) * NCONT);
    memcpy(out->p, c->m.p, sizeof(double) * NP);
    out->enabled = e->enabled;
    return 0;
}

int ITASCC_API(trail)(const ITASCC_CONTROLLER_T* c, const double** rows) {
    if (!valid(c)) return ITASCC_E_ARGUMENT;
    if (rows) *rows = c->est.trail;
    return c->est.trail_n;
}

/* ------------------------------------------------------------------ the pinv kernel alone */

size_t ITASCC_API(pinv_kernel_work)(int rows, int n, int nlev) {
    return itascc_level_work_doubles(rows, n)
           + ((size_t)nlev + 1) * (sizeof(itascc_level_diag) / sizeof(double) + 1);
}

int ITASCC_API(pinv_kernel)(const double* A, int rows, int n, const double* b, const int* level,
                            const double* weight, const double* wq, double lam_max, double eps,
                            double* qdot, double* work, size_t work_doubles) {
    if (A == NULL || b == NULL || level == NULL || weight == NULL || wq == NULL || qdot == NULL
        || work == NULL || rows < 1 || n < 1)
        return ITASCC_E_ARGUMENT;
    int nlev = 0;
    for (int i = 0; i < rows; ++i) {
        if (level[i] >= rows) return ITASCC_E_ARGUMENT;
        if (level[i] + 1 > nlev) nlev = level[i] + 1;
    }
    for (int j = 0; j < n; ++j) if (!(wq[j] > 0.0)) return ITASCC_E_ARGUMENT;
    if (work_doubles < ITASCC_API(pinv_kernel_work)(rows, n, nlev)) return ITASCC_E_MEMORY;
    memset(work, 0, sizeof(double) * work_doubles);
    itascc_level_work ws;
    itascc_level_work_carve(&ws, work, rows, n);
    itascc_level_diag* diag = (itascc_level_diag*)(void*)(work + itascc_level_work_doubles(rows, n));
    itascc_solve_levels(A, rows, rows, n, b, level, weight, nlev, wq, lam_max, eps, qdot, NULL,
                        diag, &ws);
    return 0;
}

void ITASCC_API(closure)(const ITASCC_CONTROLLER_T* c, int* iterations, double* residual,
                         int* fail_loop) {
    if (iterations) *iterations = c->m.gn_iterations;
    if (residual) *residual = c->m.gn_residual;
    if (fail_loop) *fail_loop = c->m.fail_loop;
}
