"""Controller design values against independent computations, on the preset and random robots.

LQR against ``scipy.linalg.solve_continuous_are`` with the documented Bryson weights; the
designed sliding surface against its stated structure and poles (eigenvalues of
``(I - B (CB)^-1 C) A`` with numpy); the compiled law against ``sat(-K x - M k sigma/(|sigma|+phi))``
past the voltage limit; the sensor-noise path as ``u[k] = law(x[k] + noise[k])``.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.signal

import twip_codegen as twip
from twip_codegen.control import LQR, SlidingMode
from twip_codegen.core.defaults import DEFAULT_POLES, DEFAULT_YAW_POLE

from .test_independent_physics import random_robot

# Bryson's rule as documented in control.LQR: the largest acceptable value of each state and input.
BRYSON_STATE = np.array([0.1, 0.5, 0.1, 1.0, 0.2, 1.0])   # m, m/s, rad, rad/s, rad, rad/s


def plants():
    rng = np.random.default_rng(10)
    robots = [twip.load_robot("nxtway-gs")] + [random_robot(rng, f"random{i}") for i in range(4)]
    return [twip.Plant(r, "physics-linear") for r in robots]


PLANTS = plants()
IDS = [p.robot.name for p in PLANTS]


def law_by_hand(law, x):
    """``u = sat(-K x - M k sigma / (|sigma| + phi))`` (sliding mode) or ``sat(-K x)`` (linear)
    for states (N, 6); returns u and sigma (None for the linear law)."""
    if law.kind == "linear":
        return np.clip(-x @ law.K.T, -law.u_max, law.u_max), None
    sigma = x @ law.C.T
    u = -x @ law.K.T - (sigma / (np.abs(sigma) + law.boundary_layer) * law.reaching_gain) @ law.M.T
    return np.clip(u, -law.u_max, law.u_max), sigma


@pytest.mark.parametrize("plant", PLANTS, ids=IDS)
def test_lqr_gain_equals_the_riccati_solution_with_brysons_weights(plant):
    # The discrete LQR at dt: SciPy's ZOH (cont2discrete) and discrete Riccati solver, independent
    # of python-control's dlqr and of the runtime's own ZOH.
    A, B = plant.linearize()
    Q = np.diag(1 / BRYSON_STATE**2)
    R = np.eye(2) / plant.robot.voltage_limit**2        # Bryson's input weight from the limit
    for dt in (1e-3, 5e-3, 1e-2):
        Phi, G, *_ = scipy.signal.cont2discrete((A, B, np.eye(6), np.zeros((6, 2))), dt, method="zoh")
        P = scipy.linalg.solve_discrete_are(Phi, G, Q, R)
        K = np.linalg.solve(R + G.T @ P @ G, G.T @ P @ Phi)
        lqr = LQR(plant, dt)
        np.testing.assert_allclose(lqr.K, K, rtol=1e-6, atol=1e-9 * np.abs(K).max())
        assert lqr.stable and np.all(np.abs(np.linalg.eigvals(Phi - G @ K)) < 1)
    # As dt -> 0 the gains tend to the continuous LQR's (the same weights).
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    np.testing.assert_allclose(LQR(plant, 1e-5).K, np.linalg.solve(R, B.T @ P), rtol=2e-2,
                               atol=2e-2 * np.abs(np.linalg.solve(R, B.T @ P)).max())


@pytest.mark.parametrize("plant", PLANTS, ids=IDS)
def test_lqr_input_weight_follows_the_voltage_limit(plant):
    A, B = plant.linearize()
    for u_max in (4.0, 12.0):
        lqr = LQR(plant, 1e-3, u_max=u_max)
        np.testing.assert_allclose(lqr.R, np.eye(2) / u_max**2)
        assert lqr.law().u_max == u_max
    assert np.abs(LQR(plant, 1e-3, u_max=4.0).K).max() < np.abs(LQR(plant, 1e-3, u_max=12.0).K).max()


@pytest.mark.parametrize("plant", PLANTS, ids=IDS)
def test_designed_surface_has_its_stated_structure_and_poles(plant):
    smc = SlidingMode.design(plant)
    C, A, B = smc.C, *plant.linearize()
    # Row 1 acts on forward/pitch only and is scaled to theta_p_dot = 1; row 2 is
    # -yaw_pole delta + delta_dot.
    np.testing.assert_array_equal(C[0, 4:], 0)
    assert C[0, 3] == 1.0
    np.testing.assert_array_equal(C[1], [0, 0, 0, 0, -DEFAULT_YAW_POLE, 1])
    # Sliding dynamics (20): x_dot = (I - B (CB)^-1 C) A x; on sigma = 0 its nonzero eigenvalues
    # are the three poles and the yaw pole (the other two are zero: sigma itself).
    CB = C @ B
    ev = np.linalg.eigvals((np.eye(6) - B @ np.linalg.solve(CB, C)) @ A)
    ev = ev[np.argsort(np.abs(ev))]
    np.testing.assert_allclose(ev[:2], 0, atol=1e-6 * np.abs(ev).max())
    want = np.sort_complex(np.array([*DEFAULT_POLES, DEFAULT_YAW_POLE], dtype=complex))
    np.testing.assert_allclose(np.sort_complex(ev[2:]), want, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(smc.eigenvalues, want, rtol=1e-6, atol=1e-8)
    # The equivalent control (19) of the compiled gains: K = (CB)^-1 C A, M = (CB)^-1.
    np.testing.assert_allclose(smc.M, np.linalg.inv(CB), rtol=1e-10, atol=1e-12 * np.abs(smc.M).max())
    KA = np.linalg.solve(CB, C @ A)
    np.testing.assert_allclose(smc.K, KA, rtol=1e-10, atol=1e-12 * np.abs(KA).max())


def test_paper_surface_eigenvalues_from_numpy():
    plant = PLANTS[0]
    smc = SlidingMode.paper(plant)
    A, B = plant.linearize()
    ev = np.linalg.eigvals((np.eye(6) - B @ np.linalg.solve(smc.C @ B, smc.C)) @ A)
    ev = np.sort_complex(ev[np.argsort(np.abs(ev))][2:])
    np.testing.assert_allclose(smc.eigenvalues, ev, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("which", ["lqr", "smc-designed"])
def test_law_saturates_at_the_voltage_limit(which):
    plant = PLANTS[0]
    u_max = 1.5
    ctrl = LQR(plant, u_max=u_max) if which == "lqr" else SlidingMode.design(plant, u_max=u_max)
    law = ctrl.law()
    assert law.u_max == u_max
    x0 = np.array([0.3, 0.5, 0.25, 0.0, 0.2, 0.0])
    res = twip.simulate(plant, ctrl, x0, t_end=2.0, dt=1e-3)
    u = res.u[np.all(np.isfinite(res.u), axis=1)]
    assert np.abs(u).max() <= u_max
    assert np.mean(np.abs(u) == u_max) > 0.01           # the limit is reached, not just respected
    x = res.x[: len(u)]
    want, sigma = law_by_hand(law, x)
    assert np.abs(-x[:1] @ law.K.T).max() > 3 * u_max    # the unsaturated law asks for more
    np.testing.assert_allclose(u, want, rtol=1e-9, atol=1e-12)
    if sigma is not None:
        np.testing.assert_allclose(res.sigma[: len(u)], sigma, rtol=1e-9, atol=1e-12)


def test_lqr_respects_the_robots_voltage_limit_by_default():
    plant = PLANTS[0]
    assert LQR(plant).law().u_max == plant.robot.voltage_limit == 8.0


@pytest.mark.parametrize("which", ["lqr", "smc-designed"])
def test_noise_enters_the_law_as_measured_state(which):
    plant = PLANTS[0]
    ctrl = LQR(plant) if which == "lqr" else SlidingMode.design(plant)
    rng = np.random.default_rng(5)
    n = 500
    noise = rng.standard_normal((2, n, 6)) * np.array([1e-3, 1e-2, 2e-3, 2e-2, 1e-3, 1e-2])
    x0 = np.array([[0, 0.1, 0, 0, 0, 0], [0, -0.05, 0.02, 0, 0.01, 0]])
    res = twip.simulate(plant, ctrl, x0, t_end=n * 1e-3, dt=1e-3, noise=noise)
    law = ctrl.law()
    for i in range(2):
        want, sigma = law_by_hand(law, res.x[i, :n] + noise[i])
        np.testing.assert_allclose(res.u[i, :n], want, rtol=1e-9, atol=1e-12)
        if sigma is not None:
            np.testing.assert_allclose(res.sigma[i, :n], sigma, rtol=1e-9, atol=1e-12)
        # ...and the noise matters: the law of the true state is different.
        assert np.abs(law_by_hand(law, res.x[i, :n])[0] - want).max() > 1e-3
