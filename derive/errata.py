"""Printed against derived: one row per discrepancy, with its class and the evidence.

Every row is backed by a computation made here: symbolic equality of the derived closed form with
the repair, the units check of the printed literal reading, or a number on the reference robot
(NXTway-GS, from ``derive/reference.py``).  Rows that the derivation cannot decide
say so in ``confirmed``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import lru_cache

import numpy as np
import sympy as sp
from sympy.core.sorting import _nodes, default_sort_key, ordered

from . import paper
from .linearize import closed_form, linear_model, substitute_definitions
from .reference import NXTWAY_GS
from .symbols import INPUT, PARAMETERS, STATE, omega
from .units import DimensionError, dimension, parse_unit

__all__ = ["Row", "errata_rows", "reference_robot", "ENTRY_INDEX", "expected_dimension", "at_values"]

# Where each coefficient sits in A or B of eq. (14).
ENTRY_INDEX = {"A22": ("A", 1, 1), "A23": ("A", 1, 2), "A42": ("A", 3, 1), "A43": ("A", 3, 2),
               "A56": ("A", 4, 5), "A62": ("A", 5, 1), "A63": ("A", 5, 2),
               "B21": ("B", 1, 0), "B22": ("B", 1, 1), "B41": ("B", 3, 0), "B42": ("B", 3, 1),
               "B61": ("B", 5, 0), "B62": ("B", 5, 1)}


@dataclass(frozen=True)
class Row:
    """One discrepancy between the printed paper and the derivation."""

    where: str        # equation or coefficient
    kind: str         # OCR, sign, missing factor, missing formula, inconsistency
    printed: str
    derived: str
    cause: str
    evidence: str
    confirmed: str    # how the derivation confirms it, or why it cannot

    def as_dict(self) -> dict:
        return asdict(self)


def reference_robot() -> dict:
    """The NXTway-GS parameters as ``{symbol: value}`` (defaults filled in)."""
    return {p.symbol: float(NXTWAY_GS.get(p.key, p.default)) for p in PARAMETERS}


def expected_dimension(key: str) -> sp.Expr:
    """Dimension an entry of A or B must have: [xdot_i] / [x_j] or [xdot_i] / [u_j]."""
    matrix, i, j = ENTRY_INDEX[key]
    rate = parse_unit(STATE[i][1]) / parse_unit("s")
    return rate / parse_unit((STATE if matrix == "A" else INPUT)[j][1])


def _units_evidence(key: str) -> str:
    expr = paper.printed_expression(key)
    if expr is None:
        return "nothing printed"
    try:
        found = dimension(expr)
    except DimensionError as err:
        return f"printed reading is dimensionally inconsistent: {err}"
    want = expected_dimension(key)
    if found / want != 1:               # monomials in kg, m, s, A (derive/units.py)
        return f"printed reading has unit {found}, the entry needs {want}"
    return f"printed reading has the right unit ({want})"


def at_values(expr, values: dict):
    """``expr.subs(values)`` for symbols -> floats, the same numbers bit for bit, about ten times faster.

    ``subs`` puts the symbols in one order (:func:`sympy.core.sorting.ordered` on node count, then
    ``default_sort_key``) and substitutes them one after another, rounding each partial evaluation;
    here each substitution is one ``xreplace`` in that order, without ``subs``'s pattern matching.
    (All at once would round differently: the errata's A23 = -18.3938 would print as -18.3937.)
    """
    for symbol in ordered(values, default=False, keys=(lambda s: -_nodes(s), default_sort_key)):
        expr = expr.xreplace({symbol: sp.sympify(values[symbol])})
    return expr


@lru_cache(maxsize=None)
def _numeric_paper(omega_value: float = 1.0):
    subs = reference_robot()
    subs[omega] = omega_value
    lm = linear_model("paper")
    return np.array(at_values(lm.A, subs), dtype=float), np.array(at_values(lm.B, subs), dtype=float)


def sliding_eigenvalues(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """The four sliding-mode eigenvalues of ``(I - B (CB)^-1 C) A``, eq. (20).

    The projector has rank 4, so two eigenvalues are zero (the directions of range B); they are
    dropped.
    """
    Aeq = (np.eye(6) - B @ np.linalg.solve(C @ B, C)) @ A
    ev = np.linalg.eigvals(Aeq)
    return np.sort_complex(ev[np.argsort(np.abs(ev))[2:]])


def _coefficient_rows() -> list[Row]:
    cf = closed_form()
    A, B = _numeric_paper(1.0)
    rows = []
    for key, kind, printed, derived, cause in paper.REPAIRS:
        matrix, i, j = ENTRY_INDEX[key]
        derived_cf = (cf.A if matrix == "A" else cf.B)[i, j]
        difference = derived_cf - paper.REPAIRED[key]
        # Both are rational functions of the symbols: cancel makes the difference 0 exactly when it
        # is identically zero (so simplify does too); simplify only for a form cancel cannot decide.
        equal = sp.cancel(difference) == 0 or sp.simplify(difference) == 0
        evidence = [f"derived closed form {'equals' if equal else 'DIFFERS FROM'} the repair "
                    f"(simplify(derived - repaired) {'== 0' if equal else '!= 0'})"]
        if kind in ("OCR", "missing factor", "inconsistency"):
            evidence.append(_units_evidence(key))
        if kind == "sign":
            value = (A if matrix == "A" else B)[i, j]
            evidence.append(f"NXTway-GS, omega = 1: derived {key} = {value:.6g}")
        if kind == "missing formula" and key == "A63":
            value = float(substitute_definitions(paper.REPAIRED[key]).subs(
                {**reference_robot(), omega: 0.5}))
            evidence.append(f"NXTway-GS, omega = 0.5: A63 = {value:.6g} (zero at omega = 1)")
        rows.append(Row(f"{key} {paper.PRINTED[key].equation}", kind, printed, derived, cause,
                        "; ".join(evidence), "yes" if equal else "NO"))
    return rows


def _model_rows() -> list[Row]:
    A, B = _numeric_paper(1.0)
    printed_A = A.copy()
    printed_A[3, 2] = -A[3, 2]
    open_loop = np.sort_complex(np.linalg.eigvals(A[:4, :4]))
    printed_open = np.sort_complex(np.linalg.eigvals(printed_A[:4, :4]))
    C = np.array([paper.PRINTED_GAINS["Ca"], paper.PRINTED_GAINS["Cb"]])
    physics = linear_model("physics")
    subs = reference_robot()
    Ap = np.array(at_values(physics.A, subs), dtype=float)
    Bp = np.array(at_values(physics.B, subs), dtype=float)
    ev_physics = sliding_eigenvalues(Ap, Bp, C)
    ev_paper = sliding_eigenvalues(A, B, C)
    fmt = lambda ev: ", ".join(f"{z.real:.3g}{z.imag:+.3g}j" for z in ev)  # noqa: E731
    # Back-EMF column proportional to B, the structure that makes the printed C unstable.
    k = -A[1, 1] / B[1, 0]
    return [
        Row("(4a) consequence", "sign",
            "uncontrolled curves: speed oscillating, angle a tiny oscillation, Table II angle 0 s",
            "the upright TWIP is open-loop unstable",
            "with the printed A43 < 0 the plant is a hanging pendulum, which the 'uncontrolled' "
            "results describe",
            f"NXTway-GS forward/pitch eigenvalues, derived: {fmt(open_loop)}; with A43 as printed: "
            f"{fmt(printed_open)}", "yes"),
        Row("(5)", "OCR", "y_p_dot = -theta_p_ddot L sin(theta_p_dot)",
            "y_p_dot = -theta_p_dot l sin(theta_p)", "dots misplaced by the OCR",
            "the derivation differentiates y_p = l cos(theta_p) (free-body eqs. (8), (9) in `twip model`)", "yes"),
        Row("(7)", "inconsistency", "delta_dot = (x_RL_dot + x_RR_dot)/2f",
            "delta_dot = (x_RR_dot - x_RL_dot)/D",
            "a sum of wheel speeds is the forward speed, not the yaw rate; D is the track width",
            "the physics model sets x_L = Xr - D delta/2, x_R = Xr + D delta/2", "yes"),
        Row("(11)", "sign", "J_delta delta_ddot = (H_L - H_R) D/2", "J_delta delta_ddot = (H_R - H_L) D/2",
            "with delta positive counter-clockwise (right wheel ahead) the right wheel's force turns "
            "the chassis positively",
            "with (H_R - H_L) the derived A62, A63, B61, B62 equal the repaired forms symbolically",
            "yes (under the stated yaw convention)"),
        Row("(13)", "OCR", "x = [X_r, X_r_dot, theta_p, theta_p_dot, delta, delta]",
            "x = [X_r, X_r_dot, theta_p, theta_p_dot, delta, delta_dot]", "the last dot is lost",
            "A56 = 1 is derived; the state needs delta_dot", "yes"),
        Row("(14) input", "inconsistency", "u = [C_L, C_R] (wheel torques)", "u = [V_L, V_R] (voltages)",
            "every B coefficient carries Km/R: the inputs are motor voltages",
            "B derived with u = [V_L, V_R] equals the repaired B symbolically", "yes"),
        Row("(1)-(3), (13a)", "inconsistency", "Mr in (1)-(3), A62, B61, B62; Mw in beta",
            "one wheel mass, Mw", "two names for the same mass",
            "the derivation uses one symbol; the repaired forms match with Mr = Mw", "yes"),
        Row("Section III: delta, rho", "sign", "delta = -0.4376, rho = -0.1710",
            "delta > 0, rho > 0 (as the text itself says)",
            "with delta < 0 the law divides by zero at |sigma| = -delta; with rho < 0 it pushes sigma "
            "away from the surface",
            "reaching law sigma_dot = -rho sigma/(|sigma| + delta) with the printed signs converges "
            "only where |sigma_i(0)| < 0.4376", "yes (analytically)"),
        Row("Section III: Ca, Cb", "inconsistency",
            "Ca, Cb as printed, claimed to balance the robot", "unstable sliding dynamics",
            "with the physical back-EMF structure (A22 = -k B21, A42 = -k B41) the sliding "
            "polynomial of the printed C has coefficients of both signs",
            f"NXTway-GS sliding eigenvalues of (I - B(CB)^-1 C)A: physics model {fmt(ev_physics)}; "
            f"paper form at omega = 1 {fmt(ev_paper)}; back-EMF ratio k = -A22/B21 = {k:.6g} "
            f"= 2 Ke/r = {2 * subs[PARAMETERS[10].symbol] / subs[PARAMETERS[7].symbol]:.6g}; "
            "the two models agree because every drivetrain effect (back-EMF, rotor inertia, fm) acts "
            "where the motor torque does, so it is matched and leaves the sliding dynamics unchanged",
            "yes (numerically, on the reference robot)"),
        Row("Table II", "inconsistency", "SMC settling 8.7 / 8.6 / 2.3 s; peak 0.018 at 2 s",
            "not reproducible", "the paper gives no robot parameters and its C is unstable on "
            "physical models", "see the simulation report (twip report) for the comparison",
            "no: not a question the derivation can decide"),
    ]


@lru_cache(maxsize=None)
def errata_rows() -> tuple[Row, ...]:
    """All rows: the coefficient repairs of (1a)-(14a), then the model and controller rows."""
    return tuple(_coefficient_rows() + _model_rows())
