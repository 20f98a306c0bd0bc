/* gram_level (levels_kernels.h) at the size of the task's largest block, with every loop
 * unrolled (up to 8 joints): the square first level of a block of independent arms, where a
 * loop's control otherwise costs more than its arithmetic. A translation unit of its own so
 * that the unrolling asked for here leaves levels.c's kernels, at any size, as they are
 * (levels_met_exactly has its fixed sizes in levels_exact_nominal.c). Compiled only where the
 * spec's own first level is square on that block (NOM_FIRST_SQUARE: each arm's pose of N
 * arms); elsewhere a first level that becomes square at run time is levels.c's, and this
 * unit's 0.3 s of gcc is saved. */
#include "itascc_rt.h"  /* BLK_MAXQ, NOM_FIRST_SQUARE */

/* the blocks' size of the fixed kernels (this one and levels_exact_nominal.c's): the task's
 * largest block, up to 24 joints (fourteenth session: four_arm_carry's 24-joint block 0.93
 * to 0.99 times the time of levels.c's kernel at run-time sizes, for 0.95 s of gcc at -O3;
 * at -O2 0.98 to 1.00) */
#if BLK_MAXQ <= 24
#define GRAM_FIXED BLK_MAXQ
#else
#define GRAM_FIXED 0
#endif
const int itascc_gram_fixed_n = GRAM_FIXED;

#if GRAM_FIXED > 0 && NOM_FIRST_SQUARE
/* unrolled up to 8 joints; a larger block's would be code of tens of kilobytes and seconds
 * of gcc, for less */
#if BLK_MAXQ <= 8 && defined(__clang__)
/* by a count: unroll(full) warns (an error under -Werror) on a loop of run-time count */
#define LEVEL_LOOP _Pragma("clang loop unroll_count(8)")
#elif BLK_MAXQ <= 8 && defined(__GNUC__) && __GNUC__ >= 8
#define LEVEL_LOOP _Pragma("GCC unroll 8")
#endif
#include "levels_kernels.h"

/* gram_level of a square first level of GRAM_FIXED rows and joints (Z = I) */
int itascc_gram_level_fixed(itascc_level_work* ws, const double* Z, double eps, double* wl,
                            double* xs, itascc_level_diag* d) {
    return gram_level(ws, Z, GRAM_FIXED, GRAM_FIXED, 1, GRAM_FIXED, eps, wl, xs, d);
}
#else
#include "levels.h"

int itascc_gram_level_fixed(itascc_level_work* ws, const double* Z, double eps, double* wl,
                            double* xs, itascc_level_diag* d) {
    (void)ws; (void)Z; (void)eps; (void)wl; (void)xs; (void)d;
    return -1;  /* not compiled here: levels.c's gram_level */
}
#endif
