/* The reference input of every generated controller (issue 15), in either precision: built with
 * ASan and UBSan by tests/test_commands.py, which writes controllers.h (TWIP_TEST_CONTROLLERS[],
 * TWIP_TEST_N, TWIP_TEST_NAMES, as for check_nonfinite.c).  For each controller:
 *   - control_ref with a NULL reference is control (the same u, sigma, state);
 *   - control_ref(x, {x_ref, 0}) is control(x - x_ref) over two calls (integrators included);
 *   - u_ff is added before the saturation: a huge u_ff gives +-u_max, not u_ff;
 *   - a non-finite x_ref or u_ff is refused with TWIP_ERR_NONFINITE and 0 V. */
#include <math.h>
#include <stdio.h>
#ifdef TWIP_TEST_F32
#include "twip_f32.h"
#define API(name) twip_f32_##name
typedef float real;
#define TOL 1e-5f
#else
#include "twip.h"
#define API(name) twip_##name
typedef double real;
#define TOL 1e-12
#endif
#include "controllers.h"

static int close2(const real a[2], const real b[2], real scale) {
    return fabs((double)(a[0] - b[0])) <= TOL * scale && fabs((double)(a[1] - b[1])) <= TOL * scale;
}

int main(void) {
    int failures = 0, i, k, j;
    for (i = 0; i < TWIP_TEST_N; ++i) {
        const API(controller) *c = &TWIP_TEST_CONTROLLERS[i];
        API(controller_state) s1, s2;
        API(reference) r = {{0.05f, 0.3f, 0.01f, 0, 0.2f, 1.0f}, {0, 0}};
        real x[2][6] = {{0.01f, 0.1f, 0.02f, 0, 0.1f, 0}, {0.03f, 0.25f, -0.01f, 0.1f, 0.25f, 0.8f}};
        real u1[2], u2[2], sg1[2], sg2[2], e[6];
        API(reset)(&s1); API(reset)(&s2);
        for (k = 0; k < 2; ++k) {
            int a = API(control)(c, &s1, x[k], u1, sg1);
            int b = API(control_ref)(c, &s2, x[k], NULL, u2, sg2);
            if (a != TWIP_OK || b != TWIP_OK || !close2(u1, u2, 1) || !close2(sg1, sg2, 1)) {
                printf("FAIL: %s: NULL reference differs from control (call %d)\n", TWIP_TEST_NAMES[i], k);
                ++failures;
            }
        }
        API(reset)(&s1); API(reset)(&s2);
        for (k = 0; k < 2; ++k) {
            int a, b;
            for (j = 0; j < 6; ++j) e[j] = x[k][j] - r.x[j];
            a = API(control)(c, &s1, e, u1, sg1);
            b = API(control_ref)(c, &s2, x[k], &r, u2, sg2);
            if (a != TWIP_OK || b != TWIP_OK || !close2(u1, u2, 10) || !close2(sg1, sg2, 10)) {
                printf("FAIL: %s: reference is not the law on x - x_ref (call %d): u %g,%g vs %g,%g\n",
                       TWIP_TEST_NAMES[i], k, (double)u1[0], (double)u1[1], (double)u2[0], (double)u2[1]);
                ++failures;
            }
        }
        API(reset)(&s2);
        r.u[0] = 1e6f; r.u[1] = -1e6f;
        if (API(control_ref)(c, &s2, x[0], &r, u2, sg2) != TWIP_OK || u2[0] != c->u_max || u2[1] != -c->u_max) {
            printf("FAIL: %s: u_ff is not saturated: u = %g, %g\n", TWIP_TEST_NAMES[i], (double)u2[0], (double)u2[1]);
            ++failures;
        }
        for (j = 0; j < 8; ++j) {
            API(reference) bad = r;
            int status;
            bad.u[0] = 0; bad.u[1] = 0;
            if (j < 6) bad.x[j] = NAN; else bad.u[j - 6] = INFINITY;
            API(reset)(&s2);
            u2[0] = u2[1] = 1;
            status = API(control_ref)(c, &s2, x[0], &bad, u2, sg2);
            if (status != TWIP_ERR_NONFINITE || u2[0] != 0 || u2[1] != 0 || s2.started) {
                printf("FAIL: %s: non-finite reference entry %d: status %d, u = %g, %g\n", TWIP_TEST_NAMES[i],
                       j, status, (double)u2[0], (double)u2[1]);
                ++failures;
            }
        }
    }
    printf("%d controllers checked\n", TWIP_TEST_N);
    if (failures) { printf("%d failures\n", failures); return 1; }
    printf("all checks passed\n");
    return 0;
}
