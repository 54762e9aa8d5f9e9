"""Checks of the numbers users give, one helper per kind of value.

Each helper returns the value as a plain Python number (or array) or raises
:class:`~twip_codegen.core.errors.InputError` naming the parameter, its value, its unit and what is
allowed.  "A real number" is anything :class:`numbers.Real` says is one (``int``, ``float``,
``np.int64``, ``np.float32``, ...) except booleans: ``True`` is not 1 V.
"""

from __future__ import annotations

import math
import numbers
import sys
from typing import TYPE_CHECKING

from .errors import InputError

if TYPE_CHECKING:                 # numpy is imported on use (robot files load without it)
    import numpy as np

__all__ = ["is_real", "boolean", "BOOLEAN_WORDS", "real", "positive", "whole", "voltage_limit", "control_steps",
           "conjugate_poles", "memory", "sampled_keys", "array", "MEMORY_BUDGET", "MAX_STEPS", "MAX_SUBSTEPS",
           "DESIGN_VOLTAGE_RANGE", "CONTROL_PERIOD_RANGE", "MAX_SEED", "control_period", "control_rate",
           "seed", "flag", "holding_tilt", "MIN_HOLDING_TILT", "motors_in_reach"]

# The memory a command may plan to hold at once, bytes; above it the command is refused up front
# with its estimate (more than that on a shared machine is a mistake far more often than a plan).
MEMORY_BUDGET = 4e9
# Control periods of one simulation: the C loop counts them in an int.
MAX_STEPS = 2**31 - 2
# The voltage limits a Bryson design (LQR, LQI: R = I / u_max^2) takes, V: a millivolt to a
# megavolt, well inside what the Riccati solver handles (it fails below about 1e-6 V and
# u_max^2 overflows above about 1e154 V).
DESIGN_VOLTAGE_RANGE = (1e-3, 1e6)
# Control periods the designs and the closed loops take, s: 1 us (1 MHz) to 1 s (1 Hz, slower than
# a robot falls: the NXTway-GS's pitch doubles in about 0.1 s).  Outside it the designs' matrix
# functions fail (SVD or Riccati errors at 1000 s) instead of saying what is wrong.
CONTROL_PERIOD_RANGE = (1e-6, 1.0)
# Seeds numpy's generators take here: whole numbers 0 to 2**63 - 1 (a negative one is refused by
# numpy with a bare ValueError).
MAX_SEED = 2**63 - 1
# RK4 substeps per control period (the C loop's int, and dt / substeps stays a meaningful step).
MAX_SUBSTEPS = 10**6
# The smallest chassis tilt, rad, the motors must be able to hold still at their voltage limit
# (:func:`holding_tilt`): 1 degree, less than one count of a gyro's integrated drift in a second;
# a robot whose motors cannot hold that much (600 kg on the NXT's motors: 0.06 degree) cannot be
# balanced by any law, and a run of it would only say "fell".
MIN_HOLDING_TILT = math.radians(1.0)


def _is_bool(value) -> bool:
    """``bool`` or numpy's ``bool_`` (which exists only once numpy is imported: this module does not
    import it, so that robot files load without numpy, e.g. ``twip robots``)."""
    np = sys.modules.get("numpy")
    return isinstance(value, bool) or (np is not None and isinstance(value, np.bool_))


def is_real(value) -> bool:
    """True for a real number of any numeric type, False for booleans and everything else."""
    if type(value) is float or type(value) is int:     # the common case, without the ABC check
        return True
    return isinstance(value, numbers.Real) and not _is_bool(value)


# How a boolean setting may be spelled on the command line (case-insensitive): anything else is refused.
BOOLEAN_WORDS = {"true": True, "yes": True, "on": True, "1": True,
                 "false": False, "no": False, "off": False, "0": False}


def boolean(value, name: str) -> bool:
    """A boolean given as a bool or as one of :data:`BOOLEAN_WORDS` (``on``, ``off``, ...)."""
    if _is_bool(value):
        return bool(value)
    word = value.strip().lower() if isinstance(value, str) else None
    if word not in BOOLEAN_WORDS:
        raise InputError(f"{name} = {value!r} is not a boolean (allowed: true/false, yes/no, on/off, 1/0)")
    return BOOLEAN_WORDS[word]


def _unit(unit: str) -> str:
    return f" {unit}" if unit else ""


def real(value, name: str, unit: str = "", minimum: float | None = None,
         maximum: float | None = None, finite: bool = True) -> float:
    """A real number (see :func:`is_real`) in ``[minimum, maximum]``, finite unless ``finite=False``
    (NaN is always refused)."""
    if not is_real(value):
        raise InputError(f"{name} = {value!r} is not a number ({_range(unit, minimum, maximum)})")
    try:
        value = float(value)
    except OverflowError:             # an int beyond the float range
        value = math.copysign(math.inf, value)
    if math.isnan(value):
        raise InputError(f"{name} = nan is not a number ({_range(unit, minimum, maximum)})")
    if finite and math.isinf(value):
        raise InputError(f"{name} = {value}{_unit(unit)} must be a finite number "
                         f"({_range(unit, minimum, maximum)})")
    if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
        raise InputError(f"{name} = {value:g}{_unit(unit)} is out of range ({_range(unit, minimum, maximum)})")
    return value


def _range(unit: str, minimum, maximum) -> str:
    if minimum is not None and maximum is not None:
        return f"allowed: {minimum:g} to {maximum:g}{_unit(unit)}"
    if minimum is not None:
        return f"allowed: >= {minimum:g}{_unit(unit)}"
    if maximum is not None:
        return f"allowed: <= {maximum:g}{_unit(unit)}"
    return f"in{_unit(unit)}" if unit else "a real number"


def positive(value, name: str, unit: str = "") -> float:
    """A finite real number > 0."""
    value = real(value, name, unit)
    if not value > 0:
        raise InputError(f"{name} = {value:g}{_unit(unit)} must be > 0")
    return value


def whole(value, name: str, minimum: int | None = None, maximum: int | None = None) -> int:
    """A whole number (``int`` or numpy integer, not a bool) in ``[minimum, maximum]``."""
    if (type(value) is int and (minimum is None or value >= minimum)
            and (maximum is None or value <= maximum)):          # the common case, no ABC check
        return value
    if _is_bool(value) or not isinstance(value, numbers.Integral):
        raise InputError(f"{name} = {value!r} must be a whole number")
    value = int(value)
    if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
        allowed = (f"{minimum} to {maximum}" if minimum is not None and maximum is not None
                   else f">= {minimum}" if minimum is not None else f"<= {maximum}")
        raise InputError(f"{name} = {value} is out of range (allowed: {allowed})")
    return value


def control_period(value, name: str = "dt") -> float:
    """A control period, s, in :data:`CONTROL_PERIOD_RANGE`."""
    return real(value, name, "s", *CONTROL_PERIOD_RANGE)


def control_rate(value, name: str = "rate") -> float:
    """A controller rate, Hz: the inverse of :data:`CONTROL_PERIOD_RANGE`."""
    low, high = CONTROL_PERIOD_RANGE
    return real(value, name, "Hz", 1 / high, 1 / low)


def seed(value, name: str = "seed") -> int:
    """A random seed: a whole number 0 to :data:`MAX_SEED`."""
    return whole(value, name, 0, MAX_SEED)


def flag(value, name: str) -> bool:
    """A yes/no setting of the Python API: ``True`` or ``False`` (numpy's too), nothing else
    (``"no"`` would be true, ``2`` no answer)."""
    if not _is_bool(value):
        raise InputError(f"{name} = {value!r} must be True or False")
    return bool(value)


def voltage_limit(value, name: str = "u_max") -> float:
    """A symmetric voltage limit: a real number > 0, V; ``inf`` means no limit, NaN is refused."""
    value = real(value, name, "V", finite=False)
    if not value > 0:
        raise InputError(f"{name} = {value:g} V must be > 0 (inf for no limit)")
    return value


def control_steps(t_end, dt, t_name: str = "t_end", dt_name: str = "dt") -> int:
    """The number of control periods in ``t_end``: ``t_end`` must be a whole multiple of ``dt``.

    Refuses a ``t_end`` shorter than one period, one that is not a whole number of periods to
    within a thousandth of a period (the message gives the nearest valid values; the tolerance
    lets a float32 ``dt`` or a rate's rounding through), and more than :data:`MAX_STEPS` periods.
    """
    t_end = positive(t_end, t_name, "s")
    dt = positive(dt, dt_name, "s")
    if dt_name == "--dt":             # the command line gives the rate: name the period it makes
        dt_name = f"1/(--rate {1 / dt:.6g} Hz)"
    ratio = t_end / dt
    if not math.isfinite(ratio) or ratio > MAX_STEPS:
        raise InputError(f"{t_name} = {t_end:g} s at {dt_name} = {dt:g} s is {ratio:.3g} control "
                         f"periods; at most {MAX_STEPS} are possible")
    n = round(ratio)
    if ratio < 1 - 1e-3:
        raise InputError(f"{t_name} = {t_end:g} s is shorter than one control period "
                         f"{dt_name} = {dt:g} s")
    if abs(ratio - n) > 1e-3:        # a thousandth of a period: float32 dt and rounding pass
        below, above = math.floor(ratio), math.ceil(ratio)
        nearest = " or ".join(f"{k * dt:.12g} s" for k in (below, above) if k >= 1)
        raise InputError(f"{t_name} = {t_end:g} s is not a whole number of control periods "
                         f"{dt_name} = {dt:g} s ({ratio:.6g} periods); use {t_name} = {nearest}")
    return int(n)


def conjugate_poles(poles, count: int, name: str = "poles", unit: str = "1/s") -> np.ndarray:
    """``count`` finite poles with negative real parts, complex ones in conjugate pairs.

    A real polynomial (a real surface) can only have such a set: a complex pole without its
    conjugate would have its imaginary part dropped silently.
    """
    import numpy as np
    try:
        values = np.asarray(poles, dtype=complex).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be {count} numbers ({unit}), got {poles!r}") from None
    shown = ", ".join(f"{z:g}" for z in values)
    if values.size != count:
        raise InputError(f"{name} must be {count} values ({unit}), got {values.size}: {shown}")
    if not np.all(np.isfinite(values)):
        raise InputError(f"{name} must be finite, got {shown}")
    if np.any(values.real >= 0):
        raise InputError(f"{name} must have negative real parts ({unit}), got {shown}")
    unmatched = list(values[values.imag != 0])
    while unmatched:
        z = unmatched.pop()
        partner = [k for k, w in enumerate(unmatched) if abs(w - z.conjugate()) <= 1e-9 * abs(z)]
        if not partner:
            raise InputError(f"{name}: the complex pole {z:g} comes without its conjugate "
                             f"{z.conjugate():g} ({shown}); complex poles must come in pairs")
        unmatched.pop(partner[0])
    return values


def memory(nbytes: float, what: str, advice: str) -> None:
    """Refuse a command that would hold more than :data:`MEMORY_BUDGET` bytes, with the figure."""
    if not nbytes <= MEMORY_BUDGET:
        raise InputError(f"{what} would hold about {nbytes / 1e9:.3g} GB in memory (more than "
                         f"{MEMORY_BUDGET / 1e9:g} GB); {advice}")


def sampled_keys(distributions: dict, parameters: dict, fixed) -> None:
    """Refuse a distribution on a parameter that the samplers do not vary: one in ``fixed`` (a
    constant of nature, a count) or one whose value is 0 (a relative factor keeps it 0), which
    would otherwise be ignored without a word."""
    for key in distributions:
        if key in fixed:
            raise InputError(f"distribution of {key}: {key} is not sampled (fixed: "
                             f"{', '.join(fixed)}); remove it from the distribution file")
        if key in parameters and parameters[key] == 0:
            raise InputError(f"distribution of {key}: the robot's {key} is 0, and a relative spread "
                             "keeps it 0; give the robot a non-zero value or remove the distribution")


def array(value, name: str, unit: str = "", finite: bool = False) -> np.ndarray:
    """``value`` as a float array if it holds real numbers only (integers and floats of any
    type; not booleans, text, complex numbers or objects), finite if ``finite``."""
    import numpy as np
    if type(value) is np.ndarray and value.dtype.kind == "f" and not finite:   # the common case
        return value.astype(float)
    what = f"real numbers{f' in {unit}' if unit else ''}"
    if isinstance(value, (str, bytes)):
        raise InputError(f"{name} = {value!r} is text; give {what}")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be {what} (a regular array), got {_short(value)}") from None
    if arr.dtype.kind not in "iuf":
        kinds = {"b": "booleans", "U": "text", "S": "text", "c": "complex numbers"}
        raise InputError(f"{name} must be {what}, got {kinds.get(arr.dtype.kind, 'other objects')}: "
                         f"{_short(value)}")
    arr = arr.astype(float)
    if finite and not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite {what}, got {_short(value)}")
    return arr


def all_finite(arr) -> bool:
    """True if every entry of the float array ``arr`` is finite: numpy's check, or for a few
    entries (a state, a law's gain) Python's on their values, which costs less than numpy's call."""
    if arr.size <= 64:
        return all(map(math.isfinite, arr.ravel().tolist()))
    import numpy as np
    return bool(np.isfinite(arr).all())


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def holding_tilt(parameters: dict, voltage_limit: float) -> float:
    """The largest chassis tilt, rad, both motors hold still at ``voltage_limit`` (V): at stall each
    gives ``n Km u_max / R`` (N m, through the gear ``n``) against the chassis's gravity moment
    ``Mp g l sin(theta_p)``; pi/2 when they hold any tilt, and for no limit (inf)."""
    p = parameters
    if not math.isfinite(voltage_limit):
        return math.pi / 2
    stall = 2 * p["gear_ratio"] * p["torque_constant"] * voltage_limit / p["armature_resistance"]
    gravity = p["body_mass"] * p["gravity"] * p["com_distance"]
    return math.pi / 2 if gravity <= 0 or stall >= gravity else math.asin(stall / gravity)


def motors_in_reach(name: str, parameters: dict, voltage_limit: float) -> None:
    """Refuse a robot whose motors cannot hold :data:`MIN_HOLDING_TILT` at their limit, naming it
    and the numbers (the robot is out of range for its motors, whatever the law)."""
    held = holding_tilt(parameters, voltage_limit)
    if held >= MIN_HOLDING_TILT:
        return
    p = parameters
    stall = 2 * p["gear_ratio"] * p["torque_constant"] * voltage_limit / p["armature_resistance"]
    gravity = p["body_mass"] * p["gravity"] * p["com_distance"]
    raise InputError(f"robot {name} is out of range for its motors: at the {voltage_limit:g} V limit they give "
                     f"{stall:.3g} N m at stall against the chassis's {gravity:.3g} N m (body_mass "
                     f"{p['body_mass']:g} kg x g x com_distance {p['com_distance']:g} m), so they hold it only up "
                     f"to {math.degrees(held):.2g} degrees of tilt (at least {math.degrees(MIN_HOLDING_TILT):g} "
                     "needed); lower body_mass or com_distance, or raise voltage_limit or torque_constant")
