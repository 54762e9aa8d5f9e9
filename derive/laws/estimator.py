"""The state estimator of sensor-level control, as SymPy expressions, and its generated C.

A robot measures no state: a rate gyro (raw counts with a drifting offset), two motor encoders
(whole counts of each motor *relative to the body*), a battery voltage, optionally an
accelerometer.  One estimator step, every control period ``dt``, turns a reading into the state
``x_hat = [Xr, Xr_dot, theta_p, theta_p_dot, delta, delta_dot]`` (eq. 13):

- pitch rate ``w = (gyro - b) / K_g`` (``K_g`` counts per rad/s, ``b`` the offset estimate);
- pitch ``psi_next = psi + dt w + dt k_a (psi_acc - psi)``: the integrated rate, with a
  complementary correction of crossover ``k_a`` (1/s) towards an accelerometer's pitch when the
  robot declares one (``k_a = 0`` otherwise);
- the offset tracker, a second-order (type 2) loop of natural frequency ``w_b`` and damping 1 on
  the raw reading, ``e = gyro - b``, ``b_next = b + dt (b_dot + 2 w_b e)``,
  ``b_dot_next = b_dot + dt w_b^2 e``: it follows a constant offset and a ramp (drift) with no
  steady error, because the pitch rate averages to zero while the robot balances;
- wheel angles ``theta_j = enc_j / K_e + psi_next`` (``K_e`` counts per rad; the encoder turns
  with the body);
- wheel speeds by a filtered difference: ``f_next = f + a (theta - f)`` (a first-order low-pass
  of pole ``1 - a``), ``theta_dot = (f_next - f) / dt``;
- ``Xr = r (theta_L + theta_R) / 2``, ``delta = r (theta_R - theta_L) / D`` (``delta > 0``
  counter-clockwise: right wheel ahead), and their rates from the filtered speeds.

The gains (``a``, ``w_b``, ``k_a``) are inputs: the runtime designs them per robot and rate
(``twip_codegen/sim/estimator.py``), as it does the laws' gains.  The estimator state is
``z = [psi, b, b_dot, f_L, f_R]``.  Its C (CasADi) and ``twip_balance.c`` (from
``templates/twip_balance.c.j2``), which wraps it with the sensor checks, the control law and the
battery compensation, are written by :mod:`derive.codegen.estimator`.
"""

from __future__ import annotations

import sympy as sp

__all__ = ["ESTIMATOR_STATE", "ESTIMATOR_INPUTS", "ESTIMATOR_GAINS", "estimator_symbols", "estimator_step",
           "estimator_start"]

#: estimator state z, in order, with units
ESTIMATOR_STATE = (("psi", "rad"), ("gyro_offset", "count"), ("gyro_offset_rate", "count/s"),
                   ("wheel_filter_l", "rad"), ("wheel_filter_r", "rad"))
#: one reading y, in order
ESTIMATOR_INPUTS = (("gyro", "count"), ("encoder_l", "count"), ("encoder_r", "count"),
                    ("accel_pitch", "rad"))
#: the estimator's design numbers g, in order
ESTIMATOR_GAINS = (("gyro_scale", "count/(rad/s)"), ("encoder_scale", "count/rad"),
                   ("wheel_radius", "m"), ("track_width", "m"), ("speed_alpha", "1"),
                   ("offset_wn", "rad/s"), ("accel_gain", "1/s"))


def estimator_symbols():
    """The SymPy symbols of one step: ``(z, y, g, dt)``, the state (5), the reading (4), the gains
    (7) in the orders of :data:`ESTIMATOR_STATE`, :data:`ESTIMATOR_INPUTS`, :data:`ESTIMATOR_GAINS`,
    and the period."""
    z = sp.symbols("psi b b_dot f_L f_R", real=True)
    y = sp.symbols("gyro enc_L enc_R psi_acc", real=True)
    g = sp.symbols("K_g K_e r_w D_w a_v w_b k_a", real=True)
    return z, y, g, sp.Symbol("dt_est", positive=True)


def estimator_step(z, y, g, dt):
    """One estimator step.

    Parameters
    ----------
    z : sequence of 5 SymPy expressions
        ``[psi (rad), b (count), b_dot (count/s), f_L (rad), f_R (rad)]``.
    y : sequence of 4
        ``[gyro (count), enc_L (count), enc_R (count), psi_acc (rad)]``.
    g : sequence of 7
        ``[K_g, K_e, r, D, a, w_b, k_a]`` (see :data:`ESTIMATOR_GAINS`).
    dt : SymPy expression
        Control period, s.

    Returns
    -------
    z_next : sympy.Matrix (5, 1)
    x_hat : sympy.Matrix (6, 1)
        The estimated state, eq. (13) order.
    """
    psi, b, b_dot, f_l, f_r = z
    gyro, enc_l, enc_r, psi_acc = y
    k_g, k_e, r, d, a, w_b, k_a = g
    rate = (gyro - b) / k_g
    psi_next = psi + dt * rate + dt * k_a * (psi_acc - psi)
    e = gyro - b
    b_next = b + dt * (b_dot + 2 * w_b * e)
    b_dot_next = b_dot + dt * w_b**2 * e
    th_l = enc_l / k_e + psi_next
    th_r = enc_r / k_e + psi_next
    fl_next = f_l + a * (th_l - f_l)
    fr_next = f_r + a * (th_r - f_r)
    w_l = (fl_next - f_l) / dt
    w_r = (fr_next - f_r) / dt
    x_hat = sp.Matrix([r * (th_l + th_r) / 2, r * (w_l + w_r) / 2, psi_next, rate,
                       r * (th_r - th_l) / d, r * (w_r - w_l) / d])
    return sp.Matrix([psi_next, b_next, b_dot_next, fl_next, fr_next]), x_hat


def estimator_start(y, g, offset):
    """The estimator state at the first reading after a reset: pitch zero (the robot starts
    upright and at rest; the accelerometer's pitch when one is declared, passed as ``psi_acc``), the offset the
    calibration gives, no drift, the filters at the first wheel angles (no speed step)."""
    gyro, enc_l, enc_r, psi_acc = y
    k_g, k_e, r, d, a, w_b, k_a = g
    psi0 = psi_acc          # the wrapper passes 0 when the robot has no accelerometer
    return sp.Matrix([psi0, offset, 0, enc_l / k_e + psi0, enc_r / k_e + psi0])
