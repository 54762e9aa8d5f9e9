"""Controllers as an open set: the registry, the generated laws against SymPy, the C structs
against their ctypes mirrors, non-finite states, the integral laws' steady state under a matched
input offset, and the input-offset channel itself."""

from __future__ import annotations

import ctypes
import subprocess
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

import twip_codegen as twip
from derive.codegen.law_functions import law_symbols
from derive.laws.registry import LAWS
from derive.laws.smc import saturate
from twip_codegen.control import (
    LQI,
    ControlLaw,
    DesignOptions,
    IntegralSlidingMode,
    SlidingMode,
    SuperTwisting,
    build,
    build_row,
    comparison_rows,
    controller_names,
    register,
    unregister,
)
from twip_codegen.firmware.export import controller_initializer
from twip_codegen.model.generated import generated_dir
from twip_codegen.model.native import Simulation, control_step, controller_types, layout
from twip_codegen.model.robot import Robot, validate_parameters

from .ccompile import sanitize_flags
from .conftest import require_tool

DT = 1e-3
C_DIR = generated_dir() / "c"


@pytest.fixture(scope="module")
def design():
    return twip.Plant("nxtway-gs", "physics-linear")


# ---------------------------------------------------------------- C structs and their mirrors

def test_simulation_struct_matches_c_layout():
    values = layout(0)
    fields = [name for name, _ in Simulation._fields_]
    assert values[0] == ctypes.sizeof(Simulation)
    assert values[1:] == [getattr(Simulation, name).offset for name in fields]


def test_controller_structs_match_c_layout():
    controller, state, kinds = controller_types()
    size, kind, u_max, dt, law, law_size = layout(1)
    assert (size, kind, u_max, dt, law) == (ctypes.sizeof(controller), controller.kind.offset,
                                            controller.u_max.offset, controller.dt.offset, controller.law.offset)
    assert law_size == ctypes.sizeof(dict(controller._fields_)["law"])
    assert layout(2) == [ctypes.sizeof(state), state.z.offset, state.started.offset]
    assert [k for k, _ in sorted(kinds.values(), key=lambda v: v[0])] == list(range(len(LAWS)))
    assert list(kinds) == [law.name for law in LAWS]


# ---------------------------------------------------------------- generated laws against SymPy

def _random_constants(law, rng):
    out = {}
    for par in law.parameters:
        value = rng.uniform(0.1, 2.0, par.size) if par.name in (
            "reaching_gain", "boundary_layer", "integral_rate", "surface_rate", "root_gain", "integral_gain") \
            else rng.normal(size=par.size)
        out[par.name] = value.reshape(par.rows, par.cols)
    return out


@lru_cache(maxsize=None)
def _sympy_law(name):
    law = next(law for law in LAWS if law.name == name)
    xs, zs, params, dts, u_ff, u_max = law_symbols(law)
    u, sigma, z_next = law.law(xs, zs, params, dts, sp.zeros(2, 1), u_max)
    symbols = list(xs) + (list(zs) if zs is not None else [])
    for par in law.parameters:
        p = params[par.name]
        symbols += [p] if par.size == 1 else list(p)
    symbols += [dts, u_max]
    outs = [saturate(u, u_max), sigma] + ([z_next] if z_next is not None else [])
    f = sp.lambdify(symbols, outs, "numpy")
    start = None
    if law.start is not None:
        start = sp.lambdify(symbols, law.start(xs, params), "numpy")
    return law, f, start


def _flat(law, x, z, constants, dt, u_max):
    args = list(x) + (list(z) if law.state else [])
    for par in law.parameters:
        args += list(np.asarray(constants[par.name], float).reshape(-1))
    return args + [dt, u_max]


@pytest.mark.parametrize("name", [law.name for law in LAWS])
def test_generated_law_agrees_with_sympy_over_two_steps(name):
    law, f, start = _sympy_law(name)
    rng = np.random.default_rng(abs(hash(name)) % 2**32)
    for _ in range(40):
        constants = _random_constants(law, rng)
        u_max = float(rng.uniform(0.5, 10))
        dt = float(rng.uniform(1e-4, 1e-2))
        x1, x2 = rng.normal(size=6), rng.normal(size=6)
        claw = ControlLaw(name, constants, u_max, dt)
        u1, s1, status1, state = control_step(claw, x1)
        u2, s2, status2, _ = control_step(claw, x2, state)
        assert status1 == status2 == 0
        z = np.zeros(law.state)
        if start is not None:
            z = np.array(start(*_flat(law, x1, z, constants, dt, u_max)), float).reshape(-1)
        want = [np.array(v, float).reshape(-1) for v in f(*_flat(law, x1, z, constants, dt, u_max))]
        np.testing.assert_allclose(u1, want[0], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(s1, want[1], rtol=1e-10, atol=1e-12)
        z = want[2] if law.state else z
        want2 = [np.array(v, float).reshape(-1) for v in f(*_flat(law, x2, z, constants, dt, u_max))]
        np.testing.assert_allclose(u2, want2[0], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(s2, want2[1], rtol=1e-10, atol=1e-12)


def test_integral_surface_starts_at_zero(design):
    ctrl = build("ismc", design)
    rng = np.random.default_rng(3)
    for x in rng.normal(scale=0.1, size=(20, 6)):
        _, sigma, status, _ = control_step(ctrl.law(), x)
        assert status == 0
        assert np.abs(sigma).max() <= 1e-12 * max(1.0, np.abs(ctrl.C @ x).max())
    # And in a whole simulation, from a state off the plain surface C x = 0
    res = twip.simulate(twip.Plant("nxtway-gs"), ctrl, [0.05, 0.1, 0.02, 0, 0.1, 0], t_end=0.01)
    assert np.abs(res.sigma[0]).max() < 1e-12 and np.abs(ctrl.C @ res.x[0]).max() > 0.01


# ---------------------------------------------------------------- non-finite states (issue 13)

def _controllers_header(precision: str, design) -> str:
    ctrls = {name: build(name, design) for name in ("smc", "ismc", "sta", "lqr", "lqi")}
    api = "twip" if precision == "double" else "twip_f32"
    body = ",\n".join("{\n" + controller_initializer(c.law(), precision) + "\n}" for c in ctrls.values())
    names = ", ".join(f'"{n}"' for n in ctrls)
    return (f"#define TWIP_TEST_N {len(ctrls)}\nstatic const {api}_controller TWIP_TEST_CONTROLLERS[] = {{\n"
            f"{body}\n}};\nstatic const char *TWIP_TEST_NAMES[] = {{{names}}};\n")


def build_checks(precision: str, design, tmp_path, checks: tuple[str, ...], objects) -> dict:
    """Link each of the ``checks`` (tests/c/NAME.c, with controllers.h of the registered designs)
    against ``objects``, the generated C of ``precision`` under ASan, UBSan and -Werror (the
    session's ``sanitized_objects``, compiled once); returns ``{name: executable}``."""
    cc = require_tool("gcc")
    (tmp_path / "controllers.h").write_text(_controllers_header(precision, design))
    flags = [*sanitize_flags(precision), "-I", str(tmp_path)]
    out = {}
    for name in checks:
        exe = tmp_path / name
        proc = subprocess.run([cc, *flags, str(Path(__file__).parent / "c" / f"{name}.c"), *objects, "-lm",
                               "-o", str(exe)], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        out[name] = exe
    return out


@pytest.mark.parametrize("precision", ["double", "float"])
def test_every_controller_refuses_huge_infinite_and_nan_states(precision, design, tmp_path, sanitized_objects):
    # Also the reference input of every controller (tests/c/check_reference.c, issue 15): built
    # on the same objects, so that the sanitized build of the generated C is paid once.
    exes = build_checks(precision, design, tmp_path, ("check_nonfinite", "check_reference"),
                        sanitized_objects(precision))
    for exe in exes.values():
        run = subprocess.run([str(exe)], capture_output=True, text=True)
        assert run.returncode == 0 and "all checks passed" in run.stdout, run.stdout + run.stderr
        assert "5 controllers checked" in run.stdout


def test_huge_state_through_ctypes_is_an_error_not_full_voltage(design):
    # The case of issue 13: theta_p = DBL_MAX overflowed C x to NaN, which fmin/fmax made -u_max.
    x = np.array([0, 0, np.finfo(float).max, 0, 0, 0])
    for name in ("smc", "ismc", "sta", "lqr", "lqi"):
        u, _, status, _ = control_step(build(name, design).law(), x)
        assert status == 1 and np.all(u == 0), name


# ---------------------------------------------------------------- the registry

def test_a_controller_registered_in_one_place_appears_everywhere(design, tmp_path):
    from twip_codegen.cli import build_parser
    from twip_codegen.studies.report import controllers_for
    from twip_codegen.studies.robustness import Study, controller_rows, run_study

    class Slow:
        """u = -0.5 K_lqr x: a test controller."""

        def __init__(self, plant, options):
            self.inner = twip.LQR(plant, u_max=options.u_max)
            self.name = "slow-lqr"

        def law(self):
            return ControlLaw("linear", {"K": 0.5 * self.inner.K}, self.inner.u_max)

        def summary(self):
            return {"kind": "linear", "K": (0.5 * self.inner.K).tolist()}

    register("slow-lqr", Slow, "half the LQR gain (test)")
    try:
        sim = next(a for a in build_parser()._subparsers._group_actions[0].choices["simulate"]._actions
                   if a.dest == "controller")
        assert "slow-lqr" in sim.choices
        assert "slow-lqr" in controllers_for(design)
        assert "slow-lqr" in controller_rows()
        data = run_study(design.robot, Study(samples=2, t_end=1.0))
        assert "slow-lqr" in data["summary"] and "slow-lqr" in data["samples"][0]
    finally:
        unregister("slow-lqr")
    assert "slow-lqr" not in controller_names() and "slow-lqr" not in comparison_rows()


def test_registry_keeps_the_existing_rows_and_adds_the_new_ones():
    rows = comparison_rows()
    assert list(rows)[:5] == ["uncontrolled", "smc-robust", "smc-designed", "smc-paper", "lqr"]
    assert rows["smc-robust"] == ("smc", {"surface": "robust"})
    assert {"ismc", "sta", "lqi", "smc-linear"} <= set(rows)
    assert set(controller_names()) >= {"none", "smc", "ismc", "sta", "lqr", "lqi", "smc-linear"}


def test_unknown_controller_is_a_readable_error(design):
    with pytest.raises(twip.InputError, match="unknown controller 'pid'"):
        build("pid", design)
    with pytest.raises(twip.InputError, match="dt"):
        ControlLaw("lqi", {"K": np.zeros((2, 6)), "Ki": np.zeros((2, 2))}, 8.0, 0.0)
    with pytest.raises(twip.InputError, match="u_max"):
        ControlLaw("linear", {"K": np.zeros((2, 6))}, float("nan"))


def test_stateful_law_with_another_period_is_refused(design):
    ctrl = build("lqi", design, dt=2e-3)
    with pytest.raises(twip.InputError, match="dt = 0.002"):
        twip.simulate(twip.Plant("nxtway-gs"), ctrl, [0, 0.1, 0, 0, 0, 0], t_end=1.0, dt=1e-3)


# ---------------------------------------------------------------- design rules

def test_super_twisting_gains_follow_levant_rule(design):
    smc = SlidingMode.design(design)
    sta = SuperTwisting(smc, DT)
    slowest = min(abs(z.real) for z in smc.eigenvalues)
    L = np.abs(smc.C @ design.linearize()[1]).sum(axis=1) * design.robot.voltage_limit * slowest
    np.testing.assert_allclose(sta.root_gain, 1.5 * np.sqrt(L), rtol=1e-12)
    np.testing.assert_allclose(sta.integral_gain, 1.1 * L, rtol=1e-12)


def test_lqi_is_the_discrete_riccati_solution_of_the_augmented_zoh_model(design):
    # SciPy's ZOH and discrete Riccati solver, independent of python-control's dlqr; the model
    # integrates z as the generated law does, z[k+1] = z[k] + dt [Xr, delta][k].
    import scipy.linalg
    import scipy.signal

    from twip_codegen.core.defaults import LQR_INTEGRAL_SCALE, LQR_STATE_SCALE
    for dt in (DT, 5e-3):
        lqi = LQI(design, dt)
        A, B = design.linearize()
        Phi, G, *_ = scipy.signal.cont2discrete((A, B, np.eye(6), np.zeros((6, 2))), dt, method="zoh")
        Pa, Ga = np.eye(8), np.zeros((8, 2))
        Pa[:6, :6], Ga[:6] = Phi, G
        Pa[6, 0] = Pa[7, 4] = dt
        Q = np.diag(1 / np.array(LQR_STATE_SCALE + LQR_INTEGRAL_SCALE) ** 2)
        R = np.eye(2) / design.robot.voltage_limit**2
        P = scipy.linalg.solve_discrete_are(Pa, Ga, Q, R)
        K = np.linalg.solve(R + Ga.T @ P @ Ga, Ga.T @ P @ Pa)
        np.testing.assert_allclose(np.hstack([lqi.K, lqi.Ki]), K, rtol=1e-6, atol=1e-9 * np.abs(K).max())
        assert lqi.stable


def test_smc_linear_is_the_robust_laws_inner_linear_law(design):
    smc = build("smc", design)
    inner = build("smc-linear", design)
    np.testing.assert_allclose(inner.K, smc.K + smc.reaching_gain / smc.boundary_layer * smc.M @ smc.C,
                               rtol=1e-12)
    # Inside the layer the two laws agree to first order: at a small state, u differs by O(|sigma|^2).
    x = np.array([0.0, 1e-4, 0.0, 0.0, 0.0, 0.0])
    sigma = smc.C @ x
    u_smc = -smc.K @ x - smc.M @ (smc.reaching_gain * sigma / (np.abs(sigma) + smc.boundary_layer))
    u_lin = -inner.K @ x
    assert np.abs(u_smc - u_lin).max() <= 2 * np.abs(sigma).max() / smc.boundary_layer * np.abs(u_lin).max()


def test_ismc_design_model_poles_are_the_sliding_poles_plus_lambda_and_eta(design):
    smc = SlidingMode.design(design)
    ismc = IntegralSlidingMode(smc, DT)
    want = np.concatenate([smc.eigenvalues, [-ismc.integral_rate] * 2, [-ismc.surface_rate] * 2])
    got = ismc.eigenvalues
    for w in want:   # each wanted pole is there (double poles are split by round-off)
        assert np.min(np.abs(got - w)) < 1e-4 * max(1, abs(w)), (w, got)
    assert ismc.integral_rate == pytest.approx(min(abs(z.real) for z in smc.eigenvalues))


# ---------------------------------------------------------------- input offset and steady state

def _offset(volts, start):
    return lambda t: np.asarray(volts, float) if t >= start else np.zeros(2)


def _random_robot(rng, base):
    params = {k: v * (1 + 0.3 * rng.uniform(-1, 1)) if k not in ("gravity", "gear_ratio") else v
              for k, v in base.parameters.items()}
    return Robot("random", validate_parameters(params, "random robot"), base.voltage_limit)


@pytest.mark.parametrize("name", ["ismc", "sta", "lqi"])
def test_integral_laws_remove_the_steady_state_error_of_an_input_offset(name):
    # ISMC and LQI: no error; the implicit STA: sigma = C Gamma d, its O(dt) fixed point.
    base = twip.load_robot("nxtway-gs")
    rng = np.random.default_rng(17)
    for robot in [base] + [_random_robot(rng, base) for _ in range(4)]:
        ctrl = build(name, twip.Plant(robot, "physics-linear"))
        res = twip.simulate(twip.Plant(robot, "physics"), ctrl, [0, 0.1, 0, 0, 0, 0], t_end=20.0,
                            input_offset=_offset([0.5, 0.5], 1.0))
        assert not res.fell, (name, robot.parameters)
        assert abs(res.x[-1, 2]) < 1e-3, (name, res.x[-1])
        if name == "sta":
            # The implicit discretisation's fixed point (derive/laws/sta.py): w = -f and sigma = f, the
            # offset's push on sigma over one period, f = C Gamma d with Gamma the zero-order-hold
            # input matrix of the plant's own linearisation (not the law's numbers; to first order
            # dt C B d, which is 10 % off on the robust surface's fast directions).
            from scipy.linalg import expm
            A, B = twip.Plant(robot, "physics").linearize()
            gamma = expm(np.block([[A, B], [np.zeros((2, 8))]]) * ctrl.dt)[:6, 6:]
            want = ctrl.C @ gamma @ np.array([0.5, 0.5])
            np.testing.assert_allclose(res.sigma[-1], want, rtol=1e-3, atol=1e-9)
        else:
            assert abs(res.x[-1, 0]) < 1e-3, (name, res.x[-1])


def test_lqr_keeps_a_steady_state_error_under_an_input_offset(design):
    # The check above can fail: without integral action the position stays off.
    res = twip.simulate(twip.Plant("nxtway-gs"), build("lqr", design), [0, 0.1, 0, 0, 0, 0], t_end=20.0,
                        input_offset=_offset([0.5, 0.5], 1.0))
    assert abs(res.x[-1, 0]) > 5e-3


def test_input_offset_is_added_after_the_saturation():
    from scipy.linalg import expm
    plant = twip.Plant("nxtway-gs", "physics-linear")
    A, B = plant.linearize()
    law = ControlLaw("none", u_max=0.5)            # 0 V, limited to 0.5 V
    v = np.array([2.0, 1.0])                        # beyond the limit: must reach the plant whole
    t_end = 0.2
    for offset in (v, np.tile(v, (200, 1)), lambda t: v):
        res = twip.simulate(plant, law, np.zeros(6), t_end=t_end, input_offset=offset)
        M = expm(np.block([[A, B @ v[:, None]], [np.zeros((1, 7))]]) * t_end)
        np.testing.assert_allclose(res.x[-1], M[:6, 6], rtol=1e-8, atol=1e-12)
        assert np.all(res.u[:-1] == 0)


def test_input_offset_shapes_are_checked():
    plant = twip.Plant("nxtway-gs")
    with pytest.raises(twip.InputError, match="input_offset"):
        twip.simulate(plant, ControlLaw(), np.zeros(6), t_end=0.1, input_offset=[1, 2, 3])
    with pytest.raises(twip.InputError, match="finite"):
        twip.simulate(plant, ControlLaw(), np.zeros(6), t_end=0.1, input_offset=[np.nan, 0])


def test_every_row_of_the_comparison_builds_and_stays_up(design):
    for row in comparison_rows():
        ctrl = build_row(row, design, DesignOptions())
        res = twip.simulate(twip.Plant("nxtway-gs"), ctrl, [0, 0.1, 0, 0, 0, 0], t_end=6.0)
        assert res.fell == (row in ("uncontrolled", "smc-paper")), row


# ---------------------------------------------------------------- the command line

@pytest.mark.parametrize("name", ["ismc", "lqi"])
def test_cli_input_offset_leaves_no_steady_state_error(name):
    import json

    from .test_cli import twip_cli
    out = twip_cli("simulate", "--controller", name, "--x0=0,0.1,0,0,0,0", "--input-offset=1,1,1",
                   "--t-end", "20", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert not data["fell"] and data["status"] == 0
    assert abs(data["final"]["Xr"]) < 1e-3 and abs(data["final"]["theta_p"]) < 1e-3
    assert data["metrics"]["angle_settling_time"] is not None


def test_cli_lqr_keeps_the_offset():
    import json

    from .test_cli import twip_cli
    out = twip_cli("simulate", "--controller", "lqr", "--input-offset=1,1,1", "--t-end", "20", "--json")
    assert abs(json.loads(out.stdout)["final"]["Xr"]) > 5e-3


@pytest.mark.parametrize("args, words", [
    (["simulate", "--input-offset", "1"], ["--input-offset", "VL,VR"]),
    (["simulate", "--input-offset", "1,x"], ["--input-offset", "numbers"]),
    (["simulate", "--input-offset", "1,1,-2"], ["--input-offset", ">= 0"]),
    (["simulate", "--controller", "pid"], ["--controller", "invalid choice"]),
    (["robustness", "--samples", "1", "--input-offset", "1,nan"], ["--input-offset", "finite"]),
])
def test_cli_controller_options_bad_input(args, words):
    from .test_cli import assert_usage_error
    assert_usage_error(args, words)
