"""The single closed loop's Python side (issue 24): what it reuses or derives per call must never
serve a stale or shared value.

- A record's arrays are reused by a later call only when nothing refers to them any more
  (``simulate._spare_record``): a result, or a view of one of its arrays, kept by the caller is
  never overwritten, and a reused record gives the numbers of a fresh one bit for bit.
- The controller's struct is filled from the law's constants as they are at the call
  (``ControlLaw.to_struct``), for every generated kind, equal to a member-by-member fill; a
  controller changed between calls is simulated with its new numbers.
- The sample times are a copy: changing a result's ``t`` changes no later result.
"""

import ctypes

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.control import LQR, ControlLaw, IntegralSlidingMode, SlidingMode
from twip_codegen.control.law import _shapes
from twip_codegen.core.errors import InputError
from twip_codegen.model.native import controller_types

X0 = np.array([0, 0.1, 0, 0, 0, 0.0])
TILT = np.array([0, 0, 0.1, 0, 0, 0.0])


@pytest.fixture(scope="module")
def setup():
    plant = twip.Plant("nxtway-gs", "physics")
    ctrl = SlidingMode.design(twip.Plant("nxtway-gs", "physics-linear"))
    return plant, ctrl


def _arrays(res):
    return [np.array(a, copy=True) for a in (res.t, res.x, res.u, res.sigma)]


def _same(a, b):
    return all(np.array_equal(p, q, equal_nan=True) and p.shape == q.shape for p, q in zip(a, b))


def test_held_results_are_not_overwritten(setup):
    plant, ctrl = setup
    first = twip.simulate(plant, ctrl, X0, 0.5, 1e-3)
    kept = _arrays(first)
    second = twip.simulate(plant, ctrl, TILT, 0.5, 1e-3)
    kept2 = _arrays(second)
    for x0 in (2 * TILT, 3 * TILT, [0, 0, 1.2, 0, 0, 0]):     # the last one falls: NaN rows
        twip.simulate(plant, ctrl, x0, 0.5, 1e-3)
    assert _same(_arrays(first), kept) and _same(_arrays(second), kept2)
    assert not np.array_equal(kept[1], kept2[1])


def test_a_kept_view_keeps_its_record(setup):
    plant, ctrl = setup
    res = twip.simulate(plant, ctrl, TILT, 0.5, 1e-3)
    view, u_view = res.x[100:110], res.u[5:]
    copies = view.copy(), u_view.copy()
    del res
    for x0 in (X0, 2 * TILT, 3 * TILT):
        twip.simulate(plant, ctrl, x0, 0.5, 1e-3)
    assert np.array_equal(view, copies[0]) and np.array_equal(u_view, copies[1])


def test_a_reused_record_gives_the_fresh_numbers(setup):
    """A record written over a previous one (different x0, a fall with NaN rows before) holds
    exactly what a call into fresh arrays filled with other values holds."""
    plant, ctrl = setup
    n = 500
    for x0, record in ((TILT, 1), (X0, 1), ([0, 0, 1.2, 0, 0, 0], 3), (TILT, 3)):
        twip.simulate(plant, ctrl, [0, 0, 0.9, 0, 0, 0], n * 1e-3, 1e-3, record=record)   # falls
        reused = _arrays(twip.simulate(plant, ctrl, x0, n * 1e-3, 1e-3, record=record))
        rows = n // record + 1
        out = (np.full((1, rows, 6), 7.0), np.full((1, rows, 2), -3.0), np.full((1, rows, 2), np.inf))
        fresh = _arrays(twip.simulate(plant, ctrl, x0, n * 1e-3, 1e-3, record=record, out=out))
        assert _same(reused, fresh)
        assert all(a.tobytes() == b.tobytes() for a, b in zip(reused, fresh))


def test_changing_a_result_time_changes_no_later_result(setup):
    plant, ctrl = setup
    res = twip.simulate(plant, ctrl, X0, 0.01, 1e-3)
    res.t[:] = -1.0
    again = twip.simulate(plant, ctrl, X0, 0.01, 1e-3)
    assert np.array_equal(again.t, np.arange(11) * 1e-3)


def _member_fill(law: ControlLaw):
    """The struct filled one member at a time (the former to_struct), as an independent check."""
    controller, _, kinds = controller_types()
    c = controller()
    c.kind, c.u_max, c.dt = kinds[law.kind][0], law.u_max, law.dt
    member = getattr(c.law, law.kind) if law.constants else None
    for name, value in law.constants.items():
        target = getattr(member, name)
        flat = np.ravel(np.asarray(value, dtype=float))
        for i, v in enumerate(flat):
            target[i] = v
    return bytes(c)


@pytest.mark.parametrize("kind", list(controller_types()[2]))
def test_to_struct_equals_a_member_fill(kind):
    rng = np.random.default_rng(3)
    constants = {}
    for name, (rows, cols) in _shapes(kind).items():
        v = rng.normal(size=(rows, cols))
        constants[name] = float(v[0, 0]) if rows * cols == 1 else (v if cols > 1 else v[:, 0])
    law = ControlLaw(kind, constants, 7.5, 1e-3 if kind in ("ismc", "sta", "lqi") else 0.0)
    assert bytes(law.to_struct()) == _member_fill(law)
    into = (controller_types()[0] * 2)()
    law.to_struct(into[1])
    assert bytes(into[1]) == _member_fill(law)


def test_to_struct_reads_the_constants_as_they_are_now(setup):
    _, ctrl = setup
    law = ctrl.law()
    before = bytes(law.to_struct())
    law.constants["K"][1, 4] += 0.25              # the law's own copy, changed in place
    after = bytes(law.to_struct())
    assert after != before and after == _member_fill(law)
    assert bytes(ctrl.law().to_struct()) == before    # the controller's numbers did not change


def test_a_changed_controller_is_simulated_with_its_new_numbers():
    lin = twip.Plant("nxtway-gs", "physics-linear")
    plant = twip.Plant("nxtway-gs", "physics")
    for ctrl in (SlidingMode.design(lin), LQR(lin, 1e-3), IntegralSlidingMode(SlidingMode.design(lin), 1e-3)):
        base = ctrl.smc if hasattr(ctrl, "smc") else ctrl
        first = twip.simulate(plant, ctrl, TILT, 0.3, 1e-3)
        base.K[0, 2] *= 1.05                          # in place
        changed = twip.simulate(plant, ctrl, TILT, 0.3, 1e-3)
        assert not np.array_equal(first.x, changed.x)
        law = ctrl.law()
        assert law.K[0, 2] == base.K[0, 2]
        again = twip.simulate(plant, law, TILT, 0.3, 1e-3)
        assert np.array_equal(again.x, changed.x)


def test_law_errors_name_the_first_bad_constant(setup):
    _, ctrl = setup
    good = ctrl.law().constants
    bad = dict(good, K=np.where(np.arange(12).reshape(2, 6) == 3, np.nan, good["K"]))
    with pytest.raises(InputError, match="smc constant K must be finite"):
        ControlLaw("smc", bad, 8.0)
    bad = dict(good, M=np.zeros(3), boundary_layer=float("inf"))
    with pytest.raises(InputError, match="smc constant M must have 2x2 entries"):
        ControlLaw("smc", bad, 8.0)
    bad = dict(good, C=np.full((2, 6), np.inf), M=np.zeros(3))
    with pytest.raises(InputError, match="smc constant C must be finite"):
        ControlLaw("smc", bad, 8.0)
    bad = dict(good, reaching_gain=float("nan"))
    with pytest.raises(InputError, match="smc constant reaching_gain must be finite, got nan"):
        ControlLaw("smc", bad, 8.0)


def test_struct_layout_is_contiguous_doubles():
    """What the packed fill relies on (law._sizes checks it too)."""
    controller = controller_types()[0]
    union = dict(controller._fields_)["law"]
    for _kind, member in union._fields_:
        at = 0
        for name, ctype in member._fields_:
            assert getattr(member, name).offset == at
            at += ctypes.sizeof(ctype)
        assert at == ctypes.sizeof(member)


def _step_library(tmp_path, name: str, extra: list[str]) -> ctypes.CDLL:
    """twip_cas.c and twip.c compiled with the runtime library's flags (+ ``extra``)."""
    from twip_codegen.model import native

    from .ccompile import C_DIR, run
    from .conftest import require_tool
    cc = require_tool("gcc")
    so = tmp_path / f"lib{name}.so"
    run([cc, *native.CFLAGS, *extra, "-I", str(C_DIR), str(C_DIR / "twip_cas.c"), str(C_DIR / "twip.c"),
         "-lm", "-o", str(so)])
    return ctypes.CDLL(str(so))


def test_the_avx2_build_of_the_steps_equals_the_default_bit_for_bit(tmp_path):
    """The RK4 steps marked TWIP_HOT_CLONES (derive/codegen/c_code.py: hot_clones) run in their AVX2 build
    where the CPU has AVX2: that build and the one-build library (-DTWIP_NO_CLONES) give the same
    numbers bit for bit, for the planar and 3-D prepared steps and the linear step, on random
    robots, states, inputs and disturbances (and the clones exist: the AVX2 build is what ran)."""
    import shutil
    import subprocess
    cpu = open("/proc/cpuinfo").read().split()
    if "avx2" not in cpu:
        pytest.skip("this CPU has no AVX2: only the default build runs")
    from twip_codegen.model.plant import Plant
    libs = [_step_library(tmp_path, "clones", []), _step_library(tmp_path, "one", ["-DTWIP_NO_CLONES"])]
    nm = shutil.which("nm")
    if nm:
        symbols = subprocess.run([nm, str(tmp_path / "libclones.so")], capture_output=True, text=True).stdout
        assert symbols.count(".avx2") >= 3, "the hot steps have no AVX2 build"
    rng = np.random.default_rng(24)
    base = Plant("nxtway-gs", "physics").parameter_vector
    D = ctypes.POINTER(ctypes.c_double)
    ptr = lambda a: a.ctypes.data_as(D)       # noqa: E731
    differing = 0
    for _ in range(300):
        p = base * rng.uniform(0.7, 1.3, base.size)
        x = rng.normal(0, [0.5, 1.0, 0.6, 3.0, 1.0, 3.0])
        u, d = rng.normal(0, 4.0, 2), rng.normal(0, 0.5, 3)
        A, B, E = rng.normal(size=36), rng.normal(size=12), rng.normal(size=18)
        outs = []
        for lib in libs:
            q, q3 = np.zeros(18), np.zeros(18)
            lib.twip_prepare_vector(ptr(p), ptr(q))
            lib.twip_prepare_3d_vector(ptr(p), ptr(q3))
            steps = [np.zeros(6) for _ in range(3)]
            for fn, first, out in ((lib.twip_rk4_step_prepared, q, steps[0]),
                                   (lib.twip_rk4_step_3d_prepared, q3, steps[1])):
                fn(ptr(first), ptr(x), ptr(u), ptr(d), ctypes.c_double(1e-3), ptr(out))
            lib.twip_rk4_linear_step(ptr(A), ptr(B), ptr(E), ptr(x), ptr(u), ptr(d), ctypes.c_double(1e-3),
                                     ptr(steps[2]))
            outs.append(b"".join(s.tobytes() for s in steps))
        differing += outs[0] != outs[1]
        assert np.all(np.isfinite(np.frombuffer(outs[0])))
    assert differing == 0
