/* main.c: the controller in closed loop against the plant model, on the target.
 * Prints "t,Xr,Xr_dot,theta_p,theta_p_dot,delta,delta_dot,V_L,V_R" then one row every 10 ms.
 * Exit status: 0 done, 3 the robot fell (|theta_p| >= pi/2), 4 the controller met a non-finite state.
 * The plant's parameter-only work is done once, before the loop (${plant_prepare}); each period
 * then takes one ${plant_step}.
 * Built with -DTWIP_MEASURE it instead prints the instructions per controller call and per RK4
 * step, counted with SysTick on the processor clock (run QEMU with -icount shift=0, where
 * SysTick advances once every TWIP_INSTR_PER_TICK instructions). */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include "twip_config.h"

extern void initialise_monitor_handles(void);

static void print_row(long k, const twip_real x[6], const twip_real u[2]) {
    printf("$row_format\n", (double)k * (double)TWIP_DT, (double)x[0], (double)x[1], (double)x[2],
           (double)x[3], (double)x[4], (double)x[5], (double)u[0], (double)u[1]);
}

#ifdef TWIP_MEASURE
#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define TWIP_CALLS 1000
#define TWIP_INSTR_PER_TICK 40   /* mps2-an386 SysTick at 25 MHz, icount shift=0: 1 ns per instruction */

static uint32_t elapsed(uint32_t start) { return (start - SYST_CVR) & 0xFFFFFFu; }

static int measure(const ${plant_prepared} *q) {
    twip_real x[6], u[2], sigma[2], next[6], d[3] = {0, 0, 0};
    ${api}_controller_state state;
    volatile twip_real sink = 0;
    uint32_t start, empty, ctrl, step;
    int i;
    memcpy(x, TWIP_X0, sizeof x);
    ${api}_reset(&state);
    SYST_RVR = 0xFFFFFFu; SYST_CVR = 0; SYST_CSR = 5;   /* processor clock, enabled */
    start = SYST_CVR;
    for (i = 0; i < TWIP_CALLS; ++i) { x[0] = (twip_real)i; sink += x[0]; }
    empty = elapsed(start);
    start = SYST_CVR;
    for (i = 0; i < TWIP_CALLS; ++i) { x[0] = (twip_real)i; TWIP_CONTROL(&TWIP_CONTROLLER, &state, x, u, sigma); sink += u[0]; }
    ctrl = elapsed(start);
    memcpy(x, TWIP_X0, sizeof x);
    u[0] = 0; u[1] = 0;
    start = SYST_CVR;
    for (i = 0; i < TWIP_CALLS; ++i) { x[0] = (twip_real)i; ${plant_step}(q, x, u, d, TWIP_DT, next); sink += next[0]; }
    step = elapsed(start);
    (void)sink;
    printf("instructions_per_controller_call,%.1f\n", (double)(ctrl - empty) * TWIP_INSTR_PER_TICK / TWIP_CALLS);
    printf("instructions_per_rk4_step,%.1f\n", (double)(step - empty) * TWIP_INSTR_PER_TICK / TWIP_CALLS);
    return 0;
}
#endif

int main(void) {
    twip_real x[6], next[6], u[2], sigma[2];
    const twip_real d[3] = {0, 0, 0};
    ${api}_controller_state state;
    ${plant_prepared} q;
    long k;
    initialise_monitor_handles();
    ${plant_prepare}(&TWIP_ROBOT, &q);
#ifdef TWIP_MEASURE
    return measure(&q);
#endif
    memcpy(x, TWIP_X0, sizeof x);
    ${api}_reset(&state);
    printf("t,Xr,Xr_dot,theta_p,theta_p_dot,delta,delta_dot,V_L,V_R\n");
    for (k = 0;; ++k) {
        int status = TWIP_CONTROL(&TWIP_CONTROLLER, &state, x, u, sigma);
        if (status != TWIP_OK) return 4;
        if (k < TWIP_N_STEPS) ${plant_step}(&q, x, u, d, TWIP_DT, next);
        if (k % TWIP_PRINT_EVERY == 0) print_row(k, x, u);
        if (k == TWIP_N_STEPS) break;
        memcpy(x, next, sizeof x);
        if (!(fabs((double)x[2]) < 1.57079632679489661923)) {
            printf("# fell at t = %.6f s\n", (double)(k + 1) * (double)TWIP_DT);
            return 3;
        }
    }
    return 0;
}
