"""The paper's symbols, each defined once with its unit.

Robot parameters carry the key used in robot TOML files, the paper's symbol, the unit and what
values are allowed.  This table is the single source: ``make derive`` writes it into
``generated/manifest.json``, where the runtime package reads it (the runtime never imports SymPy
or this module).

State (eq. 13): ``x = [Xr, Xr_dot, theta_p, theta_p_dot, delta, delta_dot]``.
Input: ``u = [V_L, V_R]``, motor armature voltages in V.
Disturbance: ``d = [F_L, F_R, F_p]``, horizontal forces in N on the left wheel, the right wheel
(the paper's f_ADJ, F_dRR terms of eq. 1) and the chassis at its centre of mass (f_pp, eq. 8).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import sympy as sp

__all__ = [
    "Parameter", "PARAMETERS", "PARAMETER_SYMBOLS", "rule_terms", "STATE", "INPUT", "DISTURBANCE",
    "t", "omega", "alpha", "beta", "gamma", "Mwe",
]


@dataclass(frozen=True)
class Parameter:
    """One robot parameter.

    Attributes
    ----------
    key : str
        Name in robot TOML files and in the generated parameter vector ``p``.
    symbol : sympy.Symbol
        The paper's symbol (positive real).
    unit : str
        SI unit as written in messages and documents (``rad`` is dimensionless).
    constraint : str
        ``"positive"`` (> 0) or ``"nonnegative"`` (>= 0).
    default : float or None
        Value taken when a robot file leaves the key out; ``None`` means required.
    description : str
        What the parameter is, in words.
    minimum, maximum : float
        The physically meaningful range, in ``unit`` (inclusive): from a toy of a few grams to a
        machine of tonnes; required, and finite, for the parameters of the vector ``p``.  Values
        outside it are refused by the runtime: they are typing mistakes far more often than
        robots, and far outside it the model overflows (``body_mass = 1e308`` kg gives NaN).
    default_rule : sympy.Expr or None
        For a key that robot files may leave out although it has no fixed default: its value as
        an expression in the symbols of other (earlier) parameters.  This is the one source of
        the rule: ``make derive`` writes it into the manifest as a sum of monomials
        (:func:`rule_terms`), which the runtime's robot loader evaluates.
    rule_doc : str
        What the rule assumes, in words (for messages and MODEL.md).
    """

    key: str
    symbol: sp.Symbol
    unit: str
    constraint: str
    default: float | None
    description: str
    minimum: float = 0.0
    maximum: float = math.inf
    default_rule: sp.Expr | None = None
    rule_doc: str = ""


def _p(key, name, unit, bounds, constraint="positive", default=None, description="", rule=None):
    low, high = bounds
    if not (0 <= low < high) or (constraint == "positive") != (low > 0):
        raise ValueError(f"{key}: bounds {bounds} do not fit the constraint {constraint}")
    expr, doc = rule if rule is not None else (None, "")
    return Parameter(key, sp.Symbol(name, positive=True), unit, constraint, default, description,
                     low, high, expr, doc)


# Order matters: it is the order of the parameter vector p of every generated function.
_PLANAR: tuple[Parameter, ...] = (
    _p("gravity", "g", "m/s^2", (0.1, 100.0), description="gravitational acceleration"),
    _p("body_mass", "Mp", "kg", (1e-3, 1e4), description="chassis (pendulum) mass"),
    _p("body_pitch_inertia", "Jp", "kg m^2", (1e-10, 1e4),
       description="chassis pitch inertia about its centre of mass"),
    _p("body_yaw_inertia", "Jpd", "kg m^2", (1e-10, 1e4),
       description="chassis yaw inertia about the vertical axis"),
    _p("com_distance", "l", "m", (1e-4, 10.0),
       description="distance from the wheel axle to the chassis centre of mass"),
    _p("wheel_mass", "Mw", "kg", (1e-4, 1e3), description="mass of one wheel (the paper's Mr and Mw)"),
    _p("wheel_inertia", "Jw", "kg m^2", (1e-12, 1e3), description="inertia of one wheel about its axle"),
    _p("wheel_radius", "r", "m", (1e-3, 10.0), description="wheel radius"),
    _p("track_width", "D", "m", (1e-3, 10.0), description="distance between the two wheels"),
    _p("torque_constant", "Km", "N m/A", (1e-5, 100.0), description="motor torque constant"),
    _p("back_emf_constant", "Ke", "V s/rad", (1e-5, 100.0), description="motor back-EMF constant"),
    _p("armature_resistance", "R", "Ohm", (1e-4, 1e4), description="motor armature resistance"),
    _p("gear_ratio", "n", "-", (1e-2, 1e4), default=1.0, description="gear ratio, motor turns per wheel turn"),
    _p("rotor_inertia", "Jm", "kg m^2", (0.0, 1.0), "nonnegative", 0.0, "motor rotor inertia (acts as n^2 Jm)"),
    _p("motor_friction", "fm", "N m s/rad", (0.0, 1e3), "nonnegative", 0.0,
       "viscous friction between chassis and wheel"),
    _p("floor_friction", "fw", "N m s/rad", (0.0, 1e3), "nonnegative", 0.0,
       "viscous friction between wheel and floor"),
)
_S = {p.key: p.symbol for p in _PLANAR}

# The two inertias that only the 3-D model (physics-3d, derive/model3d.py) uses; appended so that
# the planar models' entries keep their places.  Robot files may omit them: the default rules
# below apply (sources and the NXTway-GS values in derive/parameters3d.py and derive/reference.py).
PARAMETERS: tuple[Parameter, ...] = _PLANAR + (
    _p("body_roll_inertia", "Jpr", "kg m^2", (1e-10, 1e4),
       description="chassis roll inertia about the forward axis through its centre of mass",
       rule=(_S["body_mass"] * ((2 * _S["com_distance"]) ** 2 + _S["track_width"] ** 2) / 12,
             "a uniform box of height 2 com_distance and width track_width")),
    _p("wheel_diametral_inertia", "Jwd", "kg m^2", (1e-12, 1e3),
       description="inertia of one wheel about a diameter through its centre",
       rule=(_S["wheel_inertia"] / 2, "a thin disc (perpendicular-axis theorem)")),
)

# Every parameter of the vector p has a finite physical range (the runtime refuses values outside).
if any(not 0 <= p.minimum < p.maximum < math.inf for p in PARAMETERS):
    raise ValueError("every parameter of PARAMETERS needs finite bounds (minimum, maximum)")

PARAMETER_SYMBOLS = {p.key: p.symbol for p in PARAMETERS}


def rule_terms(p: Parameter) -> list:
    """A parameter's default rule as ``[[coefficient, {key: power, ...}], ...]`` (a sum of
    monomials in other parameters' keys), the form the manifest carries; ``[]`` for none."""
    if p.default_rule is None:
        return []
    keys = {q.symbol: q.key for q in PARAMETERS}
    poly = sp.Poly(sp.expand(p.default_rule), *sorted(p.default_rule.free_symbols, key=str))
    return [[float(c), {keys[g]: int(e) for g, e in zip(poly.gens, powers) if e}]
            for powers, c in sorted(poly.terms())]

# Time and the paper's closed-form helpers.
t = sp.Symbol("t", real=True)
omega = sp.Symbol("omega", real=True)          # x_L = omega * x_R in the paper's linear form
alpha = sp.Symbol("alpha", real=True)          # (14a)
beta = sp.Symbol("beta", positive=True)        # (13a)
gamma = sp.Symbol("gamma", positive=True)      # (12a)
Mwe = sp.Symbol("M_we", positive=True)         # effective wheel mass Mw + Jw/r^2 (a shorthand)

# (name, unit) of the state, input and disturbance vectors.
STATE = (("Xr", "m"), ("Xr_dot", "m/s"), ("theta_p", "rad"), ("theta_p_dot", "rad/s"),
         ("delta", "rad"), ("delta_dot", "rad/s"))
INPUT = (("V_L", "V"), ("V_R", "V"))
DISTURBANCE = (("F_L", "N"), ("F_R", "N"), ("F_p", "N"))
