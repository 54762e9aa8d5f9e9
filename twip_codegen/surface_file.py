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
    voltage_limit = 8.0                # V, optional (default: the robot's)

Any other key is an error.  This module reads and writes the files only (it imports no
controller): :func:`twip_codegen.controllers.smc.load_surface` builds the controller a name or a
file stands for.
"""

from __future__ import annotations

import math
import os
import tomllib
from pathlib import Path

import numpy as np

from .defaults import DEFAULT_BOUNDARY_LAYER, DEFAULT_RATE, DEFAULT_REACHING_GAIN, DEFAULT_SPREAD
from .errors import InputError

__all__ = ["read_surface", "write_surface", "SURFACE_KEYS", "ROBUST_SPREAD"]

SURFACE_KEYS = ("C", "reaching_gain", "boundary_layer", "equivalent_control", "rate", "voltage_limit")
ROBUST_SPREAD = DEFAULT_SPREAD   # the box of `--surface robust` (one source: defaults.py)


def read_surface(spec: str, rate: float = DEFAULT_RATE) -> dict:
    """The checked contents of the surface file ``spec``.

    Parameters
    ----------
    spec : str
        Path of a TOML file (see the module).
    rate : float
        The run's controller rate, Hz (a sampled file must match it).

    Returns
    -------
    dict
        ``C`` (2, 6), ``reaching_gain``, ``boundary_layer``, ``voltage_limit`` (or None), ``rate``
        (Hz for a sampled equivalent control, None for the continuous one) and ``name``.
    """
    try:
        with open(spec, "rb") as fh:
            table = tomllib.load(fh)
    except (FileNotFoundError, IsADirectoryError):
        raise InputError(f"--surface {spec!r} is neither 'robust', 'designed', 'paper' nor an "
                         "existing file") from None
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"surface file {spec}: not valid TOML: {err}") from None
    except UnicodeDecodeError:
        raise InputError(f"--surface {spec}: not a text (UTF-8) TOML file") from None
    except OSError as err:
        raise InputError(f"--surface {spec}: cannot be read: {err.strerror}") from None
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
    return {"C": C, "reaching_gain": table.get("reaching_gain", DEFAULT_REACHING_GAIN),
            "boundary_layer": table.get("boundary_layer", DEFAULT_BOUNDARY_LAYER),
            "voltage_limit": table.get("voltage_limit"), "rate": file_rate,
            "name": f"smc-{Path(spec).stem}"}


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
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    os.replace(tmp, path)
