/* The itascc runtime: the static C of every compiled task's control and estimation loop.
 *
 * This header is internal to the runtime. Each task's build compiles the runtime sources
 * (model.c, levels_fixed.c, setpoints.c, estimator.c, qp_levels.c, controller.c) with
 * -DITASCC_CONFIG="<task>_config.h" (levels.c and qp_dense.c, which do not read it, are
 * compiled once per machine): that generated header fixes the dimensions (NQ, NY, ...)
 * as macros, names the task's public API (ITASCC_API(step) -> <task>_step) and its
 * CasADi functions, and includes the public header <task>.h. The task's particulars
 * (names, row kinds, default gains and weights, profiles, layouts) are data in the generated
 * <task>_task.c (the structure itascc_task below).
 *
 * Memory: every state lives in the caller's memory (a Controller or a Model); nothing here
 * allocates, locks or does I/O, and there is no mutable global: re-entrant.
 */
#ifndef ITASCC_RT_H
#define ITASCC_RT_H

#include <math.h>
#include <stddef.h>
#include <string.h>

#include ITASCC_CONFIG

#include "itascc_math.h"
#include "qp_dense.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

/* An angle's difference into [-pi, pi] (unchanged where it is there already). */
static inline double itascc_wrap(double a) {
    return fabs(a) > M_PI ? remainder(a, 2.0 * M_PI) : a;
}

/* ------------------------------------------------------------------ the task as data */

typedef struct {
    const char* loop_names[NLOOPS + 1];
    int loop_row0[NLOOPS + 1];  /* first feature coordinate of each loop */
    int loop_nf[NLOOPS + 1];    /* its number of features (and of residual rows) */
    double chi_f_nominal[NF + 1], p0[NP + 1], q_nominal[NQ + 1];
    const char* names_q[NQ + 1];
    const char* names_y[NY + 1];
    const char* names_z[NZ + 1];
    const char* names_u[NU + 1];
    const char* names_group[NGROUPS + 1];
    /* defaults of the run-time settings */
    int kind[NY + 1], level[NY + 1], prof[NY + 1], tab_off[NY + 1], tab_len[NY + 1];
    double gain[NY + 1], weight[NY + 1], lower[NY + 1], upper[NY + 1], band[NY + 1];
    double max_rate[NY + 1], prof_par[4 * NY + 4], kp[NY + 1], kd[NY + 1];
    int y_angle[NY + 1], z_angle[NZ + 1];  /* angles: their errors wrap to (-pi, pi] */
    int tab_n;  /* (t, v) points of the spec's tables */
    double tab[2 * TAB_MAX + 2];
    double wq[NQ + 1], q_lo[NQ + 1], q_hi[NQ + 1], v_max[NQ + 1], a_max[NQ + 1], tau_max[NQ + 1];
    double u_mean0[NU + 1], u_sigma0[NU + 1], u_qn[NU + 1], reset_after[NGROUPS + 1];
    double z_sigma[NZ + 1], z_gate[NZ + 1];
    int z_regain[NZ + 1];  /* each measurement's regain_after; -1: the scalar's */
    double scalars[ITASCC_N_SCALARS];
    /* estimator layout: chi_u coordinate -> index of its rate in the state (NU + k) or -1;
     * its group */
    int vel_index[NU + 1], group_of[NU + 1];
    /* contour frames: their p offset, along coordinate, absorbed motions (kind 0 tx, 1 ty,
     * 2 rz, and the chi_u index), the rotation coordinate that the curvature feed-forward
     * turns (-1: none) */
    int cont_p[NCONT + 1], cont_along[NCONT + 1], cont_nabs[NCONT + 1];
    int cont_abs_kind[NCONT + 1][4], cont_abs_u[NCONT + 1][4], cont_ff_u[NCONT + 1];
    /* the independent blocks: block k has joints blk_q[blk_q0[k] .. blk_q0[k+1]) and rows
     * blk_y[blk_y0[k] .. blk_y0[k+1]); free_y: the rows that act on no joint */
    int blk_q0[NBLK + 1], blk_q[NQ + 1], blk_y0[NBLK + 1], blk_y[NY + 1], free_y[NFREE_Y + 1];
    /* QP levels: held equality rows of the levels above, inequality rows up to the level */
    int qp_neq[NLEV + 1], qp_nineq[NLEV + 1];
    int qp_max_iter;
} itascc_task_desc;

extern const itascc_task_desc itascc_task;

/* Block k of the task: its joints and rows (indices into q and y). */
typedef struct {
    const int *q, *y;
    int nq, ny;
} itascc_block;

static inline itascc_block itascc_block_of(int k) {
    const itascc_task_desc* T = &itascc_task;
    itascc_block b = {T->blk_q + T->blk_q0[k], T->blk_y + T->blk_y0[k],
                      T->blk_q0[k + 1] - T->blk_q0[k], T->blk_y0[k + 1] - T->blk_y0[k]};
    return b;
}

/* ------------------------------------------------------------------ the model */

typedef int (*itascc_casadi_fn)(const casadi_real** arg, casadi_real** res, casadi_int* iw,
                                casadi_real* w, int mem);

/* The model state and the CasADi work buffers. Every function but kin reads
 * (q, L, J_b, chi_f, chi_u, p): L and J_b, the robot links' poses and body Jacobians, come from
 * kin(q), evaluated once for each new q. */
typedef struct {
    double q[NQ + 1], chi_f[NF + 1], chi_u[NU + 1], p[NP + 1];
    double L[NKL + 1], J_b[NKJ + 1], kin_q[NQ + 1];
    int kin_valid;     /* L and J_b are kin(kin_q) */
    double r[NF + 1], chi_f_next[NF + 1], chi_f_prev[NF + 1];
    double jfb[NJFB + 1];  /* gn's blocks of J_f: loop by loop, column-major */
    double jlu[NJFB + 1];  /* their LU factors at the last Newton step */
    int jpiv[NF + 1];      /* and the LU's row swaps, loop by loop */
    int jlu_valid;         /* jlu and jpiv are a Newton step's (every block regular) */
    double solved_q[NQ + 1], solved_u[NU + 1], solved_p[NP + 1];
    int solved;        /* chi_f is the closure solution for solved_{q,u,p} */
    int unchecked;     /* ... after a Newton step whose residual yAB's r will check, or at a
                        * start taken unevaluated (model.c: UNCHECKED_STEP, UNCHECKED_START) */
    int start_on_floor;  /* the deferred closure's last start was below START_FLOOR */
    int gn_iterations;
    double gn_residual;
    int fail_loop;     /* after a failed closure: the loop with the largest residual */
    double y_scratch[NY + 1];
    double ab_nz[NY * (NQ + NU) + 1];  /* yAB's A and B: their structural nonzeros */
    /* where each of them goes in the dense A and B (column-major), from yAB's sparsity */
    int ab_idx[NY * (NQ + NU) + 1], ab_nnz_a, ab_nnz_b;
    const casadi_real* arg[SZ_ARG + 1];
    casadi_real* res[SZ_RES + 1];
    casadi_int iw[SZ_IW + 1];
    casadi_real w[SZ_W + 1];
} itascc_model;

void itascc_model_reset(itascc_model* s);
void itascc_model_mark_solved(itascc_model* s);
int itascc_model_is_closed(const itascc_model* s);
int itascc_model_close(itascc_model* s);   /* 0, or ITASCC_E_CLOSURE (chi_f restored) */
/* the same for a caller that evaluates, next, a function with output r (yAB): its last
 * Newton step is checked there, by itascc_model_call_checked */
int itascc_model_close_deferred(itascc_model* s);
int itascc_model_call_checked(itascc_model* s, itascc_casadi_fn f, int ir);
int itascc_model_call(itascc_model* s, itascc_casadi_fn f);  /* 0 or ITASCC_E_FUNCTION */
int itascc_model_solve_jf(const itascc_model* s, double* x);  /* J_f^-1 x at the last step */
int itascc_model_kin(itascc_model* s);    /* L, J_b for the current q: 0 or ITASCC_E_FUNCTION */
/* y, A, B at the model's state; A and B get their structural nonzeros only (their zeros must
 * be zero already): 0 or ITASCC_E_FUNCTION */
int itascc_model_yab(itascc_model* s, double* y, double* A, double* B);
void itascc_model_args(itascc_model* s);
int itascc_check_vec(const double* v, int n, int nan_ok);   /* -1 or the first bad index */

/* ------------------------------------------------------------------ the pinv levels */

#include "levels.h"

/* ------------------------------------------------------------------ the estimator */

#define TRAIL_MAX 16384

typedef struct {
    int enabled;
    double xv[NU + 1];                 /* rates of the constant-velocity coordinates */
    double P[NX * NX + 1];             /* covariance of (chi_u, rates), column-major */
    double mean0[NU + 1], sigma0[NU + 1], qn[NU + 1], reset_after[NGROUPS + 1];
    double z_sigma[NZ + 1], z_gate[NZ + 1];
    int gated_run[NZ + 1];  /* consecutive cycles each row was gated */
    int regain;             /* after this many, a gated row is taken again (the world moved);
                             * a measurement's own regain_after (itascc_task.z_regain) wins */
    int reacquired, refused; /* re-acquisitions taken, and refused by the consistency check */
    double last_info[NGROUPS + 1];
    double t_prev;
    int have_t;
    /* the last correction */
    double zhat[NZ + 1], H[NZ * NU + 1], innov[NZ + 1], S[NZ * NZ + 1], nis;
    int hn[NZ + 1], hnz[NZ * NU + 1];  /* per row of H: its nonzero columns (hnz[i NU ..]) */
    int used[NZ + 1], n_used, resets;
    int undone;             /* corrections undone: the loops did not close after them */
    int closure_steps[2];   /* this cycle's closures' Newton steps (-1: not run) */
    /* contour trails: (arc length, x, y, angle) in the plane of o1 */
    double s_total[NCONT + 1];
    double trail[4 * TRAIL_MAX + 4];
    int trail_n;
    double trail_ds, trail_last;
} itascc_estimator;

void itascc_est_inflate(itascc_estimator* e, int group);
void itascc_est_prior(itascc_estimator* e, double* chi_u, int only_group);
void itascc_est_predict(itascc_estimator* e, double* chi_u, double dt, const double* u);
int itascc_est_correct(itascc_estimator* e, double* chi_u, const double* z, double t);

/* ------------------------------------------------------------------ the controller */

struct ITASCC_CONTROLLER_STRUCT {
    unsigned magic;
    itascc_model m;
    int solver;
    /* configuration, set at init and at run time */
    int kind[NY + 1], level[NY + 1], prof[NY + 1], tab_off[NY + 1], tab_len[NY + 1];
    double gain[NY + 1], weight[NY + 1], lower[NY + 1], upper[NY + 1], band[NY + 1];
    double max_rate[NY + 1];  /* |K (y_d - y)| at most this (0: unbounded) */
    double prof_par[4 * NY + 4], tab[2 * TAB_MAX + 2];
    double wq[NQ + 1], q_lo[NQ + 1], q_hi[NQ + 1], v_max[NQ + 1];
    /* the acceleration scheme: the rows' PD gains, the joints' acceleration and torque limits */
    double kp[NY + 1], kd[NY + 1], a_max[NQ + 1], tau_max[NQ + 1];
    double lam_max, eps_sigma, limit_gain, qp_reg;
    int safe_last;           /* on failure: 1 = last good command, 0 = zero */
    double chi_u[NU + 1], chi_u_dot[NU + 1];
    /* curvature feed-forward: kappa of each contour (NaN: none), its slide rate, and the
     * resulting rates of the rotation coordinates */
    double curv[NCONT + 1], s_rate[NCONT + 1], ff_rate[NU + 1];
    /* state */
    int active[NY + 1];      /* inequality rows: 0 off, -1 held at the lower bound, +1 at the upper */
    int have_pred;           /* solutions in f_pred, f_pred2: 0, 1 or 2 */
    int extrapolated;        /* this cycle's chi_f is predict_features' extrapolation */
    int floor_first;         /* the estimator's first closure started below START_FLOOR */
    double f_pred[NF + 1], f_pred2[NF + 1];  /* chi_f of the two cycles before this one */
    /* the estimator's two closures' steps in chi_f of the last two cycles (the first's from
     * the extrapolation, the second's from the first's solution; have_off: cycles recorded) */
    int have_off;
    double f_off1[NF + 1], f_off2[NF + 1], f_off1_prev[NF + 1], f_off2_prev[NF + 1];
    int off1_clean[2];  /* f_off1, f_off1_prev: taken with the first-order chi_u step removed */
    double ju[NF * NU + 1];  /* dr/dchi_u where the estimator's H_u was evaluated (Hu's J_u) */
    double qdot[NQ + 1], qdot_good[NQ + 1];
    /* this cycle's bounds on the solved variable (qdot, or qdd in the acceleration scheme):
     * the joints', and the inequality rows' on a_i x */
    double xlo[NQ + 1], xhi[NQ + 1], rlo[NY + 1], rhi[NY + 1];
    /* the acceleration scheme: measured qdot, d/dt (A qdot - B chi_u_dot), M, h */
    double qd_in[NQ + 1], adq[NY + 1], Mq[NQ * NQ + 1], hq[NQ + 1];
    double wrench[NKL / 2 + 1];  /* on the task's links, body frame: tau -= J_b' wrench */
    /* the last cycle, for diagnostics */
    ITASCC_DIAGNOSTICS_T d;
    int lev_eff[NY + 1];
    itascc_level_diag diag[NLEV + 1];
    /* work */
    /* one block's problem: A (BLK_MAXY x BLK_MAXQ, ld = its rows), b, levels, weights, wq */
    double bA[BLK_MAXY * BLK_MAXQ + 1], bb[BLK_MAXY + 1], bw[BLK_MAXY + 1], bwq[BLK_MAXQ + 1];
    double bx[BLK_MAXQ + 1], bxprev[BLK_MAXQ + 1];
    int blev[BLK_MAXY + 1];
    /* each block's rows as runs of consecutive rows of A: block k's runs [brun0[k],
     * brun0[k + 1]), each from row brun_src of A to row brun_dst of the block's, brun_len long */
    int brun0[NBLK + 1], brun_src[NY + 1], brun_dst[NY + 1], brun_len[NY + 1];
    itascc_level_diag bdiag[NLEV + 1];
    double warm[NBLK * NLEV * BLK_MAXQ + 1];  /* per block and level: sigma_min's vector */
    double warm_prev[NBLK * NLEV * BLK_MAXQ + 1];  /* the same, the cycle before warm's */
    int warm_flags[NBLK * NLEV + 1];  /* per block and level: 1 warm written, 2 warm_prev */
    double lw[ITASCC_LEVEL_WORK(BLK_MAXY, BLK_MAXQ)];
    /* the velocity pinv's limits in priority: a block's problem with joints held at their
     * bounds and levels left out, the sigma_min vectors it starts from, its solutions */
    double sA[BLK_MAXY * BLK_MAXQ + 1], sb[BLK_MAXY + 1], swarm[NLEV * BLK_MAXQ + 1];
    double sx[BLK_MAXQ + 1], sxacc[BLK_MAXQ + 1];
    int slev[BLK_MAXY + 1];
    itascc_level_diag sdiag[NLEV + 1];
    double level_scale[NLEV + 1];  /* per level: the share of its motion kept (smallest block) */
    int n_saturated;               /* joints held at a bound by the limits in priority */
    double qH[BLK_MAXQ * BLK_MAXQ + 1], qg[BLK_MAXQ + 1], qC[(QP_MAXM + 1) * BLK_MAXQ],
        qlo[QP_MAXM + 1], qhi[QP_MAXM + 1], qxlo[BLK_MAXQ + 1], qxhi[BLK_MAXQ + 1];
    int qactive[QP_MAXM + BLK_MAXQ + 1];
    double qrank[QP_MAXM * BLK_MAXQ + 1];  /* the held rows, for their rank */
    /* a level in the null space of the rows held above (qp_level_null): its rows over y,
     * their bounds (the QP over x, which decides where this one does not, keeps its own) */
    double qCy[(QP_MAXM + 1) * BLK_MAXQ], qloy[QP_MAXM + 1], qhiy[QP_MAXM + 1];
    double qE[BLK_MAXQ * BLK_MAXQ + 1], qN[BLK_MAXQ * BLK_MAXQ + 1], qHN[BLK_MAXQ * BLK_MAXQ + 1],
        qHy[BLK_MAXQ * BLK_MAXQ + 1];  /* the held rows' E' and null space, N'HN */
    int qnull_skip[NBLK * NLEV + 1];
    /* per block and level: the active set of the last solve (the next one's warm start) */
    int qhint[NBLK * NLEV * (QP_MAXM + BLK_MAXQ) + 1], qhint_m[NBLK * NLEV + 1];
    itascc_estimator est;
    /* followed in the caller's memory by the QP solver's work space */
};
typedef struct ITASCC_CONTROLLER_STRUCT itascc_controller;

/* The QP work space lies right after the structure, so that a controller's memory can be
 * copied or moved as a whole (no pointer into itself is kept). */
static inline double* itascc_qp_work(itascc_controller* c) { return (double*)(void*)(c + 1); }
static inline int* itascc_qp_iwork(itascc_controller* c) {
    return (int*)(void*)(itascc_qp_work(c) + itascc_qp_work_doubles(BLK_MAXQ, QP_MAXM));
}

#define ITASCC_MAGIC 0x17a5cc01u

double itascc_scalar(const itascc_controller* c, int k);
void itascc_profile_eval2(const itascc_controller* c, int i, double t, double* v, double* dv,
                          double* ddv);
void itascc_setpoints(itascc_controller* c, double t);
void itascc_setpoints_acc(itascc_controller* c, double t);
void itascc_limit_accel(itascc_controller* c);
void itascc_limit_velocity(itascc_controller* c);
void itascc_velocity_bounds(itascc_controller* c);
void itascc_pinv_velocity_bounds(itascc_controller* c);
int itascc_solve_qp(itascc_controller* c);

#endif
