/* balancer_log.h: a log of the balancer's inputs and outputs, one row per balance_control call,
 * in the format `twip identify --log` reads (docs/identify.md):
 *   t,cmd_forward,cmd_turn,gyro,gyro_offset,count_l,count_r,battery_mv,pwm_l,pwm_r
 * (s, per cent, counts, counts, deg, deg, mV, per cent).  Written by twip export --api nxtosek.
 *
 * Use: in the balance task, right after balance_control, pass the same arguments and its PWM:
 *     balance_control(fwd, turn, gyro, offset, theta_l, theta_r, mv, &pwm_l, &pwm_r);
 *     balancer_log_record(fwd, turn, gyro, offset, theta_l, theta_r, mv, pwm_l, pwm_r);
 * and in a slower task (Bluetooth, a file, the display: the owner's part) empty the buffer:
 *     char line[BALANCER_LOG_LINE];
 *     balancer_log_row row;
 *     while (balancer_log_pop(&row)) { balancer_log_format(&row, line); send(line); }
 * Once at the start, send balancer_log_header().  The buffer is a ring of BALANCER_LOG_ROWS rows
 * (define it at compile time, default 256: 1 s at 4 ms, 24 bytes a row), one writer (the balance
 * task) and one reader (the sender), no lock, no heap, no stdio.  When it is full a row is not
 * written and balancer_log_lost() counts it; t counts every call (call number * EXEC_PERIOD), so
 * a lost row shows in the log as a gap, which twip identify refuses rather than fits. */
#ifndef BALANCER_LOG_H
#define BALANCER_LOG_H

#ifdef __cplusplus
extern "C" {
#endif

#ifndef BALANCER_LOG_ROWS
#define BALANCER_LOG_ROWS 256
#endif
#define BALANCER_LOG_LINE 128           /* bytes of one formatted line, its newline and NUL included */

typedef struct {
    unsigned long call;                 /* the call's number since balancer_log_reset (t = call * EXEC_PERIOD) */
    float cmd_forward, cmd_turn;        /* [-CMD_MAX, CMD_MAX] */
    float gyro, gyro_offset;            /* [count] */
    float count_l, count_r;             /* [deg] motor encoders, relative to the body */
    float battery;                      /* [mV] */
    signed char pwm_l, pwm_r;           /* [%] what balance_control returned */
} balancer_log_row;

void balancer_log_reset(void);
void balancer_log_record(float cmd_forward, float cmd_turn, float gyro, float gyro_offset, float theta_m_l,
                         float theta_m_r, float battery, signed char pwm_l, signed char pwm_r);
int balancer_log_pop(balancer_log_row *row);          /* 1 and the oldest row, or 0 when empty */
int balancer_log_count(void);                         /* rows waiting */
unsigned long balancer_log_lost(void);                /* rows not written (the buffer was full) */
const char *balancer_log_header(void);                /* the CSV header line, newline included */
int balancer_log_format(const balancer_log_row *row, char line[BALANCER_LOG_LINE]);   /* its length */

#ifdef __cplusplus
}
#endif

#endif
