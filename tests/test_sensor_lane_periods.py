"""The sensor-level loop with a period schedule per trajectory (issue 38, item 4): several base
periods and overrun patterns in one batch, on the lanes (each lane integrates its own step,
``twip_rk4_step_lanes_h``) and on the one-at-a-time loop, bit for bit; and each trajectory of the
batch against the same trajectory run alone with its schedule as the batch's one schedule (the
path that existed before), so the per-trajectory schedules are checked against an independent
run, not only against each other."""

from __future__ import annotations

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.control import DesignOptions, build
from twip_codegen.core.errors import InputError
from twip_codegen.model.plant import Plant
from twip_codegen.sim import sensors as S

NXT = S.SENSOR_PRESETS["nxt"]
DT = NXT.period
T_END = 2.0
N_STEPS = round(T_END / DT)
N = 13                       # a full group of 8 lanes and a partial one of 5


@pytest.fixture(scope="module")
def plant():
    return Plant(twip.load_robot("nxtway-gs"), "physics")


@pytest.fixture(scope="module", params=["smc", "lqr"])
def ctrl(request):
    return build(request.param, Plant(twip.load_robot("nxtway-gs"), "physics-linear"),
                 DesignOptions(dt=DT, surface="robust"))


def _schedules(seed: int, n: int = N) -> np.ndarray:
    """One schedule per trajectory: a base period within +-5 % of the sensors' and an overrun of
    1.2 to 2 periods every 4th to 12th call."""
    rng = np.random.default_rng(seed)
    out = np.empty((n, N_STEPS))
    for i in range(n):
        base = DT * rng.uniform(0.95, 1.05)
        out[i] = base
        every = int(rng.integers(4, 13))
        out[i, every - 1::every] = base * rng.uniform(1.2, 2.0)
    return out


def _starts(seed: int, n: int = N) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([np.zeros(n), rng.normal(0, 0.02, n), rng.normal(0.02, 0.01, n),
                            rng.normal(0, 0.05, n), np.zeros(n), np.zeros(n)])


def _equal(a: S.SensorResult, b: S.SensorResult) -> None:
    for name in ("t", "x", "u", "sigma", "fell", "fall_time", "status"):
        assert np.array_equal(getattr(a.result, name), getattr(b.result, name), equal_nan=True), name
    assert np.array_equal(a.x_hat, b.x_hat, equal_nan=True)
    assert np.array_equal(a.pwm, b.pwm)


@pytest.mark.parametrize("seed", [1, 2])
def test_lanes_equal_the_scalar_loop_with_a_schedule_per_trajectory(plant, ctrl, seed):
    periods, x0 = _schedules(seed), _starts(seed + 10)
    kw = dict(t_end=T_END, periods=periods, seed=list(range(seed, seed + N)), v_ref=0.1)
    lanes = S.simulate_sensors(plant, ctrl, x0, NXT, lanes=True, threads=2, **kw)
    scalar = S.simulate_sensors(plant, ctrl, x0, NXT, lanes=False, threads=1, **kw)
    _equal(lanes, scalar)
    assert lanes.result.t.shape == (N, N_STEPS + 1)
    np.testing.assert_array_equal(lanes.result.t[:, 1:], np.cumsum(periods, axis=1))
    up = ~lanes.result.fell
    assert up.sum() >= N // 2                      # mostly balancing: the loop is exercised, not only falls
    # the schedules differ: so do the trajectories that stayed up (no lane took another's step)
    finals = lanes.result.x[up, -1, 0]
    assert len(np.unique(finals)) == up.sum()


def test_each_trajectory_equals_its_run_alone(plant, ctrl):
    periods, x0 = _schedules(3), _starts(4)
    seeds = list(range(100, 100 + N))
    batch = S.simulate_sensors(plant, ctrl, x0, NXT, t_end=T_END, periods=periods, seed=seeds)
    for i in (0, 7, 8, N - 1):                     # the first and last lane of each group
        alone = S.simulate_sensors(plant, ctrl, x0[i], NXT, t_end=T_END, periods=periods[i], seed=seeds[i])
        assert np.array_equal(alone.result.t, batch.result.t[i])
        assert np.array_equal(alone.result.x, batch.result.x[i], equal_nan=True)
        assert np.array_equal(alone.pwm, batch.pwm[i])
        assert alone.result.fell == batch.result.fell[i]
        if alone.result.fell:
            assert alone.result.fall_time == batch.result.fall_time[i]


def test_equal_rows_equal_one_schedule_for_the_batch(plant, ctrl):
    one = _schedules(5, 1)[0]
    x0 = _starts(6)
    shared = S.simulate_sensors(plant, ctrl, x0, NXT, t_end=T_END, periods=one, seed=7)
    rows = S.simulate_sensors(plant, ctrl, x0, NXT, t_end=T_END, periods=np.tile(one, (N, 1)), seed=7)
    assert np.array_equal(rows.result.x, shared.result.x, equal_nan=True)
    assert np.array_equal(rows.result.t, np.tile(shared.result.t, (N, 1)))


@pytest.mark.parametrize("shape", [(N + 1, N_STEPS), (N, N_STEPS - 1), (2, N, N_STEPS)])
def test_a_schedule_of_the_wrong_shape_is_refused(plant, ctrl, shape):
    with pytest.raises(InputError, match="one schedule per trajectory"):
        S.simulate_sensors(plant, ctrl, _starts(1), NXT, t_end=T_END, periods=np.full(shape, DT))
