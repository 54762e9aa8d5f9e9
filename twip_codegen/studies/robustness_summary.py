"""A robustness study's summary (:func:`summarize`, per controller), its Markdown table and its
figures (what ``twip robustness --out`` writes besides the JSON: :data:`ROBUSTNESS_FILES`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..core.extras import require
from .robustness_setup import CONTROLLERS, Study

__all__ = ["ROBUSTNESS_FILES", "summarize", "summary_table", "histograms"]

# What `twip robustness --out` writes (a folder holding only these is an earlier study).
ROBUSTNESS_FILES = ("robustness.json", "robustness.md", "fractions.png", "settling_time.png", "peak_tilt.png")


def summarize(results: list[dict], study: Study) -> dict:
    """Per controller: fractions up and settled, and the distributions' quantiles."""
    out = {}
    for name in _names(results):
        rows = [r[name] for r in results]
        up = [not r["fell"] for r in rows]
        settled = [r["angle_settling_time"] for r in rows if r["settled"]]
        tilt = [r["peak_tilt"] for r in rows]

        def q(values, p):
            return float(np.quantile(values, p)) if values else None

        out[name] = {
            "stay_up": float(np.mean(up)),
            "diverged": float(np.mean([r.get("diverged", False) for r in rows])),
            "settle_within": float(np.mean([r["settled"] for r in rows])),
            "angle_settling_time_median": q(settled, 0.5), "angle_settling_time_p90": q(settled, 0.9),
            "peak_tilt_median": q(tilt, 0.5), "peak_tilt_max": float(np.max(tilt)),
            "control_effort_median": q([r["control_effort"] for r in rows], 0.5),
            "chattering_sign_changes_per_s_median": q([r["chattering_sign_changes_per_s"] for r in rows], 0.5),
            "chattering_rms_above_cutoff_median": q([r["chattering_rms_above_cutoff"] for r in rows], 0.5),
        }
    return out


def _names(results: list[dict]) -> list[str]:
    """The controllers of a study's outcomes, in table order."""
    return [k for k in results[0] if k not in ("sample", "factors", "sensor_errors")] if results else list(CONTROLLERS)


def summary_table(data: dict) -> str:
    """The summary as a Markdown table."""
    s = data["study"]
    head = (f"{len(data['samples'])} robots around {data['robot']} (spread +-{s['spread']:.0%}), seed {s['seed']}, "
            f"designed SMC reaching gain {s['smc_reaching_gain']:g}, boundary layer {s['smc_boundary_layer']:g}, "
            f"{s['rate']:g} Hz control, {s['voltage_limit']:g} V limit, plant {s.get('model', 'physics')}, "
            f"push {s['push'][0]:g} N at {s['push'][1]:g} s "
            f"for {s['push'][2]:g} s, settle within {s['settle_within']:g} s\n")

    def f(v, fmt="{:.3g}"):
        return "-" if v is None else fmt.format(v)

    lines = [head, "| controller | stay up | diverged | settle | angle settling median (s) | p90 (s) "
             "| peak tilt median (rad) "
             "| max (rad) | effort median (V^2 s) | du reversals median (1/s) | u rms > 50 Hz median (V) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, m in data["summary"].items():
        lines.append(f"| {name} | {m['stay_up']:.1%} | {m.get('diverged', 0.0):.1%} | {m['settle_within']:.1%} "
                     f"| {f(m['angle_settling_time_median'])} "
                     f"| {f(m['angle_settling_time_p90'])} | {f(m['peak_tilt_median'])} | {f(m['peak_tilt_max'])} "
                     f"| {f(m['control_effort_median'])} | {f(m['chattering_sign_changes_per_s_median'])} "
                     f"| {f(m['chattering_rms_above_cutoff_median'])} |")
    return "\n".join(lines)


def histograms(data: dict, out: Path) -> list[str]:
    """PNG figures: stay-up and settled fractions per controller (``fractions.png``), and
    histograms of the angle settling time and of the peak tilt."""
    Figure = require("matplotlib.figure", "the robustness histograms").Figure
    names = list(data["summary"])
    fig = Figure(figsize=(7, 4), layout="constrained")
    ax = fig.subplots()
    xs = np.arange(len(names))
    ax.bar(xs - 0.27, [data["summary"][n]["stay_up"] for n in names], 0.27, label="stay up")
    ax.bar(xs, [data["summary"][n]["settle_within"] for n in names], 0.27, label="settled")
    ax.bar(xs + 0.27, [data["summary"][n].get("diverged", 0.0) for n in names], 0.27,
           label="diverged (numeric)")
    ax.set_xticks(xs, names, rotation=20, fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("fraction of robots")
    ax.set_title(f"{len(data['samples'])} robots around {data['robot']}")
    ax.legend(fontsize=8)
    fig.savefig(out / "fractions.png", dpi=110)
    files = ["fractions.png"]
    for key, label, name, what in (("angle_settling_time", "angle settling time (s)", "settling_time.png",
                                    "robots whose angle settles"),
                                   ("peak_tilt", "peak |theta_p| (rad)", "peak_tilt.png", "robots up")):
        fig = Figure(figsize=(7, 4), layout="constrained")
        ax = fig.subplots()
        for ctrl in data["summary"]:
            values = [r[ctrl][key] for r in data["samples"]
                      if math.isfinite(r[ctrl][key]) and not r[ctrl]["fell"]]
            if values:
                ax.hist(values, bins=30, alpha=0.5, label=f"{ctrl} ({len(values)} {what})")
        ax.set_xlabel(label)
        ax.set_ylabel("robots")
        ax.set_title(f"{label}, robots that stayed up")
        ax.legend(fontsize=8)
        fig.savefig(out / name, dpi=110)
        files.append(name)
    return files
