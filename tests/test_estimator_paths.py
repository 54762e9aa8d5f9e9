"""One estimator path for every law (issue 31, item 3): nxtOSEK's gains on the toolkit's estimator,
and any law on nxtOSEK's estimate (``TWIP_BAL_NXTOSEK_ESTIMATE``), so that a comparison can tell a
law from its estimator.

Checked against independent computations: the compiled balancer's estimate against the
certificate's linear pieces for that path, the lanes against the scalar loop bit for bit, and the
published algorithm's estimate (the nxtosek controller) against the new path's (the same numbers).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.control import DesignOptions, build
from twip_codegen.control import certificate as cert
from twip_codegen.core.errors import InputError
from twip_codegen.sim import sensors as S

NXT = S.SENSOR_PRESETS["nxt"]
DT = NXT.period


@pytest.fixture(scope="module")
def design():
    return twip.Plant("nxtway-gs", "physics-linear")


def _readings(cfg, n=300, seed=8):
    rng = np.random.default_rng(seed)
    gyro = np.round(cfg.gyro_offset + 20 * np.sin(np.arange(n) * 0.07) + rng.normal(0, 2, n))
    enc = np.cumsum(rng.integers(-2, 3, (n, 2)), axis=0).astype(float)
    return gyro, enc


def test_the_paths_configure_the_balancer(design):
    own = S.balance_config(design, build("nxtosek", design, DesignOptions(dt=DT)), NXT, DT)
    toolkit = S.balance_config(design, build("nxtosek", design, DesignOptions(dt=DT, estimator="toolkit")), NXT, DT)
    on_nxt = S.balance_config(design, build("lqr", design, DesignOptions(dt=DT, estimator="nxtosek")), NXT, DT)
    assert (own.algorithm, toolkit.algorithm, on_nxt.algorithm) == (1, 0, 2)
    assert list(on_nxt.nxt) == list(own.nxt) and on_nxt.turn_gain == own.turn_gain
    with pytest.raises(InputError, match="estimator 'kalman'"):
        build("lqr", design, DesignOptions(dt=DT, estimator="kalman"))


def test_a_law_on_nxtoseks_estimate_sees_what_nxtoseks_algorithm_estimates(design):
    # the same readings through the published algorithm and through the new path: the same x_hat
    sensors = replace(NXT, gyro_offset_error=-0.7)
    published = S.Balancer(design, build("nxtosek", design, DesignOptions(dt=DT)), sensors)
    lqr = build("lqr", design, DesignOptions(dt=DT, estimator="nxtosek", speed=0.3))
    on_nxt = S.Balancer(design, lqr, sensors)
    cfg = S.balance_config(design, lqr, sensors, DT)
    pieces = cert.loop_pieces(design, lqr, sensors, DT)
    gyro, enc = _readings(cfg)
    z = np.zeros(5)
    vbat = sensors.full_scale_voltage
    for k in range(len(gyro)):
        mv = 1000.0 * sensors.battery_voltage
        _, _, _, x_pub = published.step(gyro[k], enc[k, 0], enc[k, 1], mv)
        status, pwm, _, x_hat = on_nxt.step(gyro[k], enc[k, 0], enc[k, 1], mv)
        assert status == 0
        np.testing.assert_array_equal(x_hat, x_pub)
        # the certificate's pieces of this path: the estimate in eq. (13)'s order, then the law's volts
        y = np.array([gyro[k] - cfg.gyro_offset, enc[k, 0], enc[k, 1], 0.0])
        want = pieces.Hz @ z + pieces.Hy @ y
        z = pieces.Ez @ z + pieces.Ey @ y
        want[5] = 0.0
        np.testing.assert_allclose(x_hat, want, rtol=1e-9, atol=1e-12 * (1 + np.abs(want).max()))
        u = np.clip(100 * np.clip(-lqr.K @ x_hat, -lqr.u_max, lqr.u_max) / vbat, -sensors.pwm_max, sensors.pwm_max)
        assert np.all(np.abs(np.asarray(pwm) - u) <= 0.5 + 1e-9), (k, pwm, u)


def test_the_lanes_equal_the_scalar_loop_on_nxtoseks_estimate(design):
    plant = twip.Plant("nxtway-gs", "physics")
    ctrl = build("lqr", design, DesignOptions(dt=DT, estimator="nxtosek", speed=0.3))
    x0 = np.array([[0, 0, 0.02, 0, 0, 0], [0, 0.1, 0, 0, 0, 0], [0, 0, -0.01, 0.1, 0, 0]])
    a = S.simulate_sensors(plant, ctrl, x0, NXT, t_end=2.0, lanes=True, seed=[1, 2, 3])
    b = S.simulate_sensors(plant, ctrl, x0, NXT, t_end=2.0, lanes=False, seed=[1, 2, 3])
    assert not np.any(a.result.fell)
    np.testing.assert_array_equal(a.result.x, b.result.x)
    np.testing.assert_array_equal(a.pwm, b.pwm)


def test_nxtoseks_gains_on_the_toolkits_estimator_are_its_lqi_law(design):
    plant = twip.Plant("nxtway-gs", "physics")
    nxt = build("nxtosek", design, DesignOptions(dt=DT, estimator="toolkit"))
    lqi = nxt.law()
    assert lqi.kind == "lqi" and getattr(nxt, "balance", None) is None
    res = S.simulate_sensors(plant, nxt, [0, 0, 0.02, 0, 0, 0], NXT, t_end=3.0)
    assert not res.result.fell


def test_a_law_on_nxtoseks_estimate_is_not_exported(design, tmp_path):
    from twip_codegen.firmware.export_nxtosek import export_nxtosek
    lqr = build("lqr", design, DesignOptions(dt=DT, estimator="nxtosek"))
    with pytest.raises(InputError, match="a study, not a drop-in"):
        export_nxtosek(design.robot, lqr, tmp_path / "x", NXT)
    assert not (tmp_path / "x").exists()


def test_the_command_line_takes_the_estimator_at_the_sensor_level_only(tmp_path, capsys):
    from twip_codegen import cli
    assert cli.main(["simulate", "--estimator", "nxtosek", "--t-end", "0.1"]) == 2
    assert "acts at the sensor level" in capsys.readouterr().err
    assert cli.main(["simulate", "--sensors", "nxt", "--estimator", "nxtosek", "--controller", "lqr",
                     "--t-end", "1", "--json"]) == 0
