"""The generated C: strict compile, sanitizers, single-precision symbols, agreement with SymPy."""

from __future__ import annotations

import ctypes
import re
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from derive.eliminate import DIST, U, X, nonlinear_state_space
from derive.errata import reference_robot
from derive.linearize import linear_model
from derive.symbols import PARAMETERS, omega
from twip_codegen.control import ControlLaw
from twip_codegen.model.native import PLANT_KINDS, control_step
from twip_codegen.model.plant import Plant

from .ccompile import C_DIR, SOURCES, STRICT, link_shim, run, sanitize_flags, scalar_objects, shim_library
from .conftest import require_tool

M4F = ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"]


@pytest.mark.parametrize("name", sorted(p.name for p in C_DIR.glob("*.c")))
@pytest.mark.parametrize("opt", ["-O0", "-O2"])
def test_generated_c_compiles_strictly(name, opt, tmp_path):
    precision = next((p for p, sources in SOURCES.items() if name in sources), None)
    if opt == "-O2" and precision:              # the -O2 objects every shim links, made strictly once
        assert all(Path(obj).is_file() for obj in scalar_objects(precision))
        return
    cc = require_tool("gcc")
    run([cc, *STRICT, opt, "-c", str(C_DIR / name), "-o", str(tmp_path / "out.o")])


@pytest.mark.parametrize("precision", ["double", "float"])
def test_c_program_under_sanitizers(precision, tmp_path, sanitized_objects):
    cc = require_tool("gcc")
    exe = tmp_path / "check"
    run([cc, *sanitize_flags(precision), str(Path(__file__).parent / "c" / "check_generated.c"),
         *sanitized_objects(precision), "-lm", "-o", str(exe)])
    proc = run([str(exe)])
    assert "all checks passed" in proc.stdout


def undefined_symbols(obj: Path) -> set[str]:
    nm = require_tool("arm-none-eabi-nm")
    out = run([nm, "-u", str(obj)]).stdout
    return {line.split()[-1] for line in out.splitlines() if line.strip()}


@pytest.mark.parametrize("opt", ["-O0", "-O2", "-Os"])
def test_float_build_calls_only_single_precision_maths(opt, tmp_path):
    gcc = require_tool("arm-none-eabi-gcc")
    symbols = set()
    for src in SOURCES["float"]:
        obj = tmp_path / (src + ".o")
        run([gcc, *STRICT, *M4F, opt, "-I", str(C_DIR), "-c", str(C_DIR / src), "-o", str(obj)])
        symbols |= undefined_symbols(obj)
    external = {s for s in symbols if not s.startswith("twip_")}
    # No double helpers (__aeabi_d*: software double arithmetic) and no double libm calls.
    assert not {s for s in external if s.startswith("__aeabi_d") or s.startswith("__aeabi_f2d")}
    assert external <= {"sinf", "cosf", "fminf", "fmaxf", "fabsf", "sqrtf"}, external
    assert {"sinf", "cosf"} <= external


def test_double_build_on_m4f_does_use_double_helpers(tmp_path):
    # The check above can fail: the double build, cross-compiled, shows what it looks for.
    gcc = require_tool("arm-none-eabi-gcc")
    obj = tmp_path / "d.o"
    run([gcc, *STRICT, *M4F, "-O2", "-c", str(C_DIR / "twip_cas.c"), "-o", str(obj)])
    symbols = undefined_symbols(obj)
    assert "sin" in symbols and any(s.startswith("__aeabi_d") for s in symbols)


def test_no_heap_and_no_mutable_globals():
    # The objects of the runtime's flags (-O2), which the shim libraries link (scalar_objects).
    for precision, sources in SOURCES.items():
        for src, obj in zip(sources, scalar_objects(precision)):
            syms = run(["nm", str(obj)]).stdout.split("\n")
            kinds = {line.split()[-2] for line in syms if len(line.split()) >= 2}
            assert not kinds & {"B", "b", "D", "d", "C"}, f"{src} has writable globals"
            assert not any(line.split()[-1] in ("malloc", "free", "calloc", "realloc")
                           for line in syms if line.strip())


# ---------------------------------------------------------------- agreement with SymPy

@lru_cache(maxsize=None)
def sympy_rhs():
    ss = nonlinear_state_space("physics")
    symbols = list(X) + list(U) + list(DIST) + [p.symbol for p in PARAMETERS]
    return sp.lambdify(symbols, list(ss.rhs), "math")


NOMINAL = np.array([reference_robot()[p.symbol] for p in PARAMETERS])

scale = st.floats(-1.0, 1.0)
robots = st.lists(scale, min_size=len(PARAMETERS), max_size=len(PARAMETERS))
states = st.tuples(st.floats(-1, 1), st.floats(-2, 2), st.floats(-1.5, 1.5), st.floats(-10, 10),
                   st.floats(-3, 3), st.floats(-10, 10))
inputs = st.tuples(st.floats(-10, 10), st.floats(-10, 10))
disturbances = st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 5))


def robot_vector(logs) -> np.ndarray:
    p = NOMINAL * np.exp(np.array(logs))
    for i, par in enumerate(PARAMETERS):
        if par.constraint == "nonnegative":
            p[i] = (logs[i] + 1) * (NOMINAL[i] or 1e-3)   # includes zero
    return p


@lru_cache(maxsize=None)
def double_lib():
    from twip_codegen.model.native import library
    return library()


@settings(max_examples=1000, deadline=None, derandomize=True)
@given(robots, states, inputs, disturbances)
def test_compiled_dynamics_agree_with_sympy(logs, x, u, d):
    from twip_codegen.model.native import as_double_ptr
    p = robot_vector(logs)
    expected = np.array(sympy_rhs()(*x, *u, *d, *p))
    got = np.zeros(6)
    double_lib().twip_rt_dynamics(PLANT_KINDS["physics"], 1, as_double_ptr(p), as_double_ptr(np.array(x)),
                                  as_double_ptr(np.array(u)), as_double_ptr(np.array(d)),
                                  as_double_ptr(got))
    # Relative 1e-10 of the entry, with a floor at 1e-10 of the vector's size for entries that
    # cancel to nearly zero.
    np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-10 * np.abs(expected).max())


@lru_cache(maxsize=None)
def float_lib(tmp: str):
    shim = Path(tmp) / "shim.c"
    shim.write_text('#include "twip_f32.h"\n'
                    "void f32_dynamics(const float *p, const float *x, const float *u,\n"
                    "                  const float *d, float *xd) {\n"
                    "  twip_f32_dynamics((const twip_f32_params *)p, x, u, d, xd);\n}\n")
    lib = ctypes.CDLL(str(link_shim(shim, Path(tmp) / "libf32.so", "float")))
    fp = ctypes.POINTER(ctypes.c_float)
    lib.f32_dynamics.argtypes = [fp] * 5
    return lib


def test_float_dynamics_agree_with_double(tmp_path_factory):
    """Float against double at 2000 random points.

    Tolerance: 2e-4 of the largest entry of x_dot.  Single precision has a unit round-off of
    6e-8; the right-hand side divides by the pitch determinant, where terms of size ~Mp^2 l^2 r^2
    nearly cancel (condition ~1e2 here) and its ~160 operations accumulate round-off, so errors of
    order 1e-5 relative are expected and 2e-4 leaves a margin.  The measured worst case is
    asserted below it and printed by pytest -s.
    """
    lib = float_lib(str(tmp_path_factory.mktemp("f32")))
    rng = np.random.default_rng(3)
    fp = ctypes.POINTER(ctypes.c_float)
    worst = 0.0
    for _ in range(2000):
        p = robot_vector(rng.uniform(-1, 1, len(PARAMETERS)))
        x = rng.uniform([-1, -2, -1.5, -10, -3, -10], [1, 2, 1.5, 10, 3, 10])
        u, d = rng.uniform(-10, 10, 2), rng.uniform(-5, 5, 3)
        ref = np.array(sympy_rhs()(*x, *u, *d, *p))
        arrays = [np.ascontiguousarray(a, dtype=np.float32) for a in (p, x, u, d, np.zeros(6))]
        lib.f32_dynamics(*[a.ctypes.data_as(fp) for a in arrays])
        err = np.abs(arrays[4] - ref).max() / np.abs(ref).max()
        worst = max(worst, err)
    print(f"float vs double: worst error {worst:.2e} of max |x_dot|")
    assert worst < 2e-4


def test_linear_models_agree_with_sympy():
    rng = np.random.default_rng(5)
    for model in ("physics", "paper"):
        lm = linear_model(model)
        fA = sp.lambdify([p.symbol for p in PARAMETERS] + [omega], [lm.A, lm.B, lm.E], "numpy")
        for _ in range(50):
            p = robot_vector(rng.uniform(-1, 1, len(PARAMETERS)))
            w = float(rng.uniform(0, 2))
            from twip_codegen.model.native import as_double_ptr
            A, B, E = np.zeros((6, 6)), np.zeros((6, 2)), np.zeros((6, 3))
            double_lib().twip_rt_linear(int(model == "paper"), as_double_ptr(p), w,
                                        as_double_ptr(A), as_double_ptr(B), as_double_ptr(E))
            for got, want in zip((A, B, E), fA(*p, w)):
                want = np.array(want, dtype=float)
                np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12 * np.abs(want).max())


def test_jacobian_agrees_with_finite_differences(nxtway):
    plant = Plant(nxtway, "physics")
    rng = np.random.default_rng(9)
    for _ in range(20):
        x, u = rng.uniform(-0.5, 0.5, 6), rng.uniform(-3, 3, 2)
        dfdx, dfdu = plant.jacobian(x, u)
        h = 1e-6
        fd = np.array([(plant.rhs(x + h * e, u) - plant.rhs(x - h * e, u)) / (2 * h) for e in np.eye(6)]).T
        np.testing.assert_allclose(dfdx, fd, rtol=1e-5, atol=1e-5)
        fdu = np.array([(plant.rhs(x, u + h * e) - plant.rhs(x, u - h * e)) / (2 * h) for e in np.eye(2)]).T
        np.testing.assert_allclose(dfdu, fdu, rtol=1e-5, atol=1e-6)


def test_smc_law_agrees_with_numpy(nxtway):
    from twip_codegen.model.native import as_double_ptr
    plant = Plant(nxtway, "physics")
    A, B = plant.linearize()
    rng = np.random.default_rng(11)
    for _ in range(100):
        C = rng.normal(size=(2, 6))
        K, M = np.zeros((2, 6)), np.zeros((2, 2))
        assert double_lib().twip_rt_smc_gains(*(as_double_ptr(np.ascontiguousarray(a)) for a in (C, A, B)),
                                              as_double_ptr(K), as_double_ptr(M)) == 0
        CB = C @ B
        np.testing.assert_allclose(M, np.linalg.inv(CB), rtol=1e-9)
        np.testing.assert_allclose(K, np.linalg.solve(CB, C @ A), rtol=1e-9, atol=1e-9)
        x = rng.normal(size=6)
        rho, delta, umax = rng.uniform(0.1, 1), rng.uniform(0.1, 1), rng.uniform(1, 10)
        law = ControlLaw("smc", {"C": C, "K": K, "M": M, "reaching_gain": rho, "boundary_layer": delta}, umax)
        u, sigma, status, _ = control_step(law, x)
        assert status == 0
        s = C @ x
        switching = rho * s / (np.abs(s) + delta)
        want = np.clip(-np.linalg.solve(CB, C @ A @ x) - np.linalg.solve(CB, switching), -umax, umax)
        np.testing.assert_allclose(sigma, s, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(u, want, rtol=1e-9, atol=1e-9)


def test_rk4_step_agrees_with_rk4_over_sympy(nxtway):
    from twip_codegen.model.native import as_double_ptr
    f = sympy_rhs()
    p = nxtway.vector()
    rng = np.random.default_rng(13)
    for _ in range(50):
        x, u, d = rng.uniform(-0.5, 0.5, 6), rng.uniform(-5, 5, 2), rng.uniform(-1, 1, 3)
        dt = float(rng.uniform(1e-4, 1e-2))
        def g(z, u=u, d=d):
            return np.array(f(*z, *u, *d, *p))
        k1 = g(x)
        k2 = g(x + dt / 2 * k1)
        k3 = g(x + dt / 2 * k2)
        k4 = g(x + dt * k3)
        want = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        got = np.zeros(6)
        double_lib().twip_rt_rk4_step(PLANT_KINDS["physics"], 1,
                                      *(as_double_ptr(np.ascontiguousarray(a)) for a in (p, x, u, d)),
                                      dt, as_double_ptr(got))
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)


# ---------------------------------------------------------------- the prepared split

PREPARED_SHIM = """
#include <string.h>
#include "{h}"
typedef {real} real;
void full_dynamics(const real *p, const real *x, const real *u, const real *d, real *out) {{
    {pre}dynamics((const {pre}params *)p, x, u, d, out);
}}
void prepared_dynamics(const real *p, const real *x, const real *u, const real *d, real *out) {{
    {pre}prepared q;
    {pre}prepare_vector(p, &q);
    {pre}dynamics_prepared(&q, x, u, d, out);
}}
void full_jacobian(const real *p, const real *x, const real *u, const real *d, real *out) {{
    real dfdx[6][6], dfdu[6][2];
    {pre}dynamics_jacobian((const {pre}params *)p, x, u, d, dfdx, dfdu);
    memcpy(out, dfdx, sizeof dfdx); memcpy(out + 36, dfdu, sizeof dfdu);
}}
void prepared_jacobian(const real *p, const real *x, const real *u, const real *d, real *out) {{
    real dfdx[6][6], dfdu[6][2];
    {pre}prepared q;
    {pre}prepare(({pre}params *)p, &q);
    {pre}dynamics_jacobian_prepared(&q, x, u, d, dfdx, dfdu);
    memcpy(out, dfdx, sizeof dfdx); memcpy(out + 36, dfdu, sizeof dfdu);
}}
void full_rk4(const real *p, const real *x, const real *u, const real *d, real *out) {{
    {pre}rk4_step((const {pre}params *)p, x, u, d, (real)2e-3, out);
}}
void prepared_rk4(const real *p, const real *x, const real *u, const real *d, real *out) {{
    {pre}prepared q;
    {pre}prepare_vector(p, &q);
    {pre}rk4_step_prepared(&q, x, u, d, (real)2e-3, out);
}}
"""


@lru_cache(maxsize=None)
def prepared_lib(tmp: str, precision: str):
    return shim_library(PREPARED_SHIM, "prepared", tmp, precision)


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("what, size", [("dynamics", 6), ("jacobian", 48), ("rk4", 6)])
def test_prepared_path_equals_full_parameter_path(precision, what, size, tmp_path_factory):
    """twip_prepare + the hot function against the full-parameter function, 300 random robots.

    The hot function performs the same operations as the full one with the parameter-only
    subexpressions read from q instead of recomputed (casadi.extract_parametric names them, it
    does not reassociate), so the two agree to rounding: asserted to 1e-12 (double) and 1e-5
    (float) of the output's largest entry.  Measured: the paths are bit-identical at -O2 on x86-64.
    """
    lib = prepared_lib(str(tmp_path_factory.mktemp("prep")), precision)
    dtype = np.float64 if precision == "double" else np.float32
    ptr = ctypes.POINTER(ctypes.c_double if precision == "double" else ctypes.c_float)
    rng = np.random.default_rng(17)
    worst = 0.0
    for _ in range(300):
        p = robot_vector(rng.uniform(-1, 1, len(PARAMETERS)))
        x = rng.uniform([-1, -2, -1.5, -10, -3, -10], [1, 2, 1.5, 10, 3, 10])
        u, d = rng.uniform(-10, 10, 2), rng.uniform(-5, 5, 3)
        ins = [np.ascontiguousarray(a, dtype=dtype) for a in (p, x, u, d)]
        outs = []
        for path in ("full", "prepared"):
            out = np.zeros(size, dtype=dtype)
            getattr(lib, f"{path}_{what}")(*[a.ctypes.data_as(ptr) for a in (*ins, out)])
            outs.append(out.astype(float))
        assert np.all(np.isfinite(outs[0]))
        worst = max(worst, np.abs(outs[1] - outs[0]).max() / np.abs(outs[0]).max())
    print(f"{precision} {what}: prepared vs full, worst {worst:.1e} of the largest entry")
    assert worst <= (1e-12 if precision == "double" else 1e-5)


def _body(code: str, exported: str) -> str:
    """The CasADi body (``static int casadi_fN``) that an exported function calls."""
    inner = re.search(rf"int {exported}\(.*?\n.*?return (casadi_f\d+)\(", code, re.S).group(1)
    return re.search(rf"^(?:TWIP_HOT_CLONES )?static int {inner}\(.*?^\}}", code, re.S | re.M).group(0)


@pytest.mark.parametrize("cas, sin, cos", [("twip_cas", "twip_sin", "twip_cos"), ("twip_f32_cas", "sinf", "cosf")])
@pytest.mark.parametrize("function", ["rk4_step", "rk4_step_prepared"])
def test_rk4_step_computes_sin_and_cos_of_the_pitch_once_per_stage(cas, sin, cos, function):
    body = _body((C_DIR / f"{cas}.c").read_text(), f"{cas}_{function}")
    calls = re.findall(r"\b(\w+)\(a\d+\)", body)
    assert calls.count(sin) == 4 and calls.count(cos) == 4, {c: calls.count(c) for c in set(calls)}
    assert not {c for c in calls if c not in (sin, cos, "casadi_sq")}


def test_lane_kernel_vectorises_and_equals_the_scalar_prepared_step(tmp_path, lane_objects):
    """twip_rk4_step_lanes (tests/c/check_lanes.c: 37 lanes, each its own robot and state).

    Every build of the runtime (native.lane_builds: baseline SSE2, AVX2, AVX-512, compiled as the
    runtime compiles them: tests/ccompile.py), GCC reports the lane loop vectorised, and the lanes
    equal the scalar twip_rk4_step_prepared (compiled with the runtime's CFLAGS) bit for bit: both
    call twip_sin/twip_cos (twip_sincos.h) and make the same IEEE operations.  A build the CPU
    cannot run is compiled and checked for vectorisation only.  A plain -O2 build of the lanes is
    bit-identical too.  The same program checks twip_control_lanes against twip_control_ref for
    every kind, bit for bit (exit status 2 otherwise).
    """
    from twip_codegen.model.native import CFLAGS
    cc = require_tool("gcc")
    common = ["-std=c99", "-I", str(C_DIR)]
    scalar_flags = [f for f in CFLAGS if f not in ("-shared", "-fPIC")]
    scalar = scalar_objects("double")                    # compiled once for every link below
    check = str(Path(__file__).parent / "c" / "check_lanes.c")
    cpu = " " + Path("/proc/cpuinfo").read_text().replace("\n", " ") + " "
    runs = 0
    for n, (flags, obj, report) in enumerate(lane_objects()):
        assert "loop vectorized" in report, (flags, report)
        renames = [f for f in flags if f.startswith("-Dtwip_")]     # the build's names of its kernels
        exe = str(tmp_path / f"vec{n}")
        run([cc, *common, *scalar_flags, *renames, check, str(obj), *scalar, "-lm", "-o", exe])
        isa = next((f[2:] for f in flags if f.startswith("-mavx")), None)
        if isa and f" {isa} " not in cpu:
            continue
        out = run([exe])
        print(flags, out.stdout)
        assert "worst 0.0 " in out.stdout
        runs += 1
    assert runs >= 1
    run([cc, *common, *scalar_flags, check, str(C_DIR / "twip_lanes.c"), *scalar, "-lm", "-o", str(tmp_path / "plain")])
    print(run([str(tmp_path / "plain")]).stdout)
