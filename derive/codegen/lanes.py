"""Structure-of-arrays C around CasADi's scalar bodies: loops over ``n`` lanes, bit for bit.

:func:`lane_kernel` turns one scalar CasADi function into a ``#pragma omp simd`` loop over lanes
(the RK4 steps of ``twip_lanes.c`` and ``twip_lanes_3d.c``, the estimator step of
``twip_est_lanes.c``); :func:`law_lane_kernel` writes one law's whole control call over lanes, the
scalar wrapper's branches as selects, and :func:`control_lanes` the dispatch over the laws.  Every
lane makes the scalar function's IEEE operations in the same order.
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path

import casadi as ca

__all__ = ["lane_kernel", "law_lane_kernel", "control_lanes", "lane_law_rows", "LANE_HELPERS"]


def _casadi_body(function: ca.Function) -> tuple[str, str]:
    """CasADi's C body of one SX function: ``(declarations, statements)``.

    The statements are a straight line of scalar assignments that read ``arg[i][j]`` (as
    ``arg[i]? arg[i][j] : 0``) and write ``res[i][j]`` (as ``if (res[i]!=0) res[i][j]=``)."""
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
                signature: list[str], lane_dt: bool = False) -> str:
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
    lane_dt : bool
        ``dt`` is an array of one step per lane (``const double *dt``, read as ``dt[k]``), e.g.
        the sensor-level lanes whose trajectories run different period schedules; each lane
        then makes the scalar function's operations with its own step, bit for bit.

    Returns
    -------
    str
        The C definition (needs ``twip_sincos.h``).
    """
    def read(i, j):
        if function.numel_in(i) == 1 and inputs[i] == "dt":
            return f"{inputs[i]}[k]" if lane_dt else inputs[i]
        return f"{inputs[i]}[{j} * ld + k]"

    body = _lane_statements(function, name, read, lambda i, j: f"{output}[{j} * ld + k]")
    params = ", ".join(f"double {n}" if n == "dt" and not lane_dt else f"const double *{n}" for n in signature)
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
