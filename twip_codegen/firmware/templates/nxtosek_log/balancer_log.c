/* balancer_log.c: the ring buffer and CSV formatter of balancer_log.h (no stdio, no heap, no float
 * formatting from the C library: the NXT's firmware has none). */
#include "balancer.h"
#include "balancer_log.h"

static balancer_log_row rows[BALANCER_LOG_ROWS];
static volatile unsigned int head, tail;          /* written by the recorder / by the reader only */
static volatile unsigned long calls, lost;

void balancer_log_reset(void) {
    head = tail = 0;
    calls = lost = 0;
}

void balancer_log_record(float cmd_forward, float cmd_turn, float gyro, float gyro_offset, float theta_m_l,
                         float theta_m_r, float battery, signed char pwm_l, signed char pwm_r) {
    unsigned int next = (head + 1) % BALANCER_LOG_ROWS;
    unsigned long call = calls++;
    balancer_log_row *row;
    if (next == tail) {                 /* full: the row is lost, t still counts it */
        ++lost;
        return;
    }
    row = &rows[head];
    row->call = call;
    row->cmd_forward = cmd_forward;
    row->cmd_turn = cmd_turn;
    row->gyro = gyro;
    row->gyro_offset = gyro_offset;
    row->count_l = theta_m_l;
    row->count_r = theta_m_r;
    row->battery = battery;
    row->pwm_l = pwm_l;
    row->pwm_r = pwm_r;
    head = next;                        /* published after the row is whole */
}

int balancer_log_pop(balancer_log_row *row) {
    if (tail == head) return 0;
    *row = rows[tail];
    tail = (tail + 1) % BALANCER_LOG_ROWS;
    return 1;
}

int balancer_log_count(void) { return (int)((head + BALANCER_LOG_ROWS - tail) % BALANCER_LOG_ROWS); }

unsigned long balancer_log_lost(void) { return lost; }

const char *balancer_log_header(void) {
    return "t,cmd_forward,cmd_turn,gyro,gyro_offset,count_l,count_r,battery_mv,pwm_l,pwm_r\n";
}

/* `value` rounded to `decimals` places, written at `out`; returns the characters written. */
static int put_fixed(char *out, float value, int decimals) {
    char digits[24];
    unsigned long scale = 1, whole, frac, v;
    int n = 0, k = 0, i;
    double x = value;
    for (i = 0; i < decimals; ++i) scale *= 10;
    if (!(x == x)) x = 0;               /* NaN: written as 0 (twip identify would refuse nan anyway) */
    if (x < 0) { out[n++] = '-'; x = -x; }
    if (x > 1e9) x = 1e9;
    v = (unsigned long)(x * (double)scale + 0.5);
    whole = v / scale;
    frac = v % scale;
    do { digits[k++] = (char)('0' + whole % 10); whole /= 10; } while (whole);
    while (k) out[n++] = digits[--k];
    if (decimals) {
        out[n++] = '.';
        for (i = decimals - 1; i >= 0; --i) { digits[i] = (char)('0' + frac % 10); frac /= 10; }
        for (i = 0; i < decimals; ++i) out[n++] = digits[i];
    }
    if (n == 2 && out[0] == '-' && out[1] == '0') { out[0] = '0'; n = 1; }   /* no "-0" */
    return n;
}

int balancer_log_format(const balancer_log_row *row, char line[BALANCER_LOG_LINE]) {
    /* t to the microsecond, like `twip simulate --log-out` (EXEC_PERIOD is a whole number of them) */
    double t = (double)row->call * (double)EXEC_PERIOD;
    unsigned long us = (unsigned long)(t * 1e6 + 0.5);
    int n = put_fixed(line, (float)(us / 1000000UL), 0);
    int i;
    unsigned long frac = us % 1000000UL;
    line[n++] = '.';
    for (i = 5; i >= 0; --i) { line[n + i] = (char)('0' + frac % 10); frac /= 10; }
    n += 6;
    line[n++] = ','; n += put_fixed(line + n, row->cmd_forward, 4);
    line[n++] = ','; n += put_fixed(line + n, row->cmd_turn, 4);
    line[n++] = ','; n += put_fixed(line + n, row->gyro, 3);
    line[n++] = ','; n += put_fixed(line + n, row->gyro_offset, 3);
    line[n++] = ','; n += put_fixed(line + n, row->count_l, 0);
    line[n++] = ','; n += put_fixed(line + n, row->count_r, 0);
    line[n++] = ','; n += put_fixed(line + n, row->battery, 0);
    line[n++] = ','; n += put_fixed(line + n, (float)row->pwm_l, 0);
    line[n++] = ','; n += put_fixed(line + n, (float)row->pwm_r, 0);
    line[n++] = '\n';
    line[n] = '\0';
    return n;
}
