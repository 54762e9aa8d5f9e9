"""The model's commands as requests: the presets and the robot file's keys (:class:`RobotsRequest`,
:func:`run_robots`), A and B of the linear model (:class:`LinearizeRequest`,
:func:`run_linearize`), the nonlinear dynamics at one point (:class:`RhsRequest`,
:func:`run_rhs`), and the derivation's documents (:class:`ErrataRequest`, :func:`run_errata`;
:class:`ModelRequest`, :func:`run_model`).

These are the commands ``twip robots``, ``linearize``, ``rhs``, ``errata`` and ``model`` without
argparse: the command line builds the request from its options and renders the outcome.  Vectors
are the command line's comma-separated texts or sequences of numbers
(:func:`twip_codegen.core.parse.vector_text`); every refusal is an :class:`InputError` naming the
option it reads.  This module imports no numpy (``twip robots`` runs without it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from ..core.parse import parse_vector, vector_text
from .generated import INPUT_NAMES, STATE_NAMES, generated_dir

if TYPE_CHECKING:
    import numpy as np

    from .robot import Robot

__all__ = ["RobotsRequest", "RobotsOutcome", "run_robots", "LinearizeRequest", "LinearizeOutcome",
           "run_linearize", "RhsRequest", "RhsOutcome", "run_rhs", "XDOT_UNITS", "ErrataRequest",
           "ErrataOutcome", "run_errata", "ModelRequest", "ModelOutcome", "run_model"]

XDOT_UNITS = ("m/s", "m/s^2", "rad/s", "rad/s^2", "rad/s", "rad/s^2")
"""The units of the entries of x_dot, in state order."""


@dataclass
class RobotsRequest:
    """The robot presets, or the robot file's keys, or a template robot file (``twip robots``).

    Attributes
    ----------
    keys : bool
        Every robot file key: unit, allowed range, default or rule.
    template : bool
        A commented robot file (the default robot); ``keys`` wins if both are given.
    """

    keys: bool = False
    template: bool = False


@dataclass
class RobotsOutcome:
    """What :func:`run_robots` found.

    Attributes
    ----------
    request : RobotsRequest
        What was asked.
    presets : list of (str, str, str or None)
        Each preset's name, description and the note on its rule-derived parameters (None: none);
        empty with ``keys`` or ``template``.
    text : str or None
        The keys' table or the template file (ends in a newline); None for the presets.
    """

    request: RobotsRequest
    presets: list = field(default_factory=list)
    text: str | None = None


def run_robots(request: RobotsRequest | None = None) -> RobotsOutcome:
    """The presets with their descriptions, or with ``keys`` / ``template`` their text."""
    from .robot import load_robot, presets
    req = request if request is not None else RobotsRequest()
    if req.keys or req.template:
        from .robot_keys import keys_text, template_text
        return RobotsOutcome(request=req, text=keys_text() if req.keys else template_text())
    rows = []
    for name in presets():
        robot = load_robot(name)
        rows.append((name, robot.description, robot.rule_note() if robot.from_rule else None))
    return RobotsOutcome(request=req, presets=rows)


@dataclass
class LinearizeRequest:
    """A and B of the linear model at the upright equilibrium (``twip linearize``).

    Attributes
    ----------
    robot : str or Robot
        Preset name or robot TOML file.
    model : str
        ``physics`` (the derivation's linearization) or ``paper`` (the paper's printed form).
    omega : float
        The paper form's wheel ratio, x_L = omega x_R (dimensionless; ``paper`` only).
    """

    robot: str | Robot = "nxtway-gs"
    model: str = "physics"
    omega: float = 1.0


@dataclass
class LinearizeOutcome:
    """x_dot = A x + B u of :func:`run_linearize`.

    Attributes
    ----------
    request : LinearizeRequest
        What was asked.
    robot : str
        The robot's name.
    A : ndarray, shape (6, 6)
        State matrix, 1/s and the like (state order ``STATE_NAMES``, SI units).
    B : ndarray, shape (6, 2)
        Input matrix per volt of V_L, V_R.
    """

    request: LinearizeRequest
    robot: str
    A: np.ndarray
    B: np.ndarray

    def to_dict(self) -> dict:
        """``model``, the ``state`` and ``input`` names, ``A`` and ``B`` (what ``--json`` prints)."""
        return {"model": self.request.model, "state": list(STATE_NAMES), "input": list(INPUT_NAMES),
                "A": self.A, "B": self.B}

    def to_json(self) -> str:
        """:meth:`to_dict` as strict JSON."""
        from ..core.jsonio import dumps
        return dumps(self.to_dict())


def run_linearize(request: LinearizeRequest) -> LinearizeOutcome:
    """Linearize the plant (:meth:`twip_codegen.model.plant.Plant.linearize`)."""
    from .plant import Plant
    req = request
    plant = Plant(req.robot, model=req.model, omega=req.omega)
    A, B = plant.linearize()
    return LinearizeOutcome(request=req, robot=plant.robot.name, A=A, B=B)


@dataclass
class RhsRequest:
    """The compiled nonlinear dynamics x_dot = f(x, u, d) at one point (``twip rhs``).

    Attributes
    ----------
    x : str or sequence of float
        State, 6 numbers, SI units (m, m/s, rad, rad/s, rad, rad/s).
    u : str or sequence of float
        Motor voltages V_L, V_R, V.
    d : str or sequence of float or None
        Disturbance forces F_L, F_R, F_p, N; None (or empty): 0.
    robot : str or Robot
        Preset name or robot TOML file.
    """

    x: str | Sequence[float]
    u: str | Sequence[float]
    d: str | Sequence[float] | None = None
    robot: str | Robot = "nxtway-gs"


@dataclass
class RhsOutcome:
    """x_dot of :func:`run_rhs`.

    Attributes
    ----------
    request : RhsRequest
        What was asked.
    xdot : ndarray, shape (6,)
        The state's derivative, units :data:`XDOT_UNITS`.
    finite : bool
        Every entry is finite (False: the model overflows at this state).
    """

    request: RhsRequest
    xdot: np.ndarray
    finite: bool

    def to_dict(self) -> dict:
        """``xdot`` and ``status`` (``ok`` or ``non-finite``: the non-finite entries are null in JSON)."""
        return {"xdot": self.xdot, "status": "ok" if self.finite else "non-finite"}

    def to_json(self) -> str:
        """:meth:`to_dict` as strict JSON (strict JSON has no NaN or Infinity)."""
        from ..core.jsonio import dumps
        return dumps(self.to_dict())


def run_rhs(request: RhsRequest) -> RhsOutcome:
    """Evaluate the physics model's right-hand side (:meth:`twip_codegen.model.plant.Plant.rhs`)."""
    import numpy as np

    from .plant import Plant
    req = request
    x = parse_vector(vector_text(req.x), 6, "--x")
    u = parse_vector(vector_text(req.u), 2, "--u")
    d_text = vector_text(req.d)
    d = parse_vector(d_text, 3, "--d") if d_text else np.zeros(3)
    xdot = Plant(req.robot, model="physics").rhs(x, u, d)
    return RhsOutcome(request=req, xdot=xdot, finite=bool(np.all(np.isfinite(xdot))))


@dataclass
class ErrataRequest:
    """Where the printed paper disagrees with the derivation (``twip errata``).

    Attributes
    ----------
    full : bool
        ``ERRATA.md``: every erratum with its evidence, instead of the list.
    """

    full: bool = False


@dataclass
class ErrataOutcome:
    """What :func:`run_errata` read from the generated tree.

    Attributes
    ----------
    request : ErrataRequest
        What was asked.
    rows : list of dict or None
        ``generated/errata.json``: each erratum's ``where``, ``kind``, ``printed``, ``derived`` and
        ``cause``; None with ``full``.
    document : str or None
        ``generated/ERRATA.md`` with ``full``, else None.
    """

    request: ErrataRequest
    rows: list | None = None
    document: str | None = None

    def to_json(self) -> str:
        """:attr:`rows` as JSON, indented by 2."""
        from ..core.jsonio import dumps
        return dumps(self.rows, indent=2)


def run_errata(request: ErrataRequest | None = None) -> ErrataOutcome:
    """Read the errata list, or with ``full`` the errata document, of the generated tree."""
    import json
    req = request if request is not None else ErrataRequest()
    if req.full:
        return ErrataOutcome(request=req, document=(generated_dir() / "ERRATA.md").read_text())
    return ErrataOutcome(request=req, rows=json.loads((generated_dir() / "errata.json").read_text()))


@dataclass
class ModelRequest:
    """The derivation's document, ``generated/MODEL.md`` (``twip model``); it has no options."""


@dataclass
class ModelOutcome:
    """What :func:`run_model` read.

    Attributes
    ----------
    request : ModelRequest
        What was asked.
    document : str
        ``generated/MODEL.md`` (Markdown).
    """

    request: ModelRequest
    document: str


def run_model(request: ModelRequest | None = None) -> ModelOutcome:
    """Read ``generated/MODEL.md``."""
    req = request if request is not None else ModelRequest()
    return ModelOutcome(request=req, document=(generated_dir() / "MODEL.md").read_text())
