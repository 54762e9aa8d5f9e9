/* twip_config.h: the robot and controller of this bundle, folded into const structs.
 * Written by `twip export` for robot "$robot", controller "$controller" (kind $kind, surface
 * "$surface"), $precision precision.
 *
 * State  x[6] = { Xr [m], Xr_dot [m/s], theta_p [rad], theta_p_dot [rad/s], delta [rad], delta_dot [rad/s] }
 * Input  u[2] = { V_L [V], V_R [V] }
 * Rate   $rate Hz (dt = $dt s): call TWIP_CONTROL(&TWIP_CONTROLLER, &state, x, u, sigma) once per
 *        period, after ${api}_reset(&state) (or a zero-initialised state).
 */
#ifndef TWIP_CONFIG_H
#define TWIP_CONFIG_H

#include "$api.h"

typedef $real twip_real;
#define TWIP_RATE_HZ $rate
#define TWIP_DT (($real)$dt_literal)
#define TWIP_N_STEPS $n_steps          /* $t_end s */
#define TWIP_PRINT_EVERY $print_every   /* one CSV row every 10 ms */

/* Robot parameters [SI units], in the order of ${api}_params. */
static const ${api}_params TWIP_ROBOT = {
$robot_init
};

/* The controller, designed on the host for the robot's linear model (kind $kind).  TWIP_CONTROL
 * evaluates only this kind's law, so the firmware links only that law. */
#define TWIP_CONTROL ${api}_${kind}_control
static const ${api}_controller TWIP_CONTROLLER = {
$controller_init
};

static const twip_real TWIP_X0[6] = { $x0_init };

#endif /* TWIP_CONFIG_H */
