"""The Markdown tables of ``report.md`` beside Table II (:mod:`~twip_codegen.studies.table_ii`):
Table II's companion, the disturbance margins, the input offsets and the push, the parameter box,
the control rates and the driving scenario's section.
"""

from __future__ import annotations

import math

from ..core.defaults import NEVER
from ..sim.driving import driving_table
from .table_ii import QUANTITIES, _fmt, nonlinear_runs


def _cell(row: dict, key: str, fmt: str = "{:.3g}") -> str:
    if row["fell"]:
        return "diverges" if row.get("diverged") else "falls"
    if key.endswith("_settling_time") and row[key] == math.inf:     # a settling that never came
        return NEVER
    return _fmt_num(row[key], fmt)


def _fmt_num(value, fmt: str = "{:.3g}") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "inf"
    return fmt.format(value)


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
        if data.get("unstable"):
            lines.append(f"| {name} | " + " | ".join("unstable" for _ in MARGINS) + " |")
            continue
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
