"""SymPy -> CasADi SX, node by node, and the CasADi forms every generated function shares.

The derived SymPy expressions are translated node by node into CasADi SX (:func:`to_casadi`; never
re-typed).  On top of the translation: a matrix flattened row by row (the C interface's layout,
:func:`row_major`) and back, one classical RK4 step (:func:`rk4`), and the prepared split of a
function into its parameter-only work and the rest (:func:`prepared_split`).  Used by the planar
and 3-D functions (:mod:`derive.codegen.functions`, :mod:`derive.codegen.physics3d`), the laws'
(:mod:`derive.codegen.law_functions`) and the estimator's (:mod:`derive.codegen.estimator`).
"""

from __future__ import annotations

import casadi as ca
import sympy as sp

__all__ = ["to_casadi", "to_casadi_column", "to_casadi_matrix", "row_major", "from_row_major", "rk4",
           "prepared_split"]


def to_casadi(expr: sp.Expr, mapping: dict, cache: dict | None = None) -> ca.SX:
    """Translate a SymPy expression into CasADi SX, node by node.

    Parameters
    ----------
    expr : sympy.Expr
    mapping : dict
        SymPy symbol -> CasADi SX scalar.
    cache : dict, optional
        Shared between calls so that common subexpressions translate once.
    """
    cache = {} if cache is None else cache
    if expr in cache:
        return cache[expr]
    if expr.is_Symbol:
        if expr not in mapping:
            raise KeyError(f"symbol {expr} has no CasADi counterpart")
        out = mapping[expr]
    elif expr.is_Integer or expr.is_Rational or expr.is_Float:
        out = ca.SX(float(expr))
    elif expr.is_Add:
        args = [to_casadi(a, mapping, cache) for a in expr.args]
        out = args[0]
        for a in args[1:]:
            out = out + a
    elif expr.is_Mul:
        args = [to_casadi(a, mapping, cache) for a in expr.args]
        out = args[0]
        for a in args[1:]:
            out = out * a
    elif expr.is_Pow:
        base, power = expr.args
        b = to_casadi(base, mapping, cache)
        if power == -1:
            out = 1 / b
        elif power.is_Integer and power > 0:
            out = b ** int(power) if power > 2 else (b * b if power == 2 else b)
        elif power.is_Integer:
            out = 1 / (b ** int(-power))
        elif power == sp.Rational(1, 2):
            out = ca.sqrt(b)
        else:
            out = b ** to_casadi(power, mapping, cache)
    elif isinstance(expr, (sp.sin, sp.cos, sp.tan, sp.Abs, sp.sign)):
        fn = {sp.sin: ca.sin, sp.cos: ca.cos, sp.tan: ca.tan, sp.Abs: ca.fabs, sp.sign: ca.sign}[expr.func]
        out = fn(to_casadi(expr.args[0], mapping, cache))
    elif isinstance(expr, (sp.Min, sp.Max)):
        fn = ca.fmin if isinstance(expr, sp.Min) else ca.fmax
        args = [to_casadi(a, mapping, cache) for a in expr.args]
        out = args[0]
        for a in args[1:]:
            out = fn(out, a)
    elif isinstance(expr, sp.Piecewise):
        # Anti-windup (derive/laws/law.py): ``(a, cond), (b, True)`` becomes ``cond ? a : b``.
        out = to_casadi(expr.args[-1][0], mapping, cache)
        if expr.args[-1][1] != sp.true:
            raise TypeError(f"a Piecewise needs a final (value, True) branch: {expr}")
        for value, cond in reversed(expr.args[:-1]):
            out = ca.if_else(to_casadi(cond, mapping, cache), to_casadi(value, mapping, cache), out)
    elif isinstance(expr, (sp.StrictGreaterThan, sp.StrictLessThan)):
        a, b = (to_casadi(e, mapping, cache) for e in expr.args)
        out = a > b if isinstance(expr, sp.StrictGreaterThan) else a < b
    elif isinstance(expr, (sp.And, sp.Or)):
        fn = ca.logic_and if isinstance(expr, sp.And) else ca.logic_or
        args = [to_casadi(a, mapping, cache) for a in expr.args]
        out = args[0]
        for a in args[1:]:
            out = fn(out, a)
    else:
        raise TypeError(f"no CasADi translation for {type(expr).__name__}: {expr}")
    cache[expr] = out
    return out


def to_casadi_column(expr: sp.Matrix, mapping, cache) -> ca.SX:
    """The entries of a SymPy matrix (row by row) as one CasADi column, by :func:`to_casadi`."""
    return ca.vertcat(*[to_casadi(e, mapping, cache) for e in expr])


def to_casadi_matrix(M: sp.Matrix, mapping, cache) -> ca.SX:
    """A SymPy matrix as a CasADi matrix of the same shape."""
    rows = [ca.horzcat(*[to_casadi(M[i, j], mapping, cache) for j in range(M.cols)])
            for i in range(M.rows)]
    return ca.vertcat(*rows)


def row_major(m: ca.SX) -> ca.SX:
    """Flatten a CasADi matrix row by row (CasADi itself is column-major)."""
    return ca.reshape(m.T, m.numel(), 1)


def rk4(f, x0: ca.SX, dt: ca.SX) -> ca.SX:
    """One classical RK4 step of ``x' = f(x)`` from ``x0`` over ``dt``, the input held (zero-order
    hold): the state after the step."""
    k1 = f(x0)
    k2 = f(x0 + dt / 2 * k1)
    k3 = f(x0 + dt / 2 * k2)
    k4 = f(x0 + dt * k3)
    return x0 + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def from_row_major(v: ca.SX, rows: int, cols: int) -> ca.SX:
    """A ``rows x cols`` CasADi matrix from its entries flattened row by row (:func:`row_major`)."""
    return ca.reshape(v, cols, rows).T


def prepared_split(expr: ca.SX, p: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Split ``expr(x, p)`` into parameter-only work and the rest (``casadi.extract_parametric``).

    Returns
    -------
    hot : casadi.SX
        ``expr`` in terms of the new symbols ``q`` (and not of ``p``).
    q : casadi.SX, shape (n, 1)
        The derived constants' symbols.
    prepared : casadi.SX, shape (n, 1)
        Each derived constant as a function of ``p`` only.
    """
    hot, symbols, parametric = ca.extract_parametric(expr, p, {"extract_trivial": True, "prefix": "q_"})
    if ca.depends_on(hot, p):
        raise RuntimeError("the prepared split left a parameter in the hot expression")
    return hot, ca.vertcat(*symbols), ca.vertcat(*parametric)
