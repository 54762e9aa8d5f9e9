"""Figures of a simulation result, as :class:`matplotlib.figure.Figure` objects.

Nothing here selects a backend (no ``matplotlib.use``) or opens a window: the figures are made
without pyplot, so they display inline in Jupyter, save with ``fig.savefig``, and work headless.
Needs the ``[plot]`` extra (matplotlib).

What every figure here does (and the report's, :mod:`twip_codegen.studies.report_figures`): the
time axis ends soon after the motion does (:func:`motion_end`), the 2 % settling band is drawn
where it can be seen, traces that may coincide differ by line style, the legend sits outside the
data, and a caption under the axes says what is drawn.
"""

from __future__ import annotations

import textwrap

import numpy as np

from ..core.extras import require
from ..model.generated import INPUT_NAMES
from .interop import UNITS

__all__ = ["plot_result", "motion_end", "caption", "BAND", "LINE_STYLES", "NEGLIGIBLE"]

PANELS = (("Xr", 0, "position"), ("Xr_dot", 1, "speed"), ("theta_p", 2, "pitch"),
          ("theta_p_dot", 3, "pitch rate"), ("delta", 4, "yaw"))
#: the settling band, a fraction of each signal's largest excursion from its final value 0
BAND = 0.02
#: line styles in order, so that traces drawn over each other stay apart
LINE_STYLES = ("-", "--", ":", "-.", (0, (5, 2)), (0, (3, 1, 1, 1)))
#: a signal whose largest excursion is below this (SI units) did not move: rounding, drawn as 0
NEGLIGIBLE = 1e-9
_NEG_TEXT = f"{NEGLIGIBLE:g}".replace("e-0", "e-")


def motion_end(t: np.ndarray, signals: np.ndarray, band: float = BAND, margin: float = 1.5,
               at_least: float = 1.0) -> float:
    """Where a time axis should end, s: ``margin`` times the last time any signal was outside its
    ``band`` of its largest excursion from 0 (at least ``at_least`` s, at most the run's end).

    ``signals`` has shape (n+1, k) or (N, n+1, k) (a batch: the latest over its trajectories);
    non-finite samples (after a fall) are ignored.
    """
    t = np.asarray(t, float)
    s = np.asarray(signals, float)
    s = s.reshape(-1, *s.shape[-2:]) if s.ndim == 3 else s[None]
    last = 0.0
    with np.errstate(invalid="ignore"):
        for trace in s:
            ok = np.all(np.isfinite(trace), axis=1)
            if not ok.any():
                continue
            if not ok.all():                             # a fall: show up to it
                last = max(last, float(t[np.nonzero(ok)[0][-1]]))
                continue
            peak = np.max(np.abs(trace), axis=0)
            # a signal that never moved (its largest excursion below NEGLIGIBLE, SI units) sets no end
            outside = np.any(np.abs(trace) > band * np.where(peak > NEGLIGIBLE, peak, np.inf), axis=1)
            if outside.any():
                last = max(last, float(t[np.nonzero(outside)[0][-1]]))
    return float(min(t[-1], max(at_least, margin * last)))


def caption(fig, text: str, width: int = 130) -> None:
    """A caption under the axes (the figure's x label, so that the layout makes room for it)."""
    fig.supxlabel("\n".join(textwrap.wrap(text, width)), fontsize=8, ha="center")


def plot_result(result, title: str | None = None, figsize=(11, 6.6), u_max: float | None = None):
    """Position, speed, pitch, pitch rate, yaw and the voltages against time.

    Parameters
    ----------
    result : Result
        One trajectory, or a batch (every trajectory is drawn, thin).
    title : str, optional
    figsize : (float, float)
        Inches.
    u_max : float, optional
        Voltage limit, V: drawn as +-u_max lines on the voltages' axes.

    Returns
    -------
    matplotlib.figure.Figure
        Six axes (2 x 3); ``fig.axes[k]`` in the order of :data:`PANELS`, then the voltages.  The
        time axis ends at :func:`motion_end` of the states; each state's panel shades its
        :data:`BAND` (2 %) settling band; a state whose largest excursion is below :data:`NEGLIGIBLE`
        (rounding noise, e.g. the yaw of a straight run) is drawn as 0 and its title says so; ``V_L``
        is solid and ``V_R`` dashed (equal voltages
        would hide one); the legend is outside the axes and a caption is under them.
    """
    Figure = require("matplotlib.figure", "plots").Figure
    t = np.asarray(result.t)
    x, u = np.asarray(result.x), np.asarray(result.u)
    batch = x.ndim == 3
    xs, us = (x, u) if batch else (x[None], u[None])
    width = 0.6 if batch else 1.5
    end = motion_end(t, xs[..., :5])
    fig = Figure(figsize=figsize, layout="constrained")
    axes = fig.subplots(2, 3, sharex=True).ravel()
    flat = []
    for ax, (name, k, label) in zip(axes, PANELS):
        with np.errstate(invalid="ignore"):
            peak = float(np.nanmax(np.abs(xs[:, :, k]))) if np.isfinite(xs[:, :, k]).any() else 0.0
        if peak < NEGLIGIBLE:           # rounding noise (e.g. the yaw of a straight run): drawn as 0
            ax.plot(t, np.where(np.isfinite(xs[:, :, k]), 0.0, np.nan).T, linewidth=width, color="C0")
            ax.set_ylim(-1, 1)
            ax.set_title(f"{label} (0: |{name}| < {_NEG_TEXT} {UNITS[name]})")
            flat.append(label)
        else:
            ax.plot(t, xs[:, :, k].T, linewidth=width, color="C0")
            ax.axhspan(-BAND * peak, BAND * peak, color="C2", alpha=0.3, linewidth=0)
            ax.set_title(label)
        ax.set_ylabel(f"{name} ({UNITS[name]})")
    ax = axes[5]
    for j, name in enumerate(INPUT_NAMES):
        ax.plot(t, us[:, :, j].T, linewidth=width + (0.8 if j == 0 else 0), color=f"C{j + 1}",
                linestyle=LINE_STYLES[j], label=name)
    if u_max is not None and np.isfinite(u_max):
        for sign in (1, -1):
            ax.axhline(sign * u_max, color="r", linestyle=":", linewidth=1,
                       label=f"+-u_max = {u_max:g} V" if sign == 1 else None)
    ax.set_ylabel("voltage (V)")
    ax.set_title("motor voltages")
    handles, labels = ax.get_legend_handles_labels()
    import matplotlib.patches as mpatches
    handles = handles[:: len(xs)] + [mpatches.Patch(color="C2", alpha=0.3)]
    labels = labels[:: len(xs)] + [f"{BAND:.0%} band of the largest excursion"]
    fig.legend(handles, labels, loc="outside right upper", fontsize=8)
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.set_xlim(t[0], end)
    for ax in axes[3:]:
        ax.set_xlabel("t (s)")
    fell = np.atleast_1d(result.fell)
    fig.suptitle(title or ("closed-loop simulation" + (f" ({int(fell.sum())} of {fell.size} fell)" if fell.any()
                                                       else "")))
    shown = f"the first {end:.3g} s of {t[-1]:.3g} s (until the motion is within its band)" if end < t[-1] \
        else f"the whole run ({t[-1]:.3g} s)"
    caption(fig, f"The state and the motor voltages against time, {shown}"
                 + (f", {xs.shape[0]} trajectories" if batch else "")
                 + f". Shaded: each state's {BAND:.0%} settling band (of its largest excursion from the "
                 "upright equilibrium, 0)."
                 + (f" {', '.join(flat).capitalize()}: below {_NEG_TEXT} in SI units throughout, rounding "
                    "noise, drawn as 0." if flat else ""))
    return fig
