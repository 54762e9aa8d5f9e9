"""Every integration path of the closed loop against an independent integrator of the same model.

The compiled loop advances the plant one control period with ``substeps`` classical RK4 steps of
``h = period / substeps``, the voltages ``u_k`` (the law's, plus the period's input offset) and the
disturbance ``d_k`` held (``model/csrc/runtime.c``, ``generated/c/twip*.c``).  Here each recorded
period ``x_k -> x_{k+1}`` is recomputed by a classical RK4 written in numpy on the model's
right-hand side (:meth:`Plant.rhs`, one batched call per stage for all periods at once), from the
recorded ``x_k`` and the voltages the plant must have received; the two differ by rounding only.
A second check integrates one period with SciPy's DOP853 at a tight tolerance, so that the loop's
integrator is of RK4's order and not merely equal to another copy of itself.

Paths: one trajectory (scalar), a batch on the scalar path and on the lanes (9 trajectories: a
full group of 8 and a partial one), one substep and several, the planar nonlinear, linear, paper
and 3-D plants, the full-state loop and the sensor-level loop (no delay, a delay of two periods, a
timing envelope's schedule of true periods).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import twip_codegen as twip
from twip_codegen.control import DesignOptions, build
from twip_codegen.sim import sensors as S

DT = 0.004
STEPS = 60
T_END = STEPS * DT
RTOL = ATOL = 1e-10       # our RK4 against the loop's: rounding only (a wrong stage is >= 1e-7)


@pytest.fixture(scope="module")
def design():
    return twip.Plant("nxtway-gs", "physics-linear")


@pytest.fixture(scope="module")
def lqr(design):
    return build("lqr", design, DesignOptions(dt=DT))


def _x0(n: int, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x0 = np.zeros((n, 6))
    x0[:, 0] = rng.uniform(-0.05, 0.05, n)
    x0[:, 1] = rng.uniform(-0.2, 0.2, n)
    x0[:, 2] = rng.uniform(-0.15, 0.15, n)
    x0[:, 3] = rng.uniform(-0.5, 0.5, n)
    x0[:, 4] = rng.uniform(-0.3, 0.3, n)
    x0[:, 5] = rng.uniform(-1.0, 1.0, n)
    return x0


def _rk4_periods(plant, x, u, d, h, substeps):
    """Classical RK4, ``substeps`` steps of ``h`` (per row) from each row of x (M, 6) with u (M, 2)
    and d (M, 3) held; our own, on ``plant.rhs`` (batched)."""
    h = np.broadcast_to(np.asarray(h, dtype=float), (len(x),))[:, None]
    for _ in range(substeps):
        k1 = plant.rhs(x, u, d)
        k2 = plant.rhs(x + h / 2 * k1, u, d)
        k3 = plant.rhs(x + h / 2 * k2, u, d)
        k4 = plant.rhs(x + h * k3, u, d)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def _check_periods(plant, x, applied, d, period, substeps):
    """``x`` (N, n+1, 6) recorded; ``applied`` (N, n, 2) and ``d`` (N, n, 3) per period; ``period``
    (n,) the true period of each step.  Every period whose ends are finite is recomputed."""
    N, rows = x.shape[0], x.shape[1] - 1
    period = np.broadcast_to(np.asarray(period, dtype=float), (rows,))
    start = x[:, :-1].reshape(-1, 6)
    end = x[:, 1:].reshape(-1, 6)
    keep = np.all(np.isfinite(start), axis=1) & np.all(np.isfinite(end), axis=1)
    assert keep.sum() >= N * rows // 2, "most periods must be finite (the loop must not fall at once)"
    u = applied.reshape(-1, 2)[keep]
    dd = d.reshape(-1, 3)[keep]
    h = np.tile(period, N)[keep] / substeps
    ours = _rk4_periods(plant, start[keep], u, dd, h, substeps)
    np.testing.assert_allclose(end[keep], ours, rtol=RTOL, atol=ATOL)


def _disturbance(n_traj: int, seed: int = 5):
    rng = np.random.default_rng(seed)
    d = rng.uniform(-0.3, 0.3, (n_traj, STEPS, 3))
    off = rng.uniform(-0.5, 0.5, (n_traj, STEPS, 2))
    return d, off


@pytest.mark.parametrize("model", ["physics", "physics-linear", "paper", "physics-3d"])
@pytest.mark.parametrize("substeps", [1, 3])
def test_scalar_path_is_rk4_of_the_model(model, substeps, lqr):
    plant = twip.Plant("nxtway-gs", model)
    d, off = _disturbance(1)
    x0 = _x0(1)[0]
    res = twip.simulate(plant, lqr, x0, t_end=T_END, dt=DT, substeps=substeps, disturbance=d[0],
                        input_offset=off[0])
    assert res.x.shape == (STEPS + 1, 6)
    applied = res.u[None, :-1] + off
    _check_periods(plant, res.x[None], applied, d, DT, substeps)


@pytest.mark.parametrize("model", ["physics", "physics-3d", "physics-linear"])
@pytest.mark.parametrize("lanes", [True, False])
@pytest.mark.parametrize("substeps", [1, 2])
def test_batch_paths_are_rk4_of_each_trajectorys_model(model, lanes, substeps, lqr):
    rng = np.random.default_rng(11)
    base = twip.load_robot("nxtway-gs")
    # robots of the batch differ (each trajectory's own parameters reach its own lane)
    plants = [twip.Plant(base.scaled({"body_mass": float(rng.uniform(0.8, 1.2)),
                                      "com_distance": float(rng.uniform(0.8, 1.2))}), model)
              for _ in range(9)]
    d, off = _disturbance(9)
    res = twip.simulate(plants, lqr, _x0(9), t_end=T_END, dt=DT, substeps=substeps, disturbance=d,
                        input_offset=off, lanes=lanes)
    applied = res.u[:, :-1] + off
    for i, plant in enumerate(plants):
        _check_periods(plant, res.x[i:i + 1], applied[i:i + 1], d[i:i + 1], DT, substeps)


def test_the_loops_integrator_converges_to_scipys_at_the_fourth_order(lqr):
    """One period from the same state and voltages with 4, 8 and 16 substeps against DOP853 at
    rtol 1e-12: RK4's error over a period falls 16-fold per halving of h (between 10 and 22 here,
    the step's error being (h |lambda|)^5 / 120 of the fast modes)."""
    plant = twip.Plant("nxtway-gs", "physics")
    x0 = _x0(1)[0]
    d, off = _disturbance(1)
    errors = []
    for substeps in (4, 8, 16):
        res = twip.simulate(plant, lqr, x0, t_end=DT, dt=DT, substeps=substeps, disturbance=d[0, :1],
                            input_offset=off[0, :1])
        applied = res.u[0] + off[0, 0]
        sol = solve_ivp(plant.ode(applied, d[0, 0]), (0.0, DT), x0, method="DOP853", rtol=1e-13, atol=1e-15)
        errors.append(np.max(np.abs(res.x[1] - sol.y[:, -1])))
    assert errors[2] < 1e-7
    for coarse, fine in zip(errors, errors[1:]):
        assert 10 < coarse / fine < 22, errors


def _sensor_applied(sr, delay: int, off):
    """The volts the plant gets at each period: those issued ``delay`` periods earlier (0 before),
    plus the input offset."""
    u = np.asarray(sr.result.u)
    u = u[None] if u.ndim == 2 else u
    issued = u[:, :-1]
    applied = np.zeros_like(issued)
    applied[:, delay:] = issued[:, :issued.shape[1] - delay]
    return applied + off


@pytest.mark.parametrize("name", ["lqr", "nxtosek"])
@pytest.mark.parametrize("delay", [0, 2])
def test_sensor_level_scalar_path_is_rk4_of_the_model(name, delay, design):
    plant = twip.Plant("nxtway-gs", "physics")
    ctrl = build(name, design, DesignOptions(dt=DT))
    sensors = S.SensorModel(delay=delay)
    d, off = _disturbance(1)
    sr = S.simulate_sensors(plant, ctrl, _x0(1)[0], sensors, t_end=T_END, disturbance=d[0], input_offset=off[0])
    x = sr.result.x[None]
    _check_periods(plant, x, _sensor_applied(sr, delay, off), d, DT, sr.result.substeps)


@pytest.mark.parametrize("model", ["physics", "physics-3d"])
@pytest.mark.parametrize("lanes", [True, False])
def test_sensor_level_batches_and_a_schedule_of_true_periods(model, lanes, design):
    rng = np.random.default_rng(2)
    plants = [twip.Plant(twip.load_robot("nxtway-gs").scaled({"body_mass": float(rng.uniform(0.9, 1.1))}), model)
              for _ in range(9)]
    ctrl = build("lqr", design, DesignOptions(dt=DT))
    periods = rng.uniform(0.9 * DT, 1.25 * DT, STEPS)
    periods[::10] = 2 * DT        # overruns
    d, off = _disturbance(9)
    sr = S.simulate_sensors(plants, ctrl, _x0(9) * 0.5, S.SensorModel(delay=1), t_end=T_END, disturbance=d,
                            input_offset=off, lanes=lanes, periods=periods, substeps=2)
    applied = _sensor_applied(sr, 1, off)
    assert sr.result.substeps == 2
    for i, plant in enumerate(plants):
        _check_periods(plant, sr.result.x[i:i + 1], applied[i:i + 1], d[i:i + 1], periods, 2)


def test_the_default_substeps_are_the_stated_rule_and_keep_rk4_stable():
    """``substeps = max(1, ceil(|lambda|max dt / 2.5))`` (|lambda|max of the linearisation about
    upright, by numpy here), on the preset and random robots at several periods; with that step
    every stable mode's RK4 gain ``|1 + z + z^2/2 + z^3/6 + z^4/24|`` is at most 1, and a run's
    ``substeps`` is it."""
    import math

    from twip_codegen.model.stability import rk4_substeps, rk4_unstable

    from .test_independent_physics import random_robot
    rng = np.random.default_rng(12)
    plants = [twip.Plant("nxtway-gs", "physics")] + [twip.Plant(random_robot(rng, f"r{i}"), "physics")
                                                      for i in range(8)]
    seen = set()
    for plant in plants:
        A, _ = plant.linearize()
        lam = np.linalg.eigvals(A)
        for dt in (0.001, 0.004, 0.01, 0.02):
            want = max(1, math.ceil(np.max(np.abs(lam)) * dt / 2.5 * (1 - 1e-12)))
            assert rk4_substeps(plant, dt) == want, (plant, dt)
            z = lam[lam.real < 0] * dt / want
            assert np.all(np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24) <= 1 + 1e-12)
            assert not rk4_unstable(plant, dt / want)
            seen.add(want > 1)
    assert seen == {True, False}
    res = twip.simulate(plants[1], twip.ControlLaw("none"), np.zeros(6), t_end=0.02, dt=0.02)
    A, _ = plants[1].linearize()
    assert res.substeps == max(1, math.ceil(np.max(np.abs(np.linalg.eigvals(A))) * 0.02 / 2.5 * (1 - 1e-12)))
