"""The sliding-mode control law of the paper, eqs. (15)-(23), as SymPy expressions.

Matrices are explicit matrices of symbols, flattened row-major where they cross into code:
``C`` (2x6) the sliding surface, ``A`` (6x6) and ``B`` (6x2) the design model.

- (15) ``sigma = C x``
- (19) ``u_eq = -(CB)^-1 C A x``
- (22) ``u_nl = -(CB)^-1 rho sigma / (|sigma| + delta)``, ``|.|`` elementwise
- (23) ``u = u_eq + u_nl``, then a symmetric saturation ``|u_i| <= u_max`` applied last.

For firmware the constant parts are computed once: ``K = (CB)^-1 C A`` and ``M = (CB)^-1``, so
that a control call is ``u = sat(-K x - M rho sigma/(|sigma| + delta))``.  The generated law is the
expression inside ``sat``; the saturation (:func:`saturate`) is applied by the C wrapper *after*
it has checked that the law's value is finite, so that a NaN is never hidden behind
``fmin``/``fmax`` (which would turn it into a full ``-u_max``).
"""

from __future__ import annotations

import sympy as sp

from .law import SURFACE_PARAMETERS, Law, LawParameter

__all__ = ["matrix_symbols", "gains", "switching", "control_law", "saturate", "LAW"]


def matrix_symbols(name: str, rows: int, cols: int) -> sp.Matrix:
    """A ``rows x cols`` matrix of real symbols ``name_i_j``."""
    return sp.Matrix(rows, cols, lambda i, j: sp.Symbol(f"{name}_{i}_{j}", real=True))


def gains(C: sp.Matrix, A: sp.Matrix, B: sp.Matrix):
    """``K = (CB)^-1 C A`` (2x6), ``M = (CB)^-1`` (2x2) and ``det(CB)``, eq. (19)."""
    CB = C * B
    det = CB.det()
    M = CB.adjugate() / det
    return M * C * A, M, det


def switching(sigma: sp.Matrix, delta) -> sp.Matrix:
    """The boundary-layer switching function of (22): ``sigma_i / (|sigma_i| + delta)``."""
    return sigma.applyfunc(lambda s: s / (sp.Abs(s) + delta))


def control_law(x, C, K, M, rho, delta):
    """Eq. (23) before saturation: returns ``(u, sigma)``, each a 2x1 matrix."""
    sigma = C * x                                                          # (15)
    u = -K * x - rho * M * switching(sigma, delta)                         # (19) + (22) = (23)
    return u, sigma


def saturate(u: sp.Matrix, u_max) -> sp.Matrix:
    """The symmetric voltage limit ``|u_i| <= u_max`` applied after every law (not generated)."""
    return u.applyfunc(lambda v: sp.Min(sp.Max(v, -u_max), u_max))


def _law(x, z, p, dt, u_ff, u_max):
    u, sigma = control_law(x, p["C"], p["K"], p["M"], p["reaching_gain"], p["boundary_layer"])
    return u, sigma, None


LAW = Law(
    name="smc", title="sliding mode, eqs. (15)-(23)",
    equation="sigma = C x,  u = -K x - M rho sigma/(|sigma| + delta)",
    parameters=SURFACE_PARAMETERS + (
        LawParameter("reaching_gain", 1, 1, "sigma/s", "the paper's rho (22), > 0"),
        LawParameter("boundary_layer", 1, 1, "sigma", "the paper's delta (22), > 0")),
    state=0, state_doc="", law=_law)
