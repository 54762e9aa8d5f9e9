"""One-state calls from Python (issue 14): Plant.rhs, Plant.jacobian, CompiledLaw.step and the
solve_ivp adaptor Plant.ode, each on the fast path against an independent computation: the batched
C entry points (another call path into the same generated code), the ctypes fallback, SymPy's
lambdified model and the general control_step.  Speed is measured in `make bench`, not here."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate
import sympy as sp

import twip_codegen as twip
from derive.eliminate import DIST, U, X, nonlinear_state_space
from derive.symbols import PARAMETERS
from tests.conftest import IN_CI
from twip_codegen.control import SlidingMode
from twip_codegen.model import native
from twip_codegen.model.native import PLANT_KINDS, CompiledLaw, as_double_ptr, control_step, library


@pytest.fixture(scope="module")
def plant():
    return twip.Plant("nxtway-gs", "physics")


def _states(n, seed=5):
    rng = np.random.default_rng(seed)
    x = rng.normal(0, 0.3, (n, 6))
    u = rng.normal(0, 3.0, (n, 2))
    d = rng.normal(0, 0.5, (n, 3))
    return x, u, d


def _batched_rhs(plant, x, u, d):
    n = len(x)
    out = np.zeros((n, 6))
    p = np.ascontiguousarray(np.tile(plant.parameter_vector, (n, 1)))
    library().twip_rt_dynamics(PLANT_KINDS["physics"], n, as_double_ptr(p), as_double_ptr(x), as_double_ptr(u),
                               as_double_ptr(d), as_double_ptr(out))
    return out


def test_the_extension_is_built_where_headers_exist():
    # CI has Python.h: there the fast path must not silently fall back to ctypes.
    if IN_CI or native._python_include() is not None:
        assert native.fast_extension() is not None


@pytest.mark.parametrize("path", ["extension", "ctypes"])
def test_one_state_rhs_equals_the_batched_entry_point(plant, path, monkeypatch):
    if path == "ctypes":
        monkeypatch.setattr(native, "fast_extension", lambda: None)
        plant = twip.Plant("nxtway-gs", "physics")
    assert (plant._block.extension is None) == (path == "ctypes")
    # The one-state path runs the prepared function (twip_prepare once per plant), the batched
    # entry point the full-parameter one: equal to rounding (1e-12 of the largest entry, as the
    # generated code's own test of the split; bit-identical at -O2 here).
    x, u, d = _states(20)
    want = _batched_rhs(plant, x, u, d)
    want_no_d = _batched_rhs(plant, x, u, np.zeros_like(d))
    tol = 1e-12 * np.abs(want).max()
    got = np.array([plant.rhs(x[i], u[i], d[i]) for i in range(len(x))])
    # d omitted after a call with d: zero, not the previous call's d
    got_no_d = np.array([(plant.rhs(x[i], u[i], d[i]), plant.rhs(x[i], u[i]))[1] for i in range(len(x))])
    np.testing.assert_allclose(got, want, rtol=0, atol=tol)
    np.testing.assert_allclose(got_no_d, want_no_d, rtol=0, atol=tol)
    assert np.abs(want - want_no_d).max() > 1e3 * tol
    # the result is a new array each call, not a buffer a later call overwrites
    a = plant.rhs(x[0], u[0])
    plant.rhs(x[1], u[1])
    np.testing.assert_array_equal(a, got_no_d[0])


def test_unsuitable_arrays_take_the_general_path(plant):
    x, u, d = _states(3)
    want = np.array([plant.rhs(x[i], u[i], d[i]) for i in range(3)])    # the fast path
    tol = dict(rtol=0, atol=1e-12 * np.abs(want).max())                # prepared vs full: rounding
    strided = np.zeros((6, 2))
    strided[:, 0] = x[0]
    np.testing.assert_allclose(plant.rhs(strided[:, 0], u[0], d[0]), want[0], **tol)  # not contiguous
    np.testing.assert_allclose(plant.rhs(list(x[0]), tuple(u[0]), list(d[0])), want[0], **tol)
    ints = np.array([0, 0, 1, 0, 0, 0])                                              # not float64
    np.testing.assert_allclose(plant.rhs(ints, u[0]), plant.rhs(ints.astype(float), u[0]), **tol)
    np.testing.assert_allclose(plant.rhs(x, u, d), want, **tol)                        # a batch
    with pytest.raises(twip.InputError, match="x must have shape"):
        plant.rhs(np.zeros(5), u[0])


def test_jacobian_extension_equals_ctypes_and_differences(plant, monkeypatch):
    x, u, d = _states(5, seed=9)
    fast = [plant.jacobian(x[i], u[i], d[i]) for i in range(5)]
    monkeypatch.setattr(native, "fast_extension", lambda: None)
    slow_plant = twip.Plant("nxtway-gs", "physics")
    for i in range(5):
        dfdx, dfdu = slow_plant.jacobian(x[i], u[i], d[i])
        np.testing.assert_array_equal(fast[i][0], dfdx)
        np.testing.assert_array_equal(fast[i][1], dfdu)
        # against central differences of rhs (an independent derivative)
        h = 1e-6
        num = np.column_stack([(plant.rhs(x[i] + h * e, u[i], d[i]) - plant.rhs(x[i] - h * e, u[i], d[i]))
                               / (2 * h) for e in np.eye(6)])
        np.testing.assert_allclose(dfdx, num, rtol=1e-5, atol=1e-5 * np.abs(num).max())


def test_compiled_law_steps_like_control_step():
    design = twip.Plant("nxtway-gs", "physics-linear")
    law = twip.IntegralSlidingMode(SlidingMode.design(design), dt=1e-3).law()   # has a state
    x, _, _ = _states(30, seed=2)
    fast = CompiledLaw(law)
    state = None
    for xi in x:
        u_want, sigma_want, status_want, state = control_step(law, xi, state)
        np.testing.assert_array_equal(fast.step(xi), u_want)
        np.testing.assert_array_equal(fast.sigma, sigma_want)
        assert fast.status == status_want
    fast.reset()
    np.testing.assert_array_equal(fast.step(x[0]), control_step(law, x[0])[0])
    bad = x[0].copy()
    bad[2] = np.nan
    assert np.all(fast.step(bad) == 0) and fast.status == 1


def test_ode_adaptor_integrates_like_the_sympy_model(plant):
    # solve_ivp on Plant.ode against solve_ivp on SymPy's lambdified equations (no shared code
    # with the generated C), same method and tolerances: the two trajectories agree to the
    # integrator's tolerance.
    ss = nonlinear_state_space("physics")
    f = sp.lambdify(list(X) + list(U) + list(DIST) + [p.symbol for p in PARAMETERS], list(ss.rhs), "math")
    p = plant.parameter_vector
    K = np.array([[-0.5, -1.2, -30.0, -3.0, -0.8, -0.4], [-0.5, -1.2, -30.0, -3.0, 0.8, 0.4]])

    def feedback(t, x):
        return np.clip(-K @ x, -8, 8)

    d = [0.1, -0.05, 0.2]
    x0 = np.array([0.0, 0.1, 0.05, 0.0, 0.0, 0.1])
    kw = dict(method="DOP853", rtol=1e-10, atol=1e-12)
    t_eval = np.linspace(0, 1.0, 11)
    ours = scipy.integrate.solve_ivp(plant.ode(feedback, d), (0, 1.0), x0, t_eval=t_eval, **kw)
    ref = scipy.integrate.solve_ivp(lambda t, x: f(*x, *feedback(t, x), *d, *p), (0, 1.0), x0,
                                    t_eval=t_eval, **kw)
    assert ours.success and ref.success
    scale = np.abs(ref.y).max()
    np.testing.assert_allclose(ours.y, ref.y, rtol=0, atol=1e-8 * scale)
    # a held input: the same adaptor with u constant, against the lambdified model
    t_eval = np.linspace(0, 0.2, 5)
    held = scipy.integrate.solve_ivp(plant.ode([1.0, 0.5]), (0, 0.2), x0, t_eval=t_eval, **kw)
    ref_held = scipy.integrate.solve_ivp(lambda t, x: f(*x, 1.0, 0.5, 0, 0, 0, *p), (0, 0.2), x0,
                                         t_eval=t_eval, **kw)
    np.testing.assert_allclose(held.y, ref_held.y, rtol=0, atol=1e-8 * np.abs(ref_held.y).max())
    with pytest.raises(twip.InputError, match="u must have 2"):
        plant.ode([1.0])
