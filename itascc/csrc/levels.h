/* The prioritised weighted damped least-squares solver of the pinv controller (levels.c):
 * sizes are its arguments, not the task's, so that one object serves every task (compiled
 * once per machine, as qp_dense.c). The square first level and the levels met exactly at
 * the task's block size run through itascc_gram_level_fixed and itascc_levels_exact_nominal,
 * compiled with each task (levels_fixed.c, levels_exact_nominal.c). */
#ifndef ITASCC_LEVELS_H
#define ITASCC_LEVELS_H
#include <stddef.h>

typedef struct {
    int rank, rows, iterations;  /* iterations: of the sigma_min estimate */
    double sigma_min, damping, residual;
} itascc_level_diag;

/* Work of itascc_solve_levels for n joints and at most m rows: itascc_level_work_doubles(m, n)
 * doubles, laid out by itascc_level_work_carve. */
typedef struct {
    double *Z, *Zn, *GT, *T, *S, *Sc, *bt, *tau, *v, *xs, *as, *t;
    int *perm, *nz;
} itascc_level_work;

#define ITASCC_LEVEL_WORK(m, n) \
    (4 * (n) * (n) + 2 * ((m) > (n) ? (m) : (n)) * (n) + 5 * ((m) > (n) ? (m) : (n)) + 11 * (n) + 8)
size_t itascc_level_work_doubles(int m, int n);
int itascc_rank(double* M, int rows, int cols, double* work);  /* M destroyed; work: 2 cols */
/* a basis of the null space of M' (M rows x cols, destroyed); returns M's rank k, N is
 * rows x (rows - k); work: 3 cols doubles, perm: cols ints */
int itascc_null_space(double* M, int rows, int cols, double* N, double* work, int* perm);
void itascc_level_work_carve(itascc_level_work* ws, double* p, int m, int n);
void itascc_solve_levels(const double* A, int lda, int rows, int n, const double* b,
                         const int* lev, const double* w, int nlev, const double* wq,
                         double lam_max, double eps, double* qdot, double* warm,
                         itascc_level_diag* diag, itascc_level_work* ws);

/* the square first level (n = r = m = itascc_gram_fixed_n joints and rows, Z = I) at the
 * task's block size, unrolled there (levels_fixed.c): as gram_level, or -1 where the task
 * compiles no such kernel (its own first level not square); itascc_gram_fixed_n, the size
 * of the fixed kernels, is 0 where no size is fixed (a block of more than 24 joints) */
extern const int itascc_gram_fixed_n;
int itascc_gram_level_fixed(itascc_level_work* ws, const double* Z, double eps, double* wl,
                            double* xs, itascc_level_diag* d);
/* levels_met_exactly at n = itascc_gram_fixed_n joints and the stacked levels' rows of the
 * spec's own settings (EXACT_NOM_* in the task's configuration), unrolled there
 * (levels_exact_nominal.c): -1, having changed nothing but work, where the levels have
 * another shape or no such kernel is compiled; else as levels_met_exactly */
int itascc_levels_exact_nominal(itascc_level_work* ws, const double* A, int lda, int rows,
                                const double* b, const int* lev, const double* w, int nlev,
                                const double* isq, double eps, double* xs, double* qdot,
                                double* warm, itascc_level_diag* diag, int last);
#endif
