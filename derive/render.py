"""Documents under ``generated/``: MODEL.md (the derived model, in LaTeX) and ERRATA.md."""

from __future__ import annotations

import sympy as sp

from . import freebody as fb
from . import rational
from .assumptions import MODELS
from .eliminate import nonlinear_state_space
from .errata import Row, reference_robot
from .laws.registry import LAWS
from .linearize import DEFINITIONS, OPERATING_POINT, closed_form, linear_model
from .model3d import report_terms, state_space_3d
from .parameters3d import PARAMETERS_3D
from .symbols import DISTURBANCE, INPUT, PARAMETER_SYMBOLS, PARAMETERS, STATE, Mwe, alpha, beta, gamma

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
           "`twip model` prints this file; `twip errata --full` the errata. State (eq. 13), input and "
           "disturbance:\n",
           "| vector | entries |", "|---|---|",
           "| x | " + ", ".join(f"`{n}` [{u}]" for n, u in STATE) + " |",
           "| u | " + ", ".join(f"`{n}` [{u}]" for n, u in INPUT) + " |",
           "| d | " + ", ".join(f"`{n}` [{u}]" for n, u in DISTURBANCE) + " |", "",
           "Robot parameters (the order of the vector `p` of the generated functions):\n",
           "| # | key | symbol | unit | allowed | meaning |", "|---|---|---|---|---|---|"]
    for i, p in enumerate(PARAMETERS):
        allowed = f"{p.minimum:g} to {p.maximum:g}"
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
        out.append("```math\nb = " + _latex(ss.forcing.applyfunc(rational.factor)) + "\n```\n")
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
    out.extend(_model_3d())
    out.append(_controllers_markdown())
    return "\n".join(out)


def _model_3d() -> list[str]:
    """The section on ``physics-3d`` (derived, tested, generated into C)."""
    ss, terms = state_space_3d(), report_terms()
    preset = {p.key: reference_robot()[p.symbol] for p in PARAMETERS_3D}
    out = ["## Model `physics-3d`\n",
           "The chassis and both wheels as rigid bodies in 3-D, the wheels rolling without slipping "
           "(nonholonomic), the drivetrain of `physics`: derived by Newton-Euler and checked against an "
           "independent derivation by Kane's method (the test suite compares the two). "
           "Anchors: Kim, Kim and Kwak, J. Intelligent and Robotic Systems 44 (2005) 25-46 (the "
           "modelling frame: forward motion, pitch and yaw under nonholonomic rolling); Pathak, "
           "Franch and Agrawal, IEEE T-RO 21(3) (2005) (the reduced state, with the position on the "
           "floor by quadrature). Neither paper's equations are transcribed; when comparing, check "
           "first that the inputs here are motor voltages through the `physics` drivetrain. `Xr` is the distance "
           "travelled along the path; on the floor $\\dot x = \\dot X_r \\cos\\delta$, "
           "$\\dot y = \\dot X_r \\sin\\delta$ (by quadrature). Generated into C as "
           "`twip_dynamics_3d`, `twip_dynamics_jacobian_3d`, `twip_rk4_step_3d` and "
           "`twip_energy_3d` (double and float), with the same state, input and parameter vector "
           "as `physics`.\n",
           "It uses the last two entries of the parameter vector `p`, which robot files may omit "
           "(the default rule then applies; the planar models ignore them):\n",
           "| key | symbol | unit | default rule | NXTway-GS |", "|---|---|---|---|---|"]
    for p in PARAMETERS_3D:
        out.append(f"| `{p.key}` | ${_latex(p.symbol)}$ | {p.unit} | ${_latex(p.default_rule)}$ "
                   f"({p.rule_doc}) | {preset[p.key]:.5g} |")
    out.append("")
    out.append(r"$M(\theta_p)\,\ddot q = b(x, u, d)$, rows (8), (10) about the axle, (11):" "\n")
    out.append("```math\nM = " + _latex(ss.mass_matrix) + "\n```\n")
    out.append("The forcing $b$ is that of `physics` plus the velocity-quadratic terms in "
               "$\\dot\\delta$ below; $M$ differs from that of `physics` in the lean-dependent "
               "yaw inertia $M_{33}$:\n")
    out.append("```math\n\\begin{aligned}\n" + "\\\\\n".join(
        f"{label} &= {_latex(terms[key])}" for label, key in (
            (r"b_1^{\text{new}}", "forward_new"), (r"b_2^{\text{new}}", "pitch_new"),
            (r"b_3^{\text{new}}", "yaw_new"), ("M_{33}", "yaw_inertia")))
        + "\n\\end{aligned}\n```\n")
    out.append(_reduction_3d(ss, terms))
    return out


def _controllers_markdown() -> str:
    """The generated control laws (derive/laws/registry.py): kind, equation, constants, state."""
    out = ["## Controllers\n",
           "One generated law per kind (the table below); each returns the voltage before the "
           "symmetric limit `|u_i| <= u_max`, which the C wrapper applies after checking that the "
           "value is finite. Integrators are forward Euler at the control period `dt`.\n",
           "References (speed and turn-rate commands): every kind also has `twip_<kind>_control_ref` "
           "(and `twip_control_ref`), which takes `twip_reference {x[6], u[2]}` and evaluates the law "
           "on the error `e = x - x_ref`, then adds the feed-forward `u_ff` before the finiteness check "
           "and the limit: `u = sat(u_ff + law(e))`; integral laws integrate the error. On the linear "
           "model, with `A x_ref + B u_ff = d/dt x_ref`, the error obeys the regulator's own closed "
           "loop. `twip_<kind>_control` is the same call with a zero reference. The runtime makes "
           "`x_ref`, `u_ff` from `v_ref`, `w_ref` (`twip_codegen/sim/reference.py`).\n",
           "| kind | law | constants | state |", "|---|---|---|---|"]
    for kind, law in enumerate(LAWS):
        constants = ", ".join(f"`{p.name}` {p.rows}x{p.cols} [{p.unit}]" for p in law.parameters) or "-"
        state = f"{law.state}: {law.state_doc}" if law.state else "-"
        equation = law.equation.replace("|", "\\|")     # a table cell
        out.append(f"| `TWIP_CTRL_{law.name.upper()}` = {kind} ({law.title}) | `{equation}` | "
                   f"{constants} | {state} |")
    return "\n".join(out) + "\n"


def errata_markdown(header: str, rows: tuple[Row, ...]) -> str:
    """ERRATA.md: one row per discrepancy between the printed paper and the derivation."""
    def cell(text: str) -> str:
        return text.replace("|", "\\|").replace("\n", " ")

    out = [header, "# Errata: the printed paper against the derivation\n",
           "`twip errata --full` prints this file (`twip errata`: the short table); machine-readable in the "
           "packaged `errata.json`. "
           "Classes: OCR, sign, missing factor, missing formula, inconsistency.\n",
           f"{len(rows)} rows.\n",
           "| where | class | printed | derived | cause | evidence | confirmed |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append("| " + " | ".join(cell(v) for v in (r.where, r.kind, f"`{r.printed}`",
                                                       f"`{r.derived}`", r.cause, r.evidence,
                                                       r.confirmed)) + " |")
    return "\n".join(out) + "\n"


def _reduction_3d(ss, terms) -> str:
    """What ``physics-3d`` reduces to, as computed on ``M`` and ``b`` (cheap: polynomial
    differences; ``tests/test_model3d.py`` checks the same on the accelerations)."""
    yaw, roll, wheel = (PARAMETER_SYMBOLS["body_yaw_inertia"], PARAMETERS_3D[0].symbol,
                        PARAMETERS_3D[1].symbol)
    planar = nonlinear_state_space("physics")

    def same(a, b):
        return sp.expand(sp.together(a - b)) == 0

    new = [terms["forward_new"], terms["pitch_new"], terms["yaw_new"]]
    forcing = all(same(ss.forcing[i] - new[i], planar.forcing[i]) for i in range(3))
    mass = all(same(ss.mass_matrix[i, j], planar.mass_matrix[i, j])
               for i in range(3) for j in range(3) if (i, j) != (2, 2))
    reduces = forcing and mass
    # About upright b = 0 and every new term is quadratic in the velocities, so the linearisation
    # is M(0)^-1 db/d(x, u, d): it equals physics' where M(0) does.
    upright = ss.mass_matrix[2, 2].subs(OPERATING_POINT)
    yaw_rows = same(upright, planar.mass_matrix[2, 2].subs(yaw, yaw + 2 * wheel)) and not upright.has(roll)

    def verdict(ok):
        return "holds" if ok else "DOES NOT HOLD"

    return (r"Computed by `make derive` on $M$ and $b$: the forcing is that of `physics` plus the "
            "new terms, and the mass matrix that of `physics` but for $M_{33}$, so that with "
            rf"$\dot\delta = 0$ the forward and pitch rows equal those of `physics` ({verdict(reduces)}). "
            "Every new term is quadratic in the velocities, so linearised about upright rows 1-4 "
            "of A, B and E equal those of `physics`, and rows 5-6 those of `physics` with "
            f"${_latex(yaw)}$ replaced by ${_latex(yaw + 2 * wheel)}$, the wheels' own yaw inertia, "
            f"with no ${_latex(roll)}$ ({verdict(reduces and yaw_rows)}).\n")
