"""Robot parameter files (TOML, one flat table), validation and presets.

Keys, units and allowed values come from the generated manifest (``derive/symbols.py``).
Optional keys besides the parameters: ``name``, ``description``, ``source``, ``voltage_limit`` (V).
A parameter with a default rule in the manifest (``body_roll_inertia``, ``wheel_diametral_inertia``:
the 3-D model's inertias) may be left out: its value then follows the rule from the other
parameters, and :attr:`Robot.from_rule` names it.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

from ..core import checks
from ..core.checks import is_real
from ..core.errors import RobotError
from ..core.files import read_text
from .generated import parameter_specs

if TYPE_CHECKING:                 # numpy is imported on use: `twip robots` starts without it
    import numpy as np

__all__ = ["Robot", "load_robot", "presets", "PRESET_DIR"]

PRESET_DIR = Path(__file__).resolve().parent / "robots"
_META = {"name": str, "description": str, "source": str, "voltage_limit": float}


@dataclass(frozen=True)
class Robot:
    """A validated robot.

    Attributes
    ----------
    name : str
    parameters : dict
        Every parameter key of the manifest -> value in SI units.
    voltage_limit : float
        Symmetric motor voltage limit in V (``inf`` when none is given).
    description, source : str
    from_rule : tuple of str
        The parameters the robot file left out that took their manifest default rule.
    """

    name: str
    parameters: dict
    voltage_limit: float = math.inf
    description: str = ""
    source: str = ""
    path: str = field(default="", compare=False)
    from_rule: tuple = field(default=(), compare=False)
    sensors: dict | None = field(default=None, compare=False)   # the file's [sensors] table (sim/sensor_model.py)

    def vector(self) -> np.ndarray:
        """Parameters as the generated functions' vector ``p``, shape (n_parameters,)."""
        import numpy as np
        return np.array([self.parameters[s["key"]] for s in parameter_specs()], dtype=float)

    def scaled(self, factors: dict) -> "Robot":
        """A copy with some parameters multiplied by factors, validated again."""
        params = dict(self.parameters)
        for key, factor in factors.items():
            if key not in params:
                raise RobotError(f"unknown parameter {key!r}; known: {', '.join(params)}")
            params[key] = params[key] * checks.real(factor, f"factor of {key}")
        return replace(self, parameters=validate_parameters(params, self.name))

    def rule_note(self) -> str:
        """``""`` or one line naming the parameters taken from their default rule."""
        if not self.from_rule:
            return ""
        specs = {s["key"]: s for s in parameter_specs()}
        return "; ".join(f"{key} = {self.parameters[key]:.5g} {specs[key]['unit']} by the default rule "
                         f"({specs[key]['rule_doc']})" for key in self.from_rule)


def presets() -> dict[str, Path]:
    """Preset name -> TOML file shipped with the package."""
    return {p.stem: p for p in sorted(PRESET_DIR.glob("*.toml"))}


def _allowed(spec) -> str:
    return f"{spec['minimum']:g} to {spec['maximum']:g} {spec['unit']}"


def rule_value(spec: dict, values: dict) -> float:
    """A parameter's default rule (manifest ``default_rule``: a sum of monomials) at ``values``."""
    return float(sum(coefficient * math.prod(values[key] ** power for key, power in powers.items())
                     for coefficient, powers in spec["default_rule"]))


def rule_keys() -> tuple:
    """The parameter keys that have a default rule (the 3-D model's inertias)."""
    return tuple(s["key"] for s in parameter_specs() if s.get("default_rule"))


def rule_defaulted(values: dict) -> tuple:
    """The keys with a default rule that ``values`` (a robot table) leaves out."""
    return tuple(s["key"] for s in parameter_specs() if s.get("default_rule") and s["key"] not in values)


def validate_parameters(values: dict, where: str) -> dict:
    """Check a parameter table; returns it complete (defaults filled in), as floats.

    Raises
    ------
    RobotError
        On a missing or unknown key, a non-number (booleans are not numbers), a non-finite value
        or one outside the parameter's physically meaningful range (``minimum`` to ``maximum``
        in the manifest, from ``derive/symbols.py``); the message names the key, the value, the
        unit and what is allowed.
    """
    specs = {s["key"]: s for s in parameter_specs()}
    unknown = sorted(set(values) - set(specs))
    if unknown:
        raise RobotError(f"{where}: unknown key {unknown[0]!r} (a typo?); known parameter keys: "
                         f"{', '.join(specs)}, and {', '.join(_META)}")
    out = {}
    # Parameters with a default rule last: the rule reads the others.
    for key, spec in sorted(specs.items(), key=lambda item: bool(item[1].get("default_rule"))):
        unit = spec["unit"]
        if key not in values and spec.get("default_rule"):
            value = rule_value(spec, out)
            if not (math.isfinite(value) and spec["minimum"] <= value <= spec["maximum"]):
                raise RobotError(f"{where}: {key} is missing and its default rule "
                                 f"({spec['rule_doc']}) gives {value:g} {unit}, outside the range "
                                 f"allowed: {_allowed(spec)}; give {key} in the robot file")
            out[key] = value
            continue
        if key not in values:
            if spec["default"] is None:
                raise RobotError(f"{where}: missing key {key!r} ({spec['description']}, "
                                 f"allowed: {_allowed(spec)})")
            out[key] = float(spec["default"])
            continue
        value = values[key]
        if not is_real(value):
            raise RobotError(f"{where}: {key} = {value!r} is not a number (allowed: {_allowed(spec)})")
        try:
            value = float(value)
        except OverflowError:
            value = math.inf
        if not math.isfinite(value):
            raise RobotError(f"{where}: {key} = {value} {unit} is not finite (allowed: {_allowed(spec)})")
        if spec["constraint"] == "positive" and value <= 0:
            raise RobotError(f"{where}: {key} = {value:g} {unit} must be > 0 ({spec['description']}; "
                             f"allowed: {_allowed(spec)})")
        if spec["constraint"] == "nonnegative" and value < 0:
            raise RobotError(f"{where}: {key} = {value:g} {unit} must be >= 0 ({spec['description']}; "
                             f"allowed: {_allowed(spec)})")
        if not spec["minimum"] <= value <= spec["maximum"]:
            raise RobotError(f"{where}: {key} = {value:g} {unit} is outside the physically meaningful "
                             f"range of the {spec['description']} (allowed: {_allowed(spec)})")
        out[key] = value
    return {key: out[key] for key in specs}


# Principal moments of inertia of one rigid body obey the triangle inequality (each is at most
# the sum of the other two: I_x + I_y - I_z = 2 * integral of z^2 dm >= 0).  The chassis'
# three, and a wheel's axial and diametral ones (I_axial <= 2 I_diametral, a disc's equality).
INERTIA_TRIANGLES = (("body_pitch_inertia", "body_yaw_inertia", "body_roll_inertia"),
                     ("wheel_inertia", "wheel_diametral_inertia", "wheel_diametral_inertia"))


def inertias_consistent(params: dict) -> bool:
    """True if every set of :data:`INERTIA_TRIANGLES` obeys the triangle inequality."""
    try:
        check_inertias(params, "")
    except RobotError:
        return False
    return True


def check_inertias(params: dict, where: str, given=None) -> None:
    """Refuse moments of inertia no rigid body has (:data:`INERTIA_TRIANGLES`).

    Only sets whose keys are all in ``given`` (the robot file's keys; default: all) are
    checked: a value taken from its default rule is a guess the file did not make.

    Raises
    ------
    RobotError
        Naming the keys, their values and the inequality.
    """
    given = set(params) if given is None else set(given)
    for keys in INERTIA_TRIANGLES:
        if not set(keys) <= given:
            continue
        values = [params[k] for k in keys]
        for i, key in enumerate(keys):
            others = [values[j] for j in range(3) if j != i]
            if values[i] > sum(others) * (1 + 1e-9):
                other_keys = [keys[j] for j in range(3) if j != i]
                shown = (f"{other_keys[0]} + {other_keys[1]}" if other_keys[0] != other_keys[1]
                         else f"2 {other_keys[0]}")
                raise RobotError(f"{where}: {key} = {values[i]:g} kg m^2 is more than {shown} = "
                                 f"{sum(others):g} kg m^2: no rigid body has these principal moments "
                                 "of inertia (each must be at most the sum of the other two)")


def robot_from_table(table: dict, where: str, path: str = "") -> Robot:
    """Validate a parsed TOML table and build a :class:`Robot`."""
    meta = {k: table[k] for k in _META if k in table}
    params = {k: v for k, v in table.items() if k not in _META and k != "sensors"}
    for key, kind in _META.items():
        if key in meta and not (is_real(meta[key]) if kind is float else isinstance(meta[key], str)):
            raise RobotError(f"{where}: {key} = {meta[key]!r} must be a "
                             f"{'number (V)' if kind is float else 'string'}")
    limit = float(meta.get("voltage_limit", math.inf))
    if not limit > 0:
        raise RobotError(f"{where}: voltage_limit = {limit:g} V must be > 0 (leave it out for no limit)")
    parameters = validate_parameters(params, where)
    check_inertias(parameters, where, given=params)
    return Robot(name=str(meta.get("name", Path(path).stem if path else "robot")),
                 parameters=parameters, voltage_limit=limit,
                 description=str(meta.get("description", "")), source=str(meta.get("source", "")),
                 path=path, from_rule=rule_defaulted(params), sensors=table.get("sensors"))


def load_robot(name_or_path: str | Path | Robot) -> Robot:
    """Load a preset by name (see :func:`presets`) or a TOML file by path; a :class:`Robot` is
    returned as it is (so that every request's ``robot`` may be a name, a file or a Robot).

    Raises
    ------
    RobotError
        Unknown preset, unreadable file, not TOML, or invalid parameters.
    """
    if isinstance(name_or_path, Robot):
        return name_or_path
    text = str(name_or_path)
    known = presets()
    if text in known:
        path = known[text]
    else:
        path = Path(text)
        if not path.exists():
            raise RobotError(f"robot {text!r} is neither a preset ({', '.join(known)}) nor a file")
    source = read_text(path, "robot file", RobotError)   # a folder, unreadable or binary: one line
    try:
        table = tomllib.loads(source)
    except tomllib.TOMLDecodeError as err:
        raise RobotError(f"{path}: not a valid TOML file: {err}") from None
    return robot_from_table(table, str(path), str(path))
