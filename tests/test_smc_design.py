"""The robust sliding-mode design: each rule checked by an independent computation, on the preset
and on random physically consistent robots."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
import scipy.linalg

import twip_codegen as twip
from twip_codegen.control import ControlLaw
from twip_codegen.control.design_box import _box_robots, _linear_models, _mismatch_ratio
from twip_codegen.control.discrete import _expm, _null_space
from twip_codegen.control.smc_design import (
    GAIN_FLOOR,
    RATE_RATIO,
    design_robust,
    parameter_box,
    response_points,
    sampled_gains,
    zoh,
)
from twip_codegen.control.surface import place_surface
from twip_codegen.model.robot import Robot, validate_parameters
from twip_codegen.sim.metrics import response_metrics, sign_changes_per_s

X0 = np.array([0, 0.1, 0, 0, 0, 0])


@pytest.fixture(scope="module")
def design_plant():
    return twip.Plant("nxtway-gs", "physics-linear")


@pytest.fixture(scope="module")
def robust(design_plant):
    return twip.SlidingMode.robust(design_plant, spread=0.2, rate=1000.0)


def random_robot(seed: int) -> Robot:
    """A physically consistent robot: sampled geometry and motor, inertias from the shapes
    (body a uniform slab: Jp = Mp l^2 / 3 with l = H / 2, Jpd = Mp (D^2 + depth^2) / 12;
    wheels discs: Jw = Mw r^2 / 2), log-uniform factors around the NXTway-GS."""
    rng = np.random.default_rng(seed)

    def f(lo=0.5, hi=2.0):
        return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))

    Mp, H, depth, D = 0.6 * f(0.5, 4), 0.144 * f(0.6, 3), 0.04 * f(), 0.14 * f(0.7, 2)
    Mw, r = 0.03 * f(), 0.04 * f(0.6, 2.5)
    Km = 0.317 * f()
    com = H / 2
    params = dict(gravity=9.81, body_mass=Mp, com_distance=com, body_pitch_inertia=Mp * com**2 / 3,
                  body_yaw_inertia=Mp * (D**2 + depth**2) / 12, wheel_mass=Mw, wheel_radius=r,
                  wheel_inertia=Mw * r**2 / 2, track_width=D, torque_constant=Km,
                  back_emf_constant=Km * f(0.8, 1.6), armature_resistance=6.69 * f(0.3, 2),
                  gear_ratio=1.0, rotor_inertia=1e-5 * f(), motor_friction=0.0022 * f(),
                  floor_friction=0.0)
    return Robot(f"random{seed}", validate_parameters(params, "random"), voltage_limit=8.0 * f(0.75, 1.5))


def ackermann(A, b, poles):
    """Ackermann's formula for sliding surfaces, the independent reference for place_surface."""
    n = A.shape[0]
    ctrb = np.column_stack([np.linalg.matrix_power(A, k) @ b for k in range(n)])
    e = np.linalg.solve(ctrb.T, np.eye(n)[-1])
    coeffs = np.real(np.poly(poles))
    return e @ sum(c * np.linalg.matrix_power(A, len(coeffs) - 1 - k) for k, c in enumerate(coeffs))


@pytest.mark.parametrize("seed", range(4))
def test_place_surface_equals_ackermann_and_places_the_poles(seed):
    rng = np.random.default_rng(seed)
    A, b = rng.normal(size=(4, 4)), rng.normal(size=4)
    poles = [-1.0 - rng.uniform(), -2.0 + 1.5j, -2.0 - 1.5j]
    c = place_surface(A, b, poles)
    ref = ackermann(A, b, poles)
    np.testing.assert_allclose(c / c[-1], ref / ref[-1], rtol=1e-6, atol=1e-9)
    # On c x = 0 with the equivalent control u = -(c b)^-1 c A x: the nonzero eigenvalues.
    ev = np.linalg.eigvals((np.eye(4) - np.outer(b, c) / (c @ b)) @ A)
    ev = np.sort_complex(ev[np.abs(ev) > 1e-7])
    np.testing.assert_allclose(ev, np.sort_complex(np.array(poles)), atol=1e-7)


def test_batched_exponential_equals_scipy():
    rng = np.random.default_rng(3)
    M = rng.normal(size=(5, 8, 8)) * np.array([0.01, 0.3, 1.0, 3.0, 10.0])[:, None, None]
    for ours, theirs in zip(_expm(M), M):
        ref = scipy.linalg.expm(theirs)
        np.testing.assert_allclose(ours, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


def test_batched_linear_models_equal_each_plants_linearisation(design_plant):
    # One compiled call for the whole box (twip_rt_linear_batch) against Plant.linearize robot by
    # robot: the same numbers bit for bit, on the box's corners and random robots.
    robot = design_plant.robot
    params = _box_robots(robot, parameter_box(robot, 0.3), samples=20, seed=5)[::997]
    A, B = _linear_models(params)
    keys = list(robot.parameters)
    for j, p in enumerate(params):
        At, Bt = twip.Plant(Robot(f"r{j}", dict(zip(keys, p.tolist())), robot.voltage_limit),
                            "physics-linear").linearize()
        assert np.array_equal(A[j], At) and np.array_equal(B[j], Bt)


def test_mismatch_ratio_does_not_depend_on_its_chunks(design_plant, robust, monkeypatch):
    # The robots are evaluated a block at a time (memory): blocks of 7 and of all robots agree
    # bit for bit.
    import twip_codegen.control.design_box as box
    robot = design_plant.robot
    params = _box_robots(robot, parameter_box(robot, 0.2), samples=30, seed=1)[:100]
    Ab, Bb = _linear_models(params)
    rng = np.random.default_rng(2)
    x = rng.normal(0, 0.05, (40, 6))
    gains = rng.uniform(0.8, 1.2, (len(params), 2))
    law = robust.law()
    runs = []
    for chunk in (7, 10**6):
        monkeypatch.setattr(box, "_CHUNK", chunk)
        runs.append(_mismatch_ratio(law.C, law.K, Ab, Bb, params, x, gains))
    assert np.array_equal(runs[0], runs[1])
    # and against Delta = C (A x + B u) written out robot by robot (linear part)
    u = -x @ law.K.T
    lin = np.array([(np.abs((x @ a.T + u @ b.T) @ law.C.T).max(axis=0) / g).max()
                    for a, b, g in zip(Ab, Bb, gains)])
    assert np.all(runs[0] >= lin * (1 - 1e-12))


@pytest.mark.parametrize("seed", range(3))
def test_null_space_equals_scipy(seed):
    rng = np.random.default_rng(seed)
    C = rng.normal(size=(2, 6))
    if seed == 2:
        C[1] = 2 * C[0]                        # rank 1: a 5-dimensional null space
    ours, theirs = _null_space(C), scipy.linalg.null_space(C)
    assert ours.shape == theirs.shape
    np.testing.assert_allclose(ours.T @ ours, np.eye(ours.shape[1]), atol=1e-12)
    np.testing.assert_allclose(C @ ours, 0, atol=1e-12)
    # the same subspace: the projectors agree
    np.testing.assert_allclose(ours @ ours.T, theirs @ theirs.T, atol=1e-12)


def test_sampled_equivalent_control_moves_sigma_by_exactly_the_reaching_step(design_plant, robust):
    # python-control's ZOH (an independent discretisation): sigma[k+1] = sigma[k] - dt v.
    A, B = design_plant.linearize()
    dt = 1e-3
    d = control.c2d(control.ss(A, B, np.eye(6), 0), dt, method="zoh")
    K, M = sampled_gains(robust.C, d.A, d.B, dt)
    np.testing.assert_allclose(K, robust.K, rtol=1e-9, atol=1e-9)
    x, v = np.array([0.01, -0.2, 0.03, 0.1, 0.02, -0.3]), np.array([3.0, -1.0])
    x_next = d.A @ x + d.B @ (-K @ x - M @ v)
    np.testing.assert_allclose(robust.C @ x_next, robust.C @ x - dt * v, atol=1e-12)


def test_sampled_sliding_poles_are_the_requested_ones(design_plant, robust):
    rep = robust.design_report
    A, B = design_plant.linearize()
    d = control.c2d(control.ss(A, B, np.eye(6), 0), 1e-3, method="zoh")
    ev = np.linalg.eigvals(d.A - d.B @ robust.K)
    ev = np.sort_complex(ev[np.abs(ev - 1) > 1e-9])           # sigma is held: two eigenvalues 1
    want = np.sort_complex(np.exp(np.array([*rep.poles, rep.yaw_pole]) * 1e-3))
    np.testing.assert_allclose(ev, want, atol=1e-10)
    np.testing.assert_allclose(np.sort_complex(np.log(ev) * 1e3), np.sort_complex(robust.eigenvalues),
                               atol=1e-6)
    assert robust.summary()["equivalent_control"].startswith("sampled")


def test_continuous_option_uses_eq_19(design_plant):
    ctrl = twip.SlidingMode.robust(design_plant, spread=0.1, sampled=False)
    A, B = design_plant.linearize()
    CB = ctrl.C @ B
    np.testing.assert_allclose(ctrl.K, np.linalg.solve(CB, ctrl.C @ A), rtol=1e-9)
    np.testing.assert_allclose(ctrl.M, np.linalg.inv(CB), rtol=1e-9)
    assert "continuous" in ctrl.summary()["equivalent_control"]
    assert not ctrl.design_report.sampled


def test_gain_range_mismatch_bound_reaching_gain_and_rate_rule_recomputed(design_plant):
    # A box of three parameters, no random robots: the design's numbers are its 8 corners' and
    # the nominal robot's, recomputed here robot by robot with the public API.
    box = {"back_emf_constant": {"spread": 0.2}, "armature_resistance": {"spread": 0.2},
           "body_mass": {"spread": 0.2}}
    rep = design_robust(design_plant, spread=0.0, distributions=box, samples=0)
    assert rep.robots == 9 and set(rep.box) == set(box)
    dt = 1e-3
    nominal = design_plant.robot
    A, B = design_plant.linearize()
    Gn = control.c2d(control.ss(A, B, np.eye(6), 0), dt, method="zoh").B
    law = ControlLaw("smc", {"C": rep.C, "K": rep.K, "M": rep.M, "reaching_gain": rep.reaching_gain,
                             "boundary_layer": rep.boundary_layer}, math.inf)
    res = twip.simulate(twip.Plant(nominal, "physics"), law, X0, t_end=5.0, dt=dt)
    xs = res.x[response_points(dt, 5000)]
    gains, ratios = [], []
    for signs in np.ndindex(2, 2, 2):
        robot = nominal.scaled({k: 1 + 0.2 * (2 * s - 1) for k, s in zip(box, signs)})
        At, Bt = twip.Plant(robot, "physics-linear").linearize()
        Gt = control.c2d(control.ss(At, Bt, np.eye(6), 0), dt, method="zoh").B
        G = np.diag(rep.C @ Gt @ np.linalg.inv(rep.C @ Gn))
        us = -xs @ rep.K.T
        lin = np.abs((xs @ At.T + us @ Bt.T) @ rep.C.T).max(axis=0)
        nonlin = np.abs(twip.Plant(robot, "physics").rhs(xs, us) @ rep.C.T).max(axis=0)
        gains.append(G)
        ratios.append(np.maximum(lin, nonlin) / G)
    gains = np.array(gains)
    assert rep.gain_range[0] == pytest.approx(min(gains.min(), 1.0), rel=1e-9)
    assert rep.gain_range[1] == pytest.approx(max(gains.max(), 1.0), rel=1e-9)
    assert rep.mismatch_bound >= np.max(ratios) * (1 - 1e-9)
    assert rep.mismatch_bound <= np.max(ratios) * 1.02   # the nominal robot's own residue is small
    assert rep.reaching_gain >= rep.margin * rep.mismatch_bound
    assert dt * rep.gain_range[1] * rep.reaching_gain / rep.boundary_layer == pytest.approx(RATE_RATIO)
    assert rep.rate_rule() < 2


def test_robust_design_on_the_preset_meets_the_issue(design_plant, robust):
    rep = robust.design_report
    assert rep.gain_range[0] >= GAIN_FLOOR
    res = twip.simulate(twip.Plant("nxtway-gs", "physics"), robust, X0, t_end=20.0, dt=1e-3)
    m = response_metrics(res)
    for q in ("position", "speed", "angle"):
        assert m[f"{q}_settling_time"] <= 1.5, (q, m)
    assert m["max_voltage"] <= 8.0 and m["max_voltage"] <= rep.voltage_needed + 1e-9
    assert m["chattering_sign_changes_per_s"] < 1.0 and m["chattering_rms_above_cutoff"] < 0.05


def _box_sample(robot, spread, n, seed):
    rng = np.random.default_rng(seed)
    keys = [k for k in robot.parameters if k not in ("gravity", "gear_ratio")]
    return [robot.scaled(dict(zip(keys, 1 + spread * rng.uniform(-1, 1, len(keys))))) for _ in range(n)]


def _stays_up_and_settles(robot, ctrl, spread, n=40, seed=5):
    robots = _box_sample(robot, spread, n, seed)
    res = twip.simulate([twip.Plant(r, "physics") for r in robots], ctrl.law(),
                        np.tile(X0, (n, 1)), t_end=10.0, dt=1e-3)
    assert not np.any(res.fell)
    chatter = [sign_changes_per_s(res.t, res.u[j]) for j in range(n)]
    assert max(chatter) < 20, chatter          # a switching law at every sample gives ~1000/s
    return res


def test_robust_design_keeps_a_sample_of_the_box_up(robust, nxtway):
    _stays_up_and_settles(nxtway, robust, 0.2)


@pytest.mark.parametrize("seed", [0, 3, 7])
def test_design_on_random_physically_consistent_robots(seed):
    robot = random_robot(seed)
    plant = twip.Plant(robot, "physics-linear")
    ctrl = twip.SlidingMode.robust(plant, spread=0.2, rate=1000.0)
    rep = ctrl.design_report
    A, B = plant.linearize()
    d = control.c2d(control.ss(A, B, np.eye(6), 0), 1e-3, method="zoh")
    ev = np.linalg.eigvals(d.A - d.B @ ctrl.K)
    ev = np.sort_complex(ev[np.abs(ev - 1) > 1e-9])
    np.testing.assert_allclose(ev, np.sort_complex(np.exp(np.array([*rep.poles, rep.yaw_pole]) * 1e-3)),
                               atol=1e-10)
    assert rep.gain_range[0] >= GAIN_FLOOR and rep.reaching_gain >= rep.margin * rep.mismatch_bound
    assert rep.voltage_needed <= robot.voltage_limit
    _stays_up_and_settles(robot, ctrl, 0.2, n=20, seed=seed)


def test_the_zoh_of_the_design_equals_python_control(design_plant):
    A, B = design_plant.linearize()
    for dt in (1e-3, 5e-3):
        Phi, G = zoh(A, B, dt)
        d = control.c2d(control.ss(A, B, np.eye(6), 0), dt, method="zoh")
        np.testing.assert_allclose(Phi, d.A, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(G, d.B, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("kwargs, words", [
    (dict(voltage_limit=2.0), ["no robust", "2 V", "needs"]),
    (dict(spread=0.6), ["no robust", "input gain", "wrong way"]),
    (dict(poles=(-12.0, -9.6 + 7.2j, -9.6 - 7.2j)), ["given poles", "wrong way"]),
    (dict(spread=1.2), ["spread", "[0, 1)"]),
    (dict(distributions={"nope": {"spread": 0.1}}), ["nope"]),
    (dict(margin=1.0), ["margin"]),
    (dict(rate=0.0), ["rate"]),
])
def test_refusals_say_why(design_plant, kwargs, words):
    with pytest.raises(twip.InputError) as err:
        design_robust(design_plant, **kwargs)
    for word in words:
        assert word in str(err.value)


def test_parameter_box_from_distributions(nxtway):
    box = parameter_box(nxtway, 0.1, {"body_mass": {"sigma": 0.05}, "wheel_mass": {"spread": 0.0}})
    assert box["body_mass"] == pytest.approx(0.15)            # clipped at 3 sigma
    assert "wheel_mass" not in box and "gravity" not in box and "floor_friction" not in box
    assert box["torque_constant"] == 0.1
