"""Runs that design a controller first: a closed-loop simulation of a named controller
(:func:`run_simulate` of a :class:`~twip_codegen.sim.requests.SimulateRequest`) and the robust
sliding-mode design (:class:`DesignRequest`, :func:`run_design`).

These are the commands ``twip simulate`` and ``twip design`` without argparse: the command line
builds the request from its options and renders the outcome.  Every refusal is an
:class:`InputError` naming the option it reads, in the order the command line checks them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..core import checks, files
from ..core.defaults import DEFAULT_RATE, DEFAULT_SPREAD, DEFAULT_X0
from ..core.errors import InputError
from ..core.parse import parse_vector, vector_text
from ..core.progress import NULL
from ..sim.disturbance import disturbance_forces
from ..sim.requests import (
    SimulateOutcome,
    SimulateRequest,
    parse_commands,
    parse_forces,
    parse_input_offset,
    parse_noise,
    sensor_model,
)

if TYPE_CHECKING:
    from ..model.robot import Robot
    from .smc import SlidingMode

__all__ = ["SimulateRequest", "SimulateOutcome", "run_simulate", "DesignRequest", "DesignOutcome",
           "run_design", "poles_text"]


def _build_controller(name: str, plant, surface: str, dt: float, u_max: float | None = None,
                      estimator: str = "own"):
    from . import DesignOptions, build
    return build(name, plant, DesignOptions(surface=surface, dt=dt, u_max=u_max, estimator=estimator))


def _outcome(res) -> dict:
    """How one run ended: ``up``, ``fell`` or ``diverged`` (a numeric blow-up:
    :func:`twip_codegen.model.stability.outcome`); the controller's status (``Result.status``; 1: it
    met a non-finite measurement and applied 0 V); the RK4 substeps per period used."""
    from ..model.stability import outcome
    return {"outcome": outcome(res.x, res.fell, res.integration_unstable),
            "controller_status": int(res.status), "substeps": int(res.substeps)}


def run_simulate(request: SimulateRequest) -> SimulateOutcome:
    """Design ``request.controller`` and simulate it (``twip simulate``): the full-state loop
    (:func:`twip_codegen.sim.simulate.simulate`) or, with ``request.sensors``, the sensor-level one
    (:func:`twip_codegen.sim.sensors.simulate_sensors`); writes ``request.csv`` and ``request.mat``.

    Every output file is checked before the work.  Raises :class:`InputError` on a bad request.
    """
    from ..core.resources import simulate_memory
    from ..model.plant import Plant
    from ..sim.driving import tracking_metrics
    from ..sim.metrics import response_metrics
    from ..sim.simulate import simulate
    req = request
    x0 = parse_vector(vector_text(req.x0), 6, "--x0")
    sensors, dt = sensor_model(req.sensors, req.robot, req.sensor, req.dt)     # the sensors' period if no dt
    n_steps = checks.control_steps(req.t_end, dt, "--t-end", "--dt")
    commands = req.v_ref is not None or req.yaw_rate_ref is not None
    checks.memory(simulate_memory(n_steps, req.json_output, commands, req.model),
                  f"twip simulate of {n_steps} steps" + (" with --json" if req.json_output else ""),
                  "shorten --t-end, lower --rate" + (", or write --csv instead of --json" if req.json_output else ""))
    v_ref, w_ref, schedule = parse_commands(*(None if v is None else str(v)       # before the design
                                              for v in (req.v_ref, req.yaw_rate_ref)))
    after = checks.real(req.tracking_after, "--tracking-after", "s", minimum=0.0)
    for option, path in (("--csv", req.csv), ("--mat", req.mat)):
        if path:
            files.output_file(path, option)        # every output before the work, not after it
    plant = Plant(req.robot, model=req.model)
    design = Plant(plant.robot, "physics-linear" if not plant.linear else req.model)
    if not (np.isfinite(dt) and dt > 0):
        raise InputError(f"--dt = {dt} s must be a positive number")
    push, wheel_force = parse_forces(vector_text(req.push), vector_text(req.wheel_force))
    noise_std = parse_noise(vector_text(req.noise))
    u_max = None if req.voltage_limit is None else checks.real(req.voltage_limit, "--voltage-limit", "V",
                                                                finite=False)
    if u_max is not None and not u_max > 0:
        raise InputError(f"--voltage-limit = {u_max:g} V must be > 0")
    def in_reach():                                # a robot no law can hold: say so, not "fell"
        if req.controller != "none":
            checks.motors_in_reach(plant.robot.name, plant.robot.parameters,
                                   plant.robot.voltage_limit if u_max is None else u_max)
    if u_max is None:                              # the robot's own limit: before the design
        in_reach()
    cert = None
    if sensors is None and req.estimator != "own":
        raise InputError(f"--estimator {req.estimator} acts at the sensor level: add --sensors nxt, robot or FILE")
    if sensors is not None and req.tuning not in ("loop", "state"):
        raise InputError(f"--tuning {req.tuning!r} must be loop (the law re-tuned and certified for the loop "
                         "that runs) or state (the full-state design as it is)")
    if sensors is not None:
        from dataclasses import replace

        from ..sim.sensor_model import checked_sensors
        from . import DesignOptions
        from .realloop import certify, tune
        loop = sensors if abs(dt - sensors.period) <= 1e-12 * dt else checked_sensors(replace(sensors, period=dt),
                                                                                         "--rate with --sensors")
        if req.tuning == "loop":
            ctrl, cert = tune(req.controller, design, loop, DesignOptions(surface=req.surface, dt=dt, u_max=u_max,
                                                                          estimator=req.estimator))
        else:                                   # the full-state design as it is, and what it lacks
            ctrl = _build_controller(req.controller, design, req.surface, dt, u_max, req.estimator)
            cert = None if req.controller == "none" else certify(req.controller, ctrl, design, loop, full=False)
    else:
        ctrl = _build_controller(req.controller, design, req.surface, dt, u_max)
    if u_max is not None:                          # a limit given: after the design has checked it
        in_reach()
    t = np.arange(n_steps + 1) * dt
    forces = disturbance_forces(push, wheel_force, t)
    offset = vector_text(req.input_offset)
    if sensors is not None:
        if forces.any() or any(noise_std) or req.substeps is not None:
            raise InputError("--push, --wheel-force, --noise and --substeps act on the full-state simulation; "
                             "with --sensors the sensors' own noise and drift apply: leave them out")
        from ..sim.sensor_summary import sensor_summary
        from ..sim.sensors import estimator_design, simulate_sensors
        sr = simulate_sensors(plant, ctrl, x0, sensors, t_end=req.t_end, dt=dt, input_offset=parse_input_offset(offset),
                              seed=req.seed, v_ref=v_ref, yaw_rate_ref=w_ref)
        design_e = estimator_design(plant, sensors, dt, getattr(ctrl, "speed_filter_phase", None))
        res, sensor_info = sr.result, sensor_summary(sr, design_e)
        sensor_info["certificate"] = None if cert is None else cert.summary()
    else:
        sensor_info = None
        noise = (np.random.default_rng(req.seed).standard_normal((1, n_steps, 6)) * np.asarray(noise_std)
                 if any(noise_std) else None)
        res = simulate(plant, ctrl, x0, t_end=req.t_end, dt=dt, substeps=req.substeps,
                       disturbance=forces if forces.any() else None, noise=noise,
                       input_offset=parse_input_offset(offset), v_ref=v_ref, yaw_rate_ref=w_ref)
    out = SimulateOutcome(request=req, plant=plant, design=design, controller=ctrl, result=res, dt=dt,
                          metrics=response_metrics(res),
                          tracking=tracking_metrics(res, after) if res.reference is not None else None,
                          after=after, outcome=_outcome(res), sensors=sensor_info, schedule=schedule,
                          sensor_run=sr if sensors is not None else None)
    if req.csv:
        out.write_csv(req.csv)
    if req.mat:
        from ..sim.interop import save_mat
        save_mat(req.mat, results={"result": res}, plants={"design_model": design},
                 controllers={"controller": ctrl})
    out.written = [(path, what) for path, what in ((req.csv, "t, x, u, sigma (CSV)"),
                                                   (req.mat, "the result, A/B/E and the law (MATLAB)")) if path]
    return out


@dataclass
class DesignRequest:
    """The robust sliding-mode design for sampled control over a parameter box (``twip design``).

    Attributes
    ----------
    robot : str or Robot
        Preset name or robot TOML file.
    spread : float or None
        Each parameter in 1 +- spread (relative); None: 0.2, or the box of ``distributions``.
    distribution : str or None
        TOML file: ``[key] spread = s`` (uniform) or ``sigma = s`` (normal, relative), read by
        :func:`run_design` unless ``distributions`` is given; its name goes into the surface
        file's header.
    distributions : mapping or None
        Per parameter key ``{"spread": s}`` or ``{"sigma": s}`` (relative; box +-3 sigma); None:
        :func:`twip_codegen.control.distributions.load_distributions` of ``distribution``.
    rate : float
        Controller rate, Hz.
    voltage_limit : float or None
        Motor voltage limit, V; None: the robot's.
    x0 : str or sequence of float
        Initial state of the nominal response, 6 numbers, SI units.
    equivalent_control : str
        ``sampled`` (exact through the zero-order hold) or ``continuous`` (the paper's eq. (19)).
    out : str or None
        Write the surface file (TOML) that ``--surface FILE`` loads.
    """

    robot: str | Robot = "nxtway-gs"
    spread: float | None = None
    distribution: str | None = None
    distributions: Mapping | None = None
    rate: float = DEFAULT_RATE
    voltage_limit: float | None = None
    x0: str | Sequence[float] = DEFAULT_X0
    equivalent_control: str = "sampled"
    out: str | None = None


@dataclass
class DesignOutcome:
    """A robust design: the controller, its report and its check on fresh robots.

    Attributes
    ----------
    request : DesignRequest
        What was asked.
    controller : SlidingMode
        The designed controller; its ``design_report`` is the
        :class:`~twip_codegen.control.smc_design.RobustDesign`.
    report : dict
        ``design_report.summary()`` with ``robot`` (its name) and ``check``
        (:func:`~twip_codegen.control.smc_design.check_design`): what ``--json`` prints.
    spread : float
        The box's relative spread used.
    """

    request: DesignRequest
    controller: SlidingMode
    report: dict
    spread: float

    def to_json(self) -> str:
        """:attr:`report` as strict JSON (inf and NaN as null)."""
        from ..core.jsonio import dumps
        return dumps(self.report)


def poles_text(poles, digits: int = 4, real_below: float = 1e-9) -> str:
    """Poles as ``a``, or ``a+bj`` when ``|b| > real_below``, ``digits`` significant digits,
    comma-separated (``twip design``: 4; the report: 3)."""
    return ", ".join(f"{z.real:.{digits}g}{z.imag:+.{digits}g}j" if abs(z.imag) > real_below
                     else f"{z.real:.{digits}g}" for z in np.asarray(poles, complex))


def run_design(request: DesignRequest, progress=NULL) -> DesignOutcome:
    """Design over the box (:meth:`~twip_codegen.control.smc.SlidingMode.robust`), check it on
    fresh robots, and write ``request.out`` (checked before the design).  ``progress``: a
    :class:`~twip_codegen.core.progress.Progress` for the stages."""
    from ..model.plant import Plant
    from .smc import SlidingMode
    from .surface_file import write_surface
    req = request
    checks.control_rate(req.rate, "--rate")           # before the design's matrix functions (issue 34)
    if req.spread is not None and (req.distribution or req.distributions):
        raise InputError("give --spread (one box for every parameter) or --distribution FILE, not both")
    distributions = req.distributions
    if distributions is None and req.distribution:
        from .distributions import load_distributions
        distributions = load_distributions(req.distribution)
    if req.out:
        files.output_file(req.out, "--out")      # before the design, not after it
    spread = DEFAULT_SPREAD if req.spread is None else req.spread
    x0 = parse_vector(vector_text(req.x0), 6, "--x0")
    plant = Plant(req.robot, "physics-linear")
    progress.stage(f"robust design over the +-{spread:g} box at {req.rate:g} Hz" if not distributions
                   else f"robust design over the box of {req.distribution} at {req.rate:g} Hz")
    ctrl = SlidingMode.robust(plant, spread=spread, distributions=distributions, rate=req.rate,
                              voltage_limit=req.voltage_limit, x0=x0,
                              sampled=req.equivalent_control == "sampled")
    report = ctrl.design_report.summary()
    report["robot"] = plant.robot.name
    from .smc_design import check_design
    progress.stage("checking the design on fresh robots")
    check = check_design(plant, ctrl.design_report, x0=x0)
    progress.done()
    report["check"] = check
    if req.out:
        lines = [f"Robust sliding-mode surface for robot {plant.robot.name}, written by twip design",
                 f"box: {'+-' + format(spread, 'g') if not distributions else req.distribution}, "
                 f"{req.rate:g} Hz, {report['equivalent_control']} equivalent control",
                 f"poles {poles_text(ctrl.design_report.poles)}, yaw {report['yaw_pole']:.4g} 1/s; "
                 f"input gain G in [{report['gain_range'][0]:.3g}, {report['gain_range'][1]:.3g}]",
                 f"mismatch bound {report['mismatch_bound']:.4g} /s, margin {report['margin']:g}; "
                 f"voltage needed {report['voltage_needed']:.3g} V of {report['voltage_limit']:g} V"]
        write_surface(req.out, ctrl, "\n".join(lines))
    return DesignOutcome(request=req, controller=ctrl, report=report, spread=spread)
