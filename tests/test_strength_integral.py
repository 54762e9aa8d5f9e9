"""Integral action, channel by channel: each integrated channel (position ``Xr`` and heading
``delta``) removes a constant disturbance on that channel, and only that channel's integral does it.

A constant voltage offset on both motors (common mode) pushes the position channel; opposite
offsets (differential) push the heading channel.  The LQI (``u = -K x - Ki z``, ``z`` the
integrals of ``Xr`` and ``delta``) brings that channel back to zero; the same law with that
channel's column of ``Ki`` zeroed leaves the steady error of proportional feedback, which we
predict independently from the ZOH model (SciPy's ``cont2discrete``): the equilibrium of
``x = Phi x + Gamma (-K x - Ki z + d)`` with the remaining integral's channel at zero.  Zeroing
the *other* channel's column changes nothing of it.  At the full state (the nominal LQI) and at the
sensor level (the LQI re-tuned for the loop that runs, :func:`~twip_codegen.control.realloop.tune`,
on the NXT's sensors: the integral removes the disturbance down to the PWM's quantisation).  The
sliding-mode laws with an integral (ismc's ``z``, the super-twisting ``w``) remove both.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import cont2discrete

import twip_codegen as twip
from twip_codegen.control import DesignOptions, build
from twip_codegen.control.realloop import tune
from twip_codegen.sim import sensors as S

DT = 0.004
COMMON, DIFFERENTIAL = np.array([0.3, 0.3]), np.array([0.3, -0.3])
CHANNEL = {"position": (0, COMMON), "heading": (4, DIFFERENTIAL)}    # state index, disturbance


@pytest.fixture(scope="module")
def design():
    return twip.Plant("nxtway-gs", "physics-linear")


def _without(ctrl, column: int):
    """The LQI's law with one integral's gain column zeroed (0: position, 1: heading)."""
    law = ctrl.law()
    Ki = np.array(law.Ki, dtype=float)
    Ki[:, column] = 0.0
    return twip.ControlLaw("lqi", {"K": law.K, "Ki": Ki}, law.u_max, law.dt)


def _predicted_error(design, K, Ki, d, kept: int | None):
    """Steady state of the ZOH loop with the integral of state ``kept`` (0 or 4; None: none) fed
    back: unknowns x (6) and that integral's z; the kept channel's state is zero."""
    A, B = design.linearize()
    Phi, Gamma, *_ = cont2discrete((A, B, np.eye(6), np.zeros((6, 2))), DT, method="zoh")
    # x = Phi x + Gamma (-K x - ki z + d)  and, if kept, x[kept] = 0
    rows = [np.hstack([np.eye(6) - Phi + Gamma @ K, Gamma @ Ki[:, [0 if kept == 0 else 1]]])]
    rhs = [Gamma @ d]
    if kept is not None:
        e = np.zeros((1, 7))
        e[0, kept] = 1.0
        rows.append(e)
        rhs.append(np.zeros(1))
    else:
        rows[0] = rows[0][:, :6]
    M, b = np.vstack(rows), np.concatenate(rhs)
    sol = np.linalg.lstsq(M, b, rcond=None)[0]
    assert np.allclose(M @ sol, b, atol=1e-12)
    return sol[:6]


@pytest.mark.parametrize("channel", ["position", "heading"])
def test_full_state_each_integral_removes_its_own_channels_disturbance(design, channel):
    plant = twip.Plant("nxtway-gs", "physics-linear")
    lqi = build("lqi", design, DesignOptions(dt=DT))
    index, d = CHANNEL[channel]
    own, other = (0, 1) if channel == "position" else (1, 0)
    runs = {}
    for label, law in (("both", lqi.law()), ("without own", _without(lqi, own)),
                       ("without other", _without(lqi, other))):
        res = twip.simulate(plant, law, np.zeros(6), t_end=60.0, dt=DT, input_offset=d)
        assert not res.fell
        runs[label] = res.x[-1]
    # with its own integral (alone or with the other) the channel returns to zero
    assert abs(runs["both"][index]) < 1e-6
    assert abs(runs["without other"][index]) < 1e-6
    # without it: the proportional loop's steady error, as predicted from the ZOH model
    want = _predicted_error(design, lqi.K, np.zeros((2, 2)), d, None)
    assert abs(want[index]) > 1e-3
    np.testing.assert_allclose(runs["without own"][index], want[index], rtol=1e-4)


@pytest.fixture(scope="module")
def tuned(design):
    ctrl, _ = tune("lqi", design, S.SENSOR_PRESETS["nxt"])
    return ctrl


@pytest.mark.parametrize("channel", ["position", "heading"])
def test_sensor_level_each_integral_removes_its_own_channels_disturbance(tuned, channel):
    plant = twip.Plant("nxtway-gs", "physics")
    sensors = S.SensorModel(gyro_noise=0.0)
    index, d = CHANNEL[channel]
    own, other = (0, 1) if channel == "position" else (1, 0)
    err = {}
    for label, law in (("both", tuned.law()), ("without own", _without(tuned, own)),
                       ("without other", _without(tuned, other))):
        sr = S.simulate_sensors(plant, _Law(law), [0, 0, 0.02, 0, 0, 0], sensors,
                                t_end=40.0, input_offset=d)
        assert not sr.result.fell, label
        err[label] = abs(sr.result.x[-1000:, index].mean())     # over the last 4 s (the PWM's limit cycle)
    want = abs(_predicted_error(twip.Plant("nxtway-gs", "physics-linear"), tuned.K, np.zeros((2, 2)), d, None)[index])
    assert err["both"] < 0.1 * want and err["without other"] < 0.1 * want, (err, want)
    assert err["without own"] > 0.5 * want, (err, want)


class _Law:
    """A bare law as a controller of the sensor-level loop (its own estimator)."""

    def __init__(self, law):
        self._law = law

    def law(self):
        return self._law
