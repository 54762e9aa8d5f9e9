/* measure.c: balance_control on a fixed sequence of readings, for twip export --report (not part
 * of the drop-in).  Prints one line per 50 calls "k,pwm_l,pwm_r,status" (the host and each
 * target must print the same), then, with a counter (TWIP_SP804: the versatilepb's SP804 timer;
 * TWIP_SYSTICK: the Cortex-M SysTick), "instructions_per_call,N" under QEMU -icount shift=0.
 * MEASURE_OFFSET and MEASURE_COUNTS_PER_DEG (-D) are the sensors' gyro offset and scale. */
#include <stdint.h>
#include <stdio.h>
#include "balancer.h"

#define CALLS 1000

#if defined(TWIP_SP804)
/* versatilepb timer 0 at 1 MHz: with -icount shift=0 one tick is 1000 instructions */
#define T_LOAD (*(volatile uint32_t *)0x101E2000u)
#define T_VAL (*(volatile uint32_t *)0x101E2004u)
#define T_CTRL (*(volatile uint32_t *)0x101E2008u)
#define PER_TICK 1000.0
static void counter_start(void) { T_LOAD = 0xFFFFFFFFu; T_CTRL = 0x82u; }
static uint32_t now(void) { return T_VAL; }
static uint32_t since(uint32_t t0) { return t0 - T_VAL; }
#elif defined(TWIP_SYSTICK)
/* mps2-an386 SysTick at 25 MHz: with -icount shift=0 one tick is 40 instructions */
#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define PER_TICK 40.0
static void counter_start(void) { SYST_RVR = 0xFFFFFFu; SYST_CVR = 0; SYST_CSR = 5; }
static uint32_t now(void) { return SYST_CVR; }
static uint32_t since(uint32_t t0) { return (t0 - SYST_CVR) & 0xFFFFFFu; }
#endif

#if defined(TWIP_SP804) || defined(TWIP_SYSTICK)
extern void initialise_monitor_handles(void);
#endif

/* a balancing-like sequence: the gyro swings +-20 deg/s around the offset, the wheels creep */
static void readings(long k, float *gyro, float *enc) {
    long phase = k % 100;
    float swing = (float)(phase < 50 ? phase - 25 : 75 - phase) * 0.8F;
    *gyro = MEASURE_OFFSET + swing * MEASURE_COUNTS_PER_DEG;
    *enc = (float)(k / 10) - (float)(phase / 20);
}

int main(void) {
    signed char l = 0, r = 0;
    float gyro, enc;
    long k;
#if defined(TWIP_SP804) || defined(TWIP_SYSTICK)
    volatile float sink = 0;
    uint32_t t0, empty, calls;
    initialise_monitor_handles();
#endif
    balance_init();
    for (k = 0; k < 2000; ++k) {
        readings(k, &gyro, &enc);
        balance_control(k < 1000 ? 0.0F : 50.0F, k < 1500 ? 0.0F : 30.0F, gyro, MEASURE_OFFSET, enc, enc + 1.0F,
                        8000.0F, &l, &r);
        if (k % 50 == 0) printf("%ld,%d,%d,%d\n", k, l, r, balance_status());
    }
#if defined(TWIP_SP804) || defined(TWIP_SYSTICK)
    counter_start();
    t0 = now();
    for (k = 0; k < CALLS; ++k) { readings(k, &gyro, &enc); sink = gyro; sink = enc; }
    empty = since(t0);
    balance_init();
    t0 = now();
    for (k = 0; k < CALLS; ++k) {
        readings(k, &gyro, &enc);
        balance_control(0.0F, 0.0F, gyro, MEASURE_OFFSET, enc, enc + 1.0F, 8000.0F, &l, &r);
    }
    calls = since(t0);
    (void)sink;
    printf("instructions_per_call,%.1f\n", (double)(calls - empty) * PER_TICK / CALLS);
#endif
    return 0;
}
