"""Sliding surfaces by name or from a TOML file, for ``--surface`` in every command.

``designed`` (pole placement, :meth:`SlidingMode.design`), ``paper`` (the printed Ca, Cb),
``robust`` (:meth:`SlidingMode.robust`, designed on the spot over a +-20 % box at the run's rate),
or a surface file as ``twip design --out`` writes it::

    C = [[6 numbers], [6 numbers]]     # sliding surface (2x6), sigma-units per state unit
    reaching_gain = 175.4              # sigma-units/s (the paper's rho), > 0
    boundary_layer = 0.498             # sigma-units (the paper's delta), > 0
    equivalent_control = "sampled"     # or "continuous" (eq. 19); default continuous
    rate = 1000.0                      # Hz, the rate a sampled design is for
    voltage_limit = 8.0                # V, optional: the run uses the smaller of it and the robot's
    robot = "nxtway-gs"                # the robot it was designed for (written by twip design)
    robot_hash = "3f0c..."             # sha256 of that robot's parameters (and the sampled rate)

Any other key is an error.  A file with ``robot_hash`` is refused on a robot whose parameters
(or, for a sampled design, rate) differ, naming both robots: a surface is designed for one
robot, and on another it may not hold (:func:`robot_hash`).  Files without it (hand-written,
or from earlier versions) are taken as they are.
"""

from __future__ import annotations

import hashlib
import math
import os
import tomllib
from pathlib import Path

import numpy as np

from . import checks
from .defaults import DEFAULT_BOUNDARY_LAYER, DEFAULT_REACHING_GAIN
from .errors import InputError
from .files import read_text, write_text

__all__ = ["load_surface", "write_surface", "robot_hash", "sampled_rate", "SURFACE_KEYS", "ROBUST_SPREAD"]


def robot_hash(robot, rate: float | None = None) -> str:
    """The first 16 hex digits of the SHA-256 of a robot's parameters (the generated vector
    ``p``'s order, each as ``repr(float)``) and of the design ``rate`` (Hz; None for a
    continuous design): equal exactly when a surface designed for one fits the other."""
    digest = hashlib.sha256()
    for key, value in robot.parameters.items():
        digest.update(f"{key}={float(value)!r}\n".encode())
    digest.update(f"rate={'continuous' if rate is None else repr(float(rate))}\n".encode())
    return digest.hexdigest()[:16]

SURFACE_KEYS = ("C", "reaching_gain", "boundary_layer", "equivalent_control", "rate", "voltage_limit",
                "robot", "robot_hash")
ROBUST_SPREAD = 0.2   # the box of `--surface robust`


def load_surface(spec: str, plant, rate: float = 1000.0, u_max: float | None = None):
    """The controller that ``--surface spec`` names, designed on ``plant`` (its linear model).

    Parameters
    ----------
    spec : str
        ``designed``, ``paper``, ``robust`` or a TOML file (see the module).
    plant : Plant
        Design model.
    rate : float
        The run's controller rate, Hz (``robust`` is designed for it; a sampled file must match it).
    u_max : float, optional
        Voltage limit, V (default: the file's, else the robot's).
    """
    from .controllers import SlidingMode

    if spec == "designed":
        return SlidingMode.design(plant)
    if spec == "paper":
        return SlidingMode.paper(plant)
    if spec == "robust":
        return SlidingMode.robust(plant, spread=ROBUST_SPREAD, rate=rate, voltage_limit=u_max)
    if not os.path.lexists(spec):
        raise InputError(f"--surface {spec!r} is neither 'designed', 'paper', 'robust' nor an "
                         "existing file")
    text = read_text(spec, "--surface")
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"surface file {spec}: not valid TOML: {err}") from None
    unknown = sorted(set(table) - set(SURFACE_KEYS))
    if unknown:
        raise InputError(f"surface file {spec}: unknown key {unknown[0]!r} (a typo?); known keys: "
                         f"{', '.join(SURFACE_KEYS)}")
    if "C" not in table:
        raise InputError(f"surface file {spec}: needs C = [[6 numbers], [6 numbers]] (2x6)")
    try:
        C = np.array(table["C"], dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"surface file {spec}: C must be 2 rows of 6 numbers") from None
    if any(isinstance(v, bool) for row in table["C"] if isinstance(row, list) for v in row):
        raise InputError(f"surface file {spec}: C must be 2 rows of 6 numbers (true/false are not numbers)")
    if C.shape != (2, 6):
        raise InputError(f"surface file {spec}: C must be 2x6, got shape {C.shape}")
    kind = table.get("equivalent_control", "continuous")
    if kind not in ("sampled", "continuous"):
        raise InputError(f"surface file {spec}: equivalent_control = {kind!r} must be 'sampled' or "
                         "'continuous'")
    file_rate = None
    if kind == "sampled":
        file_rate = table.get("rate")
        if not (isinstance(file_rate, (int, float)) and not isinstance(file_rate, bool)
                and math.isfinite(file_rate) and file_rate > 0):
            raise InputError(f"surface file {spec}: a sampled equivalent control needs rate = "
                             f"<Hz> > 0, got {file_rate!r}")
        if abs(file_rate - rate) > 1e-9 * rate:
            raise InputError(f"surface file {spec}: designed for {file_rate:g} Hz, but this run's "
                             f"controller rate is {rate:g} Hz; run twip design --rate {rate:g}")
    for key in ("reaching_gain", "boundary_layer", "voltage_limit"):
        value = table.get(key)
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
            raise InputError(f"surface file {spec}: {key} = {value!r} must be a number")
    _check_robot(spec, table, plant.robot, file_rate)
    # The smaller of the run's limit (the caller's, else the robot's) and the file's: a file may
    # lower the voltage, never raise it above what the robot's motors take.
    limit = plant.robot.voltage_limit if u_max is None else u_max
    if table.get("voltage_limit") is not None:
        file_limit = checks.voltage_limit(table["voltage_limit"], f"surface file {spec}: voltage_limit")
        limit = min(limit, file_limit)
    return SlidingMode(plant, C, table.get("reaching_gain", DEFAULT_REACHING_GAIN),
                       table.get("boundary_layer", DEFAULT_BOUNDARY_LAYER), limit,
                       name=f"smc-{Path(spec).stem}", rate=file_rate)


def sampled_rate(spec: str) -> float | None:
    """The rate (Hz) a sampled surface file is designed for; None for a name (``designed``,
    ``paper``, ``robust``), a continuous design, or a file :func:`load_surface` will refuse."""
    if spec in ("designed", "paper", "robust") or not os.path.isfile(spec):
        return None
    try:
        table = tomllib.loads(read_text(spec, "--surface"))
    except (InputError, tomllib.TOMLDecodeError):
        return None
    rate = table.get("rate")
    if table.get("equivalent_control") != "sampled" or not checks.is_real(rate):
        return None
    return float(rate)


def _check_robot(spec: str, table: dict, robot, rate: float | None) -> None:
    """Refuse a surface file designed for another robot (its ``robot_hash``)."""
    for key in ("robot", "robot_hash"):
        if key in table and not isinstance(table[key], str):
            raise InputError(f"surface file {spec}: {key} = {table[key]!r} must be a string")
    if "robot_hash" not in table:
        return
    mine = robot_hash(robot, rate)
    if table["robot_hash"] != mine:
        theirs = table.get("robot", "another robot")
        raise InputError(f"surface file {spec} was designed for robot {theirs!r} (hash "
                         f"{table['robot_hash']}), not for this run's robot {robot.name!r} (hash {mine}: "
                         "other parameters or rate); design one for it: twip design --robot ... --out FILE")


def write_surface(path: str | Path, ctrl, header: str = "") -> None:
    """Write ``ctrl`` (a :class:`SlidingMode`) as a surface file, atomically; ``header`` becomes
    comment lines on top."""
    path = Path(path)
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    rows = ", ".join("[" + ", ".join(repr(float(v)) for v in row) + "]" for row in ctrl.C)
    lines += [f"C = [{rows}]", f"reaching_gain = {float(ctrl.reaching_gain)!r}",
              f"boundary_layer = {float(ctrl.boundary_layer)!r}",
              f"equivalent_control = \"{'sampled' if ctrl.rate else 'continuous'}\""]
    if ctrl.rate:
        lines.append(f"rate = {float(ctrl.rate)!r}")
    if math.isfinite(ctrl.u_max):
        lines.append(f"voltage_limit = {float(ctrl.u_max)!r}")
    robot = ctrl.plant.robot
    lines += [f"robot = {_toml_string(robot.name)}", f"robot_hash = \"{robot_hash(robot, ctrl.rate)}\""]
    write_text(path, "\n".join(lines) + "\n", "surface file")


def _toml_string(text: str) -> str:
    """A TOML basic string (JSON's escaping is valid TOML for it)."""
    import json
    return json.dumps(str(text), ensure_ascii=True)
