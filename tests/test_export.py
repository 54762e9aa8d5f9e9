"""Firmware export, built and run on an emulated Cortex-M4F (QEMU mps2-an386) against the host."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.firmware.export import TOLERANCE, budget, export

from .conftest import matrix, require_tool
from .test_cli import assert_usage_error, twip_cli


def tools():
    for name in ("arm-none-eabi-gcc", "arm-none-eabi-ld", "arm-none-eabi-nm", "qemu-system-arm", "make"):
        require_tool(name)


@pytest.fixture(scope="module")
def design():
    return twip.Plant("nxtway-gs", "physics-linear")


SCENARIO = dict(x0=(-0.05, 0.1, 0.02, 0.0, 0.1, -0.2), t_end=4.0, rate=1000.0)


@pytest.fixture(scope="module", params=["double", "float"])
def bundle(request, tmp_path_factory, design):
    tools()
    out = tmp_path_factory.mktemp(request.param) / "fw"
    export(design.robot, twip.SlidingMode.design(design), out, precision=request.param, **SCENARIO)
    return out, request.param


def qemu_rows(out):
    proc = subprocess.run(["make", "-s", "-C", str(out), "run"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert lines[0] == "t,Xr,Xr_dot,theta_p,theta_p_dot,delta,delta_dot,V_L,V_R"
    return np.array([[float(v) for v in line.split(",")] for line in lines[1:]])


def test_target_agrees_with_host_simulation(bundle, design):
    out, precision = bundle
    rows = qemu_rows(out)
    # The host runtime, run here on its own: same robot, surface, rate and initial state.
    plant = twip.Plant(design.robot, "physics")
    res = twip.simulate(plant, twip.SlidingMode.design(design), np.array(SCENARIO["x0"]),
                        t_end=SCENARIO["t_end"], dt=1 / SCENARIO["rate"])
    host = np.column_stack([res.t, res.x, res.u])[::10]
    assert rows.shape == host.shape == (401, 9)
    scale = np.maximum(np.abs(host).max(axis=0), 1e-12)
    worst = (np.abs(rows - host).max(axis=0) / scale).max()
    print(f"{precision}: worst target-host error {worst:.2e} of the signal scale")
    assert worst <= TOLERANCE[precision]


def test_bundle_check_target_passes_and_fails_when_it_should(bundle):
    out, _ = bundle
    ok = subprocess.run(["make", "-s", "-C", str(out), "check"], capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0 and "PASS" in ok.stdout, ok.stdout + ok.stderr
    # Perturb one expected value by 3 tolerances of its column's scale: check must fail, and
    # report that worst error (not merely some large number).
    _, precision = bundle
    tolerance = TOLERANCE[precision]
    expected = out / "expected.csv"
    original = expected.read_text()
    lines = original.splitlines()
    column = np.array([float(line.split(",")[3]) for line in lines[1:]])
    cells = lines[100].split(",")
    cells[3] = repr(float(cells[3]) + 3 * tolerance * float(np.abs(column).max()))
    expected.write_text("\n".join(lines[:100] + [",".join(cells)] + lines[101:]) + "\n")
    try:
        bad = subprocess.run(["make", "-s", "-C", str(out), "check"], capture_output=True, text=True, timeout=300)
        assert bad.returncode != 0 and "FAIL" in bad.stdout, bad.stdout
        verdict = next(line for line in bad.stdout.splitlines() if line.startswith("FAIL: worst"))
        worst = float(verdict.split()[2].rstrip(","))
        assert 2.5 * tolerance < worst < 3.5 * tolerance, bad.stdout
    finally:
        expected.write_text(original)


def test_budget_and_symbols(bundle):
    out, precision = bundle
    figures = budget(out)
    for part in ("controller", "plant_step"):
        f = figures[part]
        assert f["text"] > 0 and f["bss"] == 0 and f["data"] == 0
        assert f["stack_upper_bound"] > 0 and f["instructions_per_call"] > 0
        heap = {"malloc", "free", "calloc", "realloc"}
        assert not heap & set(f["undefined_symbols"])
        if precision == "float":
            assert not [s for s in f["undefined_symbols"] if s.startswith("__aeabi_d")], f["undefined_symbols"]
    print(precision, json.dumps({k: {x: v[x] for x in ("text", "stack_upper_bound", "instructions_per_call")}
                                 for k, v in figures.items()}))


def test_manifest(bundle):
    out, precision = bundle
    data = json.loads((out / "manifest.json").read_text())
    assert data["precision"] == precision and data["rate_hz"] == 1000.0
    assert [s["name"] for s in data["state"]][2] == "theta_p" and data["tolerance"] == TOLERANCE[precision]
    assert len(data["input_hash"]) == 64 and data["versions"]["casadi"] == "3.8.2"


def test_cli_export_report(tmp_path):
    tools()
    out = tmp_path / "fw"
    proc = twip_cli("export", "--out", str(out), "--t-end", "1", "--x0", "-0.02,0,0,0,0,0", "--report")
    assert proc.returncode == 0, proc.stderr
    assert "instructions/call" in proc.stdout
    assert "budget" in json.loads((out / "manifest.json").read_text())


@pytest.mark.parametrize("args, words", [
    (["--rate", "150"], ["--rate", "multiple of 100"]),
    (["--rate", "0"], ["--rate"]),
    (["--t-end", "-1"], ["--t-end"]),
    (["--precision", "half"], ["precision"]),
    (["--x0", "0,0,0"], ["--x0", "6"]),
    (["--surface", "paper", "--t-end", "10"], ["falls"]),
])
def test_export_bad_input(tmp_path, args, words):
    assert_usage_error(["export", "--out", str(tmp_path / "fw"), *args], words)
    assert not (tmp_path / "fw").exists()


def test_export_refuses_a_non_empty_folder(tmp_path):
    (tmp_path / "keep.txt").write_text("mine")
    assert_usage_error(["export", "--out", str(tmp_path)], ["not an empty folder"])
    assert (tmp_path / "keep.txt").read_text() == "mine"


# The controller x precision matrices under QEMU are sampled (tests/conftest.py, `matrix`); `make
# test-full` (TWIP_FULL_MATRIX=1) runs them whole.  Here every controller in float, whose build
# must call no double helper (the SMC in both precisions through `bundle` above); the tests below
# take each controller once with the precisions in turn, pairing them differently, so that in
# double smc, ismc, sta and lqi run on the target (lqr, u = -K x, in float only).
@pytest.mark.parametrize("name, precision", matrix(["ismc", "sta", "lqi", "lqr"], precisions=("float",)))
def test_every_controller_runs_on_the_target_like_on_the_host(name, precision, tmp_path, design):
    from twip_codegen.control import build
    tools()
    ctrl = build(name, design, dt=1 / SCENARIO["rate"], surface="designed")
    out = tmp_path / "fw"
    export(design.robot, ctrl, out, precision=precision, surface="designed", **SCENARIO)
    rows = qemu_rows(out)
    res = twip.simulate(twip.Plant(design.robot, "physics"), ctrl, np.array(SCENARIO["x0"]),
                        t_end=SCENARIO["t_end"], dt=1 / SCENARIO["rate"])
    host = np.column_stack([res.t, res.x, res.u])[::10]
    assert rows.shape == host.shape
    scale = np.maximum(np.abs(host).max(axis=0), 1e-12)
    worst = (np.abs(rows - host).max(axis=0) / scale).max()
    print(f"{name} {precision}: worst target-host error {worst:.2e} of the signal scale")
    assert worst <= TOLERANCE[precision]
    config = (out / "twip_config.h").read_text()
    assert f"TWIP_CTRL_{'LINEAR' if name == 'lqr' else name.upper()}" in config
    if precision == "float":
        figures = budget(out)
        assert figures["controller"]["entry"].endswith(f"_{'linear' if name == 'lqr' else name}_control")
        assert figures["controller"]["instructions_per_call"] > 0
        assert not [s for s in figures["controller"]["undefined_symbols"] if s.startswith("__aeabi_d")]


def test_a_stateful_controller_for_another_rate_is_refused(tmp_path, design):
    from twip_codegen.control import build
    with pytest.raises(twip.InputError, match="dt"):
        export(design.robot, build("ismc", design, dt=1e-3), tmp_path / "fw", rate=500.0, t_end=1.0)
def test_robust_surface_bundle_runs_and_checks_on_the_target(tmp_path, design):
    # The sampled equivalent control and the robust gains travel in the same law struct; a
    # straight run's yaw is zero up to rounding, which check.py compares in absolute terms.
    tools()
    out = tmp_path / "fw"
    ctrl = twip.SlidingMode.robust(design)
    export(design.robot, ctrl, out, precision="float", x0=(0.0, 0.1, 0.0, 0.0, 0.0, 0.0), t_end=3.0,
           rate=1000.0, surface="robust")
    manifest = json.loads((out / "manifest.json").read_text())
    np.testing.assert_allclose(manifest["controller"]["K"], ctrl.K)
    ok = subprocess.run(["make", "-s", "-C", str(out), "run", "check"], capture_output=True, text=True,
                        timeout=300)
    assert ok.returncode == 0 and "PASS" in ok.stdout, ok.stdout + ok.stderr


def test_check_py_compares_a_zero_column_in_absolute_terms(tmp_path, design):
    out = tmp_path / "fw"
    export(design.robot, twip.SlidingMode.design(design), out, precision="float", t_end=1.0)
    header = "t,Xr,Xr_dot,theta_p,theta_p_dot,delta,delta_dot,V_L,V_R"
    base = np.column_stack([np.arange(5) * 0.01, np.ones((5, 4)), np.full((5, 2), 1e-18), np.ones((5, 2))])
    np.savetxt(tmp_path / "expected.csv", base, delimiter=",", header=header, comments="")
    check = ["python3", str(out / "check.py"), str(tmp_path / "run.csv"), str(tmp_path / "expected.csv")]
    for yaw, want in ((3e-17, 0), (2e-3, 1)):      # rounding passes; a real yaw error fails
        run = base.copy()
        run[:, 5] = yaw
        np.savetxt(tmp_path / "run.csv", run, delimiter=",", header=header, comments="")
        assert subprocess.run(check, capture_output=True, text=True).returncode == want


@pytest.mark.parametrize("controller, precision", matrix(["smc", "ismc", "sta"]))
def test_export_and_simulate_with_default_flags_run_the_same_closed_loop(tmp_path, controller, precision):
    # `twip export` and `twip simulate` read one set of defaults (robust surface, 1 kHz, x0): the
    # firmware under QEMU follows what simulate printed, to the bundle's tolerance.
    tools()
    out = tmp_path / "fw"
    proc = twip_cli("export", "--controller", controller, "--precision", precision, "--t-end", "2",
                    "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["controller"]["surface"] == "robust"
    sim = twip_cli("simulate", "--controller", controller, "--t-end", "2", "--json")
    assert sim.returncode == 0, sim.stderr
    data = json.loads(sim.stdout)
    host = np.column_stack([data["t"], data["x"], data["u"]])[::10]
    rows = qemu_rows(out)
    assert rows.shape == host.shape == (201, 9)
    # check.py's convention: a column zero up to rounding (the yaw of a straight run, ~1e-19) is
    # compared in absolute terms, its scale at least 1e-9.
    scale = np.maximum(np.abs(host).max(axis=0), 1e-9)
    worst = (np.abs(rows - host).max(axis=0) / scale).max()
    print(f"{controller} {precision}: worst firmware-simulate error {worst:.2e} of the signal scale")
    # double: the two host runs (simulate's and the bundle's reference) round differently, and
    # the ISMC's integral carries it: measured 1.65e-9 of the scale for ismc (the bundle's own
    # `make check` against its reference: 2.7e-16); float as the bundle's check.
    assert worst <= (1e-8 if precision == "double" else TOLERANCE[precision])


# A start the law meets at its limit (issue 20, item 5): the anti-windup branch runs on the target.
# The conditional integration is discontinuous where |v_i| = u_max: a rounding-level difference
# there flips one decision and moves the integrators by a whole step (dt [Xr, delta] for the LQI,
# whose Xr is far from zero while it saturates).  Measured on this scenario: lqi 1.1e-4 (double),
# 1.0e-2 (float) of the signal scale; ismc and sta stay within the unsaturated tolerances.
# On the default designs (robust surface, discrete LQI) the double target's libm (newlib) and the
# host's (glibc) differ in the last bit of sin/cos, enough to flip one hold decision of ismc and
# sta too (measured 1.1e-4 and 7.5e-5).  The float LQI's decisions differ from the double host's
# over a whole saturated stretch: measured 0.21 of the signal scale (the host run stays up);
# that tolerance only says the target runs the same saturated law, not that it tracks the host.
SATURATED_TOLERANCE = {("lqi", "double"): 1e-3, ("lqi", "float"): 0.3, ("ismc", "double"): 1e-3,
                       ("sta", "double"): 1e-3}
# Initial tilts the default (robust-surface, discrete LQI) designs hold while a motor sits at the
# limit for 0.2-0.3 s (measured: ismc 200, sta 306, lqi 136 saturated samples of 4000).
SATURATING_X0 = {"ismc": (0.0, 0.0, 0.45, 0.0, 0.0, 0.0), "sta": (0.0, 0.0, 0.4, 0.0, 0.0, 0.0),
                 "lqi": (0.0, 0.0, 0.35, 0.0, 0.0, 0.0)}


@pytest.mark.parametrize("name, precision", matrix(sorted(SATURATING_X0), offset=1))
def test_saturated_controller_runs_on_the_target_like_on_the_host(name, precision, tmp_path, design):
    from twip_codegen.control import build
    tools()
    scenario = dict(SCENARIO, x0=SATURATING_X0[name])
    ctrl = build(name, design, dt=1 / scenario["rate"])
    out = tmp_path / "fw"
    export(design.robot, ctrl, out, precision=precision, **scenario)
    rows = qemu_rows(out)
    res = twip.simulate(twip.Plant(design.robot, "physics"), ctrl, np.array(scenario["x0"]),
                        t_end=scenario["t_end"], dt=1 / scenario["rate"])
    assert not res.fell
    at_limit = np.abs(res.u) >= ctrl.law().u_max * (1 - 1e-12)
    assert at_limit.sum() > 100             # the limit (and the anti-windup) is active for > 0.1 s
    host = np.column_stack([res.t, res.x, res.u])[::10]
    assert rows.shape == host.shape
    scale = np.maximum(np.abs(host).max(axis=0), 1e-12)
    worst = (np.abs(rows - host).max(axis=0) / scale).max()
    print(f"{name} {precision} saturated: worst target-host error {worst:.2e} of the signal scale")
    assert worst <= SATURATED_TOLERANCE.get((name, precision), TOLERANCE[precision])
