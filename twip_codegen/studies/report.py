"""The paper's comparison: Table II and figures 3-8, for any robot, and the comparison around it.

Controllers: every registered comparison row (:func:`twip_codegen.control.comparison_rows`):
no control; sliding mode on the robust surface (``smc-robust``, ``ismc``, ``sta``, and its inner
linear law ``smc-linear``) and on the designed and the paper's printed surfaces (``smc-designed``,
``smc-paper``); the discrete LQR and LQI; each designed for the run's rate and voltage limit by its
stated rule (the report prints each one's numbers).  Plants: the nonlinear physics model and its
linearisation.  The default initial condition follows the paper: "for speed, the starting point
has been chosen at 0.1", i.e. ``Xr_dot(0) = 0.1 m/s``.
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np

from ..control import comparison_rows
from ..core import background
from ..core.defaults import DEFAULT_DT, DEFAULT_SURFACE, DEFAULT_X0, MARGIN_SETTINGS, REPORT_T_END
from ..core.errors import InputError
from ..core.extras import require
from ..core.files import atomic_folder
from ..core.jsonio import json_safe
from ..model.generated import generated_dir
from ..model.plant import NONLINEAR, Plant
from ..model.robot import Robot
from ..sim.animation import animate
from ..sim.driving import driving_figures, driving_files, driving_json, driving_table, run_figure_eight, turn_rate_limit
from ..sim.metrics import response_metrics
from ..sim.simulate import simulate
from .comparison import BOX_SAMPLES, BOX_SPREAD, BRYSON, SCENARIO_SETTINGS, SCENARIOS

__all__ = ["PAPER_TABLE_II", "run_comparison", "write_report", "report_files",
           "report_memory"]

# Table II as printed (settling times, s), and the text's other figures.
PAPER_TABLE_II = {"position": ("Infinite", 8.7), "speed": ("Infinite", 8.6), "angle": (0.0, 2.3)}
PAPER_TEXT = ("text: position peak 0.018 at 2 s, 'settled at 10.28 s'; angle 'settled ... at 2.7 s'")
PAPER_TEXT_FIGURES = {"position_peak": 0.018, "position_peak_time": 2.0, "position_settled": 10.28,
                      "angle_settled": 2.7}

QUANTITIES = (("position", 0, "Xr (m)"), ("speed", 1, "Xr_dot (m/s)"), ("angle", 2, "theta_p (rad)"))


MODELS = ("physics", "physics-linear")
SIGNALS = ("voltage", "sigma")


def report_files() -> list[str]:
    """The names ``write_report`` writes (a folder holding only these is an earlier report)."""
    return ["report.md", "report.json", *(f"{q}.png" for q, _, _ in QUANTITIES),
            *(f"{s}.png" for s in SIGNALS), "margins.png", "robustness.png", "robot.gif", *driving_files()]


def report_memory(n_steps: int) -> float:
    """Peak memory of :func:`write_report` with ``n_steps`` control periods per run, bytes.

    Every run (2 plants x the controllers) keeps its trajectories, ``(n_steps + 1) x 10``
    doubles (x, u, sigma); the metrics and the figures make working copies of about as much
    again; the interpreter with numpy, matplotlib and python-control is about 150 MB.  Measured
    peaks with the 4 rows of that time: 1.43 GB at 1e6 steps (``--t-end 100 --dt 1e-4``,
    estimate 1.43 GB) and 12.7 GB at 1e7 steps (``--t-end 1000 --dt 1e-4``, issue 13; estimate
    12.95 GB); the estimate scales with the number of comparison rows.  At most three child
    processes run beside the rest at once (``write_report(parallel=True)``): the parameter box,
    whose study's memory (:func:`~twip_codegen.studies.robustness.study_memory` at the box's size and
    the default rate) is added, the sensor level (batches of a few 6 s runs) and the drawing of
    Table II's figures, which reads the parent's trajectories (shared pages, not copied); the
    margins' and box's figures are drawn in a fourth after the box's has ended.  The children's
    own pages are :data:`CHILD_BYTES` twice.
    """
    from .robustness import Study, study_memory
    return (2.0 * len(MODELS) * len(comparison_rows()) * (n_steps + 1) * 10 * 8 + 150e6
            + study_memory(Study(samples=BOX_SAMPLES)) + 2 * CHILD_BYTES)


# Private pages of a forked child (the pages it writes: matplotlib's drawing, the study's
# Python objects); the study's arrays are counted on their own.  A round figure: the private
# pages (Private_Clean + Private_Dirty of /proc/PID/smaps_rollup, largest seen, default report,
# two runs) were 86-99 MB for Table II's drawing, 32-46 MB for the box's child beyond its study's
# arrays and 15-61 MB for the sensor level's (about 200 MB for the three, which run at once),
# counted as two of these; the margins' and box's figures (a fourth, after the box's) 44 MB.
CHILD_BYTES = 100e6


def controllers_for(plant: Plant, surface: str = DEFAULT_SURFACE, dt: float = DEFAULT_DT) -> dict:
    """The controllers of the comparison (every registered row,
    :func:`twip_codegen.studies.comparison.controllers`), designed for the control period ``dt``."""
    from .comparison import controllers
    return controllers(plant, 1.0 / dt, surface)


def run_comparison(robot: Robot, x0=DEFAULT_X0, t_end: float = REPORT_T_END, dt: float = DEFAULT_DT,
                   input_offset=None, surface: str = "robust", model: str = "physics") -> dict:
    """Simulate every controller on both plants; returns results and metrics by plant and controller.

    ``input_offset``: volts added after each controller (see :func:`~twip_codegen.sim.simulate`).
    ``model``: the nonlinear plant, ``physics`` (the paper's comparison) or ``physics-3d``; the
    other plant is ``physics-linear``, on which the controllers are designed.  The nonlinear
    plant's runs come first (:func:`nonlinear_runs`).
    """
    if model not in NONLINEAR:
        raise InputError(f"model must be one of {', '.join(NONLINEAR)} for the comparison, got {model!r}")
    out = {}
    design = Plant(robot, "physics-linear")
    controllers = controllers_for(design, surface, dt)
    names = list(controllers)
    for plant_model in (model, *MODELS[1:]):
        plant = Plant(robot, plant_model)
        # One batch per plant, a controller per trajectory (a trajectory's result does not depend
        # on its batch: the same numbers as one simulate call per controller).
        batch = simulate(plant, [controllers[name] for name in names],
                         np.tile(np.asarray(x0, float), (len(names), 1)), t_end=t_end, dt=dt,
                         input_offset=input_offset)
        runs = {}
        for i, name in enumerate(names):
            res = _one_run(batch, i)
            runs[name] = {"result": res, "metrics": response_metrics(res), "controller": controllers[name]}
        out[plant_model] = runs
    return out


def _one_run(batch, i: int):
    """Trajectory ``i`` of a batch as a single run's Result (plain numbers, x of shape (n+1, 6))."""
    from ..sim.simulate import Result
    fell = bool(batch.fell[i])
    return Result(batch.t, batch.x[i], batch.u[i], batch.sigma[i], fell,
                  float(batch.fall_time[i]) if fell else None, int(batch.status[i]),
                  None if batch.reference is None else batch.reference[i],
                  fell and bool(batch.integration_unstable[i]), batch.substeps)


def nonlinear_runs(comparison: dict) -> dict:
    """The runs of :func:`run_comparison` on its nonlinear plant (the first)."""
    return next(iter(comparison.values()))


def _fmt(value) -> str:
    if isinstance(value, str):
        return value
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "inf"
    return f"{value:.2f}"


def _settling_cell(metrics: dict, quantity: str) -> str:
    """One cell of Table II: "fell", "diverged" (numeric), or the settling time in s."""
    if metrics["fell"]:
        return "diverged" if metrics.get("outcome") == "diverged" else "fell"
    return _fmt(metrics[f"{quantity}_settling_time"])


def _table(comparison: dict) -> list[str]:
    names = list(nonlinear_runs(comparison))
    header = "| settling time (s), 2 % band | " + " | ".join(
        f"{n} ({'linear' if m == 'physics-linear' else 'nonlinear'})" for m in comparison for n in names)
    header += " | paper: uncontrolled | paper: SMC |"
    lines = [header, "|" + "---|" * (2 + len(names) * len(comparison) + 1)]
    for quantity, _, _ in QUANTITIES:
        cells = []
        for model in comparison:
            for n in names:
                cells.append(_settling_cell(comparison[model][n]["metrics"], quantity))
        paper = PAPER_TABLE_II[quantity]
        lines.append(f"| {quantity} | " + " | ".join(cells) + f" | {_fmt(paper[0])} | {_fmt(paper[1])} |")
    return lines


MIN_BOX_ROBOTS = 10   # a box plot is drawn only over at least this many robots


def _layer_of(ctrl) -> float | None:
    """The boundary layer of a law that has one (smc, ismc), else None."""
    constants = ctrl.law().constants
    return float(constants["boundary_layer"]) if "boundary_layer" in constants else None


def _styles(runs: dict) -> tuple[dict, dict]:
    """Line style and colour of each run (cycled: any number of registered rows)."""
    styles = dict(zip(runs, itertools.cycle(["-", "-", "--", "-", ":", "-.", (0, (5, 2)), (0, (3, 1, 1, 1))])))
    return styles, {name: f"C{i % 10}" for i, name in enumerate(runs)}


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
    files = []
    for quantity, k, label in QUANTITIES:
        fig = Figure(figsize=(9, 4.4), layout="constrained")
        ax = fig.subplots()
        up = [n for n in runs if not runs[n]["result"].fell]
        scale = max([float(np.max(np.abs(runs[n]["result"].x[:, k]))) for n in up] or [1.0]) or 1.0
        for name, run in runs.items():
            r = run["result"]
            settle = run["metrics"].get(f"{quantity}_settling_time")
            ax.plot(r.t, r.x[:, k], linestyle=styles[name], color=colors[name],
                    label=name + (f" ({'diverges' if runs[name]['metrics'].get('outcome') == 'diverged' else 'falls'}"
                                  f" at {r.fall_time:.2f} s)" if r.fell else
                                  f" (settles {settle:.2f} s)" if settle is not None and math.isfinite(settle)
                                  else ""))
            if r.fell:
                j = int(round(r.fall_time / (r.t[1] - r.t[0]))) - 1
                y = float(np.clip(r.x[max(j, 0), k], -1.15 * scale, 1.15 * scale))
                ax.plot([r.fall_time], [y], "x", color=colors[name], markersize=10, mew=2)
            elif settle is not None and math.isfinite(settle):
                # This trace's own band: 2 % of its own largest excursion from 0, from its settling time.
                own = 0.02 * float(np.max(np.abs(r.x[:, k])))
                ax.fill_between([settle, r.t[-1]], -own, own, color=colors[name], alpha=0.15, linewidth=0)
                ax.plot([settle], [0.0], "|", color=colors[name], markersize=12, mew=2)
        ax.set_ylim(-1.2 * scale, 1.2 * scale)
        ax.axvline(PAPER_TABLE_II[quantity][1], color="k", linestyle="--", linewidth=1,
                   label=f"paper's SMC settling time ({PAPER_TABLE_II[quantity][1]:g} s)")
        if quantity == "position":
            peak = PAPER_TEXT_FIGURES["position_peak"]
            ax.plot([PAPER_TEXT_FIGURES["position_peak_time"]], [peak], "*", color="k", markersize=11,
                    label=f"paper's position peak ({peak:g} m at {PAPER_TEXT_FIGURES['position_peak_time']:g} s)")
        ax.set_xlabel("t (s)")
        ax.set_ylabel(label)
        ax.set_title(f"{quantity}, nonlinear plant (shaded: each trace's own 2 % band from its settling time)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=6, ncol=2)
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
            ax.plot(r.t[:k], r.u[:k, j], linestyle=styles[ctrl], color=colors[ctrl], linewidth=1,
                    label=ctrl + (" (falls)" if r.fell else ""))
            ax.update_datalim(np.column_stack([r.t, r.u[:, j]]))     # the y range of the whole run
        for sign in (1, -1):
            ax.axhline(sign * u_max, color="r", linewidth=1, linestyle="--",
                       label=f"+-u_max = {u_max:g} V" if sign == 1 else None)
        ax.set_ylabel(("V_L", "V_R")[j] + " (V)")
        ax.grid(True, alpha=0.3)
    axes[0].set_title(f"both wheels' voltages, nonlinear plant (first {SIGNAL_SECONDS:g} s)")
    axes[1].set_xlim(0, min(r.t[-1], SIGNAL_SECONDS))
    axes[1].set_xlabel("t (s)")
    axes[0].legend(fontsize=6, ncol=3)
    fig.savefig(out / "voltage.png", dpi=110)
    files.append("voltage.png")
    # sigma / layer: inside +-1 the law is its linear inner law.
    fig = Figure(figsize=(9, 5.4), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    for j, ax in enumerate(axes):
        for ctrl, run in runs.items():
            layer = _layer_of(run["controller"])
            if layer is None:
                continue
            r = run["result"]
            k, y = _shown(r.t), r.sigma[:, j] / layer
            ax.plot(r.t[:k], y[:k], linestyle=styles[ctrl], color=colors[ctrl], linewidth=1,
                    label=f"{ctrl} (layer {layer:.3g})" + (" (falls)" if r.fell else ""))
            ax.update_datalim(np.column_stack([r.t, y]))     # the y range of the whole run
        ax.axhspan(-1, 1, color="0.85", label="boundary layer |sigma| <= phi")
        ax.set_ylabel(f"sigma_{j + 1} / phi")
        ax.set_yscale("symlog", linthresh=1.0)
        ax.grid(True, alpha=0.3)
    axes[0].set_title(f"sliding variable over its boundary layer, laws with a layer (first {SIGNAL_SECONDS:g} s)")
    axes[1].set_xlim(0, min(r.t[-1], SIGNAL_SECONDS))
    axes[1].set_xlabel("t (s)")
    axes[0].legend(fontsize=6)
    fig.savefig(out / "sigma.png", dpi=110)
    files.append("sigma.png")
    return files


def _study_figures(comparison: dict, extra: dict, out: Path) -> list[str]:
    """The disturbance margins (bars) and the box's up and settled counts and the settling-time
    spread (box plots over at least :data:`MIN_BOX_ROBOTS` robots)."""
    Figure = require("matplotlib.figure", "the report's figures").Figure
    _, colors = _styles(nonlinear_runs(comparison))
    files = []
    margins = extra.get("margins")
    if margins:
        from .margins import MARGINS, UNITS
        names = list(margins)
        fig = Figure(figsize=(11, 5), layout="constrained")
        axes = fig.subplots(2, 3).ravel()
        for ax, key in zip(axes, MARGINS):
            values = [margins[n]["margins"][key] for n in names]
            ax.bar(np.arange(len(names)), values, color=[colors[n] for n in names])
            ax.set_xticks(np.arange(len(names)), names, rotation=45, fontsize=7, ha="right")
            ax.set_title(f"{key} ({UNITS[key]})", fontsize=9)
            ax.grid(True, axis="y", alpha=0.3)
        fig.suptitle("disturbance margins: the largest disturbance held (bisection to 1 %)")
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
    left.legend(fontsize=8)
    data = [[s["angle_settling_time"] for s in box[n]["samples"] if not s["fell"]
             and math.isfinite(s["angle_settling_time"])] for n in names]
    keep = [i for i, d in enumerate(data) if len(d) >= MIN_BOX_ROBOTS]
    if keep:
        right.boxplot([data[i] for i in keep])
        right.set_xticks(range(1, len(keep) + 1), [f"{names[i]} ({len(data[i])} settle)" for i in keep])
    right.set_ylabel("angle settling time (s)")
    right.set_title(f"angle settling over the box (rows with >= {MIN_BOX_ROBOTS} settled robots)", fontsize=9)
    right.tick_params(axis="x", labelrotation=30, labelsize=7)
    fig.savefig(out / "robustness.png", dpi=110)
    files.append("robustness.png")
    return files


def _cell(row: dict, key: str, fmt: str = "{:.3g}") -> str:
    if row["fell"]:
        return "diverges" if row.get("diverged") else "falls"
    return _fmt_num(row[key], fmt)


def _fmt_num(value, fmt: str = "{:.3g}") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "inf"
    return fmt.format(value)


def _poles_text(poles) -> str:
    return ", ".join(f"{z.real:.3g}{z.imag:+.3g}j" if abs(z.imag) > 1e-12 else f"{z.real:.3g}"
                     for z in np.asarray(poles, complex))


def _matrix_text(M) -> str:
    return "[" + "; ".join(" ".join(f"{v:.3g}" for v in row) for row in np.atleast_2d(M)) + "]"


def _tuning(comparison: dict, robot: Robot) -> tuple[dict, list[str]]:
    """Per column: the controller's actual numbers (surface and its sliding poles, reaching gain,
    boundary layer, K, closed-loop poles) and its design rule; for laws with a layer, the fraction
    of Table II's run spent outside it."""
    runs = nonlinear_runs(comparison)
    data, lines = {}, []
    for name, run in runs.items():
        ctrl, res = run["controller"], run["result"]
        fate = (f"from the paper's initial state it falls at {res.fall_time:.3g} s" if res.fell
                else "from the paper's initial state it stays up")
        if name == "uncontrolled":
            data[name] = {"fall_time": res.fall_time}
            lines.append(f"- **{name}**: no control; {fate}.")
            continue
        law = ctrl.law()
        c = law.constants
        entry = {"kind": law.kind, "voltage_limit": law.u_max}
        parts = []
        base = ctrl if law.kind == "smc" else getattr(ctrl, "smc", None)   # the sliding-mode surface
        if base is not None:
            report = getattr(base, "design_report", None)
            rule = ("the robust design over the box (twip design; sampled equivalent control)" if report
                    else {"smc-paper": "the paper's printed surface (Ca, Cb), |rho|, |delta|",
                          "smc-designed": "pole placement of the sliding dynamics, the paper's |rho|, |delta|"}
                    .get(name, "a surface file"))
            entry.update({"surface_rule": rule, "C": base.C, "sliding_poles": list(base.eigenvalues),
                          "reaching_gain": base.reaching_gain, "boundary_layer": base.boundary_layer})
            parts.append(f"surface: {rule}; C = {_matrix_text(base.C)}, sliding poles "
                         f"{_poles_text(base.eigenvalues)} 1/s")
            if report:
                from ..control.smc_design import check_design
                d = report.summary()
                entry["design"] = d
                if name == "smc-robust":
                    check = entry["check"] = check_design(Plant(robot, "physics-linear"), report)
                    parts.append(f"certificate checked on {check['rule']}: stayed up in {check['stayed_up']} "
                                 f"of {check['runs']} runs, angle settled in {check['settled']}, reaching "
                                 f"condition held for {check['reaching_held']} of {check['robots']} robots")
                parts.append(f"box +-{max(d['box'].values()):.0%} at {d['rate_hz']:g} Hz, input gain G in "
                             f"[{d['gain_range'][0]:.3g}, {d['gain_range'][1]:.3g}], mismatch bound "
                             f"{d['mismatch_bound']:.4g} 1/s, reaching gain = {d['margin']:g} x bound, "
                             f"layer by dt G_max k / phi = {d['rate_ratio']:g}, voltage needed "
                             f"{d['voltage_needed']:.3g} V")
            if law.kind != "sta":
                entry["reaching_rate"] = base.reaching_gain / base.boundary_layer
                parts.append(f"reaching gain k = {base.reaching_gain:.4g}, boundary layer phi = "
                             f"{base.boundary_layer:.4g} (k/phi = {base.reaching_gain / base.boundary_layer:.3g} 1/s)")
        if law.kind == "ismc":
            entry.update({"integral_rate": ctrl.integral_rate, "surface_rate": ctrl.surface_rate})
            parts.append(f"integral rate lambda = {ctrl.integral_rate:.3g} 1/s, surface rate eta = "
                         f"{ctrl.surface_rate:.3g} 1/s")
        if law.kind == "sta":
            entry.update({"root_gain": np.asarray(ctrl.root_gain), "integral_gain": np.asarray(ctrl.integral_gain),
                          "perturbation_rate": ctrl.perturbation_rate})
            parts.append(f"k1 = {_matrix_text(ctrl.root_gain)}, k2 = {_matrix_text(ctrl.integral_gain)} "
                         f"(L from |d_dot| <= {ctrl.perturbation_rate:.3g} V/s)")
        K = c.get("K")
        if K is not None:
            entry["K"] = K
            parts.append(f"K = {_matrix_text(K)}")
        if "Ki" in c:
            entry["Ki"] = c["Ki"]
            parts.append(f"K_i = {_matrix_text(c['Ki'])}")
        rule = getattr(ctrl, "rule", None) or ctrl.summary().get("rule")
        if rule:
            entry["rule"] = rule
            parts.append(f"rule: {rule}")
        source = ctrl.summary().get("source")
        if source:                      # published gains (nxtosek), not a design rule
            entry["source"] = source
            parts.append(f"gains: {source}, not redesigned for this robot, rate or limit")
        if law.kind in ("linear", "lqi") and name != "smc-linear":
            entry["closed_loop_poles"] = list(ctrl.eigenvalues)
            if not source:
                entry["bryson"] = list(BRYSON)
                parts.append(f"Bryson scales {', '.join(f'{v:g}' for v in BRYSON)} (SI), R = I/{law.u_max:g}^2")
            parts.append(f"closed-loop poles {_poles_text(ctrl.eigenvalues)} 1/s")
        if name == "smc-linear":
            parts.append(f"closed-loop poles {_poles_text(ctrl.eigenvalues)} 1/s")
        layer = _layer_of(ctrl)
        if layer is not None:
            from ..sim.metrics import outside_layer_fraction
            frac = outside_layer_fraction(res.sigma, layer)
            entry["outside_layer_fraction"] = frac
            parts.append(f"outside its boundary layer (any |sigma_i| > phi) in {frac:.2%} of Table II's samples"
                         + (": it acts as its inner linear law K + (k/phi) M C"
                            + (" (row smc-linear)" if str(entry.get("surface_rule", "")).startswith("the robust")
                               else "")
                            if frac is not None and frac < 0.01 else ""))
        data[name] = entry
        lines.append(f"- **{name}** ({law.kind}): " + "; ".join(parts) + f"; {fate}.")
    return data, lines


def _companion_table(comparison: dict, tuning: dict) -> list[str]:
    """Table II's companion: settling next to peak tilt, peak voltage, effort and the fraction of
    samples outside the boundary layer (nonlinear plant, the same runs)."""
    runs = nonlinear_runs(comparison)
    lines = ["| controller | slowest settling (s) | peak abs theta_p (rad) | peak abs u (V) | effort (V^2 s) "
             "| outside the layer |", "|---|---|---|---|---|---|"]
    for name, run in runs.items():
        m = run["metrics"]
        slowest = "fell" if m["fell"] else _fmt(max(m[f"{q}_settling_time"] for q, _, _ in QUANTITIES))
        frac = tuning.get(name, {}).get("outside_layer_fraction")
        lines.append(f"| {name} | {slowest} | {_fmt_num(abs(m['angle_peak']))} | {_fmt_num(m['max_voltage'])} "
                     f"| {_fmt_num(m['control_effort'])} | {'-' if frac is None else format(frac, '.2%')} |")
    return lines


def _margins_table(margins: dict) -> list[str]:
    from .margins import MARGINS, UNITS
    lines = ["| controller | " + " | ".join(f"{k} ({UNITS[k]})" for k in MARGINS) + " |",
             "|---|" + "---|" * len(MARGINS)]
    for name, data in margins.items():
        lines.append(f"| {name} | " + " | ".join(_fmt_num(data["margins"][k]) for k in MARGINS) + " |")
    return lines


def _scenario_table(scenarios: dict) -> list[str]:
    names = list(next(iter(scenarios.values())))
    lines = ["| scenario | measure | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
    measures = (("position_peak", "peak abs Xr (m)"), ("tilt_peak", "peak abs theta_p (rad)"),
                ("position_offset", "Xr, mean of the last 2 s (m)"),
                ("position_rms_tail", "rms Xr, last 2 s (m)"), ("max_voltage", "max abs u (V)"))
    for scenario, rows in scenarios.items():
        for key, label in measures:
            lines.append(f"| {scenario} | {label} | " + " | ".join(_cell(rows[n], key) for n in names) + " |")
    return lines


def _box_table(box: dict) -> list[str]:
    lines = ["| controller | stay up | settled | position settling: low decile / median / high decile (s) "
             "| angle settling: low decile / median / high decile (s) |", "|---|---|---|---|---|"]
    for name, row in box["controllers"].items():
        cells = []
        for key in ("position_settling_p10_p50_p90", "angle_settling_p10_p50_p90"):
            q = row[key]
            cells.append("-" if q is None else " / ".join(f"{v:.3g}" for v in q))
        lines.append(f"| {name} | {row['stay_up']:.1%} | {row['settled']:.1%} | {cells[0]} | {cells[1]} |")
    return lines


def _rates_table(rates: dict) -> list[str]:
    lines = ["| rate (Hz) | controller | du reversals clean (1/s) | u rms above cutoff clean (V) "
             "| du reversals noisy (1/s) | u rms above cutoff noisy (V) | angle settling noisy (s) |",
             "|---|---|---|---|---|---|---|"]
    for rate, rows in rates["controllers"].items():
        for name, row in rows.items():
            c, n = row["clean"], row["noisy"]
            lines.append(f"| {rate} | {name} | {_cell(c, 'sign_changes_per_s')} | {_cell(c, 'rms_above_cutoff')} "
                         f"| {_cell(n, 'sign_changes_per_s')} | {_cell(n, 'rms_above_cutoff')} "
                         f"| {_cell(n, 'angle_settling_time')} |")
    return lines


def _driving_md(driving: dict, drive: dict, limits: dict, custom: bool) -> list[str]:
    """The driving scenario's section of report.md (every number is one of ``driving``)."""
    lim = limits["_settings"]
    s = driving["schedule"]
    what = ("the schedule given (points t, v, w: "
            + "; ".join(f"{t:g} s, {v:g} m/s, {w:g} rad/s" for t, v, w in zip(s["t"], s["v"], s["w"])) + ")"
            if custom else
            f"from rest, accelerate to {driving['cruise_speed']:g} m/s, drive a figure-eight of two full "
            f"circles at +-{driving['turn_rate']:g} rad/s (each turn ramps in and out over "
            f"{driving['ramp']:g} s), stop and stand; {driving['t_end']:g} s in all (schedule points in "
            "report.json)")
    return [f"## Driving: speed and turn-rate commands on the {driving['model']} plant\n",
            f"Commands: {what}. Linear between points; every controller acts on the error to the "
            "reference state and adds the steady-state feed-forward of the planar linear model "
            "(`pydoc twip_codegen.sim.reference`). The controllers are designed on the planar linear model. Tracking "
            f"errors from {driving['tracking_after']:g} s on (speed Xr_dot - v_ref, yaw rate "
            "delta_dot - w_ref); peak lean and voltage over the whole run. The highest turn "
            f"rate tracked (not survived): at {lim['cruise_speed']:g} m/s ({lim['profile']}), bisection over "
            f"[0, {lim['w_max']:g}] rad/s in {lim['bisection_steps']} steps "
            f"({lim['w_max'] / 2 ** lim['bisection_steps']:.2g} rad/s), assuming one threshold.\n",
            *driving_table(drive, limits)]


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


def write_report(robot: Robot, out: Path, x0=DEFAULT_X0, t_end: float = REPORT_T_END, dt: float = DEFAULT_DT,
                 input_offset=None, surface: str = "robust", box_samples: int = BOX_SAMPLES,
                 model: str = "physics", schedule=None, progress=None, parallel: bool = True) -> dict:
    """Write ``report.md``, ``report.json`` and the PNG figures into ``out``; returns the JSON data.

    ``progress``: a :class:`~twip_codegen.core.progress.Progress` told each stage (default: silent).
    ``parallel``: run the parameter box and the sensor level in two child processes from the
    start, draw Table II's figures and the animation in a third once its runs are done and the
    margins' and the box's figures in a fourth once the box is back, while this process runs
    the scenarios, rates, margins, driving and tuning and draws the driving figures
    (:mod:`twip_codegen.core.background`, Linux; the same results); False: everything in this
    process, in order.

    Every number in ``report.md`` is one of ``report.json`` (a test checks it).  Everything is
    written into a temporary folder beside ``out`` first and moved into place at the end
    (:func:`~twip_codegen.core.files.atomic_folder`), so a failure or a signal leaves no half-written
    report.  ``out``'s parent folder must exist.  ``schedule`` (a
    :class:`~twip_codegen.sim.reference.Schedule`) replaces the driving scenario's figure-eight.
    """
    from ..core.progress import NULL
    from ..sim.metrics import CHATTER_CUTOFF
    from .comparison import run_box, run_margins, run_rates, run_scenarios, verdict
    from .sensor_run import sensor_level_report  # the rows at the sensor level (issue 21)
    stage = (progress or NULL).stage
    if not (parallel and background.forking()):
        require("matplotlib.figure", "the report's figures")   # before the simulations, not after
    with atomic_folder(Path(out)) as tmp:
        # Children beside this process (twip_codegen.core.background): the parameter box and the
        # sensor level need only the robot and start at once, Table II's figures and the
        # animation need only its runs, the figures of the margins and the box start when the
        # box is back (its child has ended); this process meanwhile runs the other scenarios and
        # draws the driving figures.
        jobs = []
        try:
            import scipy.linalg  # noqa: F401 -- every process designs with it: imported once, before the forks
            stage("the parameter box and the sensor level (in the background)")
            jobs.append(background.start(run_box, robot, surface, samples=box_samples, rate=1.0 / dt,
                                         enabled=parallel))
            jobs.append(background.start(sensor_level_report, robot, x0, t_end, surface, model,
                                         enabled=parallel))
            boxing, sensing = jobs
            require("matplotlib.figure", "the report's figures")   # an error here ends the children
            stage("designing the controllers and the comparison (Table II)")
            comparison = run_comparison(robot, x0, t_end, dt, input_offset, surface, model)
            runs = nonlinear_runs(comparison)
            ctrls = {name: run["controller"] for name, run in runs.items()}
            stage("Table II's figures and the animation (in the background)")
            shown = _animated(runs)
            jobs.append(background.start(_figures_and_animation, comparison, tmp, robot, shown,
                                         enabled=parallel))
            drawing = jobs[-1]
            stage("input offsets and a push")
            scenarios = run_scenarios(robot, ctrls, dt)
            stage("control rates")
            rates = run_rates(robot, x0, surface)
            stage("disturbance margins")
            margins = run_margins(robot, ctrls, dt)
            stage("driving: the figure-eight and the turn-rate limit")
            drive = run_figure_eight(robot, ctrls, dt, schedule)
            limits = turn_rate_limit(robot, ctrls, dt)
            driving = driving_json(drive, limits)
            stage("the controllers' tuning and the robust design's certificate")
            tuning, tuning_lines = _tuning(comparison, robot)
            stage("waiting for the parameter box")
            extra = {"scenarios": scenarios, "box": boxing.result(), "rates": rates, "margins": margins}
            stage("the margins' and the box's figures (in the background) and the driving figures")
            jobs.append(background.start(_study_figures, comparison, extra, tmp, enabled=parallel))
            study_drawing = jobs[-1]
            driving_files_drawn = driving_figures(drive, tmp)
            stage("waiting for the sensor level")
            sensor_level, sensor_md = sensing.result()
            stage("waiting for the figures and the animation")
            comparison_files, animation_file = drawing.result()
            study_files = study_drawing.result()
        except BaseException:
            for job in jobs:
                job.cancel()           # nothing goes on writing into the folder being removed
            raise
        nominal = {name: run["metrics"] for name, run in runs.items()}
        extra["verdict"] = verdict(nominal, extra["scenarios"], extra["box"], extra["rates"], extra["margins"])
        comparison_files = comparison_files + study_files
        figures = comparison_files + driving_files_drawn + [animation_file]
        data = {"robot": robot.name, "model": model, "x0": [float(v) for v in x0], "t_end": t_end, "dt": dt,
                "voltage_limit": robot.voltage_limit, "band": 0.02, "tail_fraction_not_settled": 0.05,
                "settling_convention": "first time after which |y - y_final| stays within 2 % of "
                                       "max |y - y_final|, y_final = 0 (the equilibrium every "
                                       "controller regulates to); inf if the last 5 % of the record "
                                       "leaves the band",
                "paper_table_ii": PAPER_TABLE_II, "paper_text": PAPER_TEXT,
                "paper_text_figures": PAPER_TEXT_FIGURES, "tuning": tuning,
                "scenario_settings": SCENARIO_SETTINGS, "chatter_cutoff_hz": CHATTER_CUTOFF,
                "box_spread": BOX_SPREAD, "results": {}, "comparison": extra, "driving": driving,
                "sensor_level": sensor_level}
        for model, model_runs in comparison.items():
            data["results"][model] = {}
            for name, run in model_runs.items():
                ctrl = run["controller"]
                data["results"][model][name] = {
                    "metrics": run["metrics"],
                    "sliding_eigenvalues": list(getattr(ctrl, "eigenvalues", [])),
                    "stable_design": bool(getattr(ctrl, "stable", False))}
        errata = json.loads((generated_dir() / "errata.json").read_text())
        box = extra["box"]
        md = [f"# The paper's comparison on robot `{robot.name}`\n",
              f"Initial state x0 = {data['x0']} (the paper: 'for speed, the starting point has been "
              f"chosen at 0.1'), {t_end:g} s at a {dt:g} s control period, RK4, zero-order hold, "
              f"voltage limit {robot.voltage_limit:g} V. Settling time: {data['settling_convention']}. "
              f"Plants: {' and '.join(comparison)} (controllers designed on physics-linear); the "
              "scenarios, the parameter box and the rates below are on physics.\n",
              "## Table II\n", *_table(comparison), "",
              f"Paper's text besides Table II: {PAPER_TEXT}.\n",
              "Table II's companion (the same runs, nonlinear plant): how hard each controller works for its "
              "settling time. 'outside the layer': the fraction of samples with any |sigma_i| > phi.\n",
              *_companion_table(comparison, tuning), "",
              f"## Controllers and their tuning rules (one voltage budget, {robot.voltage_limit:g} V)\n",
              *tuning_lines, "",
              f"## Disturbance margins (nonlinear plant, {robot.voltage_limit:g} V, {1 / dt:g} Hz)\n",
              f"The largest disturbance each controller holds (stays up for {MARGIN_SETTINGS['t_end']:g} s), by "
              f"bisection to {MARGIN_SETTINGS['tolerance']:.0%} (bracket width over its upper end), "
              f"{MARGIN_SETTINGS['candidates']} runs per round from a geometric first bracket: a matched step "
              f"offset on both motors from {MARGIN_SETTINGS['start']:g} s; a 50 ms and a 100 ms offset pulse; a "
              f"{MARGIN_SETTINGS['push_duration']:g} s push on the chassis; the initial tilt and the initial "
              "speed from rest (the search: `pydoc twip_codegen.studies.margins`). Brackets in report.json.\n",
              *_margins_table(extra["margins"]), "",
              "## Verdict (computed from this run)\n", *[f"- {line}" for line in extra["verdict"]], "",
              f"## Input offsets and a push (from rest, nonlinear plant, {SCENARIO_SETTINGS['t_end']:g} s)\n",
              "Scenarios: " + "; ".join(f"{k}: {v}" for k, v in SCENARIOS.items())
              + ". The matched offsets are added to both motor voltages after each controller and its "
              "saturation.\n",
              *_scenario_table(extra["scenarios"]), "",
              f"## Parameter box: {box['samples']} robots, each parameter within +-{box['spread']:.0%}, "
              f"seed {box['seed']}\n",
              f"Settled: stays up and position and angle settle within {box['settle_within']:g} s. "
              "Every controller is designed on the nominal robot.\n",
              *_box_table(box), "",
              "## Controller rate and sensor noise\n",
              f"From x0, {extra['rates']['t_end']:g} s; noise standard deviations "
              f"{', '.join(f'{v:g}' for v in extra['rates']['noise_std'])} (SI units, state order); "
              f"cutoff {CHATTER_CUTOFF:g} Hz (a quarter of the rate when lower). Every controller is "
              "designed again for each rate (the robust surface, the discrete LQR and LQI).\n",
              *_rates_table(extra["rates"]), "",
              *_driving_md(driving, drive, limits, schedule is not None), "",
              *sensor_md, "",
              "## How this compares with the paper\n",
              "- The paper gives no robot parameters, so its numbers cannot be reproduced on its own robot; "
              "these are for the robot above.",
              "- The paper's 'uncontrolled' curves (speed oscillating forever, angle settling at once) "
              "describe a hanging pendulum, i.e. the printed A43 < 0 (see the errata).\n",
              "## Figures (nonlinear plant)\n", *[f"![{f}]({f})" for f in figures], "",
              "## Errata of the paper\n", "| where | class | printed | derived |", "|---|---|---|---|",
              *[f"| {r['where']} | {r['kind']} | `{r['printed'].replace('|', '/')}` | "
                f"`{r['derived'].replace('|', '/')}` |" for r in errata], ""]
        (tmp / "report.md").write_text("\n".join(md))
        (tmp / "report.json").write_text(json.dumps(json_safe(data), indent=2, allow_nan=False) + "\n")
    return data


def table_text(data: dict) -> str:
    """Table II as plain text for the terminal."""
    lines = []
    for model, runs in data["results"].items():
        names = list(runs)
        lines.append(f"{'linear' if model == 'physics-linear' else 'nonlinear'} plant ({model}), settling time (s):")
        lines.append(f"  {'':10s}" + "".join(f"{n:>15s}" for n in names) + f"{'paper SMC':>12s}")
        for quantity, _, _ in QUANTITIES:
            cells = [_settling_cell(runs[n]["metrics"], quantity) for n in names]
            lines.append(f"  {quantity:10s}" + "".join(f"{c:>15s}" for c in cells)
                         + f"{_fmt(PAPER_TABLE_II[quantity][1]):>12s}")
    return "\n".join(lines)
