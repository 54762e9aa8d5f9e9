"""The identified robot as files the rest of the toolkit takes.

- the robot file (:func:`robot_text`): the base's keys with the identified values, each estimate's
  relative standard deviation and the logs it came from in comments; ``twip design --robot``,
  ``simulate``, ``export`` load it as any robot file;
- the uncertainty (:func:`distribution_text`): a ``--distribution`` file of ``twip design`` and
  ``twip robustness`` (:mod:`twip_codegen.control.distributions`), ``[key] sigma = s`` with ``s``
  each estimate's relative standard deviation from the Fisher information, so that the parameter
  box of the robust design and the robustness study's robots come from what the logs say.  The
  parameters the logs could not separate are not in it: they keep the commands' ``--spread``.
"""

from __future__ import annotations

import math

from ..model.generated import parameter_specs

__all__ = ["robot_text", "distribution_text", "MIN_SIGMA"]

#: The least relative sigma written: a Fisher standard deviation assumes the model is exact; below
#: 0.5 % the box would be narrower than the model's own error (rigid body, viscous friction).
MIN_SIGMA = 0.005


def _number(value: float) -> str:
    return repr(float(value))


def robot_text(result, name: str, distribution_path: str | None = None) -> str:
    """The identified robot file (TOML) of an :class:`~twip_codegen.identify.pipeline.Identification`."""
    robot, base = result.robot, result.base
    lines = [f"# {name}: identified by twip identify from the balancer log(s) "
             f"{', '.join(result.logs)}, base robot {base.name}.",
             "# Multiple shooting, IPOPT; standard deviations from the Fisher information (docs/identify.md).",
             "# The logs could not separate the parameters marked 'base': they keep the base's values."]
    for direction in result.null_directions:
        mix = ", ".join(f"{k} {v:+.2f}" for k, v in direction.items())
        lines.append(f"# not separable (a direction the data do not see, log factors): {mix}")
    for pair in result.trade_offs:
        lines.append(f"# trade off: {pair['pair'][0]} and {pair['pair'][1]}, correlation {pair['correlation']:+.3f}")
    if distribution_path:
        lines.append(f"# uncertainty as a parameter box: --distribution {distribution_path}")
    lines += ["", f'name = "{name}"',
              f'description = "identified from {len(result.logs)} log(s) of its balancer, base {base.name}"',
              f'source = "twip identify: {", ".join(result.logs)}"']
    if math.isfinite(robot.voltage_limit):
        lines.append(f"voltage_limit = {_number(robot.voltage_limit)}")
    lines.append("")
    specs = {s["key"]: s for s in parameter_specs()}
    for key, value in robot.parameters.items():
        unit = specs[key]["unit"]
        if key in result.free:
            note = (f"{unit}, identified: {result.factors[key]:.4g} x base, relative std "
                    f"{result.relative_std[key]:.2%}")
        elif key in result.adjusted:
            note = (f"{unit}, moved from the base's {result.adjusted[key][0]:.6g} into the triangle inequality "
                    "of the identified inertias (planar logs do not see it)")
        elif key in base.from_rule:
            lines.append(f"# {key} = {_number(value)}   # {unit}, the default rule (as the base)")
            continue
        else:
            note = f"{unit}, base" + ("" if key in result.fixed else " (not estimated)")
        lines.append(f"{key} = {_number(value)}   # {note}")
    return "\n".join(lines) + "\n"


def distribution_text(result) -> str:
    """The ``--distribution`` file: ``[key] sigma = s`` per identified parameter (see the module)."""
    lines = ["# The identified parameters' relative standard deviations (Fisher information), for",
             "# twip design --distribution and twip robustness --distribution; the others keep --spread.", ""]
    for key in result.free:
        sigma = max(result.relative_std[key], MIN_SIGMA)
        if 3 * sigma >= 1:           # a box of +-3 sigma must stay inside (0, 2) x the value
            lines.append(f"# {key}: relative std {result.relative_std[key]:.3g} is too wide for a box; "
                         "it keeps --spread")
            continue
        lines += [f"[{key}]", f"sigma = {sigma:.6g}", ""]
    return "\n".join(lines)
