"""Documents under ``generated/``: MODEL.md (the derived model, in LaTeX) and ERRATA.md."""

from __future__ import annotations

import sympy as sp

from . import freebody as fb
from .assumptions import MODELS
from .eliminate import nonlinear_state_space
from .errata import Row
from .linearize import DEFINITIONS, closed_form, linear_model
from .symbols import DISTURBANCE, INPUT, PARAMETERS, STATE, Mwe, alpha, beta, gamma

__all__ = ["model_markdown", "errata_markdown"]


def _latex(expr) -> str:
    return sp.latex(expr, mul_symbol=" ")


def _eq_block(equations) -> str:
    lines = [r"\begin{aligned}"]
    for label, eq in equations:
        lines.append(rf"&{_latex(eq.lhs)} = {_latex(eq.rhs)} &&\text{{{label}}}\\")
    lines.append(r"\end{aligned}")
    return "```math\n" + "\n".join(lines) + "\n```\n"


def _matrix_entries(name: str, M: sp.Matrix) -> str:
    rows = []
    for i in range(M.rows):
        for j in range(M.cols):
            if M[i, j] != 0:
                rows.append(f"{name}_{{{i + 1}{j + 1}}} &= {_latex(M[i, j])}")
    return "```math\n\\begin{aligned}\n" + "\\\\\n".join(rows) + "\n\\end{aligned}\n```\n"


def model_markdown(header: str) -> str:
    """MODEL.md: free-body equations, equations of motion, linear models, closed forms."""
    out = [header, "# The derived TWIP model\n",
           "Written by `make derive` from `derive/`. State (eq. 13), input and disturbance:\n",
           "| vector | entries |", "|---|---|",
           "| x | " + ", ".join(f"`{n}` [{u}]" for n, u in STATE) + " |",
           "| u | " + ", ".join(f"`{n}` [{u}]" for n, u in INPUT) + " |",
           "| d | " + ", ".join(f"`{n}` [{u}]" for n, u in DISTURBANCE) + " |", "",
           "Robot parameters (the order of the vector `p` of the generated functions):\n",
           "| # | key | symbol | unit | allowed | meaning |", "|---|---|---|---|---|---|"]
    for i, p in enumerate(PARAMETERS):
        allowed = "> 0" if p.constraint == "positive" else ">= 0"
        if p.default is not None:
            allowed += f", default {p.default:g}"
        out.append(f"| {i} | `{p.key}` | ${_latex(p.symbol)}$ | {p.unit} | {allowed} "
                   f"| {p.description} |")
    out.append("")
    for name, model in MODELS.items():
        out.append(f"## Model `{name}`\n")
        out.append(f"Wheel coupling: {model.wheel_coupling}; back-EMF: {model.back_emf} speed; "
                   f"drivetrain losses (n, Jm, fm, fw): {'yes' if model.drivetrain_losses else 'no'}.\n")
        eqs = fb.free_body_equations(model)
        labels = ["(1) left wheel", "(3) left wheel", "(1) right wheel", "(3) right wheel",
                  "(8)", "(9)", "(10)", "(11)"]
        out.append("Free-body equations, reaction forces unknown:\n")
        out.append(_eq_block(list(zip(labels, eqs))))
        ss = nonlinear_state_space(name)
        out.append("After eliminating the reaction forces, eq. (12) in the form "
                   r"$M(\theta_p)\,\ddot q = b(x, u, d)$, "
                   r"$\ddot q = [\ddot X_r, \ddot\theta_p, \ddot\delta]$:" "\n")
        out.append("```math\nM = " + _latex(ss.mass_matrix) + "\n```\n")
        out.append("```math\nb = " + _latex(ss.forcing.applyfunc(sp.factor)) + "\n```\n")
        if name != "paper-independent":
            lm = linear_model(name)
            out.append("Linearised about upright, eq. (14), the nonzero entries of A and B:\n")
            out.append(_matrix_entries("A", lm.A))
            out.append(_matrix_entries("B", lm.B))
    cf = closed_form()
    out.append("## The paper form in closed form, (1a)-(14a)\n")
    out.append("Derived by recognising the groups below in the linearised mass matrix:\n")
    out.append("```math\n\\begin{aligned}\n" + "\\\\\n".join(
        f"{_latex(s)} &= {_latex(DEFINITIONS[s])}" for s in (gamma, beta, alpha, Mwe))
        + "\n\\end{aligned}\n```\n")
    out.append(_matrix_entries("A", cf.A))
    out.append(_matrix_entries("B", cf.B))
    return "\n".join(out)


def errata_markdown(header: str, rows: tuple[Row, ...]) -> str:
    """ERRATA.md: one row per discrepancy between the printed paper and the derivation."""
    def cell(text: str) -> str:
        return text.replace("|", "\\|").replace("\n", " ")

    out = [header, "# Errata: the printed paper against the derivation\n",
           "Written by `make derive` (`derive/errata.py`); machine-readable in `errata.json`. "
           "Classes: OCR, sign, missing factor, missing formula, inconsistency.\n",
           f"{len(rows)} rows.\n",
           "| where | class | printed | derived | cause | evidence | confirmed |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append("| " + " | ".join(cell(v) for v in (r.where, r.kind, f"`{r.printed}`",
                                                       f"`{r.derived}`", r.cause, r.evidence,
                                                       r.confirmed)) + " |")
    return "\n".join(out) + "\n"
