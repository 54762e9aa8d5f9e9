"""Speed and turn-rate commands (issue 15): the generated laws with a reference against SymPy, the
C reference input in both precisions, the steady-state feed-forward, the error dynamics on the
linear model, schedules, and the CLI's done-when command."""

from __future__ import annotations

import json
from functools import lru_cache

import numpy as np
import pytest
import sympy as sp

import twip_codegen as twip
from derive.codegen.law_functions import law_symbols
from derive.laws.registry import LAWS
from twip_codegen.control import ControlLaw, build, controller_names
from twip_codegen.core.errors import InputError
from twip_codegen.model.native import control_step
from twip_codegen.model.plant import MODELS
from twip_codegen.sim.driving import figure_eight, path_xy, tracking_metrics
from twip_codegen.sim.reference import load_schedule, reference_arrays, reference_gain

from .test_cli import assert_usage_error, twip_cli
from .test_controllers import _flat, _random_constants

DT = 1e-3


@pytest.fixture(scope="module")
def design():
    return twip.Plant("nxtway-gs", "physics-linear")


@lru_cache(maxsize=None)
def _raw_law(name):
    """The SymPy law before the saturation: (law, f -> [u, sigma, z_next], start)."""
    law = next(law for law in LAWS if law.name == name)
    xs, zs, params, dts, u_ff, u_max = law_symbols(law)
    u, sigma, z_next = law.law(xs, zs, params, dts, u_ff, u_max)
    symbols = list(xs) + (list(zs) if zs is not None else [])
    for par in law.parameters:
        p = params[par.name]
        symbols += [p] if par.size == 1 else list(p)
    symbols += [dts, u_max, *u_ff]
    f = sp.lambdify(symbols, [u, sigma] + ([z_next] if z_next is not None else []), "numpy")
    start = sp.lambdify(symbols, law.start(xs, params), "numpy") if law.start is not None else None
    return law, f, start


@pytest.mark.parametrize("name", [law.name for law in LAWS])
def test_law_with_a_reference_is_the_sympy_law_on_the_error_plus_feed_forward(name):
    # Independent: SymPy's law evaluated at e = x - x_ref, u_ff added, then saturated by numpy.
    law, f, start = _raw_law(name)
    rng = np.random.default_rng(7 + len(name))
    for _ in range(20):
        constants = _random_constants(law, rng)
        u_max, dt = float(rng.uniform(0.5, 10)), float(rng.uniform(1e-4, 1e-2))
        claw = ControlLaw(name, constants, u_max, dt)
        xs, refs = rng.normal(size=(2, 6)), rng.normal(size=(2, 8))
        state, z = None, np.zeros(law.state)
        for k in range(2):
            u, sigma, status, state = control_step(claw, xs[k], state, reference=refs[k])
            assert status == 0
            e = xs[k] - refs[k, :6]
            if k == 0 and start is not None:
                z = np.array(start(*_flat(law, e, z, constants, dt, u_max), *refs[k, 6:]), float).reshape(-1)
            args = _flat(law, e, z, constants, dt, u_max) + list(refs[k, 6:])
            want = [np.array(v, float).reshape(-1) for v in f(*args)]
            np.testing.assert_allclose(u, np.clip(want[0] + refs[k, 6:], -u_max, u_max), rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(sigma, want[1], rtol=1e-10, atol=1e-12)
            if law.state:
                z = want[2]


# The C reference input in both precisions (tests/c/check_reference.c) runs in
# tests/test_controllers.py::test_every_controller_refuses_huge_infinite_and_nan_states.


def test_feed_forward_is_a_steady_state_of_the_linear_model(design):
    A, B = design.linearize()
    G = reference_gain(A, B)
    for v, w in ((0.3, 0.0), (0.0, 1.0), (-0.2, 0.7)):
        row = reference_arrays(G, np.full(2, v), np.full(2, w), DT)[0]
        xdot = A @ row[:6] + B @ row[6:]
        np.testing.assert_allclose(xdot, [v, 0, 0, 0, w, 0], atol=1e-12)
    # Friction and back-EMF need a voltage: equal for a straight run, opposite parts for a turn.
    assert G[1, 0] > 0 and G[1, 0] == pytest.approx(G[2, 0]) and G[1, 1] == pytest.approx(-G[2, 1])


def test_reference_integrals_hold_the_command_over_each_period():
    v, w = np.array([0.1, 0.3, 0.3, -0.2]), np.array([1.0, 0.0, 2.0, 2.0])
    rows = reference_arrays(np.zeros((3, 2)), v, w, 0.01)
    np.testing.assert_allclose(rows[:, 0], [0, 0.001, 0.004, 0.007])
    np.testing.assert_allclose(rows[:, 4], [0, 0.01, 0.01, 0.03])
    np.testing.assert_allclose(rows[:, [1, 5]], np.column_stack([v, w]))


@pytest.mark.parametrize("name", [n for n in controller_names() if n != "none"])
def test_error_on_the_linear_model_follows_the_regulator(name, design):
    # On the linear plant with A x_ref + B u_ff = d/dt x_ref, x(t) - x_ref(t) is the regulator's
    # own response from e(0) (no saturation here): two simulations, one with the commands.
    ctrl = build(name, design)
    e0 = np.array([0.01, 0.02, 0.005, 0, 0.01, 0])
    start = reference_arrays(reference_gain(*design.linearize()), [0.05], [0.2], DT)[0, :6]
    tracked = twip.simulate(design, ctrl, start + e0, t_end=2.0, dt=DT, v_ref=0.05, yaw_rate_ref=0.2)
    regulated = twip.simulate(design, ctrl, e0, t_end=2.0, dt=DT)
    assert np.max(np.abs(tracked.u)) < ctrl.law().u_max
    scale = np.max(np.abs(regulated.x), axis=0)
    np.testing.assert_allclose(tracked.x - tracked.reference[:, :6], regulated.x, atol=1e-9 * scale.max())


def test_commands_as_functions_and_arrays_give_the_same_run(design):
    ctrl = build("lqr", design)
    plant = twip.Plant("nxtway-gs", "physics")
    t = np.arange(1001) * DT
    a = twip.simulate(plant, ctrl, np.zeros(6), t_end=1.0, v_ref=lambda s: 0.2 * s, yaw_rate_ref=0.5)
    b = twip.simulate(plant, ctrl, np.zeros(6), t_end=1.0, v_ref=0.2 * t[:-1], yaw_rate_ref=np.full(1001, 0.5))
    np.testing.assert_array_equal(a.x, b.x)
    with pytest.raises(InputError, match="v_ref"):
        twip.simulate(plant, ctrl, np.zeros(6), t_end=1.0, v_ref=np.zeros(7))


def test_schedules_toml_and_csv_are_linear_between_points_with_steps(tmp_path):
    csv = tmp_path / "s.csv"
    csv.write_text("# figure\nt,v,w\n0,0,0\n2,0.4,0\n2,0.4,1\n4,0.4,1\n")
    toml = tmp_path / "s.toml"
    toml.write_text("t = [0, 2, 2, 4]\nv = [0, 0.4, 0.4, 0.4]\nw = [0, 0, 1, 1]\n")
    for path in (csv, toml):
        s = load_schedule(path)
        np.testing.assert_allclose(s.at("v", [0, 1, 3, 9]), [0, 0.2, 0.4, 0.4])
        np.testing.assert_allclose(s.at("w", [1.999, 2.0, 5]), [0, 1, 1])
    eight = figure_eight()
    t = np.arange(0, eight.t[-1], 1e-3)
    turn = np.trapezoid(eight.at("w", t), t) if hasattr(np, "trapezoid") else np.trapz(eight.at("w", t), t)
    assert abs(turn) < 1e-3 and np.max(eight.at("w", t)) == 1.0     # +2 pi then -2 pi


@pytest.mark.parametrize("text, words", [
    ("t,v,w\n1,0,0\n0,0,0\n", ["must not decrease"]),
    ("0,0.1\n", ["line 1", "three numbers"]),
    ("0,0,0\n1,x,0\n", ["line 2"]),
])
def test_bad_schedule_is_one_line_exit_2(text, words, tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    assert_usage_error(["simulate", "--v-ref", str(path), "--t-end", "1"], [str(path), *words])


@pytest.mark.parametrize("args, words", [
    (["--v-ref", "missing.csv"], ["missing.csv"]),
    (["--yaw-rate-ref", "inf"], ["--yaw-rate-ref", "finite"]),
])
def test_bad_commands_exit_2(args, words):
    assert_usage_error(["simulate", *args, "--t-end", "1"], words)


def test_bad_toml_schedule_names_the_missing_key(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("t = [0, 1]\nv = [0, 1]\n")
    assert_usage_error(["simulate", "--yaw-rate-ref", str(path), "--t-end", "1"], ["w", str(path)])


def test_done_when_command_tracks_speed_and_yaw_rate_within_5_percent():
    model = "physics-3d" if "physics-3d" in MODELS else "physics"
    out = twip_cli("simulate", "--model", model, "--controller", "smc", "--v-ref", "0.3",
                   "--yaw-rate-ref", "1.0", "--t-end", "10", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["outcome"] == "up" and data["controller"]["name"] == "smc-robust"
    tr = data["tracking"]
    assert tr["speed_error_max_relative"] < 0.05 and tr["yaw_rate_error_max_relative"] < 0.05
    # The tracking errors recomputed from the printed trajectories and reference.
    t, x, x_ref = np.array(data["t"]), np.array(data["x"]), np.array(data["reference"]["x_ref"])
    late = t >= 3.0
    assert tr["speed_error_max"] == pytest.approx(np.max(np.abs(x[late, 1] - 0.3)), rel=1e-9)
    assert tr["yaw_rate_error_rms"] == pytest.approx(np.sqrt(np.mean((x[late, 5] - 1.0) ** 2)), rel=1e-9)
    np.testing.assert_allclose(x_ref[:, 4], t, atol=1e-9)           # delta_ref = w t
    assert data["peak_lean"] == pytest.approx(np.max(np.abs(x[:, 2]))) == tr["peak_lean"]


def test_a_simulate_request_from_python_prints_what_the_command_line_prints():
    # The same options through argparse (`twip simulate --json` in a subprocess) and as a request
    # built in Python, vectors as numbers: the same run, the same JSON text.
    from twip_codegen.control.requests import run_simulate
    from twip_codegen.sim.requests import SimulateRequest
    out = twip_cli("simulate", "--controller", "lqr", "--t-end", "1.5", "--v-ref", "0.2", "--yaw-rate-ref", "0.5",
                   "--x0", "0,0,0.05,0,0,0", "--input-offset", "0.3,-0.2,0.5", "--json")
    assert out.returncode == 0, out.stderr
    request = SimulateRequest(controller="lqr", t_end=1.5, v_ref="0.2", yaw_rate_ref="0.5",
                              x0=np.array([0, 0, 0.05, 0, 0, 0]), input_offset=[0.3, -0.2, 0.5], json_output=True)
    text = run_simulate(request).to_json()
    assert text == out.stdout.strip()
    assert json.loads(text)["tracking"] and json.loads(text)["controller"]["name"] == "lqr"


def test_a_sensor_level_request_and_a_bad_one_from_python_match_the_command_line():
    # In this process: twip_codegen.cli.main and run_simulate on the same options give the same
    # JSON; a bad request is refused with the command line's message, word for word.
    import contextlib
    import io

    from twip_codegen.cli import main
    from twip_codegen.control.requests import run_simulate
    from twip_codegen.sim.requests import SimulateRequest
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert main(["simulate", "--sensors", "nxt", "--sensor", "gyro_noise=0.5", "--seed", "4",
                     "--t-end", "1", "--json"]) == 0
    request = SimulateRequest(sensors="nxt", sensor=["gyro_noise=0.5"], seed=4, t_end=1.0, json_output=True)
    assert run_simulate(request).to_json() + "\n" == printed.getvalue()
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert main(["simulate", "--sensors", "nxt", "--push", "1,0,0.1", "--t-end", "1"]) == 2
    with pytest.raises(InputError) as refused:
        run_simulate(SimulateRequest(sensors="nxt", push=(1, 0, 0.1), t_end=1))
    assert err.getvalue() == f"twip simulate: error: {refused.value}\n"


def test_tracking_metrics_and_path_by_hand(design):
    ctrl = build("lqr", design)
    res = twip.simulate(design, ctrl, np.zeros(6), t_end=4.0, v_ref=0.2, yaw_rate_ref=0.5)
    m = tracking_metrics(res, after=3.0)
    late = res.t >= 3.0
    assert m["speed_error_max"] == pytest.approx(np.max(np.abs(res.x[late, 1] - 0.2)))
    assert m["yaw_rate_error_max_relative"] == pytest.approx(np.max(np.abs(res.x[late, 5] - 0.5)) / 0.5)
    assert m["peak_voltage"] == pytest.approx(np.max(np.abs(res.u)))
    # A circle of radius v / w seen from above: after a full turn at steady state the path closes.
    ref = res.reference
    xy = path_xy(res.t, ref[:, :6])
    radius = 0.2 / 0.5
    centre = np.array([0.0, radius])
    np.testing.assert_allclose(np.hypot(*(xy - centre).T), radius, rtol=1e-5)


def test_controller_iosys_takes_the_reference_as_inputs(design):
    from twip_codegen.sim.interop import controller_iosys
    ctrl = build("lqi", design)
    with_ref, plain = controller_iosys(ctrl, DT, reference=True), controller_iosys(ctrl, DT)
    assert with_ref.input_labels[6:] == [f"{s}_ref" for s in with_ref.input_labels[:6]] + ["V_L_ff", "V_R_ff"]
    rng = np.random.default_rng(5)
    x, ref = rng.normal(scale=0.02, size=6), rng.normal(scale=0.02, size=8)
    z = np.zeros(with_ref.nstates)
    z1 = with_ref.updfcn(0, z, np.r_[x, ref], {})
    np.testing.assert_allclose(with_ref.output(0, z, np.r_[x, ref]), plain.output(0, z, x - ref[:6]) + ref[6:],
                               rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(z1, plain.updfcn(0, z, x - ref[:6], {}), rtol=1e-12, atol=1e-15)


def test_lane_kernel_takes_the_reference_like_the_scalar_path(design):
    # The vectorised physics path (lanes) must feed each trajectory its own reference row.
    plant = twip.Plant("nxtway-gs", "physics")
    ctrl = build("lqr", design)
    n, steps = 9, 500
    t = np.arange(steps + 1) * DT
    gain = reference_gain(*design.linearize())
    refs = np.stack([reference_arrays(gain, np.full(steps + 1, 0.05 * i), np.full(steps + 1, 0.2 * i), DT)
                     for i in range(n)])
    a = twip.simulate(plant, ctrl, np.zeros((n, 6)), t_end=t[-1], reference=refs, lanes=True)
    b = twip.simulate(plant, ctrl, np.zeros((n, 6)), t_end=t[-1], reference=refs)
    np.testing.assert_allclose(a.x, b.x, atol=1e-9 * np.max(np.abs(b.x)))
    assert np.ptp(b.x[:, -1, 5]) > 0.5          # the rows differ: each trajectory got its own
