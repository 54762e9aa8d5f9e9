"""The sensor and actuator conversions against an independent implementation written here in numpy.

* Readings (``twip_rt_read_sensors``, both loops' sensor model): the gyro in whole ADC counts
  (nearest: ``floor(scale * theta_p_dot + bias + 1/2)``, clamped to ``[gyro_min, gyro_max]``), the
  encoders in whole counts of the motor relative to the body (floor, both signs:
  ``floor(counts / 2 pi * ((Xr -+ D/2 delta) / r - theta_p))``), the battery in mV, the
  accelerometer's pitch; over random states and random sensor models.
* The PWM of the derived estimator's path: ``round-half-away(clip(100 u / vbat, +-pwm_max))`` with
  ``vbat = battery_gain * mV - battery_offset``, ``u`` the law's volts on the estimate; and the
  volts the motors get, ``pwm / 100 * vbat``.
* nxtOSEK's algorithm (balancer.c as published, its gains of balancer_param.c) over a sequence of
  readings with commands, its PWM truncated toward zero (a cast to ``signed char``) on both signs.
* The sensor-level loop: every sample's volts are its PWM times the battery's full scale / 100.
* The gyro's offset, drift, random walk and noise (``gyro_bias``) against its stated formula.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.control import DesignOptions, build
from twip_codegen.sim import sensors as S

DT = 0.004
NXT = S.SENSOR_PRESETS["nxt"]
# nxtOSEK's balancer_param.c (NXTway-GS, Yamamoto 2008): state feedback, integral, the two filters
K_F = np.array([-0.870303, -31.9978, -1.1566, -2.78873])
K_I = -0.44721
A_D, A_R = 0.8, 0.996
BATTERY_GAIN, BATTERY_OFFSET = 0.001089, 0.625


@pytest.fixture(scope="module")
def plant():
    return twip.Plant("nxtway-gs", "physics")


@pytest.fixture(scope="module")
def design():
    return twip.Plant("nxtway-gs", "physics-linear")


def _readings(plant, model, x, bias, accel_noise):
    """Our readings of state x (6,)."""
    r, D = plant.robot.parameters["wheel_radius"], plant.robot.parameters["track_width"]
    counts = model.encoder_counts / (2 * math.pi)
    th_l = (x[0] - D / 2 * x[4]) / r - x[2]
    th_r = (x[0] + D / 2 * x[4]) / r - x[2]
    gyro = min(max(math.floor(model.gyro_scale * x[3] + bias + 0.5), model.gyro_min), model.gyro_max)
    return {"gyro": float(gyro), "encoder": [float(math.floor(counts * th_l)), float(math.floor(counts * th_r))],
            "battery": 1000.0 * model.battery_voltage,
            "accel_pitch": x[2] + accel_noise if model.accelerometer else 0.0}


def test_readings_of_random_states_and_sensor_models(plant):
    rng = np.random.default_rng(37)
    for k in range(400):
        model = replace(NXT, gyro_scale=float(rng.choice([57.29578, 131.0, -57.29578, 16.4])),
                        encoder_counts=float(rng.choice([360.0, 720.0, 1000.0, 48.0])),
                        gyro_min=float(rng.choice([0.0, -440.0])), gyro_max=float(rng.choice([1023.0, 440.0])),
                        battery_voltage=float(rng.uniform(6.0, 9.5)), accelerometer=bool(k % 2))
        x = np.array([rng.uniform(-2, 2), rng.uniform(-1, 1), rng.uniform(-0.8, 0.8), rng.uniform(-12, 12),
                      rng.uniform(-4, 4), rng.uniform(-3, 3)])
        if k % 5 == 0:
            x[3] = rng.uniform(-0.05, 0.05)     # near zero rate: the rounding of the bias decides
        bias = float(rng.uniform(-5, 5) + rng.choice([0.0, 600.0]))
        noise = float(rng.normal(0, 0.01))
        got = S.read_sensors(plant, model, x, bias, noise)
        want = _readings(plant, model, x, bias, noise)
        assert got == pytest.approx(want, rel=0, abs=1e-12), (k, x, bias)


def test_readings_at_the_edges_of_whole_counts(plant):
    """Exactly on and just off a whole count, both signs: floor for the encoders (a quadrature
    counter), nearest for the gyro (half a count rounds up), both signs of every quantity."""
    r = plant.robot.parameters["wheel_radius"]
    per_count = 2 * math.pi / NXT.encoder_counts          # rad per encoder count
    for n in (-3, -1, 0, 1, 2):
        for eps in (-1e-9, 1e-9):
            x = np.array([(n * per_count + eps) * r, 0, 0, 0, 0, 0])
            got = S.read_sensors(plant, NXT, x, 600.0)["encoder"]
            assert got == [math.floor(n + eps / per_count)] * 2, (n, eps, got)
    for frac, want in ((0.49, 600.0), (0.5, 601.0), (-0.49, 600.0), (-0.51, 599.0), (-0.5, 600.0)):
        assert S.read_sensors(plant, NXT, np.zeros(6), 600.0 + frac)["gyro"] == want, frac
    # clamped at both ends of the range
    assert S.read_sensors(plant, NXT, np.array([0, 0, 0, 30.0, 0, 0]), 600.0)["gyro"] == NXT.gyro_max
    assert S.read_sensors(plant, NXT, np.array([0, 0, 0, -30.0, 0, 0]), 600.0)["gyro"] == NXT.gyro_min


def _pwm_round(volts, vbat, pwm_max):
    p = np.clip(100.0 * np.asarray(volts) / vbat, -pwm_max, pwm_max)
    return (np.sign(p) * np.floor(np.abs(p) + 0.5)).astype(int)


@pytest.mark.parametrize("pwm_max", [100.0, 63.0])
def test_estimator_path_pwm_rounds_to_nearest_of_the_laws_volts_over_the_battery(plant, design, pwm_max):
    ctrl = build("lqr", design, DesignOptions(dt=DT))
    K, u_max = ctrl.K, ctrl.u_max
    rng = np.random.default_rng(5)
    model = replace(NXT, pwm_max=pwm_max)
    seen = set()
    for k in range(250):
        mv = float(rng.uniform(4000.0, 9500.0))
        bal = S.Balancer(plant, ctrl, model)
        gyro = float(np.round(600 + rng.uniform(-60, 60)))
        enc = [float(np.round(rng.uniform(-30, 30))) for _ in range(2)]
        status, pwm, volts, xh = bal.step(gyro, enc[0], enc[1], mv)
        assert status == 0
        vbat = BATTERY_GAIN * mv - BATTERY_OFFSET
        u = np.clip(-K @ xh, -u_max, u_max)
        want = _pwm_round(u, vbat, pwm_max)
        assert pwm == want.tolist(), (k, u, vbat, pwm)
        np.testing.assert_allclose(volts, want / 100.0 * vbat, rtol=1e-15, atol=0)
        seen.update(np.sign(want).tolist())
        seen.update("clip" for p in want if abs(p) == pwm_max)
    assert {-1, 1, "clip"} <= seen           # both signs and the limit were exercised


class _NxtOsek:
    """nxtOSEK's balance_control (balancer.c), our transcription; speed in m/s, turn rate in rad/s
    as the toolkit maps them (``speed / r`` rad/s of the wheels; ``-turn_rate / turn_gain``)."""

    def __init__(self, offset, gyro_scale, enc_scale, r, dt, k_turn, turn_gain):
        self.s = np.zeros(5)        # err_theta, theta_ref, thetadot_cmd_lpf, psi, theta_lpf
        self.offset, self.gs, self.es, self.r, self.dt = offset, gyro_scale, enc_scale, r, dt
        self.k_turn, self.turn_gain = k_turn, turn_gain

    def step(self, gyro, enc_l, enc_r, mv, speed, turn_rate):
        err, theta_ref, cmd_lpf, psi, theta_lpf_prev = self.s
        cmd_lpf_new = speed / self.r * (1 - A_R) + A_R * cmd_lpf
        theta = (enc_l / self.es + psi + enc_r / self.es + psi) / 2
        theta_lpf = (1 - A_D) * theta + A_D * theta_lpf_prev
        psidot = (gyro - self.offset) / self.gs
        ref = np.array([theta_ref, 0.0, cmd_lpf_new, 0.0])
        state = np.array([theta, psi, (theta_lpf - theta_lpf_prev) / self.dt, psidot])
        pwm = ((ref - state) @ K_F + K_I * err) / (BATTERY_GAIN * mv - BATTERY_OFFSET) * 100
        turn = -turn_rate / self.turn_gain * self.k_turn
        out = [int(np.trunc(np.clip(pwm + turn, -100, 100))), int(np.trunc(np.clip(pwm - turn, -100, 100)))]
        self.s = np.array([(theta_ref - theta) * self.dt + err, self.dt * cmd_lpf_new + theta_ref, cmd_lpf_new,
                           self.dt * psidot + psi, theta_lpf])
        return out, (pwm + turn, pwm - turn)


def test_nxtoseks_algorithm_and_its_truncated_pwm_over_a_run_of_readings(plant, design):
    ctrl = build("nxtosek", design, DesignOptions(dt=DT))
    bal = S.Balancer(plant, ctrl, NXT)
    cfg = bal._cfg
    np.testing.assert_array_equal(list(cfg.nxt)[:7], [*K_F, K_I, A_D, A_R])   # the published gains
    ours = _NxtOsek(NXT.gyro_offset, NXT.gyro_scale, NXT.encoder_scale, plant.robot.parameters["wheel_radius"],
                    DT, cfg.nxt[7], cfg.turn_gain)
    rng = np.random.default_rng(8)
    enc = np.zeros(2)
    fractions = []
    for k in range(400):
        gyro = float(np.round(600 + 40 * math.sin(k / 17) + rng.uniform(-8, 8)))
        enc = enc + np.round(rng.uniform(-6, 6, 2))
        mv = float(rng.uniform(6500, 8500))
        speed, turn = float(rng.uniform(-0.3, 0.3)), float(rng.uniform(-1.5, 1.5))
        status, pwm, volts, _ = bal.step(gyro, enc[0], enc[1], mv, speed=speed, turn_rate=turn)
        want, raw = ours.step(gyro, enc[0], enc[1], mv, speed, turn)
        assert status == 0
        assert pwm == want, (k, raw, pwm)
        np.testing.assert_allclose(volts, np.array(want) / 100 * (BATTERY_GAIN * mv - BATTERY_OFFSET),
                                   rtol=1e-15)
        fractions += [r for r in raw if abs(r) < 100]
    fractions = np.array(fractions)
    # truncation was decided on both signs, away from whole numbers (round would differ here)
    frac = np.abs(fractions) % 1
    assert np.sum((fractions < 0) & (frac > 0.5)) > 20 and np.sum((fractions > 0) & (frac > 0.5)) > 20


@pytest.mark.parametrize("name", ["lqr", "lqi", "nxtosek"])
def test_sensor_level_volts_are_the_pwm_of_the_battery(plant, design, name):
    ctrl = build(name, design, DesignOptions(dt=DT))
    model = replace(NXT, battery_voltage=7.3, gyro_noise=1.0, pwm_max=90.0)
    sr = S.simulate_sensors(plant, ctrl, [0.0, 0.2, 0.05, 0.0, 0.1, 0.0], model, t_end=1.0, seed=3)
    assert not sr.result.fell
    vbat = BATTERY_GAIN * 7300.0 - BATTERY_OFFSET
    assert model.full_scale_voltage == pytest.approx(vbat, rel=1e-15)
    pwm = np.asarray(sr.pwm)
    assert np.all(np.abs(pwm) <= 90) and np.any(pwm != 0)
    np.testing.assert_allclose(sr.result.u, pwm / 100.0 * vbat, rtol=1e-15, atol=0)


def test_gyro_bias_is_offset_plus_drift_plus_walk_plus_noise():
    model = replace(NXT, gyro_offset=612.0, gyro_drift=0.3, gyro_walk=0.7, gyro_noise=0.9)
    t = np.concatenate([[0.0], np.cumsum(np.random.default_rng(1).uniform(0.003, 0.006, 300))])
    got = S.gyro_bias(model, t, 3, np.random.default_rng(42))
    rng = np.random.default_rng(42)
    walk = rng.standard_normal((3, t.size)) * np.sqrt(np.diff(t, prepend=0.0)) * 0.7
    walk[:, 0] = 0.0
    white = rng.standard_normal((3, t.size)) * 0.9
    np.testing.assert_allclose(got, 612.0 + 0.3 * t + np.cumsum(walk, axis=1) + white, rtol=1e-14, atol=1e-12)
    assert model.encoder_scale == pytest.approx(360.0 / (2 * math.pi), rel=1e-15)
