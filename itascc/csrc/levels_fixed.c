/* gram_level and levels_met_exactly (levels_kernels.h) at the size of the task's largest
 * block, with every loop unrolled (up to 8 joints; at most 12 the sizes fixed alone): the
 * square first level of a block of independent arms, and the levels met exactly (a task and
 * its posture), where a loop's control otherwise costs more than its arithmetic. A
 * translation unit of its own so that the unrolling asked for here leaves levels.c's
 * kernels, at any size, as they are. */
#include "itascc_rt.h"  /* BLK_MAXQ */
/* unrolled up to 8 joints; a larger block's would be code of tens of kilobytes and seconds
 * of gcc, for less */
#if BLK_MAXQ <= 8 && defined(__clang__)
/* by a count: unroll(full) warns (an error under -Werror) on a loop of run-time count */
#define LEVEL_LOOP _Pragma("clang loop unroll_count(8)")
#elif BLK_MAXQ <= 8 && defined(__GNUC__) && __GNUC__ >= 8
#define LEVEL_LOOP _Pragma("GCC unroll 8")
#endif
#include "levels_kernels.h"

/* gram_level of a square first level of GRAM_FIXED rows and joints (Z = I): the task's
 * largest block, up to 12 joints */
#if BLK_MAXQ <= 12
#define GRAM_FIXED BLK_MAXQ
#else
#define GRAM_FIXED 0
#endif
const int itascc_gram_fixed_n = GRAM_FIXED;

int itascc_gram_level_fixed(itascc_level_work* ws, const double* Z, double eps, double* wl,
                            double* xs, itascc_level_diag* d) {
#if GRAM_FIXED > 0
    return gram_level(ws, Z, GRAM_FIXED, GRAM_FIXED, 1, GRAM_FIXED, eps, wl, xs, d);
#else
    (void)ws; (void)Z; (void)eps; (void)wl; (void)xs; (void)d;
    return 0;
#endif
}

int itascc_levels_exact_fixed(itascc_level_work* ws, const double* A, int lda, int rows,
                           const double* b, const int* lev, const double* w, int nlev,
                           const double* isq, double eps, double* xs, double* qdot,
                           double* warm, itascc_level_diag* diag, int last) {
#if GRAM_FIXED > 0
    return levels_met_exactly(ws, A, lda, rows, GRAM_FIXED, b, lev, w, nlev, isq, eps, xs, qdot,
                              warm, diag, last);
#else
    (void)ws; (void)A; (void)lda; (void)rows; (void)b; (void)lev; (void)w; (void)nlev;
    (void)isq; (void)eps; (void)xs; (void)qdot; (void)warm; (void)diag; (void)last;
    return 0;
#endif
}
