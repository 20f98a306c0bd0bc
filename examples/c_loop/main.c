/* The paper task's kinematic closed loop in plain C: no Python anywhere.
 *
 *     c_loop [CYCLES] [--trajectory FILE]
 *
 * The controller of task contour_following (generated/contour_following/contour_following.h,
 * build/libcontour_following.a) runs at 500 Hz against a kinematic plant: q integrates the
 * commanded qdot, and the measurements come from a second model of the same task (the
 * "truth"), whose uncertainty coordinates differ from the controller's prior: the front plane
 * 2 mm higher and tilted, a friction angle of 0.05 rad, a person walking to and fro 3.5 to
 * 4 m from the workpiece. The F/T force and tangent, the laser distance and the person's
 * position are measured every cycle, the camera's tangent every 20th. Each step is timed;
 * the median, p99 and maximum cycle times are printed. With --trajectory, qdot of every cycle
 * is written to FILE, one row of %.17g values a cycle (the tests compare it with the Python
 * extension's).
 */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "contour_following.h"

#define NQ CONTOUR_FOLLOWING_NQ
#define NU CONTOUR_FOLLOWING_NU
#define NZ CONTOUR_FOLLOWING_NZ
#define DT 0.002

/* memory for the two objects: any 8-byte aligned buffers of the sizes the library asks for */
static double controller_mem[1 << 18];
static double model_mem[1 << 12];

static double now_us(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return 1e6 * (double)ts.tv_sec + 1e-3 * (double)ts.tv_nsec;
}

static int cmp_double(const void* a, const void* b) {
    double x = *(const double*)a, y = *(const double*)b;
    return (x > y) - (x < y);
}

/* index of a name, or exit with a message (names are looked up once, at set-up) */
static int find(int kind, const char* name) {
    int i = contour_following_find(kind, name);
    if (i < 0) {
        fprintf(stderr, "c_loop: task contour_following has no %s\n", name);
        exit(2);
    }
    return i;
}

int main(int argc, char** argv) {
    long cycles = 1000000;
    const char* trajectory = NULL;
    for (int a = 1; a < argc; ++a) {
        if (strcmp(argv[a], "--trajectory") == 0 && a + 1 < argc) trajectory = argv[++a];
        else cycles = strtol(argv[a], NULL, 10);
    }
    if (cycles < 1) { fprintf(stderr, "usage: c_loop [CYCLES] [--trajectory FILE]\n"); return 2; }
    if (contour_following_memory_size() > sizeof controller_mem
        || contour_following_model_memory_size() > sizeof model_mem) {
        fprintf(stderr, "c_loop: the buffers are too small\n");
        return 2;
    }
    contour_following_controller* c =
        contour_following_init(controller_mem, sizeof controller_mem, ITASCC_SOLVER_PINV);
    contour_following_model* truth = contour_following_model_init(model_mem, sizeof model_mem);
    if (c == NULL || truth == NULL) { fprintf(stderr, "c_loop: init failed\n"); return 1; }

    /* the truth's uncertainty coordinates, by name */
    double chi_true[NU];
    contour_following_estimate_t est;
    contour_following_estimate(c, &est);
    memcpy(chi_true, est.chi_u, sizeof chi_true);
    chi_true[find(ITASCC_NAME_CHI_U, "h_u")] = 0.002;
    chi_true[find(ITASCC_NAME_CHI_U, "alpha_u")] = 0.01;
    chi_true[find(ITASCC_NAME_CHI_U, "beta_u")] = -0.008;
    chi_true[find(ITASCC_NAME_CHI_U, "phi_f")] = 0.05;
    const int ix = find(ITASCC_NAME_CHI_U, "x_p"), iy = find(ITASCC_NAME_CHI_U, "y_p");
    const int z_camera = find(ITASCC_NAME_Z, "z3");

    double q[NQ], qdot[NQ], z[NZ];
    /* start at the spec's nominal configuration, where init() closed the loops */
    memcpy(q, contour_following_q_nominal(), sizeof q);

    FILE* out = trajectory ? fopen(trajectory, "w") : NULL;
    if (trajectory && out == NULL) { perror(trajectory); return 1; }
    double* us = (double*)malloc(sizeof(double) * (size_t)cycles);  /* the example's, not the library's */
    if (us == NULL) return 1;
    int unsafe = 0;
    for (long k = 0; k < cycles; ++k) {
        double t = (double)k * DT;
        /* the plant: the person walks to and fro, the measurements are the truth's */
        chi_true[ix] = -3.75 + 0.25 * sin(0.2 * t);
        chi_true[iy] = 0.5 * sin(0.1 * t);
        contour_following_estimate(c, &est);
        contour_following_model_set_p(truth, est.p);  /* the contour frame where the controller has it */
        if (contour_following_measurements(truth, q, chi_true, z) != 0)
            for (int i = 0; i < NZ; ++i) z[i] = NAN;
        if (k % 20 != 0) z[z_camera] = NAN;  /* the camera at 25 Hz */
        double t0 = now_us();
        int st = contour_following_step(c, q, z, t, qdot);
        us[k] = now_us() - t0;
        if (st < 0) { fprintf(stderr, "c_loop: step failed (%d) at cycle %ld\n", st, k); return 1; }
        unsafe += st != ITASCC_CYCLE_OK;
        if (out) {
            for (int j = 0; j < NQ; ++j) fprintf(out, j ? " %.17g" : "%.17g", qdot[j]);
            fputc('\n', out);
        }
        for (int j = 0; j < NQ; ++j) q[j] += DT * qdot[j];
    }
    if (out) fclose(out);
    qsort(us, (size_t)cycles, sizeof(double), cmp_double);
    long p99 = (long)(0.99 * (double)(cycles - 1));
    printf("contour_following, pinv, %ld cycles (%.0f s at 500 Hz), %d safe commands\n", cycles,
           (double)cycles * DT, unsafe);
    printf("cycle time: median %.2f us, p99 %.2f us, max %.2f us\n", us[(cycles - 1) / 2],
           us[p99], us[cycles - 1]);
    free(us);
    return 0;
}
