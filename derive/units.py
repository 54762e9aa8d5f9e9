"""Dimensional analysis of symbolic expressions.

A dimension is a SymPy monomial in the base symbols ``kg, m, s, A`` (``rad`` is 1).
:func:`dimension` walks an expression and raises :class:`DimensionError` where two terms of a sum
have different dimensions, or where a function such as ``sin`` gets a dimensional argument.
"""

from __future__ import annotations

import sympy as sp

from .symbols import PARAMETERS, Mwe, alpha, beta, gamma, omega

__all__ = ["DimensionError", "parse_unit", "dimension", "SYMBOL_DIMENSIONS", "BASE"]

kg, m, s, A = BASE = sp.symbols("kg m s A", positive=True)

_UNITS = {
    "kg": kg, "m": m, "s": s, "A": A, "rad": sp.Integer(1), "-": sp.Integer(1),
    "N": kg * m / s**2, "V": kg * m**2 / (s**3 * A), "Ohm": kg * m**2 / (s**3 * A**2),
}


class DimensionError(ValueError):
    """Raised when an expression adds quantities of different dimensions."""


def parse_unit(text: str) -> sp.Expr:
    """Dimension of a unit string such as ``"N m s/rad"`` or ``"kg m^2"``.

    Factors are separated by spaces; everything after one ``/`` is in the denominator.
    """
    num, _, den = text.partition("/")

    def product(part):
        out = sp.Integer(1)
        for token in part.split():
            name, _, power = token.partition("^")
            if name not in _UNITS:
                raise ValueError(f"unknown unit {name!r} in {text!r}")
            out *= _UNITS[name] ** int(power or 1)
        return out

    return product(num) / product(den)


SYMBOL_DIMENSIONS: dict[sp.Symbol, sp.Expr] = {p.symbol: parse_unit(p.unit) for p in PARAMETERS}
SYMBOL_DIMENSIONS.update({
    omega: sp.Integer(1), alpha: sp.Integer(1), beta: sp.Integer(1),
    gamma: kg * m**2, Mwe: kg,
})
# The paper's alias for the wheel mass.
SYMBOL_DIMENSIONS[sp.Symbol("Mr", positive=True)] = kg


def dimension(expr: sp.Expr, dims: dict[sp.Symbol, sp.Expr] | None = None) -> sp.Expr:
    """Dimension of ``expr`` as a monomial in ``kg, m, s, A``.

    Parameters
    ----------
    expr : sympy.Expr
        Expression over symbols listed in ``dims``.
    dims : dict, optional
        Dimension of each symbol; defaults to the robot parameters and the paper's helpers.

    Raises
    ------
    DimensionError
        If a sum mixes dimensions or a transcendental function gets a dimensional argument.
    """
    dims = SYMBOL_DIMENSIONS if dims is None else dims
    if expr.is_Number:
        return sp.Integer(1)
    if expr.is_Symbol:
        if expr not in dims:
            raise DimensionError(f"no dimension known for symbol {expr}")
        return dims[expr]
    if expr.is_Mul:
        out = sp.Integer(1)
        for factor in expr.args:
            out *= dimension(factor, dims)
        return out
    if expr.is_Pow:
        base, power = expr.args
        if dimension(power, dims) != 1:
            raise DimensionError(f"dimensional exponent in {expr}")
        if not power.is_Number:
            if dimension(base, dims) != 1:
                raise DimensionError(f"symbolic power of a dimensional base in {expr}")
            return sp.Integer(1)
        return dimension(base, dims) ** power
    if expr.is_Add:
        found = [dimension(term, dims) for term in expr.args]
        first = found[0]
        for term, dim in zip(expr.args[1:], found[1:]):
            if dim / first != 1:        # monomials in kg, m, s, A: the quotient is 1 or not, as made
                raise DimensionError(
                    f"adds {expr.args[0]} [{first}] to {term} [{dim}] in {expr}")
        return first
    if isinstance(expr, sp.Function):
        for arg in expr.args:
            if dimension(arg, dims) != 1:
                raise DimensionError(f"dimensional argument to {expr.func.__name__} in {expr}")
        return sp.Integer(1)
    raise DimensionError(f"cannot take the dimension of {expr!r}")

