"""Sliding surfaces by name or from a TOML file, for ``--surface`` in every command.

``designed`` (pole placement, :meth:`SlidingMode.design`), ``paper`` (the printed Ca, Cb),
``robust`` (:meth:`SlidingMode.robust`, designed on the spot over a +-20 % box at the run's rate),
or a surface file as ``twip design --out`` writes it::

    C = [[6 numbers], [6 numbers]]     # sliding surface (2x6), sigma-units per state unit
    reaching_gain = 175.4              # sigma-units/s (the paper's rho), > 0
    boundary_layer = 0.498             # sigma-units (the paper's delta), > 0
    equivalent_control = "sampled"     # or "continuous" (eq. 19); default continuous
    rate = 1000.0                      # Hz, the rate a sampled design is for
    voltage_limit = 8.0                # V, optional (default: the robot's)

Any other key is an error.
"""

from __future__ import annotations

import math
import os
import tomllib
from pathlib import Path

import numpy as np

from .defaults import DEFAULT_BOUNDARY_LAYER, DEFAULT_REACHING_GAIN
from .errors import InputError
from .files import read_text, write_text

__all__ = ["load_surface", "write_surface", "SURFACE_KEYS", "ROBUST_SPREAD"]

SURFACE_KEYS = ("C", "reaching_gain", "boundary_layer", "equivalent_control", "rate", "voltage_limit")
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
    return SlidingMode(plant, C, table.get("reaching_gain", DEFAULT_REACHING_GAIN),
                       table.get("boundary_layer", DEFAULT_BOUNDARY_LAYER),
                       u_max if u_max is not None else table.get("voltage_limit"),
                       name=f"smc-{Path(spec).stem}", rate=file_rate)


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
    write_text(path, "\n".join(lines) + "\n", "surface file")
