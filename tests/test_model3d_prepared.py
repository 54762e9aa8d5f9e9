"""``physics-3d``'s prepared split and lane kernel, and the runtime's entry points by plant kind.

Two computations compared each time: the prepared path (``twip[_f32]_prepare_3d`` once, then the
``*_3d_prepared`` function) against the full-parameter function of the same generated C; the lane
kernel ``twip_rk4_step_3d_lanes`` (``generated/c/twip_lanes_3d.c``, every lane build of the
runtime) against the scalar ``twip_rk4_step_3d_prepared``; the batch on the lanes against one
trajectory at a time; the runtime's entry points against the one-state block path.  Robots: the
presets and random physically consistent ones (``tests/test_model3d.random_robot``).
"""

from __future__ import annotations

import ctypes
import os
import re
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

import twip_codegen as twip
from derive import parameters3d
from derive.symbols import PARAMETERS
from twip_codegen.control import SlidingMode
from twip_codegen.model.generated import manifest
from twip_codegen.model.native import PLANT_KINDS, PlantBlock, as_double_ptr, library

from .ccompile import C_DIR, lane_objects, run, scalar_objects, shim_library
from .conftest import _LANES_ENV, require_tool
from .test_model3d import random_robot

KEYS = [p.key for p in PARAMETERS]
PRESETS = sorted(p.stem for p in (Path(twip.__file__).parent / "model" / "robots").glob("*.toml"))

SHIM = """
#include <string.h>
#include "{h}"
typedef {real} real;
void full_dynamics(const real *p, const real *x, const real *u, const real *d, real *out) {{
    {pre}dynamics_3d((const {pre}params *)p, x, u, d, out);
}}
void prepared_dynamics(const real *p, const real *x, const real *u, const real *d, real *out) {{
    {pre}prepared_3d q;
    {pre}prepare_3d_vector(p, &q);
    {pre}dynamics_3d_prepared(&q, x, u, d, out);
}}
void full_jacobian(const real *p, const real *x, const real *u, const real *d, real *out) {{
    real dfdx[6][6], dfdu[6][2], dfdd[6][3];
    {pre}dynamics_jacobian_3d((const {pre}params *)p, x, u, d, dfdx, dfdu, dfdd);
    memcpy(out, dfdx, sizeof dfdx); memcpy(out + 36, dfdu, sizeof dfdu); memcpy(out + 48, dfdd, sizeof dfdd);
}}
void prepared_jacobian(const real *p, const real *x, const real *u, const real *d, real *out) {{
    real dfdx[6][6], dfdu[6][2], dfdd[6][3];
    {pre}prepared_3d q;
    {pre}prepare_3d((const {pre}params *)p, &q);
    {pre}dynamics_jacobian_3d_prepared(&q, x, u, d, dfdx, dfdu, dfdd);
    memcpy(out, dfdx, sizeof dfdx); memcpy(out + 36, dfdu, sizeof dfdu); memcpy(out + 48, dfdd, sizeof dfdd);
}}
void full_rk4(const real *p, const real *x, const real *u, const real *d, real *out) {{
    {pre}rk4_step_3d((const {pre}params *)p, x, u, d, (real)2e-3, out);
}}
void prepared_rk4(const real *p, const real *x, const real *u, const real *d, real *out) {{
    {pre}prepared_3d q;
    {pre}prepare_3d_vector(p, &q);
    {pre}rk4_step_3d_prepared(&q, x, u, d, (real)2e-3, out);
}}
"""


@lru_cache(maxsize=None)
def shim_lib(tmp: str, precision: str):
    return shim_library(SHIM, "prepared3d", tmp, precision)


def robots(seed: int, n: int):
    """The presets' parameter vectors, then ``n`` random physically consistent robots."""
    rng = np.random.default_rng(seed)
    for name in PRESETS:
        yield twip.load_robot(name).vector()
    for _ in range(n):
        yield np.array([parameters3d.with_defaults(random_robot(rng))[k] for k in KEYS])


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("what, size", [("dynamics", 6), ("jacobian", 66), ("rk4", 6)])
def test_prepared_3d_path_equals_full_parameter_path(precision, what, size, tmp_path_factory):
    """twip_prepare_3d + the hot function against the full-parameter function: the presets and
    300 random robots, each at a random state, input and disturbance.

    The hot function makes the full one's operations with its parameter-only subexpressions read
    from q (casadi.extract_parametric names them, it does not reassociate): asserted to 1e-12
    (double) and 1e-5 (float) of the output's largest entry.
    """
    lib = shim_lib(str(tmp_path_factory.mktemp("prep3d")), precision)
    dtype = np.float64 if precision == "double" else np.float32
    ptr = ctypes.POINTER(ctypes.c_double if precision == "double" else ctypes.c_float)
    rng = np.random.default_rng(23)
    worst, count = 0.0, 0
    for p in robots(5, 300):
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
        count += 1
    assert count == len(PRESETS) + 300
    print(f"{precision} {what}: prepared vs full, worst {worst:.1e} of the largest entry")
    assert worst <= (1e-12 if precision == "double" else 1e-5)


def test_3d_lane_kernel_vectorises_and_equals_the_scalar_prepared_step(tmp_path):
    """twip_rk4_step_3d_lanes in every lane build of the runtime (native.lane_builds) against
    twip_rk4_step_3d_prepared compiled with the runtime's CFLAGS: GCC reports the lane loop
    vectorised, and 37 lanes (a remainder for any vector width; each its own robot, state, input
    and disturbance) equal the scalar step bit for bit.  A build the CPU cannot run is compiled
    and checked for vectorisation only."""
    from twip_codegen.model.native import CFLAGS, lane_builds
    cc = require_tool("gcc")
    scalar_flags = [f for f in CFLAGS if f != "-shared"]
    cpu = " " + Path("/proc/cpuinfo").read_text().replace("\n", " ") + " "
    n, ld, dt = 37, 40, 1e-3
    n_q = manifest()["n_prepared_3d"]
    rng = np.random.default_rng(31)
    q, x, u, d = np.zeros((n_q, ld)), np.zeros((6, ld)), np.zeros((2, ld)), np.zeros((3, ld))
    params = [p for p, _ in zip(robots(7, n), range(n))]
    x[:, :n] = rng.uniform([-1, -2, -1.2, -5, -3, -5], [1, 2, 1.2, 5, 3, 5], (n, 6)).T
    u[:, :n] = rng.uniform(-8, 8, (n, 2)).T
    d[:, :n] = rng.uniform(-1, 1, (n, 3)).T
    runs = 0
    # The runtime library's own objects, kept by the session's prebuild, or compiled with its flags.
    built = lane_objects(str(tmp_path), os.environ.get(_LANES_ENV, ""), "twip_lanes_3d.c")
    assert [list(flags) for flags, _, _ in built] == lane_builds()
    for k, (flags, obj, report) in enumerate(built):
        name = next((f.split("=")[1] for f in flags if f.startswith("-Dtwip_rk4_step_3d_lanes=")),
                    "twip_rk4_step_3d_lanes")
        assert "loop vectorized" in report, (flags, report)
        isa = next((f[2:] for f in flags if f.startswith("-mavx")), None)
        if isa and f" {isa} " not in cpu:
            continue
        scalar = scalar_objects("double")             # compiled once for every build's library
        so = tmp_path / f"liblanes3d{k}.so"
        run([cc, *scalar_flags, "-shared", str(obj), *scalar, "-lm", "-o", str(so)])
        lib = ctypes.CDLL(str(so))
        for lane, p in enumerate(params):
            prepared = np.zeros(n_q)
            lib.twip_prepare_3d_vector(as_double_ptr(np.ascontiguousarray(p)), as_double_ptr(prepared))
            q[:, lane] = prepared
        next_lanes = np.zeros((6, ld))
        kernel = getattr(lib, name)
        kernel.argtypes = [ctypes.c_int, ctypes.c_int] + [ctypes.POINTER(ctypes.c_double)] * 4 + \
            [ctypes.c_double, ctypes.POINTER(ctypes.c_double)]
        kernel(n, ld, *(as_double_ptr(np.ascontiguousarray(a)) for a in (q, x, u, d)), dt, as_double_ptr(next_lanes))
        lib.twip_rk4_step_3d_prepared.argtypes = [ctypes.POINTER(ctypes.c_double)] * 4 + \
            [ctypes.c_double, ctypes.POINTER(ctypes.c_double)]
        for lane in range(n):
            want = np.zeros(6)
            lib.twip_rk4_step_3d_prepared(*(as_double_ptr(np.ascontiguousarray(a[:, lane]))
                                            for a in (q, x, u, d)), dt, as_double_ptr(want))
            np.testing.assert_array_equal(next_lanes[:, lane], want, err_msg=f"{flags} lane {lane}")
        runs += 1
    assert runs >= 1


def test_3d_batch_on_the_lanes_equals_one_trajectory_at_a_time():
    # 13 trajectories (a block of 8 lanes and one of 5), each its own robot, turning (delta_dot
    # and a yaw disturbance), with noise; some fall.  The lanes and the scalar path make the same
    # IEEE operations with one sine and cosine: bit for bit, also for one trajectory alone.
    rng = np.random.default_rng(13)
    nominal = twip.load_robot("nxtway-gs")
    n, n_steps = 13, 1500
    plants = [twip.Plant(nominal.scaled({"body_mass": f, "body_roll_inertia": g}), "physics-3d")
              for f, g in rng.uniform(0.8, 1.2, (n, 2))]
    ctrl = SlidingMode.design(twip.Plant(nominal, "physics-linear"))
    x0 = np.zeros((n, 6))
    x0[:, 1] = rng.uniform(-0.3, 0.3, n)
    x0[:, 2] = rng.uniform(-1.2, 1.2, n)
    x0[:, 5] = rng.uniform(-3, 3, n)
    noise = rng.normal(0, 1e-3, (n, n_steps, 6))
    dist = rng.normal(0, 0.2, (n, n_steps, 3))
    kw = dict(t_end=n_steps * 1e-3, noise=noise, disturbance=dist)
    scalar = twip.simulate(plants, ctrl, x0, lanes=False, **kw)
    lanes = twip.simulate(plants, ctrl, x0, lanes=True, **kw)
    assert 0 < scalar.fell.sum() < n
    for name in ("x", "u", "sigma", "status", "fell"):
        np.testing.assert_array_equal(getattr(lanes, name), getattr(scalar, name), err_msg=name)
    alone = twip.simulate(plants[9], ctrl, x0[9], lanes=True, t_end=kw["t_end"], noise=noise[9:10],
                          disturbance=dist[9])
    np.testing.assert_array_equal(alone.x, lanes.x[9])
    # and the physics-3d batch is not the planar one (the kind reaches the lane kernel)
    planar = twip.simulate([twip.Plant(p.robot) for p in plants], ctrl, x0, lanes=True, **kw)
    assert not np.array_equal(np.nan_to_num(planar.x), np.nan_to_num(lanes.x))


@pytest.mark.parametrize("model", ["physics", "physics-3d"])
def test_runtime_entry_points_take_the_plant_kind(model):
    # The batched full-parameter calls (twip_rt_dynamics, twip_rt_jacobian, twip_rt_rk4_step)
    # against the one-state prepared block path and a plain RK4 of the batched dynamics, for
    # robots of both kinds; a kind without generated functions is refused with -1.
    lib, kind = library(), PLANT_KINDS[model]
    rng = np.random.default_rng(41)
    n = 20
    p = np.array([q for q, _ in zip(robots(3, n), range(n))])
    x = rng.uniform([-1, -2, -1.2, -5, -3, -5], [1, 2, 1.2, 5, 3, 5], (n, 6))
    u, d = rng.uniform(-8, 8, (n, 2)), rng.uniform(-1, 1, (n, 3))
    xdot, dfdx, dfdu, dfdd = np.zeros((n, 6)), np.zeros((n, 6, 6)), np.zeros((n, 6, 2)), np.zeros((n, 6, 3))
    assert lib.twip_rt_dynamics(kind, n, *map(as_double_ptr, (p, x, u, d, xdot))) == 0
    blocks = lib.twip_rt_jacobian(kind, n, *map(as_double_ptr, (p, x, u, d, dfdx, dfdu, dfdd)))
    assert blocks == (3 if model == "physics-3d" else 2)
    assert lib.twip_rt_n_prepared(kind) == manifest()["n_prepared_3d" if model == "physics-3d" else "n_prepared"]
    for i in range(n):
        block = PlantBlock(p[i], model)
        np.testing.assert_allclose(block.rhs(x[i], u[i], d[i]), xdot[i], rtol=1e-12,
                                   atol=1e-12 * np.abs(xdot[i]).max())
        jx, ju = block.jacobian(x[i], u[i], d[i])
        np.testing.assert_allclose(jx, dfdx[i], rtol=1e-12, atol=1e-12 * np.abs(dfdx[i]).max())
        np.testing.assert_allclose(ju, dfdu[i], rtol=1e-12, atol=1e-12 * np.abs(dfdu[i]).max())
    if model == "physics-3d":      # df/dd: the dynamics are affine in d
        e = np.zeros((n, 6))
        for j in range(3):
            dj = d.copy()
            dj[:, j] += 1.0
            lib.twip_rt_dynamics(kind, n, *map(as_double_ptr, (p, x, u, dj, e)))
            np.testing.assert_allclose(dfdd[:, :, j], e - xdot, rtol=1e-9, atol=1e-9 * np.abs(dfdd).max())
    dt, x_next = 1e-3, np.zeros((n, 6))
    assert lib.twip_rt_rk4_step(kind, n, *map(as_double_ptr, (p, x, u, d)), dt, as_double_ptr(x_next)) == 0

    def f(z):
        out = np.zeros((n, 6))
        lib.twip_rt_dynamics(kind, n, *map(as_double_ptr, (p, np.ascontiguousarray(z), u, d, out)))
        return out
    k1 = f(x)
    k2 = f(x + dt / 2 * k1)
    k3 = f(x + dt / 2 * k2)
    k4 = f(x + dt * k3)
    np.testing.assert_allclose(x_next, x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), rtol=1e-12, atol=1e-14)
    linear = PLANT_KINDS["linear"]
    assert lib.twip_rt_dynamics(linear, n, *map(as_double_ptr, (p, x, u, d, xdot))) == -1
    assert lib.twip_rt_n_prepared(linear) == -1 and lib.twip_rt_n_prepared(7) == -1
    with pytest.raises(twip.InputError, match="linear"):
        PlantBlock(p[0], "linear")


@pytest.mark.parametrize("cas, sin, cos", [("twip_cas", "twip_sin", "twip_cos"), ("twip_f32_cas", "sinf", "cosf")])
@pytest.mark.parametrize("function", ["rk4_step_3d", "rk4_step_3d_prepared"])
def test_3d_rk4_step_computes_sin_and_cos_of_the_pitch_once_per_stage(cas, sin, cos, function):
    from .test_codegen import _body
    body = _body((C_DIR / f"{cas}.c").read_text(), f"{cas}_{function}")
    calls = re.findall(r"\b(\w+)\(a\d+\)", body)
    assert calls.count(sin) == 4 and calls.count(cos) == 4, {c: calls.count(c) for c in set(calls)}
    assert not {c for c in calls if c not in (sin, cos, "casadi_sq")}
