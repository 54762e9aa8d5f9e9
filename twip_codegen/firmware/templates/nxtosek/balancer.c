/* balancer.c: nxtOSEK's balance_init / balance_control around twip_f32_balancer_step, written by
 * twip export --api nxtosek for robot ${robot}, controller ${controller} at ${period_ms} ms.
 * ${design_note} */
#include "balancer.h"
#include "twip_f32_balance.h"

#define BALANCE_SPEED_GAIN ${speed_gain_literal}   /* [m/s] at cmd_forward = 100 */
#define BALANCE_TURN_GAIN ${turn_gain_literal}    /* [rad/s] at cmd_turn = 100 (a right turn) */

static const twip_f32_balance_config config = {
${config_init}
};

static const twip_f32_controller law = {
${controller_init}
};

static twip_f32_balancer balancer;
static int ready, status;

void balance_init(void) {
    status = twip_f32_balancer_init(&balancer, &config, &law);
    ready = status == TWIP_OK;
}

void balance_control(float args_cmd_forward, float args_cmd_turn, float args_gyro, float args_gyro_offset,
                     float args_theta_m_l, float args_theta_m_r, float args_battery,
                     signed char *ret_pwm_l, signed char *ret_pwm_r) {
    twip_f32_sensors s;
    twip_f32_commands c;
    twip_f32_actuators a;
    if (!ready) balance_init();
    if (!ready) {
        *ret_pwm_l = *ret_pwm_r = 0;
        return;
    }
    /* nxtOSEK's own algorithm reads the offset every call; the estimator starts its tracker
     * from the offset of the first call after balance_init */
    if (config.algorithm == TWIP_BAL_NXTOSEK || !balancer.started) balancer.config.gyro_offset = args_gyro_offset;
    s.gyro = args_gyro;
    s.encoder[0] = args_theta_m_l;
    s.encoder[1] = args_theta_m_r;
    s.battery = args_battery;
    s.accel_pitch = 0.0f;
    c.speed = args_cmd_forward / 100.0f * BALANCE_SPEED_GAIN;
    c.turn_rate = -args_cmd_turn / 100.0f * BALANCE_TURN_GAIN;
    status = twip_f32_balancer_step(&balancer, &s, &c, &a);
    *ret_pwm_l = (signed char)a.pwm[0];
    *ret_pwm_r = (signed char)a.pwm[1];
}

int balance_status(void) { return status; }
