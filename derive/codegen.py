"""SymPy -> CasADi -> C, in double and float, with provenance headers.

The derived SymPy expressions are translated node by node into CasADi SX (never re-typed).  The
integrator and the closed-loop step are composed in CasADi from the translated functions.  Two
precisions come from one source: ``double`` for simulation and ``float`` for microcontrollers, where
every maths call is made single-precision (``sinf``, ``cosf``, ...) and every literal a ``float``.

Matrices cross the C interface flattened row-major (``A[6][6]`` is ``A[36]``, ``A[i][j]`` at
``6*i + j``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import sympy as sp

from . import rational, smc
from .casadi_steps import rk4
from .casadi_steps import row_major as _row_major
from .codegen3d import functions_3d
from .eliminate import DIST, U, X, nonlinear_state_space
from .laws import LAWS
from .linearize import linear_model
from .symbols import PARAMETERS, omega

__all__ = ["to_casadi", "build_functions", "generate_c", "CFunction", "solved_dynamics", "collected", "prepared_split",
           "lane_kernel",
           "law_lane_kernel", "control_lanes", "lane_law_rows", "LANE_HELPERS"]


def to_casadi(expr: sp.Expr, mapping: dict, cache: dict | None = None) -> ca.SX:
    """Translate a SymPy expression into CasADi SX, node by node.

    Parameters
    ----------
    expr : sympy.Expr
    mapping : dict
        SymPy symbol -> CasADi SX scalar.
    cache : dict, optional
        Shared between calls so that common subexpressions translate once.
    """
    cache = {} if cache is None else cache
    if expr in cache:
        return cache[expr]
    if expr.is_Symbol:
        if expr not in mapping:
            raise KeyError(f"symbol {expr} has no CasADi counterpart")
        out = mapping[expr]
    elif expr.is_Integer or expr.is_Rational or expr.is_Float:
        out = ca.SX(float(expr))
    elif expr.is_Add:
        args = [to_casadi(a, mapping, cache) for a in expr.args]
        out = args[0]
        for a in args[1:]:
            out = out + a
    elif expr.is_Mul:
        args = [to_casadi(a, mapping, cache) for a in expr.args]
        out = args[0]
        for a in args[1:]:
            out = out * a
    elif expr.is_Pow:
        base, power = expr.args
        b = to_casadi(base, mapping, cache)
        if power == -1:
            out = 1 / b
        elif power.is_Integer and power > 0:
            out = b ** int(power) if power > 2 else (b * b if power == 2 else b)
        elif power.is_Integer:
            out = 1 / (b ** int(-power))
        elif power == sp.Rational(1, 2):
            out = ca.sqrt(b)
        else:
            out = b ** to_casadi(power, mapping, cache)
    elif isinstance(expr, (sp.sin, sp.cos, sp.tan, sp.Abs, sp.sign)):
        fn = {sp.sin: ca.sin, sp.cos: ca.cos, sp.tan: ca.tan, sp.Abs: ca.fabs, sp.sign: ca.sign}[expr.func]
        out = fn(to_casadi(expr.args[0], mapping, cache))
    elif isinstance(expr, (sp.Min, sp.Max)):
        fn = ca.fmin if isinstance(expr, sp.Min) else ca.fmax
        args = [to_casadi(a, mapping, cache) for a in expr.args]
        out = args[0]
        for a in args[1:]:
            out = fn(out, a)
    elif isinstance(expr, sp.Piecewise):
        # Anti-windup (derive/law.py): ``(a, cond), (b, True)`` becomes ``cond ? a : b``.
        out = to_casadi(expr.args[-1][0], mapping, cache)
        if expr.args[-1][1] != sp.true:
            raise TypeError(f"a Piecewise needs a final (value, True) branch: {expr}")
        for value, cond in reversed(expr.args[:-1]):
            out = ca.if_else(to_casadi(cond, mapping, cache), to_casadi(value, mapping, cache), out)
    elif isinstance(expr, (sp.StrictGreaterThan, sp.StrictLessThan)):
        a, b = (to_casadi(e, mapping, cache) for e in expr.args)
        out = a > b if isinstance(expr, sp.StrictGreaterThan) else a < b
    elif isinstance(expr, (sp.And, sp.Or)):
        fn = ca.logic_and if isinstance(expr, sp.And) else ca.logic_or
        args = [to_casadi(a, mapping, cache) for a in expr.args]
        out = args[0]
        for a in args[1:]:
            out = fn(out, a)
    else:
        raise TypeError(f"no CasADi translation for {type(expr).__name__}: {expr}")
    cache[expr] = out
    return out


def _matrix(expr: sp.Matrix, mapping, cache) -> ca.SX:
    return ca.vertcat(*[to_casadi(e, mapping, cache) for e in expr])


def _c_function(f: ca.Function, doc: str) -> "CFunction":
    """``f`` with its doc line and the sizes of its inputs and outputs (by name)."""
    shapes = {f.name_in(i): f.size1_in(i) * f.size2_in(i) for i in range(f.n_in())}
    shapes.update({f.name_out(i): f.size1_out(i) * f.size2_out(i) for i in range(f.n_out())})
    return CFunction(f, doc, shapes)


def _from_row_major(v: ca.SX, rows: int, cols: int) -> ca.SX:
    return ca.reshape(v, cols, rows).T


def collected(expr: sp.Expr, generators: list, mapping: dict, cache: dict) -> ca.SX:
    """``expr`` as a sum of monomials in ``generators`` times parameter-only coefficients.

    Each coefficient is one factored SymPy expression of the robot parameters, so that the
    prepared split (:func:`prepared_split`) takes it whole into one derived constant and the hot
    code keeps only ``monomial * constant`` terms (the state's product first).  Monomials are
    ordered (deterministic output).
    """
    poly = sp.Poly(sp.expand(expr), *generators)
    gens = [to_casadi(g, mapping, cache) for g in generators]
    out = ca.SX(0)
    for powers, coeff in sorted(poly.terms()):
        term = None
        for g, k in zip(gens, powers):
            for _ in range(k):
                term = g if term is None else term * g
        c = to_casadi(rational.factor(coeff), mapping, cache)
        out = out + (c if term is None else term * c)
    return out


def solved_dynamics(ss, mapping: dict, cache: dict) -> ca.SX:
    """``x_dot`` of eq. (12) from ``M(theta_p) qddot = b``, solved with the block structure.

    The mass matrix is ``[[m11, m12, 0], [m21, m22, 0], [0, 0, m33]]`` (pitch and forward motion
    coupled, yaw apart), so ``qddot`` is a 2x2 solve with one shared reciprocal determinant
    ``1 / (m11 m22 - m12 m21)`` and a product with the parameter-only ``1 / m33``: far fewer
    operations than the expanded symbolic inverse of
    :func:`derive.eliminate.nonlinear_state_space` (``rhs``), which the tests compare it with.
    Every entry of ``M`` and ``b`` is first written as parameter-only coefficients times
    monomials in ``sin(theta_p), cos(theta_p)``, the velocities, ``u`` and ``d`` (:func:`collected`).

    Parameters
    ----------
    ss : derive.eliminate.StateSpace
    mapping, cache : dict
        As for :func:`to_casadi`.

    Returns
    -------
    casadi.SX, shape (6, 1)
        ``x_dot`` in the state order of eq. (13).
    """
    M, b = ss.mass_matrix, ss.forcing
    if any(M[i, j] != 0 for i, j in ((0, 2), (1, 2), (2, 0), (2, 1))):
        raise ValueError(f"model {ss.model!r}: the mass matrix does not have the block structure")
    # Velocities first: a product that overflows (theta_p_dot^2 = inf) stays non-finite after the
    # sine (inf * 0 = NaN) instead of being zeroed by it, as in the solved model's fractions.
    generators = [X[1], X[3], X[5], *U, *DIST, sp.sin(X[2]), sp.cos(X[2])]
    m = [[collected(M[i, j], generators, mapping, cache) for j in range(2)] for i in range(2)]
    if sp.expand(M[0, 1] - M[1, 0]) == 0:
        # symmetric (Lagrange's mass matrix): m21 is m12's expression, written once (the same
        # operations on the same values, so the same numbers, with fewer of them per stage)
        m[1][0] = m[0][1]
    f = [collected(b[i], generators, mapping, cache) for i in range(3)]
    if any((M[2, 2].has(g) for g in generators)):
        raise ValueError(f"model {ss.model!r}: m33 depends on the state")
    inv_det = 1 / (m[0][0] * m[1][1] - m[0][1] * m[1][0])
    xr_dd = (m[1][1] * f[0] - m[0][1] * f[1]) * inv_det
    pitch_dd = (m[0][0] * f[1] - m[1][0] * f[0]) * inv_det
    yaw_dd = f[2] * to_casadi(rational.factor(1 / M[2, 2]), mapping, cache)
    x = [mapping[s] for s in X]
    return ca.vertcat(x[1], xr_dd, x[3], pitch_dd, x[5], yaw_dd)


def prepared_split(expr: ca.SX, p: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Split ``expr(x, p)`` into parameter-only work and the rest (``casadi.extract_parametric``).

    Returns
    -------
    hot : casadi.SX
        ``expr`` in terms of the new symbols ``q`` (and not of ``p``).
    q : casadi.SX, shape (n, 1)
        The derived constants' symbols.
    prepared : casadi.SX, shape (n, 1)
        Each derived constant as a function of ``p`` only.
    """
    hot, symbols, parametric = ca.extract_parametric(expr, p, {"extract_trivial": True, "prefix": "q_"})
    if ca.depends_on(hot, p):
        raise RuntimeError("the prepared split left a parameter in the hot expression")
    return hot, ca.vertcat(*symbols), ca.vertcat(*parametric)


@dataclass(frozen=True)
class CFunction:
    """One generated function and what its inputs and outputs mean (for the docs)."""

    function: ca.Function
    doc: str
    shapes: dict


def build_functions(prefix: str = "twip_cas_") -> list[CFunction]:
    """All generated functions, named ``prefix + name``, inputs and outputs named.

    Returns
    -------
    list of CFunction
        dynamics, dynamics_jacobian, prepare, dynamics_prepared, dynamics_jacobian_prepared,
        linear_physics, linear_paper, smc_gains, one
        ``<law>_law`` per entry of :data:`derive.laws.LAWS` (and ``<law>_start`` for a stateful
        law that has one), rk4_step, rk4_step_prepared, rk4_linear_step, and those of
        :func:`derive.codegen3d.functions_3d` (dynamics_3d, dynamics_jacobian_3d, rk4_step_3d,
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
                      [_row_major(ca.densify(ca.jacobian(xdot, x))),
                       _row_major(ca.densify(ca.jacobian(xdot, u)))],
                      ["x", "u", "d", "p"], ["dfdx", "dfdu"])
    # The prepared split: parameter-only work once per robot, the rest every call.
    xdot_hot, q, prepared = prepared_split(xdot, p)
    prepare = ca.Function(prefix + "prepare", [p], [prepared], ["p"], ["q"])
    dynamics_prepared = ca.Function(prefix + "dynamics_prepared", [x, u, d, q], [xdot_hot],
                                    ["x", "u", "d", "q"], ["xdot"])
    jac_prepared = ca.Function(prefix + "dynamics_jacobian_prepared", [x, u, d, q],
                               [_row_major(ca.densify(ca.jacobian(xdot_hot, x))),
                                _row_major(ca.densify(ca.jacobian(xdot_hot, u)))],
                               ["x", "u", "d", "q"], ["dfdx", "dfdu"])

    def linear(name, inputs, input_names):
        lm = linear_model(name)
        outs = [_row_major(_matrix_2d(M, mapping, cache)) for M in (lm.A, lm.B, lm.E)]
        return ca.Function(prefix + "linear_" + name, inputs, outs, input_names, ["A", "B", "E"])

    linear_physics = linear("physics", [p], ["p"])
    linear_paper = linear("paper", [p, w], ["p", "omega"])

    # Sliding-mode gains (19), from the SymPy expressions of derive.smc.
    Cs, As, Bs = smc.matrix_symbols("C", 2, 6), smc.matrix_symbols("A", 6, 6), smc.matrix_symbols("B", 6, 2)
    C, A, B = ca.SX.sym("C", 12), ca.SX.sym("A", 36), ca.SX.sym("B", 12)
    E = ca.SX.sym("E", 18)
    smap = dict(mapping)
    for Msym, v in ((Cs, C), (As, A), (Bs, B)):
        smap.update({s: v[i] for i, s in enumerate(Msym)})      # sympy Matrix iterates row-major
    scache: dict = {}
    Kx, Mx, det = smc.gains(Cs, As, Bs)
    smc_gains = ca.Function(prefix + "smc_gains", [C, A, B],
                            [_matrix(Kx, smap, scache), _matrix(Mx, smap, scache),
                             to_casadi(det, smap, scache)],
                            ["C", "A", "B"], ["K", "M", "det_CB"])
    law_functions = [f for law in LAWS for f in law_functions_of(law, prefix, x, mapping)]
    rk4_step = ca.Function(prefix + "rk4_step", [x, u, d, p, dt],
                           [rk4(lambda z: dynamics(z, u, d, p), x, dt)],
                           ["x", "u", "d", "p", "dt"], ["x_next"])
    rk4_prepared = ca.Function(prefix + "rk4_step_prepared", [x, u, d, q, dt],
                               [rk4(lambda z: dynamics_prepared(z, u, d, q), x, dt)],
                               ["x", "u", "d", "q", "dt"], ["x_next"])
    Am, Bm, Em = (_from_row_major(A, 6, 6), _from_row_major(B, 6, 2), _from_row_major(E, 6, 3))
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
        out.append(_c_function(f, docs[f.name()[len(prefix):]]))
    # physics-3d and the energies (derive/codegen3d.py), in the same inputs.
    def translate(e):
        return _matrix(e if isinstance(e, sp.MatrixBase) else sp.Matrix([e]), mapping, cache)

    out.extend(_c_function(f, doc) for f, doc in functions_3d(prefix, x, u, d, p, dt, translate))
    return out


def law_symbols(law) -> tuple:
    """SymPy symbols of a law: ``(x, z, parameters, dt, u_ff, u_max)``; 1x1 parameters are scalars."""
    xs = sp.Matrix(X)
    zs = smc.matrix_symbols("z", law.state, 1) if law.state else None
    params = {}
    for par in law.parameters:
        # Distinct names: the state already has a symbol called delta (yaw).
        m = smc.matrix_symbols(f"{law.name}_{par.name}", par.rows, par.cols)
        params[par.name] = m[0, 0] if par.size == 1 else m
    return (xs, zs, params, sp.Symbol("dt_control", real=True), smc.matrix_symbols("u_ff", 2, 1),
            sp.Symbol("u_max", positive=True))


def law_functions_of(law, prefix: str, x: ca.SX, mapping: dict) -> list:
    """CasADi functions ``<law>_law(x, [z], parameters..., [dt], [u_ff, u_max]) -> (u, sigma, [z_next])``
    (``u_ff``, ``u_max`` for a law with anti-windup) and, for a stateful law with a start rule,
    ``<law>_start(x, parameters...) -> z0``."""
    xs, zs, params, dts, uffs, umaxs = law_symbols(law)
    lmap = {s: x[i] for i, s in enumerate(X)}
    inputs, names = [x], ["x"]
    if law.state:
        z = ca.SX.sym("z", law.state)
        lmap.update({s: z[i] for i, s in enumerate(zs)})
        inputs.append(z)
        names.append("z")
    par_inputs = []
    for par in law.parameters:
        v = ca.SX.sym(par.name, par.size)
        sym = params[par.name]
        for i, s in enumerate([sym] if par.size == 1 else list(sym)):
            lmap[s] = v[i]
        par_inputs.append(v)
    inputs += par_inputs
    names += [par.name for par in law.parameters]
    dt = ca.SX.sym("dt")
    if law.state:
        lmap[dts] = dt
        inputs.append(dt)
        names.append("dt")
    if law.anti_windup:
        u_ff, u_max = ca.SX.sym("u_ff", 2), ca.SX.sym("u_max")
        lmap.update({s: u_ff[i] for i, s in enumerate(uffs)})
        lmap[umaxs] = u_max
        inputs += [u_ff, u_max]
        names += ["u_ff", "u_max"]
    cache: dict = {}
    u, sigma, z_next = law.law(xs, zs, params, dts, uffs, umaxs)
    outs = [_matrix(u, lmap, cache), _matrix(sigma, lmap, cache)]
    out_names = ["u", "sigma"]
    if law.state:
        outs.append(_matrix(z_next, lmap, cache))
        out_names.append("z_next")
    functions = [ca.Function(prefix + law.name + "_law", inputs, outs, names, out_names)]
    if law.state and law.start is not None:
        z0 = law.start(xs, params)
        functions.append(ca.Function(prefix + law.name + "_start", [x, *par_inputs],
                                     [_matrix(z0, lmap, cache)],
                                     ["x"] + [par.name for par in law.parameters], ["z0"]))
    return functions


def _matrix_2d(M: sp.Matrix, mapping, cache) -> ca.SX:
    """A SymPy matrix as a CasADi matrix of the same shape."""
    rows = [ca.horzcat(*[to_casadi(M[i, j], mapping, cache) for j in range(M.cols)])
            for i in range(M.rows)]
    return ca.vertcat(*rows)


_MATH = ("sin", "cos", "tan", "sqrt", "fabs", "fmin", "fmax", "exp", "log", "pow", "floor",
         "ceil", "fmod", "atan2", "asin", "acos", "atan", "sinh", "cosh", "tanh", "copysign")
_LITERAL = re.compile(r"(?<![\w.])(\d+\.\d+(?:e[+-]?\d+)?)(?![\w.])")


def to_single_precision(code: str) -> str:
    """Make CasADi's float build single-precision throughout.

    CasADi writes ``sin``, ``fabs``, ... and double literals even with ``casadi_real=float``; on a
    Cortex-M4F each of those pulls in a software double routine.  This rewrites maths calls to their
    ``f`` forms and gives every floating literal an ``f`` suffix.
    """
    code = re.sub(r"(?<![\w.])(" + "|".join(_MATH) + r")\(", r"\1f(", code)
    return _LITERAL.sub(r"\1f", code)


SINCOS_HEADER = "twip_sincos.h"


def one_sincos(code: str) -> str:
    """Make CasADi's double C call ``twip_sin``/``twip_cos`` (``derive/templates/twip_sincos.h``).

    The lane kernel (:func:`lane_kernel`) calls the same two functions, so that the scalar and the
    vectorised steps compute the same numbers bit for bit (libm's and libmvec's differ).
    """
    code = re.sub(r"(?<![\w.])(sin|cos)\(", r"twip_\1(", code)
    # TWIP_SINCOS_SCALAR: the scalar code's shortcut near zero (the same values; see the header).
    return code.replace("#include <math.h>\n", f'#include <math.h>\n#define TWIP_SINCOS_SCALAR 1\n'
                        f'#include "{SINCOS_HEADER}"\n', 1)


def required_inputs(code: str) -> str:
    """CasADi's reads of an input, ``arg[i]? arg[i][j] : 0`` (a NULL input reads as zeros), as
    ``arg[i][j]``: the readable wrappers (``twip.c``) pass every input, and the test of each read
    costs about 7 % of the scalar closed-loop step.  The values read are the same."""
    return re.sub(r"arg\[(\d+)\]\? arg\[\1\]\[(\d+)\] : 0", r"arg[\1][\2]", code)


# The steps of the compiled simulation loops (csrc/runtime.c): also built for AVX2 (hot_clones).
HOT_STEPS = ("rk4_step_prepared", "rk4_step_3d_prepared", "rk4_linear_step")

HOT_CLONES = """
/* The RK4 steps of the simulation loops also built for AVX2 on x86-64 Linux with GCC (function
 * multiversioning: the loader picks the build the CPU runs; TWIP_NO_CLONES: one build).  The same
 * IEEE operations in both (no contraction: -ffp-contract=off, and GCC's avx2 target has no FMA),
 * so the same numbers bit for bit on any CPU; VEX's three-operand form needs fewer register
 * copies: about 6 % of the scalar closed-loop period. */
#if defined(__x86_64__) && defined(__linux__) && defined(__GLIBC__) && defined(__GNUC__) && \\
    !defined(__clang__) && __GNUC__ >= 6 && !defined(TWIP_NO_CLONES)
#define TWIP_HOT_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define TWIP_HOT_CLONES
#endif
"""


def hot_clones(code: str, basename: str) -> str:
    """Mark the bodies of the :data:`HOT_STEPS` a file has (the model's, not the estimator's) in
    CasADi's double C with ``TWIP_HOT_CLONES`` (:data:`HOT_CLONES`, defined after the includes).
    Each body is the static function after the comment CasADi writes with the function's name;
    the code is otherwise unchanged."""
    marked = 0
    for step in HOT_STEPS:
        pattern = rf"(/\* {basename}_{step}:\([^\n]*\*/\n)static int (casadi_f\d+)\("
        code, n = re.subn(pattern, r"\1TWIP_HOT_CLONES static int \2(", code)
        marked += n
    if not marked:
        return code
    return code.replace(f'#include "{SINCOS_HEADER}"\n', f'#include "{SINCOS_HEADER}"\n{HOT_CLONES}', 1)


def strict_c(code: str) -> str:
    """Make CasADi's C clean under ``-std=c99 -Wall -Wextra -pedantic -Werror``.

    Possibly unused ``arg``, ``iw``, ``w``, ``mem`` parameters are voided, and the maths helpers CasADi leaves with
    external linkage become ``static`` (so two generated files never collide).
    """
    code = re.sub(r"^casadi_real (casadi_\w+)\(", r"static casadi_real \1(", code, flags=re.M)
    # casadi_fmin / casadi_fmax (the anti-windup's limits) by comparisons, not C99's fmin/fmax: on
    # the Cortex-M4F those are library calls (the nxtOSEK drop-in calls no libm beyond sinf, cosf,
    # sqrtf).  Equal for finite arguments, which the laws' NaN guard ensures before they run.
    code = re.sub(r"/\* Pre-c99 compatibility \*/\n#if __STDC_VERSION__ < 199901L\n  (return x[<>]y \? x : y;)\n"
                  r"#else\n  return fm(?:in|ax)f?\(x, y\);\n#endif\n", r"  \1\n", code)
    lines = []
    for line in code.splitlines():
        lines.append(line)
        m = re.match(r"^(?:static |CASADI_SYMBOL_EXPORT )[\w ]+?\b\w+\((.*)\)\s*\{$", line)
        if m:
            names = [a.split()[-1].lstrip("*") for a in m.group(1).split(",") if a.strip() != "void"]
            # arg too: a law that ignores its inputs (no control) never reads it.
            unused = [n for n in names if n in ("arg", "iw", "w", "mem")]
            if unused:
                lines.append("  " + " ".join(f"(void){n};" for n in unused))
    return "\n".join(lines) + "\n"


def generate_c(functions: list[CFunction], directory: Path, basename: str, real: str,
               header: str) -> list[Path]:
    """Write ``basename.c`` and ``basename.h`` with CasADi, then post-process them.

    Parameters
    ----------
    functions : list of CFunction
    directory : Path
    basename : str
        File base name; also CasADi's prefix for internal symbols.
    real : str
        ``"double"`` or ``"float"``.
    header : str
        Provenance comment put first in each file.
    """
    directory.mkdir(parents=True, exist_ok=True)
    gen = ca.CodeGenerator(basename + ".c", {"with_header": True, "casadi_real": real,
                                             "casadi_int": "int", "with_mem": False})
    for f in functions:
        gen.add(f.function)
    gen.generate(str(directory) + "/")
    written = []
    for suffix in (".c", ".h"):
        path = directory / (basename + suffix)
        code = path.read_text()
        if real == "float":
            code = to_single_precision(code)
        elif suffix == ".c":
            code = required_inputs(one_sincos(code))
        code = strict_c(code)
        if real != "float" and suffix == ".c":
            code = hot_clones(code, basename)
        path.write_text(header + code)
        written.append(path)
    return written


def _casadi_body(function: ca.Function) -> tuple[str, str]:
    """CasADi's C body of one SX function: ``(declarations, statements)``.

    The statements are a straight line of scalar assignments that read ``arg[i][j]`` (as
    ``arg[i]? arg[i][j] : 0``) and write ``res[i][j]`` (as ``if (res[i]!=0) res[i][j]=``)."""
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator("lanes.c", {"casadi_real": "double", "casadi_int": "int", "with_mem": False})
        gen.add(function)
        gen.generate(tmp + "/")
        code = (Path(tmp) / "lanes.c").read_text()
    body = re.search(r"^static int casadi_f0\(.*?\{\n(.*?)^  return 0;\n\}", code, re.S | re.M).group(1)
    body = body.replace("  (void)arg; (void)iw; (void)w; (void)mem;\n", "")
    declarations = "".join(re.findall(r"^  casadi_real [^;]*;\n", body, re.M))
    return declarations, body.replace(declarations, "")


# CasADi's maths helpers as the lane code spells them: the same operations as the definitions in
# the scalar C (casadi_sq is x*x, casadi_fabs C99's fabs, casadi_sign and, after strict_c,
# casadi_fmin/fmax comparisons; see LANE_HELPERS), sin and cos the scalar code's twip_sin/twip_cos.
LANE_HELPERS = """/* Each law's body is inlined into every call of the dispatch, with has_ref and fresh constant. */
#if defined(__GNUC__)
#define TWIP_LANE_INLINE static inline __attribute__((always_inline))
#else
#define TWIP_LANE_INLINE static inline
#endif
static inline double twip_lane_sign(double x) { return x<0 ? -1 : x>0 ? 1 : x; }
static inline double twip_lane_fmin(double x, double y) { return x<y ? x : y; }
static inline double twip_lane_fmax(double x, double y) { return x>y ? x : y; }
"""


def _lane_statements(function: ca.Function, name: str, read, write) -> str:
    """The body of ``function`` for one lane ``k``: ``read(i, j)`` and ``write(i, j)`` give the C of
    input ``i``'s entry ``j`` and of output ``i``'s entry ``j``; declarations first, in a block."""
    declarations, body = _casadi_body(function)
    body = re.sub(r"arg\[(\d+)\]\? arg\[\1\]\[(\d+)\] : 0", lambda m: read(int(m.group(1)), int(m.group(2))), body)
    body = re.sub(r"if \(res\[(\d+)\]!=0\) res\[\1\]\[(\d+)\]=",
                  lambda m: write(int(m.group(1)), int(m.group(2))) + "=", body)
    body = re.sub(r"casadi_sq\((a\d+)\)", r"(\1*\1)", body)
    body = re.sub(r"casadi_fabs\(", "fabs(", body)
    # && and || without short-circuit (the same 0 or 1, no control flow in the lane loop).
    body = re.sub(r"\((a\d+)(&&|\|\|)(a\d+)\)",
                  lambda m: f"(({m.group(1)}!=0){m.group(2)[0]}({m.group(3)}!=0))", body)
    body = re.sub(r"casadi_(sign|fmin|fmax)\(", r"twip_lane_\1(", body)
    # sin and cos: the scalar code's twip_sin and twip_cos (twip_sincos.h), inlined and vectorised.
    body = re.sub(r"(?<![\w.])(sin|cos)\(", r"twip_\1(", body)
    if re.search(r"\b(arg|res|iw|w|casadi_\w+)\b", body.replace("casadi_real", "")):
        raise RuntimeError(f"{name}: the CasADi body uses something the lane loop does not provide")
    return (declarations + body).replace("casadi_real", "double")


def lane_kernel(function: ca.Function, name: str, inputs: list[str], output: str,
                signature: list[str]) -> str:
    """A structure-of-arrays loop over ``n`` lanes around one scalar CasADi function.

    CasADi's C body of an SX function is a straight line of scalar assignments that reads
    ``arg[i][j]`` and writes ``res[0][j]``.  Here it becomes the body of a ``#pragma omp simd``
    loop over lanes ``k``: input ``i``'s entry ``j`` is read from ``inputs[i][j * ld + k]`` (an
    input of size 1 named ``dt`` is a scalar shared by all lanes), and output entry ``j`` is
    written to ``output[j * ld + k]``.  Every lane computes exactly the scalar function's
    operations in the same order; ``sin`` and ``cos`` become ``twip_sin``/``twip_cos``
    (``twip_sincos.h``, branch-free and inlined), the functions the scalar code calls, so that
    each lane's result equals the scalar function's bit for bit.

    Parameters
    ----------
    function : casadi.Function
        One output; every input an array of the lanes except a scalar ``dt``.
    name : str
        The C function's name.
    inputs, output : list of str, str
        C names of the inputs (in the function's order) and of the output.
    signature : list of str
        The inputs in the order of the C parameters (after ``n, ld``).

    Returns
    -------
    str
        The C definition (needs ``twip_sincos.h``).
    """
    def read(i, j):
        if function.numel_in(i) == 1 and inputs[i] == "dt":
            return inputs[i]
        return f"{inputs[i]}[{j} * ld + k]"

    body = _lane_statements(function, name, read, lambda i, j: f"{output}[{j} * ld + k]")
    params = ", ".join(f"double {n}" if n == "dt" else f"const double *{n}" for n in signature)
    lines = [f"void {name}(int n, int ld, {params}, double *{output}) {{", "    int k;",
             "#pragma omp simd", "    for (k = 0; k < n; ++k) {"]
    lines += ["    " + line for line in body.splitlines()]
    lines += ["    }", "}"]
    return "\n".join(lines) + "\n"


def lane_law_rows(laws) -> int:
    """Doubles of a controller's constants (the union ``twip_controller.law``): the largest law's."""
    return max(sum(par.size for par in law.parameters) for law in laws)


def law_lane_kernel(law, law_fn: ca.Function, start_fn: ca.Function | None, rows: int) -> str:
    """``twip_<law>_control_lanes_body``: ``twip_<law>_control_ref`` over ``n`` lanes, structure of arrays.

    One ``#pragma omp simd`` loop whose body is, for lane ``k``, what the scalar wrapper
    (``derive/templates/twip.c.j2``) does around CasADi's law, with its branches as selects: the
    non-finite guard of the state and the reference, the error ``e = x - x_ref``, the internal
    state (from ``<law>_start`` at the first call after a reset, else held), CasADi's body of
    ``<law>_law`` (inlined: the same IEEE operations), the feed-forward, the check of the law's
    value, the saturation ``|u| <= u_max`` and the state update of a successful call.  A call that
    fails leaves zero volts, the sigma the scalar call leaves and the lane's state unchanged.

    Lane ``k`` reads its controller from ``c[row * ld + k]``: rows ``0 .. rows - 1`` the law's
    constants in the order of its struct, row ``rows`` ``u_max`` and ``rows + 1`` ``dt``; its
    state ``z[i * ld + k]`` and ``started[k]``; ``x[j * ld + k]``; the reference row
    ``r[j * ld + k]`` (``x_ref`` 0-5, ``u_ff`` 6-7) when ``has_ref``.  ``fresh`` (some lane not
    started) is a compile-time constant of each inlined copy, as ``has_ref`` is.
    """
    offsets, at = {}, 0
    for par in law.parameters:
        offsets[par.name] = at
        at += par.size
    n = law.state
    names = [law_fn.name_in(i) for i in range(law_fn.n_in())]

    def read(fn_names):
        def f(i, j):
            name = fn_names[i]
            if name == "x":
                return f"e_{j}"
            if name == "z":
                return f"zin_{j}"
            if name == "dt":
                return f"c[{rows + 1} * ld + k]"
            if name == "u_max":
                return f"c[{rows} * ld + k]"
            if name == "u_ff":
                return f"uff_{j}"
            return f"c[{offsets[name] + j} * ld + k]"
        return f

    outs = ["raw", "sig", "zn"]
    body = _lane_statements(law_fn, law_fn.name(), read(names), lambda i, j: f"{outs[i]}_{j}")
    start = ""
    if n and start_fn is not None:
        start_names = [start_fn.name_in(i) for i in range(start_fn.n_in())]
        start = _lane_statements(start_fn, start_fn.name(), read(start_names), lambda i, j: f"zin_{j}")
    local = [f"e_{j}" for j in range(6) if re.search(rf"\be_{j}\b", body + start)]
    local += ["uff_0", "uff_1", "raw_0", "raw_1", "sig_0", "sig_1", "sat_0", "sat_1", "u_max"]
    local += [f"{v}_{i}" for v in ("zs", "zin", "zn") for i in range(n)]
    lines = [f"TWIP_LANE_INLINE void twip_{law.name}_control_lanes_body(int n, int ld, const double *c, double *z,",
             "        int *started, const double *x, const double *r, double *u, double *sigma, int *status,",
             "        const int has_ref, const int fresh) {",
             "    int k;"]
    if not n:
        lines.append("    (void)z; (void)started; (void)fresh;")
    lines += ["#pragma omp simd", "    for (k = 0; k < n; ++k) {",
              "        double " + ", ".join(local) + ";",
              "        /* the guard: a non-finite state or reference refuses the call (x - x is NaN"
              " exactly for an infinite or NaN x) */",
              "        const double fx = " + " + ".join(f"(x[{j} * ld + k] - x[{j} * ld + k])" for j in range(6)) + ";",
              "        const double fr = has_ref ? "
              + " + ".join(f"(r[{j} * ld + k] - r[{j} * ld + k])" for j in range(8)) + " : 0.0;",
              "        const int ok_in = (fx == fx) & (fr == fr);",
              "        int ok;"]
    lines += [f"        e_{j} = has_ref ? x[{j} * ld + k] - r[{j} * ld + k] : x[{j} * ld + k];" for j in range(6)
              if f"e_{j}" in local]
    lines += [f"        uff_{j} = has_ref ? r[{6 + j} * ld + k] : 0.0;" for j in range(2)]
    for i in range(n):
        lines.append(f"        zs_{i} = z[{i} * ld + k];")
    if n:
        if start:
            lines.append("        if (fresh) {                   /* the state at the first call after a reset */")
            lines += ["            {"] + ["          " + line for line in start.splitlines()] + ["            }"]
            lines += [f"            zin_{i} = started[k] ? zs_{i} : zin_{i};" for i in range(n)]
        else:
            lines.append("        if (fresh) {                   /* zero at the first call after a reset */")
            lines += [f"            zin_{i} = started[k] ? zs_{i} : 0;" for i in range(n)]
        lines += ["        } else {"] + [f"            zin_{i} = zs_{i};" for i in range(n)] + ["        }"]
    lines += ["        {                              /* the law (CasADi) */"]
    lines += ["      " + line for line in body.splitlines()]
    lines += ["        }"]
    lines += [f"        raw_{j} = has_ref ? raw_{j} + uff_{j} : raw_{j};   /* feed-forward, before the check */"
              for j in range(2)]
    finite = ["raw_0", "raw_1"] + [f"{v}_{i}" for v in ("zin", "zn") for i in range(n)]
    lines += ["        /* checked before the saturation, which would turn a NaN into -u_max */",
              "        ok = ok_in & " + " & ".join(f"({v} - {v} == 0)" for v in finite) + ";"]
    # Every operand loaded before the selects (a load under a condition would be a masked gather).
    lines.append(f"        u_max = c[{rows} * ld + k];")
    for j in range(2):
        lines.append(f"        sat_{j} = raw_{j} < -u_max ? -u_max : (raw_{j} > u_max ? u_max : raw_{j});")
    lines += [f"        u[{j} * ld + k] = ok ? sat_{j} : 0;" for j in range(2)]
    lines += [f"        sigma[{j} * ld + k] = ok_in ? sig_{j} : NAN;" for j in range(2)]
    lines.append("        status[k] = ok ? TWIP_OK : TWIP_ERR_NONFINITE;")
    for i in range(n):
        lines.append(f"        z[{i} * ld + k] = ok ? zn_{i} : zs_{i};")
    if n:
        lines.append("        started[k] = ok ? 1 : started[k];")
    lines += ["    }", "}"]
    return "\n".join(lines) + "\n"


def control_lanes(laws, kernels: str) -> str:
    """``twip_control_lanes``: the dispatch over the kinds of :func:`law_lane_kernel` bodies."""
    lines = [kernels,
             "int twip_control_lanes(int kind, int n, int ld, const double *c, double *z, int *started,",
             "                       const double *x, const double *r, double *u, double *sigma, int *status) {",
             "    int k, fresh = 0;",
             "    for (k = 0; k < n; ++k) fresh |= !started[k];",
             "    switch (kind) {"]
    for law in laws:
        call = f"twip_{law.name}_control_lanes_body(n, ld, c, z, started, x, r ? r : x, u, sigma, status"
        lines.append(f"    case TWIP_CTRL_{law.name.upper()}:")
        if law.state:
            lines += [f"        if (r && fresh) {call}, 1, 1);",
                      f"        else if (r) {call}, 1, 0);",
                      f"        else if (fresh) {call}, 0, 1);",
                      f"        else {call}, 0, 0);"]
        else:
            lines += [f"        if (r) {call}, 1, 0);", f"        else {call}, 0, 0);"]
        lines.append("        return TWIP_OK;")
    lines += ["    default:", "        return TWIP_ERR_KIND;", "    }", "}"]
    return "\n".join(lines) + "\n"
