"""The identification's model (issue #36): the serialized CasADi dynamics of ``generated/`` against
the compiled generated C, and its compiled RK4 map against CasADi's own evaluation of it.

Two computations each: the generated C (``Plant.rhs``, the runtime library) and the same SX function
serialized by ``make derive`` (``generated/casadi/twip_dynamics.casadi``), loaded by
:mod:`twip_codegen.identify.model` and evaluated by CasADi (values, and its parameter Jacobian
against finite differences of the C); the CasADi SX machine and the cached compiled library
(:mod:`twip_codegen.identify.compiled`); the RK4 map and the toolkit's own simulation (``Plant``
integrated by ``scipy``) over one control period.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest

ca = pytest.importorskip("casadi")

import twip_codegen as twip  # noqa: E402
from twip_codegen.identify import model as id_model  # noqa: E402
from twip_codegen.identify.compiled import step_functions  # noqa: E402
from twip_codegen.identify.model import dynamics_function, physics_rhs  # noqa: E402
from twip_codegen.identify.sampler import perturbed_robot  # noqa: E402
from twip_codegen.model.generated import generated_dir, manifest  # noqa: E402
from twip_codegen.model.native import PLANT_KINDS, as_double_ptr, library  # noqa: E402

RHS_RTOL = 1e-12          # the same SX function, as generated C and in CasADi's SX machine: rounding only
JAC_FD_STEP = 1e-5        # central differences: relative step per parameter (about eps^(1/3))
JAC_FD_RTOL = 1e-7        # their truncation (~step^2, 1e-9 measured here) and rounding (~eps/step) errors, x100
COMPILED_RTOL = 1e-12     # the same SX function, compiled and interpreted
RK4_RTOL = 1e-5           # RK4 with 8 steps over 4 ms against an adaptive integration (tol 1e-11)
RK4_ORDER_RATIO = 50      # 2 -> 8 steps: a fourth-order error falls by about 4^4 = 256


def _robots():
    rng = np.random.default_rng(36)
    return [twip.load_robot(n) for n in ("nxtway-gs", "ev3way-et", "caltech-segway")] + \
        [perturbed_robot("nxtway-gs", rng, name=f"random{i}") for i in range(3)]


@pytest.mark.parametrize("robot", _robots(), ids=lambda r: r.name)
def test_the_casadi_model_is_the_generated_dynamics(robot):
    x, u, p = ca.SX.sym("x", 6), ca.SX.sym("u", 2), ca.SX.sym("p", len(robot.vector()))
    f = ca.Function("f", [x, u, p], [physics_rhs(x, u, p)])
    plant = twip.Plant(robot)
    rng = np.random.default_rng(7)
    for _ in range(20):
        xs = rng.normal(size=6) * [0.3, 0.5, 0.4, 2.0, 1.0, 2.0]
        us = rng.normal(size=2) * 5
        want = plant.rhs(xs, us)
        got = np.array(f(xs, us, robot.vector())).ravel()
        np.testing.assert_allclose(got, want, rtol=RHS_RTOL, atol=RHS_RTOL * np.abs(want).max())


def _c_dynamics(P, x, u, d=None):
    """The compiled generated C dynamics (``twip_rt_dynamics``, the physics model) for each row of
    ``P`` (parameter vectors, unvalidated) at one state and input."""
    P = np.ascontiguousarray(np.atleast_2d(P), dtype=float)
    n, d = len(P), np.zeros(3) if d is None else d
    xs, us, ds = (np.ascontiguousarray(np.broadcast_to(a, (n, a.size)), dtype=float) for a in (x, u, d))
    out = np.zeros((n, 6))
    library().twip_rt_dynamics(PLANT_KINDS["physics"], n, as_double_ptr(P), as_double_ptr(xs),
                               as_double_ptr(us), as_double_ptr(ds), as_double_ptr(out))
    return out


def test_the_loaded_function_is_the_generated_one():
    f = dynamics_function()
    entry = manifest()["serialized"]["dynamics"]
    assert f is dynamics_function()                                   # loaded once
    assert f.name() == entry["function"] == "twip_cas_dynamics" and f.class_name() == "SXFunction"
    assert f.name_in() == ["x", "u", "d", "p"] and f.name_out() == ["xdot"]
    assert (generated_dir() / entry["file"]).is_file() and entry["file"] in manifest()["files"]
    rng = np.random.default_rng(11)
    robot = perturbed_robot("nxtway-gs", rng, name="d")
    for _ in range(5):                                                # with a disturbance too
        xs, us, ds = rng.normal(size=6) * 0.5, rng.normal(size=2) * 4, rng.normal(size=3)
        want = _c_dynamics(robot.vector(), xs, us, ds)[0]
        got = np.array(f(xs, us, ds, robot.vector())).ravel()
        np.testing.assert_allclose(got, want, rtol=RHS_RTOL, atol=RHS_RTOL * np.abs(want).max())


def test_the_parameter_jacobian_matches_finite_differences_of_the_c():
    rng = np.random.default_rng(2036)
    robot = perturbed_robot("nxtway-gs", rng, name="jac")
    p0 = robot.vector()
    xs = rng.normal(size=6) * [0.3, 0.5, 0.4, 2.0, 1.0, 2.0]
    us = rng.normal(size=2) * 5
    x, u, p = ca.SX.sym("x", 6), ca.SX.sym("u", 2), ca.SX.sym("p", p0.size)
    jac = ca.Function("dfdp", [x, u, p], [ca.jacobian(physics_rhs(x, u, p), p)])
    got = np.array(jac(xs, us, p0))
    # a zero parameter (the presets' floor friction) gets the step of 1e-3, its typical size in SI units
    steps = JAC_FD_STEP * np.maximum(np.abs(p0), 1e-3)
    P = np.concatenate([p0 + np.diag(steps), p0 - np.diag(steps)])
    f = _c_dynamics(P, xs, us)
    want = ((f[:p0.size] - f[p0.size:]) / (2 * steps[:, None])).T         # (6, n_p)
    scale = np.abs(want).max(axis=1, keepdims=True)                        # per state row: its own units
    assert (scale[[1, 3, 5]] > 0).all()                                    # the accelerations depend on p
    worst = (np.abs(got - want) / (np.abs(want) + scale + (scale == 0))).max()
    assert worst <= JAC_FD_RTOL, (worst, got, want)


def test_a_tree_without_the_serialized_dynamics_is_a_clear_error(tmp_path, monkeypatch):
    copy = tmp_path / "generated"
    shutil.copytree(generated_dir(), copy)
    shutil.rmtree(copy / "casadi")
    monkeypatch.setenv("TWIP_GENERATED", str(copy))
    manifest.cache_clear()
    id_model.dynamics_function.cache_clear()
    try:
        with pytest.raises(twip.BuildError, match="twip_dynamics.casadi is missing.*TWIP_GENERATED"):
            physics_rhs(ca.SX.sym("x", 6), ca.SX.sym("u", 2), ca.SX.sym("p", len(manifest()["parameters"])))
    finally:
        manifest.cache_clear()
        id_model.dynamics_function.cache_clear()


def test_the_compiled_rk4_map_and_its_jacobians_equal_casadis_own():
    robot = _robots()[3]
    n_p = len(robot.vector())
    step_c, jac_c = step_functions(n_p, 2, True)
    step_s, jac_s = step_functions(n_p, 2, False)
    assert "External" in jac_c.class_name() or jac_c.is_a("External")
    rng = np.random.default_rng(3)
    for _ in range(5):
        args = [rng.normal(size=6) * 0.3, rng.normal(size=2) * 4, 0.004, robot.vector()]
        np.testing.assert_allclose(np.array(step_c(*args)), np.array(step_s(*args)), rtol=COMPILED_RTOL)
        for a, b in zip(jac_c(*args), jac_s(*args)):
            np.testing.assert_allclose(np.array(a), np.array(b), rtol=COMPILED_RTOL, atol=1e-14)


def test_the_rk4_map_follows_the_plant_over_one_period():
    from scipy.integrate import solve_ivp
    robot = _robots()[4]
    plant = twip.Plant(robot)
    x0, u = np.array([0.01, 0.2, 0.05, -0.3, 0.1, 0.5]), np.array([1.5, -0.7])
    want = solve_ivp(plant.ode(u), (0, 0.004), x0, rtol=1e-11, atol=1e-13).y[:, -1]
    errors = {}
    for substeps in (2, 8):
        step, _ = step_functions(len(robot.vector()), substeps, False)
        got = np.array(step(x0, u, 0.004, robot.vector())).ravel()
        errors[substeps] = np.abs(got - want).max()
    assert errors[8] < RK4_RTOL * np.abs(want).max(), errors
    assert errors[2] > RK4_ORDER_RATIO * errors[8], errors       # the scheme is RK4, not a cruder one
