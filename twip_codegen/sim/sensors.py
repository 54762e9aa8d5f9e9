"""Sensor-level control: the robot's sensors and actuators, the estimator's design, and the
closed loop at the sensor level in the compiled code.

A :class:`SensorModel` says what the robot measures and how: a rate gyro in raw counts (scale,
offset, white noise, offset drift as a ramp and a random walk, range), two motor encoders in
counts per revolution of the motor *relative to the body*, a battery, PWM in whole per cent of
the battery, an optional accelerometer, a computation delay in control periods.  It comes from a
``[sensors]`` table (in the robot file, or a file of its own) or a preset: ``nxt`` (the LEGO NXT
of the NXTway-GS) or ``ideal`` (the full state, as without sensors: ``None`` here).

:func:`simulate_sensors` runs the closed loop in C (``csrc/runtime.c``:
``twip_rt_simulate_sensors``): each period the true state becomes readings
(``twip_rt_read_sensors``), ``twip_balancer_step`` (``generated/c/twip_balance.c``: the estimator of
``derive/estimator.py``, the controller's law, the battery compensation and the quantisation)
gives PWM, and the plant gets its volts ``delay`` periods later; a batch runs 8 trajectories
together by default (the lanes: the same numbers bit for bit).  Python samples the gyro's
noise and drift (numpy, one seed) and designs the estimator (:func:`estimator_design`).

Estimator design rules (per robot and rate; stated, not tuned):

- ``w_c = 2 p_u``: the bandwidth a balancing loop needs at least, ``p_u`` the linear model's
  unstable pole (the rate at which the robot falls, 7.44 1/s for the NXTway-GS);
- wheel-speed filter: time constant ``tau_v = tan(10 deg) / w_c`` (10 degrees of phase lag at
  ``w_c``), at least one period; ``a = dt / (tau_v + dt)`` (0.253 at 4 ms for the NXTway-GS,
  where nxtOSEK uses 0.2);
- gyro-offset tracker: natural frequency ``w_b = w_c / 50`` (0.30 rad/s for the NXTway-GS),
  damping 1: well below the balance loop, whose slow poles are near 1-2 rad/s, since the
  tracker high-passes the pitch (at ``w_c / 20`` the robust SMC, ISMC and STA fell within
  2.5 s at 4 ms with the ``nxt`` sensors; at ``w_c / 50`` all stayed up, also with a 2-count
  offset error, 0.2 counts/s drift and 1 count noise);
- accelerometer (when declared): complementary crossover ``k_a = w_c / 20``.
"""

from __future__ import annotations

import ctypes
import math
import tomllib
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np

from ..core import checks
from ..core.errors import InputError
from ..core.files import read_text

__all__ = ["SensorModel", "SENSOR_PRESETS", "load_sensors", "sensors_for", "estimator_design",
           "balance_config", "simulate_sensors", "SensorResult", "read_sensors", "Balancer",
           "NXTOSEK_BATTERY_GAIN", "NXTOSEK_BATTERY_OFFSET"]

#: nxtOSEK's model of the motor's full-scale voltage: battery_gain * mV - battery_offset
#: (balancer_param.c, shared/paper/ROBOTS.md)
NXTOSEK_BATTERY_GAIN = 0.001089
NXTOSEK_BATTERY_OFFSET = 0.625
_TAU_V_PHASE = math.radians(10.0)   # speed filter's phase lag at w_c
_BANDWIDTH_FACTOR = 2.0             # w_c = 2 p_u
_TRACKER_RATIO = 50.0               # w_b = w_c / 50
_ACCEL_RATIO = 20.0                 # k_a = w_c / 20
_ENCODER_JUMP_SPEED = 200.0         # rad/s of a motor: a larger change in one period is a fault
_BATTERY_MIN = 1.0                  # V of full-scale voltage below which no PWM is given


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
    name: str = "custom"

    @property
    def encoder_scale(self) -> float:
        """Counts per rad."""
        return self.encoder_counts / (2 * math.pi)

    @property
    def full_scale_voltage(self) -> float:
        """The motors' voltage at 100 % PWM, V."""
        return self.battery_gain * 1000.0 * self.battery_voltage - self.battery_offset

    def summary(self) -> dict:
        return {**asdict(self), "full_scale_voltage": self.full_scale_voltage}


#: The LEGO NXT of the NXTway-GS (Yamamoto 2008; nxtOSEK's balancer): HiTechnic gyro on the
#: 10-bit ADC (about 1 count per deg/s, offset about 600), motor encoders of 1 degree, 4 ms,
#: 8 V, PWM -100..100; the balance task sets the PWM in the period it reads the sensors (delay 0).
SENSOR_PRESETS = {"nxt": SensorModel(name="nxt")}
#: The sensors of a robot preset whose file has no ``[sensors]`` table (``--sensors robot``).  The
#: preset file itself carries none: tests and users append keys to it, which would land in a
#: trailing table.
ROBOT_SENSORS = {"nxtway-gs": "nxt"}
_NUMBER = {f.name for f in fields(SensorModel)} - {"accelerometer", "delay", "name"}


def _check(model: SensorModel, where: str) -> SensorModel:
    def bad(key, rule):
        raise InputError(f"{where}: {key} = {getattr(model, key)!r} must be {rule}")
    for key in ("period", "encoder_counts", "battery_voltage", "pwm_max"):
        if not getattr(model, key) > 0:
            bad(key, "> 0")
    if model.gyro_scale == 0:
        bad("gyro_scale", "non-zero (counts per rad/s)")
    for key in ("gyro_noise", "gyro_walk", "accel_noise", "battery_gain"):
        if getattr(model, key) < 0:
            bad(key, ">= 0")
    if not model.gyro_min < model.gyro_offset < model.gyro_max:
        bad("gyro_offset", f"inside the gyro's range ({model.gyro_min:g}, {model.gyro_max:g}) counts")
    if not 0 <= model.delay <= 16:
        bad("delay", "a whole number of periods, 0 to 16")
    return model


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
    known = sorted(_NUMBER | {"accelerometer", "delay", "name"})
    for key, value in table.items():
        if key not in known:
            raise InputError(f"{where}: unknown [sensors] key {key!r}; known: {', '.join(known)}")
        if key == "accelerometer":
            if not isinstance(value, bool):
                raise InputError(f"{where}: accelerometer = {value!r} must be true or false")
        elif key == "delay":
            value = checks.whole(value, f"{where}: delay", 0, 16)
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
                table[key] = value.strip().lower() in ("1", "true", "yes")
            elif key == "name":
                table[key] = value
            elif key == "delay":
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


@dataclass(frozen=True)
class EstimatorDesign:
    """The estimator's gains by the rules of this module's docstring."""

    unstable_pole: float      # 1/s
    bandwidth: float          # w_c, rad/s
    speed_tau: float          # s
    speed_alpha: float        # 1
    offset_wn: float          # rad/s
    accel_gain: float         # 1/s (0 without an accelerometer)

    def summary(self) -> dict:
        return asdict(self)


def estimator_design(plant, sensors: SensorModel, dt: float) -> EstimatorDesign:
    """The estimator's gains for a robot (its planar linear model) at period ``dt``."""
    from ..model.plant import Plant
    A, _ = Plant(plant.robot, "physics-linear").linearize()
    eig = np.linalg.eigvals(A)
    p_u = float(max(eig.real.max(), 0.0))
    if p_u <= 0:
        p_u = 1.0 / dt / 100          # a stable robot: a loop at a hundredth of the rate
    w_c = _BANDWIDTH_FACTOR * p_u
    tau = max(math.tan(_TAU_V_PHASE) / w_c, dt)
    return EstimatorDesign(p_u, w_c, tau, dt / (tau + dt), w_c / _TRACKER_RATIO,
                           w_c / _ACCEL_RATIO if sensors.accelerometer else 0.0)


# ---- ctypes mirrors of the C structs (twip_balance.h, csrc/runtime.c) ----

class BalanceConfig(ctypes.Structure):
    """Mirror of ``twip_balance_config`` (double)."""

    _fields_ = [("algorithm", ctypes.c_int), ("has_accel", ctypes.c_int)] + [
        (n, ctypes.c_double) for n in (
            "dt", "gyro_scale", "encoder_scale", "wheel_radius", "track_width", "speed_alpha",
            "offset_wn", "accel_gain", "gyro_offset", "gyro_min", "gyro_max", "encoder_jump",
            "battery_gain", "battery_offset", "battery_min", "pwm_max")] + [
        ("ref_gain", ctypes.c_double * 6), ("nxt", ctypes.c_double * 8), ("turn_gain", ctypes.c_double)]


class SensorModelStruct(ctypes.Structure):
    """Mirror of ``twip_rt_sensor_model``."""

    _fields_ = [(n, ctypes.c_double) for n in (
        "gyro_scale", "encoder_scale", "gyro_min", "gyro_max", "battery_mv", "wheel_radius",
        "track_width")] + [("delay", ctypes.c_int), ("has_accel", ctypes.c_int)]


_D, _I = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)


class SensorSimStruct(ctypes.Structure):
    """Mirror of ``twip_rt_sensor_sim``."""

    _fields_ = [("model", ctypes.c_void_p), ("model_stride", ctypes.c_int),
                ("config", ctypes.c_void_p), ("config_stride", ctypes.c_int),
                ("gyro_bias", _D), ("accel_noise", _D), ("commands", _D), ("commands_stride", ctypes.c_int),
                ("x_hat_out", _D), ("pwm_out", _I)]


class Sensors(ctypes.Structure):
    _fields_ = [("gyro", ctypes.c_double), ("encoder", ctypes.c_double * 2), ("battery", ctypes.c_double),
                ("accel_pitch", ctypes.c_double)]


class Commands(ctypes.Structure):
    _fields_ = [("speed", ctypes.c_double), ("turn_rate", ctypes.c_double)]


class Actuators(ctypes.Structure):
    _fields_ = [("pwm", ctypes.c_int * 2), ("volts", ctypes.c_double * 2), ("status", ctypes.c_int)]


def _configure(lib):
    if getattr(lib, "_twip_sensors_ready", False):
        return lib
    lib.twip_rt_simulate_sensors.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    lib.twip_rt_sensor_layout.argtypes = [ctypes.c_int, ctypes.POINTER(ctypes.c_long), ctypes.c_int]
    lib.twip_rt_read_sensors.argtypes = [ctypes.c_void_p, _D, ctypes.c_double, ctypes.c_double, ctypes.c_void_p]
    lib.twip_rt_balancer_init.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    lib.twip_rt_balancer_step.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, _D]
    lib._twip_sensors_ready = True
    return lib


def _lib():
    from ..model.native import library
    return _configure(library())


def layout(which: int) -> list[int]:
    """``twip_rt_sensor_layout``: the C sizes and offsets the mirrors are checked against."""
    out = (ctypes.c_long * 40)()
    n = _lib().twip_rt_sensor_layout(which, out, 40)
    return list(out[:n])


def nxtosek_gains(controller) -> dict | None:
    """The nxtOSEK algorithm's numbers of a controller that runs it (``controller.balance``)."""
    return getattr(controller, "balance", None)


def balance_config(plant, controller, sensors: SensorModel, dt: float) -> BalanceConfig:
    """The ``twip_balance_config`` of a robot, controller and sensor model at period ``dt``."""
    from ..model.plant import Plant
    from .reference import reference_gain
    design = estimator_design(plant, sensors, dt)
    robot = plant.robot.parameters
    A, B = Plant(plant.robot, "physics-linear").linearize()
    try:
        G = reference_gain(A, B)
    except InputError:
        G = np.zeros((3, 2))
    c = BalanceConfig()
    c.algorithm, c.has_accel = 0, int(sensors.accelerometer)
    c.dt, c.gyro_scale, c.encoder_scale = dt, sensors.gyro_scale, sensors.encoder_scale
    c.wheel_radius, c.track_width = robot["wheel_radius"], robot["track_width"]
    c.speed_alpha, c.offset_wn, c.accel_gain = design.speed_alpha, design.offset_wn, design.accel_gain
    c.gyro_offset = sensors.gyro_offset + sensors.gyro_offset_error
    c.gyro_min, c.gyro_max = sensors.gyro_min, sensors.gyro_max
    c.encoder_jump = _ENCODER_JUMP_SPEED * dt * sensors.encoder_scale
    c.battery_gain, c.battery_offset = sensors.battery_gain, sensors.battery_offset
    c.battery_min, c.pwm_max = _BATTERY_MIN, sensors.pwm_max
    for i, v in enumerate(np.asarray(G, float).reshape(-1)):
        c.ref_gain[i] = v
    nxt = nxtosek_gains(controller)
    if nxt is not None:
        c.algorithm = 1
        for i, v in enumerate(nxt["numbers"]):
            c.nxt[i] = v
        c.turn_gain = nxt["turn_gain"]
    return c


def _model_struct(plant, sensors: SensorModel) -> SensorModelStruct:
    r = plant.robot.parameters
    m = SensorModelStruct()
    m.gyro_scale, m.encoder_scale = sensors.gyro_scale, sensors.encoder_scale
    m.gyro_min, m.gyro_max, m.battery_mv = sensors.gyro_min, sensors.gyro_max, 1000.0 * sensors.battery_voltage
    m.wheel_radius, m.track_width = r["wheel_radius"], r["track_width"]
    m.delay, m.has_accel = sensors.delay, int(sensors.accelerometer)
    return m


def gyro_bias(sensors: SensorModel, t: np.ndarray, n_traj: int, rng: np.random.Generator) -> np.ndarray:
    """The gyro's offset plus noise at each sample, counts, shape (n_traj, n+1):
    ``offset + drift t + walk W(t) + noise N(0, 1)`` (``W`` a standard Wiener process)."""
    n = len(t)
    dt = t[1] - t[0] if n > 1 else 0.0
    out = np.full((n_traj, n), sensors.gyro_offset) + sensors.gyro_drift * t
    if sensors.gyro_walk > 0:
        steps = rng.standard_normal((n_traj, n)) * math.sqrt(dt) * sensors.gyro_walk
        steps[:, 0] = 0.0
        out += np.cumsum(steps, axis=1)
    if sensors.gyro_noise > 0:
        out += rng.standard_normal((n_traj, n)) * sensors.gyro_noise
    return np.ascontiguousarray(out)


@dataclass
class SensorResult:
    """A sensor-level run: the plant's :class:`~twip_codegen.sim.simulate.Result` (``u`` the volts the
    PWM gives), the estimate ``x_hat`` (like ``x``), the PWM (n+1, 2) or (N, n+1, 2) in per cent,
    and the sensor model."""

    result: object
    x_hat: np.ndarray
    pwm: np.ndarray
    sensors: SensorModel

    def estimator_error(self, after: float = 0.0) -> dict:
        """Bias (mean) and rms of ``x_hat - x`` for pitch [rad] and wheel speed ``Xr_dot`` [m/s]
        (and pitch rate [rad/s]) from ``after`` s on, up to a fall; and the lag of the pitch
        estimate (the shift in samples, times the period, that best aligns it with the truth), s."""
        res = self.result
        x, xh = np.atleast_3d(res.x) if res.x.ndim == 3 else res.x[None], self.x_hat
        xh = xh if xh.ndim == 3 else xh[None]
        mask = (res.t >= after)[None, :] & np.all(np.isfinite(x), axis=2) & np.all(np.isfinite(xh), axis=2)
        out = {}
        for name, j, unit in (("pitch", 2, "rad"), ("pitch_rate", 3, "rad/s"), ("wheel_speed", 1, "m/s")):
            err = (xh[..., j] - x[..., j])[mask]
            out[name] = {"bias": float(err.mean()) if err.size else None,
                         "rms": float(np.sqrt(np.mean(err**2))) if err.size else None, "unit": unit}
        dt = res.t[1] - res.t[0]
        truth, est = x[0, :, 1], xh[0, :, 1]
        ok = mask[0]
        best, lag = math.inf, 0
        for shift in range(0, 30):
            a, b = truth[: len(truth) - shift], est[shift:]
            m = ok[: len(truth) - shift] & ok[shift:]
            if m.sum() < 10:
                break
            e = float(np.mean((b[m] - a[m]) ** 2))
            if e < best:
                best, lag = e, shift
        out["wheel_speed"]["lag"] = float(lag * dt)
        out["after"] = after
        return out


def simulate_sensors(plant, controller, x0, sensors: SensorModel, t_end: float = 10.0, dt: float | None = None,
                     substeps: int = 1, disturbance=None, input_offset=None, seed: int = 0,
                     v_ref=None, yaw_rate_ref=None, threads: int | None = None,
                     same_noise: bool = False, lanes: bool | None = None) -> SensorResult:
    """The closed loop at the sensor level (see the module docstring), in the compiled code.

    Parameters
    ----------
    plant : Plant or sequence of Plant
    controller : Controller or sequence of Controller
        Designed at ``dt``; one with a ``balance`` attribute (``nxtosek``) runs its own algorithm.
    x0 : array (6,) or (N, 6)
    sensors : SensorModel or sequence of SensorModel (one per trajectory)
    dt : float, optional
        Control period, s (default: the sensor model's).
    seed : int or sequence of seeds
        Seed of the gyro's noise and random walk (and the accelerometer's noise); or one seed
        (anything ``numpy.random.default_rng`` takes) per trajectory, each its own stream.
    same_noise : bool
        Every trajectory gets the first one's draw of the gyro's noise and walk (and the
        accelerometer's noise), e.g. a margin's candidates that differ only in the disturbance;
        default: one draw per trajectory, in order.
    v_ref, yaw_rate_ref : float or array (n+1,), optional
        Speed [m/s] and turn-rate [rad/s] commands (the balancer's reference).
    threads : int, optional
        Threads the trajectories run on (default: :func:`~twip_codegen.sim.simulate.default_threads`).
    lanes : bool, optional
        On the ``physics`` plant, run 8 trajectories together (``simulate_sensor_lanes`` in
        ``csrc/runtime.c``: the plant in the lane RK4 kernel ``twip_rk4_step_lanes``, the readings
        and the estimator ``twip_estimator_step_lanes`` as structure-of-arrays loops, the law per
        lane).  Default (None): the lanes for a batch of more than one trajectory, as
        :func:`~twip_codegen.sim.simulate.simulate`.  Both paths compute the same numbers bit for bit
        (``tests/test_sensor_lanes.py``), so a trajectory's result depends neither on this choice
        nor on its place in the batch, the batch's size or the threads.
    """
    from ..model.native import PLANT_KINDS, Simulation, as_double_ptr
    from ..model.plant import Plant
    from ..model.stability import unstable_flags
    from .reference import command_samples
    from .simulate import Result, _disturbance, _input_offset, default_threads
    models = list(sensors) if isinstance(sensors, (list, tuple)) else [sensors]
    dt = models[0].period if dt is None else float(dt)
    n_steps = checks.control_steps(t_end, dt)
    substeps = checks.whole(substeps, "substeps", 1, checks.MAX_SUBSTEPS)
    threads = default_threads() if threads is None else checks.whole(threads, "threads", 1, 256)
    if lanes is not None and not isinstance(lanes, (bool, np.bool_)):
        raise InputError(f"lanes = {lanes!r} must be True, False or None (the lanes for a batch)")
    x0 = np.asarray(x0, dtype=float)
    single = x0.ndim == 1
    x0 = np.ascontiguousarray(np.atleast_2d(x0))
    if x0.shape[1:] != (6,) or not np.all(np.isfinite(x0)):
        raise InputError(f"x0 must be 6 finite numbers or (N, 6), got shape {x0.shape}")
    n_traj = len(x0)
    lanes = n_traj > 1 if lanes is None else bool(lanes)
    if n_traj * (n_steps + 1) * 16 > 2e8:
        raise InputError(f"{n_traj} trajectories of {n_steps} steps are too many at once; simulate in smaller batches")
    t = np.arange(n_steps + 1) * dt
    plants = list(plant) if isinstance(plant, (list, tuple)) else [plant]
    controllers = list(controller) if isinstance(controller, (list, tuple)) else [controller]
    for name, seq in (("plant", plants), ("controller", controllers), ("sensors", models)):
        if len(seq) not in (1, n_traj):
            raise InputError(f"{name} must be one or {n_traj}, got {len(seq)}")
    if not all(isinstance(p, Plant) for p in plants) or len({p.model for p in plants}) != 1:
        raise InputError("plant must be Plants of one model")
    laws = [c.law() for c in controllers]
    for law in laws:
        if law.state_size and abs(law.dt - dt) > 1e-12 * dt:
            raise InputError(f"the {law.kind} controller integrates with dt = {law.dt:g} s but the "
                             f"sensor-level period is dt = {dt:g} s; design it with the same dt")
    linear = plants[0].linear
    params = np.ascontiguousarray([p.parameter_vector for p in plants])
    p_stride = int(len(plants) > 1)
    if linear:
        mats = [(*p.linearize(), p.disturbance_matrix) for p in plants]
        A, B, E = (np.ascontiguousarray([m[i] for m in mats]) for i in range(3))
    else:
        A = B = E = None
    structs = [law.to_struct() for law in laws]
    ctrl_array = (type(structs[0]) * len(structs))(*structs)
    # one config and sensor model per trajectory when anything varies
    n_cfg = max(len(plants), len(controllers), len(models))
    pick = lambda seq, i: seq[i if len(seq) > 1 else 0]  # noqa: E731
    cfgs = (BalanceConfig * n_cfg)(*[balance_config(pick(plants, i), pick(controllers, i), pick(models, i), dt)
                                     for i in range(n_cfg)])
    mstructs = (SensorModelStruct * n_cfg)(*[_model_struct(pick(plants, i), pick(models, i)) for i in range(n_cfg)])
    rngs = None
    if isinstance(seed, (list, tuple)):
        # one seed per trajectory: trajectory i draws what it would alone with seed[i] (a study's
        # sample then gets its noise whatever its batch)
        if len(seed) != n_traj or same_noise:
            raise InputError(f"seed: one seed, or one per trajectory ({n_traj}) without same_noise; "
                             f"got {len(seed)} seeds")
        rngs = [np.random.default_rng(s) for s in seed]
    rng = np.random.default_rng(seed if rngs is None else 0)
    if rngs is not None:
        bias = np.ascontiguousarray(np.vstack([gyro_bias(pick(models, i), t, 1, rngs[i]) for i in range(n_traj)]))
    elif same_noise:
        state = rng.bit_generator.state
        draws = []
        for i in range(n_traj):
            rng.bit_generator.state = state      # the same normals, scaled by each model
            draws.append(gyro_bias(pick(models, i), t, 1, rng))
        bias = np.ascontiguousarray(np.vstack(draws))
    else:
        bias = np.ascontiguousarray(np.vstack([gyro_bias(pick(models, i), t, 1, rng) for i in range(n_traj)]))
    accel = None
    if any(m.accelerometer for m in models):
        state = rng.bit_generator.state
        rows = []
        for i in range(n_traj):
            if same_noise:
                rng.bit_generator.state = state
            rows.append((rng if rngs is None else rngs[i]).standard_normal((1, len(t))) * pick(models, i).accel_noise)
        accel = np.ascontiguousarray(np.vstack(rows))
    commands = None
    if v_ref is not None or yaw_rate_ref is not None:
        commands = np.ascontiguousarray(np.column_stack([command_samples(v_ref, t, "v_ref", "m/s"),
                                                         command_samples(yaw_rate_ref, t, "yaw_rate_ref", "rad/s")]))
    dist, d_stride = _disturbance(disturbance, t, n_traj)
    offset, o_stride = _input_offset(input_offset, t, n_traj)
    x = np.empty((n_traj, n_steps + 1, 6))
    u = np.empty((n_traj, n_steps + 1, 2))
    sigma = np.empty((n_traj, n_steps + 1, 2))
    x_hat = np.empty((n_traj, n_steps + 1, 6))
    pwm = np.zeros((n_traj, n_steps + 1, 2), dtype=np.int32)
    status = np.zeros(n_traj, dtype=np.int32)
    fell_step = np.zeros(n_traj, dtype=np.int32)
    sim = Simulation(
        n_traj=n_traj, n_steps=n_steps, substeps=substeps, plant=PLANT_KINDS[plants[0].plant_kind],
        n_threads=threads, lanes=int(lanes), dt=dt, p=as_double_ptr(params), p_stride=p_stride,
        A=as_double_ptr(A), B=as_double_ptr(B), E=as_double_ptr(E), lin_stride=p_stride,
        controller=ctypes.cast(ctrl_array, ctypes.c_void_p), controller_stride=int(len(laws) > 1),
        x0=as_double_ptr(x0), disturbance=as_double_ptr(dist), disturbance_stride=d_stride,
        input_offset=as_double_ptr(offset), input_offset_stride=o_stride,
        reference=None, reference_stride=0, noise=None,
        x_out=as_double_ptr(x), u_out=as_double_ptr(u), sigma_out=as_double_ptr(sigma),
        status_out=status.ctypes.data_as(_I), fell_step=fell_step.ctypes.data_as(_I))
    ss = SensorSimStruct(
        model=ctypes.cast(mstructs, ctypes.c_void_p), model_stride=int(n_cfg > 1),
        config=ctypes.cast(cfgs, ctypes.c_void_p), config_stride=int(n_cfg > 1),
        gyro_bias=as_double_ptr(bias), accel_noise=as_double_ptr(accel), commands=as_double_ptr(commands),
        commands_stride=0, x_hat_out=as_double_ptr(x_hat), pwm_out=pwm.ctypes.data_as(_I))
    _lib().twip_rt_simulate_sensors(ctypes.byref(sim), ctypes.byref(ss))
    fell = fell_step >= 0
    fall_time = np.where(fell, fell_step * dt, np.nan)
    unstable = unstable_flags(plants, dt / substeps, fell)      # a fall told from a divergence
    if single:
        res = Result(t, x[0], u[0], sigma[0], bool(fell[0]),
                     float(fall_time[0]) if fell[0] else None, int(status[0]), None, bool(unstable[0]), substeps)
        return SensorResult(res, x_hat[0], pwm[0], models[0])
    return SensorResult(Result(t, x, u, sigma, fell, fall_time, status, None, unstable, substeps),
                        x_hat, pwm, models)


def read_sensors(plant, sensors: SensorModel, x, bias: float, accel_noise: float = 0.0) -> dict:
    """The compiled sensor model (``twip_rt_read_sensors``) at one state: gyro, encoders, battery."""
    m = _model_struct(plant, sensors)
    out = Sensors()
    xs = np.ascontiguousarray(x, dtype=float)
    _lib().twip_rt_read_sensors(ctypes.byref(m), xs.ctypes.data_as(_D), float(bias), float(accel_noise),
                                ctypes.byref(out))
    return {"gyro": out.gyro, "encoder": list(out.encoder), "battery": out.battery, "accel_pitch": out.accel_pitch}


class Balancer:
    """One compiled ``twip_balancer`` (double), for tests and tools: :meth:`step` a reading."""

    def __init__(self, plant, controller, sensors: SensorModel, dt: float | None = None):
        dt = sensors.period if dt is None else dt
        lib = _lib()
        self._buf = ctypes.create_string_buffer(lib.twip_rt_balancer_size())
        self._cfg = balance_config(plant, controller, sensors, dt)
        self._law = controller.law().to_struct()
        self.init_status = lib.twip_rt_balancer_init(self._buf, ctypes.byref(self._cfg), ctypes.byref(self._law))

    def step(self, gyro, encoder_l, encoder_r, battery_mv, accel_pitch=0.0, speed=0.0, turn_rate=0.0):
        """One period: returns ``(status, pwm [2], volts [2], x_hat [6])``."""
        s = Sensors(gyro, (ctypes.c_double * 2)(encoder_l, encoder_r), battery_mv, accel_pitch)
        c, a = Commands(speed, turn_rate), Actuators()
        xh = np.zeros(6)
        status = _lib().twip_rt_balancer_step(self._buf, ctypes.byref(s), ctypes.byref(c), ctypes.byref(a),
                                              xh.ctypes.data_as(_D))
        return status, list(a.pwm), list(a.volts), xh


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


@dataclass(frozen=True)
class SensorLaw:
    """A compiled law with the sensor-level algorithm of its controller (``balance``, e.g.
    nxtOSEK's own), picklable for a study's workers."""

    compiled: object
    balance: dict | None = None

    def law(self):
        return self.compiled
