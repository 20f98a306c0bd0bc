/* levels_met_exactly (levels_kernels.h) at the size of the task's largest block (up to 12
 * joints), its loops as levels.c's: the sizes fixed alone take 4 to 8 % off the levels met
 * exactly of the paper and laser tasks; unrolled as levels_fixed.c's kernel, its code grew
 * to 67 kB and 1.8 s of gcc. A translation unit of its own, compiled with each task. */
#include "itascc_rt.h"  /* BLK_MAXQ */
#include "levels_kernels.h"

#if BLK_MAXQ <= 12
#define EXACT_FIXED BLK_MAXQ
#else
#define EXACT_FIXED 0
#endif

int itascc_levels_exact_fixed(itascc_level_work* ws, const double* A, int lda, int rows,
                           const double* b, const int* lev, const double* w, int nlev,
                           const double* isq, double eps, double* xs, double* qdot,
                           double* warm, itascc_level_diag* diag, int last) {
#if EXACT_FIXED > 0
    return levels_met_exactly(ws, A, lda, rows, EXACT_FIXED, b, lev, w, nlev, isq, eps, xs, qdot,
                              warm, diag, last);
#else
    (void)ws; (void)A; (void)lda; (void)rows; (void)b; (void)lev; (void)w; (void)nlev;
    (void)isq; (void)eps; (void)xs; (void)qdot; (void)warm; (void)diag; (void)last;
    return 0;
#endif
}
