"""The identification's model (issue #36): the CasADi transcription of the ``physics`` model against
the compiled generated dynamics, and its compiled RK4 map against CasADi's own evaluation of it.

Two independent computations each: the generated C of ``derive/`` (``Plant.rhs``) and the expression
built from ``generated/MODEL.md`` in :mod:`twip_codegen.identify.model`; the CasADi SX machine and
the cached compiled library (:mod:`twip_codegen.identify.compiled`); the RK4 map and the toolkit's
own simulation (``Plant`` integrated by ``scipy``) over one control period.
"""

from __future__ import annotations

import numpy as np
import pytest

ca = pytest.importorskip("casadi")

import twip_codegen as twip  # noqa: E402
from twip_codegen.identify.compiled import step_functions  # noqa: E402
from twip_codegen.identify.model import physics_rhs  # noqa: E402
from twip_codegen.identify.sampler import perturbed_robot  # noqa: E402

RHS_RTOL = 1e-12          # same formula, two codings: rounding only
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
