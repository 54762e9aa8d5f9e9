"""Eliminate the reaction forces: the nonlinear state space of eq. (12).

``x_dot = f(x) + g(x) u + h(x) d`` in the state of eq. (13), with ``u = [V_L, V_R]`` and
``d = [F_L, F_R, F_p]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import sympy as sp

from . import freebody as fb
from .assumptions import MODELS
from .symbols import t

__all__ = ["StateSpace", "nonlinear_state_space", "X", "U", "DIST"]

# Plain symbols that stand for the state, input and disturbance in the state space.
X = sp.symbols("X_r Xdot_r theta_p thetadot_p delta deltadot", real=True)
U = (fb.V_L, fb.V_R)
DIST = (fb.F_L, fb.F_R, fb.F_p)
_ACCELERATIONS = sp.symbols("Xddot_r thetaddot_p deltaddot", real=True)


@dataclass(frozen=True)
class StateSpace:
    """The nonlinear model of eq. (12) for one set of assumptions.

    Attributes
    ----------
    model : str
        Name of the assumptions (see :mod:`derive.assumptions`).
    rhs : sympy.Matrix, shape (6, 1)
        ``x_dot`` as a function of x, u, d and the robot parameters.
    drift, input_matrix, disturbance_matrix : sympy.Matrix
        ``f(x)`` (6x1), ``g(x)`` (6x2) and ``h(x)`` (6x3), with ``rhs = f + g u + h d``.
    reactions : dict
        Each reaction force of :data:`derive.freebody.REACTIONS` in terms of the state, the
        input and the accelerations ``Xddot_r, thetaddot_p, deltaddot``.
    mass_matrix : sympy.Matrix, shape (3, 3)
        ``M(theta_p)`` of ``M qddot = b``, ``qddot = [Xr_ddot, theta_p_ddot, delta_ddot]``;
        rows: eq. (8), eq. (10) about the axle, eq. (11).
    forcing : sympy.Matrix, shape (3, 1)
        ``b(x, u, d)``.
    """

    model: str
    rhs: sp.Matrix
    drift: sp.Matrix
    input_matrix: sp.Matrix
    disturbance_matrix: sp.Matrix
    reactions: dict
    mass_matrix: sp.Matrix
    forcing: sp.Matrix


def _to_symbols(expr):
    """Replace the time functions and their derivatives by plain symbols."""
    out = expr
    for q, (x, xd), xdd in zip((fb.Xr, fb.theta_p, fb.delta), zip(X[0::2], X[1::2]), _ACCELERATIONS):
        out = out.subs({sp.diff(q, t, 2): xdd}).subs({sp.diff(q, t): xd}).subs({q: x})
    return out


def _solve_linear(equation, unknown):
    """Solve ``equation = 0``, linear in ``unknown``, for it."""
    a, b = sp.linear_eq_to_matrix([sp.expand(equation)], [unknown])
    return sp.cancel(b[0] / a[0])


@lru_cache(maxsize=None)
def nonlinear_state_space(name: str = "physics") -> StateSpace:
    """Solve the free-body equations of a model for the accelerations.

    The reaction forces are eliminated as one does by hand: the floor's traction ``H_Ti`` from
    each wheel's rotation (3), the axle force ``H_i`` from its translation (1), the vertical force
    ``N`` from (9); the chassis' pitch equation (10) is taken about the axle, (10) + l cos(theta_p)
    (8), which holds no axle force.  What remains is linear in the three accelerations,
    ``M(theta_p) qddot = b``: rows (8), (10) about the axle, (11).  LU factorisation solves it.

    Parameters
    ----------
    name : str
        ``"physics"``, ``"paper"`` or ``"paper-independent"``.
    """
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}; known: {', '.join(MODELS)}")
    (wl1, wl3, wr1, wr3, ch8, ch9, ch10, ch11) = [
        _to_symbols(eq.lhs - eq.rhs) for eq in fb.free_body_equations(MODELS[name])]
    reactions = {}
    reactions[fb.H_TL] = _solve_linear(wl3, fb.H_TL)
    reactions[fb.H_TR] = _solve_linear(wr3, fb.H_TR)
    reactions[fb.H_L] = _solve_linear(wl1.subs(reactions), fb.H_L)
    reactions[fb.H_R] = _solve_linear(wr1.subs(reactions), fb.H_R)
    reactions[fb.N] = _solve_linear(ch9, fb.N)
    pitch_about_axle = ch10 + fb.l * sp.cos(X[2]) * ch8
    remaining = [sp.expand(eq.subs(reactions)) for eq in (ch8, pitch_about_axle, ch11)]
    mass, forcing = sp.linear_eq_to_matrix(remaining, list(_ACCELERATIONS))
    mass = mass.applyfunc(lambda e: sp.factor(sp.trigsimp(e)))
    if sp.trigsimp(mass.det(method="berkowitz")) == 0:
        raise RuntimeError(f"model {name!r}: the mass matrix is singular")
    # LU keeps the block structure: yaw does not take the pitch determinant along.
    accelerations = [sp.cancel(a) for a in mass.LUsolve(forcing)]
    rhs = sp.Matrix([X[1], accelerations[0], X[3], accelerations[1], X[5], accelerations[2]])
    zero = {s: 0 for s in U + DIST}
    drift = rhs.subs(zero)
    input_matrix = rhs.jacobian(sp.Matrix(U)).applyfunc(sp.cancel)
    disturbance_matrix = rhs.jacobian(sp.Matrix(DIST)).applyfunc(sp.cancel)
    return StateSpace(name, rhs, drift, input_matrix, disturbance_matrix, reactions, mass, forcing)
