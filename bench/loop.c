/* Plain C timing of the generated functions, no Python: the limit this machine allows.
 * The full-parameter functions and the prepared split (twip_prepare once, then the hot functions).
 * Usage: loop <n_steps> <repeats>; prints JSON with nanoseconds per call (median of repeats).
 * loop <n_steps> 0: only n_steps prepared closed-loop steps, untimed (for callgrind). */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "twip.h"

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static int cmp(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv) {
    int n = argc > 1 ? atoi(argv[1]) : 10000, reps = argc > 2 ? atoi(argv[2]) : 20, r, k, j;
    twip_params p = {9.81, 0.6, 0.0010368, 0.00106, 0.072, 0.03, 0.000024, 0.04, 0.14,
                     0.317, 0.468, 6.69, 1.0, 1e-5, 0.0022, 0.0};
    double A[6][6], B[6][2], E[6][3];
    double C[2][6] = {{5.0467, 2.9818, 5.3932, 1.0, 0, 0}, {0, 0, 0, 0, 2, 1}};
    double x[6], next[6], u[2], sigma[2], xdot[6], d[3] = {0, 0, 0}, sink = 0;
    double *t_loop = malloc(reps * sizeof(double)), *t_rhs = malloc(reps * sizeof(double));
    double *t_rk4 = malloc(reps * sizeof(double)), *t_smc = malloc(reps * sizeof(double));
    double *t_loop_q = malloc(reps * sizeof(double)), *t_rk4_q = malloc(reps * sizeof(double));
    double *t_rhs_q = malloc(reps * sizeof(double));
    twip_prepared q;
    twip_controller c;
    twip_controller_state st;
    twip_linear_physics(&p, A, B, E);
    if (twip_smc_init(&c, (const double *)C, (const double *)A, (const double *)B, 0.171, 0.4376, 8.0)) return 1;
    twip_reset(&st);
    twip_prepare(&p, &q);
    if (reps == 0) {
        x[0] = 0; x[1] = 0.1; x[2] = x[3] = x[4] = x[5] = 0;
        for (k = 0; k < n; ++k) {
            twip_closed_loop_step_prepared(&q, &c, &st, x, d, 1e-3, next, u, sigma);
            memcpy(x, next, sizeof x);
        }
        printf("%g\n", x[0]);
        return 0;
    }
    for (r = 0; r < reps; ++r) {
        double t0;
        x[0] = 0; x[1] = 0.1; x[2] = x[3] = x[4] = x[5] = 0;
        t0 = now();
        for (k = 0; k < n; ++k) {
            twip_closed_loop_step(&p, &c, &st, x, d, 1e-3, next, u, sigma);
            memcpy(x, next, sizeof x);
        }
        t_loop[r] = (now() - t0) / n * 1e9;
        sink += x[0];
        t0 = now();
        for (k = 0; k < n; ++k) { x[0] = k * 1e-9; twip_dynamics(&p, x, u, d, xdot); sink += xdot[1]; }
        t_rhs[r] = (now() - t0) / n * 1e9;
        t0 = now();
        for (k = 0; k < n; ++k) { x[0] = k * 1e-9; twip_rk4_step(&p, x, u, d, 1e-3, next); sink += next[1]; }
        t_rk4[r] = (now() - t0) / n * 1e9;
        t0 = now();
        for (k = 0; k < n; ++k) { x[0] = k * 1e-9; twip_smc_control(&c, &st, x, u, sigma); sink += u[0]; }
        t_smc[r] = (now() - t0) / n * 1e9;
        /* the prepared split: twip_prepare once (above), the hot functions per step */
        x[0] = 0; x[1] = 0.1; x[2] = x[3] = x[4] = x[5] = 0;
        twip_reset(&st);
        t0 = now();
        for (k = 0; k < n; ++k) {
            twip_closed_loop_step_prepared(&q, &c, &st, x, d, 1e-3, next, u, sigma);
            memcpy(x, next, sizeof x);
        }
        t_loop_q[r] = (now() - t0) / n * 1e9;
        sink += x[0];
        t0 = now();
        for (k = 0; k < n; ++k) { x[0] = k * 1e-9; twip_dynamics_prepared(&q, x, u, d, xdot); sink += xdot[1]; }
        t_rhs_q[r] = (now() - t0) / n * 1e9;
        t0 = now();
        for (k = 0; k < n; ++k) { x[0] = k * 1e-9; twip_rk4_step_prepared(&q, x, u, d, 1e-3, next); sink += next[1]; }
        t_rk4_q[r] = (now() - t0) / n * 1e9;
        twip_reset(&st);
    }
    qsort(t_loop, reps, sizeof(double), cmp); qsort(t_rhs, reps, sizeof(double), cmp);
    qsort(t_rk4, reps, sizeof(double), cmp); qsort(t_smc, reps, sizeof(double), cmp);
    qsort(t_loop_q, reps, sizeof(double), cmp); qsort(t_rk4_q, reps, sizeof(double), cmp);
    qsort(t_rhs_q, reps, sizeof(double), cmp);
    j = reps / 2;
    printf("{\"closed_loop_step_ns\": [%g, %g, %g], \"dynamics_ns\": [%g, %g, %g], "
           "\"rk4_step_ns\": [%g, %g, %g], \"smc_control_ns\": [%g, %g, %g], "
           "\"closed_loop_step_prepared_ns\": [%g, %g, %g], \"dynamics_prepared_ns\": [%g, %g, %g], "
           "\"rk4_step_prepared_ns\": [%g, %g, %g], \"sink\": %g}\n",
           t_loop[j], t_loop[0], t_loop[reps - 1], t_rhs[j], t_rhs[0], t_rhs[reps - 1],
           t_rk4[j], t_rk4[0], t_rk4[reps - 1], t_smc[j], t_smc[0], t_smc[reps - 1],
           t_loop_q[j], t_loop_q[0], t_loop_q[reps - 1], t_rhs_q[j], t_rhs_q[0], t_rhs_q[reps - 1],
           t_rk4_q[j], t_rk4_q[0], t_rk4_q[reps - 1], sink);
    return 0;
}
