"""What every command prints the same way: which file it wrote (the JSON itself comes from each
outcome's ``to_json()``, strict through :mod:`twip_codegen.core.jsonio`), and a named value as a
terminal line: rounded to 4 significant digits, with its unit, in aligned columns."""

from __future__ import annotations

import math
import sys

from ..core.defaults import NEVER

__all__ = ["wrote", "quantity", "value_lines", "METRIC_UNITS"]

#: the unit of each metric of :func:`twip_codegen.sim.metrics.response_metrics` and of the
#: simulate summary's extra lines
METRIC_UNITS = {
    "position_settling_time": "s", "position_peak": "m", "position_peak_time": "s",
    "speed_settling_time": "s", "speed_peak": "m/s", "speed_peak_time": "s",
    "angle_settling_time": "s", "angle_peak": "rad", "angle_peak_time": "s",
    "max_voltage": "V", "control_effort": "V^2 s", "chattering_sign_changes_per_s": "1/s",
    "chattering_rms_above_cutoff": "V", "peak_lean": "rad", "after": "s", "peak_lean_after": "rad",
    "peak_voltage": "V",
    "speed_error_max": "m/s", "yaw_rate_error_max": "rad/s", "speed_error_rms": "m/s", "yaw_rate_error_rms": "rad/s",
}


def wrote(args, text: str) -> None:
    """Say which file a command wrote: on stdout, or on stderr with --json (stdout is the JSON)."""
    print(f"wrote {text}", file=sys.stderr if getattr(args, "json", False) else sys.stdout)


def quantity(value, unit: str = "") -> str:
    """``0.018429823973887004, "m"`` -> ``0.01843 m``; booleans and text as they are; ``inf`` as
    :data:`~twip_codegen.core.defaults.NEVER` for a time (a settling time that never came), ``-`` for None."""
    if value is None:
        return "-"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return str(value)
    if math.isinf(value) and unit == "s":
        return NEVER
    text = f"{value:.4g}"
    return f"{text} {unit}" if unit else text


def value_lines(values: dict, units: dict | None = None, indent: str = "  ") -> list[str]:
    """One aligned line per named value: the names padded to the longest, then the rounded value
    and its unit (``units`` or :data:`METRIC_UNITS`)."""
    units = METRIC_UNITS if units is None else units
    width = max((len(k) for k in values), default=0)
    return [f"{indent}{key:<{width}}  {quantity(value, units.get(key, ''))}" for key, value in values.items()]
