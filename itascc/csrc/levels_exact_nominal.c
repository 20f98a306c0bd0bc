/* levels_met_exactly (levels_kernels.h) at the sizes the spec itself gives the task's largest
 * block (EXACT_NOM_* in the task's configuration: the rows of each stacked level and whether
 * a posture is below them, itascc/structure.py nominal_stack), every loop unrolled. Measured
 * on the paper task (9 rows and the posture on 12 joints): 7.5 % off the pinv step, where
 * the same kernel at the block's size but run-time row counts, not unrolled, gave nothing
 * measurable against levels.c's at run-time sizes; its loops run 1 to 12 times, their exits
 * change from one loop to the next, and their branches rather than their arithmetic seem to
 * be the cost (vector lanes that halved the instructions did not change the time; this host
 * has no counters to show mispredictions). The kernels of many loops (trsv, the Cholesky,
 * sigma_min) are functions of their own here (HEAVY), which gcc specialises to the constant
 * sizes passed: one unrolled copy each, not one per call. Any other shape (an inequality
 * switched on, a weight set to zero, a level moved) returns -1, having changed nothing but
 * work, and levels.c's kernel at run-time sizes takes it. */
#include ITASCC_CONFIG  /* BLK_MAXQ, EXACT_NOM_* (the runtime's header is not needed) */

#if BLK_MAXQ <= 24 && EXACT_NOM_NUP > 0
#if defined(__clang__)
#define LEVEL_LOOP _Pragma("clang loop unroll(full)")
#elif defined(__GNUC__) && __GNUC__ >= 8
#define LEVEL_LOOP _Pragma("GCC unroll 16")
#endif
#if defined(__GNUC__)
#define HEAVY static __attribute__((noinline))
#endif
#include "levels_kernels.h"

static const int LM_FIX[] = EXACT_NOM_LM;

int itascc_levels_exact_nominal(itascc_level_work* ws, const double* A, int lda, int rows,
                                const double* b, const int* lev, const double* w, int nlev,
                                const double* isq, double eps, double* xs, double* qdot,
                                double* warm, itascc_level_diag* diag, int last) {
    return levels_met_exactly(ws, A, lda, rows, BLK_MAXQ, b, lev, w, nlev, isq, eps, xs, qdot,
                              warm, diag, last, LM_FIX, EXACT_NOM_NUP, EXACT_NOM_MUP,
                              EXACT_NOM_POSTURE);
}
#else
#include "levels.h"

int itascc_levels_exact_nominal(itascc_level_work* ws, const double* A, int lda, int rows,
                                const double* b, const int* lev, const double* w, int nlev,
                                const double* isq, double eps, double* xs, double* qdot,
                                double* warm, itascc_level_diag* diag, int last) {
    (void)ws; (void)A; (void)lda; (void)rows; (void)b; (void)lev; (void)w; (void)nlev;
    (void)isq; (void)eps; (void)xs; (void)qdot; (void)warm; (void)diag; (void)last;
    return -1;
}
#endif
