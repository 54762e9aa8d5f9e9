"""The robot's sensors and actuators as a model: :class:`SensorModel`, its ``[sensors]`` tables
and presets.

A :class:`SensorModel` says what the robot measures and how: a rate gyro in raw counts (scale,
offset, white noise, offset drift as a ramp and a random walk, range), two motor encoders in
counts per revolution of the motor *relative to the body*, a battery, PWM in whole per cent of
the battery, an optional accelerometer, a computation delay in control periods.  It comes from a
``[sensors]`` table (in the robot file, or a file of its own) or a preset: ``nxt`` (the LEGO NXT
of the NXTway-GS) or ``ideal`` (the full state, as without sensors: ``None`` here).  A robustness
study draws each robot's sensor errors from :data:`SENSOR_ERROR_BOX`.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np

from ..core import checks
from ..core.errors import InputError
from ..core.files import read_text

__all__ = ["SensorModel", "checked_sensors", "SENSOR_PRESETS", "ROBOT_SENSORS", "load_sensors", "sensors_for",
           "sensors_from_table",
           "SENSOR_ERROR_BOX", "sample_sensor_errors", "NXTOSEK_BATTERY_GAIN", "NXTOSEK_BATTERY_OFFSET",
           "ENVELOPE_MIN", "ENVELOPE_MAX", "ENVELOPE_OVERRUN", "ENVELOPE_EVERY"]

#: nxtOSEK's model of the motor's full-scale voltage: battery_gain * mV - battery_offset
#: (balancer_param.c, shared/paper/ROBOTS.md)
NXTOSEK_BATTERY_GAIN = 0.001089
NXTOSEK_BATTERY_OFFSET = 0.625


@dataclass(frozen=True)
class SensorModel:
    """What the robot measures and how (units in the field names' docs).

    Attributes
    ----------
    period : float
        Control period, s (the sensors are read and the PWM set once per period).
    gyro_scale : float
        Gyro counts per rad/s (1 count per deg/s: 57.2958).
    gyro_offset : float
        The gyro's true offset at t = 0, counts.
    gyro_offset_error : float
        Calibration error, counts: the controller starts from ``gyro_offset + gyro_offset_error``.
    gyro_noise : float
        White noise on each reading, counts rms (before the rounding to whole counts).
    gyro_drift : float
        Offset ramp, counts/s.
    gyro_walk : float
        Offset random walk, counts/sqrt(s).
    gyro_min, gyro_max : float
        The reading's range, counts (clamped; a reading at either end is saturated).
    encoder_counts : float
        Encoder counts per revolution of the motor relative to the body (whole counts, floor).
    battery_voltage : float
        Battery, V (read in mV).
    battery_gain, battery_offset : float
        The motor's full-scale voltage ``battery_gain * mV - battery_offset``, V/mV and V.
    pwm_max : float
        PWM range ``[-pwm_max, pwm_max]`` per cent, whole steps.
    accelerometer : bool
        An accelerometer's pitch is read (the true pitch plus ``accel_noise``; the body's own
        acceleration is not modelled).
    accel_noise : float
        rad rms.
    delay : int
        Computation delay, whole periods (0: the PWM acts from the sample it is computed at).
    period_min, period_max : float or None
        The timing envelope: the true time between two calls may be anywhere in
        ``[period_min, period_max]`` s while the balancer assumes ``period`` (a task late or early,
        another clock); None: ``0.9 period`` and ``1.25 period`` (the NXT's 3.6-5.0 ms at 4 ms).
    overrun_period : float or None
        An overrun: one call ``overrun_period`` s after the last, s; None: ``2 period``.
    overrun_every : int or None
        An overrun every ``overrun_every``-th call (0: none); None: 10.
    name : str
    """

    period: float = 0.004
    gyro_scale: float = 180.0 / math.pi
    gyro_offset: float = 600.0
    gyro_offset_error: float = 0.0
    gyro_noise: float = 0.5
    gyro_drift: float = 0.0
    gyro_walk: float = 0.0
    gyro_min: float = 0.0
    gyro_max: float = 1023.0
    encoder_counts: float = 360.0
    battery_voltage: float = 8.0
    battery_gain: float = NXTOSEK_BATTERY_GAIN
    battery_offset: float = NXTOSEK_BATTERY_OFFSET
    pwm_max: float = 100.0
    accelerometer: bool = False
    accel_noise: float = 0.0
    delay: int = 0
    period_min: float | None = None
    period_max: float | None = None
    overrun_period: float | None = None
    overrun_every: int | None = None
    name: str = "custom"

    @property
    def envelope(self) -> dict:
        """The timing envelope the balancer must hold, s (the undeclared keys by the rule of the
        class docstring): ``period_min``, ``period_max``, ``overrun_period``, ``overrun_every``."""
        return {"period": self.period,
                "period_min": ENVELOPE_MIN * self.period if self.period_min is None else self.period_min,
                "period_max": ENVELOPE_MAX * self.period if self.period_max is None else self.period_max,
                "overrun_period": (ENVELOPE_OVERRUN * self.period if self.overrun_period is None
                                   else self.overrun_period),
                "overrun_every": ENVELOPE_EVERY if self.overrun_every is None else self.overrun_every}

    @property
    def encoder_scale(self) -> float:
        """Counts per rad."""
        return self.encoder_counts / (2 * math.pi)

    @property
    def full_scale_voltage(self) -> float:
        """The motors' voltage at 100 % PWM, V."""
        return self.battery_gain * 1000.0 * self.battery_voltage - self.battery_offset

    def summary(self) -> dict:
        return {**asdict(self), "full_scale_voltage": self.full_scale_voltage, "envelope": self.envelope}


#: The timing envelope of a robot that declares none, as multiples of its period: the NXT's
#: 3.6-5.0 ms and an 8 ms period every 10th call at 4 ms (nxtOSEK's 4 ms task, late or early by
#: the other tasks, and overrun when the Bluetooth or display task takes a period).
ENVELOPE_MIN, ENVELOPE_MAX, ENVELOPE_OVERRUN, ENVELOPE_EVERY = 0.9, 1.25, 2.0, 10

#: The LEGO NXT of the NXTway-GS (Yamamoto 2008; nxtOSEK's balancer): HiTechnic gyro on the
#: 10-bit ADC (about 1 count per deg/s, offset about 600), motor encoders of 1 degree, 4 ms,
#: 8 V, PWM -100..100; the balance task sets the PWM in the period it reads the sensors (delay 0).
SENSOR_PRESETS = {"nxt": SensorModel(name="nxt")}
#: The sensors of a robot preset whose file has no ``[sensors]`` table (``--sensors robot``).  The
#: preset file itself carries none: tests and users append keys to it, which would land in a
#: trailing table.
ROBOT_SENSORS = {"nxtway-gs": "nxt"}
#: The LEGO EV3 under EV3RT (issue #32): the EV3 Gyro Sensor (45505) reports its rate in whole
#: deg/s over +-440 deg/s (LEGO's specification), read with ev3_gyro_sensor_get_rate, and EV3
#: balancer code passes an offset of 0 (the sensor zeroes itself at power-up); EV3 Large Motor
#: encoders of 1 degree; 4 ms (ETrobocon's EV3 balancer samples); 6 AA cells, 9 V; nxtOSEK's
#: battery model, which the EV3 ports keep.
SENSOR_PRESETS["ev3"] = SensorModel(name="ev3", gyro_offset=0.0, gyro_min=-440.0, gyro_max=440.0,
                                    battery_voltage=9.0)
ROBOT_SENSORS["ev3way-et"] = "ev3"
_NUMBER = {f.name for f in fields(SensorModel)} - {"accelerometer", "delay", "name", "overrun_every"}


def _check(model: SensorModel, where: str) -> SensorModel:
    def bad(key, rule):
        value = getattr(model, key)
        value = model.envelope.get(key) if value is None else value
        raise InputError(f"{where}: {key} = {value!r} must be {rule}")
    for key in ("period", "encoder_counts", "battery_voltage", "pwm_max"):
        if not getattr(model, key) > 0:
            bad(key, "> 0")
    checks.control_period(model.period, f"{where}: period")
    if not model.pwm_max <= 100:
        bad("pwm_max", "at most 100 (per cent of the battery: more PWM than 100 % does not exist)")
    if not model.full_scale_voltage > 0:
        raise InputError(f"{where}: battery_voltage = {model.battery_voltage:g} V gives the motors "
                         f"{model.full_scale_voltage:.3g} V at 100 % PWM (battery_gain * mV - battery_offset "
                         f"= {model.battery_gain:g} * {1000 * model.battery_voltage:g} - "
                         f"{model.battery_offset:g}); it must give more than 0 V")
    if model.gyro_scale == 0:
        bad("gyro_scale", "non-zero (counts per rad/s)")
    for key in ("gyro_noise", "gyro_walk", "accel_noise", "battery_gain"):
        if getattr(model, key) < 0:
            bad(key, ">= 0")
    if not model.gyro_min < model.gyro_offset < model.gyro_max:
        bad("gyro_offset", f"inside the gyro's range ({model.gyro_min:g}, {model.gyro_max:g}) counts")
    if not 0 <= model.delay <= 16:
        bad("delay", "a whole number of periods, 0 to 16")
    env = model.envelope
    if not 0 < env["period_min"] <= model.period:
        bad("period_min", f"in (0, period = {model.period:g}] s (the shortest true period)")
    if not model.period <= env["period_max"] <= 10 * model.period:
        bad("period_max", f"in [period, 10 period] = [{model.period:g}, {10 * model.period:g}] s")
    if not model.period <= env["overrun_period"] <= 10 * model.period:
        bad("overrun_period", f"in [period, 10 period] = [{model.period:g}, {10 * model.period:g}] s")
    if not 0 <= env["overrun_every"] <= 100000:
        bad("overrun_every", "a whole number of calls, 0 (no overrun) to 100000")
    return model


def checked_sensors(model: SensorModel, where: str) -> SensorModel:
    """``model`` if its settings are in range (the checks of a ``[sensors]`` table), else one
    :class:`InputError` naming ``where``, the key, its value and the range."""
    return _check(model, where)


def sensors_from_table(table: dict, where: str, base: SensorModel | None = None) -> SensorModel:
    """A :class:`SensorModel` from a ``[sensors]`` table; keys left out take ``base``'s values
    (default the ``nxt`` preset; ``preset = "nxt"`` in the table names it)."""
    if not isinstance(table, dict):
        raise InputError(f"{where}: [sensors] must be a table")
    table = dict(table)
    preset = table.pop("preset", None)
    if preset is not None and preset not in SENSOR_PRESETS:
        raise InputError(f"{where}: preset = {preset!r} is not one of {', '.join(SENSOR_PRESETS)}")
    base = SENSOR_PRESETS[preset] if preset else (base or SENSOR_PRESETS["nxt"])
    values = {}
    known = sorted(_NUMBER | {"accelerometer", "delay", "name", "overrun_every"})
    for key, value in table.items():
        if key not in known:
            raise InputError(f"{where}: unknown [sensors] key {key!r}; known: {', '.join(known)}")
        if key == "accelerometer":
            if not isinstance(value, bool):
                raise InputError(f"{where}: accelerometer = {value!r} must be true or false")
        elif key == "delay":
            value = checks.whole(value, f"{where}: delay", 0, 16)
        elif key == "overrun_every":
            value = checks.whole(value, f"{where}: overrun_every (calls between overruns; 0: none)", 0, 100000)
        elif key == "name":
            value = str(value)
        else:
            if not checks.is_real(value) or not math.isfinite(float(value)):
                raise InputError(f"{where}: {key} = {value!r} must be a finite number")
            value = float(value)
        values[key] = value
    changed = sorted(k for k in values if k != "name" and values[k] != getattr(base, k))
    name = values.get("name", base.name + (" with " + ", ".join(f"{k}={values[k]:g}" if not isinstance(values[k], bool)
                                                                   else f"{k}={values[k]}" for k in changed)
                                           if changed else ""))
    return _check(replace(base, **{**values, "name": name}), where)


def load_sensors(spec: str | None, robot=None, overrides: list[str] | None = None) -> SensorModel | None:
    """``ideal`` (None: the full state), ``nxt``, ``robot`` (the robot file's ``[sensors]``), or a
    TOML file with a ``[sensors]`` table; ``overrides`` are ``KEY=VALUE`` strings on top."""
    if spec is None or spec == "ideal":
        if overrides:
            raise InputError("--sensor KEY=VALUE needs --sensors nxt, robot or FILE (not ideal)")
        return None
    if spec in SENSOR_PRESETS:
        model = SENSOR_PRESETS[spec]
    elif spec == "robot":
        if robot is not None and robot.sensors is not None:
            model = sensors_from_table(robot.sensors, f"{robot.path or robot.name} [sensors]")
        elif robot is not None and robot.name in ROBOT_SENSORS:
            model = SENSOR_PRESETS[ROBOT_SENSORS[robot.name]]
        else:
            raise InputError(f"--sensors robot: the robot file {getattr(robot, 'path', '')!r} has no "
                             "[sensors] table")
    else:
        path = Path(spec)
        if not path.is_file():
            raise InputError(f"--sensors {spec!r} is neither ideal, nxt, robot nor a file")
        text = read_text(path, "sensor file", InputError)
        try:
            table = tomllib.loads(text)
        except tomllib.TOMLDecodeError as err:
            raise InputError(f"{path}: not a valid TOML file: {err}") from None
        if "sensors" not in table:
            raise InputError(f"{path}: no [sensors] table")
        model = sensors_from_table(table["sensors"], str(path))
    if overrides:
        table = {}
        for item in overrides:
            key, sep, value = item.partition("=")
            if not sep:
                raise InputError(f"--sensor {item!r} must be KEY=VALUE")
            key = key.strip()
            if key == "accelerometer":
                table[key] = checks.boolean(value, f"--sensor {key}")
            elif key == "name":
                table[key] = value
            elif key in ("delay", "overrun_every"):
                table[key] = int(value) if value.strip().isdigit() else value
            else:
                try:
                    table[key] = float(value)
                except ValueError:
                    raise InputError(f"--sensor {key}={value!r}: the value must be a number") from None
        model = sensors_from_table(table, "--sensor", base=model)
    return model


def sensors_for(robot, spec: str | None) -> SensorModel | None:
    """The sensor model a command uses: :func:`load_sensors` (kept for callers without overrides)."""
    return load_sensors(spec, robot)


#: The box of sensor errors a robustness study samples per robot (uniform), around the model's
#: own values: a calibration at rest misses the offset by up to 2 counts, the offset drifts by up
#: to 0.2 counts/s either way over a run, the white noise is 0.5 to 1 count rms, and the battery
#: is within +-10 % of its nominal voltage (an NXT's six AA cells: about 7.2 V worn to 8.8 V).
SENSOR_ERROR_BOX = {"gyro_offset_error": (-2.0, 2.0), "gyro_drift": (-0.2, 0.2), "gyro_noise": (0.5, 1.0),
                    "battery_factor": (0.9, 1.1)}


def sample_sensor_errors(model: SensorModel, rng: np.random.Generator) -> tuple[SensorModel, dict]:
    """One robot's sensors drawn from :data:`SENSOR_ERROR_BOX`; returns the model and the draw."""
    draw = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in SENSOR_ERROR_BOX.items()}
    out = replace(model, gyro_offset_error=model.gyro_offset_error + draw["gyro_offset_error"],
                  gyro_drift=model.gyro_drift + draw["gyro_drift"], gyro_noise=draw["gyro_noise"],
                  battery_voltage=model.battery_voltage * draw["battery_factor"])
    return out, draw
