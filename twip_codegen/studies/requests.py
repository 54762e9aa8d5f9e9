"""The studies as requests: the report (:class:`ReportRequest`, :func:`run_report`), the
disturbance margins (:class:`MarginsRequest`, :func:`run_margins`) and the robustness study
(:class:`RobustnessRequest`, :func:`run_robustness`).

These are the commands ``twip report``, ``twip margins`` and ``twip robustness`` without
argparse: the command line builds the request from its options and renders what the run returns.
Vectors are the command line's comma-separated texts or sequences of numbers
(:func:`twip_codegen.sim.requests.vector_text`); every refusal is an :class:`InputError` naming
the option it reads, in the order the command line checks them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ..core import checks, files
from ..core.defaults import (
    DEFAULT_BOUNDARY_LAYER,
    DEFAULT_DT,
    DEFAULT_RATE,
    DEFAULT_REACHING_GAIN,
    DEFAULT_SPREAD,
    DEFAULT_SURFACE,
    DEFAULT_T_END,
    DEFAULT_X0,
    REPORT_T_END,
)
from ..core.errors import InputError
from ..core.jsonio import dumps
from ..core.parse import parse_vector, vector_text
from ..core.progress import NULL, Progress
from ..sim.requests import parse_commands, parse_forces, parse_input_offset, parse_noise, sensor_model

if TYPE_CHECKING:
    from ..model.robot import Robot

__all__ = ["ReportRequest", "ReportOutcome", "run_report", "report_schedule", "MarginsRequest",
           "MarginsOutcome", "run_margins", "RobustnessRequest", "RobustnessOutcome", "run_robustness",
           "robustness_offset"]


def report_schedule(v_text: str | None, w_text: str | None, t_end: float):
    """The report's driving commands as a Schedule (None: the figure-eight); constants hold for t_end."""
    from ..sim.reference import combine_commands, load_schedule
    if v_text is None and w_text is None:
        return None
    v, w, path = parse_commands(v_text, w_text)
    if path is not None and v_text in (None, path) and w_text in (None, path):
        return load_schedule(path)
    def given(text):          # a number (checked by parse_commands), a schedule file or None
        if text is None:
            return None
        try:
            return float(text)
        except ValueError:
            return load_schedule(text)
    return combine_commands(given(v_text), given(w_text), t_end)      # the points of both files


@dataclass
class ReportRequest:
    """The paper's Table II and figures for a robot (``twip report``).

    Attributes
    ----------
    out : str
        Output folder (new, empty, an earlier report, or any folder with ``force``).
    robot : str or Robot
        Preset name or robot TOML file.
    x0 : str or sequence of float
        Initial state, 6 numbers, SI units.
    t_end : float
        Duration of each run, s.
    dt : float
        Control period, s.
    input_offset : str or sequence of float or None
        ``VL,VR[,T[,D]]``: volts added to the motor voltages from T s on for D s.
    v_ref, yaw_rate_ref : str or None
        The driving scenario's speed (m/s) and yaw-rate (rad/s) commands, constants or schedule
        files; None and None: the figure-eight.
    force : bool
        Write into a non-empty folder that is not an earlier report (replaces only the report's files).
    surface : str
        The surface of row smc-robust: ``robust`` (designed now) or a surface file.
    model : str
        The nonlinear plant of Table II and the figures (``physics`` or ``physics-3d``).
    voltage_limit : float or None
        The motors' voltage limit, V, every law of the report is designed and run with; None: the
        robot's.
    """

    out: str
    robot: str | Robot = "nxtway-gs"
    x0: str | Sequence[float] = DEFAULT_X0
    t_end: float = REPORT_T_END
    dt: float = DEFAULT_DT
    input_offset: str | Sequence[float] | None = None
    v_ref: str | None = None
    yaw_rate_ref: str | None = None
    force: bool = False
    surface: str = DEFAULT_SURFACE
    model: str = "physics"
    voltage_limit: float | None = None

    def __post_init__(self):
        checks.positive(self.t_end, "--t-end", "s")
        checks.control_period(self.dt, "--dt")
        checks.flag(self.force, "force")
        if self.voltage_limit is not None:
            checks.voltage_limit(self.voltage_limit, "--voltage-limit")


@dataclass
class ReportOutcome:
    """What :func:`run_report` wrote.

    Attributes
    ----------
    request : ReportRequest
        What was asked.
    data : dict
        The report's data, as in ``report.json`` (:func:`.report.table_text` prints its Table II).
    """

    request: ReportRequest
    data: dict

    def to_json(self, indent: int | None = 2) -> str:
        """:attr:`data` as strict JSON, indented as ``report.json`` is (without its final newline)."""
        return dumps(self.data, indent=indent)


def run_report(request: ReportRequest, progress: Progress = NULL) -> ReportOutcome:
    """Write the report into ``request.out`` (:func:`.report.write_report`); ``progress``: a
    :class:`~twip_codegen.core.progress.Progress` for the stages."""
    from ..model.robot import load_robot
    from .report import report_files, report_memory, write_report
    req = request
    x0 = parse_vector(vector_text(req.x0), 6, "--x0")
    n_steps = checks.control_steps(req.t_end, req.dt, "--t-end", "--dt")
    checks.memory(report_memory(n_steps), f"twip report with {n_steps} steps per run",
                  "shorten --t-end or lower --rate")
    robot = load_robot(req.robot)
    if req.voltage_limit is not None:             # every law designed and run with this limit
        from dataclasses import replace
        robot = replace(robot, voltage_limit=float(req.voltage_limit))
    schedule = report_schedule(req.v_ref, req.yaw_rate_ref, req.t_end)
    files.output_folder(req.out, "--out", owned=report_files(), force=req.force, command="report")
    data = write_report(robot, Path(req.out), tuple(x0), req.t_end, req.dt,
                        input_offset=parse_input_offset(vector_text(req.input_offset)), surface=req.surface,
                        model=req.model, schedule=schedule, progress=progress)
    progress.done()
    return ReportOutcome(request=req, data=data)


@dataclass
class MarginsRequest:
    """The six disturbance margins of a controller (``twip margins``; :func:`.margins.margins`).

    Attributes
    ----------
    robot : str or Robot
        Preset name or robot TOML file.
    controller : str
        A registered controller's name.
    surface : str
        The sliding surface of smc, ismc, sta.
    dt : float or None
        Control period, s; None: 0.001 s, or the sensor model's period with ``sensors``.
    voltage_limit : float or None
        Motor voltage limit, V; None: the robot's.
    sensors : str
        ``ideal`` (the full state), ``nxt``, ``robot`` or a TOML file with ``[sensors]``.
    sensor : sequence of str or None
        ``KEY=VALUE`` overrides of the ``[sensors]`` keys.
    seed : int
        Seed of the sensors' noise and drift.
    x0 : str, sequence of float or None
        The state every run starts from (``--x0``, 6 numbers, SI); None: from rest.
    """

    robot: str | Robot = "nxtway-gs"
    controller: str = "smc"
    surface: str = DEFAULT_SURFACE
    dt: float | None = None
    voltage_limit: float | None = None
    sensors: str = "ideal"
    sensor: Sequence[str] | None = None
    seed: int = 0
    x0: str | Sequence[float] | None = None

    def __post_init__(self):
        if self.dt is not None:
            checks.control_period(self.dt, "--dt")
        if self.voltage_limit is not None:
            checks.voltage_limit(self.voltage_limit, "--voltage-limit")
        checks.seed(self.seed, "--seed")
        if self.x0 is not None:
            self.x0 = tuple(parse_vector(vector_text(self.x0), 6, "--x0"))


@dataclass
class MarginsOutcome:
    """What :func:`run_margins` found.

    Attributes
    ----------
    request : MarginsRequest
        What was asked.
    data : dict
        :func:`.margins.margins`: each margin (N, V or m/s, with its bracket and runs), the robot,
        the controller, its rate (Hz) and voltage limit (V), the search's settings
        (:func:`.margins.margins_text` prints them).
    """

    request: MarginsRequest
    data: dict

    def to_json(self) -> str:
        """:attr:`data` as strict JSON (what ``--json`` prints)."""
        return dumps(self.data)


def run_margins(request: MarginsRequest, progress: Progress = NULL) -> MarginsOutcome:
    """The margins (:func:`.margins.margins`) in both directions, each the smaller of the two
    (:func:`.comparison.both_signs`: both kept); ``progress``: a
    :class:`~twip_codegen.core.progress.Progress`; when enabled, the search's brackets on stderr."""
    from .margins import margins
    req = request
    sensors, dt = sensor_model(req.sensors, req.robot, req.sensor, req.dt)     # the sensors' period if no dt
    checks.control_steps(1.0, dt, "1 s", "--dt")
    from .comparison import both_signs
    ahead, back = (margins(req.robot, req.controller, req.surface, req.dt if sensors is not None else dt,
                           req.voltage_limit, progress=progress.enabled, sensors=sensors, seed=req.seed, sign=sign,
                           x0=req.x0)
                   for sign in (1, -1))
    return MarginsOutcome(request=req, data=both_signs(ahead, back))


def robustness_offset(text: str | None) -> tuple:
    """``--input-offset`` for the robustness study: (VL, VR, T)."""
    if not text:
        return (0.0, 0.0, 0.0)
    parse_input_offset(text)   # the checks and messages
    if len(text.split(",")) == 4:
        raise InputError(f"--input-offset of the robustness study is VL,VR[,T] (a step), got {text!r}")
    values = [float(v) for v in text.split(",")]
    return tuple(values + [0.0] * (3 - len(values)))


@dataclass
class RobustnessRequest:
    """Monte Carlo over parameters, disturbances, limits, rate and noise (``twip robustness``;
    :class:`.robustness.Study` holds the study's own fields, with their units).

    Attributes
    ----------
    robot : str or Robot
        Preset name or robot TOML file (the nominal robot).
    samples, spread, seed, t_end, settle_within, surface, model
        As in :class:`.robustness.Study` (spread relative, t_end and settle_within s).
    distribution : str or None
        TOML file: ``[key] spread = s`` (uniform) or ``sigma = s`` (normal, relative).
    workers : int or None
        Run on a local Dask cluster of this many workers.
    scheduler : str or None
        Address of an existing Dask scheduler.
    x0 : str or sequence of float
        Initial state, 6 numbers, SI units.
    rate : float or None
        Controller rate, Hz; None: 1000 Hz (``DEFAULT_RATE``), or 1/period of ``sensors``.
    sensors : str
        ``ideal`` (the state, with ``noise``), ``nxt``, ``robot`` or a TOML file with ``[sensors]``.
    voltage_limit : float or None
        V; None: the robot's.
    push, wheel_force : str or sequence of float or None
        F N, start s, duration s.
    noise : str or sequence of float or None
        Standard deviation of each measured state, 6 numbers, SI units.
    input_offset : str or sequence of float or None
        ``VL,VR[,T]``: volts from T s on (a step).
    reaching_gain, boundary_layer : float
        The designed SMC's reaching gain (sigma-units/s) and boundary layer (sigma-units).
    out : str or None
        Folder for robustness.md, robustness.json and the histograms.
    force : bool
        Write into a non-empty ``out`` that is not an earlier study.
    """

    robot: str | Robot = "nxtway-gs"
    samples: int = 1000
    spread: float = DEFAULT_SPREAD
    distribution: str | None = None
    seed: int = 0
    workers: int | None = None
    scheduler: str | None = None
    x0: str | Sequence[float] = DEFAULT_X0
    t_end: float = DEFAULT_T_END
    rate: float | None = None
    sensors: str = "ideal"
    voltage_limit: float | None = None
    push: str | Sequence[float] | None = None
    wheel_force: str | Sequence[float] | None = None
    noise: str | Sequence[float] | None = None
    settle_within: float = 10.0
    input_offset: str | Sequence[float] | None = None
    reaching_gain: float = DEFAULT_REACHING_GAIN
    boundary_layer: float = DEFAULT_BOUNDARY_LAYER
    surface: str = DEFAULT_SURFACE
    model: str = "physics"
    out: str | None = None
    force: bool = False

    def __post_init__(self):
        checks.whole(self.samples, "--samples", 1)
        checks.real(self.spread, "--spread", "", 0.0, 1.0)
        checks.seed(self.seed, "--seed")
        if self.workers is not None:
            checks.whole(self.workers, "--workers", 1)
        checks.positive(self.t_end, "--t-end", "s")
        if self.rate is not None:
            checks.control_rate(self.rate, "--rate")
        if self.voltage_limit is not None:
            checks.voltage_limit(self.voltage_limit, "--voltage-limit")
        checks.positive(self.settle_within, "--settle-within", "s")
        checks.positive(self.reaching_gain, "--reaching-gain")
        checks.positive(self.boundary_layer, "--boundary-layer")
        checks.flag(self.force, "force")


@dataclass
class RobustnessOutcome:
    """What :func:`run_robustness` found (and wrote, with ``request.out``).

    Attributes
    ----------
    request : RobustnessRequest
        What was asked.
    data : dict
        :func:`.robustness.run_study`: the study's settings, each sample's outcomes and the summary
        per controller (:func:`.robustness.summary_table` prints it); ``robustness.json`` holds it.
    """

    request: RobustnessRequest
    data: dict

    def to_json(self, indent: int | None = None) -> str:
        """:attr:`data` as strict JSON: what ``--json`` prints; ``indent=1``: ``robustness.json``."""
        return dumps(self.data, indent=indent)


def run_robustness(request: RobustnessRequest, progress: Progress = NULL) -> RobustnessOutcome:
    """Run the study (:func:`.robustness.run_study`) and, with ``request.out``, write its folder;
    ``progress``: a :class:`~twip_codegen.core.progress.Progress` for the stages and the count."""
    from ..model.robot import load_robot
    from ..sim.sensors import load_sensors
    from .robustness import ROBUSTNESS_FILES, Study, histograms, load_distributions, run_study, summary_table
    req = request
    robot = load_robot(req.robot)
    sensors = load_sensors(req.sensors, robot)
    noise = vector_text(req.noise)
    if sensors is not None and any(parse_noise(noise)):
        raise InputError("--noise is noise on the state; at the sensor level (--sensors) the sensors' own "
                         "noise applies (gyro_noise in [sensors]): leave out --noise")
    rate = req.rate
    if rate is None:
        rate = 1.0 / sensors.period if sensors is not None else DEFAULT_RATE
    if req.workers is not None and req.scheduler is not None:
        raise InputError("give --workers (a local Dask cluster) or --scheduler (an existing one), not both")
    if req.out:
        files.output_folder(req.out, "--out", owned=ROBUSTNESS_FILES, force=req.force, command="robustness")
    push, wheel_force = vector_text(req.push), vector_text(req.wheel_force)
    study = Study(
        samples=req.samples, spread=req.spread, seed=req.seed,
        distributions=load_distributions(req.distribution) if req.distribution else {},
        x0=tuple(parse_vector(vector_text(req.x0), 6, "--x0")), t_end=req.t_end, rate=rate,
        voltage_limit=req.voltage_limit if req.voltage_limit is not None else robot.voltage_limit,
        push=(forces := parse_forces(push, wheel_force))[0], wheel_force=forces[1],
        noise=parse_noise(noise), settle_within=req.settle_within,
        input_offset=robustness_offset(vector_text(req.input_offset)),
        smc_reaching_gain=req.reaching_gain, smc_boundary_layer=req.boundary_layer,
        surface=req.surface, model=req.model, sensors=None if sensors is None else req.sensors)
    data = run_study(robot, study, workers=req.workers, scheduler=req.scheduler, progress=progress)
    outcome = RobustnessOutcome(request=req, data=data)
    if req.out:
        from ..core.background import start
        with files.atomic_folder(Path(req.out), command="robustness") as out:
            figures = start(histograms, data, out)     # in a forked child while the JSON is written
            try:
                (out / "robustness.json").write_text(outcome.to_json(indent=1) + "\n")
                (out / "robustness.md").write_text(
                    "# Robustness study\n\n" + summary_table(data) + "\n\n"
                    "![stay-up and settled fractions](fractions.png)\n\n"
                    "![settling time](settling_time.png)\n\n![peak tilt](peak_tilt.png)\n")
            except BaseException:
                figures.cancel()
                raise
            figures.result()
    return outcome
