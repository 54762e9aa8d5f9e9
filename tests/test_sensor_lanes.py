"""The sensor-level loop on lanes (issue 24, item 2 for the sensor-level laws): 8 trajectories
together (``simulate_sensor_lanes`` in ``csrc/runtime.c``: the plant in the lane RK4 kernel, the
readings and the estimator ``twip_estimator_step_lanes`` as structure-of-arrays loops, the law per
lane) against the one-at-a-time loop (``simulate_trajectory_sensors``), bit for bit: every output
(state, volts, sigma, estimate, PWM, status, fall) for every controller kind and nxtOSEK's
algorithm, on robots, sensors and starts that differ per trajectory (falls, delays, an
accelerometer, commands, hostile readings included), on one and two threads, and for any split of
the batch.  Also the branch-free floor of the readings against numpy's, and a sensor-level study
on both paths."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.control import DesignOptions, build, controller_names
from twip_codegen.model.plant import Plant
from twip_codegen.model.robot import Robot, validate_parameters
from twip_codegen.sim import sensors as S

DT = 0.004
SUBSTEPS = 4                      # the studies' plant step: 1 ms
N = 11                            # one full group of 8 lanes and a partial one of 3
T_END = 2.0


@pytest.fixture(scope="module")
def nominal():
    return twip.load_robot("nxtway-gs")


@pytest.fixture(scope="module")
def plants(nominal):
    """N robots, each parameter drawn within +-20 % of the NXTway-GS (as a study does)."""
    rng = np.random.default_rng(5)
    out = []
    for i in range(N):
        params = {k: v * rng.uniform(0.8, 1.2) for k, v in nominal.parameters.items()
                  if k in ("body_mass", "wheel_mass", "com_distance", "body_pitch_inertia", "wheel_radius",
                           "armature_resistance", "track_width")}
        out.append(Plant(Robot(f"lanes#{i}", validate_parameters({**nominal.parameters, **params}, f"#{i}"),
                               nominal.voltage_limit), "physics"))
    return out


@pytest.fixture(scope="module")
def design(nominal):
    return Plant(nominal, "physics-linear")


@pytest.fixture(scope="module")
def laws(design):
    return {name: build(name, design, DesignOptions(surface="robust", dt=DT)) for name in controller_names()}


def _models():
    """N sensor models: drawn errors, delays 0-3, an accelerometer on some, hostile ones (a gyro
    whose offset sits at its range's end: saturated readings; a flat battery)."""
    rng = np.random.default_rng(9)
    out = []
    for i in range(N):
        m, _ = S.sample_sensor_errors(S.SENSOR_PRESETS["nxt"], rng)
        m = replace(m, delay=i % 4, gyro_walk=0.5 if i % 3 == 0 else 0.0)
        if i % 4 == 1:
            m = replace(m, accelerometer=True, accel_noise=0.01)
        out.append(m)
    out[5] = replace(out[5], gyro_offset=1022.5)          # readings at 1023: TWIP_BAL_GYRO_SATURATED
    out[9] = replace(out[9], battery_voltage=0.8)         # full scale < battery_min: TWIP_BAL_BATTERY_LOW
    return out


def _x0():
    rng = np.random.default_rng(2)
    x0 = np.zeros((N, 6))
    x0[:, 1] = rng.uniform(-0.4, 0.4, N)
    x0[:, 2] = rng.uniform(-0.25, 0.25, N)
    x0[:, 5] = rng.uniform(-1.0, 1.0, N)
    x0[3, 2] = 0.6                                        # beyond every law's reach: falls
    x0[7, 1] = 12.0                                       # the wheels far beyond 200 rad/s: encoder jumps
    return x0


def _run(plants, ctrls, models, x0, idx, lanes, threads=1, same_noise=False):
    t = np.arange(int(round(T_END / DT)) + 1) * DT
    pick = lambda seq: [seq[i] for i in idx] if isinstance(seq, list) else seq  # noqa: E731
    return S.simulate_sensors(pick(plants), pick(ctrls), x0[idx], pick(models), t_end=T_END, dt=DT,
                              substeps=SUBSTEPS, seed=4, lanes=lanes, threads=threads, same_noise=same_noise,
                              disturbance=lambda tk: [0.0, 0.0, 1.0 if 0.5 <= tk < 0.6 else 0.0],
                              input_offset=lambda tk: [0.05 * math.sin(3 * tk), 0.0],
                              v_ref=0.1 * np.sin(t), yaw_rate_ref=0.3)


def _assert_same(a, b, rows=slice(None)):
    ra, rb = a.result, b.result
    for name in ("x", "u", "sigma"):
        np.testing.assert_array_equal(getattr(ra, name)[rows], getattr(rb, name), err_msg=name, strict=True)
    np.testing.assert_array_equal(a.x_hat[rows], b.x_hat, err_msg="x_hat", strict=True)
    np.testing.assert_array_equal(a.pwm[rows], b.pwm, err_msg="pwm", strict=True)
    np.testing.assert_array_equal(ra.status[rows], rb.status, err_msg="status", strict=True)
    np.testing.assert_array_equal(ra.fell[rows], rb.fell, err_msg="fell", strict=True)


@pytest.mark.parametrize("kind", controller_names())
def test_lanes_equal_the_scalar_loop_bit_for_bit(kind, plants, laws):
    """Every kind (nxtosek: its own estimator and law), one and two threads, and batch splits."""
    models, x0, idx = _models(), _x0(), list(range(N))
    scalar = _run(plants, laws[kind], models, x0, idx, lanes=False)
    for threads in (1, 2):
        _assert_same(scalar, _run(plants, laws[kind], models, x0, idx, lanes=True, threads=threads))
    # a split: with same_noise every trajectory gets the same draw wherever it runs
    whole = _run(plants, laws[kind], models, x0, idx, lanes=False, same_noise=True)
    for part in ([0, 1, 2], list(range(3, N)), [7], [10, 4, 6]):
        _assert_same(whole, _run(plants, laws[kind], models, x0, part, lanes=True, same_noise=True), rows=part)
    # the run exercises what it should: falls, the balancer's status bits, and (but for the
    # uncontrolled robot) trajectories that stay up
    fell, status = scalar.result.fell, scalar.result.status
    assert fell[3] and status[5] & 8 and status[9] & 32 and status[7] & 16
    assert kind == "none" or fell.sum() < N


def test_a_batch_of_every_kind_at_once(plants, laws):
    """Lanes of one group running different algorithms (the estimator's and nxtOSEK's) and laws."""
    names = list(controller_names())
    ctrls = [laws[names[i % len(names)]] for i in range(N)]
    models, x0, idx = _models(), _x0(), list(range(N))
    scalar = _run(plants, ctrls, models, x0, idx, lanes=False)
    _assert_same(scalar, _run(plants, ctrls, models, x0, idx, lanes=True, threads=2))
    assert not scalar.result.fell.all()


def test_lanes_are_the_default_for_a_batch(plants, laws, monkeypatch):
    seen = []
    lib = S._lib()

    class Spy:
        def __getattr__(self, name):
            return getattr(lib, name)

        def twip_rt_simulate_sensors(self, sim, ss):
            seen.append(sim._obj.lanes)
            return lib.twip_rt_simulate_sensors(sim, ss)

    monkeypatch.setattr(S, "_lib", lambda: Spy())
    models, x0 = _models(), _x0()
    _run(plants, laws["smc"], models, x0, [0, 1], lanes=None)
    _run(plants, laws["smc"], models, x0, [0], lanes=None)
    assert seen == [1, 0]


def _same_floor(got, want):
    return (got == want and np.signbit(got) == np.signbit(want)) or (math.isnan(got) and math.isnan(want))


def test_the_readings_floor_is_numpys(plants):
    """The branch-free floor of the readings (floor_select in runtime.c) against numpy's floor:
    the gyro reading at zero pitch rate is floor(bias + 0.5) with an unbounded range, an encoder
    at zero pitch and yaw floor(K_e Xr / r)."""
    rng = np.random.default_rng(1)
    v = np.concatenate([rng.standard_normal(60) * 10.0 ** rng.integers(-3, 18, 60),
                        np.arange(-4, 4.5, 0.5), [2.0**52 - 0.5, 2.0**52 + 1, 2.0**52 + 3, -(2.0**52) - 1,
                                                 -(2.0**52) + 0.5, 2.0**53 + 2, 1e300, -1e300, 5e-324, -5e-324,
                                                 0.0, -0.0, 0.49999999999999994, math.inf, -math.inf, math.nan]])
    v = np.concatenate([v, rng.uniform(2.0**52, 2.0**53, 20), -rng.uniform(2.0**52, 2.0**53, 20)])
    model = S.SensorModel(gyro_min=-math.inf, gyro_max=math.inf)
    r = plants[0].robot.parameters["wheel_radius"]
    odd = 0
    for value in v:
        got = S.read_sensors(plants[0], model, np.zeros(6), bias=float(value))["gyro"]
        assert _same_floor(got, np.floor(np.float64(value) + 0.5)), value
        x_r = float(value) * r / model.encoder_scale if math.isfinite(value) else float(value)
        # as runtime.c: theta_L,R = (Xr -+ D/2 delta) / r, relative to the body (pitch 0)
        want = [np.floor(model.encoder_scale * ((np.float64(x_r) + sign * 0.0) / r - 0.0)) for sign in (-1, 1)]
        odd += bool(math.isfinite(want[0]) and abs(want[0]) >= 2.0**52 and want[0] % 2 == 1)
        got = S.read_sensors(plants[0], model, [x_r, 0, 0, 0, 0, 0], bias=600.0)["encoder"]
        assert _same_floor(got[0], want[0]) and _same_floor(got[1], want[1]), value
    assert odd > 5                                  # whole numbers the 2^52 rounding alone would miss


def test_a_sensor_level_study_is_the_same_on_both_paths(nominal, monkeypatch):
    from twip_codegen.studies.robustness import Study, run_study
    study = Study(samples=10, spread=0.2, seed=11, t_end=1.0, sensors="nxt")
    lanes = run_study(nominal, study, workers=1)
    original = S.simulate_sensors
    monkeypatch.setattr(S, "simulate_sensors", lambda *a, **kw: original(*a, **{**kw, "lanes": False}))
    scalar = run_study(nominal, study, workers=1)
    assert json.dumps(lanes, sort_keys=True) == json.dumps(scalar, sort_keys=True)
