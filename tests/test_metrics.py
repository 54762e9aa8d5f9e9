"""Settling time and chattering measures: independent of the record length, and meaning what
they say."""

from __future__ import annotations

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.sim.metrics import (
    INCREMENT_THRESHOLD,
    response_metrics,
    rms_above_cutoff,
    settling_time,
    sign_changes_per_s,
)

X0 = [0, 0.1, 0, 0, 0, 0]


@pytest.mark.parametrize("name", ["designed", "lqr"])
def test_settling_times_do_not_depend_on_the_record_length(name):
    plant, design = twip.Plant("nxtway-gs", "physics"), twip.Plant("nxtway-gs", "physics-linear")
    ctrl = twip.SlidingMode.design(design) if name == "designed" else twip.LQR(design)
    short = response_metrics(twip.simulate(plant, ctrl, X0, 20.0, 1e-3))
    long = response_metrics(twip.simulate(plant, ctrl, X0, 40.0, 1e-3))
    for q in ("position", "speed", "angle"):
        assert np.isfinite(short[f"{q}_settling_time"])
        assert short[f"{q}_settling_time"] == pytest.approx(long[f"{q}_settling_time"], abs=1e-3), q


def test_settling_time_against_a_hand_computed_exponential():
    # y = exp(-t): |y - 0| <= 2 % of 1 from t = ln 50; the tail mean of a long record is ~0 too.
    t = np.linspace(0, 30, 300001)
    y = np.exp(-t)
    assert settling_time(t, y, final=0.0) == pytest.approx(np.log(50), abs=2e-4)
    assert settling_time(t, y) == pytest.approx(np.log(50), abs=2e-4)
    # Offset equilibrium: y -> 1; against 0 the signal never settles within the record.
    assert settling_time(t, 1 + y) == pytest.approx(np.log(50), abs=2e-4)
    assert settling_time(t, 1 + y, final=0.0) == float("inf")


def test_chattering_measures_tell_switching_from_a_transient():
    t = np.arange(0, 5, 1e-3)
    smooth = np.column_stack([6 * np.exp(-3 * t) * np.cos(4 * t)] * 2)
    switching = smooth + np.column_stack([0.5 * (-1.0) ** np.arange(len(t))] * 2)
    assert sign_changes_per_s(t, smooth) < 2
    assert sign_changes_per_s(t, switching) == pytest.approx(1000, rel=0.01)
    assert rms_above_cutoff(t, smooth) < 5e-3
    # A +-0.5 V alternation at the Nyquist rate has rms 0.5 V, all of it above 50 Hz.
    assert rms_above_cutoff(t, switching) == pytest.approx(0.5, rel=0.02)
    # Increments below the threshold are not chattering (rounding noise at rest).
    tiny = np.column_stack([0.4 * INCREMENT_THRESHOLD * (-1.0) ** np.arange(len(t))] * 2)
    assert sign_changes_per_s(t, tiny) == 0.0


def test_chattering_of_a_thin_boundary_layer_is_seen():
    design = twip.Plant("nxtway-gs", "physics-linear")
    ctrl = twip.SlidingMode.robust(design)
    thin = twip.SlidingMode(design, ctrl.C, ctrl.reaching_gain, ctrl.boundary_layer / 8, rate=1000.0)
    plant = twip.Plant("nxtway-gs", "physics")
    good = response_metrics(twip.simulate(plant, ctrl, X0, 5.0, 1e-3))
    bad = response_metrics(twip.simulate(plant, thin, X0, 5.0, 1e-3))
    # dt G k / phi = 8 > 2 breaks the rate rule: a sign change nearly every sample.
    assert good["chattering_sign_changes_per_s"] < 1 and bad["chattering_sign_changes_per_s"] > 500
    assert good["chattering_rms_above_cutoff"] < 0.05 < bad["chattering_rms_above_cutoff"]
