"""Time-response metrics: settling time, peak, control effort, chattering.

Settling-time convention (2 % band): the first time after which ``|y - y_final|`` stays within
2 % of ``max |y - y_final|``.  ``y_final`` is the equilibrium the controller regulates to (every
controller here regulates to ``x = 0``, so :func:`response_metrics` uses 0), or, when no
equilibrium is given, the mean of the record's last :data:`TAIL_FRACTION`.  Either way it does
not depend on how long the record runs on after settling.  A signal that has not settled by the
end of the record (its last 5 % still leaves the band) has settling time ``inf``.

Chattering (both measures are 0 for a smooth voltage):

- ``sign_changes_per_s``: how often the voltage increment ``u[k+1] - u[k]`` reverses its sign,
  counting only increments larger than :data:`INCREMENT_THRESHOLD` (a switching law at every
  sample gives about one per period; a transient a handful in all);
- ``rms_above_cutoff``: rms of ``u`` after a zero-phase 4th-order Butterworth high-pass at
  :data:`CHATTER_CUTOFF` (or a quarter of the sample rate, if lower), V.

The ``*_batch`` functions compute the same measures for a batch of records at once (numpy over
the trajectory axis, one filter design per sample rate); the one-record functions are kept as
the reference they are tested against (``tests/test_metrics.py``).  :func:`study_metrics_batch`
computes the robustness study's set of them in one compiled pass per record (``csrc/metrics.c``),
equal to the numpy ``*_batch`` functions bit for bit (``tests/test_metrics_study.py``).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

__all__ = ["settling_time", "peak", "control_effort", "sign_changes_per_s", "rms_above_cutoff",
           "chattering", "response_metrics", "outside_layer_fraction",
           "settling_time_batch", "control_effort_batch", "sign_changes_per_s_batch",
           "rms_above_cutoff_batch", "chattering_batch", "study_metrics_batch",
           "TAIL_FRACTION", "INCREMENT_THRESHOLD", "CHATTER_CUTOFF"]

TAIL_FRACTION = 0.1          # of the record, for y_final when no equilibrium is given
INCREMENT_THRESHOLD = 1e-3   # V per sample: smaller increments are not counted as chattering
CHATTER_CUTOFF = 50.0        # Hz
MIN_FILTER_SAMPLES = 30      # shorter finite records have no rms above the cutoff (0)


def settling_time(t: np.ndarray, y: np.ndarray, band: float = 0.02, final: float | None = None,
                  floor: float = 0.0) -> float:
    """Settling time of ``y(t)``, s (see the module's convention); 0 for a constant signal.

    Parameters
    ----------
    t, y : arrays (n,)
        Times (s) and the signal.
    band : float
        Relative half-width of the band.
    final : float, optional
        The equilibrium ``y`` settles to; default: the mean of the last ``TAIL_FRACTION``.
    floor : float
        The band's smallest half-width, in ``y``'s unit: a band under the noise floor of a noisy
        loop (at the sensor level) would never be entered; 0: the relative band alone.
    """
    t, y = np.asarray(t, float), np.asarray(y, float)
    if not np.all(np.isfinite(y)):
        return float("inf")
    if final is None:
        final = float(np.mean(y[-max(1, int(round(len(y) * TAIL_FRACTION))):]))
    error = np.abs(y - final)
    scale = error.max()
    if scale == 0:
        return 0.0
    outside = np.nonzero(error > max(band * scale, floor))[0]
    if outside.size == 0:
        return float(t[0])
    last = outside[-1]
    if last >= len(t) - 1 - max(1, len(t) // 20):
        return float("inf")
    return float(t[last + 1])


def peak(t: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """``(value, time)`` of the largest ``|y|`` (value with its sign)."""
    y = np.asarray(y, float)
    k = int(np.nanargmax(np.abs(y)))
    return float(y[k]), float(np.asarray(t)[k])


def control_effort(t: np.ndarray, u: np.ndarray) -> float:
    """``integral of |u|^2 dt``, V^2 s (u held over each period)."""
    u = np.asarray(u, float)
    dt = np.diff(t)
    return float(np.nansum((u[:-1] ** 2).sum(axis=-1) * dt))


def _finite_prefix(t, u):
    t, u = np.asarray(t, float), np.asarray(u, float).reshape(len(t), -1)
    bad = np.nonzero(~np.all(np.isfinite(u), axis=1))[0]
    end = bad[0] if bad.size else len(t)
    return t[:end], u[:end]


def sign_changes_per_s(t: np.ndarray, u: np.ndarray, threshold: float = INCREMENT_THRESHOLD) -> float:
    """Reversals of the voltage increment per second (largest over the channels), 1/s.

    ``u`` is (n,) or (n, channels); samples after a fall (NaN) are ignored.
    """
    t, u = _finite_prefix(t, u)
    if len(t) < 3 or t[-1] <= t[0]:
        return 0.0
    du = np.diff(u, axis=0)
    big = np.abs(du) > threshold
    reversals = (np.sign(du[1:]) * np.sign(du[:-1]) < 0) & big[1:] & big[:-1]
    return float(reversals.sum(axis=0).max() / (t[-1] - t[0]))


def _median_step(t: np.ndarray) -> float:
    """``np.median(np.diff(t))`` (s) of finite times, the same number, without ``np.median``,
    which imports numpy.ma (10 ms of a command's start-up; issue 38)."""
    d = np.sort(np.diff(t))
    m = len(d) // 2
    if not len(d):
        return float("nan")
    return float(d[m]) if len(d) % 2 else float((d[m - 1] + d[m]) / 2)


def rms_above_cutoff(t: np.ndarray, u: np.ndarray, cutoff: float = CHATTER_CUTOFF) -> float:
    """rms (V) of ``u`` above ``cutoff`` Hz (largest over the channels); see the module."""
    t, u = _finite_prefix(t, u)
    if len(t) < MIN_FILTER_SAMPLES:
        return 0.0
    fs = 1.0 / _median_step(t)
    high = _filtfilt_prefixes(_highpass(cutoff, fs), u[None], np.array([len(t)]))[0]
    return float(np.sqrt(np.mean(high ** 2, axis=0)).max())


def _highpass(cutoff: float, fs: float) -> np.ndarray:
    """The 4th-order Butterworth high-pass (second-order sections, (2, 6)) at
    ``min(cutoff, fs/4)`` Hz, designed once per ``(cutoff, fs)`` (:func:`butter_highpass_sos`);
    a read-only array."""
    return _highpass_design(float(cutoff), float(fs))


@lru_cache(maxsize=64)
def _highpass_design(cutoff: float, fs: float) -> np.ndarray:
    sos = butter_highpass_sos(min(cutoff, fs / 4), fs)
    sos.setflags(write=False)
    return sos


def butter_highpass_sos(cutoff: float, fs: float, order: int = 4) -> np.ndarray:
    """Digital Butterworth high-pass of even ``order`` as second-order sections, (order/2, 6).

    ``scipy.signal.butter(order, cutoff, btype="highpass", fs=fs, output="sos")`` by the same
    steps (analog prototype poles ``-exp(i pi m / (2 order))``, the pre-warped high-pass transform
    ``s -> wo/s`` with ``wo = 4 tan(pi cutoff/fs)`` on SciPy's normalised rate 2, the bilinear
    transform at ``fs = 2``, the zeros (all at ``z = 1``) and the pole pairs grouped into sections
    as SciPy's ``zpk2sos(pairing="nearest")`` does: the pair nearest the unit circle last, the gain
    in the first section).  Written in numpy so that the start-up path does not import
    scipy.signal (0.8 s); tested against SciPy to 1e-12 (``tests/test_metrics_design.py``).

    Parameters
    ----------
    cutoff : float
        -3 dB frequency, Hz, ``0 < cutoff < fs/2``.
    fs : float
        Sample rate, Hz.
    order : int
        Even filter order.
    """
    if order < 2 or order % 2 or not 0 < cutoff < fs / 2:
        raise ValueError(f"butter_highpass_sos needs an even order >= 2 and 0 < cutoff < fs/2, "
                         f"got order {order}, cutoff {cutoff} Hz, fs {fs} Hz")
    m = np.arange(-order + 1, order, 2, dtype=float)
    p = -np.exp(1j * np.pi * m / (2 * order))                 # analog prototype (buttap)
    wo = 2 * 2.0 * np.tan(np.pi * (2 * cutoff / fs) / 2.0)    # pre-warped, normalised fs = 2
    p_hp = wo / p                                             # lp2hp_zpk: zeros at s = 0
    k_hp = np.real(1.0 / np.prod(-p))
    fs2 = 2 * 2.0
    p_d = (fs2 + p_hp) / (fs2 - p_hp)                         # bilinear_zpk: zeros at z = 1
    k_d = k_hp * np.real(fs2 ** order / np.prod(fs2 - p_hp))
    upper = p_d[p_d.imag > 0]
    upper = upper[np.argsort(np.abs(1 - np.abs(upper)))[::-1]]   # nearest the unit circle last
    sos = np.zeros((order // 2, 6))
    sos[:, :3] = [1.0, -2.0, 1.0]
    sos[:, 3] = 1.0
    sos[:, 4] = -2 * upper.real
    sos[:, 5] = upper.real ** 2 + upper.imag ** 2
    sos[0, :3] *= k_d
    return sos


def sosfilt_zi(sos: np.ndarray) -> np.ndarray:
    """``scipy.signal.sosfilt_zi``: each section's steady-state initial conditions of the step
    response (``lfilter_zi`` of the section times the DC gain of the sections before it), (n, 2)."""
    zi = np.empty((sos.shape[0], 2))
    scale = 1.0
    for s, (b, a) in enumerate(zip(sos[:, :3], sos[:, 3:])):
        b, a = b / a[0], a / a[0]
        companion = np.array([[-a[1], -a[2]], [1.0, 0.0]])
        zi[s] = scale * np.linalg.solve(np.eye(2) - companion.T, b[1:] - a[1:] * b[0])
        scale *= b.sum() / a.sum()
    return zi


def chattering(t: np.ndarray, u: np.ndarray) -> dict:
    """Both chattering measures of a voltage record."""
    return {"sign_changes_per_s": sign_changes_per_s(t, u), "rms_above_cutoff": rms_above_cutoff(t, u)}


def _finite_ends(u: np.ndarray) -> np.ndarray:
    """Per record of ``u`` (N, n+1, channels): the length of its finite prefix (n+1 if all finite)."""
    finite = np.isfinite(u[:, :, 0])
    for ch in range(1, u.shape[2]):
        finite &= np.isfinite(u[:, :, ch])
    return np.where(finite.all(axis=1), u.shape[1], np.argmin(finite, axis=1))


def _batch_u(t, u):
    t = np.asarray(t, float)
    u = np.asarray(u, float)
    return t, u.reshape(u.shape[0], len(t), -1)


def settling_time_batch(t: np.ndarray, y: np.ndarray, band: float = 0.02,
                        final: float | None = None) -> np.ndarray:
    """:func:`settling_time` of each row of ``y`` (N, n+1) at times ``t`` (n+1,), s; array (N,)."""
    t = np.asarray(t, float)
    y = np.ascontiguousarray(y, dtype=float)
    n_rec, m = y.shape
    out = np.full(n_rec, np.inf)
    ok = np.all(np.isfinite(y), axis=1)
    if not ok.any():
        return out
    y = y[ok]
    if final is None:
        tail = max(1, int(round(m * TAIL_FRACTION)))
        ends = np.mean(y[:, -tail:], axis=1)
    else:
        ends = np.full(len(y), float(final))
    error = np.abs(y - ends[:, None])
    scale = error.max(axis=1)
    outside = error > band * scale[:, None]
    last = m - 1 - np.argmax(outside[:, ::-1], axis=1)
    res = np.where(last >= m - 1 - max(1, m // 20), np.inf, t[np.minimum(last + 1, m - 1)])
    res = np.where(outside.any(axis=1), res, t[0])
    out[ok] = np.where(scale == 0, 0.0, res)
    return out


def control_effort_batch(t: np.ndarray, u: np.ndarray) -> np.ndarray:
    """:func:`control_effort` of each record ``u`` (N, n+1, channels), V^2 s; array (N,)."""
    t, u = _batch_u(t, u)
    power = u[:, :-1, 0] ** 2
    for ch in range(1, u.shape[2]):
        power += u[:, :-1, ch] ** 2
    power *= np.diff(t)
    return np.nansum(power, axis=1)


def sign_changes_per_s_batch(t: np.ndarray, u: np.ndarray, threshold: float = INCREMENT_THRESHOLD,
                             ends: np.ndarray | None = None) -> np.ndarray:
    """:func:`sign_changes_per_s` of each record ``u`` (N, n+1, channels), 1/s; array (N,).
    ``ends``: each record's finite prefix length, if known."""
    t, u = _batch_u(t, u)
    ends = _finite_ends(u) if ends is None else ends
    du = np.diff(u, axis=1)
    # -1, 0, +1: the increment's sign where it is larger than the threshold (NaN: 0); a reversal
    # is a step of 2 between neighbours
    with np.errstate(invalid="ignore"):
        q = (du > threshold).view(np.int8) - (du < -threshold).view(np.int8)
    for r in np.nonzero(ends < u.shape[1])[0].tolist():
        q[r, max(ends[r] - 1, 0):] = 0          # only the finite prefix counts
    counts = np.count_nonzero(np.abs(np.diff(q, axis=1)) == 2, axis=1).max(axis=1)
    span = t[np.maximum(ends - 1, 0)] - t[0]
    good = (ends >= 3) & (span > 0)
    return np.where(good, counts / np.where(good, span, 1.0), 0.0)


def rms_above_cutoff_batch(t: np.ndarray, u: np.ndarray, cutoff: float = CHATTER_CUTOFF,
                           ends: np.ndarray | None = None) -> np.ndarray:
    """:func:`rms_above_cutoff` of each record ``u`` (N, n+1, channels), V; array (N,).

    Each record is filtered over its finite prefix (a fall ends it with NaN); the records whose
    prefixes give the same sample rate share one design and one filter call
    (:func:`_filtfilt_prefixes`).  ``ends``: the prefix lengths, if known.
    """
    t, u = _batch_u(t, u)
    ends = _finite_ends(u) if ends is None else ends
    out = np.zeros(len(u))
    rates: dict[int, float] = {}
    for e in np.unique(ends[ends >= MIN_FILTER_SAMPLES]).tolist():
        rates[e] = 1.0 / _median_step(t[:e])
    for fs in set(rates.values()):
        rows = np.nonzero([rates.get(e) == fs for e in ends.tolist()])[0]
        # one record at a time: the reduction of rms_above_cutoff, so a record's figure does not
        # depend on the others in its batch
        for j, high in zip(rows, _filtfilt_prefixes(_highpass(cutoff, fs), u[rows], ends[rows])):
            out[j] = np.sqrt(np.mean(high ** 2, axis=0)).max()
    return out


def _filtfilt_prefixes(sos: np.ndarray, u: np.ndarray, ends: np.ndarray) -> list[np.ndarray]:
    """``scipy.signal.sosfiltfilt(sos, u[r, :ends[r]], axis=0)`` for every record ``r`` of
    ``u`` (R, m, channels), by the runtime's ``twip_rt_sosfiltfilt`` (one C call, no GIL).

    Hand-written because SciPy filters records of one length only (and importing scipy.signal
    costs 0.8 s of start-up): SciPy's algorithm (odd extension by ``3 * ntaps``, initial
    conditions :func:`sosfilt_zi` times the first sample, forward, then backward from each
    record's own end), the same operations in the same order on each record, so the results are
    SciPy's bit for bit (``tests/test_metrics_batch.py``, ``tests/test_metrics_design.py``).
    Returns the filtered prefixes, arrays (ends[r], channels) (views, each channel contiguous as
    SciPy's result is, so that the rms sums in SciPy's order).
    """
    import ctypes

    from ..model.native import library
    sos = np.ascontiguousarray(sos, dtype=float)
    n_sections = sos.shape[0]
    ntaps = 2 * n_sections + 1 - min((sos[:, 2] == 0).sum(), (sos[:, 5] == 0).sum())
    edge = 3 * ntaps
    u = np.ascontiguousarray(u, dtype=float)
    ends = np.ascontiguousarray(ends, dtype=np.intc)
    zi = np.ascontiguousarray(sosfilt_zi(sos))
    out = np.zeros((u.shape[0], u.shape[2], u.shape[1]))     # (R, channels, m): SciPy's layout
    work = np.empty(2 * 4 * (u.shape[1] + 2 * edge))          # 2 passes x SOS_LANES signals
    D = ctypes.POINTER(ctypes.c_double)
    status = library().twip_rt_sosfiltfilt(
        len(u), u.shape[1], u.shape[2], n_sections, sos.ctypes.data_as(D), zi.ctypes.data_as(D), edge,
        ends.ctypes.data_as(ctypes.POINTER(ctypes.c_int)), u.ctypes.data_as(D), work.ctypes.data_as(D),
        out.ctypes.data_as(D))
    if status:
        raise ValueError(f"records of {ends.min()}..{ends.max()} samples cannot be filtered "
                         f"(more than {edge} and at most {u.shape[1]} needed)")
    return [out[r, :, :e].T for r, e in enumerate(ends.tolist())]


def chattering_batch(t: np.ndarray, u: np.ndarray) -> dict:
    """Both chattering measures of each record ``u`` (N, n+1, channels): arrays (N,)."""
    t, u = _batch_u(t, u)
    ends = _finite_ends(u)
    return {"sign_changes_per_s": sign_changes_per_s_batch(t, u, ends=ends),
            "rms_above_cutoff": rms_above_cutoff_batch(t, u, ends=ends)}


def _prefix_rates(t: np.ndarray, ends: list[int]) -> dict[int, float]:
    """``1 / median(diff(t[:e]))`` (Hz) for each prefix length ``e`` of ``ends``, as
    :func:`rms_above_cutoff_batch` finds each record's rate; kept per times ``t`` (a study's
    batches share them) in :data:`_RATES`."""
    import hashlib
    key = hashlib.blake2b(t.tobytes(), digest_size=16).digest()
    known = _RATES.setdefault(key, {}) if len(_RATES) < 64 or key in _RATES else {}
    for e in ends:
        if e not in known:
            known[e] = 1.0 / _median_step(t[:e])
    return {e: known[e] for e in ends}


_RATES: dict[bytes, dict[int, float]] = {}


@lru_cache(maxsize=64)
def _highpass_zi(cutoff: float, fs: float) -> np.ndarray:
    """:func:`sosfilt_zi` of :func:`_highpass`, read-only."""
    zi = np.ascontiguousarray(sosfilt_zi(_highpass(cutoff, fs)))
    zi.setflags(write=False)
    return zi


def study_metrics_batch(t: np.ndarray, x: np.ndarray, u: np.ndarray, band: float = 0.02,
                        threshold: float = INCREMENT_THRESHOLD, cutoff: float = CHATTER_CUTOFF) -> dict:
    """The robustness study's metrics of each record, one compiled pass per record
    (``twip_rt_study_metrics`` and ``twip_rt_study_rms``, ``csrc/metrics.c``; the GIL released).

    Equal bit for bit to the numpy functions: ``position_settling_time`` and
    ``angle_settling_time`` are :func:`settling_time_batch` of ``x[:, :, 0]`` and ``x[:, :, 2]``
    (``final`` None: the mean of the last :data:`TAIL_FRACTION`), ``peak_tilt`` is
    ``np.nanmax(np.abs(x[:, :, 2]), axis=1)`` (rad), ``control_effort`` :func:`control_effort_batch`
    (V^2 s), ``sign_changes_per_s`` and ``rms_above_cutoff`` :func:`chattering_batch`'s (1/s, V).

    Parameters
    ----------
    t : array (m,)
        Sample times, s.
    x : array (N, m, 6)
        States ``[Xr, Xr_dot, theta_p, theta_p_dot, delta, delta_dot]``.
    u : array (N, m, 2)
        Voltages ``[V_L, V_R]``, V; NaN after a fall.
    band, threshold, cutoff : float
        As :func:`settling_time_batch`, :func:`sign_changes_per_s_batch`, :func:`rms_above_cutoff_batch`.

    Returns
    -------
    dict of arrays (N,): the six figures above, and ``ends`` (int): each record's finite prefix of ``u``.
    """
    import ctypes

    from ..model.native import library
    t = np.ascontiguousarray(t, dtype=float)
    x = np.ascontiguousarray(x, dtype=float)
    u = np.ascontiguousarray(u, dtype=float)
    n, m = len(x), len(t)
    if x.shape != (n, m, 6) or u.shape != (n, m, 2) or m < 2:
        raise ValueError(f"study_metrics_batch needs x (N, m, 6) and u (N, m, 2) at m >= 2 times t (m,); "
                         f"got x {x.shape}, u {u.shape}, t {t.shape}")
    D, Int = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)
    names = ("position_settling_time", "angle_settling_time", "peak_tilt", "control_effort", "sign_changes_per_s")
    out = {name: np.empty(n) for name in names}
    ends = np.empty(n, dtype=np.intc)
    work = np.empty(3 * m)
    lib = library()
    status = lib.twip_rt_study_metrics(
        n, m, t.ctypes.data_as(D), x.ctypes.data_as(D), u.ctypes.data_as(D), float(band),
        max(1, int(round(m * TAIL_FRACTION))), float(threshold), *(out[k].ctypes.data_as(D) for k in names),
        ends.ctypes.data_as(Int), work.ctypes.data_as(D))
    if status:
        raise ValueError(f"study_metrics_batch: records of {m} samples cannot be measured")
    # one filter design per prefix rate, grouped by its edge (3 x its taps), as _filtfilt_prefixes
    rates = _prefix_rates(t, sorted(set(ends[ends >= MIN_FILTER_SAMPLES].tolist())))
    designs = sorted(set(rates.values()))
    rms = np.zeros(n)
    by_edge: dict[tuple[int, int], list[int]] = {}
    for d, fs in enumerate(designs):
        sos = _highpass(cutoff, fs)
        ntaps = 2 * sos.shape[0] + 1 - min((sos[:, 2] == 0).sum(), (sos[:, 5] == 0).sum())
        by_edge.setdefault((3 * int(ntaps), sos.shape[0]), []).append(d)
    for (edge, n_sections), members in by_edge.items():
        sos = np.ascontiguousarray([_highpass(cutoff, designs[d]) for d in members])
        zi = np.ascontiguousarray([_highpass_zi(cutoff, designs[d]) for d in members])
        index = {designs[d]: j for j, d in enumerate(members)}
        design = np.array([index.get(rates.get(e, -1.0), -1) for e in ends.tolist()], dtype=np.intc)
        part = np.zeros(n)
        status = lib.twip_rt_study_rms(n, m, u.ctypes.data_as(D), ends.ctypes.data_as(Int),
                                       design.ctypes.data_as(Int), n_sections, sos.ctypes.data_as(D),
                                       zi.ctypes.data_as(D), edge, part.ctypes.data_as(D))
        if status:
            raise (MemoryError if status == -2 else ValueError)(
                f"study_metrics_batch: records of {ends.min()}..{ends.max()} samples cannot be filtered "
                f"(more than {edge} and at most {m} needed)")
        rms = np.where(design >= 0, part, rms)
    out["rms_above_cutoff"] = rms
    out["ends"] = ends.astype(int)
    return out


def boundary_layer_of(ctrl) -> float | None:
    """The boundary layer ``phi`` (sigma-units) of a controller whose law has one (smc, ismc),
    else None (read from ``ctrl.law()``'s constants)."""
    constants = ctrl.law().constants
    return float(constants["boundary_layer"]) if "boundary_layer" in constants else None


def outside_layer_fraction(sigma: np.ndarray, layer: float | None) -> float | None:
    """Fraction of the samples at which any ``|sigma_i|`` exceeds the boundary layer ``phi``.

    Parameters
    ----------
    sigma : array (n+1, 2)
        Sliding variable of a run (rows after a fall, NaN, are not counted).
    layer : float or None
        Boundary layer, sigma-units; None (a law without one): None.

    Near 0, the law inside its layer is the linear state feedback ``K + (k/phi) M C``.
    """
    if layer is None:
        return None
    sigma = np.asarray(sigma, float)
    ok = np.all(np.isfinite(sigma), axis=1)
    if not ok.any():
        return None
    return float(np.mean(np.any(np.abs(sigma[ok]) > layer, axis=1)))


def response_metrics(result) -> dict:
    """Table II's settling times (position, speed, angle, to the equilibrium x = 0) and peaks,
    the largest voltage, the effort and the chattering measures; ``outcome``: ``up``, ``fell``
    or ``diverged`` (:func:`twip_codegen.model.stability.outcome`)."""
    from ..model.stability import outcome
    t, x, u = result.t, result.x, result.u
    out = {"fell": bool(result.fell),
           "outcome": outcome(x, bool(result.fell), bool(getattr(result, "integration_unstable", False)))}
    for name, k in (("position", 0), ("speed", 1), ("angle", 2)):
        out[f"{name}_settling_time"] = (float("inf") if result.fell
                                        else settling_time(t, x[:, k], final=0.0))
        value, when = peak(t, x[:, k])
        out[f"{name}_peak"], out[f"{name}_peak_time"] = value, when
    out["max_voltage"] = float(np.nanmax(np.abs(u)))
    out["control_effort"] = control_effort(t, u)
    out.update({f"chattering_{k}": v for k, v in chattering(t, u).items()})
    return out
