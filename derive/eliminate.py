"""Eliminate the reaction forces: the nonlinear state space of eq. (12).

``x_dot = f(x) + g(x) u + h(x) d`` in the state of eq. (13), with ``u = [V_L, V_R]`` and
``d = [F_L, F_R, F_p]``.
"""

from __future__ import annotations

from functools import cached_property, lru_cache

import sympy as sp

from . import freebody as fb
from . import rational
from .assumptions import MODELS
from .symbols import t

__all__ = ["StateSpace", "nonlinear_state_space", "X", "U", "DIST"]

# Plain symbols that stand for the state, input and disturbance in the state space.
X = sp.symbols("X_r Xdot_r theta_p thetadot_p delta deltadot", real=True)
U = (fb.V_L, fb.V_R)
DIST = (fb.F_L, fb.F_R, fb.F_p)
_ACCELERATIONS = sp.symbols("Xddot_r thetaddot_p deltaddot", real=True)


class StateSpace:
    """The nonlinear model of eq. (12) for one set of assumptions.

    ``mass_matrix`` and ``forcing`` are computed when the model is made; everything else is
    derived from them on first use (and kept), since code generation needs only those two.

    Attributes
    ----------
    model : str
        Name of the assumptions (see :mod:`derive.assumptions`).
    mass_matrix : sympy.Matrix, shape (3, 3)
        ``M(theta_p)`` of ``M qddot = b``, ``qddot = [Xr_ddot, theta_p_ddot, delta_ddot]``;
        rows: eq. (8), eq. (10) about the axle, eq. (11).
    forcing : sympy.Matrix, shape (3, 1)
        ``b(x, u, d)``.
    reactions : dict
        Each reaction force of :data:`derive.freebody.REACTIONS` in terms of the state, the
        input and the accelerations ``Xddot_r, thetaddot_p, deltaddot``.
    rhs : sympy.Matrix, shape (6, 1)
        ``x_dot`` as a function of x, u, d and the robot parameters (LU solve of ``M qddot = b``,
        each acceleration cancelled to one fraction; lazy, a few seconds).
    drift, input_matrix, disturbance_matrix : sympy.Matrix
        ``f(x)`` (6x1), ``g(x)`` (6x2) and ``h(x)`` (6x3), with ``rhs = f + g u + h d`` (lazy).
    """

    def __init__(self, model: str, rhs=None, drift=None, input_matrix=None, disturbance_matrix=None,
                 reactions=None, mass_matrix=None, forcing=None):
        # The positional order of the former dataclass (derive/model3d.py passes every field).
        self.model, self.reactions, self.mass_matrix, self.forcing = model, reactions, mass_matrix, forcing
        given = dict(rhs=rhs, drift=drift, input_matrix=input_matrix, disturbance_matrix=disturbance_matrix)
        # An instance attribute takes precedence over the cached_property of the same name.
        self.__dict__.update({k: v for k, v in given.items() if v is not None})

    @cached_property
    def rhs(self) -> sp.Matrix:
        # LU keeps the block structure: yaw does not take the pitch determinant along.
        accelerations = [sp.cancel(a) for a in self.mass_matrix.LUsolve(self.forcing)]
        return sp.Matrix([X[1], accelerations[0], X[3], accelerations[1], X[5], accelerations[2]])

    @cached_property
    def drift(self) -> sp.Matrix:
        return self.rhs.subs({s: 0 for s in U + DIST})

    @cached_property
    def input_matrix(self) -> sp.Matrix:
        return self.rhs.jacobian(sp.Matrix(U)).applyfunc(sp.cancel)

    @cached_property
    def disturbance_matrix(self) -> sp.Matrix:
        return self.rhs.jacobian(sp.Matrix(DIST)).applyfunc(sp.cancel)


_TIME_SYMBOLS = {}
for _q, _x, _xd, _xdd in zip((fb.Xr, fb.theta_p, fb.delta), X[0::2], X[1::2], _ACCELERATIONS):
    _TIME_SYMBOLS.update({sp.diff(_q, t, 2): _xdd, sp.diff(_q, t): _xd, _q: _x})


def _to_symbols(expr):
    """Replace the time functions and their derivatives by plain symbols (by structure:
    ``xreplace`` meets a derivative before the function inside it)."""
    return expr.xreplace(_TIME_SYMBOLS)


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
    sin, cos = sp.sin(X[2]), sp.cos(X[2])
    # sin^2 + cos^2 = 1 is the only trigonometric identity the entries need (exact).
    mass = mass.applyfunc(lambda e: rational.factor(sp.expand(e).subs(sin**2, 1 - cos**2)))
    if not _nonsingular_somewhere(mass, sin, cos):
        raise RuntimeError(f"model {name!r}: the mass matrix is singular (its determinant "
                           "vanishes at the test point)")
    return StateSpace(name, reactions=reactions, mass_matrix=mass, forcing=forcing)


def _nonsingular_somewhere(mass: sp.Matrix, sin, cos) -> bool:
    """True if ``det(mass)`` is nonzero at one exact rational point, which proves that it is not
    identically zero; the point has ``sin, cos = 4/5, 3/5`` (on the unit circle) and every other
    symbol a positive rational.  Exact arithmetic: no rounding can make a zero look nonzero.
    The determinant of the matrix at the point is the determinant at the point (no symbolic
    determinant is needed)."""
    on_circle = mass.subs({sin: sp.Rational(4, 5), cos: sp.Rational(3, 5)})
    others = sorted(on_circle.free_symbols, key=str)
    return on_circle.subs({s: sp.Rational(7 + 3 * i, 5 + 2 * i) for i, s in enumerate(others)}).det() != 0
