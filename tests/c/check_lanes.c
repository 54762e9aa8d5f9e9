/* twip_rk4_step_lanes against twip_rk4_step_prepared, lane by lane, and its time per lane-step;
 * twip_control_lanes against twip_control_ref for every kind, bit for bit (check_laws).
 * Each of the 37 lanes (an odd count, so a vector loop has a remainder) is its own robot
 * (NXTway-GS parameters times a factor in [0.8, 1.25]) and state.  Prints the largest difference
 * relative to the step's size, in units of DBL_EPSILON, and ns per lane-step; exit status 0 when
 * the difference is within TWIP_LANES_TOL (in DBL_EPSILON, default 64; 0 demands bit-identity). */
#define _POSIX_C_SOURCE 199309L   /* clock_gettime under -std=c99 */
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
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

/* Every kind on N lanes for 30 calls in a row (state carried; started reset for some lanes at
 * call 15), with and without a reference: random constants, u_max 0.5, 8 V or none, states of
 * scales 1e-4 to 30 (saturated and not), some NaN, infinite or 1e308.  Returns the number of
 * lane-calls whose u, sigma, status or state differ from twip_control_ref in any bit. */
static int check_laws(unsigned *seed) {
    enum { ROWS = TWIP_LANE_CONTROLLER_ROWS, NZ = TWIP_MAX_CONTROLLER_STATE };
    static const double bad[4] = {NAN, INFINITY, -INFINITY, 1e308};
    static double c[ROWS * LD], z[NZ * LD], x[6 * LD], r[8 * LD], u[2 * LD], sigma[2 * LD];
    static twip_controller ctrl[N];
    static twip_controller_state st[N];
    int started[LD], status[LD], kind, with_ref, call, k, i, differ = 0;
    for (kind = 0; kind < TWIP_N_CONTROLLER_KIND; ++kind) {
        for (with_ref = 0; with_ref < 2; ++with_ref) {
            for (k = 0; k < N; ++k) {
                double law[ROWS - 2];
                for (i = 0; i < ROWS - 2; ++i) law[i] = i < 28 ? uniform(seed, -30, 30) : uniform(seed, 0.05, 20);
                memset(&ctrl[k], 0, sizeof ctrl[k]);
                memcpy(&ctrl[k].law, law, sizeof ctrl[k].law);
                ctrl[k].kind = kind;
                ctrl[k].u_max = k % 3 == 0 ? 0.5 : (k % 3 == 1 ? 8.0 : INFINITY);
                ctrl[k].dt = uniform(seed, 5e-4, 2e-3);
                for (i = 0; i < ROWS - 2; ++i) c[i * LD + k] = law[i];
                c[(ROWS - 2) * LD + k] = ctrl[k].u_max;
                c[(ROWS - 1) * LD + k] = ctrl[k].dt;
                twip_reset(&st[k]);
                for (i = 0; i < NZ; ++i) z[i * LD + k] = 0;
                started[k] = 0;
            }
            for (call = 0; call < 30; ++call) {
                for (k = 0; k < N; ++k) {
                    const double scale = pow(10.0, uniform(seed, -4, 1.5));
                    for (i = 0; i < 6; ++i) x[i * LD + k] = uniform(seed, -1, 1) * scale;
                    for (i = 0; i < 8; ++i) r[i * LD + k] = uniform(seed, -1, 1) * (i < 6 ? 0.1 : 2);
                    if (uniform(seed, 0, 1) < 0.12) x[(int)uniform(seed, 0, 6) * LD + k] = bad[(int)uniform(seed, 0, 4)];
                    if (with_ref && uniform(seed, 0, 1) < 0.03) r[(int)uniform(seed, 0, 8) * LD + k] = NAN;
                    if (call == 15 && k % 3 == 0) { st[k].started = 0; started[k] = 0; }
                }
                if (twip_control_lanes(kind, N, LD, c, z, started, x, with_ref ? r : NULL, u, sigma, status) != TWIP_OK) {
                    return -1;
                }
                for (k = 0; k < N; ++k) {
                    double xs[6], us[2], ss[2];
                    twip_reference ref;
                    int s;
                    for (i = 0; i < 6; ++i) { xs[i] = x[i * LD + k]; ref.x[i] = r[i * LD + k]; }
                    for (i = 0; i < 2; ++i) ref.u[i] = r[(6 + i) * LD + k];
                    s = twip_control_ref(&ctrl[k], &st[k], xs, with_ref ? &ref : NULL, us, ss);
                    for (i = 0; i < 2; ++i) {
                        double lu = u[i * LD + k], ls = sigma[i * LD + k];
                        if (memcmp(&lu, &us[i], sizeof lu) || memcmp(&ls, &ss[i], sizeof ls)) { ++differ; break; }
                    }
                    if (s != status[k] || st[k].started != started[k]) ++differ;
                    for (i = 0; i < NZ; ++i) {
                        double lz = z[i * LD + k];
                        if (memcmp(&lz, &st[k].z[i], sizeof lz)) { ++differ; break; }
                    }
                }
            }
        }
    }
    return differ;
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
    {
        const int laws = check_laws(&seed);
        printf("laws in lanes vs scalar: %d lane-calls differ (of %d)\n", laws, TWIP_N_CONTROLLER_KIND * 2 * 30 * N);
        if (laws != 0) return 2;
    }
    return worst <= TWIP_LANES_TOL ? 0 : 1;
}
