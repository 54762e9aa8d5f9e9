/* The reference input of every generated controller (issue 15), in either precision: built with
 * ASan and UBSan by tests/test_commands.py, which writes controllers.h (TWIP_TEST_CONTROLLERS[],
 * TWIP_TEST_N, TWIP_TEST_NAMES, as for check_nonfinite.c).  For each controller:
 *   - control_ref with a NULL reference is control (the same u, sigma, state);
 *   - control_ref(x, {x_ref, 0}) is control(x - x_ref) over two calls (integrators included);
 *   - u_ff is added before the saturation: a huge u_ff gives +-u_max, not u_ff;
 *   - a non-finite x_ref or u_ff is refused with TWIP_ERR_NONFINITE and 0 V;
 *   - saturated (issue 20): with u_ff = +-1e6 (both motors far beyond the limit) over 20 calls the
 *     integrators of ismc, sta and lqi either hold (z unchanged) or take exactly the step the same
 *     law takes with no limit in reach (u_max = 1e30) from the same state: the anti-windup never
 *     does anything else, and it holds at least once. */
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
    for (i = 0; i < TWIP_TEST_N; ++i) {
        const API(controller) *c = &TWIP_TEST_CONTROLLERS[i];
        API(controller) unlimited = *c;
        API(controller_state) s, before, free_state;
        real x0[6] = {0.05f, 0.2f, 0.1f, 0.3f, 0.2f, 0.5f}, u[2], uf[2], sg[2];
        int held = 0, sign;
        if (c->kind != TWIP_CTRL_ISMC && c->kind != TWIP_CTRL_STA && c->kind != TWIP_CTRL_LQI) continue;
        unlimited.u_max = 1e30f;
        for (sign = -1; sign <= 1; sign += 2) {
            API(reference) big = {{0, 0, 0, 0, 0, 0}, {0, 0}};
            big.u[0] = big.u[1] = (real)sign * 1e6f;
            API(reset)(&s);
            (void)API(control)(c, &s, x0, u, sg);     /* started: the holds compare with a running state */
            for (k = 0; k < 20; ++k) {
                real x[6];
                int a, b, same = 1, stepped = 1;
                for (j = 0; j < 6; ++j) x[j] = x0[j] * (real)(1 + k % 3) * (real)(k % 2 ? 1 : -1);
                before = s;
                free_state = s;
                a = API(control_ref)(&unlimited, &free_state, x, &big, uf, sg);
                b = API(control_ref)(c, &s, x, &big, u, sg);
                for (j = 0; j < 2; ++j) {
                    same = same && s.z[j] == before.z[j];
                    stepped = stepped && fabs((double)(s.z[j] - free_state.z[j]))
                                         <= TOL * (1 + fabs((double)free_state.z[j]));
                }
                if (a != TWIP_OK || b != TWIP_OK || u[0] != (real)sign * c->u_max || u[1] != (real)sign * c->u_max
                    || !(same || stepped)) {
                    printf("FAIL: %s saturated, call %d: status %d %d, u = %g, %g, held %d, stepped %d\n",
                           TWIP_TEST_NAMES[i], k, a, b, (double)u[0], (double)u[1], same, stepped);
                    ++failures;
                }
                held += same && !stepped;
            }
        }
        printf("%s: integrators held in %d of 40 saturated calls\n", TWIP_TEST_NAMES[i], held);
        if (!held) {
            printf("FAIL: %s: the integrators never held while both motors were far beyond the limit\n",
                   TWIP_TEST_NAMES[i]);
            ++failures;
        }
    }
    printf("%d controllers checked\n", TWIP_TEST_N);
    if (failures) { printf("%d failures\n", failures); return 1; }
    printf("all checks passed\n");
    return 0;
}
