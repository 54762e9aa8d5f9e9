"""derive/rational.py and errata.at_values against the SymPy routines they replace, term for term."""

import numpy as np
import pytest
import sympy as sp

from derive import rational
from derive.eliminate import DIST, U, X, nonlinear_state_space
from derive.errata import at_values, reference_robot
from derive.linearize import OPERATING_POINT
from derive.symbols import omega


def _same(a, b):
    return sp.srepr(a) == sp.srepr(b)


def _random_polynomial(rng, symbols, terms):
    return sp.Add(*[int(rng.integers(-5, 6)) * sp.Mul(*[s ** int(rng.integers(0, 3)) for s in symbols])
                    for _ in range(terms)])


def test_flint_is_what_factors():
    # A dependency of `make derive` (pyproject.toml, constraints.txt): without it the derivation
    # is correct but slow, which no other test would notice.
    assert rational.flint is not None


@pytest.mark.parametrize("seed", range(4))
def test_factor_list_equals_sympy_on_random_products(seed):
    rng = np.random.default_rng(seed)
    symbols = sp.symbols("a b c d e", real=True)
    product = sp.Mul(*[_random_polynomial(rng, symbols[: 2 + k], 3 + k) ** int(rng.integers(1, 3))
                       for k in range(3)]) * sp.Rational(int(rng.integers(-9, 10)) or 1, 7)
    poly = sp.Poly(sp.expand(product), *symbols)
    coeff, factors = rational.factor_list(poly)
    want_coeff, want_factors = poly.factor_list()
    assert coeff == want_coeff
    assert dict(factors) == dict(want_factors)
    assert _same(rational.factor(product), sp.factor(product))
    quotient = product / _random_polynomial(rng, symbols, 4)
    assert _same(rational.factor(quotient), sp.factor(quotient))
    # a sum of fractions and a trigonometric polynomial: the path through together()
    a, b, c = symbols[:3]
    mixed = quotient + product / (a * b + c) ** 2 + sp.sin(a) ** 2 * c - sp.cos(a) * b
    assert _same(rational.factor(mixed), sp.factor(mixed))


@pytest.mark.parametrize("model", ["physics", "paper"])
def test_linearisation_entries_equal_sympy(model):
    # What derive.linearize did before: LUsolve, then cancel and factor each entry.
    ss = nonlinear_state_space(model)
    m0 = ss.mass_matrix.subs(OPERATING_POINT)
    for variables in (X, U, DIST):
        jac = ss.forcing.jacobian(sp.Matrix(variables)).subs(OPERATING_POINT)
        fast = rational.solve(m0, jac)
        slow = m0.LUsolve(jac)
        for a, b in zip(fast, slow):
            # factor keeps the value, so equal forms mean equal entries as well
            assert _same(rational.factor(a), sp.factor(sp.cancel(b)))


@pytest.mark.parametrize("model", ["physics", "paper", "paper-independent"])
def test_factor_of_forcing_and_mass_equals_sympy(model):
    ss = nonlinear_state_space(model)
    for e in list(ss.forcing) + list(ss.mass_matrix):
        assert _same(rational.factor(e), sp.factor(e))
        assert _same(rational.factor(e), rational.factor(e))     # again, from the kept factorisation


def test_at_values_equals_subs_bit_for_bit():
    ss = nonlinear_state_space("paper")
    M = ss.mass_matrix.subs(OPERATING_POINT).row_join(ss.forcing.jacobian(sp.Matrix(X)).subs(OPERATING_POINT))
    values = {**reference_robot(), omega: 0.7}
    fast = np.array(at_values(M, values), dtype=float)
    slow = np.array(M.subs(values), dtype=float)
    assert np.array_equal(fast, slow)
