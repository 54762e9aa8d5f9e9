"""The real loop's certificate (``control/certificate.py``, ``control/realloop.py``) and the timing
envelope (``sim/timing.py``, ``simulate_sensors(periods=...)``) against independent computations:

- the written sensor matrix against the compiled readings, within one count;
- the estimator's matrices (read from the compiled code by unit vectors) against a run of the
  compiled balancer, and nxtOSEK's hand linearisation against its compiled algorithm;
- the law's derivatives against the gains the designs state (LQR, LQI, the SMC's inner law);
- the whole linear loop ``T^k X0`` against the sensor-level C loop on the linear plant, within a
  tolerance computed from the PWM's quantisation and the RK4 error;
- the spectral radius per call against numpy on random matrices, the neutral modes' tolerance;
- today's failures (the full-state LQR's 125 Hz mode, the robust SMC in the slow case) caught,
  and every law certified after tuning; on random robots the certificate's claims hold in an
  independent run (another noise seed, random periods);
- the period schedule: uniform = none bit for bit, lanes = scalar bit for bit, ``t``, the
  overruns' calls, the refusals.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.control import DesignOptions, build, realloop
from twip_codegen.control import certificate as cert
from twip_codegen.control.discrete import zoh
from twip_codegen.control.lqr import InnerLinear
from twip_codegen.core.errors import InputError
from twip_codegen.sim import sensor_model as sm
from twip_codegen.sim import sensors as S
from twip_codegen.sim import timing

from .test_smc_design import random_robot

DT = 0.004
NXT = S.SENSOR_PRESETS["nxt"]
TUNED = ("smc", "smc-linear", "ismc", "sta", "lqr", "lqi")


@pytest.fixture(scope="module")
def design():
    return twip.Plant("nxtway-gs", "physics-linear")


@pytest.fixture(scope="module")
def physics():
    return twip.Plant("nxtway-gs", "physics")


def _rms(a) -> float:
    a = np.asarray(a, float)
    return float(np.sqrt(np.mean(a ** 2)))


# ---- 1. the sensor matrix against the compiled readings ----

@pytest.mark.parametrize("robot_seed", [None, 3])
@pytest.mark.parametrize("accel", [False, True])
def test_sensor_matrix_is_the_compiled_reading_within_one_count(robot_seed, accel):
    robot = twip.load_robot("nxtway-gs") if robot_seed is None else random_robot(robot_seed)
    plant = twip.Plant(robot, "physics")
    sensors = replace(NXT, accelerometer=accel)
    Smat = cert.sensor_matrix(robot.parameters, sensors)
    rng = np.random.default_rng(11)
    scale = np.array([0.05, 0.2, 0.05, 0.5, 0.1, 0.5])      # small states: m, m/s, rad, rad/s, rad, rad/s
    bias = 600.0
    moved = 0
    for _ in range(200):
        x = rng.uniform(-1, 1, 6) * scale
        r = S.read_sensors(plant, sensors, x, bias)
        y = Smat @ x
        # the gyro rounds to the nearest count about its offset, the encoders floor
        assert abs(r["gyro"] - (y[0] + bias)) <= 0.5 + 1e-9
        for j in (0, 1):
            assert 0.0 <= y[1 + j] - r["encoder"][j] < 1.0 + 1e-9, (x, r, y)
        assert r["accel_pitch"] == (pytest.approx(y[3], abs=1e-15) if accel else 0.0)
        moved += abs(r["encoder"][0] - r["encoder"][1]) >= 2   # the yaw column matters
    assert moved > 20


# ---- 2. the estimator's matrices against the compiled balancer ----

@pytest.mark.parametrize("accel", [False, True])
def test_estimator_matrices_predict_the_compiled_balancers_estimate(design, accel):
    sensors = replace(NXT, accelerometer=accel, gyro_offset_error=1.5)
    lqr = build("lqr", design, DesignOptions(dt=DT))
    cfg = S.balance_config(design, lqr, sensors, DT)
    Ez, Ey, Hz, Hy = cert._estimator(cfg)
    assert Ez.shape == (5, 5) and Ey.shape == (5, 4) and Hz.shape == (6, 5) and Hy.shape == (6, 4)
    bal = S.Balancer(design, lqr, sensors)
    assert bal.init_status == 0
    rng = np.random.default_rng(4)
    n = 400
    gyro = np.round(600.0 + 15 * np.sin(np.arange(n) * 0.05) + rng.normal(0, 3, n))
    enc = np.cumsum(rng.integers(-3, 4, (n, 2)), axis=0).astype(float) + [7.0, -4.0]
    acc = 0.02 * np.sin(np.arange(n) * 0.03) + 0.01 if accel else np.zeros(n)
    Y = np.column_stack([gyro, enc, acc])
    # estimator_start (derive/laws/estimator.py) from the first reading: pitch 0 (the
    # accelerometer's when declared), the calibrated offset, no drift, the filters at the first
    # wheel angles; the first call then steps with that same reading
    psi0 = Y[0, 3] if accel else 0.0
    z = np.array([psi0, cfg.gyro_offset, 0.0, Y[0, 1] / cfg.encoder_scale + psi0, Y[0, 2] / cfg.encoder_scale + psi0])
    vbat = sensors.full_scale_voltage
    got, want = np.zeros((n, 6)), np.zeros((n, 6))
    for k in range(n):
        status, pwm, volts, x_hat = bal.step(Y[k, 0], Y[k, 1], Y[k, 2], 1000.0 * sensors.battery_voltage, Y[k, 3])
        assert status == 0
        got[k], want[k] = x_hat, Hz @ z + Hy @ Y[k]
        z = Ez @ z + Ey @ Y[k]
        # the linear law's volts before rounding, -K x_hat (the law saturates at its voltage limit),
        # rounded to whole per cent of vbat within +-pwm_max
        u = np.clip(100 * np.clip(-lqr.K @ x_hat, -lqr.u_max, lqr.u_max) / vbat, -sensors.pwm_max, sensors.pwm_max)
        assert np.all(np.abs(np.asarray(pwm) - u) <= 0.5 + 1e-9), (k, pwm, u)
    # relative to each estimate's size over the run (a component crossing zero has no relative error)
    scale = np.abs(want).max(axis=0)
    assert np.all(scale > 1e-3)          # every estimate moved: the check is not of zeros
    np.testing.assert_array_less(np.abs(got - want).max(axis=0), 1e-9 * scale)


# ---- 3. nxtOSEK's hand linearisation against its compiled algorithm ----

def test_nxtosek_linearisation_predicts_the_compiled_algorithm(design):
    sensors = replace(NXT, gyro_offset_error=-0.7)
    nxt = build("nxtosek", design, DesignOptions(dt=DT))
    cfg = S.balance_config(design, nxt, sensors, DT)
    assert cfg.algorithm == 1
    Ez, Ey, Hz, Hy, Kx, Kw, Wx, Ww = cert._nxtosek(cfg)
    assert Kw.shape == (2, 0) and Ww.shape == (0, 0)
    bal = S.Balancer(design, nxt, sensors)
    rng = np.random.default_rng(8)
    n = 300
    gyro = np.round(cfg.gyro_offset + 20 * np.sin(np.arange(n) * 0.07) + rng.normal(0, 2, n))
    enc = np.cumsum(rng.integers(-2, 3, (n, 2)), axis=0).astype(float)
    z = np.zeros(5)                      # nxtosek_step: its state zeroed at the first call
    vbat = sensors.full_scale_voltage
    r, ke, track = cfg.wheel_radius, cfg.encoder_scale, cfg.track_width
    pwm_span, theta_dot_span = [], []
    for k in range(n):
        y = np.array([gyro[k] - cfg.gyro_offset, enc[k, 0], enc[k, 1], 0.0])     # about the rest
        status, pwm, volts, x_hat = bal.step(gyro[k], enc[k, 0], enc[k, 1], 1000.0 * sensors.battery_voltage)
        assert status == 0
        est = Hz @ z + Hy @ y            # [theta, theta_dot, psi, psi_dot, integral, theta_ref]
        u = Kx @ est
        z = Ez @ z + Ey @ y
        # its x_hat: r theta, r theta_dot, psi, psi_dot, the heading from the encoders, 0
        want = np.array([r * est[0], r * est[1], est[2], est[3], r * (enc[k, 1] - enc[k, 0]) / ke / track, 0.0])
        np.testing.assert_allclose(x_hat, want, rtol=1e-9, atol=1e-12 * (1 + np.abs(want).max()))
        # the PWM: 100 volts / vbat truncated toward zero (nxtOSEK's cast), within one count
        p = 100 * u / vbat
        assert np.all(np.abs(np.asarray(pwm) - p) < 1.0 + 1e-9), (k, pwm, p)
        assert np.all(np.abs(np.asarray(pwm)) <= np.abs(p) + 1e-9)       # toward zero
        pwm_span.append(p[0])
        theta_dot_span.append(est[1])
    assert np.ptp(pwm_span) > 20 and np.ptp(theta_dot_span) > 0.5      # a run that exercises the gains


# ---- 4. the law's derivatives ----

def test_law_derivatives_of_lqr_and_lqi_are_their_gains(design):
    lqr = build("lqr", design, DesignOptions(dt=DT))
    Kx, Kw, Wx, Ww = cert._law(lqr.law())
    assert Kw.shape == (2, 0) and Wx.shape == (0, 6) and Ww.shape == (0, 0)
    np.testing.assert_allclose(Kx, -lqr.K, rtol=1e-9, atol=1e-9 * np.abs(lqr.K).max())
    lqi = build("lqi", design, DesignOptions(dt=DT))
    Kx, Kw, Wx, Ww = cert._law(lqi.law())
    np.testing.assert_allclose(Kx, -lqi.K, rtol=1e-9, atol=1e-9 * np.abs(lqi.K).max())
    np.testing.assert_allclose(Kw, -lqi.Ki, rtol=1e-9, atol=1e-9 * np.abs(lqi.Ki).max())
    # w_next = w + dt [Xr, delta]
    want_wx = np.zeros((2, 6))
    want_wx[0, 0] = want_wx[1, 4] = DT
    np.testing.assert_allclose(Wx, want_wx, rtol=0, atol=1e-12)
    np.testing.assert_allclose(Ww, np.eye(2), rtol=0, atol=1e-12)


def test_law_derivative_of_the_smc_is_its_inner_linear_law(design):
    smc = build("smc", design, DesignOptions(dt=DT))
    Kx, Kw, _, _ = cert._law(smc.law())
    inner = InnerLinear(smc)
    # the reaching law k s / (|s| + phi) differenced over +-h: k / (phi + h), relative error h / phi
    np.testing.assert_allclose(Kx, -inner.K, rtol=1e-5, atol=1e-6 * np.abs(inner.K).max())
    # and not the equivalent control alone: the reaching term is a sizeable part of it
    assert np.abs(Kx + smc.K).max() > 1e-2 * np.abs(inner.K).max()


# ---- 5. the whole linear loop against the sensor-level C loop ----

def _fine(sensors):
    """Quantisation a millionth of the NXT's (gyro, encoders), no noise, a wide gyro range, and the
    PWM's step as small as the balancer allows: 1 % of a 1 V full scale (its battery minimum), with
    a range wide enough never to clip."""
    f = 1e6
    return replace(sensors, gyro_scale=sensors.gyro_scale * f, encoder_counts=sensors.encoder_counts * f,
                   gyro_noise=0.0, gyro_offset=sensors.gyro_offset * f, gyro_min=0.0,
                   gyro_max=2 * sensors.gyro_offset * f, battery_gain=1.25e-4, battery_offset=-1e-3,
                   pwm_max=1e7)


def _rk4_period(A, B, dt, m):
    """The period's map of ``m`` RK4 steps on x' = A x + B u with u held: exactly what the C loop
    computes on the linear plant."""
    h = dt / m
    Ah, eye = A * h, np.eye(6)
    P = eye + Ah + Ah @ Ah / 2 + Ah @ Ah @ Ah / 6 + Ah @ Ah @ Ah @ Ah / 24
    G = (eye * h + A * h ** 2 / 2 + A @ A * h ** 3 / 6 + A @ A @ A * h ** 4 / 24) @ B
    return np.linalg.matrix_power(P, m), sum(np.linalg.matrix_power(P, j) for j in range(m)) @ G


@pytest.mark.parametrize("name,options,quantum", [
    ("lqr", DesignOptions(dt=DT, speed=0.1), 0.5),       # PWM rounded to nearest: half a count
    ("nxtosek", DesignOptions(dt=DT), 1.0),              # truncated toward zero: under a count
])
def test_transition_predicts_the_sensor_level_loop(design, name, options, quantum):
    sensors = _fine(NXT)
    ctrl = build(name, design, options)
    pieces = cert.loop_pieces(design, ctrl, sensors, DT)
    A, B = design.linearize()
    Phi, Gamma = zoh(A, B, DT)
    Smat = cert.sensor_matrix(design.robot.parameters, sensors)
    T = cert.transition(Phi, Gamma, Smat, pieces)
    assert cert.radius_per_call(T) < 1
    substeps = 4
    # The plant is linear, so the tilt's size only shrinks the PWM's quantisation against the motion
    # (0.3 rad stays far from the fall at pi/2).
    x0 = np.array([0.0, 0.0, 0.3, 0.0, 0.0, 0.0])
    run = S.simulate_sensors(design, ctrl, x0, sensors, t_end=0.5, substeps=substeps)
    assert not run.result.fell
    X = np.zeros(pieces.size)
    X[:6] = x0
    if name != "nxtosek":            # the estimator starts its wheel filters at the first reading
        y0 = np.floor(Smat @ x0)
        X[6 + 3:6 + 5] = y0[1:3] / sensors.encoder_scale
    Pr, Gr = _rk4_period(A, B, DT, substeps)
    Tr = cert.transition(Pr, Gr, Smat, pieces)
    n = len(run.result.t)
    exact, rk4 = np.zeros((n, 6)), np.zeros((n, 6))
    Xr = X.copy()
    # The PWM's error (at most `quantum` per cent of vbat on each motor, each period) reaches the
    # state through the loop: bounded by the l1 sums of the loop's responses to it.
    inject = np.zeros((pieces.size, 2))
    inject[:6] = Gr
    bound, acc = np.zeros((n, 6)), np.zeros(6)
    for k in range(n):
        exact[k], rk4[k], bound[k] = X[:6], Xr[:6], acc
        acc = acc + np.abs(inject[:6]).sum(axis=1)
        X, Xr, inject = T @ X, Tr @ Xr, Tr @ inject
    bound *= quantum * sensors.full_scale_voltage / 100
    peak = np.abs(exact).max(axis=0)
    # The tolerance: the quantisation's bound, the RK4 error of 4 steps a period (the difference of
    # the two linear predictions, doubled), and 1e-5 of the peak for the gyro's and encoders'
    # millionth counts.
    tol = bound + 2 * np.abs(rk4 - exact) + 1e-5 * peak
    err = np.abs(run.result.x - exact)
    # the tolerance is tight: under 1 % of each state's peak
    motion = [0, 1, 2, 3]
    assert np.all(tol[:, motion].max(axis=0) < 1e-2 * peak[motion]), tol.max(axis=0) / peak
    assert np.all(err[:, motion] <= tol[:, motion]), (err / np.maximum(tol, 1e-300)).max(axis=0)
    assert np.all(err[:, 4:] <= 1e-12)        # no turn in, none out
    assert peak[2] >= 0.3 and np.ptp(exact[:, 1]) > 0.05


# ---- 6. spectral radius rules ----

@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("every", [1, 2, 10])
def test_radius_per_call_is_the_root_of_the_products_radius(seed, every):
    rng = np.random.default_rng(seed)
    n = 7
    Tb = rng.normal(size=(n, n)) / math.sqrt(n)
    To = rng.normal(size=(n, n)) / math.sqrt(n)
    prod = To.copy()
    for _ in range(every - 1):
        prod = prod @ Tb
    want = np.abs(np.linalg.eigvals(prod)).max() ** (1.0 / every)
    assert cert.radius_per_call(Tb, To, every) == pytest.approx(want, rel=1e-12)
    assert cert.radius_per_call(Tb) == pytest.approx(np.abs(np.linalg.eigvals(Tb)).max(), rel=1e-12)
    # batched: (..., n, n)
    both = cert.radius_per_call(np.stack([Tb, To]), np.stack([To, Tb]), every)
    assert both.shape == (2,) and both[0] == pytest.approx(want, rel=1e-12)


def test_neutral_modes_are_left_out_only_within_the_tolerance():
    rng = np.random.default_rng(2)
    V = rng.normal(size=(4, 4)) + 4 * np.eye(4)
    Vi = np.linalg.inv(V)
    tol = cert.NEUTRAL_TOL
    assert 1e-9 <= tol <= 1e-5

    def similar(*eig):
        return V @ np.diag(eig) @ Vi
    # an eigenvalue at 1 (to rounding) is a neutral equilibrium: the radius is the others'
    T = similar(1.0, 0.9, -0.5, 0.2)
    assert cert.neutral_modes(T) == 1
    assert cert.radius_per_call(T) == pytest.approx(0.9, rel=1e-9)
    assert cert.radius_per_call(similar(1 + 0.3 * tol, 0.9, 0.1, 0.2)) == pytest.approx(0.9, rel=1e-9)
    # 1 + 3 tol is a (slow) motion: counted, and above 1
    T = similar(1 + 3 * tol, 0.9, 0.1, 0.2)
    assert cert.neutral_modes(T) == 0
    assert cert.radius_per_call(T) > 1
    # -1 is a motion (the 125 Hz mode), never neutral
    assert cert.radius_per_call(similar(-1.0, 0.5, 0.1, 0.2)) == pytest.approx(1.0, rel=1e-9)
    assert cert.neutral_modes(similar(1.0, 1.0, 0.5, 0.2)) == 2


def test_envelope_radius_cases_are_the_schedules_radii(design):
    """envelope_radius's cases against the transition at each case's periods, composed here."""
    ctrl = build("lqr", design, DesignOptions(dt=DT, speed=0.1))
    sensors = replace(NXT, period_max=0.0055, overrun_period=0.009, overrun_every=7)
    pieces = cert.loop_pieces(design, ctrl, sensors, DT)
    A, B = design.linearize()
    Smat = cert.sensor_matrix(design.robot.parameters, sensors)

    def T(h):
        Phi, Gamma = zoh(A, B, h)
        return cert.transition(Phi, Gamma, Smat, pieces)

    def rho(M):
        lam = np.linalg.eigvals(M)
        return np.abs(lam[np.abs(lam - 1) >= cert.NEUTRAL_TOL]).max()
    out = cert.envelope_radius(pieces, A[None], B[None], [design.robot.parameters], sensors)
    env = sensors.envelope
    assert env["period_min"] == pytest.approx(0.9 * DT) and env["period_max"] == 0.0055
    want = {"nominal": rho(T(DT)),
            "fast": max(rho(T(h)) for h in np.linspace(DT, env["period_min"], 9)[1:]),
            "slow": max(rho(T(h)) for h in np.linspace(DT, env["period_max"], 9)[1:]),
            "overrun": rho(T(0.009) @ np.linalg.matrix_power(T(DT), 6)) ** (1 / 7),
            "slow+overrun": rho(T(0.009) @ np.linalg.matrix_power(T(0.0055), 6)) ** (1 / 7)}
    for case, value in want.items():
        assert out["cases"][case] == pytest.approx(value, rel=1e-9), case
    assert out["worst"] == max(want.values()) and out["worst_case"] == max(want, key=want.get)
    assert out["nominal"] == pytest.approx(want["nominal"], rel=1e-9)
    assert out["cases"]["slow"] != pytest.approx(out["cases"]["nominal"], rel=1e-6)   # the case matters


# ---- 7. today's failures caught, and every law certified after tuning ----

def test_full_state_lqr_has_the_unstable_125_hz_mode_and_is_not_certified(design):
    lqr = build("lqr", design, DesignOptions(dt=DT))
    pieces = cert.loop_pieces(design, lqr, NXT, DT)
    A, B = design.linearize()
    Phi, Gamma = zoh(A, B, DT)
    lam = np.linalg.eigvals(cert.transition(Phi, Gamma, cert.sensor_matrix(design.robot.parameters, NXT), pieces))
    worst = lam[np.argmax(np.abs(lam) * (np.abs(lam - 1) >= cert.NEUTRAL_TOL))]
    assert worst.real == pytest.approx(-1.0067, abs=5e-4) and abs(worst.imag) < 1e-9 and abs(worst) > 1
    c = realloop.certify("lqr", lqr, design, NXT)
    assert not c.certified
    assert c.spectral_radius["nominal"] == pytest.approx(abs(worst), rel=1e-9)
    assert any(r.startswith("PWM rms at rest") for r in c.reasons), c.reasons
    assert c.rest["pwm_rms_percent"] > 5 * realloop.REST_PWM_MAX      # a saturated limit cycle
    # it stays up in the timing cases, but rocks: held by the tilt limit, not by a fall
    assert any(r.startswith("rest/overrun: tilt rms") for r in c.reasons), c.reasons
    assert c.held["rest/overrun"]["fall_time_s"] is None and not c.held["rest/overrun"]["up"]


def test_robust_smc_at_its_own_speed_is_not_certified_in_the_slow_case(design):
    smc = build("smc", design, DesignOptions(dt=DT))
    c = realloop.certify("smc", smc, design, NXT)
    assert not c.certified
    assert c.spectral_radius["nominal"] < 1 < c.spectral_radius["slow"]
    assert c.envelope["period_max"] == pytest.approx(0.005)
    assert any(r.startswith("rest/slow:") for r in c.reasons), c.reasons
    assert any(r.startswith("spectral radius") and "slow" in r for r in c.reasons), c.reasons
    assert not c.held["rest/slow"]["up"]


@pytest.fixture(scope="module")
def tuned(design):
    return {name: realloop.tune(name, design, NXT) for name in TUNED}


def _independent_run(physics, ctrl, sensors, seed):
    """A sensor-level run at rest the certificate did not make: another noise seed, 1 count of gyro
    noise, every period drawn uniformly in [period_min, period_max]."""
    env = sensors.envelope
    n = int(round(realloop.CHECK_TIME / sensors.period))
    periods = np.random.default_rng(seed).uniform(env["period_min"], env["period_max"], n)
    noisy = replace(sensors, gyro_noise=realloop.REST_NOISE)
    run = S.simulate_sensors(physics, ctrl, np.zeros(6), noisy, t_end=realloop.CHECK_TIME, periods=periods,
                             seed=seed + 1000)
    keep = run.result.t >= realloop.SETTLE
    return run, _rms(run.pwm[keep])


@pytest.mark.parametrize("name", TUNED)
def test_every_law_is_certified_after_tuning(tuned, physics, name):
    ctrl, c = tuned[name]
    assert c.certified and c.reasons == [], c.reasons
    assert c.spectral_radius["worst"] < 1
    # the box is a second level: the sliding-mode laws hold it, the LQR and LQI on the nominal
    # model do not (a corner robot of the +-20 % box is unstable with every speed of the grid)
    assert c.box["certified"] == (c.box["nominal_period"] < 1) == (name in ("smc", "smc-linear", "ismc", "sta"))
    assert c.rest["pwm_rms_percent"] <= realloop.REST_PWM_MAX
    assert all(v["up"] for v in c.held.values()) and len(c.held) == 5 + 8
    run, pwm_rms = _independent_run(physics, ctrl, NXT, seed=21)
    assert not run.result.fell and pwm_rms <= realloop.REST_PWM_MAX, (name, pwm_rms)


# ---- 8. the period schedule ----

def test_uniform_periods_equal_no_schedule_bit_for_bit(physics):
    lqr = build("lqr", physics, DesignOptions(dt=DT, speed=0.1))
    x0 = [0.0, 0.1, 0.05, 0.0, 0.01, 0.0]
    a = S.simulate_sensors(physics, lqr, x0, NXT, t_end=1.0, seed=3)
    b = S.simulate_sensors(physics, lqr, x0, NXT, t_end=1.0, seed=3, periods=np.full(250, DT))
    for field in ("x", "u"):
        assert np.array_equal(getattr(a.result, field), getattr(b.result, field))
    assert np.array_equal(a.x_hat, b.x_hat) and np.array_equal(a.pwm, b.pwm)
    assert a.result.substeps == b.result.substeps
    np.testing.assert_allclose(a.result.t, b.result.t, rtol=0, atol=1e-12)
    assert np.ptp(a.pwm) > 0


def test_lanes_equal_the_scalar_loop_with_a_schedule_and_t_is_the_true_time(physics):
    lqr = build("lqr", physics, DesignOptions(dt=DT, speed=0.2))
    x0 = np.array([[0.0, 0.1, 0.05, 0.0, 0.01, 0.0], [0.02, 0.0, -0.04, 0.1, 0.0, 0.2],
                   [0.0, -0.2, 0.08, 0.0, -0.02, 0.0]])
    periods = np.random.default_rng(6).uniform(0.0036, 0.005, 250)
    periods[9::10] = 0.008
    runs = [S.simulate_sensors(physics, lqr, x0, NXT, t_end=1.0, seed=4, periods=periods, lanes=lanes)
            for lanes in (False, True)]
    a, b = runs
    for field in ("x", "u"):
        assert np.array_equal(getattr(a.result, field), getattr(b.result, field), equal_nan=True)
    assert np.array_equal(a.x_hat, b.x_hat, equal_nan=True) and np.array_equal(a.pwm, b.pwm)
    assert np.array_equal(a.result.t, np.concatenate([[0.0], np.cumsum(periods)]))
    # the schedule reaches the plant: another schedule, another trajectory
    c = S.simulate_sensors(physics, lqr, x0, NXT, t_end=1.0, seed=4, lanes=True)
    assert not np.array_equal(a.result.x, c.result.x)
    assert not np.any(a.result.fell)


def test_schedule_puts_the_overruns_on_every_nth_call():
    env = replace(NXT, overrun_every=4).envelope
    s = timing.schedule(env, "overrun", 13)
    want = np.full(13, DT)
    want[[3, 7, 11]] = 2 * DT
    assert np.array_equal(s, want)
    s = timing.schedule(env, "slow+overrun", 9)
    assert np.array_equal(s, np.where(np.arange(9) % 4 == 3, 2 * DT, 1.25 * DT))
    assert np.array_equal(timing.schedule(env, "fast", 5), np.full(5, 0.9 * DT))
    assert np.array_equal(timing.schedule(env, "slow", 5), np.full(5, 1.25 * DT))
    assert np.array_equal(timing.schedule(env, "nominal", 5), np.full(5, DT))
    assert np.array_equal(timing.schedule(replace(NXT, overrun_every=0).envelope, "overrun", 5), np.full(5, DT))
    # calls covering 10 s of true time: 10 periods are 9 x 4 ms + 8 ms = 44 ms on the default envelope
    assert timing.calls_for(NXT.envelope, "overrun", 0.44) == 100
    assert timing.calls_for(NXT.envelope, "slow", 10.0) == 2000
    assert timing.calls_for(NXT.envelope, "nominal", 10.0) == 2500
    with pytest.raises(InputError, match="timing case"):
        timing.schedule(env, "late", 5)


@pytest.mark.parametrize("periods", [np.full(249, DT), np.full(251, DT), np.zeros(250),
                                     np.r_[np.full(249, DT), np.nan], np.r_[np.full(249, DT), -DT],
                                     np.r_[np.full(249, DT), np.inf]])
def test_invalid_periods_are_refused(physics, periods):
    lqr = build("lqr", physics, DesignOptions(dt=DT))
    with pytest.raises(InputError, match="periods"):
        S.simulate_sensors(physics, lqr, np.zeros(6), NXT, t_end=1.0, periods=periods)


# ---- 9. random robots, and the envelope's defaults ----

@pytest.mark.parametrize("seed", range(3))
def test_random_robot_lqr_is_certified_truly_or_says_why_not(seed):
    robot = random_robot(seed)
    design = twip.Plant(robot, "physics-linear")
    ctrl, c = realloop.tune("lqr", design, NXT)
    if not c.certified:
        assert c.reasons and all(isinstance(r, str) and r for r in c.reasons)
        return
    assert c.reasons == [] and c.spectral_radius["worst"] < 1
    run, pwm_rms = _independent_run(twip.Plant(robot, "physics"), ctrl, NXT, seed=50 + seed)
    assert not run.result.fell and pwm_rms <= realloop.REST_PWM_MAX, pwm_rms


def test_envelope_defaults_scale_with_the_period():
    assert (sm.ENVELOPE_MIN, sm.ENVELOPE_MAX, sm.ENVELOPE_OVERRUN, sm.ENVELOPE_EVERY) == (0.9, 1.25, 2.0, 10)
    # the NXT: 3.6-5.0 ms and 8 ms every 10th call at 4 ms
    env = NXT.envelope
    assert env == pytest.approx({"period": 0.004, "period_min": 0.0036, "period_max": 0.005,
                                 "overrun_period": 0.008, "overrun_every": 10}, rel=1e-12)
    for period in (0.002, 0.01, 0.0125):
        env = sm.SensorModel(period=period).envelope
        assert env["period_min"] == pytest.approx(0.9 * period, rel=1e-12)
        assert env["period_max"] == pytest.approx(1.25 * period, rel=1e-12)
        assert env["overrun_period"] == pytest.approx(2 * period, rel=1e-12)
        assert env["overrun_every"] == 10
    # declared values are kept, and an envelope outside its rule is refused
    table = sm.sensors_from_table({"period_min": 0.003, "overrun_period": 0.01}, "t").envelope
    assert table["period_min"] == 0.003 and table["overrun_period"] == 0.01 and table["period_max"] == 0.005
    for bad in ({"period_min": 0.005}, {"period_max": 0.003}, {"overrun_period": 0.05}, {"period_min": 0.0}):
        with pytest.raises(InputError):
            sm.sensors_from_table(bad, "t")


def test_overrun_every_is_a_sensors_key():
    assert sm.sensors_from_table({"overrun_every": 0}, "t").envelope["overrun_every"] == 0
    assert sm.load_sensors("nxt", overrides=["overrun_every=5"]).envelope["overrun_every"] == 5


def test_gyro_walk_follows_the_true_time_of_a_schedule():
    model = S.SensorModel(gyro_noise=0.0, gyro_walk=0.5)
    periods = np.full(2500, DT)
    periods[0] = DT / 10                  # a short first call
    t = np.concatenate([[0.0], np.cumsum(periods)])
    bias = S.gyro_bias(model, t, 4000, np.random.default_rng(1))
    # a Wiener process: variance walk^2 t at the true time t (sampling error about 2 %)
    assert abs(np.var(bias[:, -1] - 600.0) / (0.25 * t[-1]) - 1) < 0.1
