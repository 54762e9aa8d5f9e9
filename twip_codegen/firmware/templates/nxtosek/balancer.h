/* balancer.h: a drop-in for nxtOSEK's balancer (ETrobocon EV3 ports use the same interface),
 * written by twip export --api nxtosek for robot ${robot}, controller ${controller}.
 *
 * Call balance_init() once, then balance_control() every ${period_ms} ms:
 *   cmd_forward  [-100, 100]  forward speed command, 100 = ${speed_gain} m/s
 *   cmd_turn     [-100, 100]  turn command, +100 = a right turn of ${turn_gain} rad/s
 *   gyro         raw gyro reading [count], about ${gyro_per_deg} count per deg/s
 *   gyro_offset  its reading at rest [count]
 *   theta_m_l/r  motor encoder counts [deg] (the motor relative to the body)
 *   battery      battery voltage [mV]
 *   pwm_l/r      PWM [-100, 100] per cent of the battery
 * Float only, no heap, no libm calls beyond sinf/cosf/sqrtf.  balance_status() tells why a PWM
 * is 0 (TWIP_BAL_* bits of twip_f32_balance.h: gyro saturated, encoder jump, battery low, ...). */
#ifndef BALANCER_H
#define BALANCER_H

void balance_init(void);
void balance_control(float args_cmd_forward, float args_cmd_turn, float args_gyro, float args_gyro_offset,
                     float args_theta_m_l, float args_theta_m_r, float args_battery,
                     signed char *ret_pwm_l, signed char *ret_pwm_r);
int balance_status(void);

#endif
