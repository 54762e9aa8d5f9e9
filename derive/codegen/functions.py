"""Every CasADi function of the generated ``twip_cas`` C: :func:`build_functions`.

The physics model's dynamics (:mod:`derive.codegen.planar`), its Jacobian, prepared split and RK4
steps, the linear models, the sliding-mode gains, each law of :data:`derive.laws.registry.LAWS`
(:mod:`derive.codegen.law_functions`) and the ``physics-3d`` functions and energies
(:mod:`derive.codegen.physics3d`), all in the same named inputs and sharing one translation cache.
:func:`derive.codegen.c_code.generate_c` writes them as C.
"""

from __future__ import annotations

import casadi as ca
import sympy as sp

from ..eliminate import DIST, U, X, nonlinear_state_space
from ..laws import smc
from ..laws.registry import LAWS
from ..linearize import linear_model
from ..symbols import PARAMETERS, omega
from .c_code import CFunction, c_function
from .law_functions import law_functions_of
from .physics3d import functions_3d
from .planar import solved_dynamics
from .translate import from_row_major, prepared_split, rk4, row_major, to_casadi, to_casadi_column, to_casadi_matrix

__all__ = ["build_functions"]


def build_functions(prefix: str = "twip_cas_") -> list[CFunction]:
    """All generated functions, named ``prefix + name``, inputs and outputs named.

    Returns
    -------
    list of CFunction
        dynamics, dynamics_jacobian, prepare, dynamics_prepared, dynamics_jacobian_prepared,
        linear_physics, linear_paper, smc_gains, one
        ``<law>_law`` per entry of :data:`derive.laws.registry.LAWS` (and ``<law>_start`` for a stateful
        law that has one), rk4_step, rk4_step_prepared, rk4_linear_step, and those of
        :func:`derive.codegen.physics3d.functions_3d` (dynamics_3d, dynamics_jacobian_3d, rk4_step_3d,
        energy, energy_3d).  The saturation and the non-finite guard
        before it are in the readable wrapper, which also composes the closed-loop step.
    """
    x, u, d = ca.SX.sym("x", 6), ca.SX.sym("u", 2), ca.SX.sym("d", 3)
    p = ca.SX.sym("p", len(PARAMETERS))
    w = ca.SX.sym("omega")
    dt = ca.SX.sym("dt")
    mapping = {s: x[i] for i, s in enumerate(X)}
    mapping.update({s: u[i] for i, s in enumerate(U)})
    mapping.update({s: d[i] for i, s in enumerate(DIST)})
    mapping.update({par.symbol: p[i] for i, par in enumerate(PARAMETERS)})
    mapping[omega] = w
    cache: dict = {}

    xdot = solved_dynamics(nonlinear_state_space("physics"), mapping, cache)
    dynamics = ca.Function(prefix + "dynamics", [x, u, d, p], [xdot],
                           ["x", "u", "d", "p"], ["xdot"])
    jac = ca.Function(prefix + "dynamics_jacobian", [x, u, d, p],
                      [row_major(ca.densify(ca.jacobian(xdot, x))),
                       row_major(ca.densify(ca.jacobian(xdot, u)))],
                      ["x", "u", "d", "p"], ["dfdx", "dfdu"])
    # The prepared split: parameter-only work once per robot, the rest every call.
    xdot_hot, q, prepared = prepared_split(xdot, p)
    prepare = ca.Function(prefix + "prepare", [p], [prepared], ["p"], ["q"])
    dynamics_prepared = ca.Function(prefix + "dynamics_prepared", [x, u, d, q], [xdot_hot],
                                    ["x", "u", "d", "q"], ["xdot"])
    jac_prepared = ca.Function(prefix + "dynamics_jacobian_prepared", [x, u, d, q],
                               [row_major(ca.densify(ca.jacobian(xdot_hot, x))),
                                row_major(ca.densify(ca.jacobian(xdot_hot, u)))],
                               ["x", "u", "d", "q"], ["dfdx", "dfdu"])

    def linear(name, inputs, input_names):
        lm = linear_model(name)
        outs = [row_major(to_casadi_matrix(M, mapping, cache)) for M in (lm.A, lm.B, lm.E)]
        return ca.Function(prefix + "linear_" + name, inputs, outs, input_names, ["A", "B", "E"])

    linear_physics = linear("physics", [p], ["p"])
    linear_paper = linear("paper", [p, w], ["p", "omega"])

    # Sliding-mode gains (19), from the SymPy expressions of derive.laws.smc.
    Cs, As, Bs = smc.matrix_symbols("C", 2, 6), smc.matrix_symbols("A", 6, 6), smc.matrix_symbols("B", 6, 2)
    C, A, B = ca.SX.sym("C", 12), ca.SX.sym("A", 36), ca.SX.sym("B", 12)
    E = ca.SX.sym("E", 18)
    smap = dict(mapping)
    for Msym, v in ((Cs, C), (As, A), (Bs, B)):
        smap.update({s: v[i] for i, s in enumerate(Msym)})      # sympy Matrix iterates row-major
    scache: dict = {}
    Kx, Mx, det = smc.gains(Cs, As, Bs)
    smc_gains = ca.Function(prefix + "smc_gains", [C, A, B],
                            [to_casadi_column(Kx, smap, scache), to_casadi_column(Mx, smap, scache),
                             to_casadi(det, smap, scache)],
                            ["C", "A", "B"], ["K", "M", "det_CB"])
    law_functions = [f for law in LAWS for f in law_functions_of(law, prefix, x, mapping)]
    rk4_step = ca.Function(prefix + "rk4_step", [x, u, d, p, dt],
                           [rk4(lambda z: dynamics(z, u, d, p), x, dt)],
                           ["x", "u", "d", "p", "dt"], ["x_next"])
    rk4_prepared = ca.Function(prefix + "rk4_step_prepared", [x, u, d, q, dt],
                               [rk4(lambda z: dynamics_prepared(z, u, d, q), x, dt)],
                               ["x", "u", "d", "q", "dt"], ["x_next"])
    Am, Bm, Em = (from_row_major(A, 6, 6), from_row_major(B, 6, 2), from_row_major(E, 6, 3))
    rk4_linear = ca.Function(prefix + "rk4_linear_step", [x, u, d, A, B, E, dt],
                             [rk4(lambda z: ca.mtimes(Am, z) + ca.mtimes(Bm, u) + ca.mtimes(Em, d), x, dt)],
                             ["x", "u", "d", "A", "B", "E", "dt"], ["x_next"])
    docs = {
        "dynamics": "physics model, eq. (12): xdot = f(x) + g(x) u + h(x) d",
        "dynamics_jacobian": "df/dx (6x6) and df/du (6x2) of the physics model",
        "prepare": "the physics model's derived constants q (parameter-only work) from p",
        "dynamics_prepared": "dynamics from the derived constants q of prepare",
        "dynamics_jacobian_prepared": "dynamics_jacobian from the derived constants q of prepare",
        "rk4_step_prepared": "rk4_step from the derived constants q of prepare",
        "linear_physics": "A, B, E of the physics model linearised about upright, eq. (14)",
        "linear_paper": "A, B, E of the paper form with omega, eq. (14) with (1a)-(14a) repaired",
        "smc_gains": "K = (CB)^-1 C A, M = (CB)^-1 and det(CB), eq. (19)",
        "rk4_step": "one RK4 step of the physics model, input held (zero-order hold)",
        "rk4_linear_step": "one RK4 step of x_dot = A x + B u + E d, input held",
    }
    for law in LAWS:
        docs[law.name + "_law"] = f"{law.title}, before saturation: {law.equation}"
        docs[law.name + "_start"] = f"{law.title}: internal state at the first call after a reset"
    out = []
    for f in (dynamics, jac, prepare, dynamics_prepared, jac_prepared, linear_physics, linear_paper,
              smc_gains, *law_functions, rk4_step, rk4_prepared, rk4_linear):
        out.append(c_function(f, docs[f.name()[len(prefix):]]))
    # physics-3d and the energies (derive/codegen/physics3d.py), in the same inputs.
    def translate(e):
        return to_casadi_column(e if isinstance(e, sp.MatrixBase) else sp.Matrix([e]), mapping, cache)

    out.extend(c_function(f, doc) for f, doc in functions_3d(prefix, x, u, d, p, dt, translate))
    return out
