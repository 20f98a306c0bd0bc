/* Dense strictly convex QP solver (Goldfarb-Idnani dual active-set method) for the controller's
 * priority levels: small problems (n up to ~50 variables, ~100 general rows) solved exactly in
 * a fixed, caller-provided work space. See qp_dense.c for the method and its tolerances. */
#ifndef ITASCC_QP_DENSE_H
#define ITASCC_QP_DENSE_H
#include <stddef.h>
#ifdef __cplusplus
extern "C" {
#endif
enum { ITASCC_QP_UNSOLVED = 0, ITASCC_QP_SOLVED = 1, ITASCC_QP_INFEASIBLE = 2,
       ITASCC_QP_MAX_ITER = 3, ITASCC_QP_NOT_CONVEX = 4 };
/* Work space for n variables and m general rows: this many doubles and ints. */
size_t itascc_qp_work_doubles(int n, int m);
size_t itascc_qp_work_ints(int n, int m);
/* min 1/2 x'Hx + g'x  s.t.  lo_i <= (C x)_i <= hi_i (i < m),  xlo_j <= x_j <= xhi_j (j < n).
 * H: n x n column-major, symmetric positive definite (full storage; not modified).
 * C: m x n column-major with leading dimension ldc >= max(m,1). lo/hi: -INFINITY / INFINITY
 * where a side has no bound; lo_i == hi_i is an equality. xlo/xhi may be NULL (no bounds);
 * xlo_j == xhi_j fixes x_j.
 * Out: x (n); active (m + n; may be NULL): 0 inactive, -1 at its lower bound, +1 at its upper,
 * 2 an equality; lambda (m + n; may be NULL): the multiplier of each row/bound at the solution
 * (sign convention: H x + g = C' lambda_C + lambda_x, so >= 0 at a lower bound, <= 0 at an
 * upper, anything for an equality, 0 when inactive); iterations (may be NULL).
 * Returns one of the ITASCC_QP_* codes. No allocation, no I/O, no globals: re-entrant.
 *
 * Details (within the semantics above):
 * - Only the lower triangle of H is read.
 * - An equality whose row is (numerically) a combination of other equalities and is consistent
 *   with them is reported as active = 2 with lambda = 0 (the others carry the multiplier).
 * - max_iter counts the steps (each constraint added or dropped is one step); max_iter <= 0
 *   selects a default of 10 (n + m) + 50.
 * - g, C (when m == 0), lo, hi may also be NULL: zero gradient, no rows, no lower/upper side.
 * - ITASCC_QP_UNSOLVED: invalid arguments (n < 1, m < 0, ldc < max(m,1), x/H/work/iwork NULL,
 *   C NULL with m > 0, a NaN in the data or an infinity in H, g or C); x is then left
 *   untouched.
 * - ITASCC_QP_INFEASIBLE / ITASCC_QP_MAX_ITER: x, active and lambda describe the last
 *   iterate (dual feasible, primal infeasible); lambda also holds the partial multiplier of
 *   the constraint being added, so that H x + g = C' lambda_C + lambda_x still holds. */
int itascc_qp_solve(int n, int m, const double* H, const double* g,
                    const double* C, int ldc, const double* lo, const double* hi,
                    const double* xlo, const double* xhi, int max_iter,
                    double* x, int* active, double* lambda, int* iterations,
                    double* work, int* iwork);
/* The same, warm-started by hint (m + n, may be NULL): the active states of the last
 * solution of a similar problem (as written to active); the violated constraints it names
 * are added first. The solution is the same (the method's optimum does not depend on the
 * order in which violated constraints are taken); the number of steps is usually smaller. */
int itascc_qp_solve_warm(int n, int m, const double* H, const double* g,
                         const double* C, int ldc, const double* lo, const double* hi,
                         const double* xlo, const double* xhi, int max_iter, const int* hint,
                         double* x, int* active, double* lambda, int* iterations,
                         double* work, int* iwork);
#ifdef __cplusplus
}
#endif
#endif
