"""Integral sliding mode (Utkin-Shi) on the paper's surface, as SymPy expressions.

With the surface ``s = C x`` of (15) and ``K = (CB)^-1 C A``, ``M = (CB)^-1`` of (19):

- nominal part: ``u0 = -K x - M Lambda s``; alone it gives ``s_dot = -Lambda s`` on the design
  model, ``Lambda = diag(lambda_1, lambda_2)`` (the integral rates, 1/s);
- integral surface: ``sigma = s + z``, ``z_dot = Lambda s``, ``z(0) = -C x(0)``, so that
  ``sigma(0) = 0`` (no reaching phase) and, on the design model with a matched input
  disturbance ``d`` (``x_dot = A x + B (u + d)``), ``sigma_dot = CB (u - u0 + d)``;
- discontinuous part, with a linear term so that a constant ``d`` is absorbed by a finite
  ``sigma``: ``u1 = -M (H sigma + rho sigma/(|sigma| + delta))``, ``H = diag(eta_1, eta_2)``
  (the surface rates, 1/s), giving ``sigma_dot = -H sigma - rho sigma/(|sigma| + delta) + CB d``.

In steady state ``z_dot = 0`` forces ``s = C x = 0``; at an equilibrium of the plant every velocity
and ``theta_p`` are zero, so ``C x = 0`` means ``Xr = 0`` and ``delta = 0`` (for ``C_{1,Xr}`` and
``C_{2,delta}`` nonzero): a constant matched disturbance leaves no steady-state error in position,
angle or heading.  The closed loop on the design model has the four sliding poles of ``C`` and,
for each ``(s_i, z_i)`` pair, poles at ``-lambda_i`` and ``-eta_i`` (without the reaching law).  Sampled every ``dt``:
``z_next = z + dt Lambda s`` (forward Euler), with anti-windup by conditional integration
(:func:`derive.laws.law.conditional_integration`): the step is not taken while a motor is beyond
``u_max`` and the step would push it further, the direction being ``G = du/dz`` (SymPy's
derivative of ``u``: ``-M (H + rho diag(delta/(|sigma_i| + delta)^2))``).
"""

from __future__ import annotations

import sympy as sp

from .law import SURFACE_PARAMETERS, Law, LawParameter, conditional_integration
from .smc import switching

__all__ = ["control_law", "start", "LAW"]


def control_law(x, z, C, K, M, rates, surface_rates, rho, delta, dt, u_ff, u_max):
    """``(u, sigma, z_next)`` before saturation; ``rates`` is the 2x1 ``[lambda_1, lambda_2]``,
    ``surface_rates`` the 2x1 ``[eta_1, eta_2]``, ``u_ff`` the feed-forward and ``u_max`` the
    limit of the anti-windup."""
    Lam, H = sp.diag(*rates), sp.diag(*surface_rates)
    s = C * x                                                   # (15)
    sigma = s + z                                               # integral surface
    u0 = -K * x - M * Lam * s                                   # nominal: s_dot = -Lambda s
    u1 = -M * (H * sigma + rho * switching(sigma, delta))       # (22) plus a linear term
    u = u0 + u1
    return u, sigma, conditional_integration(u, u_ff, z, z + dt * Lam * s, u.jacobian(z), u_max)


def start(x, C):
    """``z(0) = -C x(0)``: the integral surface starts at zero."""
    return -C * x


LAW = Law(
    name="ismc", title="integral sliding mode",
    equation="s = C x, sigma = s + z, u = -K x - M Lambda s - M H sigma - M rho sigma/(|sigma| + delta), "
             "z_next = z + dt Lambda s unless a motor beyond u_max would be pushed further "
             "(conditional integration), z(0) = -C x(0)",
    parameters=SURFACE_PARAMETERS + (
        LawParameter("integral_rate", 2, 1, "1/s", "Lambda = diag(lambda_1, lambda_2), > 0"),
        LawParameter("surface_rate", 2, 1, "1/s", "H = diag(eta_1, eta_2), > 0"),
        LawParameter("reaching_gain", 1, 1, "sigma/s", "rho of the reaching law (22), >= 0"),
        LawParameter("boundary_layer", 1, 1, "sigma", "delta of the reaching law (22), > 0")),
    state=2, state_doc="z: the integral term of the surface, sigma units",
    law=lambda x, z, p, dt, u_ff, u_max: control_law(
        x, z, p["C"], p["K"], p["M"], p["integral_rate"], p["surface_rate"], p["reaching_gain"],
        p["boundary_layer"], dt, u_ff, u_max),
    start=lambda x, p: start(x, p["C"]), anti_windup=True)
