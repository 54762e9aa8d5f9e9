"""CasADi functions of the 3-D model ``physics-3d`` and of the robots' energy.

Appended by :func:`derive.codegen.functions.build_functions` to the planar functions, in the same
inputs (``x`` (6), ``u`` (2), ``d`` (3), the parameter vector ``p`` of
:data:`derive.symbols.PARAMETERS`, whose last two entries only this model uses):

- ``dynamics_3d``: ``x_dot`` of ``physics-3d``, solved from ``M(theta_p) qddot = b``
  (:func:`derive.model3d.state_space_3d`) in the factored form of :func:`solved_dynamics_3d`;
- ``dynamics_jacobian_3d``: its ``df/dx`` (6x6), ``df/du`` (6x2) and ``df/dd`` (6x3), by
  CasADi's automatic differentiation of the translated expression (row-major);
- ``rk4_step_3d``: one RK4 step of it, input held;
- the prepared split (as for ``physics``, :func:`derive.codegen.translate.prepared_split`):
  ``prepare_3d`` (the parameter-only work, ``p -> q3``), ``dynamics_3d_prepared``,
  ``dynamics_jacobian_3d_prepared`` and ``rk4_step_3d_prepared``, which take ``q3``;
- ``energy`` and ``energy_3d``: the total mechanical energy (J) of ``physics`` and of
  ``physics-3d`` (:func:`derive.model3d.energy_expression`,
  :func:`derive.model3d.planar_energy_expression`), conserved by a passive robot;
- ``contact_3d``: the wheels' normal forces and the friction they need.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import sympy as sp

from ..eliminate import DIST, U, X
from ..model3d import contact_expressions, energy_expression, planar_energy_expression, state_space_3d
from .lanes import lane_kernel
from .translate import prepared_split
from .translate import rk4 as _rk4
from .translate import row_major as _row_major

__all__ = ["functions_3d", "DOCS_3D", "solved_dynamics_3d", "factored", "lanes_3d_c"]

DOCS_3D = {
    "dynamics_3d": "physics-3d model: xdot = f(x, u, d) of the chassis and wheels in 3-D",
    "dynamics_jacobian_3d": "df/dx (6x6), df/du (6x2) and df/dd (6x3) of the physics-3d model",
    "rk4_step_3d": "one RK4 step of the physics-3d model, input held (zero-order hold)",
    "prepare_3d": "the physics-3d model's derived constants q (parameter-only work) from p",
    "dynamics_3d_prepared": "dynamics_3d from the derived constants q of prepare_3d",
    "dynamics_jacobian_3d_prepared": "dynamics_jacobian_3d from the derived constants q of prepare_3d",
    "rk4_step_3d_prepared": "rk4_step_3d from the derived constants q of prepare_3d",
    "energy": "total mechanical energy [J] of the physics model (kinetic + Mp g l cos theta_p)",
    "energy_3d": "total mechanical energy [J] of the physics-3d model (kinetic + Mp g l cos theta_p)",
    "contact_3d": "physics-3d: each wheel's normal force [N] (left, right) and the friction coefficient "
                  "its contact needs (left, right), derive.model3d.contact_expressions",
}

_SIN, _COS = sp.sin(X[2]), sp.cos(X[2])
# The generators of the work done at every RK4 stage: velocities first, so that a product that
# overflows (theta_p_dot^2 = inf) stays non-finite after the sine instead of being zeroed by it.
STATE_GENERATORS = (X[1], X[3], X[5], _SIN, _COS)
# Held over an RK4 step: what depends on them and the parameters only is computed once per step.
INPUT_GENERATORS = (*U, *DIST)


@lru_cache(maxsize=None)
def _pythagoras(expr: sp.Expr) -> sp.Expr:
    """``expr`` with ``sin^2 = 1 - cos^2`` or ``cos^2 = 1 - sin^2`` where that leaves fewer
    monomials in :data:`STATE_GENERATORS`."""
    def size(e):
        return len({term.as_independent(*STATE_GENERATORS)[1] for term in sp.Add.make_args(e)})

    best = sp.expand(expr)
    for a, b in ((_SIN, _COS), (_COS, _SIN)):
        if best.has(a ** 2):
            other = sp.expand(best.subs(a ** 2, 1 - b ** 2))
            if size(other) < size(best):
                best = other
    return best


class _Factored:
    """Sums of monomials in some generators times coefficients, written with few operations.

    A sum ``sum_k c_k m_k`` (``m_k`` monomials, ``c_k`` coefficients free of the generators) is
    written by the multivariate Horner scheme whose factorisation order is chosen by exhaustive
    search for the fewest operations that involve a generator (the coefficients' own work is
    done once: per robot, or per RK4 step); terms with the same coefficient up to sign share one
    product (``c (m_1 - m_2)``); each monomial is built once (velocities before sines).
    """

    def __init__(self, generators: list[ca.SX]):
        self.generators = generators
        self.monomials: dict[tuple, ca.SX] = {}
        self.plans: dict[tuple, tuple] = {}

    def monomial(self, powers: tuple) -> ca.SX | None:
        if not any(powers):
            return None
        if powers not in self.monomials:
            last = max(i for i, e in enumerate(powers) if e)
            rest = powers[:last] + (powers[last] - 1,) + powers[last + 1:]
            head = self.monomial(rest)
            g = self.generators[last]
            self.monomials[powers] = g if head is None else head * g
        return self.monomials[powers]

    @staticmethod
    def _leaf_cost(terms) -> int:
        groups: dict = {}
        for powers, (key, _sign) in terms:
            groups.setdefault(key, []).append(powers)
        cost, parts = 0, 0
        constant = False
        for key, members in groups.items():
            hot = [pw for pw in members if any(pw)]
            if not hot:
                constant = True
                continue
            cost += sum(sum(pw) - 1 for pw in hot) + len(hot) - 1 + (key != 1)
            cost += 1 if any(not any(pw) for pw in members) else 0
            parts += 1
        return cost + max(parts - 1, 0) + (1 if constant and parts else 0)

    def _plan(self, terms: tuple):
        """``(cost, plan)``: plan ``None`` for a leaf sum, else ``(i, with_i, rest)``."""
        if terms in self.plans:
            return self.plans[terms]
        best = (self._leaf_cost(terms), None)
        for i in range(len(self.generators)):
            with_i = tuple((pw[:i] + (pw[i] - 1,) + pw[i + 1:], c) for pw, c in terms if pw[i])
            if len(with_i) < 2:
                continue
            rest = tuple((pw, c) for pw, c in terms if not pw[i])
            cost = self._plan(with_i)[0] + 1
            if rest:
                cost += self._plan(rest)[0] + 1
            if cost < best[0]:
                best = (cost, (i, with_i, rest))
        self.plans[terms] = best
        return best

    def build(self, terms, coefficient) -> ca.SX:
        """``terms``: ``[(powers, (key, sign))]``; ``coefficient(key)`` -> SX."""
        terms = tuple(terms)
        if not terms:
            return ca.SX(0)
        _, plan = self._plan(terms)
        if plan is not None:
            i, with_i, rest = plan
            out = self.generators[i] * self.build(with_i, coefficient)
            return out + self.build(rest, coefficient) if rest else out
        groups: dict = {}
        for powers, (key, sign) in terms:
            groups.setdefault(key, []).append((powers, sign))
        out = None
        for key, members in groups.items():
            inner = None
            for powers, sign in members:
                m = self.monomial(powers)
                m = ca.SX(1) if m is None else m
                inner = (m if sign > 0 else -m) if inner is None else (inner + m if sign > 0 else inner - m)
            term = inner if key == 1 else inner * coefficient(key)
            out = term if out is None else out + term
        return out


@lru_cache(maxsize=None)
def _common_factors(expr: sp.Expr) -> sp.Expr:
    """A parameter-only coefficient, expanded, with its common factors taken out (cached)."""
    return sp.factor_terms(sp.expand(expr))


@lru_cache(maxsize=None)
def _signed_terms(expr: sp.Expr, gens: tuple) -> tuple | None:
    """``expr``'s terms in ``gens``, ``((powers, (coefficient up to sign, sign)), ...)`` sorted,
    or None if it does not contain them (cached: the double and the float build share it)."""
    expr = sp.expand(expr)
    if not gens or not expr.has(*gens):
        return None
    terms = []
    for powers, coeff in sorted(sp.Poly(expr, *gens).terms()):
        sign = -1 if coeff.could_extract_minus_sign() else 1
        terms.append((powers, (sign * coeff, sign)))
    return tuple(terms)


def factored(expr: sp.Expr, layers: list[tuple], translate, cache: dict | None = None) -> ca.SX:
    """``expr`` as nested sums of monomials: in ``layers[0]`` with coefficients that are such
    sums in ``layers[1]``, ..., down to parameter-only coefficients (one SymPy expression
    each, common factors taken out, taken whole by the prepared split)."""
    cache = {} if cache is None else cache
    if not layers:
        return translate(_common_factors(expr))[0]
    gens = layers[0]
    terms = _signed_terms(expr, gens)
    if terms is None:
        return factored(expr, layers[1:], translate, cache)
    if gens not in cache:
        cache[gens] = _Factored([translate(g)[0] for g in gens])
    built: dict = {}

    def coefficient(key):
        if key not in built:
            built[key] = factored(key, layers[1:], translate, cache)
        return built[key]

    return cache[gens].build(terms, coefficient)


def solved_dynamics_3d(ss, x: ca.SX, translate) -> ca.SX:
    """``x_dot`` of ``physics-3d`` from ``M(theta_p) qddot = b``, solved with its block structure.

    ``M = [[m11, m12, 0], [m12, m22, 0], [0, 0, m33(theta_p)]]`` (:func:`state_space_3d`):
    the forward and pitch accelerations by the 2x2 solve with the determinant ``m11 m22 -
    m12^2``, the yaw acceleration ``b3 / m33``.  Every entry of ``M`` and ``b`` is written by
    :func:`factored` in the velocities, ``sin`` and ``cos`` of ``theta_p`` (once per RK4 stage),
    then ``u`` and ``d`` (once per step), then the parameters (once per robot, ``prepare_3d``),
    after ``sin^2 + cos^2 = 1`` where that shortens it.  Far fewer operations than the
    translated SymPy ``rhs`` (the quotients of expanded polynomials), which the tests compare
    it with.

    Returns
    -------
    casadi.SX, shape (6, 1)
        ``x_dot`` in the state order of eq. (13).
    """
    M, b = ss.mass_matrix, ss.forcing
    if any(M[i, j] != 0 for i, j in ((0, 2), (1, 2), (2, 0), (2, 1))) or sp.expand(M[0, 1] - M[1, 0]) != 0:
        raise ValueError(f"model {ss.model!r}: the mass matrix does not have the symmetric block structure")
    layers = [STATE_GENERATORS, INPUT_GENERATORS]
    cache: dict = {}
    m11, m12, m22, m33 = (factored(_pythagoras(M[i, j]), layers, translate, cache)
                          for i, j in ((0, 0), (0, 1), (1, 1), (2, 2)))
    f = [factored(_pythagoras(b[i]), layers, translate, cache) for i in range(3)]
    inv_det = 1 / (m11 * m22 - m12 * m12)
    forward = (m22 * f[0] - m12 * f[1]) * inv_det
    pitch = (m11 * f[1] - m12 * f[0]) * inv_det
    return ca.vertcat(x[1], forward, x[3], pitch, x[5], f[2] / m33)


def functions_3d(prefix: str, x: ca.SX, u: ca.SX, d: ca.SX, p: ca.SX, dt: ca.SX,
                 translate) -> list[tuple[ca.Function, str]]:
    """The functions of this module as ``(casadi.Function, doc)``, named ``prefix + name``.

    Parameters
    ----------
    prefix : str
    x, u, d, p, dt : casadi.SX
        The symbols of :func:`derive.codegen.functions.build_functions` (shapes 6, 2, 3, n_p, 1).
    translate : callable
        SymPy matrix or expression -> CasADi SX column in those symbols (the shared translator,
        so that subexpressions common with the planar model translate once).
    """
    ss = state_space_3d()
    xdot = solved_dynamics_3d(ss, x, translate)
    dynamics = ca.Function(prefix + "dynamics_3d", [x, u, d, p], [xdot],
                           ["x", "u", "d", "p"], ["xdot"])
    jacobian = ca.Function(prefix + "dynamics_jacobian_3d", [x, u, d, p],
                           [_row_major(ca.densify(ca.jacobian(xdot, v))) for v in (x, u, d)],
                           ["x", "u", "d", "p"], ["dfdx", "dfdu", "dfdd"])
    rk4 = ca.Function(prefix + "rk4_step_3d", [x, u, d, p, dt],
                      [_rk4(lambda z: dynamics(z, u, d, p), x, dt)],
                      ["x", "u", "d", "p", "dt"], ["x_next"])
    # The prepared split: the parameter-only work once per robot, the rest every call.
    hot, q, parametric = prepared_split(xdot, p)
    prepare = ca.Function(prefix + "prepare_3d", [p], [parametric], ["p"], ["q"])
    dynamics_prepared = ca.Function(prefix + "dynamics_3d_prepared", [x, u, d, q], [hot],
                                    ["x", "u", "d", "q"], ["xdot"])
    jacobian_prepared = ca.Function(prefix + "dynamics_jacobian_3d_prepared", [x, u, d, q],
                                    [_row_major(ca.densify(ca.jacobian(hot, v))) for v in (x, u, d)],
                                    ["x", "u", "d", "q"], ["dfdx", "dfdu", "dfdd"])
    rk4_prepared = ca.Function(prefix + "rk4_step_3d_prepared", [x, u, d, q, dt],
                               [_rk4(lambda z: dynamics_prepared(z, u, d, q), x, dt)],
                               ["x", "u", "d", "q", "dt"], ["x_next"])
    energy = ca.Function(prefix + "energy", [x, p], [translate(planar_energy_expression())],
                         ["x", "p"], ["energy"])
    energy_3d = ca.Function(prefix + "energy_3d", [x, p], [translate(energy_expression())],
                            ["x", "p"], ["energy"])
    contact = contact_expressions()
    rhs = ss.rhs
    accelerations = dict(zip(contact["accelerations"], (rhs[1], rhs[3], rhs[5])))
    contact_3d = ca.Function(prefix + "contact_3d", [x, u, d, p],
                             [translate(contact[key].xreplace(accelerations)) for key in ("normal", "friction")],
                             ["x", "u", "d", "p"], ["normal", "friction"])
    functions = (dynamics, jacobian, rk4, prepare, dynamics_prepared, jacobian_prepared, rk4_prepared,
                 energy, energy_3d, contact_3d)
    return [(fn, DOCS_3D[fn.name()[len(prefix):]]) for fn in functions]


def lanes_3d_c(functions) -> str:
    """``twip_lanes_3d.c``: the body of ``rk4_step_3d_prepared`` as a loop over lanes (declared in
    ``twip.h``), as ``twip_lanes.c`` is the planar one's (:func:`derive.codegen.lanes.lane_kernel`):
    compiled with the same flags, each lane equals ``twip_rk4_step_3d_prepared`` bit for bit."""
    (rk4,) = [f.function for f in functions if f.function.name().endswith("_rk4_step_3d_prepared")]
    return ("/* Compile as twip_lanes.c (-O3 -fopenmp-simd -fno-trapping-math -ffp-contract=off with GCC):\n"
            " * the lane loop is vectorised, twip_sin and twip_cos (twip_sincos.h) included, and every lane\n"
            " * computes the IEEE operations of twip_rk4_step_3d_prepared in the same order. */\n"
            "#include \"twip.h\"\n#include \"twip_sincos.h\"\n\n"
            "#if defined(__GNUC__)\n#pragma GCC diagnostic ignored \"-Wunknown-pragmas\"\n#endif\n\n"
            + lane_kernel(rk4, "twip_rk4_step_3d_lanes", ["x", "u", "d", "q", "dt"], "x_next",
                          ["q", "x", "u", "d", "dt"]))
