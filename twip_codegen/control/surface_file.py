"""Sliding surfaces by name or from a TOML file, for ``--surface`` in every command.

``robust`` (the default, :meth:`SlidingMode.robust`, designed on the spot over a
+-``defaults.DEFAULT_SPREAD`` box at the run's rate), ``designed`` (pole placement,
:meth:`SlidingMode.design`), ``paper`` (the printed Ca, Cb), or a surface file as
``twip design --out`` writes it::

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

This module reads and writes the files only (it imports no controller):
:func:`twip_codegen.control.smc.load_surface` builds the controller a name or a file stands for.
"""

from __future__ import annotations

import hashlib
import math
import os
import tomllib
from pathlib import Path

import numpy as np

from ..core import checks
from ..core.defaults import DEFAULT_BOUNDARY_LAYER, DEFAULT_RATE, DEFAULT_REACHING_GAIN, DEFAULT_SPREAD
from ..core.errors import InputError
from ..core.files import read_text, write_text

__all__ = ["read_surface", "write_surface", "robot_hash", "sampled_rate", "SURFACE_KEYS", "ROBUST_SPREAD"]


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
ROBUST_SPREAD = DEFAULT_SPREAD   # the box of `--surface robust` (one source: defaults.py)


def read_surface(spec: str, rate: float = DEFAULT_RATE, robot=None, u_max: float | None = None) -> dict:
    """The checked contents of the surface file ``spec``.

    Parameters
    ----------
    spec : str
        Path of a TOML file (see the module).
    rate : float
        The run's controller rate, Hz (a sampled file must match it).
    robot : Robot, optional
        The run's robot: a file with ``robot_hash`` must have been designed for it.
    u_max : float, optional
        The run's voltage limit, V (default: the robot's).

    Returns
    -------
    dict
        ``C`` (2, 6), ``reaching_gain``, ``boundary_layer``, ``voltage_limit`` (the smaller of the
        run's and the file's; None when neither is known), ``rate`` (Hz for a sampled equivalent
        control, None for the continuous one) and ``name``.
    """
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
    if robot is not None:
        _check_robot(spec, table, robot, file_rate)
    # The smaller of the run's limit (the caller's, else the robot's) and the file's: a file may
    # lower the voltage, never raise it above what the robot's motors take.
    limit = u_max if u_max is not None else (robot.voltage_limit if robot is not None else None)
    if table.get("voltage_limit") is not None:
        file_limit = checks.voltage_limit(table["voltage_limit"], f"surface file {spec}: voltage_limit")
        limit = file_limit if limit is None else min(limit, file_limit)
    return {"C": C, "reaching_gain": table.get("reaching_gain", DEFAULT_REACHING_GAIN),
            "boundary_layer": table.get("boundary_layer", DEFAULT_BOUNDARY_LAYER),
            "voltage_limit": limit, "rate": file_rate, "name": f"smc-{Path(spec).stem}"}


def sampled_rate(spec: str) -> float | None:
    """The rate (Hz) a sampled surface file is designed for; None for a name (``designed``,
    ``paper``, ``robust``), a continuous design, or a file :func:`read_surface` will refuse."""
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
