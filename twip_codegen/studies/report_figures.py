"""The report's figures (matplotlib, drawn in forked children by
:func:`~twip_codegen.studies.report.write_report`): Table II's time responses, both wheels'
voltages and the sliding variable over its boundary layer (:func:`_comparison_figures`), the
animation (:func:`_figures_and_animation`), and the disturbance margins and the parameter box
(:func:`_study_figures`).
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np

from ..core.extras import require
from ..model.robot import Robot
from ..sim.animation import animate
from ..sim.metrics import boundary_layer_of
from ..sim.plotting import BAND, caption
from .table_ii import PAPER_TABLE_II, PAPER_TEXT_FIGURES, QUANTITIES, nonlinear_runs

MIN_BOX_ROBOTS = 10   # a box plot is drawn only over at least this many robots


LINE_STYLES = ("-", "--", "-.", ":", (0, (5, 2)), (0, (3, 1, 1, 1)), (0, (1, 1)), (0, (6, 1, 1, 1, 1, 1)))


def _styles(runs: dict) -> tuple[dict, dict]:
    """Line style and colour of each run (cycled: any number of registered rows): no two of the
    first 40 rows share both, so traces that coincide still differ."""
    styles = dict(zip(runs, itertools.cycle(LINE_STYLES)))
    return styles, {name: f"C{i % 10}" for i, name in enumerate(runs)}


def _widths(runs: dict) -> dict:
    """Line widths, thickest first: a trace drawn over an equal one leaves the earlier one's edges
    visible (smc-robust, smc-linear and sta often coincide)."""
    n = max(len(runs) - 1, 1)
    return {name: 3.2 - 2.2 * i / n for i, name in enumerate(runs)}


def _time_end(runs: dict, marks: list[float], t_end: float) -> float:
    """Where the time axis of Table II's figures ends: a little after the last settling time or
    fall of the runs and the paper's marks, within the run."""
    events = list(marks)
    for run in runs.values():
        r = run["result"]
        if r.fell:
            events.append(float(r.fall_time))
        for quantity, _, _ in QUANTITIES:
            settle = run["metrics"].get(f"{quantity}_settling_time")
            if settle is not None and math.isfinite(settle):
                events.append(float(settle))
    return float(min(t_end, max(1.0, 1.15 * max(events, default=t_end))))


SIGNAL_SECONDS = 5.0   # the voltage and sigma figures show the first this many seconds


def _shown(t: np.ndarray) -> int:
    """How many samples the voltage and sigma figures draw: up to the first one past
    :data:`SIGNAL_SECONDS` (the rest lies beyond the axes' right edge, where the line is clipped;
    drawing it cost 0.4 s of the 3 s of the comparison's figures and changes no pixel).  The y axis is
    still scaled to the whole run (``update_datalim``), as when every sample was drawn."""
    return int(np.searchsorted(t, SIGNAL_SECONDS, side="right")) + 1


def _comparison_figures(comparison: dict, out: Path, u_max: float) -> list[str]:
    """Time responses (each panel scaled to the controllers that stay up; a falling one clipped,
    with a marker at its fall; each trace's own 2 % settling band and settling time; the paper's
    settling times and its 0.018 m position peak marked); both wheels' voltages with the +-u_max
    lines; sigma / layer with the +-1 band (laws with a layer).  Needs only Table II's runs."""
    Figure = require("matplotlib.figure", "the report's figures").Figure

    runs = nonlinear_runs(comparison)
    styles, colors = _styles(runs)
    widths = _widths(runs)
    t_last = max(float(run["result"].t[-1]) for run in runs.values())
    end = _time_end(runs, [PAPER_TABLE_II[q][1] for q, _, _ in QUANTITIES], t_last)
    files = []
    for quantity, k, label in QUANTITIES:
        fig = Figure(figsize=(10, 6.4), layout="constrained")
        ax, rel = fig.subplots(2, 1, sharex=True, height_ratios=(3, 2))
        up = [n for n in runs if not runs[n]["result"].fell]
        scale = max([float(np.max(np.abs(runs[n]["result"].x[:, k]))) for n in up] or [1.0]) or 1.0
        for name, run in runs.items():
            r = run["result"]
            settle = run["metrics"].get(f"{quantity}_settling_time")
            ax.plot(r.t, r.x[:, k], linestyle=styles[name], color=colors[name], linewidth=widths[name],
                    label=name + (f" ({'diverges' if runs[name]['metrics'].get('outcome') == 'diverged' else 'falls'}"
                                  f" at {r.fall_time:.2f} s)" if r.fell else
                                  f" (settles {settle:.2f} s)" if settle is not None and math.isfinite(settle)
                                  else ""))
            if r.fell:
                j = int(round(r.fall_time / (r.t[1] - r.t[0]))) - 1
                y = float(np.clip(r.x[max(j, 0), k], -1.15 * scale, 1.15 * scale))
                ax.plot([r.fall_time], [y], "x", color=colors[name], markersize=10, mew=2)
            elif settle is not None and math.isfinite(settle):
                ax.plot([settle], [0.0], "|", color=colors[name], markersize=12, mew=2)
            if not r.fell:
                # The distance from 0 relative to this trace's own largest excursion, on a log
                # scale: the 2 % band is the shaded floor, and the trace settles where it last
                # comes down into it.
                peak = float(np.max(np.abs(r.x[:, k])))
                if peak > 0:
                    rel.plot(r.t, np.maximum(np.abs(r.x[:, k]) / peak, 1e-6), linestyle=styles[name],
                             color=colors[name], linewidth=widths[name] * 0.7)
        ax.set_ylim(-1.2 * scale, 1.2 * scale)
        rel.axhspan(1e-6, BAND, color="C2", alpha=0.25, linewidth=0, label=f"the {BAND:.0%} band")
        rel.set_yscale("log")
        rel.set_ylim(1e-4, 1.5)
        rel.set_ylabel(f"|{quantity}| / its largest")
        rel.grid(True, alpha=0.3, which="both")
        ax.axvline(PAPER_TABLE_II[quantity][1], color="k", linestyle="--", linewidth=1,
                   label=f"paper's SMC settling time ({PAPER_TABLE_II[quantity][1]:g} s)")
        if quantity == "position":
            peak = PAPER_TEXT_FIGURES["position_peak"]
            ax.plot([PAPER_TEXT_FIGURES["position_peak_time"]], [peak], "*", color="k", markersize=11,
                    label=f"paper's position peak ({peak:g} m at {PAPER_TEXT_FIGURES['position_peak_time']:g} s)")
        rel.axvline(PAPER_TABLE_II[quantity][1], color="k", linestyle="--", linewidth=1)
        rel.set_xlabel("t (s)")
        ax.set_ylabel(label)
        ax.set_title(f"{quantity}, nonlinear plant")
        ax.grid(True, alpha=0.3)
        ax.set_xlim(0, end)
        handles, labels = ax.get_legend_handles_labels()
        band_handles, band_labels = rel.get_legend_handles_labels()
        fig.legend(handles + band_handles, labels + band_labels, loc="outside right upper", fontsize=7)
        caption(fig, f"Top: {quantity} of each controller against time on the nonlinear plant, the first "
                     f"{end:.3g} s of {t_last:.3g} s (a vertical tick: where the trace settles; a cross: where "
                     f"it falls, clipped to the axes). Bottom: |{quantity}| relative to the trace's own largest "
                     f"excursion, log scale: a trace settles once it stays in the shaded {BAND:.0%} band. Dashed: "
                     "the paper's SMC settling time.", width=150)
        fig.savefig(out / f"{quantity}.png", dpi=110)
        files.append(f"{quantity}.png")
    # Both wheels' voltages, one panel each, with the limit.
    fig = Figure(figsize=(9, 5.4), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    for j, ax in enumerate(axes):
        for ctrl, run in runs.items():
            r = run["result"]
            if ctrl == "uncontrolled":
                continue
            k = _shown(r.t)
            ax.plot(r.t[:k], r.u[:k, j], linestyle=styles[ctrl], color=colors[ctrl], linewidth=widths[ctrl] * 0.6,
                    label=ctrl + (" (falls)" if r.fell else ""))
            ax.update_datalim(np.column_stack([r.t, r.u[:, j]]))     # the y range of the whole run
        for sign in (1, -1):
            ax.axhline(sign * u_max, color="r", linewidth=1, linestyle="--",
                       label=f"+-u_max = {u_max:g} V" if sign == 1 else None)
        ax.set_ylabel(("V_L", "V_R")[j] + " (V)")
        ax.grid(True, alpha=0.3)
    axes[0].set_title(f"both wheels' voltages, nonlinear plant (first {SIGNAL_SECONDS:g} s)")
    axes[1].set_xlim(0, min(r.t[-1], SIGNAL_SECONDS, end))
    axes[1].set_xlabel("t (s)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside right upper", fontsize=7)
    caption(fig, f"Left and right motor voltages of each controller (the uncontrolled robot has none), the first "
                 f"{min(r.t[-1], SIGNAL_SECONDS, end):.3g} s; dashed red: the voltage limit +-{u_max:g} V.", width=150)
    fig.savefig(out / "voltage.png", dpi=110)
    files.append("voltage.png")
    # sigma / layer: inside +-1 the law is its linear inner law.
    fig = Figure(figsize=(9, 5.4), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    for j, ax in enumerate(axes):
        for ctrl, run in runs.items():
            layer = boundary_layer_of(run["controller"])
            if layer is None:
                continue
            r = run["result"]
            k, y = _shown(r.t), r.sigma[:, j] / layer
            ax.plot(r.t[:k], y[:k], linestyle=styles[ctrl], color=colors[ctrl], linewidth=widths[ctrl] * 0.6,
                    label=f"{ctrl} (layer {layer:.3g})" + (" (falls)" if r.fell else ""))
            ax.update_datalim(np.column_stack([r.t, y]))     # the y range of the whole run
        ax.axhspan(-1, 1, color="0.85", label="boundary layer |sigma| <= phi")
        ax.set_ylabel(f"sigma_{j + 1} / phi")
        ax.set_yscale("symlog", linthresh=1.0)
        ax.grid(True, alpha=0.3)
    axes[0].set_title(f"sliding variable over its boundary layer, laws with a layer (first {SIGNAL_SECONDS:g} s)")
    axes[1].set_xlim(0, min(r.t[-1], SIGNAL_SECONDS, end))
    axes[1].set_xlabel("t (s)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside right upper", fontsize=7)
    caption(fig, "Each sliding variable divided by the law's boundary layer phi (symmetric log scale), for the laws "
                 "with a layer: inside the grey band |sigma| <= phi the law is its linear inner law.", width=150)
    fig.savefig(out / "sigma.png", dpi=110)
    files.append("sigma.png")
    return files


def _margin_titles(settings: dict) -> dict:
    """What each margin of :data:`~twip_codegen.studies.margins.MARGINS` is, in words (its JSON key
    is for programs): the panel titles of margins.png."""
    push = settings.get("push_duration")
    return {"step_offset_V": "constant voltage offset", "pulse_50ms_V": "50 ms voltage pulse",
            "pulse_100ms_V": "100 ms voltage pulse",
            "push_N": "push on the chassis" + (f", {push:g} s" if push is not None else ""),
            "tilt0_rad": "initial tilt theta_p(0)", "speed0_mps": "initial speed Xr_dot(0)"}


def _study_figures(comparison: dict, extra: dict, out: Path) -> list[str]:
    """The disturbance margins (bars) and the box's up and settled counts and the settling-time
    spread (box plots over at least :data:`MIN_BOX_ROBOTS` robots)."""
    Figure = require("matplotlib.figure", "the report's figures").Figure
    _, colors = _styles(nonlinear_runs(comparison))
    files = []
    margins = extra.get("margins")
    if margins:
        from ..core.defaults import MARGIN_SETTINGS
        from .margins import MARGINS, UNITS
        titles = _margin_titles(MARGIN_SETTINGS)
        names = list(margins)
        fig = Figure(figsize=(11, 5), layout="constrained")
        axes = fig.subplots(2, 3).ravel()
        for ax, key in zip(axes, MARGINS):
            values = [margins[n]["margins"][key] for n in names]
            ax.bar(np.arange(len(names)), values, color=[colors[n] for n in names])
            ax.set_xticks(np.arange(len(names)), names, rotation=45, fontsize=7, ha="right")
            ax.set_title(f"{titles.get(key, key)} ({UNITS[key]})", fontsize=9)
            ax.grid(True, axis="y", alpha=0.3)
        fig.suptitle("disturbance margins: the largest disturbance held (bisection to 1 %)")
        caption(fig, "Each bar: the largest disturbance of that kind the controller holds on the nominal robot "
                     "(found by bisection to 1 %); taller is more robust.", width=150)
        fig.savefig(out / "margins.png", dpi=110)
        files.append("margins.png")
    box = extra["box"]["controllers"]
    names = [n for n in box if n != "uncontrolled"]
    total = extra["box"]["samples"]
    fig = Figure(figsize=(11, 4.4), layout="constrained")
    left, right = fig.subplots(1, 2)
    xs = np.arange(len(names))
    up_counts = [sum(not s["fell"] for s in box[n]["samples"]) for n in names]
    settled_counts = [round(box[n]["settled"] * total) for n in names]
    left.bar(xs - 0.2, up_counts, 0.4, label="robots that stay up")
    left.bar(xs + 0.2, settled_counts, 0.4, label="robots that settle")
    left.set_xticks(xs, names, rotation=30, fontsize=7, ha="right")
    left.set_ylim(0, 1.08 * total)
    left.set_ylabel(f"robots (of {total})")
    left.set_title(f"+-{extra['box']['spread']:.0%} box, {total} robots")
    fig.legend(*left.get_legend_handles_labels(), loc="outside upper left", ncols=2, fontsize=8)
    data = [[s["angle_settling_time"] for s in box[n]["samples"] if not s["fell"]
             and math.isfinite(s["angle_settling_time"])] for n in names]
    keep = [i for i, d in enumerate(data) if len(d) >= MIN_BOX_ROBOTS]
    if keep:
        right.boxplot([data[i] for i in keep])
        right.set_xticks(range(1, len(keep) + 1), [f"{names[i]} ({len(data[i])} settle)" for i in keep])
    right.set_ylabel("angle settling time (s)")
    right.set_title(f"angle settling over the box (rows with >= {MIN_BOX_ROBOTS} settled robots)", fontsize=9)
    right.tick_params(axis="x", labelrotation=30, labelsize=7)
    caption(fig, f"Left: of {total} robots drawn in the +-{extra['box']['spread']:.0%} parameter box, how many each "
                 "controller keeps up and how many settle. Right: the spread of the angle settling time over the "
                 "robots that settle (box: quartiles, whiskers: 1.5 IQR).", width=150)
    fig.savefig(out / "robustness.png", dpi=110)
    files.append("robustness.png")
    return files


def _animated(runs: dict) -> str:
    """The run the animation shows: the robust sliding mode when the comparison has it."""
    return next((n for n in ("smc-robust", "smc-designed") if n in runs), next(iter(runs)))


def _figures_and_animation(comparison: dict, out: Path, robot: Robot, shown: str) -> tuple:
    """Table II's figures (:func:`_comparison_figures`) and the animation of run ``shown`` (side
    and top view) in ``out``: ``(figure file names, animation file name)``."""
    files = _comparison_figures(comparison, out, robot.voltage_limit)
    gif = animate(nonlinear_runs(comparison)[shown]["result"], robot, out / "robot.gif",
                  title=f"{shown} on the nonlinear plant, robot {robot.name}")
    return files, gif.name
