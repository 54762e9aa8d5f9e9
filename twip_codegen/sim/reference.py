"""Speed and turn-rate commands as controller references: ``x_ref`` and the feed-forward ``u_ff``.

Every generated law has a reference input (``twip_control_ref``): it acts on the error
``e = x - x_ref`` and returns ``u = sat(u_ff + law(e))``.  This module turns a forward-speed
command ``v_ref(t)`` [m/s] and a yaw-rate command ``w_ref(t)`` [rad/s] into the reference of each
control period, by two stated rules:

* **Steady state of the linear model** (eq. 14, the planar design model ``physics-linear``).  For
  constant commands the reference state in eq. (13)'s order is
  ``x_ref = [Xr_ref, v_ref, theta_ss, 0, delta_ref, w_ref]``; rows 2, 4 and 6 of
  ``A x_ref + B u_ff = d/dt x_ref`` (the accelerations, which are zero) are three linear equations
  in ``(theta_ss, u_ff_L, u_ff_R)``: friction and back-EMF need a steady voltage, and the voltage's
  reaction torque on the chassis a steady lean.  Their solution is linear in ``(v_ref, w_ref)``:
  :func:`reference_gain` gives the 3x2 matrix ``G`` with ``[theta_ss, u_ff_L, u_ff_R] = G [v, w]``.
  On the linear model the error then obeys the regulator's own closed loop exactly.  Commands that
  change in time use the same ``G`` on the instantaneous values (quasi-static: the acceleration's
  feed-forward is left to the feedback).
* **Integrals by the controller's period.**  ``Xr_ref`` and ``delta_ref`` integrate ``v_ref`` and
  ``w_ref`` with the commands held over each control period (zero-order hold, as the voltages):
  ``Xr_ref[k] = dt * sum_{j<k} v_ref[j]``, starting at 0 (zero commands regulate to the origin,
  as without a reference).

Commands are a constant, a function of ``t`` [s], an array per sample (``n_steps + 1`` values, or
``n_steps``: the last value is held), or a schedule (:func:`load_schedule`: TOML or CSV of time,
v, w, **linear between points**, a step as two rows at the same time, held after the last point).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError
from ..core.files import read_text

__all__ = ["reference_gain", "command_samples", "reference_arrays", "Schedule", "load_schedule",
           "combine_commands",
           "REFERENCE_WIDTH"]

REFERENCE_WIDTH = 8            # x_ref[6], u_ff[2]: one row of twip_rt_simulation.reference
_ACCEL_ROWS = (1, 3, 5)        # Xr_ddot, theta_p_ddot, delta_ddot in eq. (13)'s order


def reference_gain(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """The steady-state reference gain ``G`` (3, 2): ``[theta_ss, u_ff_L, u_ff_R] = G [v, w]``.

    Parameters
    ----------
    A, B : ndarray (6, 6), (6, 2)
        The linear model (14) about upright (the planar design model).

    Solves rows 2, 4, 6 of ``A x_ref + B u_ff = 0`` for ``x_ref = [0, v, theta_ss, 0, 0, w]``
    (position and heading do not enter the accelerations).
    """
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    rows = list(_ACCEL_ROWS)
    unknowns = np.column_stack([A[rows, 2], B[rows, :]])           # theta_ss, u_L, u_R
    commands = A[np.ix_(rows, [1, 5])]                              # v, w
    cond = np.linalg.cond(unknowns)
    if not math.isfinite(cond) or cond > 1e12:
        raise InputError(f"the linear model has no steady state for speed and turn-rate commands "
                         f"(its steady-state matrix has condition number {cond:.3g})")
    return -np.linalg.solve(unknowns, commands)


def command_samples(command, t: np.ndarray, name: str, unit: str) -> np.ndarray:
    """A command at the sample times ``t`` (n+1,): constant, callable, Schedule column or array."""
    n = len(t)
    if command is None:
        return np.zeros(n)
    if isinstance(command, (bool, np.bool_, str, bytes)):
        raise InputError(f"{name} = {command!r} is not a number in {unit} (nor a function of t or an array)")
    if isinstance(command, _Column):
        values = command.samples(t)
    elif callable(command):
        values = np.array([float(np.asarray(command(tk), dtype=float).reshape(())) for tk in t])
    else:
        arr = np.asarray(command, dtype=float)
        if arr.ndim == 0:
            values = np.full(n, float(arr))
        elif arr.shape == (n,):
            values = arr.copy()
        elif arr.shape == (n - 1,):
            values = np.append(arr, arr[-1])
        else:
            raise InputError(f"{name} must be a constant in {unit}, a function of t, or an array of "
                             f"{n} (per sample) or {n - 1} (per period) values; got shape {arr.shape}")
    if not np.all(np.isfinite(values)):
        raise InputError(f"{name} must be finite {unit}")
    return values


def reference_arrays(gain: np.ndarray, v: np.ndarray, w: np.ndarray, dt: float) -> np.ndarray:
    """The reference rows ``[x_ref (6), u_ff (2)]`` per sample, shape (n+1, 8).

    Parameters
    ----------
    gain : ndarray (3, 2)
        :func:`reference_gain`.
    v, w : ndarray (n+1,)
        Forward speed [m/s] and yaw rate [rad/s] commanded at each sample, held over its period.
    dt : float
        Control period [s].
    """
    v, w = np.asarray(v, dtype=float), np.asarray(w, dtype=float)
    out = np.zeros((len(v), REFERENCE_WIDTH))
    out[1:, 0] = dt * np.cumsum(v[:-1])             # Xr_ref: v held over each period
    out[:, 1] = v
    steady = np.asarray(gain) @ np.vstack([v, w])   # (3, n+1): theta_ss, u_ff_L, u_ff_R
    out[:, 2] = steady[0]
    out[1:, 4] = dt * np.cumsum(w[:-1])             # delta_ref
    out[:, 5] = w
    out[:, 6:] = steady[1:].T
    return out


@dataclass(frozen=True)
class Schedule:
    """Commands linear between points ``(t [s], v [m/s], w [rad/s])``; a step is two equal times.

    Before the first point the first values hold, after the last point the last.
    """

    t: np.ndarray
    v: np.ndarray
    w: np.ndarray
    source: str = "schedule"

    def __post_init__(self):
        t, v, w = (np.asarray(a, dtype=float).reshape(-1) for a in (self.t, self.v, self.w))
        if not (len(t) == len(v) == len(w)) or len(t) == 0:
            raise InputError(f"{self.source}: time, v and w need the same number of points (at least "
                             f"one), got {len(t)}, {len(v)}, {len(w)}")
        for label, arr, unit in (("time", t, "s"), ("v", v, "m/s"), ("w", w, "rad/s")):
            if not np.all(np.isfinite(arr)):
                raise InputError(f"{self.source}: {label} must be finite numbers in {unit}")
        if np.any(np.diff(t) < 0):
            raise InputError(f"{self.source}: times must not decrease (a step is two rows at the same "
                             f"time), got {t.tolist()}")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "v", v)
        object.__setattr__(self, "w", w)

    def at(self, column: str, times, left: bool = False) -> np.ndarray:
        """Column ``v`` or ``w`` at ``times`` (linear between points; the value after a step, or
        before it with ``left=True``).  Vectorised: one :func:`numpy.searchsorted` for all."""
        y = getattr(self, column)
        times = np.atleast_1d(np.asarray(times, dtype=float))
        k = np.clip(np.searchsorted(self.t, times, side="left" if left else "right") - 1, 0, len(self.t) - 1)
        k1 = np.minimum(k + 1, len(self.t) - 1)
        span = self.t[k1] - self.t[k]
        frac = np.where(span > 0, (times - self.t[k]) / np.where(span > 0, span, 1.0), 0.0)
        frac = np.clip(frac, 0.0, 1.0)
        return y[k] + frac * (y[k1] - y[k])

    def column(self, name: str):
        """A function of t for one column, for :func:`command_samples` (which evaluates it at
        all sample times in one vectorised call, :meth:`at`)."""
        return _Column(self, name)


class _Column:
    """One column of a :class:`Schedule` as a function of t, with a vectorised ``samples``."""

    def __init__(self, schedule: Schedule, name: str):
        self.schedule, self.name = schedule, name

    def __call__(self, t) -> float:
        return float(self.schedule.at(self.name, t)[0])

    def samples(self, t) -> np.ndarray:
        return self.schedule.at(self.name, t)


_COLUMNS = (("time", "s"), ("v", "m/s"), ("w", "rad/s"))


def load_schedule(path) -> Schedule:
    """Read a schedule: TOML with arrays ``t``, ``v``, ``w``, or CSV with columns time, v, w.

    A CSV is read with the standard library's :mod:`csv` module, a leading byte-order mark
    removed (spreadsheet programs write one).  Blank lines and lines starting with ``#`` are
    skipped; the first other line is a header only when **no** field of it is a number (``t,v,w``
    is one; ``0,O.5,0`` with a typo is an error, not a header).  In TOML the values must be
    numbers (not booleans, strings or nested arrays).  Errors name the file, the line and the
    field and are one line (:class:`~twip_codegen.core.errors.InputError`).
    """
    from pathlib import Path

    from ..core.parse import number_with_unit
    slip = number_with_unit(str(path))
    if slip is not None and not Path(path).exists():
        raise InputError(f"{path!s}: write {slip[0]}; the unit is m/s for --v-ref, rad/s for --yaw-rate-ref "
                         "(a value that is not a number is read as a schedule file)")
    text = read_text(path, "schedule file", kind_of_text="TOML or CSV")
    name = str(path)
    if name.lower().endswith(".toml"):
        return _toml_schedule(text, name)
    rows, header_seen = [], False
    reader = csv.reader(io.StringIO(text))
    while True:
        try:
            row = next(reader)
        except StopIteration:
            break
        except csv.Error as err:
            raise InputError(f"schedule file {name}, line {reader.line_num}: not CSV ({err})") from None
        lineno = reader.line_num
        cells = [c.strip() for c in row]
        if not any(cells) or cells[0].startswith("#"):
            continue
        numbers = [_number(c) for c in cells]
        if not rows and not header_seen and not any(x is not None for x in numbers):
            header_seen = True                             # a header: no field is a number
            continue
        where = f"schedule file {name}, line {lineno}"
        if len(cells) != 3:
            raise InputError(f"{where}: expected three numbers (time s, v m/s, w rad/s), got "
                             f"{len(cells)} fields: {','.join(cells)!r}")
        for (column, unit), cell, value in zip(_COLUMNS, cells, numbers):
            if value is None:
                raise InputError(f"{where}, field {column}: {cell!r} is not a number (in {unit})")
        rows.append(numbers)
    if not rows:
        raise InputError(f"schedule file {name}: no rows of time s, v m/s, w rad/s")
    arr = np.array(rows)
    return Schedule(arr[:, 0], arr[:, 1], arr[:, 2], source=f"schedule file {name}")


def _toml_schedule(text: str, name: str) -> Schedule:
    import tomllib
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"schedule file {name}: not valid TOML ({err})") from None
    missing = [k for k in ("t", "v", "w") if k not in data]
    if missing:
        raise InputError(f"schedule file {name}: needs arrays t [s], v [m/s], w [rad/s]; "
                         f"missing {', '.join(missing)}")
    unknown = sorted(set(data) - {"t", "v", "w"})
    if unknown:
        raise InputError(f"schedule file {name}: unknown key {unknown[0]!r}; a schedule has t, v, w")
    cols = []
    for key, (column, unit) in zip(("t", "v", "w"), _COLUMNS):
        values = data[key]
        if not isinstance(values, list):
            values = [values]
        for k, value in enumerate(values):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise InputError(f"schedule file {name}: {key}[{k}] = {value!r} must be a number "
                                 f"({column} in {unit})")
        cols.append(np.array(values, dtype=float))
    return Schedule(*cols, source=f"schedule file {name}")


def _number(text: str) -> float | None:
    """``text`` as a float, or None if it is not a number."""
    try:
        return float(text)
    except ValueError:
        return None


def combine_commands(v, w, t_end: float, source: str = "--v-ref/--yaw-rate-ref") -> Schedule:
    """One Schedule of two commands, each a number (held), None (zero) or a Schedule (its own
    column ``v`` or ``w``), on the union of their points and ``[0, t_end]``; a step of either
    (two points at one time) stays a step."""
    given = [c for c in (v, w) if isinstance(c, Schedule)]
    times = np.unique(np.concatenate([[0.0, float(t_end)], *(c.t for c in given)]))
    steps = np.unique(np.concatenate([[], *(c.t[1:][np.diff(c.t) == 0] for c in given)]))
    t = np.sort(np.concatenate([times, steps]))
    left = np.zeros(len(t), dtype=bool)                 # the first of two equal times: left value
    left[:-1] = t[:-1] == t[1:]

    def values(command, column):
        if isinstance(command, Schedule):
            return np.where(left, command.at(column, t, left=True), command.at(column, t))
        return np.full(len(t), 0.0 if command is None else float(command))
    return Schedule(t, values(v, "v"), values(w, "w"), source=source)
