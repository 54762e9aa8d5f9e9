"""The response metrics (``sim/metrics.py``) against our own computation of their stated
definitions, at values near their edges.  (Kept apart from the metrics' own tests: comparison v3
changes that module; adapt these with it.)

- settling time, 2 % band: the first time after which ``|y - y_final|`` stays within
  ``band * max |y - y_final|``; ``inf`` when the last 5 % of the record (``max(1, n // 20)``
  samples before the last) still leaves the band; a sample exactly on the band is inside;
- peak: the largest ``|y|``, with its sign, and its time;
- control effort: ``sum_k |u_k|^2 (t_{k+1} - t_k)`` (u held over each period), V^2 s;
- chattering: reversals of the voltage increment per second, increments above 1e-3 V only, the
  largest channel, over the finite prefix; rms above 50 Hz (a quarter of the rate if lower) after
  a zero-phase 4th-order Butterworth high-pass (SciPy's ``butter`` and ``sosfiltfilt``);
- the fraction of samples outside the boundary layer.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import butter, sosfiltfilt

from twip_codegen.sim import metrics as M


def _settling(t, y, band=0.02, final=0.0):
    e = [abs(v - final) for v in y]
    scale = max(e)
    if scale == 0:
        return 0.0
    n = len(y)
    last = None
    for k in range(n - 1, -1, -1):
        if e[k] > band * scale:
            last = k
            break
    if last is None:
        return float(t[0])
    if last >= n - 1 - max(1, n // 20):
        return math.inf
    return float(t[last + 1])


def _signal(rng, n, tail):
    t = np.cumsum(rng.uniform(0.001, 0.003, n)) - 0.002
    y = np.exp(-t / rng.uniform(0.05, 0.5)) * np.cos(rng.uniform(5, 40) * t) * rng.choice([-1, 1])
    y[-tail:] *= 0.0
    return t, y


def test_settling_time_against_its_definition_at_the_band_edge():
    rng = np.random.default_rng(37)
    for k in range(300):
        n = int(rng.integers(20, 400))
        t, y = _signal(rng, n, int(rng.integers(1, max(2, n // 3))))
        scale = np.abs(y).max()
        j = int(rng.integers(1, n))
        y[j] = np.sign(y[j] or 1) * 0.02 * scale * rng.choice([1.0, 1.0 + 1e-12, 1.0 - 1e-12])  # on the edge
        got = M.settling_time(t, y, final=0.0)
        want = _settling(t, y)
        assert got == want, (k, n, j, got, want)
        batch = M.settling_time_batch(t, y[None], final=0.0)
        assert batch[0] == want


def test_settling_time_at_the_end_of_the_record_is_inf_exactly_from_the_last_twentieth():
    n = 200
    t = np.arange(n) * 0.01
    edge = n - 1 - max(1, n // 20)
    for last in (edge - 1, edge, edge + 1, n - 1):
        y = np.zeros(n)
        y[0] = 1.0
        y[last] = 0.5
        want = math.inf if last >= edge else float(t[last + 1])
        assert M.settling_time(t, y, final=0.0) == want, last


def test_peak_effort_and_layer_fraction():
    rng = np.random.default_rng(3)
    for _ in range(50):
        n = int(rng.integers(5, 300))
        t = np.cumsum(rng.uniform(0.001, 0.01, n))
        y = rng.normal(0, 1, n)
        value, when = M.peak(t, y)
        k = max(range(n), key=lambda i: abs(y[i]))
        assert (value, when) == (y[k], t[k])
        u = rng.normal(0, 3, (n, 2))
        want = sum((u[i, 0] ** 2 + u[i, 1] ** 2) * (t[i + 1] - t[i]) for i in range(n - 1))
        assert M.control_effort(t, u) == pytest.approx(want, rel=1e-12)
        sigma = rng.normal(0, 1, (n, 2))
        layer = float(rng.uniform(0.1, 2))
        sigma[0, 0] = layer                     # on the layer: inside
        frac = np.mean([abs(s[0]) > layer or abs(s[1]) > layer for s in sigma])
        assert M.outside_layer_fraction(sigma, layer) == pytest.approx(frac, abs=0)


def _reversals(t, u, threshold=1e-3):
    ok = np.all(np.isfinite(u), axis=1)
    end = int(np.argmin(ok)) if not ok.all() else len(t)
    t, u = t[:end], u[:end]
    if len(t) < 3:
        return 0.0
    best = 0
    for ch in range(u.shape[1]):
        du = [u[k + 1, ch] - u[k, ch] for k in range(len(t) - 1)]
        count = sum(1 for k in range(len(du) - 1)
                    if abs(du[k]) > threshold and abs(du[k + 1]) > threshold and du[k] * du[k + 1] < 0)
        best = max(best, count)
    return best / (t[-1] - t[0])


def test_chattering_reversals_against_their_definition_near_the_threshold():
    rng = np.random.default_rng(5)
    for k in range(100):
        n = int(rng.integers(10, 400))
        t = np.arange(n) * 0.001
        steps = rng.choice([1e-3 * (1 - 1e-9), 1e-3 * (1 + 1e-9), 0.01, 0.0], (n, 2))
        u = np.cumsum(steps * rng.choice([-1, 1], (n, 2)), axis=0)
        if k % 3 == 0:
            u[int(rng.integers(3, n)):] = np.nan          # a fall
        assert M.sign_changes_per_s(t, u) == pytest.approx(_reversals(t, u), rel=1e-12, abs=0), k


@pytest.mark.parametrize("rate", [1000.0, 250.0, 100.0])
def test_rms_above_the_cutoff_against_scipys_zero_phase_filter(rate):
    rng = np.random.default_rng(int(rate))
    t = np.arange(1500) / rate
    u = np.column_stack([np.sin(2 * np.pi * 3 * t) + 0.2 * np.sin(2 * np.pi * 0.4 * rate * t),
                         rng.normal(0, 0.5, t.size)])
    sos = butter(4, min(50.0, rate / 4), btype="highpass", fs=rate, output="sos")
    want = np.sqrt(np.mean(sosfiltfilt(sos, u, axis=0) ** 2, axis=0)).max()
    assert M.rms_above_cutoff(t, u) == pytest.approx(want, rel=1e-9)
