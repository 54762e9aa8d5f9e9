"""Exact rational-function algebra for the derivation, made cheaper than SymPy's general routines.

The linearised models, the mass matrices and the printed forcing are rational functions of the
robot parameters (polynomials in ``sin``, ``cos`` and the velocities at most), and the derivation
puts each in ``sympy.factor``'s form.  Two things make that costly when done entry by entry with
``sympy.cancel`` and ``sympy.factor``: the cancellation expands and gcd-reduces nested fractions,
and the same polynomial (a shared determinant, ``r**2``, ``R``) is factored again for every entry.

- :func:`solve` solves ``M X = B`` in the field of rational functions (SymPy's ``DomainMatrix``),
  where every entry stays one reduced fraction, instead of ``Matrix.LUsolve`` followed by
  ``sympy.cancel``.
- :func:`factor` is ``sympy.factor`` (the same steps: ``together``, then each multiplicative part
  made a ``Poly`` and factored, then combined as ``sympy.factor`` combines them) with two changes
  that leave its result alone: each part's factorisation is kept for the rest of the run, and a
  multivariate polynomial over the integers or rationals is factored by FLINT (python-flint's
  ``fmpz_mpoly.factor``, compiled) instead of SymPy's dense Wang algorithm in Python, which takes
  tenths of a second for a forcing term in twenty symbols.  Without python-flint, SymPy factors.

Both give the same expressions whatever form the input has and whichever library factors: a reduced
fraction is unique, and so is a factorisation into primitive irreducible integer polynomials with
positive leading coefficient in the lexicographic order of the generators, the normal form of
both SymPy and FLINT.  ``tests/test_rational.py`` compares :func:`factor` with ``sympy.factor``
term for term; ``make derive`` writes the same files as with the general routines
(``tests/test_generated_drift.py``).
"""

from __future__ import annotations

import sympy as sp
from sympy.core.evalf import pure_complex
from sympy.core.mul import _keep_coeff
from sympy.polys import polyoptions
from sympy.polys.matrices import DomainMatrix
from sympy.polys.polyerrors import PolificationFailed
from sympy.polys.polytools import _factors_product, _poly_from_expr, _symbolic_factor_list

try:
    import flint
except ImportError:                     # SymPy factors alone (slower, the same result)
    flint = None

__all__ = ["factor", "solve"]

# The options sympy.factor(expr) builds (no generators, no flags, fraction=True).
_OPTIONS = polyoptions.build_options((), {})
_OPTIONS["fraction"] = True
# factor of one multiplicative part (a polynomial or a power of one) -> (coefficient, [(factor, k)]).
_PARTS: dict = {}


def factor_list(poly: sp.Poly) -> tuple[sp.Expr, list[tuple[sp.Poly, int]]]:
    """``poly.factor_list()``, by FLINT for a multivariate polynomial over ZZ or QQ.

    Returns
    -------
    coefficient : sympy.Rational
    factors : list of (sympy.Poly, int)
        Primitive irreducible integer polynomials (in ``poly``'s generators and domain) with
        positive leading coefficient, and their multiplicities: SymPy's normal form.
    """
    gens, domain = poly.gens, poly.domain
    if flint is None or len(gens) < 2 or not (domain.is_ZZ or domain.is_QQ) or poly.is_zero:
        return poly.factor_list()
    terms = poly.terms()
    denominator = sp.ilcm(*[c.q for _, c in terms]) if domain.is_QQ else 1
    ctx = flint.fmpz_mpoly_ctx.get(tuple(f"x{i}" for i in range(len(gens))), "lex")
    content, factors = ctx.from_dict({m: int(c * denominator) for m, c in terms}).factor()
    return (sp.Rational(int(content), denominator),
            [(sp.Poly.from_dict({m: int(c) for m, c in f.to_dict().items()}, *gens, domain=domain), int(k))
             for f, k in factors])


def _is_polynomial_power(part) -> bool:
    """``part`` is a number, or an integer power of a polynomial with integer or rational
    coefficients in symbols and sines and cosines (nothing that ``together`` would rewrite)."""
    if part.is_Number:
        return True
    base = part.base if part.is_Pow and part.exp.is_Integer else part
    for node in sp.preorder_traversal(base):
        if node.is_Pow:
            if not (node.exp.is_Integer and node.exp > 0):
                return False
        elif isinstance(node, (sp.sin, sp.cos)):
            if not all(a.is_Symbol for a in node.args):
                return False
        elif not (node.is_Add or node.is_Mul or node.is_Symbol or node.is_Integer or node.is_Rational):
            return False
    return True


def _factor_part(part) -> tuple[sp.Expr, list]:
    """``sympy.polys.polytools._symbolic_factor_list(part)`` for one multiplicative part, with
    :func:`factor_list` for the polynomial's factorisation."""
    arg = part._eval_factor() if hasattr(part, "_eval_factor") else part
    if arg.is_Number or (isinstance(arg, sp.Expr) and pure_complex(arg)):
        return arg, []
    if arg.is_Pow and arg.base != sp.E:
        base, exp = arg.args
        if base.is_Number and exp.is_Number:
            return arg, []
        if base.is_Number:
            return sp.S.One, [(base, exp)]
    else:
        base, exp = arg, sp.S.One
    if not exp.is_Integer:
        return _symbolic_factor_list(part, _OPTIONS, "factor")
    try:
        poly, _ = _poly_from_expr(base, _OPTIONS)
    except PolificationFailed:
        return _symbolic_factor_list(part, _OPTIONS, "factor")
    coeff, factors = factor_list(poly)
    return coeff**exp, [(f, k * exp) for f, k in factors]


def factor(expr) -> sp.Expr:
    """``sympy.factor(expr)``, reusing the factorisation of every polynomial seen before.

    Parameters
    ----------
    expr : sympy.Expr
        A rational function (of symbols or of ``sin``, ``cos`` of them).

    Returns
    -------
    sympy.Expr
        Equal to ``sympy.factor(expr)`` as an expression tree.
    """
    expr = sp.sympify(expr)
    if not isinstance(expr, sp.Expr) or hasattr(expr, "_eval_factor"):
        return sp.factor(expr)
    # A product of integer powers of polynomials (a reduced fraction p/q, say) is factored part by
    # part as it is: together() would only pull common terms out of each sum (gcd_terms, most of
    # the time), and the factorisation of the product is the same either way.
    parts = sp.Mul.make_args(expr)
    if not all(_is_polynomial_power(part) for part in parts):
        parts = sp.Mul.make_args(sp.together(expr))
    coeff, factors = sp.S.One, {}
    for part in parts:
        if part not in _PARTS:
            _PARTS[part] = _factor_part(part)
        part_coeff, part_factors = _PARTS[part]
        coeff *= part_coeff
        for f, k in part_factors:
            factors[f] = factors.get(f, 0) + k
    return _keep_coeff(coeff, _factors_product(list(factors.items())))


def solve(M: sp.Matrix, B: sp.Matrix) -> sp.Matrix:
    """``M^-1 B`` for a square ``M`` of rational functions, each entry one reduced fraction.

    Parameters
    ----------
    M : sympy.Matrix, shape (n, n)
        Nonsingular; entries rational in their symbols.
    B : sympy.Matrix, shape (n, m)

    Returns
    -------
    sympy.Matrix, shape (n, m)
        Each entry ``p/q`` with ``gcd(p, q) = 1``, equal to ``sympy.cancel`` of
        ``M.LUsolve(B)``'s entry as a rational function.
    """
    Md, Bd = DomainMatrix.from_Matrix(M), DomainMatrix.from_Matrix(B)
    Md, Bd = Md.unify(Bd)
    return Md.to_field().lu_solve(Bd.to_field()).to_Matrix()
