"""The planar model's dynamics in CasADi, solved with the block structure of its mass matrix.

:func:`solved_dynamics` writes ``x_dot`` of eq. (12) from ``M(theta_p) qddot = b`` with one shared
reciprocal determinant, each entry of ``M`` and ``b`` as parameter-only coefficients times monomials
(:func:`collected`), so that the prepared split takes every coefficient whole.
"""

from __future__ import annotations

import casadi as ca
import sympy as sp

from .. import rational
from ..eliminate import DIST, U, X
from .translate import to_casadi

__all__ = ["collected", "solved_dynamics"]


def collected(expr: sp.Expr, generators: list, mapping: dict, cache: dict) -> ca.SX:
    """``expr`` as a sum of monomials in ``generators`` times parameter-only coefficients.

    Each coefficient is one factored SymPy expression of the robot parameters, so that the
    prepared split (:func:`derive.codegen.translate.prepared_split`) takes it whole into one
    derived constant and the hot code keeps only ``monomial * constant`` terms (the state's
    product first).  Monomials are ordered (deterministic output).
    """
    poly = sp.Poly(sp.expand(expr), *generators)
    gens = [to_casadi(g, mapping, cache) for g in generators]
    out = ca.SX(0)
    for powers, coeff in sorted(poly.terms()):
        term = None
        for g, k in zip(gens, powers):
            for _ in range(k):
                term = g if term is None else term * g
        c = to_casadi(rational.factor(coeff), mapping, cache)
        out = out + (c if term is None else term * c)
    return out


def solved_dynamics(ss, mapping: dict, cache: dict) -> ca.SX:
    """``x_dot`` of eq. (12) from ``M(theta_p) qddot = b``, solved with the block structure.

    The mass matrix is ``[[m11, m12, 0], [m21, m22, 0], [0, 0, m33]]`` (pitch and forward motion
    coupled, yaw apart), so ``qddot`` is a 2x2 solve with one shared reciprocal determinant
    ``1 / (m11 m22 - m12 m21)`` and a product with the parameter-only ``1 / m33``: far fewer
    operations than the expanded symbolic inverse of
    :func:`derive.eliminate.nonlinear_state_space` (``rhs``), which the tests compare it with.
    Every entry of ``M`` and ``b`` is first written as parameter-only coefficients times
    monomials in ``sin(theta_p), cos(theta_p)``, the velocities, ``u`` and ``d`` (:func:`collected`).

    Parameters
    ----------
    ss : derive.eliminate.StateSpace
    mapping, cache : dict
        As for :func:`to_casadi`.

    Returns
    -------
    casadi.SX, shape (6, 1)
        ``x_dot`` in the state order of eq. (13).
    """
    M, b = ss.mass_matrix, ss.forcing
    if any(M[i, j] != 0 for i, j in ((0, 2), (1, 2), (2, 0), (2, 1))):
        raise ValueError(f"model {ss.model!r}: the mass matrix does not have the block structure")
    # Velocities first: a product that overflows (theta_p_dot^2 = inf) stays non-finite after the
    # sine (inf * 0 = NaN) instead of being zeroed by it, as in the solved model's fractions.
    generators = [X[1], X[3], X[5], *U, *DIST, sp.sin(X[2]), sp.cos(X[2])]
    m = [[collected(M[i, j], generators, mapping, cache) for j in range(2)] for i in range(2)]
    if sp.expand(M[0, 1] - M[1, 0]) == 0:
        # symmetric (Lagrange's mass matrix): m21 is m12's expression, written once (the same
        # operations on the same values, so the same numbers, with fewer of them per stage)
        m[1][0] = m[0][1]
    f = [collected(b[i], generators, mapping, cache) for i in range(3)]
    if any((M[2, 2].has(g) for g in generators)):
        raise ValueError(f"model {ss.model!r}: m33 depends on the state")
    inv_det = 1 / (m[0][0] * m[1][1] - m[0][1] * m[1][0])
    xr_dd = (m[1][1] * f[0] - m[0][1] * f[1]) * inv_det
    pitch_dd = (m[0][0] * f[1] - m[1][0] * f[0]) * inv_det
    yaw_dd = f[2] * to_casadi(rational.factor(1 / M[2, 2]), mapping, cache)
    x = [mapping[s] for s in X]
    return ca.vertcat(x[1], xr_dd, x[3], pitch_dd, x[5], yaw_dd)
