"""The report's fronts: the figure ``fronts.png`` (peak voltage against settling time, a colour and
marker per law, each law's certified Pareto front as a line, its uncertified points hollow in its
colour, the verdict's voltages and the limit labelled, the legend outside the data) and the section
of ``report.md`` on them (:func:`fronts_md`; every number in it is one of report.json's
``comparison.fronts`` and ``comparison.front_verdict``)."""

from __future__ import annotations

import math
from pathlib import Path

from ..core.extras import require

__all__ = ["draw_fronts", "fronts_md", "FRONTS_FIGURE"]

FRONTS_FIGURE = "fronts.png"
_MARKERS = ("o", "s", "^", "v", "D", "P", "X", "*", "<", ">", "h")


def draw_fronts(fronts: dict, verdict: dict, out: Path, voltage_limit: float) -> str:
    """Draw ``fronts.png`` into ``out``; returns its name.  Per law (its colour and marker): the
    certified points filled, the line through its certified Pareto front
    (:func:`~twip_codegen.studies.fronts_verdict.pareto`, in voltage order), the points not
    certified hollow in the same colour; the verdict's voltages and the limit as labelled lines."""
    from .fronts_verdict import pareto
    Figure = require("matplotlib.figure", "the report's figures").Figure
    fig = Figure(figsize=(10, 5.4), layout="constrained")
    ax = fig.subplots()
    for i, (row, points) in enumerate(fronts.items()):
        marker, color = _MARKERS[i % len(_MARKERS)], f"C{i % 10}"
        drawn = [p for p in points if math.isfinite(p["settling_time"]) and math.isfinite(p["max_voltage"])]
        good = [p for p in drawn if p["certified"]]
        bad = [p for p in drawn if not p["certified"]]
        front = pareto(points)
        if front:
            ax.plot([p["max_voltage"] for p in front], [p["settling_time"] for p in front], color=color,
                    linestyle="-", linewidth=1.2, label=f"{row}: certified Pareto front")
        if good:
            ax.plot([p["max_voltage"] for p in good], [p["settling_time"] for p in good], marker=marker,
                    color=color, linestyle="none", markersize=5,
                    label=f"{row}: certified" if not front else None)
        if bad:
            ax.plot([p["max_voltage"] for p in bad], [p["settling_time"] for p in bad], marker=marker,
                    linestyle="none", markersize=5, markerfacecolor="none", markeredgecolor=color, alpha=0.55,
                    label=f"{row}: not certified" + ("" if good else " (no certified point)"))
    for k, level in enumerate(verdict["voltage_levels"]):
        ax.axvline(level, color="0.75", linewidth=0.7, zorder=0)
        ax.annotate(f"{level:.3g} V", (level, 1.0), xycoords=("data", "axes fraction"), xytext=(2, -10 - 10 * (k % 2)),
                    textcoords="offset points", fontsize=7, color="0.35")
    ax.axvline(voltage_limit, color="k", linestyle=":", linewidth=0.9)
    ax.annotate(f"limit {voltage_limit:g} V", (voltage_limit, 1.0), xycoords=("data", "axes fraction"),
                xytext=(-2, -20), textcoords="offset points", fontsize=7, ha="right")
    ax.set_xlabel("peak |u| in the run from x0 (V)")
    ax.set_ylabel("settling time, slowest of position, speed, angle (s)")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    fig.suptitle("each law over its own tuning: filled = certified (stable; sensor-level spectral radius < 1 over "
                 "the timing envelope; no limit cycle at rest), hollow = not\nlines: each law's certified Pareto "
                 "front; grey lines: the verdict's voltages; dotted: the voltage limit", fontsize=8.5)
    fig.savefig(out / FRONTS_FIGURE, dpi=110)
    return FRONTS_FIGURE


def _num(v, fmt="{:.3g}") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return fmt.format(v)


def _value(v) -> str:
    if isinstance(v, dict):
        return ", ".join(f"{k} {x:.3g}" for k, x in v.items())
    return f"{v:.3g}"


def _reason(text: str) -> str:
    if text.startswith("no design"):       # the law's own refusal, with its numbers: in report.json
        return "no design: the law's rule refuses this knob " + (
            "at the sensors' period" if "at " in text.split(":")[0] else "") + " (report.json gives its words)"
    return text or "-"


def _names(names) -> str:
    names = list(names)
    if not names:
        return "nobody"
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def fronts_md(fronts: dict, verdict: dict, settings: dict, sensors_name: str) -> list[str]:
    """The fronts' section of report.md."""
    tol = verdict["tolerances"]
    knobs = "; ".join(f"{row}: " + " x ".join(f"{k} {', '.join(f'{v:.3g}' for v in vals)}" for k, vals in ks)
                      for row, ks in settings["knobs"].items())
    md = ["## Each law over its own tuning (fronts)\n",
          "A law at one tuning point compares gain choices, not laws. Each law's knob is swept (`pydoc "
          f"twip_codegen.studies.fronts`): {knobs}. LQR and LQI: Bryson scales, the position's "
          f"0.1/a m, the wheel speed's speed_scale m/s, the pitch's pitch_scale rad and the pitch rate's "
          f"{settings['pitch_rate_per_pitch']:g} times it (rad/s). Each point's run from x0 lasts "
          f"{settings['horizon_time_constants']:g} time constants of its slowest closed-loop pole (rounded up to "
          f"{', '.join(f'{h:g}' for h in settings['horizons'])} s); stability by the eigenvalues of the sampled "
          f"closed loop. Box: {settings['test_box_robots']} robots of a +-{settings['test_box_spread']:.0%} box "
          f"(wider than the robust design's box; seed {settings['test_box_seed']}), up for {settings['box_time']:g} s. "
          f"Push margin: the smaller of both directions (bisection to {settings['push_tolerance']:.0%}), certified "
          f"points only. Sensor level (sensors {sensors_name}): each point designed again at the sensors' period; "
          "certified = stable at full state, the sampled loop's spectral radius < 1 over the whole timing envelope "
          "(the real-loop certificate's criterion; the radius at the nominal period is listed beside it) and no "
          "limit cycle at rest (PWM and tilt rms with 1 count of gyro noise); a point with a reason is never "
          "certified. The certificate's command runs are run for the rows' own tunings only (the sensor level's "
          "certificates below).\n",
          f"![{FRONTS_FIGURE}]({FRONTS_FIGURE})\n",
          "| law | knob | value | peak u (V) | effort (V^2 s) | settling (s) | slowest pole (1/s) | box up "
          "| push margin (N) | PWM rms at rest (%) | radius nominal / envelope | certified | why not |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for row, points in fronts.items():
        for p in points:
            md.append(f"| {row} | {p['knob']} | {_value(p['value'])} | {_num(p['max_voltage'])} | {_num(p['effort'])} "
                      f"| {_num(p['settling_time'])} | {_num(p['slowest_pole'])} | {p['box_up']:.0%} "
                      f"| {_num(p['push_margin_N'])} | {_num(p['pwm_rms'], '{:.1f}')} "
                      f"| {_num(p['spectral_radius_nominal'], '{:.4f}')} / {_num(p['spectral_radius'], '{:.4f}')} "
                      f"| {'yes' if p['certified'] else 'no'} | {_reason(p['reason'])} |")
    t_s = tol["front_settling"]["tolerance"]
    md += ["", "Verdicts at equal peak voltage and at equal effort (`pydoc twip_codegen.studies.fronts_verdict`): "
               "each front's certified Pareto points interpolated at a common level (above its last point a law "
               "keeps its fastest; below its first it does not reach the level, '-'). Absolute tolerances: "
               + "; ".join(f"{k} {v['tolerance']:.3g} {v['unit']}" for k, v in tol.items() if k.startswith("front_"))
               + " (a difference under one is a tie).\n"]
    rows = list(fronts)
    for title, levels, key, unit in (("peak voltage (V)", verdict["at_voltage"], "V", "V"),
                                     ("effort (V^2 s)", verdict["at_effort"], "E", "V^2 s")):
        md += [f"| settling (s) at equal {title} | " + " | ".join(rows) + " | fastest |",
               "|---|" + "---|" * (len(rows) + 1)]
        for level, values in levels.items():
            win = verdict["winners"][f"front_settling@{key}{level}"]
            lone = verdict.get("no_contest", {}).get(f"front_settling@{key}{level}")
            cell = f"no contest ({_names(lone)} alone)" if lone else _names(win) + (" (tie)" if len(win) > 1 else "")
            md.append(f"| {level} {unit} | " + " | ".join(_num(values[r]) for r in rows) + f" | {cell} |")
        md.append("")
    lines = []
    for level, values in verdict["at_voltage"].items():
        win = verdict["winners"][f"front_settling@V{level}"]
        lone = verdict.get("no_contest", {}).get(f"front_settling@V{level}")
        if lone:
            lines.append(f"At {level} V peak only {_names(lone)} has a certified point: no contest, no win "
                         f"({lone[0]} {values[lone[0]]:.3g} s).")
        elif win:
            lines.append(f"At {level} V peak, {_names(win)} {'settle' if len(win) > 1 else 'settles'} fastest "
                         f"({', '.join(f'{r} {values[r]:.3g} s' for r in win)}"
                         + (f"; a tie within {t_s:g} s" if len(win) > 1 else "") + ").")
        else:
            lines.append(f"At {level} V peak no certified point reaches the level.")
    for name, label in (("dominance_at_voltage", "at equal peak voltage"), ("dominance_at_effort", "at equal effort")):
        dom = {a: b for a, b in verdict[name].items() if b}
        lines.append(f"Dominance {label} (faster by more than {t_s:g} s at every level both reach): "
                     + ("; ".join(f"{a} dominates {_names(b)}" for a, b in dom.items()) if dom else "none") + ".")
    for level, values in verdict["at_voltage_full_state"].items():
        ok = {r: v for r, v in values.items() if v is not None}
        if ok:
            fast = min(ok, key=ok.get)
            lines.append(f"Without the sensor-level gate (the full-state loop stable: what the gains alone give), at "
                         f"{level} V peak: " + "; ".join(f"{r} {v:.3g} s" for r, v in sorted(ok.items(),
                                                                                        key=lambda kv: kv[1]))
                         + f" (fastest {fast}).")
    none = [r for r, n in verdict["certified_points"].items() if n == 0]
    if none:
        lines.append(f"No certified point: {_names(none)} (they win no front criterion).")
    md += [f"- {line}" for line in lines] + [""]
    return md
