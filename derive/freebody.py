"""The free-body equations (1)-(11) of the paper: two wheels and the chassis.

Each body is one function returning SymPy equations in which the reaction forces between the
bodies are unknown symbols.  Sign conventions (``../shared/paper/NOTES.md``): ``x`` forward,
``theta_p`` positive leaning forward, wheel angles positive rolling forward (the same rotational
sense as ``theta_p``), ``delta`` positive counter-clockwise seen from above (right wheel ahead).

Forces
------
``H_i``   horizontal force of wheel ``i`` on the chassis (the chassis feels ``+H_i``, the wheel ``-H_i``)
``H_Ti``  horizontal traction force of the floor on wheel ``i``
``N``     total vertical force of the wheels on the chassis (``V_L + V_R``; eqs. (9), (10) only
          need the sum; eq. (2) only fixes the floor's normal force and is not needed for the motion)
``C_i``   drivetrain torque on wheel ``i``; the chassis feels ``-C_i`` (the motor sits in it)
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import sympy as sp

from .assumptions import Assumptions
from .symbols import PARAMETER_SYMBOLS as P
from .symbols import omega, t

__all__ = ["Coordinates", "coordinates", "drivetrain_torque", "wheel_equations",
           "chassis_equations", "REACTIONS", "equation"]

g, Mp, Jp, Jpd, l = (P[k] for k in ("gravity", "body_mass", "body_pitch_inertia",
                                     "body_yaw_inertia", "com_distance"))
Mw, Jw, r, D = (P[k] for k in ("wheel_mass", "wheel_inertia", "wheel_radius", "track_width"))
Km, Ke, R, n, Jm, fm, fw = (P[k] for k in ("torque_constant", "back_emf_constant",
                                            "armature_resistance", "gear_ratio", "rotor_inertia",
                                            "motor_friction", "floor_friction"))

Xr = sp.Function("X_r", real=True)(t)
theta_p = sp.Function("theta_p", real=True)(t)
delta = sp.Function("delta", real=True)(t)

H_L, H_R, H_TL, H_TR, N = sp.symbols("H_L H_R H_TL H_TR N", real=True)
REACTIONS = (H_L, H_R, H_TL, H_TR, N)

V_L, V_R = sp.symbols("V_L V_R", real=True)
F_L, F_R, F_p = sp.symbols("F_L F_R F_p", real=True)

# Models without drivetrain losses: direct drive, no rotor inertia, no friction.
NO_LOSSES = {n: 1, Jm: 0, fm: 0, fw: 0}


@dataclass(frozen=True)
class Coordinates:
    """Positions of the bodies as functions of time under a set of assumptions.

    Attributes
    ----------
    x_L, x_R : sympy.Expr
        Wheel centre positions, m (eq. 4 links them to the wheel angles ``x/r``).
    x_p, y_p : sympy.Expr
        Chassis centre of mass, m (eqs. 5, 6).
    """

    x_L: sp.Expr
    x_R: sp.Expr
    x_p: sp.Expr
    y_p: sp.Expr


def coordinates(model: Assumptions) -> Coordinates:
    """Wheel and chassis positions in the state of eq. (13)."""
    if model.wheel_coupling == "independent":
        x_L, x_R = Xr - D * delta / 2, Xr + D * delta / 2   # eq. (7): delta = (x_R - x_L)/D
    elif model.wheel_coupling == "omega":
        x_L, x_R = omega * Xr, Xr                           # the paper's x_L = omega x_R
    else:
        raise ValueError(f"unknown wheel coupling {model.wheel_coupling!r}")
    # The chassis hangs from the axle at Xr (the mean of the wheels, or the right wheel in the
    # omega form, where that is what makes the paper's beta come out).
    return Coordinates(x_L, x_R, Xr + l * sp.sin(theta_p), l * sp.cos(theta_p))


def drivetrain_torque(model: Assumptions, voltage: sp.Symbol, wheel_angle: sp.Expr) -> sp.Expr:
    """Torque on a wheel from its motor (inductance neglected), N m.

    ``C = n Km/R (V - n Ke w_emf) - fm w_rel - n^2 Jm dw_rel/dt`` with ``w_rel`` the wheel's speed
    relative to the chassis and ``w_emf`` either ``w_rel`` or the wheel's absolute speed.
    """
    w_rel = sp.diff(wheel_angle - theta_p, t)
    w_emf = sp.diff(wheel_angle, t) if model.back_emf == "absolute" else w_rel
    torque = (n * Km / R * (voltage - n * Ke * w_emf) - fm * w_rel
              - n**2 * Jm * sp.diff(w_rel, t))
    return torque if model.drivetrain_losses else torque.subs(NO_LOSSES)


def equation(lhs, rhs) -> sp.Eq:
    """``sympy.Eq(lhs, rhs)`` unevaluated: SymPy cannot decide these equations, and trying took
    most of the time of writing them down."""
    return sp.Eq(lhs, rhs, evaluate=False)


def wheel_equations(model: Assumptions, x_w, torque, H, H_T, F_d) -> list[sp.Eq]:
    """Eqs. (1), (3), (4) for one wheel: translation and rotation, rolling without slip."""
    theta_w = x_w / r                                                       # (4)
    friction = fw * sp.diff(theta_w, t) if model.drivetrain_losses else 0
    return [
        equation(Mw * sp.diff(x_w, t, 2), H_T - H + F_d),                   # (1)
        equation(Jw * sp.diff(theta_w, t, 2), torque - H_T * r - friction),  # (3)
    ]


def chassis_equations(c: Coordinates, C_L, C_R) -> list[sp.Eq]:
    """Eqs. (8)-(11) for the chassis (the external force F_p acts at its centre of mass)."""
    return [
        equation(Mp * sp.diff(c.x_p, t, 2), H_L + H_R + F_p),                                 # (8)
        equation(Mp * sp.diff(c.y_p, t, 2), N - Mp * g),                                      # (9)
        equation(Jp * sp.diff(theta_p, t, 2),
                 N * l * sp.sin(theta_p) - (H_L + H_R) * l * sp.cos(theta_p) - (C_L + C_R)),  # (10)
        equation(Jpd * sp.diff(delta, t, 2), (H_R - H_L) * D / 2),                            # (11)
    ]


def free_body_equations(model: Assumptions) -> list[sp.Eq]:
    """All equations of the three bodies for a model, as functions of time.

    Returns
    -------
    list of sympy.Eq
        Left wheel (1), (3); right wheel (1), (3); chassis (8)-(11).  Eight equations, linear in
        the five reaction forces and the three accelerations.
    """
    return list(_free_body_equations(model))


@lru_cache(maxsize=None)
def _free_body_equations(model: Assumptions) -> tuple[sp.Eq, ...]:
    # Made once per model and run: the elimination and MODEL.md both need them.
    c = coordinates(model)
    C_L = drivetrain_torque(model, V_L, c.x_L / r)
    C_R = drivetrain_torque(model, V_R, c.x_R / r)
    return tuple(wheel_equations(model, c.x_L, C_L, H_L, H_TL, F_L)
                 + wheel_equations(model, c.x_R, C_R, H_R, H_TR, F_R)
                 + chassis_equations(c, C_L, C_R))
