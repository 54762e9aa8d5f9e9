"""What a robot file may contain, for people: ``twip robots --keys`` and ``twip robots --template``.

One source: the parameter table of the generated manifest (keys, units, allowed ranges, defaults
and default rules, from the derivation's symbol table) and, for the other keys, the robot file's
own keys (``_META`` in :mod:`twip_codegen.model.robot`).  The template is the default robot
(:data:`DEFAULT_ROBOT`) with every key commented; it loads back as that robot
(``tests/test_pip_user.py``).
"""

from __future__ import annotations

from .generated import parameter_specs

__all__ = ["DEFAULT_ROBOT", "keys_text", "template_text", "rule_text"]

DEFAULT_ROBOT = "nxtway-gs"      # the --robot default of every command

# The keys besides the parameters: (kind, what it is).
META_DOCS = {
    "name": ("string", "the robot's name in outputs (default: the file name)"),
    "description": ("string", "one line shown by twip robots"),
    "source": ("string", "where the values come from"),
    "voltage_limit": ("number, V", "symmetric motor voltage limit, > 0 (default: none); every law is designed for it"),
}


def rule_text(spec: dict) -> str:
    """A default rule as a formula of the other keys, e.g. ``0.5 wheel_inertia``."""
    terms = []
    for coefficient, powers in spec["default_rule"]:
        factors = " ".join(k if p == 1 else f"{k}^{p}" for k, p in powers.items())
        terms.append(f"{coefficient:.6g} {factors}")
    return " + ".join(terms)


def _default(spec: dict) -> str:
    if spec.get("default_rule"):
        return f"rule: {rule_text(spec)}, {spec['rule_doc']}"
    if spec["default"] is not None:
        return f"default {spec['default']:g}"
    return "required"


def keys_text() -> str:
    """Every robot file key: unit, allowed range, default (or default rule), meaning."""
    specs = parameter_specs()
    width = max(len(s["key"]) for s in specs)
    lines = ["Robot file (TOML, one flat table): the parameters, SI units", ""]
    for s in specs:
        lines.append(f"{s['key']:<{width}}  {s['unit']:<9} {s['minimum']:g} to {s['maximum']:g}"
                     f"{' (> 0)' if s['constraint'] == 'positive' else ''}; {_default(s)}")
        lines.append(f"{'':<{width}}  {s['description']}")
    lines += ["", "Other keys:"]
    for key, (kind, doc) in META_DOCS.items():
        lines.append(f"{key:<{width}}  {kind}: {doc}")
    lines += [f"{'[sensors]':<{width}}  optional table of the sensor model (twip simulate --sensors robot)",
              "", "A commented file of the default robot: twip robots --template > my.toml; "
              "then --robot my.toml"]
    return "\n".join(lines) + "\n"


def _toml_value(value) -> str:
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(float(value))


def template_text(robot_name: str = DEFAULT_ROBOT) -> str:
    """A commented robot file with the values of ``robot_name`` (a preset): it loads back with the
    preset's parameters and voltage limit, named after the file it is saved as."""
    import math

    from .robot import load_robot
    robot = load_robot(robot_name)
    lines = [f"# A robot file for twip-codegen: the {robot.name} preset, every key commented.",
             "# Edit the values, then: twip simulate --robot this-file.toml (twip robots --keys lists the keys).",
             "# SI units; each value must lie in the range shown.", ""]
    # A robot of the user's own: its name is the file's (not the preset's), its source the preset.
    meta = {"name": None, "description": f"a robot of my own, from the values of the {robot.name} preset",
            "source": f"the {robot.name} preset of twip-codegen: {robot.source}", "voltage_limit": robot.voltage_limit}
    for key, value in meta.items():
        if key == "name":
            lines.append(f'# name = "my-robot"   # {META_DOCS[key][1]}')
            continue
        if key == "voltage_limit" and not math.isfinite(value):
            lines.append(f"# voltage_limit = 8.0   # {META_DOCS[key][1]}")
            continue
        lines.append(f"{key} = {_toml_value(value)}   # {META_DOCS[key][1]}")
    lines.append("")
    for s in parameter_specs():
        comment = (f"{s['unit']}, {s['description']}; {s['minimum']:g} to {s['maximum']:g}; "
                   f"{_default(s)}")
        entry = f"{s['key']} = {_toml_value(robot.parameters[s['key']])}"
        if s["key"] in robot.from_rule:          # the preset leaves it to its rule: so does the file
            lines.append(f"# {entry}   # {comment}")
        else:
            lines.append(f"{entry}   # {comment}")
    return "\n".join(lines) + "\n"
