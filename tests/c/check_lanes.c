/* twip_rk4_step_lanes against twip_rk4_step_prepared, lane by lane, and its time per lane-step.
 * Each of the 37 lanes (an odd count, so a vector loop has a remainder) is its own robot
 * (NXTway-GS parameters times a factor in [0.8, 1.25]) and state.  Prints the largest difference
 * relative to the step's size, in units of DBL_EPSILON, and ns per lane-step; exit status 0 when
 * the difference is within TWIP_LANES_TOL (in DBL_EPSILON, default 64; 0 demands bit-identity). */
#define _POSIX_C_SOURCE 199309L   /* clock_gettime under -std=c99 */
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "twip.h"

#ifndef TWIP_LANES_TOL
#define TWIP_LANES_TOL 0
#endif
#define N 37
#define LD 40

static double uniform(unsigned *s, double lo, double hi) {
    *s = *s * 1103515245u + 12345u;
    return lo + (hi - lo) * ((*s >> 8) & 0xFFFFFF) / 16777216.0;
}

int main(void) {
    static const double nominal[TWIP_N_PARAMETER] = {
        9.81, 0.6, 0.0010368, 0.00106, 0.072, 0.03, 0.000024, 0.04, 0.14,
        0.317, 0.468, 6.69, 1, 1e-5, 0.0022, 0.001};
    static double q[TWIP_N_PREPARED * LD], x[6 * LD], u[2 * LD], d[3 * LD], next[6 * LD];
    twip_prepared prep[N];
    double worst = 0, p[TWIP_N_PARAMETER], xs[6], us[2], ds[3], ref[6], scale, ns;
    unsigned seed = 7;
    int i, k, rep, reps = 20000;
    struct timespec t0, t1;
    for (k = 0; k < N; ++k) {
        for (i = 0; i < TWIP_N_PARAMETER; ++i) p[i] = nominal[i] * uniform(&seed, 0.8, 1.25);
        twip_prepare_vector(p, &prep[k]);
        for (i = 0; i < TWIP_N_PREPARED; ++i) q[i * LD + k] = prep[k].c[i];
        for (i = 0; i < 6; ++i) x[i * LD + k] = uniform(&seed, -1.5, 1.5);
        for (i = 0; i < 2; ++i) u[i * LD + k] = uniform(&seed, -8, 8);
        for (i = 0; i < 3; ++i) d[i * LD + k] = uniform(&seed, -1, 1);
    }
    twip_rk4_step_lanes(N, LD, q, x, u, d, 1e-3, next);
    for (k = 0; k < N; ++k) {
        for (i = 0; i < 6; ++i) xs[i] = x[i * LD + k];
        for (i = 0; i < 2; ++i) us[i] = u[i * LD + k];
        for (i = 0; i < 3; ++i) ds[i] = d[i * LD + k];
        twip_rk4_step_prepared(&prep[k], xs, us, ds, 1e-3, ref);
        scale = 0;
        for (i = 0; i < 6; ++i) scale = fmax(scale, fabs(ref[i]));
        for (i = 0; i < 6; ++i) {
            double e = fabs(next[i * LD + k] - ref[i]) / (scale * DBL_EPSILON);
            if (!(e <= worst)) worst = e;      /* NaN counts as the worst */
        }
    }
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (rep = 0; rep < reps; ++rep) {
        twip_rk4_step_lanes(N, LD, q, x, u, d, 1e-3, next);
        x[0] = next[0] * 1e-300;               /* a dependence between repetitions */
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    ns = ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / ((double)reps * N);
    printf("lanes vs scalar: worst %.1f DBL_EPSILON of the step's largest entry\n", worst);
    printf("lanes: %.1f ns per lane-step\n", ns);
    return worst <= TWIP_LANES_TOL ? 0 : 1;
}
