"""Each control law of :data:`derive.laws.registry.LAWS` as CasADi functions, from its SymPy expressions.

:func:`law_symbols` gives a law the SymPy symbols of its inputs, :func:`law_functions_of` calls the
law on them and translates the result (:func:`derive.codegen.translate.to_casadi`) into
``<law>_law`` and, for a stateful law with a start rule, ``<law>_start``.
"""

from __future__ import annotations

import casadi as ca
import sympy as sp

from ..eliminate import X
from ..laws import smc
from .translate import to_casadi_column

__all__ = ["law_symbols", "law_functions_of"]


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
    outs = [to_casadi_column(u, lmap, cache), to_casadi_column(sigma, lmap, cache)]
    out_names = ["u", "sigma"]
    if law.state:
        outs.append(to_casadi_column(z_next, lmap, cache))
        out_names.append("z_next")
    functions = [ca.Function(prefix + law.name + "_law", inputs, outs, names, out_names)]
    if law.state and law.start is not None:
        z0 = law.start(xs, params)
        functions.append(ca.Function(prefix + law.name + "_start", [x, *par_inputs],
                                     [to_casadi_column(z0, lmap, cache)],
                                     ["x"] + [par.name for par in law.parameters], ["z0"]))
    return functions
