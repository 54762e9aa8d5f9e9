/* balancer.h: a drop-in for nxtOSEK's balancer (EV3RT's ETrobocon ports use the same interface),
 * written by twip export --api nxtosek for robot ${robot}, controller ${controller},
 * sensors ${sensors}.  C and C++ callers (ecrobot++.mak, EV3RT's app.cpp) include it as is.
 *
 * Call balance_init() once, then balance_control() every EXEC_PERIOD s:
 *   cmd_forward  [-CMD_MAX, CMD_MAX]  forward command, CMD_MAX = K_THETADOT * ${wheel_radius} m/s
 *   cmd_turn     [-CMD_MAX, CMD_MAX]  turn command, +CMD_MAX = a right turn (K_PHIDOT)
 *   gyro         gyro reading [count], ${gyro_per_deg} count per deg/s, range [${gyro_min}, ${gyro_max}]
 *   gyro_offset  its reading at rest [count] (docs/firmware-owners.md: calibrating it)
 *   theta_m_l/r  motor encoder counts [deg] (the motor relative to the body)
 *   battery      battery voltage [mV]
 *   pwm_l/r      PWM [-100, 100] per cent of the battery
 * The tunables (K_THETADOT, K_PHIDOT, the law's constants) live in balancer_param.c; edit them
 * there and rebuild, no re-export.  K_THETADOT and K_PHIDOT are read on every call, the others by
 * balance_init().  Float only, no heap; balance_status() says what the last call saw. */
#ifndef BALANCER_H
#define BALANCER_H

#ifdef __cplusplus
extern "C" {
#endif

#define CMD_MAX 100.0F                  /* full-scale forward and turn command */
#define DEG2RAD 0.01745329238F          /* pi / 180 */
#define EXEC_PERIOD ${period_literal}           /* [s] call balance_control every EXEC_PERIOD */

/* balance_status() bits.  Those in BALANCE_PWM_ZERO gave PWM 0 on that call; GYRO_CLIPPED and
 * ENCODER_JUMP are notices (control went on); OFFSET_INVALID as its line says. */
#define BALANCE_OK 0
#define BALANCE_LAW_ERROR 7             /* 1-4: the law refused (TWIP_ERR_*: non-finite, range, ...) */
#define BALANCE_BATTERY_LOW 32          /* battery below what the PWM scale needs (e.g. 0 mV) */
#define BALANCE_SENSOR_NONFINITE 64     /* a reading or command is NaN or infinite: that call is skipped */
#define BALANCE_GYRO_CLIPPED 256        /* gyro at or beyond its range's end: used clipped, notice only */
#define BALANCE_OFFSET_INVALID 512      /* gyro_offset NaN or outside the gyro's range: ${offset_rule} */
#define BALANCE_ENCODER_JUMP 1024       /* an encoder moved more than a wheel can in one period: notice */
#define BALANCE_NOT_READY 2048          /* balancer_param.c holds numbers the law cannot run with */
#define BALANCE_PWM_ZERO (BALANCE_LAW_ERROR | BALANCE_BATTERY_LOW | BALANCE_SENSOR_NONFINITE | \
                          BALANCE_NOT_READY)

void balance_init(void);
void balance_control(float args_cmd_forward, float args_cmd_turn, float args_gyro, float args_gyro_offset,
                     float args_theta_m_l, float args_theta_m_r, float args_battery,
                     signed char *ret_pwm_l, signed char *ret_pwm_r);
int balance_status(void);

/* balancer_param.c (units there) */
extern float K_THETADOT;
extern float K_PHIDOT;
extern const float BATTERY_GAIN;
extern const float BATTERY_OFFSET;
${param_decls}

#ifdef __cplusplus
}
#endif

#endif
