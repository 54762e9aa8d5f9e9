"""Sensor-level control: the closed loop at the sensor level in the compiled code.

The robot's sensors and actuators are a :class:`~twip_codegen.sim.sensor_model.SensorModel`
(:mod:`twip_codegen.sim.sensor_model`: a ``[sensors]`` table or a preset, ``nxt`` or ``ideal``);
the estimator's gains and the balancer's configuration follow stated rules
(:mod:`twip_codegen.sim.estimator`); the C structs are mirrored in
:mod:`twip_codegen.sim.sensor_ctypes`.  Their names are kept importable from here.

:func:`simulate_sensors` runs the closed loop in C (``csrc/runtime.c``:
``twip_rt_simulate_sensors``): each period the true state becomes readings
(``twip_rt_read_sensors``), ``twip_balancer_step`` (``generated/c/twip_balance.c``: the estimator of
``derive/laws/estimator.py``, the controller's law, the battery compensation and the quantisation)
gives PWM, and the plant gets its volts ``delay`` periods later; a batch runs 8 trajectories
together by default (the lanes: the same numbers bit for bit).  Python samples the gyro's
noise and drift (numpy, one seed) and designs the estimator (:func:`estimator_design`).
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass

import numpy as np

from ..core import checks
from ..core.errors import InputError

# A name imported ``as`` itself is not used here: it is kept importable from here (sensors.name).
from .estimator import EstimatorDesign as EstimatorDesign
from .estimator import balance_config, estimator_design
from .estimator import nxtosek_gains as nxtosek_gains
from .sensor_ctypes import _D, _I, Actuators, BalanceConfig, Commands, SensorModelStruct, Sensors, SensorSimStruct, _lib
from .sensor_ctypes import layout as layout
from .sensor_model import (
    NXTOSEK_BATTERY_GAIN,
    NXTOSEK_BATTERY_OFFSET,
    SENSOR_PRESETS,
    SensorModel,
    load_sensors,
    sensors_for,
)
from .sensor_model import ROBOT_SENSORS as ROBOT_SENSORS
from .sensor_model import SENSOR_ERROR_BOX as SENSOR_ERROR_BOX
from .sensor_model import sample_sensor_errors as sample_sensor_errors
from .sensor_model import sensors_from_table as sensors_from_table

__all__ = ["SensorModel", "SENSOR_PRESETS", "load_sensors", "sensors_for", "estimator_design",
           "balance_config", "simulate_sensors", "SensorResult", "read_sensors", "Balancer",
           "NXTOSEK_BATTERY_GAIN", "NXTOSEK_BATTERY_OFFSET"]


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
    h = np.diff(t, prepend=t[0])                  # the true time since the last sample (a schedule's)
    out = np.full((n_traj, n), sensors.gyro_offset) + sensors.gyro_drift * t
    if sensors.gyro_walk > 0:
        steps = rng.standard_normal((n_traj, n)) * np.sqrt(h) * sensors.gyro_walk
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
                     substeps: int | None = None, disturbance=None, input_offset=None, seed: int = 0,
                     v_ref=None, yaw_rate_ref=None, threads: int | None = None,
                     same_noise: bool = False, lanes: bool | None = None, periods=None) -> SensorResult:
    """The closed loop at the sensor level (see the module docstring), in the compiled code.

    Parameters
    ----------
    plant : Plant or sequence of Plant
    controller : Controller or sequence of Controller
        Designed at ``dt``; one with a ``balance`` attribute (``nxtosek``) runs its own algorithm.
    x0 : array (6,) or (N, 6)
    sensors : SensorModel or sequence of SensorModel (one per trajectory)
    dt : float, optional
        Control period, s (default: the sensor model's): the period the balancer assumes.
    substeps : int, optional
        RK4 steps per period of the plant (default: the toolkit's rule,
        :func:`~twip_codegen.sim.simulate.integration_substeps`, at the longest true period, as
        :func:`~twip_codegen.sim.simulate.simulate` uses).
    periods : array (n_steps,) or (N, n_steps), optional
        The true time from each call to the next, s (a schedule of
        :func:`twip_codegen.sim.timing.schedule`: a late or early task, overruns), one for the
        whole batch or one per trajectory (several periods and overrun patterns in one batch, in
        the lanes too: each lane integrates its own step); the plant runs that long while the
        balancer assumes ``dt``.  The run is ``t_end / dt`` calls and ``t`` is the true time of
        each call, shape (n+1,), or (N, n+1) with a schedule per trajectory.  Default: ``dt``
        every period.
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
    x0 = np.asarray(x0, dtype=float)
    n_rows = len(x0) if x0.ndim == 2 else 1
    if periods is not None:
        periods = np.asarray(periods, dtype=float)
        periods = np.ascontiguousarray(periods if periods.ndim == 2 else periods.reshape(-1))
        if periods.shape not in ((n_steps,), (n_rows, n_steps)) or not np.all(np.isfinite(periods)) \
                or not np.all(periods > 0):
            raise InputError(f"periods must be {n_steps} finite true periods > 0 s (one per call of the "
                             f"{t_end:g} s / {dt:g} s run), or ({n_rows}, {n_steps}) of them (one schedule "
                             f"per trajectory), got shape {periods.shape}")
    own_periods = periods is not None and periods.ndim == 2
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
    if periods is None:
        t = np.arange(n_steps + 1) * dt
    else:                                # the true time of each call; a row per trajectory with own_periods
        t = np.concatenate([np.zeros(periods.shape[:-1] + (1,)), np.cumsum(periods, axis=-1)], axis=-1)
    rows_t = t if own_periods else t[None]                      # trajectory i's times: rows_t[i or 0]
    plants = list(plant) if isinstance(plant, (list, tuple)) else [plant]
    if substeps is None:                 # the toolkit's one rule (simulate's), at the longest true period
        from .simulate import integration_substeps
        substeps = integration_substeps(plants, dt if periods is None else float(periods.max()))
    substeps = checks.whole(substeps, "substeps", 1, checks.MAX_SUBSTEPS)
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
        bias = np.ascontiguousarray(np.vstack([gyro_bias(pick(models, i), pick(rows_t, i), 1, rngs[i])
                                               for i in range(n_traj)]))
    elif same_noise:
        state = rng.bit_generator.state
        draws = []
        for i in range(n_traj):
            rng.bit_generator.state = state      # the same normals, scaled by each model
            draws.append(gyro_bias(pick(models, i), pick(rows_t, i), 1, rng))
        bias = np.ascontiguousarray(np.vstack(draws))
    else:
        bias = np.ascontiguousarray(np.vstack([gyro_bias(pick(models, i), pick(rows_t, i), 1, rng)
                                               for i in range(n_traj)]))
    accel = None
    if any(m.accelerometer for m in models):
        state = rng.bit_generator.state
        rows = []
        for i in range(n_traj):
            if same_noise:
                rng.bit_generator.state = state
            draw = (rng if rngs is None else rngs[i]).standard_normal((1, n_steps + 1))
            rows.append(draw * pick(models, i).accel_noise)
        accel = np.ascontiguousarray(np.vstack(rows))
    commands, c_stride = None, 0
    if v_ref is not None or yaw_rate_ref is not None:
        commands = np.ascontiguousarray([np.column_stack([command_samples(v_ref, ti, "v_ref", "m/s"),
                                                          command_samples(yaw_rate_ref, ti, "yaw_rate_ref", "rad/s")])
                                         for ti in rows_t])
        c_stride = int(own_periods)
    dist, d_stride = _sampled(_disturbance, disturbance, rows_t, n_traj)
    offset, o_stride = _sampled(_input_offset, input_offset, rows_t, n_traj)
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
        commands_stride=c_stride, x_hat_out=as_double_ptr(x_hat), pwm_out=pwm.ctypes.data_as(_I),
        periods=as_double_ptr(periods), periods_stride=int(own_periods))
    _lib().twip_rt_simulate_sensors(ctypes.byref(sim), ctypes.byref(ss))
    fell = fell_step >= 0
    at = np.clip(fell_step, 0, n_steps)
    fall_time = np.where(fell, t[np.arange(n_traj), at] if own_periods else t[at], np.nan)
    h = dt if periods is None else float(periods.max())
    unstable = unstable_flags(plants, h / substeps, fell)      # a fall told from a divergence
    if single:
        res = Result(t[0] if own_periods else t, x[0], u[0], sigma[0], bool(fell[0]),
                     float(fall_time[0]) if fell[0] else None, int(status[0]), None, bool(unstable[0]), substeps)
        return SensorResult(res, x_hat[0], pwm[0], models[0])
    return SensorResult(Result(t, x, u, sigma, fell, fall_time, status, None, unstable, substeps),
                        x_hat, pwm, models)


def _sampled(sample, value, rows_t, n_traj):
    """A disturbance or input offset sampled at each trajectory's times: ``sample(value, t, n_traj)``
    (:func:`~twip_codegen.sim.simulate._disturbance`, ``_input_offset``) once, or with a schedule
    per trajectory and a function of t, once per trajectory (stride 1)."""
    if len(rows_t) == 1 or not callable(value):
        return sample(value, rows_t[0], n_traj)
    return np.ascontiguousarray([sample(value, ti, 1)[0] for ti in rows_t]), 1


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


@dataclass(frozen=True)
class SensorLaw:
    """A compiled law with the sensor-level algorithm of its controller (``balance``, e.g.
    nxtOSEK's own), picklable for a study's workers."""

    compiled: object
    balance: dict | None = None

    def law(self):
        return self.compiled
