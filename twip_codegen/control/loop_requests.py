"""``twip design --sensors``: every law designed and certified for the loop that runs, as a
request and its outcome (:func:`run_loop_design`; the rules are those of :mod:`.realloop`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from ..core.errors import InputError
from ..core.progress import NULL
from ..model.robot import Robot

__all__ = ["LoopDesignRequest", "LoopDesignOutcome", "run_loop_design", "LOOP_LAWS"]

#: the laws ``--controller all`` designs, in the order the table lists them
LOOP_LAWS = ("smc", "smc-linear", "ismc", "sta", "lqr", "lqi", "nxtosek")


@dataclass
class LoopDesignRequest:
    """The real-loop design of one law or all (``twip design --sensors S``).

    Attributes
    ----------
    sensors : str
        ``nxt``, ``robot`` (the robot file's ``[sensors]``) or a TOML file with ``[sensors]``
        (its timing envelope included).
    robot : str or Robot
    controller : str
        A registered controller or ``all`` (:data:`LOOP_LAWS`).
    sensor : sequence of str
        ``KEY=VALUE`` overrides of the sensor model.
    surface : str
        The sliding surface of smc, smc-linear, ismc, sta (the tuning knobs act on ``robust``).
    voltage_limit : float or None
        V; None: the robot's.
    estimator : str
        ``own``, ``toolkit`` or ``nxtosek`` (:class:`~twip_codegen.control.base.DesignOptions`).
    rate : float or None
        Hz; None: 1/period of the sensors (another rate is refused before any design).
    """

    sensors: str
    robot: str | Robot = "nxtway-gs"
    controller: str = "all"
    sensor: Sequence[str] = field(default_factory=tuple)
    surface: str = "robust"
    voltage_limit: float | None = None
    estimator: str = "own"
    rate: float | None = None


@dataclass
class LoopDesignOutcome:
    """The designs: ``rows`` law -> (controller, :class:`~.realloop.Certificate`), the sensor model."""

    request: LoopDesignRequest
    rows: dict
    sensors: object
    robot: str

    def to_dict(self) -> dict:
        return {"robot": self.robot, "sensors": self.sensors.summary(),
                "laws": {name: cert.summary() for name, (_, cert) in self.rows.items()}}

    def to_json(self) -> str:
        from ..core.jsonio import dumps
        return dumps(self.to_dict())


def run_loop_design(request: LoopDesignRequest, progress=NULL) -> LoopDesignOutcome:
    """Tune and certify ``request.controller`` (or every law of :data:`LOOP_LAWS`) for the robot's
    loop with ``request.sensors`` (:func:`~.realloop.tune`)."""
    from ..model.plant import Plant
    from ..model.robot import load_robot
    from ..sim.sensors import load_sensors
    from . import DesignOptions, controller_names
    from .realloop import tune
    req = request
    robot = load_robot(req.robot)
    model = load_sensors(req.sensors, robot if req.sensors == "robot" else None, list(req.sensor) or None)
    if model is None:
        raise InputError("--sensors ideal has no loop to design for: give nxt, robot or a file with [sensors]")
    if req.rate is not None and abs(req.rate * model.period - 1) > 1e-9:
        raise InputError(f"--rate = {req.rate:g} Hz differs from the sensors' period {model.period:g} s; "
                         "leave out --rate or set period in [sensors]")
    names = LOOP_LAWS if req.controller == "all" else (req.controller,)
    unknown = [n for n in names if n not in controller_names()]
    if unknown:
        raise InputError(f"--controller {unknown[0]!r} is not all nor one of {', '.join(controller_names())}")
    plant = Plant(robot, "physics-linear")
    rows = {}
    for i, name in enumerate(names):
        progress.stage(f"designing {name} for the loop that runs ({i + 1} of {len(names)})")
        rows[name] = tune(name, plant, model, DesignOptions(surface=req.surface, dt=model.period,
                                                           u_max=req.voltage_limit, estimator=req.estimator))
    progress.done()
    return LoopDesignOutcome(req, rows, model, robot.name)
