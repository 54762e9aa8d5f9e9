"""What a closed-loop simulation is asked for and what it gives: :class:`SimulateRequest` (the
options of ``twip simulate``, as values with units), :class:`SimulateOutcome` (the run, its
metrics and its JSON), and the readers of the option texts that several commands share
(``--input-offset``, ``--push``, ``--wheel-force``, ``--noise``, ``--v-ref``/``--yaw-rate-ref``,
``--sensors``/``--sensor``).

The request is run by :func:`twip_codegen.control.requests.run_simulate` (it designs the named
controller, which this room does not import).  Every refusal is an :class:`InputError` that
names the option it reads (``--t-end``), word for word as the command line says it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..core import checks
from ..core.defaults import DEFAULT_DT, DEFAULT_SURFACE, DEFAULT_T_END, DEFAULT_X0
from ..core.errors import InputError
from ..core.parse import parse_vector
from ..model.generated import STATE_NAMES
from .driving import TRACKING_AFTER

if TYPE_CHECKING:
    from ..model.plant import Plant
    from ..model.robot import Robot
    from .simulate import Result

__all__ = ["SimulateRequest", "SimulateOutcome", "parse_input_offset",
           "parse_forces", "parse_noise", "parse_commands", "sensor_model"]


def parse_input_offset(text: str | None):
    """``--input-offset VL,VR[,T[,D]]`` -> a function of t (V from T s on, for D s), or None."""
    if not text:
        return None
    parts = text.split(",")
    if len(parts) not in (2, 3, 4):
        raise InputError(f"--input-offset must be VL,VR, VL,VR,T or VL,VR,T,D (volts, volts, start s, "
                         f"duration s), got {text!r}")
    values = parse_vector(text, len(parts), "--input-offset")
    volts, start = values[:2].copy(), (float(values[2]) if len(values) >= 3 else 0.0)
    duration = float(values[3]) if len(values) == 4 else math.inf
    if start < 0:
        raise InputError(f"--input-offset start T = {start:g} s must be >= 0")
    if not duration > 0:
        raise InputError(f"--input-offset duration D = {duration:g} s must be > 0")
    zero = np.zeros(2)
    return lambda t: volts if start <= t < start + duration else zero


def parse_forces(push: str | None, wheel_force: str | None) -> tuple[tuple, tuple]:
    """``--push`` and ``--wheel-force`` (F N, start s, duration s each) -> two tuples; none: no force
    (the robustness study and ``simulate`` read them alike)."""
    return (tuple(parse_vector(push, 3, "--push")) if push else (0.0, 1.0, 0.1),
            tuple(parse_vector(wheel_force, 3, "--wheel-force")) if wheel_force else (0.0, 0.0, math.inf))


def parse_noise(text: str | None) -> tuple:
    """``--noise``: six non-negative standard deviations (SI units, state order); none: zeros."""
    if not text:
        return (0.0,) * 6
    noise = parse_vector(text, 6, "--noise")
    if np.any(noise < 0):
        raise InputError(f"--noise must be 6 non-negative standard deviations, got {text!r}")
    return tuple(noise)


def parse_commands(v_text: str | None, w_text: str | None):
    """``--v-ref`` and ``--yaw-rate-ref`` -> ``(v_ref, yaw_rate_ref, schedule path or None)``.

    Each is a constant (m/s, rad/s) or a schedule file (TOML or CSV of time s, v m/s, w rad/s;
    :func:`twip_codegen.sim.reference.load_schedule`).  A file given to one option sets both commands
    from its columns unless the other option is given too.  ``(None, None, None)`` if neither.
    """
    from .reference import load_schedule
    values, schedule = {}, None
    for key, text, option, unit in (("v", v_text, "--v-ref", "m/s"), ("w", w_text, "--yaw-rate-ref", "rad/s")):
        if text is None:
            continue
        try:
            number = float(text)
        except ValueError:
            number = None
        if number is not None:
            if not math.isfinite(number):
                raise InputError(f"{option} = {text} must be a finite number in {unit}, or a schedule file")
            values[key] = number
            continue
        loaded = load_schedule(text)
        values[key] = loaded.column(key)
        schedule = schedule or (text, loaded)
    if schedule is not None:
        for key in ("v", "w"):
            values.setdefault(key, schedule[1].column(key))
    return values.get("v"), values.get("w"), (schedule[0] if schedule else None)


def sensor_model(spec: str | None, robot, overrides=None, dt: float | None = None):
    """``--sensors SPEC`` with ``--sensor KEY=VALUE`` overrides -> ``(sensor model or None, dt)``.

    ``spec`` is ``ideal`` (None: the full state), ``nxt``, ``robot`` (the ``[sensors]`` table of
    ``robot``, a preset name or TOML file) or a TOML file (:func:`.sensors.load_sensors`).  ``dt``
    (s): the control period given, or when None the sensor model's period (else 0.001 s).
    """
    if spec in (None, "ideal") and not overrides:    # the full state: no sensor code to load
        model = None
    else:
        from ..model.robot import load_robot
        from .sensor_model import load_sensors
        model = load_sensors(spec, load_robot(robot) if spec == "robot" else None, overrides)
    if dt is None:
        dt = model.period if model is not None else DEFAULT_DT
    checks.control_period(dt, "--dt" if model is None else "the sensors' period")
    return model, dt


@dataclass
class SimulateRequest:
    """One closed-loop simulation: ``twip simulate``'s options as values.

    Vectors (``x0``, ``input_offset``, ``push``, ``wheel_force``, ``noise``) are the command
    line's comma-separated texts or sequences of numbers; they are read and refused alike
    (:func:`vector_text`).  Run it with :func:`twip_codegen.control.requests.run_simulate`.

    Attributes
    ----------
    robot : str or Robot
        Preset name or robot TOML file.
    model : str
        The plant (:data:`twip_codegen.model.plant.MODELS`); controllers are designed on
        ``physics-linear`` for the nonlinear ones.
    controller : str
        A registered controller's name (:func:`twip_codegen.control.controller_names`).
    surface : str
        The sliding surface of smc, ismc, sta: ``robust``, ``designed``, ``paper`` or a surface file.
    x0 : str or sequence of float
        Initial state, 6 numbers, SI units (m, m/s, rad, rad/s, rad, rad/s).
    t_end : float
        Duration, s.
    dt : float or None
        Control period, s; None: 0.001 s, or the sensor model's period with ``sensors``.
    substeps : int or None
        RK4 steps per control period; None: stable for the plant's fastest eigenvalue.
    voltage_limit : float or None
        Motor voltage limit, V; None: the robot's.  Every law is designed for it.
    sensors : str
        ``ideal`` (the full state), ``nxt``, ``robot`` or a TOML file with ``[sensors]``.
    sensor : sequence of str or None
        ``KEY=VALUE`` overrides of the ``[sensors]`` keys.
    input_offset : str or sequence of float or None
        ``VL,VR[,T[,D]]``: volts added to the motor voltages after the saturation, from T s on for D s.
    push : str or sequence of float or None
        Horizontal force on the chassis: F N, start s, duration s.
    wheel_force : str or sequence of float or None
        Horizontal force on both wheels: F N, start s, duration s.
    noise : str or sequence of float or None
        Standard deviation of each measured state, 6 numbers, SI units.
    seed : int
        Seed of ``noise`` and of the sensors' noise and drift.
    v_ref : str or float or None
        Forward-speed command, m/s, or a schedule file (TOML or CSV of t s, v m/s, w rad/s).
    yaw_rate_ref : str or float or None
        Yaw-rate command, rad/s (> 0 turns left), or a schedule file.
    tracking_after : float
        The tracking errors are measured from this time on, s.
    estimator : str
        With ``sensors``: ``own``, ``toolkit`` or ``nxtosek`` (``DesignOptions.estimator``).
    tuning : str
        With ``sensors``: ``loop`` (the law re-tuned and certified for the loop that runs,
        :func:`twip_codegen.control.realloop.tune`) or ``state`` (the full-state design as it is).
    json_output : bool
        The outcome will be written as JSON (``--json``): counted in the memory estimate.
    csv : str or None
        Write t, x, u, sigma as CSV to this file.
    mat : str or None
        Write the result, the design model (A, B, E) and the law to this MATLAB ``.mat`` file.
    """

    robot: str | Robot = "nxtway-gs"
    model: str = "physics"
    controller: str = "smc"
    surface: str = DEFAULT_SURFACE
    x0: str | Sequence[float] = DEFAULT_X0
    t_end: float = DEFAULT_T_END
    dt: float | None = None
    substeps: int | None = None
    voltage_limit: float | None = None
    sensors: str = "ideal"
    sensor: Sequence[str] | None = None
    input_offset: str | Sequence[float] | None = None
    push: str | Sequence[float] | None = None
    wheel_force: str | Sequence[float] | None = None
    noise: str | Sequence[float] | None = None
    seed: int = 0
    v_ref: str | float | None = None
    yaw_rate_ref: str | float | None = None
    tracking_after: float = TRACKING_AFTER
    estimator: str = "own"
    tuning: str = "loop"
    json_output: bool = False
    csv: str | None = None
    mat: str | None = None

    def __post_init__(self):
        # The numbers and flags of the Python API checked as the command line's (issue 34:
        # dt=True ran as 1 s, a negative seed was numpy's ValueError); vectors and files are
        # read, and refused, by run_simulate.
        checks.positive(self.t_end, "--t-end", "s")
        if self.dt is not None:
            checks.control_period(self.dt, "--dt")
        if self.substeps is not None:
            checks.whole(self.substeps, "--substeps", 1, checks.MAX_SUBSTEPS)
        if self.voltage_limit is not None:
            checks.voltage_limit(self.voltage_limit, "--voltage-limit")
        checks.seed(self.seed, "--seed")
        checks.real(self.tracking_after, "--tracking-after", "s", minimum=0.0)
        checks.flag(self.json_output, "json_output")


@dataclass
class SimulateOutcome:
    """A simulation's run and what is reported of it (:meth:`to_dict`, :meth:`to_json`).

    Attributes
    ----------
    request : SimulateRequest
        What was asked.
    plant, design : Plant
        The simulated plant and the model the controller was designed on.
    controller : Controller
        The designed controller.
    result : Result
        The run (:class:`twip_codegen.sim.simulate.Result`): t s, x SI units, u V, sigma.
    dt : float
        The control period used, s.
    metrics : dict
        :func:`twip_codegen.sim.metrics.response_metrics` of the run.
    tracking : dict or None
        :func:`twip_codegen.sim.driving.tracking_metrics` from ``after`` s on, with commands.
    after : float
        Start of the tracking errors, s.
    outcome : dict
        ``outcome`` (``up``, ``fell`` or ``diverged``: :func:`twip_codegen.model.stability.outcome`),
        ``controller_status`` (1: a non-finite measurement met, 0 V applied) and ``substeps``.
    sensors : dict or None
        :func:`twip_codegen.sim.sensor_summary.sensor_summary` of a sensor-level run.
    schedule : str or None
        The schedule file of the commands, if one.
    written : list of (str, str)
        The files written (path, what they hold).
    """

    request: SimulateRequest
    plant: Plant
    design: Plant
    controller: object
    result: Result
    dt: float
    metrics: dict
    tracking: dict | None
    after: float
    outcome: dict
    sensors: dict | None = None
    schedule: str | None = None
    written: list = field(default_factory=list)
    sensor_run: object = None       # the SensorResult of a sensor-level run (twip simulate --log-out)

    def lean_and_path(self) -> dict:
        """``peak_lean`` (max |theta_p| over the run, rad, up to a fall) and, for ``physics-3d``,
        ``path``: the axle midpoint on the floor, ``x``/``y`` in m from (0, 0) by quadrature of
        ``Xr_dot`` along the heading ``delta`` (:func:`twip_codegen.sim.animation.planar_path`)."""
        from .animation import planar_path
        res = self.result
        ok = np.all(np.isfinite(res.x), axis=1)
        out = {"peak_lean": float(np.max(np.abs(res.x[ok, 2]))) if ok.any() else None}
        if self.request.model == "physics-3d":
            px, py = planar_path(res.t[ok], res.x[ok])
            out["path"] = {"x": px, "y": py, "unit": "m"}
        return out

    def to_dict(self, series: bool = True) -> dict:
        """What ``simulate --json`` prints, before :func:`twip_codegen.core.jsonio.json_safe`: the
        summary first (outcome, metrics, final state, controller, tracking, sensors), then the time
        series (``reference`` with ``x_ref`` and ``u_ff``, ``path``, then ``t``, ``x``, ``u``,
        ``sigma``), which ``series=False`` leaves out (``--no-series``)."""
        from .metrics import boundary_layer_of, outside_layer_fraction
        res, ctrl, req = self.result, self.controller, self.request
        layer = boundary_layer_of(ctrl)
        summary = ctrl.summary()
        controller = {"name": ctrl.name, "C": summary.get("C"),
                      "reaching_gain": summary.get("reaching_gain"),
                      "boundary_layer": summary.get("boundary_layer"), "K": summary.get("K"),
                      "A": summary.get("A"), "B": summary.get("B"),
                      "voltage_limit": summary.get("voltage_limit"), **summary}
        extra = self.lean_and_path()
        path = extra.pop("path", None)
        out = {
            "fell": res.fell, "fall_time": res.fall_time, "status": res.status, **self.outcome,
            "metrics": self.metrics,
            "final": {"Xr": res.x[-1, 0], "theta_p": res.x[-1, 2], "delta": res.x[-1, 4]},
            "model": req.model, **extra,
            "controller": controller,
            **({"tracking": self.tracking} if self.tracking is not None else {}),
            "sliding": {"eigenvalues": list(getattr(ctrl, "eigenvalues", [])),
                        "stable": bool(getattr(ctrl, "stable", False)),
                        "reaching": ctrl.reaching() if hasattr(ctrl, "reaching") else None,
                        "boundary_layer": layer,
                        "outside_layer_fraction": outside_layer_fraction(res.sigma, layer)},
            **({"sensors": self.sensors} if self.sensors is not None else {}),
            "samples": len(res.t)}
        if self.tracking is not None:
            out["reference"] = {"v_ref": req.v_ref, "yaw_rate_ref": req.yaw_rate_ref, "schedule": self.schedule}
            if series:
                out["reference"].update(x_ref=res.reference[:, :6], u_ff=res.reference[:, 6:])
        if series:
            if path is not None:
                out["path"] = path
            out.update(t=res.t, x=res.x, u=res.u, sigma=res.sigma)
        return out

    def series_bytes(self) -> int:
        """About how many bytes the time series add to :meth:`to_json` (22 per number: what orjson
        writes for the states of a 10 s run, 2.4 MB for its 10001 samples of 11 numbers)."""
        per_sample = 11 + (8 if self.tracking is not None else 0) + (2 if self.request.model == "physics-3d" else 0)
        return 22 * per_sample * len(self.result.t)

    def to_json(self, series: bool = True) -> str:
        """:meth:`to_dict` as strict JSON (:func:`twip_codegen.core.jsonio.encode`): inf and NaN are
        null (``fall_time`` of a run that stayed up)."""
        from ..core.jsonio import encode
        return encode(self.to_dict(series)).decode()

    def write_csv(self, path: str) -> None:
        """t, x, u, sigma as CSV (a header row, then one row per sample), atomically."""
        from ..core import files
        res = self.result
        header = "t," + ",".join(STATE_NAMES) + ",V_L,V_R,sigma_1,sigma_2"
        table = np.column_stack([res.t, res.x, res.u, res.sigma])
        with files.atomic_file(path, "--csv") as tmp:
            np.savetxt(tmp, table, delimiter=",", header=header, comments="", fmt="%.10g")
