"""Figures of a simulation result, as :class:`matplotlib.figure.Figure` objects.

Nothing here selects a backend (no ``matplotlib.use``) or opens a window: the figures are made
without pyplot, so they display inline in Jupyter, save with ``fig.savefig``, and work headless.
Needs the ``[plot]`` extra (matplotlib).
"""

from __future__ import annotations

import numpy as np

from ..core.extras import require
from ..model.generated import INPUT_NAMES
from .interop import UNITS

__all__ = ["plot_result"]

PANELS = (("Xr", 0, "position"), ("Xr_dot", 1, "speed"), ("theta_p", 2, "pitch"),
          ("theta_p_dot", 3, "pitch rate"), ("delta", 4, "yaw"))


def plot_result(result, title: str | None = None, figsize=(11, 6), u_max: float | None = None):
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
        Six axes (2 x 3); ``fig.axes[k]`` in the order of :data:`PANELS`, then the voltages.
    """
    Figure = require("matplotlib.figure", "plots").Figure
    t = np.asarray(result.t)
    x, u = np.asarray(result.x), np.asarray(result.u)
    batch = x.ndim == 3
    xs, us = (x, u) if batch else (x[None], u[None])
    width = 0.6 if batch else 1.5
    fig = Figure(figsize=figsize, layout="constrained")
    axes = fig.subplots(2, 3, sharex=True).ravel()
    for ax, (name, k, label) in zip(axes, PANELS):
        ax.plot(t, xs[:, :, k].T, linewidth=width, color="C0")
        ax.set_ylabel(f"{name} ({UNITS[name]})")
        ax.set_title(label)
    ax = axes[5]
    for j, name in enumerate(INPUT_NAMES):
        ax.plot(t, us[:, :, j].T, linewidth=width, color=f"C{j + 1}", label=name)
    if u_max is not None and np.isfinite(u_max):
        for sign in (1, -1):
            ax.axhline(sign * u_max, color="r", linestyle="--", linewidth=1,
                       label=f"+-u_max = {u_max:g} V" if sign == 1 else None)
    ax.set_ylabel("voltage (V)")
    ax.set_title("motor voltages (both wheels)")
    handles, labels = ax.get_legend_handles_labels()
    ax.legend(handles[:: len(xs)], labels[:: len(xs)], fontsize=8)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    for ax in axes[3:]:
        ax.set_xlabel("t (s)")
    fell = np.atleast_1d(result.fell)
    fig.suptitle(title or ("closed-loop simulation" + (f" ({int(fell.sum())} of {fell.size} fell)" if fell.any()
                                                       else "")))
    return fig
