"""Sensor-level control: the sensor model against hand-computed readings, the compiled estimator
against its SymPy expressions and against the true state, the balancer's hostile inputs, the
closed loop of every controller, and the nxtOSEK drop-in (host library, Cortex-M4F build)."""

from __future__ import annotations

import ctypes
import math
import subprocess

import numpy as np
import pytest
import sympy as sp

import twip_codegen as twip
from twip_codegen.control import DesignOptions, build, controller_names
from twip_codegen.core.errors import InputError
from twip_codegen.sim import sensors as S

from .conftest import require_tool

DT = 0.004
X0 = [0.0, 0.1, 0.0, 0.0, 0.0, 0.0]
NXT = S.SENSOR_PRESETS["nxt"]


@pytest.fixture(scope="module")
def plant():
    return twip.Plant("nxtway-gs", "physics")


@pytest.fixture(scope="module")
def design():
    return twip.Plant("nxtway-gs", "physics-linear")


def controller(name, design):
    return build(name, design, DesignOptions(surface="robust", dt=DT))


# ---- the sensor model ----

def test_ctypes_mirrors_match_the_c_layout():
    assert S.layout(0) == [ctypes.sizeof(S.SensorModelStruct), S.SensorModelStruct.delay.offset,
                           S.SensorModelStruct.has_accel.offset]
    assert S.layout(1) == [ctypes.sizeof(S.SensorSimStruct), S.SensorSimStruct.gyro_bias.offset,
                           S.SensorSimStruct.pwm_out.offset, S.SensorSimStruct.periods.offset,
                           S.SensorSimStruct.periods_stride.offset]
    assert S.layout(2) == [ctypes.sizeof(S.BalanceConfig), S.BalanceConfig.dt.offset,
                           S.BalanceConfig.ref_gain.offset, S.BalanceConfig.turn_gain.offset]


def test_readings_against_hand_computed_quantisation(plant):
    # r = 0.04 m, D = 0.14 m: theta_L = (0.01 - 0.07 * 0.02) / 0.04 = 0.215, theta_R = 0.285 rad;
    # relative to the body (pitch 0.05): 0.165 and 0.235 rad = 9.4538 and 13.4645 deg -> floor 9, 13.
    # gyro: 57.29578 * 0.3 + 600.4 = 617.589 -> nearest 618.
    x = [0.01, 0.0, 0.05, 0.3, 0.02, 0.0]
    r = S.read_sensors(plant, NXT, x, bias=600.4)
    assert r["encoder"] == [9.0, 13.0]
    assert r["gyro"] == 618.0
    assert r["battery"] == 8000.0
    # backwards: -0.025 rad = -1.43 deg -> floor -2 (a quadrature counter's floor)
    assert S.read_sensors(plant, NXT, [-0.001, 0, 0, 0, 0, 0], 600.0)["encoder"] == [-2.0, -2.0]
    # a rate beyond the 10-bit range clamps at 1023 and 0
    assert S.read_sensors(plant, NXT, [0, 0, 0, 20.0, 0, 0], 600.0)["gyro"] == 1023.0
    assert S.read_sensors(plant, NXT, [0, 0, 0, -20.0, 0, 0], 600.0)["gyro"] == 0.0


def test_gyro_offset_drift_and_random_walk():
    model = S.SensorModel(gyro_noise=0.0, gyro_drift=0.2)
    t = np.arange(2501) * DT
    bias = S.gyro_bias(model, t, 1, np.random.default_rng(0))
    np.testing.assert_allclose(bias[0], 600.0 + 0.2 * t, rtol=0, atol=1e-12)
    walk = S.SensorModel(gyro_noise=0.0, gyro_walk=0.5)
    b = S.gyro_bias(walk, t, 4000, np.random.default_rng(1))
    var = np.var(b[:, -1] - 600.0)
    # a Wiener process: variance walk^2 T = 0.25 * 10 = 2.5 counts^2 (sampling error about 2 %)
    assert abs(var / (0.25 * t[-1]) - 1) < 0.1
    noisy = S.gyro_bias(S.SensorModel(gyro_noise=1.0), t, 200, np.random.default_rng(2))
    assert abs(np.std(noisy - 600.0) - 1.0) < 0.02


def test_sensor_tables_and_errors(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text("[sensors]\npreset = 'nxt'\ngyro_noise = 2.0\ndelay = 1\n")
    m = S.load_sensors(str(f))
    assert (m.gyro_noise, m.delay, m.encoder_counts) == (2.0, 1, 360.0)
    assert S.load_sensors("ideal") is None
    assert S.load_sensors("nxt", overrides=["gyro_offset_error=2"]).gyro_offset_error == 2.0
    f.write_text("[sensors]\ngyro_nosie = 2.0\n")
    with pytest.raises(InputError, match="unknown \\[sensors\\] key 'gyro_nosie'"):
        S.load_sensors(str(f))
    f.write_text("[sensors]\nbattery_voltage = -1\n")
    with pytest.raises(InputError, match="battery_voltage"):
        S.load_sensors(str(f))
    robot = tmp_path / "r.toml"
    preset = twip.presets()["nxtway-gs"].read_text()
    robot.write_text(preset + "\n[sensors]\nencoder_counts = 720\n")
    loaded = twip.load_robot(str(robot))
    assert loaded.parameters == twip.load_robot("nxtway-gs").parameters
    assert S.load_sensors("robot", loaded).encoder_counts == 720.0


# ---- the estimator ----

def _sympy_estimator(cfg):
    from derive.laws.estimator import estimator_start, estimator_step, estimator_symbols
    zs, ys, gs, dts = estimator_symbols()
    off = sp.Symbol("offset0")
    z_next, x_hat = estimator_step(zs, ys, gs, dts)
    step = sp.lambdify([zs, ys, gs, dts], [list(z_next), list(x_hat)], "math")
    start = sp.lambdify([ys, gs, off], list(estimator_start(ys, gs, off)), "math")
    g = [cfg.gyro_scale, cfg.encoder_scale, cfg.wheel_radius, cfg.track_width, cfg.speed_alpha,
         cfg.offset_wn, 0.0]
    return step, start, g


def test_compiled_estimator_equals_its_sympy_expressions(plant, design):
    """The balancer's x_hat (CasADi C via twip_balance.c) against derive/laws/estimator.py evaluated
    by SymPy on 200 random readings."""
    ctrl = controller("lqr", design)
    bal = S.Balancer(plant, ctrl, NXT)
    assert bal.init_status == 0
    step, start, g = _sympy_estimator(bal._cfg)
    rng = np.random.default_rng(3)
    enc = np.zeros(2)
    z = None
    worst = 0.0
    for _ in range(200):
        gyro = float(np.round(600 + rng.normal(0, 30)))
        enc = enc + np.round(rng.normal(0, 3, 2))
        y = [gyro, enc[0], enc[1], 0.0]
        status, pwm, volts, xh = bal.step(gyro, enc[0], enc[1], 8000.0)
        assert status == 0
        if z is None:
            z = start(y, g, bal._cfg.gyro_offset)
        z, ref = step(z, y, g, DT)
        worst = max(worst, float(np.max(np.abs(np.array(ref) - xh) / (1 + np.abs(ref)))))
    assert worst < 1e-12


def test_estimator_tracks_a_drifting_offset_with_the_stated_pitch_error(plant, design):
    """At rest with the offset a ramp c (counts/s), the type-2 tracker's pitch error settles at
    c / (w_b^2 K_g) rad; hand-computed for the NXTway-GS: w_b = 2 * 7.43672 / 50 = 0.297469 rad/s,
    0.2 / 0.088488 / 57.2958 = 0.039448 rad."""
    bal = S.Balancer(plant, controller("lqr", design), NXT)
    w_b = bal._cfg.offset_wn
    assert abs(w_b - 2 * 7.436724 / 50) < 1e-5
    for k in range(int(80 / DT)):
        t = k * DT
        _, _, _, xh = bal.step(600.0 + 0.2 * t, 0.0, 0.0, 8000.0)
    expected = 0.2 / w_b**2 / NXT.gyro_scale
    assert abs(expected - 0.039448) < 1e-5
    assert abs(xh[2] / expected - 1) < 0.02, (xh[2], expected)


def test_estimator_against_the_true_state_on_a_simulated_run(plant, design):
    """Bias and rms of the estimate along a sensor-level run of the robust SMC (nxt sensors: gyro
    noise 0.5 count, 1-degree encoders, 4 ms), from 1 s on.  Measured: pitch bias about 1e-4 rad,
    rms about 1.5e-3 rad; wheel speed rms about 0.02 m/s (the 1-degree steps differenced at 4 ms,
    filtered), lag 20 ms."""
    sr = S.simulate_sensors(plant, controller("smc", design), X0, NXT, t_end=10.0)
    assert not sr.result.fell
    e = sr.estimator_error(1.0)
    print("estimator error", e)
    assert abs(e["pitch"]["bias"]) < 2e-3 and e["pitch"]["rms"] < 5e-3
    assert abs(e["wheel_speed"]["bias"]) < 5e-3 and e["wheel_speed"]["rms"] < 0.04
    # the speed filter's lag: its time constant plus half a period of the difference,
    # tau_v + dt / 2 = 11.8 + 2 ms; the alignment of a noisy signal finds it within a factor 2
    tau = S.estimator_design(plant, NXT, DT).speed_tau
    assert DT <= e["wheel_speed"]["lag"] <= 2 * (tau + DT / 2)


# ---- the balancer's hostile inputs ----

def test_hostile_readings_give_a_status_and_zero_pwm(plant, design):
    bal = S.Balancer(plant, controller("smc", design), NXT)
    status, pwm, volts, _ = bal.step(610.0, 0.0, 0.0, 8000.0)
    assert status == 0 and pwm != [0, 0]
    cases = [((1023.0, 0.0, 0.0, 8000.0), 8), ((0.0, 0.0, 0.0, 8000.0), 8),
             ((600.0, 2.0**31 - 1, 0.0, 8000.0), 16),
             ((600.0, 0.0, 0.0, 0.0), 32), ((600.0, 0.0, 0.0, -5.0), 32),
             ((math.nan, 0.0, 0.0, 8000.0), 64), ((600.0, 0.0, math.inf, 8000.0), 64),
             ((600.0, 0.0, 0.0, math.nan), 64 | 32)]
    for args, bit in cases:
        status, pwm, volts, xh = bal.step(*args)
        assert status & bit, (args, status)
        assert pwm == [0, 0] and volts == [0.0, 0.0]
        assert np.all(np.isfinite(xh))
    # good readings again: control resumes from the kept state
    status, pwm, _, _ = bal.step(600.0, 0.0, 0.0, 8000.0)
    assert status == 0


def test_battery_compensation_and_quantisation_by_hand(plant, design):
    """nxtOSEK's algorithm at its first call with the gyro 10 counts above the offset: pitch rate
    10 / 57.2958 rad/s, everything else 0: volts = -K_F[3] * 0.174533 = 0.486730 V,
    PWM = 100 * 0.486730 / (0.001089 * 8000 - 0.625) = 6.0187 -> 6 (truncated), 6 % of 8.087 V."""
    bal = S.Balancer(plant, controller("nxtosek", design), NXT)
    status, pwm, volts, _ = bal.step(610.0, 0.0, 0.0, 8000.0)
    assert status == 0 and pwm == [6, 6]
    np.testing.assert_allclose(volts, [0.06 * 8.087] * 2, rtol=1e-12)
    # 4287 mV: full scale 0.001089 * 4287 - 0.625 = 4.043543 V, about half: 48.673 / 4.043543 = 12.04 -> 12
    bal = S.Balancer(plant, controller("nxtosek", design), NXT)
    _, pwm, volts, _ = bal.step(610.0, 0.0, 0.0, 4287.0)
    assert pwm == [12, 12]
    np.testing.assert_allclose(volts, [0.12 * 4.043543] * 2, rtol=1e-12)


# ---- the closed loop ----

def test_every_controller_that_stays_up_on_the_state_stays_up_on_nxt_sensors(plant, design):
    for name in controller_names():
        ctrl = controller(name, design)
        ideal = twip.simulate(plant, ctrl, X0, t_end=20.0, dt=DT)
        sr = S.simulate_sensors(plant, ctrl, X0, NXT, t_end=20.0)
        print(name, "ideal up", not ideal.fell, "sensors up", not sr.result.fell)
        if not ideal.fell:
            assert not sr.result.fell, name


@pytest.mark.parametrize("name", ["smc", "nxtosek"])
def test_offset_error_drift_and_noise(plant, design, name):
    """The issue's case: 2 counts offset error, 0.2 counts/s drift, 1 count noise, 20 s."""
    model = S.load_sensors("nxt", overrides=["gyro_offset_error=2", "gyro_drift=0.2", "gyro_noise=1"])
    for seed in (0, 1):
        sr = S.simulate_sensors(plant, controller(name, design), X0, model, t_end=20.0, seed=seed)
        assert not sr.result.fell and sr.result.status == 0
        assert np.max(np.abs(sr.result.x[:, 2])) < 0.3


def test_delay_is_whole_periods(plant, design):
    """With a delay of d periods the PWM computed at sample k reaches the plant at k + d: a run
    with the delay equals, over its first periods, a run whose volts are shifted."""
    ctrl = controller("nxtosek", design)
    quiet = S.SensorModel(gyro_noise=0.0)
    a = S.simulate_sensors(plant, ctrl, X0, quiet, t_end=0.4)
    b = S.simulate_sensors(plant, ctrl, X0, S.SensorModel(gyro_noise=0.0, delay=2), t_end=0.4)
    # the first two periods get 0 V with the delay: the same state as the uncontrolled robot
    free = S.simulate_sensors(plant, controller("none", design), X0, quiet, t_end=0.4)
    np.testing.assert_allclose(b.result.x[:3], free.result.x[:3], rtol=0, atol=1e-15)
    assert not np.allclose(a.result.x[:3], free.result.x[:3])


def test_simulate_cli_reports_the_estimator_error():
    from .test_cli import twip_cli
    out = twip_cli("simulate", "--sensors", "nxt", "--controller", "nxtosek", "--t-end", "2", "--json")
    import json
    d = json.loads(out.stdout)
    assert d["outcome"] == "up"
    e = d["sensors"]["estimator_error"]
    assert e["pitch"]["rms"] < 0.01 and e["wheel_speed"]["rms"] < 0.05
    assert d["sensors"]["model"]["name"] == "nxt" and len(d["sensors"]["pwm_samples"]) == 501


# ---- the nxtOSEK drop-in ----

@pytest.fixture(scope="module")
def dropin(tmp_path_factory, design):
    from twip_codegen.firmware.export_nxtosek import export_nxtosek
    out = tmp_path_factory.mktemp("nxt") / "bal"
    export_nxtosek(design.robot, controller("smc", design), out, NXT)
    return out


def test_dropin_holds_only_the_library(dropin):
    names = sorted(p.name for p in dropin.iterdir())
    assert names == sorted(["balancer.c", "balancer.h", "balancer_param.c", "balancer_log.c", "balancer_log.h",
                            "twip_f32.c", "twip_f32.h",
                            "twip_f32_cas.c", "twip_f32_cas.h", "twip_f32_balance.c", "twip_f32_balance.h",
                            "twip_f32_est_cas.c", "twip_f32_est_cas.h"])
    text = (dropin / "balancer.h").read_text()
    assert ("void balance_control(float args_cmd_forward, float args_cmd_turn, float args_gyro, "
            "float args_gyro_offset,") in text
    assert "void balance_init(void);" in text
    for p in dropin.glob("*.c"):
        body = p.read_text()
        assert "main(" not in body and "malloc" not in body and "SYS_" not in body


HARNESS = r"""
#include <math.h>
#include <stdio.h>
#include "balancer.h"
int main(void) {
    signed char l = 99, r = 99;
    int k;
    balance_init();
    for (k = 0; k < 50; ++k) balance_control(0, 0, 600 + (k % 3), 600, 0, 0, 8000, &l, &r);
    printf("ok %d %d %d\n", l, r, balance_status());
    balance_control(0, 0, 1023, 600, 0, 0, 8000, &l, &r); printf("sat %d %d %d\n", l, r, balance_status());
    balance_init();
    balance_control(0, 0, 600, 600, 0, 0, 8000, &l, &r);
    balance_control(0, 0, 600, 600, 2147483647.0f, 0, 8000, &l, &r); printf("wrap %d %d %d\n", l, r, balance_status());
    balance_init();
    balance_control(0, 0, 600, 600, 0, 0, 0, &l, &r); printf("battery %d %d %d\n", l, r, balance_status());
    balance_control(NAN, 0, 600, 600, 0, 0, 8000, &l, &r); printf("nan %d %d %d\n", l, r, balance_status());
    balance_control(0, INFINITY, 600, 600, 0, 0, 8000, &l, &r); printf("inf %d %d %d\n", l, r, balance_status());
    balance_init();
    for (k = 0; k < 25; ++k) balance_control(0, 100, 600, 600, 0, 0, 8000, &l, &r);
    printf("right %d %d %d\n", l, r, balance_status());
    return 0;
}
"""


def test_dropin_builds_on_the_host_and_survives_sanitizers(dropin, tmp_path):
    cc = require_tool("cc")
    subprocess.run([cc, "-shared", "-fPIC", *map(str, sorted(dropin.glob("*.c"))), "-lm", "-o",
                    str(tmp_path / "libbalancer.so")], check=True)
    (tmp_path / "main.c").write_text(HARNESS)
    exe = tmp_path / "hostile"
    subprocess.run([cc, "-std=c99", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
                    "-fsanitize=float-cast-overflow", "-I", str(dropin), str(tmp_path / "main.c"),
                    *map(str, sorted(dropin.glob("*.c"))), "-lm", "-o", str(exe)], check=True)
    out = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    rows = {line.split()[0]: [int(v) for v in line.split()[1:]] for line in out.stdout.splitlines()}
    assert rows["ok"][2] == 0
    # drop-in v2 (issue #32): a clipped gyro is used and flagged, an encoder jump absorbed and flagged
    assert rows["sat"][2] == 256 and rows["sat"][:2] != [0, 0]
    assert rows["wrap"][2] == 1024
    assert rows["battery"] == [0, 0, 32]
    assert rows["nan"] == [0, 0, 64] and rows["inf"] == [0, 0, 64]
    # cmd_turn +100 is a right turn (nxtOSEK's convention): the left wheel is driven harder
    assert rows["right"][0] > rows["right"][1] and rows["right"][2] == 0


def test_dropin_builds_for_the_cortex_m4f_calling_only_sinf_cosf_sqrtf(dropin):
    from twip_codegen.firmware.nxtosek_budget import ALLOWED_LIBC, ALLOWED_LIBM, budget_nxtosek
    for tool in ("arm-none-eabi-gcc", "arm-none-eabi-objdump", "arm-none-eabi-nm", "arm-none-eabi-size"):
        require_tool(tool)
    b = budget_nxtosek(dropin, targets=("m4f",), instructions=False)["m4f"]
    print("budget", b)
    assert b["only_allowed_calls"], b["undefined_symbols"]
    assert set(b["undefined_symbols"]) <= ALLOWED_LIBM | ALLOWED_LIBC
    assert b["code"]["text"] > 0 and b["stack"] > 0


REPLAY = r"""
#include <stdio.h>
#include "balancer.h"
static const float gyro[%(n)d] = {%(gyro)s};
static const float enc_l[%(n)d] = {%(enc_l)s};
static const float enc_r[%(n)d] = {%(enc_r)s};
#ifdef __arm__
extern void initialise_monitor_handles(void);   /* semihosting stdout (rdimon) */
#endif
int main(void) {
    signed char l = 0, r = 0;
    int k;
#ifdef __arm__
    initialise_monitor_handles();
#endif
    balance_init();
    for (k = 0; k < %(n)d; ++k) {
        balance_control(0.0f, 0.0f, gyro[k], 600.0f, enc_l[k], enc_r[k], 8000.0f, &l, &r);
        printf("%%d,%%d,%%d\n", l, r, balance_status());
    }
    return 0;
}
"""


def _run_both(source, dropin, tmp_path):
    """Build ``source`` with the drop-in for the host (cc) and the Cortex-M4F (QEMU mps2-an386);
    returns both outputs' rows."""
    from twip_codegen.firmware.export import ARM, TEMPLATES
    cc = require_tool("cc")
    for tool in ("arm-none-eabi-gcc", "qemu-system-arm"):
        require_tool(tool)
    (tmp_path / "main.c").write_text(source)
    sources = [str(tmp_path / "main.c"), *map(str, sorted(dropin.glob("*.c")))]
    flags = ["-O2", "-std=c99", "-ffp-contract=off", "-I", str(dropin)]
    subprocess.run([cc, *flags, *sources, "-lm", "-o", str(tmp_path / "host")], check=True)
    host = subprocess.run([str(tmp_path / "host")], capture_output=True, text=True, check=True).stdout
    elf = tmp_path / "app.elf"
    subprocess.run(["arm-none-eabi-gcc", *ARM, *flags, *sources, str(TEMPLATES / "startup.c"),
                    "--specs=rdimon.specs", "-nostartfiles", "-T", str(TEMPLATES / "mps2-an386.ld"),
                    "-Wl,--gc-sections", "-lm", "-o", str(elf)], check=True)
    run = subprocess.run(["qemu-system-arm", "-M", "mps2-an386", "-nographic", "-monitor", "none", "-serial", "none",
                          "-semihosting-config", "enable=on,target=native", "-kernel", str(elf)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr

    def rows(text):
        return np.array([[float(v) for v in line.split(",")] for line in text.strip().splitlines()])
    return rows(host), rows(run.stdout)


def test_dropin_under_qemu_matches_the_host_sensor_level_loop(dropin, design, plant, tmp_path):
    """The readings of the host's sensor-level closed loop (twip_rt_simulate_sensors, double, the
    nxt sensors without noise, robust SMC, 4 s) replayed through balance_control, on the host and
    on the emulated Cortex-M4F: the PWM the drop-in gives equals the host runtime's at every
    period, up to 1 % where the float and double estimates round differently.

    (A closed loop of the float drop-in against a plant is not compared sample by sample: with
    whole-count sensors one count read differently, from a last-bit difference of sinf, sends two
    runs of a chattering sliding-mode loop apart; measured 0.4 of the signal scale after 4 s
    between host and QEMU, both staying up.)"""
    model = S.SensorModel(gyro_noise=0.0)
    sr = S.simulate_sensors(plant, controller("smc", design), X0, model, t_end=4.0)
    assert not sr.result.fell
    readings = [S.read_sensors(plant, model, x, 600.0) for x in sr.result.x]
    n = len(readings)
    fmt = lambda v: ", ".join(f"{float(a):.1f}f" for a in v)  # noqa: E731
    source = REPLAY % dict(n=n, gyro=fmt([r["gyro"] for r in readings]),
                           enc_l=fmt([r["encoder"][0] for r in readings]),
                           enc_r=fmt([r["encoder"][1] for r in readings]))
    host, target = _run_both(source, dropin, tmp_path)
    assert host.shape == target.shape == (n, 3)
    np.testing.assert_array_equal(target, host)                 # the same float C, two machines
    diff = np.abs(host[:, :2] - sr.pwm)
    share = float(np.mean(diff > 0))
    print(f"drop-in vs the double runtime: {share:.2%} of PWM values differ, by at most {diff.max():.0f} %")
    assert np.all(host[:, 2] == 0)
    assert diff.max() <= 1 and share < 0.02


def test_complementary_correction_towards_the_accelerometer(plant, design):
    """At rest with the gyro at its offset (the tracker sees no error), an accelerometer pitch
    stepping from 0 to 0.1 rad pulls the estimate as psi_n = 0.1 (1 - (1 - dt k_a)^n), with
    k_a = w_c / 20 = 2 * 7.43672 / 20 = 0.743672 1/s; without an accelerometer it is not read."""
    model = S.SensorModel(accelerometer=True, accel_noise=0.0)
    bal = S.Balancer(plant, controller("lqr", design), model)
    k_a = bal._cfg.accel_gain
    assert abs(k_a - 2 * 7.436724 / 20) < 1e-5
    bal.step(600.0, 0.0, 0.0, 8000.0, accel_pitch=0.0)
    for _ in range(500):
        _, _, _, xh = bal.step(600.0, 0.0, 0.0, 8000.0, accel_pitch=0.1)
    assert abs(xh[2] - 0.1 * (1 - (1 - DT * k_a) ** 500)) < 1e-12
    plain = S.Balancer(plant, controller("lqr", design), NXT)
    for _ in range(10):
        _, _, _, xh = plain.step(600.0, 0.0, 0.0, 8000.0, accel_pitch=0.1)
    assert xh[2] == 0.0
    # in the loop: up, and the accelerometer keeps the pitch estimate unbiased under an offset error
    hard = dict(gyro_offset_error=3.0, gyro_noise=0.5)
    without = S.simulate_sensors(plant, controller("smc", design), X0, S.SensorModel(**hard), t_end=10.0)
    with_acc = S.simulate_sensors(plant, controller("smc", design), X0,
                                  S.SensorModel(**hard, accelerometer=True, accel_noise=0.01), t_end=10.0)
    assert not with_acc.result.fell and not without.result.fell
    e0, e1 = without.estimator_error(1.0)["pitch"], with_acc.estimator_error(1.0)["pitch"]
    print("pitch error without / with the accelerometer", e0, e1)
    assert e1["rms"] < e0["rms"]


@pytest.mark.parametrize("args, words", [
    (["simulate", "--sensors", "nope"], ["--sensors", "nope"]),
    (["simulate", "--sensors", "nxt", "--sensor", "foo=1"], ["unknown [sensors] key 'foo'"]),
    (["simulate", "--sensor", "gyro_noise=1"], ["--sensor", "ideal"]),
    (["simulate", "--sensors", "nxt", "--sensor", "delay=1.5"], ["delay", "whole"]),
    (["robustness", "--sensors", "nxt", "--noise", "0,0,0.01,0,0,0", "--samples", "1"], ["--noise"]),
    (["export", "--api", "nxtosek", "--precision", "double", "--out", "x"], ["float"]),
])
def test_sensor_options_refuse_bad_input_in_one_line(args, words, tmp_path, monkeypatch):
    from .test_cli import assert_usage_error
    monkeypatch.chdir(tmp_path)
    assert_usage_error([*args, "--t-end", "0.1"] if args[0] == "simulate" else args, words)
    assert not (tmp_path / "x").exists()


def test_robustness_at_the_sensor_level_tells_a_fall_from_a_divergence(tmp_path):
    # Before: every `twip robustness --sensors nxt` run stopped with a TypeError (the sensor-level
    # batch gave no per-trajectory integration_unstable flags for the diverged column).
    import json

    from .test_cli import twip_cli
    out = twip_cli("robustness", "--sensors", "nxt", "--samples", "3", "--spread", "0.2", "--seed", "11",
                   "--t-end", "2", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["sensors"]["sampled_uniform"]["gyro_offset_error"] == [-2.0, 2.0]
    for sample in data["samples"]:
        assert set(sample["sensor_errors"]) >= {"gyro_offset_error", "gyro_drift", "gyro_noise"}
        assert sample["nxtosek"]["diverged"] is False and sample["uncontrolled"]["fell"] is True
