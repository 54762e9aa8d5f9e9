"""The sliding-mode control law of the paper, eqs. (15)-(23), as SymPy expressions.

Matrices are explicit matrices of symbols, flattened row-major where they cross into code:
``C`` (2x6) the sliding surface, ``A`` (6x6) and ``B`` (6x2) the design model.

- (15) ``sigma = C x``
- (19) ``u_eq = -(CB)^-1 C A x``
- (22) ``u_nl = -(CB)^-1 rho sigma / (|sigma| + delta)``, ``|.|`` elementwise
- (23) ``u = u_eq + u_nl``, then a symmetric saturation ``|u_i| <= u_max`` applied last.

For firmware the constant parts are computed once: ``K = (CB)^-1 C A`` and ``M = (CB)^-1``, so
that a control call is ``u = sat(-K x - M rho sigma/(|sigma| + delta))``.  With ``rho = 0`` the
same law is any linear state feedback ``u = -K x`` (LQR, or zero for no control).
"""

from __future__ import annotations

import sympy as sp

__all__ = ["matrix_symbols", "gains", "control_law"]


def matrix_symbols(name: str, rows: int, cols: int) -> sp.Matrix:
    """A ``rows x cols`` matrix of real symbols ``name_i_j``."""
    return sp.Matrix(rows, cols, lambda i, j: sp.Symbol(f"{name}_{i}_{j}", real=True))


def gains(C: sp.Matrix, A: sp.Matrix, B: sp.Matrix):
    """``K = (CB)^-1 C A`` (2x6), ``M = (CB)^-1`` (2x2) and ``det(CB)``, eq. (19)."""
    CB = C * B
    det = CB.det()
    M = CB.adjugate() / det
    return M * C * A, M, det


def control_law(x, C, K, M, rho, delta, u_max):
    """Eq. (23) with saturation: returns ``(u, sigma)``, each a 2x1 matrix."""
    sigma = C * x                                                          # (15)
    switching = sigma.applyfunc(lambda s: s / (sp.Abs(s) + delta))         # (22)
    u = -K * x - rho * M * switching                                       # (19) + (22) = (23)
    return u.applyfunc(lambda v: sp.Min(sp.Max(v, -u_max), u_max)), sigma
