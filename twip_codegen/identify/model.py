"""The ``physics`` model as a CasADi expression with the robot parameters symbolic, for identification.

``generated/`` ships the derived dynamics as compiled C (``twip_cas_dynamics``, parameters as an
input) but no CasADi-loadable expression: ``casadi.external`` cannot differentiate that C with
respect to the parameters (no ``jac_`` functions are generated for it, and finite differences in
an NLP of thousands of shooting nodes are too slow and too inexact).  So the expression is built
here from what ``generated/MODEL.md`` prints for the model ``physics`` (eq. 12 in the form
``M(theta_p) q_ddot = b(x, u)``, zero disturbance), and ``tests/test_identify_model.py`` checks it
against the compiled generated dynamics at random states, inputs and robots (one source of truth:
the derivation; this is its transcription, tested).

State ``x = [Xr (m), Xr_dot (m/s), theta_p (rad), theta_p_dot (rad/s), delta (rad), delta_dot
(rad/s)]`` (eq. 13), input ``u = [V_L, V_R]`` (V), parameters ``p`` in the order of the manifest
(``Robot.vector()``).
"""

from __future__ import annotations

import casadi as ca

from ..model.generated import parameter_specs

__all__ = ["physics_rhs", "rk4_step", "encoder_angles", "parameter_index"]


def parameter_index() -> dict:
    """Parameter key -> its index in ``p`` (the generated order)."""
    return {s["key"]: i for i, s in enumerate(parameter_specs())}


def _named(p) -> dict:
    idx = parameter_index()
    return {key: p[i] for key, i in idx.items()}


def physics_rhs(x, u, p):
    """``x_dot`` of the ``physics`` model (eq. 12 with ``d = 0``), a CasADi expression.

    Parameters
    ----------
    x : casadi SX/MX (6,)
    u : casadi SX/MX (2,), motor voltages ``[V_L, V_R]``, V
    p : casadi SX/MX (n_parameters,), the robot's parameters in SI units

    Returns
    -------
    casadi expression (6,)
    """
    q = _named(p)
    g, Mp, Jp, Jpd = q["gravity"], q["body_mass"], q["body_pitch_inertia"], q["body_yaw_inertia"]
    l = q["com_distance"]  # noqa: E741 (the paper's symbol, as in derive/)
    Mw, Jw, r, D = q["wheel_mass"], q["wheel_inertia"], q["wheel_radius"], q["track_width"]
    Km, Ke, R, n = q["torque_constant"], q["back_emf_constant"], q["armature_resistance"], q["gear_ratio"]
    Jm, fm, fw = q["rotor_inertia"], q["motor_friction"], q["floor_friction"]
    xd, th, thd, dd = x[1], x[2], x[3], x[5]
    VL, VR = u[0], u[1]
    s, c = ca.sin(th), ca.cos(th)
    Jmn = Jm * n**2
    KK = Ke * Km * n**2
    # M(theta_p) of eq. (12), the [Xr, theta_p] block and the yaw entry
    m11 = (2 * Jmn + 2 * Jw + Mp * r**2 + 2 * Mw * r**2) / r**2
    m12 = (-2 * Jmn + Mp * l * r * c) / r
    m22 = 2 * Jmn + Jp + Mp * l**2
    m33 = (D**2 * Jmn + D**2 * Jw + D**2 * Mw * r**2 + 2 * Jpd * r**2) / (2 * r**2)
    b1 = (-2 * KK * xd + 2 * KK * r * thd + Km * (VL + VR) * n * r + Mp * R * l * r**2 * thd**2 * s
          - 2 * R * xd * fm - 2 * R * xd * fw + 2 * R * fm * r * thd) / (R * r**2)
    b2 = (2 * KK * xd - 2 * KK * r * thd - Km * (VL + VR) * n * r + Mp * R * g * l * r * s
          + 2 * R * xd * fm - 2 * R * fm * r * thd) / (R * r)
    b3 = -D * (D * KK * dd + D * R * dd * fm + D * R * dd * fw + Km * VL * n * r - Km * VR * n * r) / (2 * R * r**2)
    det = m11 * m22 - m12**2
    xdd = (m22 * b1 - m12 * b2) / det
    thdd = (m11 * b2 - m12 * b1) / det
    ddd = b3 / m33
    return ca.vertcat(xd, xdd, thd, thdd, dd, ddd)


def rk4_step(x, u, p, h, substeps: int = 1):
    """The state after ``h`` s of constant ``u``: ``substeps`` classical RK4 steps (the scheme of
    the toolkit's simulations), a CasADi expression."""
    step = h / substeps
    for _ in range(substeps):
        k1 = physics_rhs(x, u, p)
        k2 = physics_rhs(x + step / 2 * k1, u, p)
        k3 = physics_rhs(x + step / 2 * k2, u, p)
        k4 = physics_rhs(x + step * k3, u, p)
        x = x + step / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def encoder_angles(x, p):
    """The motors' angles relative to the body, rad, ``[left, right]``: what the encoders count
    (``twip_rt_read_sensors``: ``(Xr -+ D/2 delta) / r - theta_p``)."""
    q = _named(p)
    r, D = q["wheel_radius"], q["track_width"]
    return ca.vertcat((x[0] - D / 2 * x[4]) / r - x[2], (x[0] + D / 2 * x[4]) / r - x[2])
