/* balancer.c: nxtOSEK's balance_init / balance_control around the generated sensor-level step,
 * written by twip export --api nxtosek for robot ${robot}, controller ${controller} at ${period_ms} ms,
 * sensors ${sensors}.  ${design_note}
 * It uses ${law_text} (balance_control calls it itself, not through twip_f32_balancer_act: one
 * stack frame fewer), so a build with -ffunction-sections and --gc-sections (nxtOSEK's
 * tool_gcc.mak has both) links only that, ${algorithm_parts} and the soft-float helpers they use.
 *
 * A finite cmd_forward or cmd_turn beyond +-CMD_MAX is taken as +-CMD_MAX.
 *
 * What the faults do (docs/firmware-owners.md, "Status bits"):
 * - a gyro reading at or beyond [${gyro_min}, ${gyro_max}] counts is used clipped to that range and
 *   flagged BALANCE_GYRO_CLIPPED; control goes on (the pitch rate is then underestimated);
 * - a gyro_offset NaN or outside that range: BALANCE_OFFSET_INVALID, ${offset_rule};
 * - an encoder that moves more than ${encoder_jump} counts in one period (a counter reset with
 *   nxt_motor_set_count, a wrap, a glitch) is taken as not having moved in that period: the jump
 *   goes into a per-wheel bias, BALANCE_ENCODER_JUMP is flagged and control goes on; balance_init
 *   clears the bias;
 * - a NaN or infinite reading (the gyro's too: it is not clipped), a battery reading below the PWM scale, or a law's refusal: PWM 0
 *   for that call, the estimator's state kept, the next good call resumes. */
#include <math.h>
#include <string.h>
#include "balancer.h"
#include "twip_f32_balance.h"

#define BALANCE_USES_NXTOSEK ${uses_nxtosek}      /* 1: nxtOSEK's own algorithm (the nxtosek controller) */
#define BALANCE_GYRO_MIN ${gyro_min_literal}        /* [count] the gyro's range */
#define BALANCE_GYRO_MAX ${gyro_max_literal}
#define BALANCE_ENCODER_JUMP_COUNTS ${encoder_jump_literal}   /* [count] most an encoder moves in one period */
#define BALANCE_WHEEL_RADIUS ${wheel_radius_literal}   /* [m] */
/* [rad/s per %]: the yaw rate one per cent of differential PWM gives this robot (its planar
 * linear model at the nominal battery), so that K_PHIDOT keeps nxtOSEK's meaning */
#define BALANCE_TURN_RATE_PER_PERCENT ${turn_per_percent_literal}

/* the sensors, the estimator and the step; the gyro range and encoder jump are checked above
 * (the generated check sees them infinite) and BATTERY_GAIN / BATTERY_OFFSET come from
 * balancer_param.c */
static const twip_f32_balance_config config = {
${config_init}
};

/* kind, voltage limit, period; the constants come from balancer_param.c in balance_init */
static twip_f32_controller law = {
${controller_init}
};

static twip_f32_balancer balancer;
static float encoder_bias[2], encoder_last[2];
static int ready, encoder_started, status = BALANCE_NOT_READY;

void balance_init(void) {
${init_law}
    status = twip_f32_balancer_init_law(&balancer, &config, &law, ${law_fn});
    balancer.config.battery_gain = BATTERY_GAIN;
    balancer.config.battery_offset = BATTERY_OFFSET;
${init_config}
    ready = status == TWIP_OK;
    status = ready ? BALANCE_OK : BALANCE_NOT_READY | status;
    encoder_bias[0] = encoder_bias[1] = encoder_last[0] = encoder_last[1] = 0;
    encoder_started = 0;
}

/* a finite command within +-CMD_MAX (a larger one would stay in the commands' low-pass for
 * seconds); NaN or infinite is left for the check below to flag (PWM 0) */
static float clamp_command(float cmd) {
    if (!twip_f32_all_finite(&cmd, 1)) return cmd;
    return cmd > CMD_MAX ? CMD_MAX : (cmd < -CMD_MAX ? -CMD_MAX : cmd);
}

/* the encoder count continued across a jump (see the top of the file) */
static float encoder(int i, float count, int *flags) {
    float e = count + encoder_bias[i];
    float d = e - encoder_last[i];
    if (!twip_f32_all_finite(&e, 1)) return e;      /* NaN or infinite: the check below flags it */
    if (encoder_started && (d > BALANCE_ENCODER_JUMP_COUNTS || d < -BALANCE_ENCODER_JUMP_COUNTS)) {
        encoder_bias[i] -= d;
        e = encoder_last[i];
        *flags |= BALANCE_ENCODER_JUMP;
    }
    encoder_last[i] = e;
    return e;
}

/* One call's inputs and working values.  Static, not on the task's stack: balance_control is not
 * reentrant (its state is static, as nxtOSEK's is). */
static struct {
    float cmd_forward, cmd_turn, gyro, gyro_offset, theta_m[2], battery;
} in;
static twip_f32_sensors s;
static twip_f32_actuators a;
static float y[4], command[2], vbat;
static int flags;   /* this call's fault bits (BALANCE_*) */

/* balance_control's work before the estimate: the commands scaled, the faults handled and the
 * readings checked.  TWIP_OK: the estimate and the law run next; else status is set and the call
 * ends with PWM 0.  Not inlined, so that its frame is gone when balance_control calls the
 * estimator and the law: the deepest chain is balance_control, the law's entry and the law (the
 * nxtOSEK task's whole STACKSIZE is 512 B). */
#if defined(__GNUC__)
__attribute__((noinline))
#endif
static int prepare(void) {
    static twip_f32_commands c;
    int result;
    flags = 0;
    c.speed = clamp_command(in.cmd_forward) / CMD_MAX * K_THETADOT * BALANCE_WHEEL_RADIUS;
    c.turn_rate = -clamp_command(in.cmd_turn) / CMD_MAX * K_PHIDOT * BALANCE_TURN_RATE_PER_PERCENT;
    s.battery = in.battery;
    s.accel_pitch = 0.0F;
    s.encoder[0] = encoder(0, in.theta_m[0], &flags);
    s.encoder[1] = encoder(1, in.theta_m[1], &flags);
    encoder_started = 1;
    s.gyro = in.gyro;
    if (!twip_f32_all_finite(&in.gyro, 1)) {
        /* NaN or infinite: left as it is, for the check below to flag (PWM 0) */
    } else if (in.gyro <= BALANCE_GYRO_MIN) {
        s.gyro = BALANCE_GYRO_MIN;
        flags |= BALANCE_GYRO_CLIPPED;
    } else if (in.gyro >= BALANCE_GYRO_MAX) {
        s.gyro = BALANCE_GYRO_MAX;
        flags |= BALANCE_GYRO_CLIPPED;
    }
    if (!(in.gyro_offset > BALANCE_GYRO_MIN && in.gyro_offset < BALANCE_GYRO_MAX)) {
        flags |= BALANCE_OFFSET_INVALID;
        if (BALANCE_USES_NXTOSEK || !balancer.started) {    /* the offset is needed: wait for a valid one */
            status = flags;
            return BALANCE_OFFSET_INVALID;
        }
    } else if (BALANCE_USES_NXTOSEK || !balancer.started) {
        balancer.config.gyro_offset = in.gyro_offset;    /* the estimator's tracker starts from it */
    }
    result = twip_f32_balancer_check(&balancer, &s, &c, y, command, &vbat);
    status = flags | result;
    return result;
}

void balance_control(float args_cmd_forward, float args_cmd_turn, float args_gyro, float args_gyro_offset,
                     float args_theta_m_l, float args_theta_m_r, float args_battery,
                     signed char *ret_pwm_l, signed char *ret_pwm_r) {
    in.cmd_forward = args_cmd_forward;   /* first: no argument is kept across a call */
    in.cmd_turn = args_cmd_turn;
    in.gyro = args_gyro;
    in.gyro_offset = args_gyro_offset;
    in.theta_m[0] = args_theta_m_l;
    in.theta_m[1] = args_theta_m_r;
    in.battery = args_battery;
    *ret_pwm_l = *ret_pwm_r = 0;
    if (!ready) balance_init();
    if (!ready) return;
    if (prepare() != TWIP_OK) return;
#if BALANCE_USES_NXTOSEK
    {
        int result = twip_f32_balancer_nxtosek(&balancer, &s, command, vbat, &a);
        status = flags | result;
        if (result != TWIP_OK) return;
    }
#else
    twip_f32_balancer_estimate(&balancer, y);
    {   /* the law called here, not through twip_f32_balancer_act: one frame fewer on the stack */
        int result = ${law_fn}(&balancer.law, &balancer.law_state, balancer.x_hat,
                                   twip_f32_balancer_reference(&balancer, command), a.volts, 0);
        result = twip_f32_balancer_output(&balancer, result, vbat, &a);
        status = flags | result;
        if (result != TWIP_OK) return;
    }
#endif
    *ret_pwm_l = (signed char)a.pwm[0];
    *ret_pwm_r = (signed char)a.pwm[1];
}

int balance_status(void) { return status; }
