"""Closed-loop simulation, controllers and metrics, each against an independent computation."""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import sympy as sp

import twip_codegen as twip
from derive.eliminate import DIST, U, X, nonlinear_state_space
from derive.symbols import PARAMETERS
from twip_codegen.control import LQR, SlidingMode, Uncontrolled
from twip_codegen.sim.metrics import response_metrics, settling_time
from twip_codegen.sim.simulate import simulate


@pytest.fixture(scope="module")
def plant():
    return twip.Plant("nxtway-gs", "physics")


def numpy_law(ctrl, x):
    law = ctrl.law()
    s = law.C @ x
    u = -law.K @ x - law.M @ (law.reaching_gain * s / (np.abs(s) + law.boundary_layer))
    return np.clip(u, -law.u_max, law.u_max)


def test_simulation_agrees_with_scipy_on_the_sympy_model(plant):
    ss = nonlinear_state_space("physics")
    f = sp.lambdify(list(X) + list(U) + list(DIST) + [p.symbol for p in PARAMETERS], list(ss.rhs), "math")
    p = plant.parameter_vector
    ctrl = SlidingMode.design(plant)
    x0 = np.array([0.02, 0.1, -0.05, 0.2, 0.1, -0.3])
    dt, n = 1e-3, 1500
    res = simulate(plant, ctrl, x0, t_end=n * dt, dt=dt, substeps=10)
    assert not res.fell
    x = x0.copy()
    worst = 0.0
    for k in range(n):
        u = numpy_law(ctrl, x)
        # Same law on two trajectories that differ by < 1e-9, times gains of ~100 V per unit.
        np.testing.assert_allclose(res.u[k], u, rtol=1e-7, atol=1e-7)
        sol = scipy.integrate.solve_ivp(lambda t, z, u=u: f(*z, *u, 0, 0, 0, *p), (0, dt), x,
                                        method="DOP853", rtol=1e-12, atol=1e-12)
        x = sol.y[:, -1]
        worst = max(worst, np.abs(res.x[k + 1] - x).max())
    # RK4 with h = 0.1 ms on dynamics whose fastest mode is ~165 1/s: local error
    # ~(165 h)^5/120 = 1e-11 relative per step, over 15000 steps.
    assert worst < 1e-8, worst


def test_linear_uncontrolled_matches_matrix_exponential():
    plant = twip.Plant("nxtway-gs", "physics-linear")
    A, _ = plant.linearize()
    x0 = np.array([0, 0.1, 0.01, 0, 0, 0.2])
    h = 1e-3
    res = simulate(plant, Uncontrolled(), x0, t_end=0.2, dt=h)
    # RK4 on a linear system is exactly x_{k+1} = P(hA) x_k with P the 4th-order Taylor polynomial.
    Z = h * A
    P = np.eye(6) + Z + Z @ Z / 2 + Z @ Z @ Z / 6 + Z @ Z @ Z @ Z / 24
    for k in (50, 100, 200):
        exact = scipy.linalg.expm(A * res.t[k]) @ x0
        np.testing.assert_allclose(res.x[k], np.linalg.matrix_power(P, k) @ x0, rtol=1e-11, atol=1e-14)
        # and against the exact flow: RK4's error at h*|lambda| = 0.16 (the -162 1/s mode)
        np.testing.assert_allclose(res.x[k], exact, rtol=1e-4, atol=1e-9)


def test_disturbance_impulse_response_in_the_linear_case():
    plant = twip.Plant("nxtway-gs", "physics-linear")
    A, E = plant.linearize()[0], plant.disturbance_matrix
    dt, width, force = 1e-3, 0.01, 2.0
    push = lambda t: [0.0, 0.0, force if t < width else 0.0]  # noqa: E731
    res = simulate(plant, Uncontrolled(), np.zeros(6), t_end=0.1, dt=dt, disturbance=push)
    # x(t) = integral_0^width expm(A (t - s)) E d ds = A^-1 (expm(A t) - expm(A (t - width))) E d
    # (A is singular: integrate numerically instead).
    for k in (20, 50, 100):
        t = res.t[k]
        s = np.linspace(0, width, 2001)
        integrand = np.array([scipy.linalg.expm(A * (t - si)) @ E @ [0, 0, force] for si in s])
        want = np.trapezoid(integrand, s, axis=0)
        np.testing.assert_allclose(res.x[k], want, rtol=1e-4, atol=1e-9)


def test_batch_equals_single_runs(plant):
    ctrl = SlidingMode.design(plant)
    x0 = np.array([[0, 0.1, 0, 0, 0, 0], [0, -0.2, 0.05, 0, 0.1, 0], [0.1, 0, -0.1, 0.5, 0, 0]])
    batch = simulate(plant, ctrl, x0, t_end=2.0, dt=1e-3)                # the lanes (a batch's default)
    scalar = simulate(plant, ctrl, x0, t_end=2.0, dt=1e-3, lanes=False)   # one at a time on the threads
    for i in range(3):
        one = simulate(plant, ctrl, x0[i], t_end=2.0, dt=1e-3)
        np.testing.assert_array_equal(batch.x[i], one.x)
        np.testing.assert_array_equal(scalar.x[i], one.x)


def test_fall_is_detected_and_not_integrated_through(plant):
    res = simulate(plant, Uncontrolled(), [0, 0, 0.1, 0, 0, 0], t_end=5.0, dt=1e-3)
    assert res.fell and 0 < res.fall_time < 5.0
    k = int(round(res.fall_time / 1e-3))
    assert abs(res.x[k, 2]) >= np.pi / 2 and abs(res.x[k - 1, 2]) < np.pi / 2
    assert np.all(np.isnan(res.x[k + 1:]))


def test_designed_surface_places_the_requested_poles(plant):
    poles = (-2.0, -3.0 + 1.0j, -3.0 - 1.0j)
    ctrl = SlidingMode.design(plant, poles=poles, yaw_pole=-4.0)
    np.testing.assert_allclose(np.sort_complex(ctrl.eigenvalues),
                               np.sort_complex(np.array([*poles, -4.0])), atol=1e-8)
    assert ctrl.stable
    # The same eigenvalues, computed the other way: nonzero eigenvalues of (I - B (CB)^-1 C) A.
    A, B, C = ctrl.A, ctrl.B, ctrl.C
    ev = np.linalg.eigvals((np.eye(6) - B @ np.linalg.solve(C @ B, C)) @ A)
    ev = ev[np.abs(ev) > 1e-6]
    np.testing.assert_allclose(np.sort_complex(ev), np.sort_complex(ctrl.eigenvalues), atol=1e-6)


def test_designed_smc_balances_and_paper_smc_falls(plant):
    x0 = [0, 0.1, 0, 0, 0, 0]
    good = response_metrics(simulate(plant, SlidingMode.design(plant), x0, 15.0, 1e-3))
    assert not good["fell"] and good["angle_settling_time"] < 10 and good["max_voltage"] <= 8
    paper = SlidingMode.paper(plant)
    assert not paper.stable
    np.testing.assert_allclose(np.sort(paper.eigenvalues.real)[-1], 0.40, atol=0.01)
    assert simulate(plant, paper, x0, 15.0, 1e-3).fell


def test_lqr_matches_python_control_closed_loop():
    plant = twip.Plant("nxtway-gs", "physics-linear")
    dt = 1e-4
    lqr = LQR(plant, dt, u_max=np.inf)
    A, B = plant.linearize()
    # The exact zero-order-hold discretisation (python-control's c2d) under u_k = -K x_k, with
    # the reference gain computed here, from SciPy's discrete Riccati solver and the documented
    # Bryson weights (R from the robot's 8 V), not taken from the controller under test.
    dsys = control.c2d(control.ss(A, B, np.eye(6), 0), dt, method="zoh")
    Q = np.diag(1 / np.array([0.1, 0.5, 0.1, 1.0, 0.2, 1.0]) ** 2)
    R = np.eye(2) / 8.0**2
    P = scipy.linalg.solve_discrete_are(dsys.A, dsys.B, Q, R)
    K = np.linalg.solve(R + dsys.B.T @ P @ dsys.B, dsys.B.T @ P @ dsys.A)
    x0 = np.array([0, 0.1, 0.02, 0, 0.05, 0])
    res = simulate(plant, lqr, x0, t_end=0.5, dt=dt)
    Acl = dsys.A - dsys.B @ K
    x = x0.copy()
    for k in range(1, len(res.t)):
        x = Acl @ x
        if k % 500 == 0:
            np.testing.assert_allclose(res.x[k], x, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("zeta, wn", [(0.3, 2.0), (0.6, 5.0), (0.9, 1.0)])
def test_settling_time_matches_python_control_step_info(zeta, wn):
    sys = control.tf([wn**2], [1, 2 * zeta * wn, wn**2])
    t = np.linspace(0, 40 / (zeta * wn), 40001)
    resp = control.step_response(sys, T=t)
    info = control.step_info(sys, T=t)
    ours = settling_time(resp.time, resp.outputs)
    assert abs(ours - info["SettlingTime"]) <= 2 * (t[1] - t[0])


@pytest.mark.parametrize("make, words", [
    (lambda p: SlidingMode(p, np.ones((2, 6)), -0.171, 0.4376), ["reaching_gain", "positive", "paper"]),
    (lambda p: SlidingMode(p, np.ones((2, 6)), 0.171, -0.4376), ["boundary_layer", "positive"]),
    (lambda p: SlidingMode(p, np.ones((3, 6)), 0.1, 0.1), ["2x6"]),
    (lambda p: SlidingMode(p, np.ones((2, 6)), 0.1, 0.1), ["singular"]),
    (lambda p: SlidingMode.design(p, poles=(1, -2, -3)), ["negative real part"]),
])
def test_controller_validation(plant, make, words):
    with pytest.raises(twip.InputError) as err:
        make(plant)
    for word in words:
        assert word in str(err.value)


@pytest.mark.parametrize("kwargs, words", [
    (dict(dt=0.0), ["dt"]), (dict(dt=-1e-3), ["dt"]), (dict(t_end=0.0), ["t_end"]),
    (dict(x0=[0, 0, 0]), ["x0", "6"]), (dict(x0=[0, 0, np.nan, 0, 0, 0]), ["finite"]),
    (dict(disturbance=np.zeros((3, 3))), ["disturbance"]),
])
def test_simulate_validation(plant, kwargs, words):
    args = dict(x0=np.zeros(6), t_end=1.0, dt=1e-3)
    args.update(kwargs)
    with pytest.raises(twip.InputError) as err:
        simulate(plant, Uncontrolled(), **args)
    for word in words:
        assert word in str(err.value)


def test_threads_give_the_single_thread_result_bit_for_bit():
    # Robots, initial states and noise differ per trajectory, some fall: every trajectory's
    # numbers are its own, so a thread that read another's row, shared a controller state or
    # skipped one would change them.
    rng = np.random.default_rng(3)
    nominal = twip.load_robot("nxtway-gs")
    n, n_steps = 24, 400
    plants = [twip.Plant(nominal.scaled({"body_mass": f})) for f in rng.uniform(0.8, 1.2, n)]
    ctrl = SlidingMode.design(twip.Plant(nominal, "physics-linear"))
    x0 = np.zeros((n, 6))
    x0[:, 1] = 0.1
    x0[:, 2] = rng.uniform(-1.3, 1.3, n)          # the far-tilted ones fall
    noise = rng.normal(0, 1e-3, (n, n_steps, 6))
    one = simulate(plants, ctrl, x0, t_end=n_steps * 1e-3, noise=noise, threads=1)
    assert 0 < one.fell.sum() < n
    for threads in (2, 5):
        many = simulate(plants, ctrl, x0, t_end=n_steps * 1e-3, noise=noise, threads=threads)
        for name in ("x", "u", "sigma", "fall_time", "status"):
            np.testing.assert_array_equal(getattr(many, name), getattr(one, name), err_msg=name)


def test_threads_must_be_a_whole_number_from_one():
    plant = twip.Plant("nxtway-gs")
    with pytest.raises(twip.InputError, match="threads"):
        simulate(plant, Uncontrolled(), np.zeros(6), t_end=0.01, threads=0)


def test_default_threads_follow_omp_num_threads(monkeypatch):
    from twip_codegen.sim.simulate import default_threads
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    assert default_threads() == 3
    monkeypatch.delenv("OMP_NUM_THREADS")
    import os
    assert default_threads() == len(os.sched_getaffinity(0))
    monkeypatch.setenv("OMP_NUM_THREADS", "many")
    with pytest.raises(twip.InputError, match="OMP_NUM_THREADS"):
        default_threads()


def test_lane_kernel_agrees_with_the_scalar_path_and_not_with_its_place_in_the_batch():
    # 13 trajectories: one block of 8 lanes and one of 5 (3 spare lanes); different robots,
    # controllers' inputs, noise and disturbances per trajectory, some fall.
    rng = np.random.default_rng(11)
    nominal = twip.load_robot("nxtway-gs")
    n, n_steps = 13, 1500
    plants = [twip.Plant(nominal.scaled({"body_mass": f})) for f in rng.uniform(0.8, 1.2, n)]
    ctrl = SlidingMode.design(twip.Plant(nominal, "physics-linear"))
    x0 = np.zeros((n, 6))
    x0[:, 1] = rng.uniform(-0.3, 0.3, n)
    x0[:, 2] = rng.uniform(-1.2, 1.2, n)
    noise = rng.normal(0, 1e-3, (n, n_steps, 6))
    dist = rng.normal(0, 0.2, (n, n_steps, 3))
    kw = dict(t_end=n_steps * 1e-3, noise=noise, disturbance=dist)
    scalar = simulate(plants, ctrl, x0, lanes=False, **kw)
    lanes = simulate(plants, ctrl, x0, lanes=True, **kw)
    assert 0 < scalar.fell.sum() < n
    np.testing.assert_array_equal(lanes.fell, scalar.fell)
    np.testing.assert_array_equal(lanes.fall_time, scalar.fall_time)
    # one sine and cosine (twip_sincos.h) and the same IEEE operations: bit for bit
    for name in ("x", "u", "sigma", "status"):
        np.testing.assert_array_equal(getattr(lanes, name), getattr(scalar, name), err_msg=name)
    default = simulate(plants, ctrl, x0, **kw)                   # a batch: the lanes by default
    np.testing.assert_array_equal(default.x, scalar.x)
    # A trajectory's numbers do not depend on its lane or block: reversed order, one alone
    rev = simulate(plants[::-1], ctrl, x0[::-1], lanes=True, t_end=kw["t_end"], noise=noise[::-1],
                   disturbance=dist[::-1], threads=3)
    np.testing.assert_array_equal(rev.x[::-1], lanes.x)
    alone = simulate(plants[9], ctrl, x0[9], lanes=True, t_end=kw["t_end"], noise=noise[9:10],
                     disturbance=dist[9])
    np.testing.assert_array_equal(alone.x, lanes.x[9])
    split = [simulate(plants[a:b], ctrl, x0[a:b], t_end=kw["t_end"], noise=noise[a:b], disturbance=dist[a:b],
                      threads=t) for a, b, t in ((0, 3, 1), (3, 12, 2), (12, 13, 1))]
    np.testing.assert_array_equal(np.concatenate([r.x for r in split]), scalar.x)


def test_the_vectorised_kernel_is_the_one_that_runs():
    from twip_codegen.model.native import lane_builds, library
    kernel = library().twip_rt_lanes_kernel()
    assert kernel >= 0
    if len(lane_builds()) > 1:                       # x86-64: the widest the CPU has
        import platform
        flags = open("/proc/cpuinfo").read() if platform.system() == "Linux" else ""
        want = 3 if " avx512f" in flags else 2 if (" avx2" in flags and " fma" in flags) else 0
        assert kernel == want


@pytest.mark.parametrize("model", ["physics", "physics-3d", "physics-linear"])
def test_no_disturbance_equals_explicit_zero_rows_on_every_path(model):
    # disturbance=None passes NULL to the C loop (its own zero row); an array of zeros, shared or
    # per trajectory, is read row by row: the same numbers bit for bit, one at a time and in lanes.
    plant = twip.Plant("nxtway-gs", model)
    ctrl = SlidingMode.design(twip.Plant("nxtway-gs", "physics-linear"))
    x0 = np.tile([0, 0.1, 0, 0, 0, 0.0], (11, 1))
    x0[:, 2] = np.linspace(-0.9, 0.9, 11)               # some fall
    n = 300
    for lanes in (False, True):
        none = simulate(plant, ctrl, x0, n * 1e-3, 1e-3, lanes=lanes, record=3)
        assert none.fell.any() and not none.fell.all()
        for zeros in (np.zeros((n, 3)), np.zeros((11, n, 3))):
            got = simulate(plant, ctrl, x0, n * 1e-3, 1e-3, lanes=lanes, record=3, disturbance=zeros)
            for name in ("x", "u", "sigma"):
                a, b = getattr(none, name), getattr(got, name)
                assert np.array_equal(a.view(np.uint64), b.view(np.uint64)), (lanes, name)
            assert np.array_equal(none.fell, got.fell) and np.array_equal(none.status, got.status)
