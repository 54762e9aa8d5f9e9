"""Time-response metrics: settling time, peak, control effort, chattering.

Settling-time convention (2 % band): the first time after which ``|y - y_final|`` stays within
2 % of ``max |y - y_final|``, with ``y_final`` the last sample.  A signal that has not settled by
the end of the record (its last 5 % still leaves the band) has settling time ``inf``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["settling_time", "peak", "control_effort", "total_variation", "response_metrics"]


def settling_time(t: np.ndarray, y: np.ndarray, band: float = 0.02) -> float:
    """Settling time of ``y(t)``, s (see the module's convention); 0 for a constant signal."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    if not np.all(np.isfinite(y)):
        return float("inf")
    error = np.abs(y - y[-1])
    scale = error.max()
    if scale == 0:
        return 0.0
    outside = np.nonzero(error > band * scale)[0]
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


def total_variation(u: np.ndarray) -> float:
    """Chattering measure: ``sum |u[k+1] - u[k]|`` over both channels, V."""
    return float(np.nansum(np.abs(np.diff(np.asarray(u, float), axis=0))))


def response_metrics(result) -> dict:
    """Table II's settling times (position, speed, angle) and peaks, effort and chattering."""
    t, x, u = result.t, result.x, result.u
    out = {"fell": bool(result.fell)}
    for name, k in (("position", 0), ("speed", 1), ("angle", 2)):
        out[f"{name}_settling_time"] = float("inf") if result.fell else settling_time(t, x[:, k])
        value, when = peak(t, x[:, k])
        out[f"{name}_peak"], out[f"{name}_peak_time"] = value, when
    out["max_voltage"] = float(np.nanmax(np.abs(u)))
    out["control_effort"] = control_effort(t, u)
    out["total_variation"] = total_variation(u)
    return out
