"""The control laws over lanes (issue 24, item 2): ``twip_control_lanes`` (generated/c/twip_lanes.c)
against the scalar ``twip_control_ref`` (generated/c/twip.c), and the batch paths that use it.

Two computations: the scalar wrapper calls CasADi's law through ``arg``/``res`` pointers with
branches for the guard, the start, the feed-forward and the saturation; the lane kernel is the
same CasADi body inlined into a branch-free vector loop (the build the CPU runs, AVX2 or AVX-512
on x86-64) with those branches as selects.  Tolerance: none, bit for bit (u, sigma, status and
the controller state, NaN where the scalar call leaves NaN).
"""

from __future__ import annotations

import ctypes
import re

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.control import LQI, LQR, IntegralSlidingMode, SlidingMode, SuperTwisting, Uncontrolled
from twip_codegen.control.law import ControlLaw
from twip_codegen.model import native
from twip_codegen.model.generated import generated_dir

KINDS = [law["name"] for law in native.manifest()["controllers"]]


def _random_law(kind: str, rng, u_max: float) -> ControlLaw:
    """A law of ``kind`` with random constants of the manifest's shapes (positive where a gain
    must be), u_max and dt; the constants need not balance a robot: the check is of arithmetic."""
    info = next(law for law in native.manifest()["controllers"] if law["name"] == kind)
    constants = {}
    for p in info["parameters"]:
        size = p["rows"] * p["cols"]
        v = rng.uniform(-30, 30, size) if p["name"] in ("C", "K", "M", "Ki") else rng.uniform(0.05, 20, size)
        constants[p["name"]] = v if size > 1 else float(v[0])
    return ControlLaw(kind, constants, u_max=u_max, dt=1e-3 * rng.uniform(0.5, 2) if info["state"] else 0.0)


def _calls(lib_fn, laws, states, x, ref):
    """One control call for each row: (u, sigma, status), states advanced in place."""
    n = len(x)
    structs = [law.to_struct() for law in laws]
    array = (type(structs[0]) * n)(*structs)
    u, sigma = np.empty((n, 2)), np.empty((n, 2))
    status = np.empty(n, dtype=np.int32)
    p = native.as_double_ptr
    out = lib_fn(n, ctypes.cast(array, ctypes.c_void_p), 1, ctypes.cast(states, ctypes.c_void_p),
                 p(np.ascontiguousarray(x)), p(None if ref is None else np.ascontiguousarray(ref)), p(u), p(sigma),
                 status.ctypes.data_as(ctypes.POINTER(ctypes.c_int)))
    return out, u, sigma, status


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("with_ref", [False, True])
def test_the_lane_law_equals_the_scalar_law_bit_for_bit(kind, with_ref):
    """Every kind on 37 lanes (four blocks of 8 and a remainder of 5) for 40 calls in a row (the
    state carried, started and not): random states (some saturating the limit, some inside it),
    references, u_max finite or infinite, and non-finite states and references (NaN, inf, a
    value whose law overflows) that the guard refuses."""
    lib = native.library()
    _, state_type, _ = native.controller_types()
    rng = np.random.default_rng(2 * KINDS.index(kind) + with_ref)
    n = 37
    laws = [_random_law(kind, rng, u_max=float(rng.choice([0.5, 8.0, np.inf]))) for _ in range(n)]
    scalar_states, lane_states = (state_type * n)(), (state_type * n)()
    saturated = unsaturated = refused = 0
    for call in range(40):
        x = rng.normal(0, 1, (n, 6)) * rng.choice([1e-4, 1e-2, 1.0, 30.0], (n, 1))
        ref = np.concatenate([rng.normal(0, 0.1, (n, 6)), rng.normal(0, 2, (n, 2))], axis=1) if with_ref else None
        bad = rng.random(n) < 0.15
        x[bad, rng.integers(0, 6, bad.sum())] = rng.choice([np.nan, np.inf, -np.inf, 1e308], bad.sum())
        if with_ref and call % 5 == 3:
            ref[rng.integers(0, n), rng.integers(0, 8)] = np.nan
        if call == 20:                                    # a reset half-way for some lanes
            for i in range(0, n, 3):
                scalar_states[i].started = lane_states[i].started = 0
        a = _calls(lib.twip_rt_control_ref, laws, scalar_states, x, ref)
        b = _calls(lib.twip_rt_control_lanes, laws, lane_states, x, ref)
        assert b[0] == 0
        for name, va, vb in zip(("u", "sigma", "status"), a[1:], b[1:]):
            np.testing.assert_array_equal(va.view(np.int64) if va.dtype == float else va,
                                          vb.view(np.int64) if vb.dtype == float else vb, err_msg=f"{name} call {call}")
        for i in range(n):
            np.testing.assert_array_equal(np.array(scalar_states[i].z).view(np.int64),
                                          np.array(lane_states[i].z).view(np.int64), err_msg=f"z call {call} lane {i}")
            assert scalar_states[i].started == lane_states[i].started, (call, i)
        limits = np.array([law.u_max for law in laws])
        ok = a[3] == 0
        refused += int((~ok).sum())
        saturated += int(np.sum(ok[:, None] & (np.abs(a[1]) == limits[:, None])))
        unsaturated += int(np.sum(ok[:, None] & (np.abs(a[1]) < limits[:, None]) & (a[1] != 0)))
    assert refused > 0
    if kind != "none":
        assert saturated > 0 and unsaturated > 0


def test_the_lane_law_refuses_mixed_kinds():
    lib = native.library()
    _, state_type, _ = native.controller_types()
    rng = np.random.default_rng(1)
    laws = [_random_law("smc", rng, 8.0), _random_law("linear", rng, 8.0)]
    assert _calls(lib.twip_rt_control_lanes, laws, (state_type * 2)(), np.zeros((2, 6)), None)[0] == 4


def _controllers(nominal):
    design = twip.Plant(nominal, "physics-linear")
    smc = SlidingMode.design(design)
    dt = 1e-3
    return {"none": Uncontrolled(), "smc": smc, "ismc": IntegralSlidingMode(smc, dt),
            "sta": SuperTwisting(smc, dt), "linear": LQR(design, dt), "lqi": LQI(design, dt)}


@pytest.mark.parametrize("kind", KINDS)
def test_batches_of_every_law_equal_the_scalar_path_and_their_splits(kind):
    """simulate() of 13 trajectories (a block of 8 lanes and one of 5) of every kind: the lanes
    (lane law and lane RK4) equal the scalar path bit for bit, with a speed reference and its
    feed-forward, noise, disturbances and input offsets, some trajectories falling; a split of
    the batch (3 + 9 + 1 on 1 and 2 threads) gives the same numbers."""
    rng = np.random.default_rng(KINDS.index(kind))
    nominal = twip.load_robot("nxtway-gs")
    n, n_steps = 13, 600
    plants = [twip.Plant(nominal.scaled({"body_mass": f})) for f in rng.uniform(0.8, 1.2, n)]
    ctrl = _controllers(nominal)[kind]
    x0 = np.zeros((n, 6))
    x0[:, 1] = rng.uniform(-0.3, 0.3, n)
    x0[:, 2] = rng.uniform(-1.0, 1.0, n)
    kw = dict(t_end=n_steps * 1e-3, noise=rng.normal(0, 1e-3, (n, n_steps, 6)),
              disturbance=rng.normal(0, 0.2, (n, n_steps, 3)), input_offset=rng.normal(0, 0.3, (n, n_steps, 2)))
    if kind != "none":
        kw["v_ref"] = 0.2
    scalar = twip.simulate(plants, ctrl, x0, lanes=False, **kw)
    lanes = twip.simulate(plants, ctrl, x0, lanes=True, **kw)
    assert 0 < scalar.fell.sum() < n or kind == "none"
    for name in ("x", "u", "sigma", "status", "fall_time"):
        np.testing.assert_array_equal(getattr(lanes, name), getattr(scalar, name), err_msg=name)
    parts = []
    for a, b, t in ((0, 3, 1), (3, 12, 2), (12, 13, 1)):
        part = {k: (v[a:b] if isinstance(v, np.ndarray) else v) for k, v in kw.items()}
        parts.append(twip.simulate(plants[a:b], ctrl, x0[a:b], threads=t, **part))
    for name in ("x", "u", "sigma", "status"):
        np.testing.assert_array_equal(np.concatenate([getattr(r, name) for r in parts]), getattr(scalar, name),
                                      err_msg=name)


def test_a_batch_of_mixed_kinds_equals_the_scalar_path():
    """One controller per trajectory, kinds mixed within a block of lanes (each lane then calls
    the scalar law) and one kind in another block (the lane law): both equal the scalar path."""
    rng = np.random.default_rng(5)
    nominal = twip.load_robot("nxtway-gs")
    ctrls = _controllers(nominal)
    order = ["smc", "ismc", "sta", "linear", "lqi", "none", "smc", "lqi"] + ["sta"] * 8
    x0 = np.zeros((len(order), 6))
    x0[:, 2] = rng.uniform(-0.3, 0.3, len(order))
    kw = dict(t_end=0.4, noise=rng.normal(0, 1e-3, (len(order), 400, 6)))
    plant = twip.Plant(nominal)
    scalar = twip.simulate(plant, [ctrls[k] for k in order], x0, lanes=False, **kw)
    lanes = twip.simulate(plant, [ctrls[k] for k in order], x0, lanes=True, **kw)
    for name in ("x", "u", "sigma", "status"):
        np.testing.assert_array_equal(getattr(lanes, name), getattr(scalar, name), err_msg=name)


def test_every_lane_loop_vectorises_in_every_lane_build(lane_objects):
    """GCC reports each ``#pragma omp simd`` loop of twip_lanes.c (the RK4 step and every law's
    body, inlined into the dispatch) vectorised in the AVX2 and AVX-512 builds of
    native.lane_builds() (compiled as the runtime compiles them, once for this test and
    tests/test_codegen.py: tests/ccompile.py): the laws' selects must stay selects (-fno-tree-pre)
    and sqrt free of errno (-fno-math-errno).  The baseline build (SSE2) vectorises the RK4 loops
    only (the step with one dt, and with one dt per lane): SSE2 has no narrowing of a double
    comparison's mask to the int status (the laws run as plain loops there, with the same
    results)."""
    source = generated_dir() / "c" / "twip_lanes.c"
    lines = source.read_text().splitlines()
    # each loop's lines (1-based): from its pragma to the end of its function
    loops = [(i + 1, next(j for j in range(i, len(lines)) if lines[j] == "}") + 1)
             for i, line in enumerate(lines) if line.strip() == "#pragma omp simd"]
    assert len(loops) == 2 + len(KINDS)     # the RK4 step (one dt, and one dt per lane), then the laws
    assert [list(flags) for flags, _, _ in lane_objects()] == native.lane_builds()
    for flags, _, report in lane_objects():
        done = {int(m) for m in re.findall(r"twip_lanes\.c:(\d+):\d+: optimized: loop vectorized", report)}
        want = loops if any(f.startswith("-mavx") for f in flags) else loops[:2]
        missed = [(a, b) for a, b in want if not any(a < line < b for line in done)]
        assert not missed, (flags, missed)
