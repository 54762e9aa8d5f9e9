"""twip_sin and twip_cos (generated/c/twip_sincos.h) against 50-digit arithmetic (mpmath) and libm.

The generated double C (scalar steps and the lane kernel) calls these instead of libm's sin and
cos, so that both paths agree bit for bit.  The bound stated in the header: below 1 ulp of the
exact value for |x| <= 2^20 pi/2; sin^2 + cos^2 within 3 ulp of 1.
"""

from __future__ import annotations

import mpmath
import numpy as np

from twip_codegen.model.native import as_double_ptr, library


def _sincos(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x = np.ascontiguousarray(x, dtype=float)
    s, c = np.empty_like(x), np.empty_like(x)
    library().twip_rt_sincos(len(x), as_double_ptr(x), as_double_ptr(s), as_double_ptr(c))
    return s, c


def _arguments() -> np.ndarray:
    rng = np.random.default_rng(5)
    near = [np.nextafter(k * np.pi / 2, side) for k in range(-200, 201) for side in (-np.inf, np.inf)]
    return np.concatenate([
        np.linspace(-2.0, 2.0, 4001),                 # what the plant sees (|theta_p| < pi/2, RK4 stages)
        rng.uniform(-8, 8, 3000), rng.uniform(-1e5, 1e5, 1500), rng.uniform(-1.6e6, 1.6e6, 500),
        near, np.arange(-200, 201) * (np.pi / 2),      # the hardest reductions
        10.0 ** -np.arange(1.0, 300.0, 7.0), [0.0, 1e-310]])


def _ulps(got: np.ndarray, args: np.ndarray, fn) -> np.ndarray:
    """|got - fn(args)| in units in the last place of the exact value (mpmath, 50 digits)."""
    mpmath.mp.dps = 50
    out = np.empty(len(got))
    for i, (g, a) in enumerate(zip(got, args)):
        exact = fn(mpmath.mpf(float(a)))
        ulp = np.spacing(abs(float(exact))) or 5e-324
        out[i] = float(abs(mpmath.mpf(float(g)) - exact)) / ulp
    return out


def test_sin_and_cos_are_within_one_ulp_of_the_exact_values():
    x = _arguments()
    s, c = _sincos(x)
    err_s = _ulps(s, x, mpmath.sin)
    err_c = _ulps(c, x, mpmath.cos)
    print(f"twip_sin worst {err_s.max():.3f} ulp, twip_cos worst {err_c.max():.3f} ulp over {len(x)} arguments")
    assert err_s.max() < 1.0 and err_c.max() < 1.0
    # against libm (glibc): within 2 ulp of its value
    assert np.all(np.abs(s - np.sin(x)) <= 2 * np.spacing(np.abs(np.sin(x))) + 1e-300)
    assert np.all(np.abs(c - np.cos(x)) <= 2 * np.spacing(np.abs(np.cos(x))) + 1e-300)


def test_pythagoras_and_the_special_values():
    x = np.random.default_rng(6).uniform(-10, 10, 20000)
    s, c = _sincos(x)
    assert np.abs(s * s + c * c - 1).max() <= 3 * np.finfo(float).eps
    s, c = _sincos(np.array([np.inf, -np.inf, np.nan]))
    assert np.all(np.isnan(s)) and np.all(np.isnan(c))
    s, c = _sincos(np.array([0.0]))
    assert s[0] == 0.0 and c[0] == 1.0
    # odd and even: the reduction and the polynomials are symmetric
    x = np.linspace(0, 7, 1001)
    s, c = _sincos(x)
    s_neg, c_neg = _sincos(-x)
    np.testing.assert_array_equal(s_neg[1:], -s[1:])
    np.testing.assert_array_equal(c_neg, c)
