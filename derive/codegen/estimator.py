"""The state estimator's C: CasADi functions of :mod:`derive.laws.estimator`, the sensor-level
step ``twip_balance.c`` around them, and the estimator step over lanes.

``<prefix>_est_cas.{c,h}`` hold ``estimator_step`` and ``estimator_start`` (translated node by node
from the SymPy expressions); ``<prefix>_balance.{c,h}`` (``templates/twip_balance.*.j2``) wrap them
with the sensor checks, the control law and the battery compensation; ``twip_est_lanes.c`` is the
double step as a loop over lanes (:func:`lanes_c`).
"""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import sympy as sp

from ..laws.estimator import estimator_start, estimator_step, estimator_symbols
from .c_code import CFunction, generate_c
from .lanes import lane_kernel
from .translate import to_casadi

__all__ = ["functions", "generate", "lanes_c"]


def functions(prefix: str) -> list:
    """CasADi ``<prefix>estimator_step(z, y, g, dt) -> (z_next, x_hat)`` and
    ``<prefix>estimator_start(y, g, offset) -> z0``, translated node by node from SymPy."""
    zs, ys, gs, dts = estimator_symbols()
    off = sp.Symbol("offset0", real=True)
    z, y, g = ca.SX.sym("z", 5), ca.SX.sym("y", 4), ca.SX.sym("g", 7)
    dt, offset = ca.SX.sym("dt"), ca.SX.sym("offset")
    mapping = {s: z[i] for i, s in enumerate(zs)}
    mapping.update({s: y[i] for i, s in enumerate(ys)})
    mapping.update({s: g[i] for i, s in enumerate(gs)})
    mapping[dts], mapping[off] = dt, offset
    cache: dict = {}
    z_next, x_hat = estimator_step(zs, ys, gs, dts)
    tr = lambda m: ca.vertcat(*[to_casadi(e, mapping, cache) for e in m])  # noqa: E731
    step = ca.Function(prefix + "estimator_step", [z, y, g, dt], [tr(z_next), tr(x_hat)],
                       ["z", "y", "g", "dt"], ["z_next", "x_hat"])
    start = ca.Function(prefix + "estimator_start", [y, g, offset], [tr(estimator_start(ys, gs, off))],
                        ["y", "g", "offset"], ["z0"])
    return [step, start]


def generate(c_dir: Path, env, header, real: str, prefix: str) -> None:
    """Write ``<prefix>_est_cas.{c,h}`` (CasADi) and ``<prefix>_balance.{c,h}`` (the sensor-level
    step, ``templates/twip_balance.*.j2``) for one precision."""
    cas = prefix + "_est_cas"
    fs = [CFunction(f, f.name(), {}) for f in functions(cas + "_")]
    generate_c(fs, c_dir, cas, real, header(f"{cas}: CasADi functions of the estimator, {real} precision.",
                                            "derive/codegen/estimator.py (SymPy -> CasADi)"))
    for template, suffix in (("twip_balance.h.j2", ".h"), ("twip_balance.c.j2", ".c")):
        text = env.get_template(template).render(real=real, prefix=prefix, cas=cas,
                                                 sfx="f" if real == "float" else "",
                                                 guard=prefix.upper() + "_BALANCE_H")
        (c_dir / (prefix + "_balance" + suffix)).write_text(
            header(f"{prefix}_balance{suffix}: sensor-level control, {real} precision.",
                   f"derive/templates/{template}") + text)


def lanes_c() -> str:
    """``twip_est_lanes.c``: ``twip_estimator_step_lanes``, the double estimator step over lanes
    (structure of arrays, :func:`derive.codegen.lanes.lane_kernel`), for the runtime's sensor-level lane
    loop.

    The kernel is ``twip_est_cas_estimator_step`` with its two outputs stacked: for lane ``k`` of
    ``n`` (row length ``ld``) it reads ``z[j * ld + k]`` (5), ``y`` (4), ``g`` (7) and the period
    ``dt[k]`` (s, one per lane), and writes ``out[j * ld + k]``: ``z_next`` (rows 0-4), then
    ``x_hat`` (rows 5-10, eq. 13 order).  It is the same CasADi expression graph as the scalar
    step, so each lane makes the scalar step's IEEE operations and equals it bit for bit (with
    ``-ffp-contract=off``, as the runtime is compiled).
    """
    (step, _start) = functions("twip_est_cas_")
    z, y, g, dt = ca.SX.sym("z", 5), ca.SX.sym("y", 4), ca.SX.sym("g", 7), ca.SX.sym("dt")
    z_next, x_hat = step(z, y, g, dt)
    stacked = ca.Function("twip_est_cas_estimator_step_stacked", [z, y, g, dt], [ca.vertcat(z_next, x_hat)])
    # the period's input is not named "dt", so that lane_kernel reads it per lane (dt_lanes[k])
    return ("/* The estimator step of twip_est_cas.c over lanes; the same derived estimator.\n"
            " * Compiled with the runtime (-ffp-contract=off): each lane equals\n"
            " * twip_est_cas_estimator_step bit for bit. */\n\n"
            "#if defined(__GNUC__)\n#pragma GCC diagnostic ignored \"-Wunknown-pragmas\"\n#endif\n\n"
            "void twip_estimator_step_lanes(int n, int ld, const double *z, const double *y, const double *g,\n"
            "                               const double *dt_lanes, double *out);\n\n"
            + lane_kernel(stacked, "twip_estimator_step_lanes", ["z", "y", "g", "dt_lanes"], "out",
                          ["z", "y", "g", "dt_lanes"]))
