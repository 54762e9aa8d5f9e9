"""The paper's coefficients (1a)-(14a): as printed, and as repaired.

``PRINTED`` keeps the OCR'd text exactly as it stands in ``shared/paper/twip-smc-paper.txt`` and
a *literal reading* of it as SymPy: ``1`` stays the digit one and ``l`` the length, ``1/Mp*r`` is
``(1/Mp)*r`` by precedence, and only parentheses that the text leaves unbalanced are balanced
(where, is said).  ``REPAIRED`` is what a first-principles derivation under the paper's
assumptions gives (``shared/paper/NOTES.md``), typed here independently of the derivation so that
the tests can compare the two.  Every entry is in the symbols of :mod:`derive.symbols`, with
``M_we = Mw + Jw/r^2`` and the paper's ``Mr`` read as the wheel mass ``Mw``.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp
from sympy.parsing.sympy_parser import convert_xor, parse_expr, standard_transformations

from .symbols import PARAMETER_SYMBOLS as P
from .symbols import Mwe, alpha, beta, gamma, omega

__all__ = ["Printed", "PRINTED", "REPAIRED", "REPAIRS", "printed_expression", "PRINTED_GAINS"]

g, Mp, Jp, Jpd, l = (P[k] for k in ("gravity", "body_mass", "body_pitch_inertia",
                                     "body_yaw_inertia", "com_distance"))
Mw, Jw, r, D, Km, Ke, R = (P[k] for k in ("wheel_mass", "wheel_inertia", "wheel_radius",
                                           "track_width", "torque_constant", "back_emf_constant",
                                           "armature_resistance"))

_NAMES = {"Mp": Mp, "Jp": Jp, "Jpd": Jpd, "l": l, "Mw": Mw, "Mr": Mw, "Jw": Jw, "r": r, "D": D,
          "Km": Km, "Ke": Ke, "R": R, "g": g, "omega": omega, "alpha": alpha, "beta": beta,
          "gamma": gamma}


@dataclass(frozen=True)
class Printed:
    """One coefficient as the paper prints it.

    Attributes
    ----------
    equation : str
        The paper's label, e.g. ``"(1a)"``.
    text : str
        The formula exactly as in the OCR'd paper.
    literal : str or None
        The text as a SymPy-parsable string, read literally; ``None`` where nothing is printed.
    balancing : str
        What had to be done to the parentheses to read it at all (empty if nothing).
    """

    equation: str
    text: str
    literal: str | None
    balancing: str = ""


PRINTED: dict[str, Printed] = {
    "A22": Printed("(1a)", "A_{22}=Ke*Km*(1+omega)*(1/(Mp*r^20+1/gamma)/(beta*alpha*gamma)",
                   "Ke*Km*(1+omega)*(1/(Mp*r^20+1/gamma)/(beta*alpha*gamma))",
                   "one ')' missing at the end; appended"),
    "A23": Printed("(2a)", "A_{23} = Mp *g*l^2(beta*alpha*gamma)", "Mp*g*l^2*(beta*alpha*gamma)",
                   "juxtaposition 'l^2(' read as a product"),
    "A42": Printed("(3a)", "A_{42} = Ke*Km*(1+omega)*(1+1/(beta*r^2))/(alpha*R*gamma)",
                   "Ke*Km*(1+omega)*(1+1/(beta*r^2))/(alpha*R*gamma)"),
    "A43": Printed("(4a)", "A_{43} = -Mp *g *l/(alpha *gamma)", "-Mp*g*l/(alpha*gamma)"),
    "A62": Printed("(5a)", "A_{62}=-D*Ke*Km*(1-omega)*(1/r^2-(Mr+Jw/r^2))*((1+omega)/(beta*alpha))"
                   "*(1/Mp*r^2)+1/gamma)/(2*Jpd*r^2*R)",
                   "-D*Ke*Km*(1-omega)*(1/r^2-(Mr+Jw/r^2))*((1+omega)/(beta*alpha))"
                   "*((1/Mp*r^2)+1/gamma)/(2*Jpd*r^2*R)",
                   "one ')' too many after 1/gamma; the matching '(' inserted before (1/Mp*r^2)"),
    "A63": Printed("(14)", "A_{63} appears in the matrix of (14); no formula is printed", None),
    "A56": Printed("(14)", "row 5 of A printed 0 0 0 0 0 0", "0"),
    "B21": Printed("(6a)", "B_{21} = (Km/(beta*alpha*R))*((1/Mp*r)+1/gamma)",
                   "(Km/(beta*alpha*R))*((1/Mp*r)+1/gamma)"),
    "B22": Printed("(7a)", "B_{21} = B_{22}", "(Km/(beta*alpha*R))*((1/Mp*r)+1/gamma)"),
    "B41": Printed("(8a)", "B_{4l} = (-Km/(alpha*R*gamma))*(l+1/(r*R))",
                   "(-Km/(alpha*R*gamma))*(l+1/(r*R))"),
    "B42": Printed("(9a)", "B_{41} = B_{42}", "(-Km/(alpha*R*gamma))*(l+1/(r*R))"),
    "B61": Printed("(10a)", "B_{6l} = (-D*Km/(2*Jpd*R))*(1/r+(Mr+Jw/r^2)*(1-omega)*(1/Mp*r+1/gamma))",
                   "(-D*Km/(2*Jpd*R))*(1/r+(Mr+Jw/r^2)*(1-omega)*(1/Mp*r+1/gamma))"),
    "B62": Printed("(11a)", "B_{62} = (D*Km/(2*Jpd*R))*(1/r-(Mr+Jw/r^2)*(1-omega)*(1/Mp*r+1/gamma))",
                   "(D*Km/(2*Jpd*R))*(1/r-(Mr+Jw/r^2)*(1-omega)*(1/Mp*r+1/gamma))"),
    "gamma": Printed("(12a)", "gamma = Jp + (Mp*l^2)", "Jp + (Mp*l^2)"),
    "beta": Printed("(13a)", "beta = 1 + Mw/Mp + (Jw/(r^2*Mp)) + omega*Mw/Mp + omega*Jw/(r^2*Mp)",
                    "1 + Mw/Mp + (Jw/(r^2*Mp)) + omega*Mw/Mp + omega*Jw/(r^2*Mp)"),
    "alpha": Printed("(14a)", "alpha = 1 - (Mp*l^2/(beta*gamma))", "1 - (Mp*l^2/(beta*gamma))"),
}


def printed_expression(key: str) -> sp.Expr | None:
    """The literal SymPy reading of a printed coefficient, ``None`` where none is printed."""
    literal = PRINTED[key].literal
    if literal is None:
        return None
    return parse_expr(literal, local_dict=dict(_NAMES),
                      transformations=standard_transformations + (convert_xor,), evaluate=True)


# The repaired coefficients (NOTES.md), in alpha, beta, gamma, omega and M_we = Mw + Jw/r^2.
_A23 = -Mp * g * l**2 / (beta * alpha * gamma)
_B2 = Km / (beta * alpha * R) * (1 / (Mp * r) + l / gamma)
REPAIRED: dict[str, sp.Expr] = {
    "A22": -Ke * Km * (1 + omega) * (1 / (Mp * r**2) + l / (r * gamma)) / (beta * alpha * R),
    "A23": _A23,
    "A42": Ke * Km * (1 + omega) * (1 / r + l / (beta * r**2)) / (alpha * R * gamma),
    "A43": Mp * g * l / (alpha * gamma),
    "A62": -(D * Ke * Km * (1 - omega) / (2 * Jpd * R))
    * (1 / r**2 - Mwe * (1 + omega) / (beta * alpha) * (1 / (Mp * r**2) + l / (r * gamma))),
    "A63": -(D / (2 * Jpd)) * (1 - omega) * Mwe * _A23,
    "A56": sp.Integer(1),
    "B21": _B2,
    "B22": _B2,
    "B41": -Km / (alpha * R * gamma) * (1 + l / (beta * r)),
    "B42": -Km / (alpha * R * gamma) * (1 + l / (beta * r)),
    "B61": -(D * Km / (2 * Jpd * R))
    * (1 / r + Mwe * (1 - omega) / (beta * alpha) * (1 / (Mp * r) + l / gamma)),
    "B62": (D * Km / (2 * Jpd * R))
    * (1 / r - Mwe * (1 - omega) / (beta * alpha) * (1 / (Mp * r) + l / gamma)),
    "gamma": Jp + Mp * l**2,
    "beta": 1 + (1 + omega) * (Mw + Jw / r**2) / Mp,
    "alpha": 1 - Mp * l**2 / (beta * gamma),
}

# Each repair: (coefficient, class, what the printed text has, what it must be, why).
# Classes: OCR, sign, missing factor, missing formula, inconsistency.
REPAIRS: tuple[tuple[str, str, str, str, str], ...] = (
    ("A22", "OCR", "r^20", "r^2)", "'0' is the OCR of ')': the parenthesis is otherwise unbalanced"),
    ("A22", "OCR", "1/gamma", "l/(r*gamma)", "'l' read as '1'; the pitch coupling carries l/(r gamma)"),
    ("A22", "missing factor", "/(beta*alpha*gamma)", "/(beta*alpha*R)",
     "the back-EMF term Ke Km/R carries 1/R; gamma in its place leaves A22 in the wrong unit"),
    ("A22", "sign", "+Ke*Km...", "-Ke*Km...", "back-EMF damps the forward speed: A22 < 0"),
    ("A23", "OCR", "l^2(beta*alpha*gamma)", "l^2/(beta*alpha*gamma)", "the '/' is lost"),
    ("A23", "sign", "+Mp*g*l^2...", "-Mp*g*l^2...",
     "gravity tipping the body forward pushes the wheels back: A23 < 0 when A43 > 0"),
    ("A42", "OCR", "(1+1/(beta*r^2))", "(1/r+l/(beta*r^2))",
     "'l' read as '1' and a 1/r lost; as printed the bracket adds 1 to 1/m^2"),
    ("A43", "sign", "-Mp*g*l/(alpha*gamma)", "+Mp*g*l/(alpha*gamma)",
     "an inverted pendulum is open-loop unstable: A43 > 0; printed, it is a hanging pendulum"),
    ("A62", "OCR", "(1/Mp*r^2)+1/gamma", "1/(Mp*r^2)+l/(r*gamma)",
     "'1/Mp*r^2' means 1/(Mp r^2); 'l' read as '1' and 1/r lost, as in A22"),
    ("A62", "inconsistency", "(1/r^2-(Mr+Jw/r^2))*((1+omega)/(beta*alpha))*(...)",
     "1/r^2-(Mw+Jw/r^2)*(1+omega)/(beta*alpha)*(...)",
     "the bracket closes too early: as printed it subtracts a mass from 1/m^2"),
    ("A62", "inconsistency", "/(2*Jpd*r^2*R)", "/(2*Jpd*R)",
     "an extra r^2 in the denominator: 1/r^2 is already inside the bracket"),
    ("A63", "missing formula", "(none)", "-(D/(2 Jpd)) (1-omega) (Mw+Jw/r^2) A23",
     "A63 stands in matrix (14) with no formula; it vanishes at omega = 1"),
    ("A56", "missing formula", "row 5 of A all zero", "A56 = 1",
     "d(delta)/dt = delta_dot; the printed row makes the yaw angle constant"),
    ("B21", "OCR", "((1/Mp*r)+1/gamma)", "(1/(Mp*r)+l/gamma)",
     "'1/Mp*r' means 1/(Mp r); 'l' read as '1'"),
    ("B41", "OCR", "(l+1/(r*R))", "(1+l/(beta*r))",
     "'1' and 'l' swapped and beta read as R; as printed it adds a length to 1/(m Ohm)"),
    ("B61", "missing factor", "(Mr+Jw/r^2)*(1-omega)*(1/Mp*r+1/gamma)",
     "(Mw+Jw/r^2)*(1-omega)/(beta*alpha)*(1/(Mp*r)+l/gamma)",
     "the 1/(beta alpha) of Xr_ddot is missing; also '1/Mp*r' and '1' for 'l' as in B21"),
    ("B62", "missing factor", "(Mr+Jw/r^2)*(1-omega)*(1/Mp*r+1/gamma)",
     "(Mw+Jw/r^2)*(1-omega)/(beta*alpha)*(1/(Mp*r)+l/gamma)", "as B61"),
)

# The paper's printed sliding surface and reaching-law constants (Section III).
PRINTED_GAINS = {
    "Ca": (7.7265, 1.3914, 14.2175, 0.5106, -93.6363, 57.3035),
    "Cb": (12.0834, 2.3828, 38.8247, 1.6601, -446.5253, 150.5571),
    "delta": -0.4376,
    "rho": -0.1710,
}
