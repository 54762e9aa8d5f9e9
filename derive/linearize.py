"""Linearisation about the upright equilibrium, eq. (14), and the paper's closed forms.

The operating point is ``theta_p = 0, Xr = 0, delta = 0`` with zero velocities, input and
disturbance.  :func:`linear_model` gives ``A`` (6x6), ``B`` (6x2) and ``E`` (6x3, disturbance)
for any model.  :func:`closed_form` derives the paper form's entries in terms of alpha, beta,
gamma and omega, eqs. (1a)-(14a), by recognising those groups in the linearised mass matrix.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import sympy as sp

from . import freebody as fb
from . import rational
from .eliminate import DIST, U, X, nonlinear_state_space
from .symbols import Mwe, alpha, beta, gamma, omega

__all__ = ["LinearModel", "linear_model", "linearize_mass_form", "closed_form", "DEFINITIONS", "substitute_definitions"]

OPERATING_POINT = {s: 0 for s in X + U + DIST}

# (12a)-(14a) and the effective wheel mass, as the derivation defines them.
DEFINITIONS = {
    gamma: fb.Jp + fb.Mp * fb.l**2,
    beta: 1 + (1 + omega) * Mwe / fb.Mp,
    alpha: 1 - fb.Mp * fb.l**2 / (beta * gamma),
    Mwe: fb.Mw + fb.Jw / fb.r**2,
}


def substitute_definitions(expr):
    """Replace alpha, then beta and gamma, then M_we by their definitions in robot parameters."""
    for symbol in (alpha, beta, gamma, Mwe):
        expr = expr.subs(symbol, DEFINITIONS[symbol])
    return expr


@dataclass(frozen=True)
class LinearModel:
    """``x_dot = A x + B u + E d`` about the upright equilibrium.

    Attributes
    ----------
    model : str
    A : sympy.Matrix, shape (6, 6)
    B : sympy.Matrix, shape (6, 2)
        Input ``[V_L, V_R]`` in V.
    E : sympy.Matrix, shape (6, 3)
        Disturbance ``[F_L, F_R, F_p]`` in N.
    """

    model: str
    A: sp.Matrix
    B: sp.Matrix
    E: sp.Matrix


@lru_cache(maxsize=None)
def linear_model(name: str = "physics") -> LinearModel:
    """Exact linearisation of a model's nonlinear state space about the upright equilibrium."""
    ss = nonlinear_state_space(name)
    return LinearModel(name, *linearize_mass_form(ss.mass_matrix, ss.forcing))


def linearize_mass_form(mass: sp.Matrix, forcing: sp.Matrix, simplify=rational.factor
                        ) -> tuple[sp.Matrix, sp.Matrix, sp.Matrix]:
    """A, B, E of ``M(x) qddot = b(x, u, d)`` about :data:`OPERATING_POINT`, exactly.

    ``d(M^-1 b)/dv = M^-1 db/dv - M^-1 (dM/dv) M^-1 b``, and the second term vanishes where
    ``b = 0``; so with ``b(0) = 0`` (checked, raising otherwise) the accelerations' Jacobian is
    ``M(0)^-1 db/dv(0)``: no derivative of the solved model's fractions is needed.

    Parameters
    ----------
    mass : sympy.Matrix, shape (3, 3)
    forcing : sympy.Matrix, shape (3, 1)
    simplify : callable
        Applied to each entry, a reduced fraction (:func:`derive.rational.solve`); the default,
        ``sympy.factor``'s form (:func:`derive.rational.factor`), is what MODEL.md prints;
        ``sympy.cancel`` is cheaper and enough to compare.

    Returns
    -------
    A (6x6), B (6x2), E (6x3) : sympy.Matrix
        In the state order of eq. (13).
    """
    if forcing.subs(OPERATING_POINT).applyfunc(sp.expand) != sp.zeros(3, 1):
        raise RuntimeError("the operating point is not an equilibrium: b(0) != 0")
    m0 = mass.subs(OPERATING_POINT)
    out = []
    for variables in (X, U, DIST):
        acc = rational.solve(m0, forcing.jacobian(sp.Matrix(variables)).subs(OPERATING_POINT))
        jac = sp.zeros(6, len(variables))
        for k in range(3):
            jac[2 * k + 1, :] = acc[k, :]
            if variables is X:
                jac[2 * k, 2 * k + 1] = 1
        out.append(jac.applyfunc(simplify))
    return tuple(out)


@lru_cache(maxsize=None)
def closed_form() -> LinearModel:
    """The paper form's A, B, E in closed form with alpha, beta, gamma, omega and ``M_we``.

    Linearised, the paper form's equations of motion are ``M0 qddot = b``, and the derivation
    checks (raising otherwise) that ``M0 = [[Mp beta, Mp l, 0], [Mp l, gamma, 0],
    [D M_we (1-omega)/2, 0, Jpd]]`` with beta and gamma as defined, and that the forward/pitch
    determinant ``Mp beta gamma - (Mp l)^2`` is ``Mp beta gamma alpha``.  Solving with those
    groups kept as symbols gives the closed forms.
    """
    ss = nonlinear_state_space("paper")
    mass = ss.mass_matrix.subs(OPERATING_POINT).applyfunc(sp.cancel)
    structured = sp.Matrix([
        [fb.Mp * beta, fb.Mp * fb.l, 0],
        [fb.Mp * fb.l, gamma, 0],
        [fb.D * Mwe * (1 - omega) / 2, 0, fb.Jpd],
    ])
    # Rational functions: zero exactly when sympy.cancel makes them 0.
    mismatch = (mass - structured.applyfunc(substitute_definitions)).applyfunc(sp.cancel)
    if mismatch != sp.zeros(3, 3):
        raise RuntimeError(f"paper form's mass matrix does not have the (12a)-(13a) structure: "
                           f"{mismatch.applyfunc(sp.simplify)}")
    determinant = fb.Mp * beta * gamma - (fb.Mp * fb.l) ** 2
    if sp.cancel(substitute_definitions(determinant - fb.Mp * beta * gamma * alpha)) != 0:
        raise RuntimeError("forward/pitch determinant is not Mp beta gamma alpha")
    # Linear forcing b = Kx x + Ku u + Kd d about the operating point.
    variables = X + U + DIST
    b = ss.forcing.jacobian(sp.Matrix(variables)).subs(OPERATING_POINT) * sp.Matrix(variables)
    inverse2 = sp.Matrix([[gamma, -fb.Mp * fb.l], [-fb.Mp * fb.l, fb.Mp * beta]]) / (
        fb.Mp * beta * gamma * alpha)
    forward_pitch = inverse2 * sp.Matrix(b[:2])
    yaw = (b[2] - structured[2, 0] * forward_pitch[0]) / fb.Jpd
    rhs = sp.Matrix([X[1], forward_pitch[0], X[3], forward_pitch[1], X[5], yaw])

    def jac(v):
        return rhs.jacobian(sp.Matrix(v)).applyfunc(rational.factor)

    return LinearModel("paper (closed form)", jac(X), jac(U), jac(DIST))
