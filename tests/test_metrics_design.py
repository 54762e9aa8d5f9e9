"""The chattering metric's own filter (no scipy.signal at run time) against SciPy's: the
Butterworth high-pass design against ``scipy.signal.butter(..., output="sos")``, the initial
conditions against ``sosfilt_zi``, and the runtime's zero-phase filter ``twip_rt_sosfiltfilt``
against ``scipy.signal.sosfiltfilt`` on random records and on closed-loop records with falls."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as ss

import twip_codegen as twip
from twip_codegen.sim.metrics import (
    CHATTER_CUTOFF,
    _filtfilt_prefixes,
    _finite_ends,
    _highpass,
    butter_highpass_sos,
    rms_above_cutoff,
    sosfilt_zi,
)

# The design follows SciPy's steps; agreement to 1e-12 relative is asked (it is exact today).
DESIGN_RTOL = 1e-12

RATES = [100.0, 250.0, 333.3, 500.0, 1000.0, 2000.0, 4000.0, 10000.0]


@pytest.mark.parametrize("fs", RATES)
@pytest.mark.parametrize("order", [2, 4, 6])
def test_highpass_design_equals_scipy_butter(fs, order):
    for cutoff in (0.5, 10.0, 50.0, 120.0, fs / 4, fs / 2.5, 0.49 * fs):
        if cutoff >= fs / 2:
            continue
        ours = butter_highpass_sos(cutoff, fs, order)
        theirs = ss.butter(order, cutoff, btype="highpass", fs=fs, output="sos")
        assert ours.shape == theirs.shape
        np.testing.assert_allclose(ours, theirs, rtol=DESIGN_RTOL, atol=DESIGN_RTOL * np.abs(theirs).max())
        np.testing.assert_allclose(sosfilt_zi(ours), ss.sosfilt_zi(theirs), rtol=1e-10, atol=1e-12)


def test_highpass_design_rejects_what_scipy_rejects():
    for cutoff, fs, order in ((50.0, 100.0, 4), (0.0, 1000.0, 4), (50.0, 1000.0, 3)):
        with pytest.raises(ValueError):
            butter_highpass_sos(cutoff, fs, order)


def test_filter_equals_scipy_sosfiltfilt_on_random_records():
    rng = np.random.default_rng(3)
    for fs in (250.0, 1000.0):
        sos = _highpass(CHATTER_CUTOFF, fs).copy()      # SciPy needs a writable array
        u = rng.standard_normal((9, 700, 2)) * rng.uniform(0.01, 10, (9, 1, 1))
        ends = np.array([700, 16, 31, 100, 699, 350, 17, 500, 700])
        for r, high in enumerate(_filtfilt_prefixes(sos, u, ends)):
            assert np.array_equal(high, ss.sosfiltfilt(sos, u[r, :ends[r]], axis=0)), (fs, r)
    with pytest.raises(ValueError):        # no longer than the odd extension: SciPy refuses too
        _filtfilt_prefixes(sos, u, np.array([15] * len(u)))


@pytest.mark.parametrize("name", ["smc", "lqr"])
def test_filter_equals_scipy_sosfiltfilt_on_closed_loop_records_with_falls(name):
    design = twip.Plant("nxtway-gs", "physics-linear")
    ctrl = twip.SlidingMode.design(design) if name == "smc" else twip.LQR(design)
    x0 = np.zeros((8, 6))
    x0[:, 2] = np.linspace(0.0, 1.4, 8)
    res = twip.simulate(twip.Plant("nxtway-gs", "physics"), ctrl, x0, 1.5, 1e-3)
    assert res.fell.any() and not res.fell.all()
    ends = _finite_ends(res.u)
    sos = _highpass(CHATTER_CUTOFF, 1.0 / float(np.median(np.diff(res.t)))).copy()   # as the metric
    ok = ends > 15
    for r, high in zip(np.nonzero(ok)[0], _filtfilt_prefixes(sos, res.u[ok], ends[ok])):
        reference = ss.sosfiltfilt(sos, res.u[r, :ends[r]], axis=0)
        assert np.array_equal(high, reference), r
        if ends[r] >= 30:
            rms = float(np.sqrt(np.mean(reference ** 2, axis=0)).max())
            assert rms_above_cutoff(res.t, res.u[r]) == rms     # the same sums in the same order
