"""Linear state feedback: no control, LQR ``u = -K x``, and LQR with integral action (LQI).

- none: ``u = 0``.
- linear: ``u = -K x`` (the gain comes from the runtime's LQR design).
- lqi: ``u = -K x - K_i z`` with ``z = integral of [Xr, delta] dt`` (position and heading), the LQR
  of the design model augmented with ``z_dot = [Xr, delta]``; a constant matched disturbance is
  absorbed by ``z``, so ``Xr`` and ``delta`` return to zero (and ``theta_p`` with them, an
  equilibrium of the plant being upright and at rest).  Sampled every ``dt``:
  ``z_next = z + dt [Xr, delta]`` (forward Euler), ``z(0) = 0``, with anti-windup by conditional
  integration (:func:`derive.laws.law.conditional_integration`, ``G = du/dz = -K_i``): the step is not
  taken while a motor is beyond ``u_max`` and the step would push it further.
"""

from __future__ import annotations

import sympy as sp

from .law import Law, LawParameter, conditional_integration

__all__ = ["NONE", "LINEAR", "LQI", "lqi_law"]

_ZERO = sp.zeros(2, 1)


def lqi_law(x, z, K, Ki, dt, u_ff, u_max):
    """``(u, sigma, z_next)`` of the LQI before saturation; sigma is zero (no surface)."""
    u = -K * x - Ki * z
    return u, _ZERO, conditional_integration(u, u_ff, z, z + dt * sp.Matrix([x[0], x[4]]), -Ki, u_max)


NONE = Law(name="none", title="no control", equation="u = 0", parameters=(), state=0, state_doc="",
           law=lambda x, z, p, dt, u_ff, u_max: (_ZERO, _ZERO, None))

LINEAR = Law(name="linear", title="linear state feedback (LQR)", equation="u = -K x",
             parameters=(LawParameter("K", 2, 6, "V per state unit", "state-feedback gain"),),
             state=0, state_doc="", law=lambda x, z, p, dt, u_ff, u_max: (-p["K"] * x, _ZERO, None))

LQI = Law(name="lqi", title="LQR with integral action on position and heading",
          equation="u = -K x - K_i z, z_next = z + dt [Xr, delta] unless a motor beyond u_max would be "
                   "pushed further (conditional integration)",
          parameters=(LawParameter("K", 2, 6, "V per state unit", "state-feedback gain"),
                      LawParameter("Ki", 2, 2, "V/(m s), V/(rad s)", "gain on the integrals of Xr, delta")),
          state=2, state_doc="z: integrals of Xr [m s] and delta [rad s]",
          law=lambda x, z, p, dt, u_ff, u_max: lqi_law(x, z, p["K"], p["Ki"], dt, u_ff, u_max),
          anti_windup=True)
