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
(``twip_codegen/sensors.py``), as it does the laws' gains.  The estimator state is
``z = [psi, b, b_dot, f_L, f_R]``.  ``twip_balance.c`` (from ``templates/twip_balance.c.j2``) wraps
it with the sensor checks, the control law and the battery compensation.
"""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import sympy as sp

__all__ = ["ESTIMATOR_STATE", "ESTIMATOR_INPUTS", "ESTIMATOR_GAINS", "estimator_step", "functions",
           "generate", "lanes_c"]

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


def _symbols():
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


def functions(prefix: str, to_casadi) -> list:
    """CasADi ``<prefix>estimator_step(z, y, g, dt) -> (z_next, x_hat)`` and
    ``<prefix>estimator_start(y, g, offset) -> z0``, translated node by node from SymPy."""
    zs, ys, gs, dts = _symbols()
    off = sp.Symbol("offset0", real=True)
    z, y, g = ca.SX.sym("z", 5), ca.SX.sym("y", 4), ca.SX.sym("g", 7)
    dt, offset = ca.SX.sym("dt"), ca.SX.sym("offset")
    mapping = {s: z[i] for i, s in enumerate(zs)}
    mapping.update({s: y[i] for i, s in enumerate(ys)})
    mapping.update({s: g[i] for i, s in enumerate(gs)})
    mapping[dts], mapping[off] = dt, offset
    cache: dict = {}
    z_next, x_hat = estimator_step(zs, ys, gs, dts)
    tr = lambda m: ca.vertcat(*[to_casadi(e, mapping, cache) for e in m])  # noqa: E731
    step = ca.Function(prefix + "estimator_step", [z, y, g, dt], [tr(z_next), tr(x_hat)],
                       ["z", "y", "g", "dt"], ["z_next", "x_hat"])
    start = ca.Function(prefix + "estimator_start", [y, g, offset], [tr(estimator_start(ys, gs, off))],
                        ["y", "g", "offset"], ["z0"])
    return [step, start]


def generate(c_dir: Path, env, header, real: str, prefix: str) -> None:
    """Write ``<prefix>_est_cas.{c,h}`` (CasADi) and ``<prefix>_balance.{c,h}`` (the sensor-level
    step, ``templates/twip_balance.*.j2``) for one precision."""
    from .codegen import CFunction, generate_c, to_casadi
    cas = prefix + "_est_cas"
    fs = [CFunction(f, f.name(), {}) for f in functions(cas + "_", to_casadi)]
    generate_c(fs, c_dir, cas, real, header(f"{cas}: CasADi functions of the estimator, {real} precision.",
                                            "derive/estimator.py (SymPy -> CasADi)"))
    for template, suffix in (("twip_balance.h.j2", ".h"), ("twip_balance.c.j2", ".c")):
        text = env.get_template(template).render(real=real, prefix=prefix, cas=cas,
                                                 sfx="f" if real == "float" else "",
                                                 guard=prefix.upper() + "_BALANCE_H")
        (c_dir / (prefix + "_balance" + suffix)).write_text(
            header(f"{prefix}_balance{suffix}: sensor-level control, {real} precision.",
                   f"derive/templates/{template}") + text)


def lanes_c() -> str:
    """``twip_est_lanes.c``: ``twip_estimator_step_lanes``, the double estimator step over lanes
    (structure of arrays, :func:`derive.codegen.lane_kernel`), for the runtime's sensor-level lane
    loop.

    The kernel is ``twip_est_cas_estimator_step`` with its two outputs stacked: for lane ``k`` of
    ``n`` (row length ``ld``) it reads ``z[j * ld + k]`` (5), ``y`` (4), ``g`` (7) and the period
    ``dt[k]`` (s, one per lane), and writes ``out[j * ld + k]``: ``z_next`` (rows 0-4), then
    ``x_hat`` (rows 5-10, eq. 13 order).  It is the same CasADi expression graph as the scalar
    step, so each lane makes the scalar step's IEEE operations and equals it bit for bit (with
    ``-ffp-contract=off``, as the runtime is compiled).
    """
    from .codegen import lane_kernel, to_casadi
    (step, _start) = functions("twip_est_cas_", to_casadi)
    z, y, g, dt = ca.SX.sym("z", 5), ca.SX.sym("y", 4), ca.SX.sym("g", 7), ca.SX.sym("dt")
    z_next, x_hat = step(z, y, g, dt)
    stacked = ca.Function("twip_est_cas_estimator_step_stacked", [z, y, g, dt], [ca.vertcat(z_next, x_hat)])
    # the period's input is not named "dt", so that lane_kernel reads it per lane (dt_lanes[k])
    return ("/* The estimator step of twip_est_cas.c over lanes; the same derived estimator.\n"
            " * Compiled with the runtime (-ffp-contract=off): each lane equals\n"
            " * twip_est_cas_estimator_step bit for bit. */\n\n"
            "#if defined(__GNUC__)\n#pragma GCC diagnostic ignored \"-Wunknown-pragmas\"\n#endif\n\n"
            "void twip_estimator_step_lanes(int n, int ld, const double *z, const double *y, const double *g,\n"
            "                               const double *dt_lanes, double *out);\n\n"
            + lane_kernel(stacked, "twip_estimator_step_lanes", ["z", "y", "g", "dt_lanes"], "out",
                          ["z", "y", "g", "dt_lanes"]))
