/* qp_dense.c -- dense strictly convex quadratic programming by the dual active-set method of
 * Goldfarb and Idnani:
 *
 *     min 1/2 x'Hx + g'x   s.t.   lo <= C x <= hi,   xlo <= x <= xhi,   H symmetric PD.
 *
 * Reference: D. Goldfarb, A. Idnani, "A numerically stable dual method for solving strictly
 * convex quadratic programs", Mathematical Programming 27 (1983) 1-33. The organisation follows
 * quadprog's qpgen2 (Turlach, Weingessel) and eiquadprog (Di Gaspero).
 *
 * Method. Each finite side of a row or bound is a one-sided constraint n'x >= b (lower side:
 * n = c, b = lo; upper side: n = -c, b = -hi); at most one side of a row is active. With the
 * Cholesky factor H = L L' and the active normals N = [n_1 .. n_q], the method keeps
 *
 *     J = L^-T Q   (n x n),     J' N = [R; 0],     R upper triangular (q x q),
 *
 * i.e. L^-1 N = Q [R; 0], so that H^-1 = J J' and, with J = [J1 J2], J2 spans the null space
 * of N' (in the H metric). It starts at the unconstrained minimum x = -H^-1 g, which is dual
 * feasible (no active constraint), and repeats:
 *   1. choose the most violated constraint p (largest violation / ||n_p||); none: optimal;
 *   2. d = J' n_p; primal direction z = J2 d2 (H z = n_p - N r), dual direction r = R^-1 d1
 *      (the decrease of the active multipliers per unit of the multiplier of p);
 *   3. the full step t1 = -s_p / (z'n_p) (s_p = n_p'x - b_p < 0) makes p active; the partial
 *      step t2 = min u_j / r_j over the active inequalities with r_j > 0 is where a
 *      multiplier reaches zero. With t = min(t1, t2): x += t z, u -= t r, u_p += t;
 *   4. t = t1: add p (Givens rotations fold d2 into its first entry: O(n^2));
 *      t = t2: drop the blocking constraint (Givens rotations restore R: O(n q)) and go back
 *      to 2 with the same p.
 *      z = 0 (n_p numerically in the span of N: a pure dual step) and no blocking constraint:
 *      the dual is unbounded, i.e. the problem is infeasible.
 * Every step keeps H x + g = N u (stationarity) and u >= 0 on inequalities; the dual
 * objective increases, so no active set recurs (in exact arithmetic) and the method ends.
 * Equalities (lo == hi, including fixed variables) are added first (most violated first),
 * each oriented so that it is violated from below, and never dropped: their multipliers may
 * take either sign.
 *
 * Tolerances are relative, so that rows of very different scale behave alike: the violation
 * s of n'x >= b is measured against ||n|| max(||x||, ||x_0||) + |b| (x_0 the start: the
 * iterates carry its rounding, also at a vertex at the origin); linear dependence by
 * ||d2|| / ||d||, the sine of the angle between n_p and the span of N in the H^-1 metric
 * (invariant under scaling n_p); the dual direction by r_j ||n_j|| / ||n_p|| (invariant
 * under scaling rows).
 * A constraint whose normal is in the span of the active normals and that holds to DEP_TOL is
 * redundant (a duplicated row, a row that is a combination of others): it is skipped, not
 * reported infeasible.
 *
 * Accuracy. Before the solution is accepted, and before deciding on a dependent constraint's
 * violation, iterative refinement of the KKT system on the active set (refine_step) removes
 * the rounding the steps accumulated, notably from early iterates far from the solution:
 * the steps are exact in theory but each moves x by t z, whose rounding stays behind.
 *
 * Work space (n variables, m rows, q <= n active): J and R (n^2 each), five n-vectors, u
 * (n + 1) and two m-vectors (C x, row norms): 2 n^2 + 6 n + 2 m + 1 doubles; ints: the
 * active list (n) and a state per row and bound (m + n): 2 n + m + 1. No allocation, no
 * globals: everything lives in the caller's buffers. */
#include "itascc_math.h"
#include "qp_dense.h"

#include <math.h>
#include <string.h>

/* DBL_EPSILON, without <float.h>. */
#define QP_EPS 2.220446049250313e-16

/* A constraint is violated when n'x - b < -FEAS_TOL (||n|| max(||x||, ||x_0||) + |b|):
 * thousands of roundings of n'x, so that rounding does not make the method chase satisfied
 * constraints (1e-14 does: iterations grow), yet tight enough that a nearly tight constraint
 * is not left violated where the solution is sensitive to it (1e-11 is not, on rare
 * degenerate problems). */
static const double FEAS_TOL = 1e-12;
/* A constraint dependent on the active ones that holds to DEP_TOL (same scale) is redundant. */
static const double DEP_TOL = 1e-10;
/* ||d2|| <= DEP_EPS ||d||: n_p is numerically in the span of the active normals. Rounding in
 * d is about eps cond(L) ||d||, far below this for any H Cholesky accepts in practice. */
static const double DEP_EPS = 1e-10;
/* r_j ||n_j|| / ||n_p|| <= R_TOL: multiplier j does not decrease (r_j is rounding). */
static const double R_TOL = 1e-12;
/* Iterative refinement stops when its correction is below REFINE_TOL (relative). */
static const double REFINE_TOL = 1e-13;
/* Guards divisions by norms that may be zero. */
static const double TINY = 1e-300;

/* The state of each row (i < m) and bound (m + j). */
enum {
    ST_INACTIVE = 0, /* inequality, not active */
    ST_LOWER,        /* active at its lower side: n = c, b = lo */
    ST_UPPER,        /* active at its upper side: n = -c, b = -hi */
    ST_EQ_POS,       /* active equality, oriented n = c */
    ST_EQ_NEG,       /* active equality, oriented n = -c */
    ST_EQ_TODO,      /* equality not yet added */
    ST_EQ_DEP,       /* equality dependent on the active ones and consistent: redundant */
    ST_SKIP,         /* inequality dependent and holding to DEP_TOL: ignored until the
                        active set changes */
    ST_FREE          /* no finite side, or a zero row that holds: never binds */
};

/* Results of one attempt to add a constraint. */
enum { STEP_ADDED, STEP_SKIPPED, STEP_INFEASIBLE, STEP_MAX_ITER };

typedef struct {
    int n, m, ldc;
    const double *H, *g, *C, *lo, *hi, *xlo, *xhi;
    double* x;    /* the iterate (the caller's output buffer) */
    double* J;    /* n x n, column-major */
    double* R;    /* n x n, column-major; its leading q x q upper triangle is used */
    double* d;    /* J' n_p */
    double* z;    /* primal step direction */
    double* w;    /* the dual residual in refine() */
    double* r;    /* dual step direction */
    double* u;    /* multipliers of the active constraints, u[q]: of the one being added */
    double* np;   /* normal of the constraint being added */
    double* cx;   /* C x */
    double* nrm;  /* ||c_i|| */
    int* A;       /* active list: row / bound index of each active constraint */
    int* st;      /* ST_* of each row and bound */
    int q;        /* number of active constraints */
    double xscale; /* ||x|| of the start, the unconstrained minimum: the iterates' rounding is
                    * relative to it, also where they come near the origin */
    int iter, max_iter;
    int nskip;    /* number of rows in ST_SKIP */
    int cur, cur_sgn; /* the constraint being added (-1: none) and its orientation */
} qp_t;

/* ---- small dense kernels ---------------------------------------------------------------- */

/* Four partial sums: the additions overlap instead of waiting on one another (a compiler may
 * not reorder floating-point sums by itself); dot products are a large part of the work. */
static double dot(int n, const double* a, const double* b)
{
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
    int i;
    for (i = 0; i + 3 < n; i += 4) {
        s0 += a[i] * b[i];
        s1 += a[i + 1] * b[i + 1];
        s2 += a[i + 2] * b[i + 2];
        s3 += a[i + 3] * b[i + 3];
    }
    for (; i < n; ++i) s0 += a[i] * b[i];
    return (s0 + s2) + (s1 + s3);
}

/* The iterate's scale in the tolerances: max(||x||, ||x_0||) (see FEAS_TOL). */
static double x_scale(const qp_t* P)
{
    const double xn = sqrt(dot(P->n, P->x, P->x));
    return xn > P->xscale ? xn : P->xscale;
}

static void axpy(int n, double alpha, const double* a, double* y)
{
    int i;
    for (i = 0; i < n; ++i) y[i] += alpha * a[i];
}

/* Givens rotation: [c s; -s c] [a; b] = [h; 0], h = sqrt(a^2 + b^2) >= 0, without overflow. */
static void givens(double a, double b, double* c, double* s, double* h)
{
    double t, w;
    if (fabs(a) > fabs(b)) {
        t = b / a;
        w = fabs(a) * sqrt(1.0 + t * t);
    } else {
        t = a / b;
        w = fabs(b) * sqrt(1.0 + t * t);
    }
    *c = a / w;
    *s = b / w;
    *h = w;
}

/* [x y] <- [x y] [c -s; s c]: the rotation applied to two columns of J (J <- J G'). */
static void rotate(int n, double* x, double* y, double c, double s)
{
    int i;
    for (i = 0; i < n; ++i) {
        const double a = x[i], b = y[i];
        x[i] = c * a + s * b;
        y[i] = -s * a + c * b;
    }
}

/* ---- rows and bounds ---------------------------------------------------------------------- */

static double side_lo(const qp_t* P, int i)
{
    if (i < P->m) return P->lo ? P->lo[i] : -INFINITY;
    return P->xlo ? P->xlo[i - P->m] : -INFINITY;
}

static double side_hi(const qp_t* P, int i)
{
    if (i < P->m) return P->hi ? P->hi[i] : INFINITY;
    return P->xhi ? P->xhi[i - P->m] : INFINITY;
}

static double row_norm(const qp_t* P, int i)
{
    return i < P->m ? P->nrm[i] : 1.0;
}

/* c_i'v (bound m + j: v_j). */
static double row_dot(const qp_t* P, int i, const double* v)
{
    const double* c;
    double s = 0.0;
    int j;
    if (i >= P->m) return v[i - P->m];
    c = P->C + i;
    for (j = 0; j < P->n; ++j) s += c[(size_t)j * (size_t)P->ldc] * v[j];
    return s;
}

/* The orientation of an active constraint: n = +c or n = -c. */
static int orientation(int state)
{
    return (state == ST_UPPER || state == ST_EQ_NEG) ? -1 : 1;
}

static int is_inequality(int state)
{
    return state == ST_LOWER || state == ST_UPPER;
}

/* cx = C x, by columns (C is column-major), four at a time (a quarter of the passes over
 * cx). */
static void compute_cx(qp_t* P)
{
    const int m = P->m, n = P->n;
    const size_t ldc = (size_t)P->ldc;
    const double* x = P->x;
    double* cx = P->cx;
    int i, j;
    for (i = 0; i < m; ++i) cx[i] = 0.0;
    for (j = 0; j + 3 < n; j += 4) {
        const double* c0 = P->C + (size_t)j * ldc;
        const double *c1 = c0 + ldc, *c2 = c1 + ldc, *c3 = c2 + ldc;
        const double x0 = x[j], x1 = x[j + 1], x2 = x[j + 2], x3 = x[j + 3];
        for (i = 0; i < m; ++i) cx[i] += (c0[i] * x0 + c1[i] * x1) + (c2[i] * x2 + c3[i] * x3);
    }
    for (; j < n; ++j) {
        const double* c = P->C + (size_t)j * ldc;
        const double xj = x[j];
        for (i = 0; i < m; ++i) cx[i] += c[i] * xj;
    }
}

/* After the active set changed, the skipped rows are candidates again. */
static void clear_skips(qp_t* P)
{
    int i;
    if (P->nskip == 0) return;
    for (i = 0; i < P->m + P->n; ++i)
        if (P->st[i] == ST_SKIP) P->st[i] = ST_INACTIVE;
    P->nskip = 0;
}

/* ---- factorisations ----------------------------------------------------------------------- */

/* H = L L' (L in R, from H's lower triangle), then J = L^-T (upper triangular). Returns 0
 * when a pivot is not positive relative to its diagonal entry: H is not (numerically)
 * positive definite. */
static int factor(qp_t* P)
{
    const int n = P->n;
    const double tol = 10.0 * n * QP_EPS;
    double* L = P->R;
    double* J = P->J;
    int i, j, k;
    for (j = 0; j < n; ++j)
        for (i = j; i < n; ++i) L[i + j * n] = P->H[i + j * n];
    /* right-looking Cholesky, column by column (contiguous access) */
    for (j = 0; j < n; ++j) {
        const double hjj = P->H[j + j * n];
        const double piv = L[j + j * n];
        double ljj;
        if (!(hjj > 0.0) || !(piv > tol * hjj)) return 0;
        ljj = sqrt(piv);
        L[j + j * n] = ljj;
        for (i = j + 1; i < n; ++i) L[i + j * n] /= ljj;
        for (k = j + 1; k < n; ++k) {
            const double lkj = L[k + j * n];
            if (lkj == 0.0) continue;
            for (i = k; i < n; ++i) L[i + k * n] -= lkj * L[i + j * n];
        }
    }
    /* J = L^-T: solve L' J = I column by column (J upper triangular) */
    memset(J, 0, (size_t)n * (size_t)n * sizeof(double));
    for (k = 0; k < n; ++k) {
        J[k + k * n] = 1.0 / L[k + k * n];
        for (i = k - 1; i >= 0; --i) {
            double s = 0.0;
            for (j = i + 1; j <= k; ++j) s += L[j + i * n] * J[j + k * n];
            J[i + k * n] = -s / L[i + i * n];
        }
    }
    return 1;
}

/* Add the constraint whose d = J' n_p is in P->d at position q: rotations (applied to J)
 * fold d[q..n-1] into d[q], and [d_0 .. d_q] becomes column q of R. */
static void qr_add(qp_t* P)
{
    const int n = P->n, q = P->q;
    double* d = P->d;
    int k;
    for (k = n - 1; k > q; --k) {
        double c, s, h;
        if (d[k] == 0.0) continue;
        givens(d[k - 1], d[k], &c, &s, &h);
        d[k - 1] = h;
        d[k] = 0.0;
        rotate(n, P->J + (size_t)(k - 1) * (size_t)n, P->J + (size_t)k * (size_t)n, c, s);
    }
    for (k = 0; k <= q; ++k) P->R[k + q * n] = d[k];
}

/* Drop the active constraint at position l: remove column l of R (leaving it upper
 * Hessenberg from column l on) and restore the triangle with rotations of rows k, k + 1,
 * applied to the columns k, k + 1 of J too, so that J' N = [R; 0] still holds. */
static void qr_drop(qp_t* P, int l)
{
    const int n = P->n, q = P->q;
    double* R = P->R;
    const int dropped = P->A[l];
    int i, j, k;
    for (k = l; k < q - 1; ++k) {
        P->A[k] = P->A[k + 1];
        for (i = 0; i <= k + 1; ++i) R[i + k * n] = R[i + (k + 1) * n];
    }
    for (k = l; k < q; ++k) P->u[k] = P->u[k + 1]; /* u[q] (the partial one) moves too */
    for (k = l; k < q - 1; ++k) {
        double c, s, h;
        if (R[k + 1 + k * n] == 0.0) continue;
        givens(R[k + k * n], R[k + 1 + k * n], &c, &s, &h);
        R[k + k * n] = h;
        R[k + 1 + k * n] = 0.0;
        for (j = k + 1; j < q - 1; ++j) {
            const double a = R[k + j * n], b = R[k + 1 + j * n];
            R[k + j * n] = c * a + s * b;
            R[k + 1 + j * n] = -s * a + c * b;
        }
        rotate(n, P->J + (size_t)k * (size_t)n, P->J + (size_t)(k + 1) * (size_t)n, c, s);
    }
    P->st[dropped] = ST_INACTIVE;
    P->q = q - 1;
}

/* r <- R^-1 r (back substitution on the leading q x q triangle). */
static void solve_r(const qp_t* P, double* r)
{
    const int n = P->n;
    int i, k;
    for (k = P->q - 1; k >= 0; --k) {
        const double rk = r[k] / P->R[k + k * n];
        r[k] = rk;
        for (i = 0; i < k; ++i) r[i] -= rk * P->R[i + k * n];
    }
}

/* One step of iterative refinement of the KKT system on the active set, the partial
 * multiplier u_p of the constraint being added (if any) held fixed:
 *     H dx - N du = -rho,  N' dx = e,   rho = H x + g - N u - u_p n_p,  e = b_A - N'x.
 * With J'HJ = I and J'N = [R; 0]: dx = J1 a - J2 J2' rho, du = R^-1 (a + J1' rho), a = R^-T e.
 * This removes the rounding the steps accumulated (notably from early iterates far from the
 * solution, where ||x|| was large), so that x and u are as accurate as the conditioning of
 * the active set allows. O(n^2); it overwrites d and r. Returns the size of the correction,
 * max(|dx| / |x|, |du| / |u|) (max norms). */
static double refine_step(qp_t* P)
{
    const int n = P->n, m = P->m, q = P->q;
    const double* R = P->R;
    double *rho = P->w, *v = P->d, *a = P->r, *u = P->u, *x = P->x;
    double xmax = 0.0, umax = 0.0, dmax = 0.0, change;
    int i, j, k;
    /* rho = H x + g, from H's lower triangle */
    for (i = 0; i < n; ++i) rho[i] = P->g ? P->g[i] : 0.0;
    for (j = 0; j < n; ++j) {
        const double* h = P->H + (size_t)j * (size_t)n;
        const double xj = x[j];
        double s = h[j] * xj;
        for (i = j + 1; i < n; ++i) {
            rho[i] += h[i] * xj;
            s += h[i] * x[i];
        }
        rho[j] += s;
    }
    /* rho -= N u + u_p n_p; e = b_A - N'x (into a) */
    for (k = 0; k <= q; ++k) {
        const int ik = k < q ? P->A[k] : P->cur;
        const int sg = k < q ? orientation(P->st[ik]) : P->cur_sgn;
        const double coef = sg * u[k];
        if (ik < 0) break;
        if (ik < m) {
            const double* c = P->C + ik;
            for (j = 0; j < n; ++j) rho[j] -= coef * c[(size_t)j * (size_t)P->ldc];
        } else {
            rho[ik - m] -= coef;
        }
        if (k < q) a[k] = (sg > 0 ? side_lo(P, ik) : -side_hi(P, ik)) - sg * row_dot(P, ik, x);
    }
    for (k = 0; k < q; ++k) { /* a = R^-T e */
        double s = a[k];
        for (i = 0; i < k; ++i) s -= R[i + k * n] * a[i];
        a[k] = s / R[k + k * n];
    }
    for (k = 0; k < n; ++k) v[k] = dot(n, P->J + (size_t)k * (size_t)n, rho); /* v = J' rho */
    /* dx = J1 a - J2 v2, into rho (no longer needed) */
    memset(rho, 0, (size_t)n * sizeof(double));
    for (k = 0; k < n; ++k) {
        const double c = k < q ? a[k] : -v[k];
        if (c != 0.0) axpy(n, c, P->J + (size_t)k * (size_t)n, rho);
    }
    for (i = 0; i < n; ++i) {
        xmax = itascc_fmax(xmax, fabs(x[i]));
        x[i] += rho[i];
        dmax = itascc_fmax(dmax, fabs(rho[i]));
    }
    change = dmax / itascc_fmax(xmax, TINY);
    for (k = 0; k < q; ++k) a[k] += v[k];
    solve_r(P, a);
    dmax = 0.0;
    for (k = 0; k < q; ++k) {
        umax = itascc_fmax(umax, fabs(u[k]));
        dmax = itascc_fmax(dmax, fabs(a[k]));
        u[k] += a[k];
        if (u[k] < 0.0 && is_inequality(P->st[P->A[k]])) u[k] = 0.0;
    }
    return itascc_fmax(change, dmax / itascc_fmax(umax, TINY));
}

/* Iterative refinement: one step, a second and a third while the correction is not yet at
 * rounding level (the first one removes most of the error; ill-conditioned H or active sets
 * need more). */
static void refine(qp_t* P, int max_steps)
{
    int k;
    for (k = 0; k < max_steps; ++k)
        if (!(refine_step(P) > REFINE_TOL)) break;
}

/* ---- the step ----------------------------------------------------------------------------- */

/* Make constraint ip (orientation sgn: n = sgn c) active: partial steps that drop blocking
 * constraints, then the full step. */
static int add_constraint(qp_t* P, int ip, int sgn, int is_eq)
{
    const int n = P->n, m = P->m;
    const double b = sgn > 0 ? side_lo(P, ip) : -side_hi(P, ip);
    const double nrm_p = row_norm(P, ip);
    double *J = P->J, *d = P->d, *z = P->z, *r = P->r, *u = P->u, *np = P->np;
    int first = 1, refined = 0, i, k;

    if (ip < m) {
        const double* c = P->C + ip;
        for (i = 0; i < n; ++i) np[i] = sgn * c[(size_t)i * (size_t)P->ldc];
    }
    P->cur = ip;
    P->cur_sgn = sgn;
    u[P->q] = 0.0;
    for (;;) {
        const int q = P->q;
        double dall = 0.0, dtail = 0.0, zn = 0.0, s, t1, t2 = INFINITY, t;
        int dep, l = -1;
        /* d = J' n_p (a bound's normal picks a row of J) */
        if (ip < m) {
            for (k = 0; k < n; ++k) d[k] = dot(n, J + (size_t)k * (size_t)n, np);
        } else {
            const int jb = ip - m;
            for (k = 0; k < n; ++k) d[k] = sgn * J[jb + k * n];
        }
        for (k = 0; k < q; ++k) dall += d[k] * d[k];
        for (k = q; k < n; ++k) dtail += d[k] * d[k];
        dall += dtail;
        /* the sine of the angle between n_p and span(N), in the H^-1 metric */
        dep = !(dtail > DEP_EPS * DEP_EPS * dall);
        if (!dep) {
            memset(z, 0, (size_t)n * sizeof(double));
            for (k = q; k < n; ++k)
                if (d[k] != 0.0) axpy(n, d[k], J + (size_t)k * (size_t)n, z);
            zn = ip < m ? dot(n, z, np) : sgn * z[ip - m];
            if (!(zn > 0.0)) dep = 1; /* z'n_p = ||d2||^2 > 0 in exact arithmetic */
        }
        for (k = 0; k < q; ++k) r[k] = d[k];
        solve_r(P, r);
        s = sgn * row_dot(P, ip, P->x) - b;
        if (dep) {
            const double tol = DEP_TOL * (nrm_p * x_scale(P) + fabs(b));
            if (fabs(s) > tol && !refined) {
                /* before a decision on the violation of a dependent constraint (a dual step
                 * or infeasibility), make x as accurate as the active set allows */
                refine(P, 2);
                refined = 1;
                continue;
            }
            if (first && fabs(s) <= tol) { /* redundant: in the span, and satisfied */
                P->cur = -1;
                return STEP_SKIPPED;
            }
        }
        first = 0;
        /* partial step: the first active inequality whose multiplier reaches zero */
        for (k = 0; k < q; ++k) {
            const int ik = P->A[k];
            if (!is_inequality(P->st[ik])) continue;
            if (r[k] * row_norm(P, ik) > R_TOL * nrm_p) {
                const double ratio = u[k] > 0.0 ? u[k] / r[k] : 0.0;
                if (ratio < t2) {
                    t2 = ratio;
                    l = k;
                }
            }
        }
        /* full step: n_p'(x + t z) = b */
        t1 = dep ? INFINITY : (s < 0.0 ? -s / zn : 0.0);
        if (dep && l < 0) return STEP_INFEASIBLE; /* the dual is unbounded */
        if (P->iter >= P->max_iter) return STEP_MAX_ITER;
        P->iter++;
        t = t1 <= t2 ? t1 : t2;
        if (!dep && t > 0.0) axpy(n, t, z, P->x);
        for (k = 0; k < q; ++k) {
            u[k] -= t * r[k];
            if (u[k] < 0.0 && is_inequality(P->st[P->A[k]])) u[k] = 0.0;
        }
        u[q] += t;
        if (t1 <= t2) {
            qr_add(P); /* d is still J' n_p: J has not changed in this pass */
            P->A[q] = ip;
            P->st[ip] = is_eq ? (sgn > 0 ? ST_EQ_POS : ST_EQ_NEG)
                              : (sgn > 0 ? ST_LOWER : ST_UPPER);
            P->q = q + 1;
            P->cur = -1;
            clear_skips(P);
            return STEP_ADDED;
        }
        u[l] = 0.0;
        qr_drop(P, l);
        clear_skips(P);
    }
}

/* ---- driver ------------------------------------------------------------------------------- */

size_t itascc_qp_work_doubles(int n, int m)
{
    const size_t N = n > 0 ? (size_t)n : 0, M = m > 0 ? (size_t)m : 0;
    return 2 * N * N + 6 * N + 2 * M + 1;
}

size_t itascc_qp_work_ints(int n, int m)
{
    const size_t N = n > 0 ? (size_t)n : 0, M = m > 0 ? (size_t)m : 0;
    return 2 * N + M + 1;
}

/* NaN among v[0..len) (bounds: infinities allowed), or with finite_only, NaN or infinity. */
static int bad_values(const double* v, int len, int finite_only)
{
    int i;
    if (!v) return 0;
    for (i = 0; i < len; ++i)
        if (finite_only ? !(v[i] - v[i] == 0.0) : v[i] != v[i]) return 1;
    return 0;
}

/* Write active / lambda / iterations for the current state and return the status. */
static int finish(const qp_t* P, int status, int* active, double* lambda, int* iterations)
{
    const int total = P->m + P->n;
    int i, k;
    if (active) {
        for (i = 0; i < total; ++i) {
            const int s = P->st[i];
            active[i] = s == ST_LOWER ? -1 : s == ST_UPPER ? 1
                      : (s == ST_EQ_POS || s == ST_EQ_NEG || s == ST_EQ_DEP) ? 2 : 0;
        }
    }
    if (lambda) {
        for (i = 0; i < total; ++i) lambda[i] = 0.0;
        if (status != ITASCC_QP_NOT_CONVEX) {
            for (k = 0; k < P->q; ++k)
                lambda[P->A[k]] = orientation(P->st[P->A[k]]) * P->u[k];
            if (P->cur >= 0) lambda[P->cur] = P->cur_sgn * P->u[P->q];
        }
    }
    if (iterations) *iterations = P->iter;
    return status;
}

int itascc_qp_solve(int n, int m, const double* H, const double* g,
                    const double* C, int ldc, const double* lo, const double* hi,
                    const double* xlo, const double* xhi, int max_iter,
                    double* x, int* active, double* lambda, int* iterations,
                    double* work, int* iwork)
{
    return itascc_qp_solve_warm(n, m, H, g, C, ldc, lo, hi, xlo, xhi, max_iter, NULL, x,
                                active, lambda, iterations, work, iwork);
}

int itascc_qp_solve_warm(int n, int m, const double* H, const double* g,
                         const double* C, int ldc, const double* lo, const double* hi,
                         const double* xlo, const double* xhi, int max_iter, const int* hint,
                         double* x, int* active, double* lambda, int* iterations,
                         double* work, int* iwork)
{
    qp_t P;
    const size_t nn = n > 0 ? (size_t)n * (size_t)n : 0;
    int i, j, k, total, infeasible = 0, refined_at = -1;

    if (n < 1 || m < 0 || ldc < (m > 1 ? m : 1) || !H || !x || !work || !iwork ||
        (m > 0 && !C))
        return ITASCC_QP_UNSOLVED;
    /* NaN anywhere in the data, or an infinity in H, g or C: refuse (no comparison below
     * could be trusted) */
    for (j = 0; j < n; ++j)
        if (bad_values(H + (size_t)j * (size_t)n + j, n - j, 1)) return ITASCC_QP_UNSOLVED;
    for (j = 0; j < n && m > 0; ++j)
        if (bad_values(C + (size_t)j * (size_t)ldc, m, 1)) return ITASCC_QP_UNSOLVED;
    if (bad_values(g, n, 1) || bad_values(lo, m, 0) || bad_values(hi, m, 0) ||
        bad_values(xlo, n, 0) || bad_values(xhi, n, 0))
        return ITASCC_QP_UNSOLVED;

    memset(&P, 0, sizeof P);
    P.n = n;
    P.m = m;
    P.ldc = ldc;
    P.H = H;
    P.g = g;
    P.C = C;
    P.lo = lo;
    P.hi = hi;
    P.xlo = xlo;
    P.xhi = xhi;
    P.x = x;
    /* carve the work space (sizes as in itascc_qp_work_doubles / _ints) */
    P.J = work;
    P.R = P.J + nn;
    P.d = P.R + nn;
    P.z = P.d + n;
    P.r = P.z + n;
    P.w = P.r + n;
    P.np = P.w + n;
    P.u = P.np + n;         /* n + 1 */
    P.cx = P.u + (n + 1);   /* m */
    P.nrm = P.cx + m;       /* m */
    P.A = iwork;            /* n */
    P.st = P.A + n;         /* m + n */
    P.q = 0;
    P.iter = 0;
    P.max_iter = max_iter > 0 ? max_iter : 10 * (n + m) + 50;
    P.cur = -1;
    total = m + n;

    /* classify rows and bounds */
    for (i = 0; i < m; ++i) P.nrm[i] = 0.0;
    for (j = 0; j < n; ++j) {
        const double* c = C ? C + (size_t)j * (size_t)ldc : C;
        for (i = 0; i < m; ++i) P.nrm[i] += c[i] * c[i];
    }
    for (i = 0; i < m; ++i) P.nrm[i] = sqrt(P.nrm[i]);
    for (i = 0; i < total; ++i) {
        const double l = side_lo(&P, i), h = side_hi(&P, i);
        int s;
        if (l > h || l == INFINITY || h == -INFINITY) {
            infeasible = 1;
            s = ST_FREE;
        } else if (i < m && P.nrm[i] == 0.0) { /* 0 in [lo, hi], or nothing can help */
            if (l > 0.0 || h < 0.0) infeasible = 1;
            s = l == h ? ST_EQ_DEP : ST_FREE; /* 0 == 0: a redundant equality */
        } else if (l == h) {
            s = ST_EQ_TODO;
        } else if (l == -INFINITY && h == INFINITY) {
            s = ST_FREE;
        } else {
            s = ST_INACTIVE;
        }
        P.st[i] = s;
    }

    if (!factor(&P)) {
        for (j = 0; j < n; ++j) x[j] = 0.0;
        return finish(&P, ITASCC_QP_NOT_CONVEX, active, lambda, iterations);
    }
    /* the unconstrained minimum x = -J J' g */
    for (k = 0; k < n; ++k) P.d[k] = g ? dot(k + 1, P.J + (size_t)k * (size_t)n, g) : 0.0;
    for (j = 0; j < n; ++j) x[j] = 0.0;
    for (k = 0; k < n; ++k)
        if (P.d[k] != 0.0) axpy(k + 1, -P.d[k], P.J + (size_t)k * (size_t)n, x);
    P.xscale = sqrt(dot(n, x, x));
    if (infeasible) return finish(&P, ITASCC_QP_INFEASIBLE, active, lambda, iterations);

    /* equalities first, the most violated (relative to its row norm) first */
    for (;;) {
        int best = -1, res;
        double bestv = -1.0, bests = 0.0;
        for (i = 0; i < total; ++i) {
            double s, v;
            if (P.st[i] != ST_EQ_TODO) continue;
            s = row_dot(&P, i, x) - side_lo(&P, i);
            v = fabs(s) / row_norm(&P, i);
            if (v > bestv) {
                bestv = v;
                bests = s;
                best = i;
            }
        }
        if (best < 0) break;
        res = add_constraint(&P, best, bests > 0.0 ? -1 : 1, 1);
        if (res == STEP_SKIPPED) P.st[best] = ST_EQ_DEP;
        else if (res == STEP_INFEASIBLE)
            return finish(&P, ITASCC_QP_INFEASIBLE, active, lambda, iterations);
        else if (res == STEP_MAX_ITER)
            return finish(&P, ITASCC_QP_MAX_ITER, active, lambda, iterations);
    }

    /* inequalities: the most violated (distance to its side) until none is; with a hint
     * (the last solution's active set), the violated ones it names go first: any violated
     * constraint is a valid next step of the dual method, and those are the likely active
     * set, so fewer are added and dropped again */
    for (;;) {
        int best = -1, side = 0, res, pass;
        double bestv = 0.0, xn;
        compute_cx(&P);
        xn = x_scale(&P);
        for (pass = hint ? 0 : 1; pass < 2 && best < 0; ++pass)
        for (i = 0; i < total; ++i) {
            double v, l, h, nr;
            if (P.st[i] != ST_INACTIVE) continue;
            if (pass == 0 && hint[i] != 1 && hint[i] != -1) continue;
            v = i < m ? P.cx[i] : x[i - m];
            l = side_lo(&P, i);
            h = side_hi(&P, i);
            nr = row_norm(&P, i);
            if (l > -INFINITY && (pass == 1 || hint[i] == -1)) {
                const double s = v - l;
                if (s < -FEAS_TOL * (nr * xn + fabs(l)) && -s / nr > bestv) {
                    bestv = -s / nr;
                    best = i;
                    side = 1;
                }
            }
            if (h < INFINITY && (pass == 1 || hint[i] == 1)) {
                const double s = h - v;
                if (s < -FEAS_TOL * (nr * xn + fabs(h)) && -s / nr > bestv) {
                    bestv = -s / nr;
                    best = i;
                    side = -1;
                }
            }
        }
        if (best < 0) {
            if (refined_at == P.iter) break;
            /* refine the solution, then check it again */
            refine(&P, 3);
            refined_at = P.iter;
            continue;
        }
        res = add_constraint(&P, best, side, 0);
        if (res == STEP_SKIPPED) {
            P.st[best] = ST_SKIP;
            P.nskip++;
        } else if (res == STEP_INFEASIBLE) {
            return finish(&P, ITASCC_QP_INFEASIBLE, active, lambda, iterations);
        } else if (res == STEP_MAX_ITER) {
            return finish(&P, ITASCC_QP_MAX_ITER, active, lambda, iterations);
        }
    }
    clear_skips(&P);
    return finish(&P, ITASCC_QP_SOLVED, active, lambda, iterations);
}
