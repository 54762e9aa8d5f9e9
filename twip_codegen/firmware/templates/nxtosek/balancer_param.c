/* balancer_param.c: the tunables of balancer.c, as nxtOSEK's balancer_param.c holds its gains;
 * written by twip export --api nxtosek for robot ${robot}, controller ${controller}, from the
 * designed numbers.  Edit them here and rebuild: no re-export.  K_THETADOT and K_PHIDOT are read
 * on every balance_control call; the others by balance_init(), so call it again after changing
 * them at run time.  Numbers the law cannot use (NaN, ...) give PWM 0 and BALANCE_LAW_ERROR bits.
 * An nxtOSEK balancer_param.c of your own holds K_F, K_I, A_D, A_R: ${own_param_note} */
#include "balancer.h"

float K_THETADOT = ${k_thetadot_literal};   /* [rad/s] wheel speed at cmd_forward = CMD_MAX (${speed_gain} m/s) */
float K_PHIDOT = ${k_phidot_literal};       /* [%] differential PWM at cmd_turn = CMD_MAX (${turn_gain} rad/s here) */
const float BATTERY_GAIN = ${battery_gain_literal};    /* [V/mV] PWM scale: BATTERY_GAIN * mV - BATTERY_OFFSET volts = 100 % */
const float BATTERY_OFFSET = ${battery_offset_literal};  /* [V] */

${param_defs}
