/* Every generated controller, fed huge, infinite and NaN states, must return TWIP_ERR_NONFINITE
 * and 0 V (issue 13: the saturation must never hide a NaN).  Built in both precisions and run
 * under ASan and UBSan by tests/test_controllers.py, which writes controllers.h: an array
 * TWIP_TEST_CONTROLLERS[] of controllers designed on the NXTway-GS, TWIP_TEST_N of them, and their
 * names. */
#include <float.h>
#include <math.h>
#include <stdio.h>
#ifdef TWIP_TEST_F32
#include "twip_f32.h"
#define API(name) twip_f32_##name
typedef float real;
#define HUGE_REAL FLT_MAX
#else
#include "twip.h"
#define API(name) twip_##name
typedef double real;
#define HUGE_REAL DBL_MAX
#endif
#include "controllers.h"

int main(void) {
    const real bad[3] = {HUGE_REAL, INFINITY, NAN};
    const char *what[3] = {"huge", "infinite", "NaN"};
    int failures = 0, i, b, j;
    for (i = 0; i < TWIP_TEST_N; ++i) {
        const API(controller) *c = &TWIP_TEST_CONTROLLERS[i];
        for (b = 0; b < 3; ++b) {
            for (j = 0; j < 6; ++j) {
                API(controller_state) s;
                real x[6] = {0.01f, 0.1f, 0.02f, 0, 0.1f, 0}, u[2] = {1, 1}, sigma[2];
                int status;
                if (b == 0 && j != 2) continue;       /* huge: in theta_p */
                API(reset)(&s);
                x[j] = bad[b];
                status = API(control)(c, &s, x, u, sigma);
                if (status != TWIP_ERR_NONFINITE || u[0] != 0 || u[1] != 0) {
                    printf("FAIL: %s, %s x[%d]: status %d, u = %g, %g\n", TWIP_TEST_NAMES[i], what[b], j,
                           status, (double)u[0], (double)u[1]);
                    ++failures;
                }
                /* The header's promise: sigma is NaN when the state was not finite. */
                if (b > 0 && (sigma[0] == sigma[0] || sigma[1] == sigma[1])) {
                    printf("FAIL: %s, %s x[%d]: sigma = %g, %g, not NaN\n", TWIP_TEST_NAMES[i], what[b], j,
                           (double)sigma[0], (double)sigma[1]);
                    ++failures;
                }
                /* A controller that was running: its state must survive the bad call. */
                x[j] = 0.01f;
                status = API(control)(c, &s, x, u, sigma);
                if (status != TWIP_OK || !isfinite(u[0]) || !isfinite(u[1])) {
                    printf("FAIL: %s after a %s state: status %d\n", TWIP_TEST_NAMES[i], what[b], status);
                    ++failures;
                }
            }
        }
    }
    printf("%d controllers checked\n", TWIP_TEST_N);
    if (failures == 0) printf("all checks passed\n");
    return failures != 0;
}
