/* The model: the position loop closure by Gauss-Newton and the evaluation of the task's
 * CasADi functions at (q, chi_f, chi_u, p). */
#include "itascc_rt.h"

void itascc_model_args(itascc_model* s) {
    s->arg[0] = s->q;
    s->arg[1] = s->L;
    s->arg[2] = s->J_b;
    s->arg[3] = s->chi_f;
    s->arg[4] = s->chi_u;
    s->arg[5] = s->p;
}

/* The shared kinematics of the current q (once per new q: every function reads them). */
int itascc_model_kin(itascc_model* s) {
    if (s->kin_valid && memcmp(s->q, s->kin_q, sizeof(double) * NQ) == 0) return 0;
    const casadi_real* arg[2] = {s->q, NULL};
    casadi_real* res[3] = {s->L, s->J_b, NULL};
    s->kin_valid = 0;
    if (ITASCC_FN_KIN(arg, res, s->iw, s->w, 0) != 0) return ITASCC_E_FUNCTION;
    memcpy(s->kin_q, s->q, sizeof(double) * NQ);
    s->kin_valid = 1;
    return 0;
}

static int sparsity_places(const casadi_int* sp, int* idx);

void itascc_model_reset(itascc_model* s) {
    s->ab_nnz_a = sparsity_places(ITASCC_FN_YAB_SPARSITY(1), s->ab_idx);
    s->ab_nnz_b = sparsity_places(ITASCC_FN_YAB_SPARSITY(2), s->ab_idx + s->ab_nnz_a);
    memcpy(s->chi_f, itascc_task.chi_f_nominal, sizeof(double) * NF);
    memcpy(s->p, itascc_task.p0, sizeof(double) * NP);
    s->solved = 0;
    s->unchecked = 0;
    s->start_on_floor = 0;
    s->gn_iterations = 0;
    s->gn_residual = 0.0;
    s->fail_loop = -1;
    s->kin_valid = 0;
    s->jlu_valid = 0;
}

/* 1 if the loops are closed at the model's q, chi_u and p (closed there last, and none has
 * changed since): a closure would return at once */
int itascc_model_is_closed(const itascc_model* s) {
    return s->solved && memcmp(s->q, s->solved_q, sizeof(double) * NQ) == 0
           && memcmp(s->chi_u, s->solved_u, sizeof(double) * NU) == 0
           && memcmp(s->p, s->solved_p, sizeof(double) * NP) == 0;
}

/* chi_f closes the loops for the current (q, chi_u, p): the next call with the same inputs
 * needs no Gauss-Newton step. */
void itascc_model_mark_solved(itascc_model* s) {
    memcpy(s->solved_q, s->q, sizeof(double) * NQ);
    memcpy(s->solved_u, s->chi_u, sizeof(double) * NU);
    memcpy(s->solved_p, s->p, sizeof(double) * NP);
    s->solved = 1;
}

#if defined(__GNUC__) && !defined(__clang__)
#define LU_UNROLL _Pragma("GCC unroll 6")
#else
#define LU_UNROLL
#endif

/* M (k x k, column-major) <- its LU with partial pivoting, in place (the multipliers below
 * the diagonal, U on and above it; piv[j] the row swapped with j at step j); returns 0 if a
 * pivot is zero or not finite (M singular). Inlined with k = 6 as well as generic: a 6-D
 * loop's block then runs with every loop unrolled (its bounds constants). */
static inline int lu_factor(double* M, int* piv, int k) {
    LU_UNROLL
    for (int j = 0; j < k; ++j) {
        int p = j;
        double big = fabs(M[j + j * k]);
        LU_UNROLL
        for (int i = j + 1; i < k; ++i)
            if (fabs(M[i + j * k]) > big) { big = fabs(M[i + j * k]); p = i; }
        if (!(big > 0.0) || !isfinite(big)) return 0;
        piv[j] = p;
        if (p != j) {
            LU_UNROLL
            for (int c = j; c < k; ++c) {
                double t = M[j + c * k]; M[j + c * k] = M[p + c * k]; M[p + c * k] = t;
            }
        }
        const double d = M[j + j * k];
        LU_UNROLL
        for (int i = j + 1; i < k; ++i) {
            if (M[i + j * k] == 0.0) continue;  /* a loop's J_f is sparse */
            const double f = M[i + j * k] / d;
            M[i + j * k] = f;
            LU_UNROLL
            for (int c = j + 1; c < k; ++c) M[i + c * k] -= f * M[j + c * k];
        }
    }
    return 1;
}

/* x <- M^-1 x with M's LU from lu_factor: the operations of an elimination that carries x
 * along, in its order */
static inline void lu_apply(const double* M, const int* piv, double* x, int k) {
    LU_UNROLL
    for (int j = 0; j < k; ++j) {
        const int p = piv[j];
        if (p != j) { double t = x[j]; x[j] = x[p]; x[p] = t; }
        LU_UNROLL
        for (int i = j + 1; i < k; ++i)
            if (M[i + j * k] != 0.0) x[i] -= M[i + j * k] * x[j];
    }
    LU_UNROLL
    for (int i = k - 1; i >= 0; --i) {
        double v = x[i];
        LU_UNROLL
        for (int c = i + 1; c < k; ++c) v -= M[i + c * k] * x[c];
        x[i] = v / M[i + i * k];
    }
}

/* lu_factor and lu_apply at a loop's size, their loops unrolled for a 6-D loop's block */
static inline int lu_factor_block(double* M, int* piv, int k) {
#if NJF_MAX >= 6
    if (k == 6) return lu_factor(M, piv, 6);
#endif
    return lu_factor(M, piv, k);
}

static inline void lu_apply_block(const double* M, const int* piv, double* x, int k) {
#if NJF_MAX >= 6
    if (k == 6) { lu_apply(M, piv, x, 6); return; }
#endif
    lu_apply(M, piv, x, k);
}

/* The Newton step chi_f_next = chi_f - J_f^-1 r, loop by loop: gn gives each loop's square
 * block of J_f (s->jfb, column-major, in loop order), factored here by an LU with partial
 * pivoting into s->jlu (kept: itascc_model_solve_jf). A singular block (a zero or non-finite
 * pivot) makes its loop's chi_f_next NaN: the closure then fails, as it did with the
 * symbolic solve's division by zero. */
static void gn_newton_step(itascc_model* s) {
    int valid = 1, o = 0;
    for (int l = 0; l < NLOOPS; ++l) {
        const int r0 = itascc_task.loop_row0[l], k = itascc_task.loop_nf[l];
        double* M = s->jlu + o;
        int* piv = s->jpiv + r0;
        double x[NJF_MAX + 1];
        memcpy(M, s->jfb + o, sizeof(double) * (size_t)(k * k));
        memcpy(x, s->r + r0, sizeof(double) * (size_t)k);
        o += k * k;
        const int ok = lu_factor_block(M, piv, k);
        if (ok) lu_apply_block(M, piv, x, k);
        valid &= ok;
        for (int i = 0; i < k; ++i)
            s->chi_f_next[r0 + i] = ok ? s->chi_f[r0 + i] - x[i] : NAN;
    }
    s->jlu_valid = valid;
}

/* x (NF) <- J_f^-1 x with the blocks of J_f factored at the last Newton step (near the last
 * closure's solution); 0 if there are none (no step since the reset, or a block singular) */
int itascc_model_solve_jf(const itascc_model* s, double* x) {
    if (!s->jlu_valid) return 0;
    int o = 0;
    for (int l = 0; l < NLOOPS; ++l) {
        const int r0 = itascc_task.loop_row0[l], k = itascc_task.loop_nf[l];
        const double* M = s->jlu + o;
        o += k * k;
        lu_apply_block(M, s->jpiv + r0, x + r0, k);
    }
    return 1;
}

/* max |r_i| over the closure residual (INFINITY if one is not finite); worst: its index (the
 * first such, or unchanged if r is all zero) */
static double residual_max(const double* r, int* worst) {
    double m = 0.0;
    for (int i = 0; i < NF; ++i) {
        double a = fabs(r[i]);
        if (!(a <= m)) { m = isfinite(a) ? a : INFINITY; *worst = i; }
    }
    return m;
}

/* A deferred closure whose start was below this (a quarter of GN_FLOOR) starts the next one
 * unevaluated: the prediction of a slow or settling motion lands on the rounding floor, and
 * gn and the Newton step would change nothing the controller can see. The caller's r checks
 * that start (below GN_FLOOR: taken, the contract of every closure); one that is not is
 * followed by Gauss-Newton from it and the caller's function again, and the next closure
 * evaluates gn first. */
#define START_FLOOR (0.25 * GN_FLOOR)

/* what an unchecked mark (itascc_model.unchecked) waits to have checked */
enum { UNCHECKED_STEP = 1, UNCHECKED_START = 2 };

/* Gauss-Newton on the position loop closure, warm-started from the last solution:
 * chi_f <- chi_f - J_f^-1 r until max|r| < GN_TOL, or < GN_FLOOR and no longer halving (the
 * rounding floor), or, below `trust`, after one more step (quadratic convergence puts it on
 * the floor). gn_residual is the last residual evaluated. At most GN_MAX_ITER + 1
 * evaluations of the gn function. Returns 0 on success; on failure chi_f is restored (to
 * chi_f_prev, saved here unless `resume`), fail_loop names the loop with the largest residual
 * and ITASCC_E_CLOSURE is returned. With `check`, a last step taken unevaluated is marked
 * unchecked: the function the caller evaluates next, with an output r, checks it
 * (itascc_model_call_checked). A failed evaluation leaves the mark for the next one. With
 * `check` after a start below START_FLOOR, the start itself is so marked (no gn, 0
 * iterations). */
static int close_loops(itascc_model* s, double trust, int check, int resume) {
    if (itascc_model_is_closed(s)) return 0;
    s->unchecked = 0;
    if (itascc_model_kin(s) != 0) return ITASCC_E_FUNCTION;
    if (!resume) memcpy(s->chi_f_prev, s->chi_f, sizeof(double) * NF);
    if (check && s->start_on_floor) {  /* the start, unevaluated: checked by the caller's r */
        itascc_model_mark_solved(s);
        s->gn_iterations = 0;
        s->unchecked = UNCHECKED_START;
        return 0;
    }
    s->gn_residual = INFINITY;
    s->gn_iterations = 0;
    int worst = 0;
    double prev = INFINITY;
    for (int it = 0; it <= GN_MAX_ITER; ++it) {
        itascc_model_args(s);
        s->res[0] = s->r;
        s->res[1] = s->jfb;
        if (ITASCC_FN_GN(s->arg, s->res, s->iw, s->w, 0) != 0) break;
        double m = residual_max(s->r, &worst);
        s->gn_residual = m;
        s->gn_iterations = it;
        if (check && it == 0) s->start_on_floor = m < START_FLOOR;
        if (m < GN_TOL || (m < GN_FLOOR && m > 0.5 * prev)) {
            itascc_model_mark_solved(s);
            return 0;
        }
        if (!isfinite(m) || it == GN_MAX_ITER) break;
        gn_newton_step(s);
        memcpy(s->chi_f, s->chi_f_next, sizeof(double) * NF);
        if (m < trust) {  /* one Newton step from here lands on the rounding floor */
            int finite = 1;
            for (int i = 0; i < NF; ++i) finite &= isfinite(s->chi_f[i]);
            if (finite) {
                itascc_model_mark_solved(s);
                s->gn_iterations = it + 1;
                s->unchecked = check ? UNCHECKED_STEP : 0;
                return 0;
            }
        }
        prev = m;
    }
    s->fail_loop = 0;
    for (int l = 0; l < NLOOPS; ++l)
        if (worst >= itascc_task.loop_row0[l]) s->fail_loop = l;
    memcpy(s->chi_f, s->chi_f_prev, sizeof(double) * NF);
    s->solved = 0;
    s->jlu_valid = 0;  /* its factors are of the last iterate, wherever it went */
    return ITASCC_E_CLOSURE;
}

int itascc_model_close(itascc_model* s) { return close_loops(s, GN_ACCEPT, 0, 0); }

/* A step from a residual below GN_TRUST is taken without evaluating gn again: yAB's r, at the
 * chi_f it evaluates, checks it (quadratic convergence: about GN_TRUST^2 times the loops'
 * curvature), and the rare step that did not land is followed by Gauss-Newton as before. */
#define GN_TRUST 1e-6
int itascc_model_close_deferred(itascc_model* s) { return close_loops(s, GN_TRUST, 1, 0); }

int itascc_model_call(itascc_model* s, itascc_casadi_fn f) {
    if (itascc_model_kin(s) != 0) return ITASCC_E_FUNCTION;
    itascc_model_args(s);
    return f(s->arg, s->res, s->iw, s->w, 0) != 0 ? ITASCC_E_FUNCTION : 0;
}

/* idx[k] <- the place in the dense matrix (column-major) of nonzero k of CasADi's compressed
 * column sparsity sp ({nrow, ncol, 1}: dense; else nrow, ncol, colind[ncol + 1], row[nnz]);
 * returns the number of nonzeros. */
static int sparsity_places(const casadi_int* sp, int* idx) {
    const casadi_int nrow = sp[0], ncol = sp[1];
    if (sp[2] == 1) {  /* dense (a compressed pattern has colind[0] = 0) */
        for (casadi_int k = 0; k < nrow * ncol; ++k) idx[k] = (int)k;
        return (int)(nrow * ncol);
    }
    const casadi_int* colind = sp + 2;
    const casadi_int* row = sp + 3 + ncol;
    for (casadi_int j = 0; j < ncol; ++j)
        for (casadi_int k = colind[j]; k < colind[j + 1]; ++k) idx[k] = (int)(row[k] + j * nrow);
    return (int)colind[ncol];
}

/* out (dense) <- the n nonzeros nz at their places idx; out's other entries are left as they
 * are */
static void scatter(const int* idx, int n, const double* nz, double* out) {
    for (int k = 0; k < n; ++k) out[idx[k]] = nz[k];
}

/* f at the model's state (s->res set by the caller, f's output ir being r, into s->r), with
 * the check of a closure's last Newton step, or of its start, taken unevaluated
 * (itascc_model_close_deferred): r is its residual. One not below GN_FLOOR is followed by
 * Gauss-Newton from there, and f is evaluated again. */
int itascc_model_call_checked(itascc_model* s, itascc_casadi_fn f, int ir) {
    casadi_real* res[SZ_RES + 1];
    memcpy(res, s->res, sizeof res);
    for (;;) {  /* at most three evaluations of f: a start, a last step, and unchecked */
        memcpy(s->res, res, sizeof res);
        s->res[ir] = s->r;
        int e = itascc_model_call(s, f);
        if (e != 0 || !s->unchecked) return e;
        const int start = s->unchecked == UNCHECKED_START;
        s->unchecked = 0;
        int worst = 0;
        double m = residual_max(s->r, &worst);
        s->gn_residual = m;
        if (start) s->start_on_floor = m < START_FLOOR;
        if (m < GN_FLOOR) return 0;
        s->solved = 0;
        /* from a start: Gauss-Newton as the closure would have run it, its last step checked
         * here again; from a last step: to the end, unchecked */
        const int before = s->gn_iterations;  /* the closure's steps, this one's added */
        e = start ? close_loops(s, GN_TRUST, 1, 1) : close_loops(s, GN_ACCEPT, 0, 1);
        s->gn_iterations += before;
        if (e != 0) return e;
    }
}

int itascc_model_yab(itascc_model* s, double* y, double* A, double* B) {
    double* nzB = s->ab_nz + ITASCC_FN_YAB_SPARSITY(1)[0] * ITASCC_FN_YAB_SPARSITY(1)[1];
    s->res[0] = y;
    s->res[1] = s->ab_nz;
    s->res[2] = nzB;
    int e = itascc_model_call_checked(s, ITASCC_FN_YAB, 3);  /* yAB's r: the closure's check */
    if (e != 0) return e;
    const int nA = s->ab_nnz_a;
    scatter(s->ab_idx, nA, s->ab_nz, A);
    scatter(s->ab_idx + nA, s->ab_nnz_b, nzB, B);
    return 0;
}

/* -1 if v[0..n) are all finite (NaN allowed with nan_ok) and at most ITASCC_MAX_INPUT in
 * magnitude, else the first bad index. */
int itascc_check_vec(const double* v, int n, int nan_ok) {
    for (int i = 0; i < n; ++i) {
        if (isnan(v[i]) && nan_ok) continue;
        if (!(fabs(v[i]) <= ITASCC_MAX_INPUT)) return i;
    }
    return -1;
}

/* ------------------------------------------------------------------ the model's C API */

struct ITASCC_MODEL_STRUCT {
    unsigned magic;
    itascc_model m;
};

#define MODEL_MAGIC 0x17a5cc02u

size_t ITASCC_API(model_memory_size)(void) { return sizeof(struct ITASCC_MODEL_STRUCT); }

ITASCC_MODEL_T* ITASCC_API(model_init)(void* mem, size_t size) {
    if (mem == NULL || size < sizeof(struct ITASCC_MODEL_STRUCT)
        || ((size_t)mem) % sizeof(double) != 0)
        return NULL;
    ITASCC_MODEL_T* t = (ITASCC_MODEL_T*)mem;
    memset(t, 0, sizeof *t);
    t->magic = MODEL_MAGIC;
    itascc_model_reset(&t->m);
    return t;
}

void ITASCC_API(model_reset)(ITASCC_MODEL_T* t) { itascc_model_reset(&t->m); }

/* Read (q, chi_u), close the loops and evaluate f into out[0..2]. */
static int model_eval(ITASCC_MODEL_T* t, const double* q, const double* chi_u,
                      itascc_casadi_fn f, double* o0, double* o1, double* o2) {
    itascc_model* s = &t->m;
    if (t->magic != MODEL_MAGIC || q == NULL || (NU > 0 && chi_u == NULL)) return ITASCC_E_ARGUMENT;
    if (itascc_check_vec(q, NQ, 0) >= 0 || (NU > 0 && itascc_check_vec(chi_u, NU, 0) >= 0))
        return ITASCC_E_ARGUMENT;
    memcpy(s->q, q, sizeof(double) * NQ);
    if (NU > 0) memcpy(s->chi_u, chi_u, sizeof(double) * NU);
    int e = itascc_model_close(s);
    if (e != 0 || f == NULL) return e;
    s->res[0] = o0;
    s->res[1] = o1;
    s->res[2] = o2;
    return itascc_model_call(s, f);
}

int ITASCC_API(outputs)(ITASCC_MODEL_T* t, const double* q, const double* chi_u, double* y) {
    return model_eval(t, q, chi_u, ITASCC_FN_Y, y, NULL, NULL);
}

int ITASCC_API(jacobians)(ITASCC_MODEL_T* t, const double* q, const double* chi_u, double* A,
                          double* B) {
    int e = model_eval(t, q, chi_u, NULL, NULL, NULL, NULL);
    if (e != 0) return e;
    if (A == NULL || (NU > 0 && B == NULL)) return ITASCC_E_ARGUMENT;
    memset(A, 0, sizeof(double) * NY * NQ);
    if (NU > 0) memset(B, 0, sizeof(double) * NY * NU);
    return itascc_model_yab(&t->m, t->m.y_scratch, A, B);
}

int ITASCC_API(measurements)(ITASCC_MODEL_T* t, const double* q, const double* chi_u,
                             double* z) {
    return model_eval(t, q, chi_u, ITASCC_FN_Z, z, NULL, NULL);
}

int ITASCC_API(measurement_jacobian)(ITASCC_MODEL_T* t, const double* q, const double* chi_u,
                                     double* H_u) {
    return model_eval(t, q, chi_u, ITASCC_FN_HU, H_u, NULL, NULL);
}

/* J_f (NF x NF, column-major) at the loops' solution: gn's blocks there, evaluated again (the
 * closure's last Newton step may have been taken unevaluated), on the diagonal; J_f is block
 * diagonal by construction (a loop's residual reads its own features alone). */
int ITASCC_API(feature_jacobian)(ITASCC_MODEL_T* t, const double* q, const double* chi_u,
                                 double* J_f) {
    int e = model_eval(t, q, chi_u, NULL, NULL, NULL, NULL);
    if (e != 0) return e;
    if (J_f == NULL) return ITASCC_E_ARGUMENT;
    itascc_model* s = &t->m;
    s->res[0] = s->r;
    s->res[1] = s->jfb;
    if (itascc_model_call(s, ITASCC_FN_GN) != 0) return ITASCC_E_FUNCTION;
    memset(J_f, 0, sizeof(double) * NF * NF);
    int o = 0;
    for (int l = 0; l < NLOOPS; ++l) {
        const int r0 = itascc_task.loop_row0[l], k = itascc_task.loop_nf[l];
        for (int c = 0; c < k; ++c)
            for (int i = 0; i < k; ++i)
                J_f[(size_t)(r0 + i) + (size_t)(r0 + c) * NF] = s->jfb[o + i + c * k];
        o += k * k;
    }
    return 0;
}

int ITASCC_API(solve_features)(ITASCC_MODEL_T* t, const double* q, const double* chi_u,
                               double* chi_f) {
    int e = model_eval(t, q, chi_u, NULL, NULL, NULL, NULL);
    if (e == 0 && chi_f != NULL) memcpy(chi_f, t->m.chi_f, sizeof(double) * NF);
    return e;
}

const double* ITASCC_API(q_nominal)(void) { return itascc_task.q_nominal; }

const double* ITASCC_API(model_chi_f)(const ITASCC_MODEL_T* t) { return t->m.chi_f; }
const double* ITASCC_API(model_p)(const ITASCC_MODEL_T* t) { return t->m.p; }

int ITASCC_API(model_set_chi_f)(ITASCC_MODEL_T* t, const double* chi_f) {
    if (chi_f == NULL || itascc_check_vec(chi_f, NF, 0) >= 0) return ITASCC_E_ARGUMENT;
    memcpy(t->m.chi_f, chi_f, sizeof(double) * NF);
    t->m.solved = 0;
    return 0;
}

int ITASCC_API(model_set_p)(ITASCC_MODEL_T* t, const double* p) {
    if ((NP > 0 && p == NULL) || (NP > 0 && itascc_check_vec(p, NP, 0) >= 0))
        return ITASCC_E_ARGUMENT;
    if (NP > 0) memcpy(t->m.p, p, sizeof(double) * NP);
    t->m.solved = 0;
    return 0;
}

void ITASCC_API(model_closure)(const ITASCC_MODEL_T* t, int* iterations, double* residual,
                               int* fail_loop) {
    if (iterations) *iterations = t->m.gn_iterations;
    if (residual) *residual = t->m.gn_residual;
    if (fail_loop) *fail_loop = t->m.fail_loop;
}
