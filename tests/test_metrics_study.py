"""The robustness study's compiled metrics (``study_metrics_batch``, ``csrc/metrics.c``) against
the numpy batch functions they replace, bit for bit: on closed-loop batches where robots fall
(NaN tails of every length), and on records made to hit the edge cases (constant, short finite
prefixes, non-finite states, infinite voltages, no reversals, another sample rate)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.sim.metrics import (
    MIN_FILTER_SAMPLES,
    chattering_batch,
    control_effort_batch,
    settling_time_batch,
    study_metrics_batch,
)


def _numpy(t, x, u):
    """The figures as the study computed them before (numpy over the batch)."""
    chatter = chattering_batch(t, u)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)     # the all-NaN record: NaN, as the C
        tilt = np.nanmax(np.abs(x[:, :, 2]), axis=1)
    return {"position_settling_time": settling_time_batch(t, x[:, :, 0]),
            "angle_settling_time": settling_time_batch(t, x[:, :, 2]),
            "peak_tilt": tilt, "control_effort": control_effort_batch(t, u), **chatter}


def assert_bitwise(t, x, u):
    got = study_metrics_batch(t, x, u)
    for name, want in _numpy(t, x, u).items():
        assert got[name].dtype == np.float64
        assert got[name].tobytes() == np.asarray(want, float).tobytes(), (
            name, np.nonzero(got[name] != want)[0][:5], got[name][:5], want[:5])


@pytest.mark.parametrize("law, noise", [("smc", 0.0), ("lqr", 1e-3), ("none", 0.0)])
def test_closed_loop_batches_bit_for_bit(law, noise):
    rng = np.random.default_rng(2)
    design = twip.Plant("nxtway-gs", "physics-linear")
    ctrl = {"smc": lambda: twip.SlidingMode.design(design), "lqr": lambda: twip.LQR(design),
            "none": twip.Uncontrolled}[law]()
    n = 21
    x0 = np.zeros((n, 6))
    x0[:, 2] = np.linspace(0.0, 1.45, n)
    x0[:, 1] = rng.normal(0, 0.2, n)
    steps = 3000
    res = twip.simulate(twip.Plant("nxtway-gs", "physics"), ctrl, x0, steps * 1e-3, 1e-3,
                        noise=rng.normal(0, noise, (n, steps, 6)) if noise else None)
    assert res.fell.any() and (law == "none" or not res.fell.all())
    assert_bitwise(res.t, res.x, res.u)


def test_edge_cases_bit_for_bit():
    rng = np.random.default_rng(9)
    m = 1201
    t = np.arange(m) * 1e-3
    x = np.cumsum(rng.normal(0, 1e-2, (24, m, 6)), axis=1) * np.exp(-t / 0.3)[None, :, None]
    u = rng.normal(0, 1.0, (24, m, 2)) + np.sin(40 * t)[None, :, None]
    x[0] = 0.0                                  # constant: settling 0, no effort
    u[0] = 0.0
    x[1, :, 0] = 1.0                            # constant but not zero
    u[1] = np.linspace(0, 1, m)[:, None]        # ramp: no reversals
    for r, end in enumerate([1, 2, 3, 4, MIN_FILTER_SAMPLES - 1, MIN_FILTER_SAMPLES,
                             MIN_FILTER_SAMPLES + 1, 200, m - 1], start=2):
        u[r, end:] = np.nan                     # a fall at sample `end`
        x[r, end + 1:] = np.nan
    u[12, 500, 1] = np.inf                      # an infinite voltage ends the prefix too
    x[13, 700, 0] = np.inf                      # a non-finite position: its settling time is inf
    x[14, :, 2] = np.nan                        # no angle at all
    x[15, 1100:, 0] = 1e-3 * rng.normal(size=m - 1100)   # does not settle by the end
    u[16, :, 0] *= 1e-4                         # increments within the threshold on one channel
    assert_bitwise(t, x, u)
    # another sample rate, and times with rounding in their differences
    t2 = np.cumsum(np.full(m, 1 / 3e3)) - 1 / 3e3
    assert_bitwise(t2, x, u)


def test_records_of_the_batch_do_not_interact():
    """A record's figures are the same alone as in any batch (each record its own pass; the filter
    groups records by prefix length, lane by lane)."""
    rng = np.random.default_rng(4)
    m = 800
    t = np.arange(m) * 1e-3
    x = rng.normal(0, 0.1, (11, m, 6))
    u = rng.normal(0, 1.0, (11, m, 2))
    u[3, 400:] = np.nan
    u[7, 400:] = np.nan
    whole = study_metrics_batch(t, x, u)
    for r in range(11):
        one = study_metrics_batch(t, x[r:r + 1], u[r:r + 1])
        for name, value in one.items():
            assert value[0] == whole[name][r] or (np.isnan(value[0]) and np.isnan(whole[name][r]))


def test_bad_shapes_are_refused():
    t = np.arange(10) * 1e-3
    with pytest.raises(ValueError, match="x \\(N, m, 6\\)"):
        study_metrics_batch(t, np.zeros((2, 10, 4)), np.zeros((2, 10, 2)))
