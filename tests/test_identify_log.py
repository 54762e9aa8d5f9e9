"""The balancer log (issue #36): ``twip simulate --sensors ... --log-out`` writes it, the balancer fed
its rows gives its PWM, and a log the identification cannot use is refused in one line.

Two computations: the sensor-level simulation (``twip_rt_simulate_sensors``, the balancer inside the
compiled loop) and a replay of the log's rows through a separate compiled balancer
(:class:`twip_codegen.sim.sensors.Balancer`); the log's encoders against the simulated state.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.identify.holdout import replay_match
from twip_codegen.identify.log import LOG_COLUMNS, LogError, read_log, write_log
from twip_codegen.sim.sensors import SENSOR_PRESETS

ROOT = Path(__file__).resolve().parents[1]
NXT = SENSOR_PRESETS["nxt"]


def _run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "twip_codegen", *args], capture_output=True, text=True,
                          cwd=cwd, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}, timeout=600)


@pytest.fixture(scope="module")
def cli_log(tmp_path_factory):
    folder = tmp_path_factory.mktemp("log")
    path = folder / "run.csv"
    out = _run("simulate", "--robot", "nxtway-gs", "--controller", "nxtosek", "--sensors", "nxt", "--t-end", "3",
               "--v-ref", "0.15", "--yaw-rate-ref", "0.5", "--seed", "4", "--json", "--log-out", str(path))
    assert out.returncode == 0, out.stderr
    return path, out


def test_simulate_log_out_writes_the_header_and_a_row_per_call(cli_log):
    path, _ = cli_log
    lines = path.read_text().splitlines()
    assert lines[0] == ",".join(LOG_COLUMNS)
    log = read_log(path)
    assert log.n == 751 and abs(log.period - 0.004) < 1e-12
    assert np.all(log["battery_mv"] == 8000) and np.all(log["gyro_offset"] == 600)
    # cmd_forward 100 is K_THETADOT r m/s: 0.15 m/s on r = 0.04 m is 50 %
    np.testing.assert_allclose(log["cmd_forward"], 100 * 0.15 / (7.5 * 0.04), rtol=1e-9)


def test_the_balancer_fed_the_logged_readings_gives_the_logged_pwm(cli_log):
    path, _ = cli_log
    log = read_log(path)
    design = twip.Plant("nxtway-gs", "physics-linear")
    from twip_codegen.control.nxtosek import NxtOsek
    assert replay_match(log, design, NxtOsek(design, 0.004), NXT) == 1.0
    assert np.abs(log["pwm_l"]).max() > 5                      # the robot was driven


def test_the_logged_encoders_are_the_simulated_wheels(tmp_path):
    from twip_codegen.control.nxtosek import NxtOsek
    from twip_codegen.identify.log import log_from_run
    from twip_codegen.sim.sensors import simulate_sensors
    plant = twip.Plant("nxtway-gs")
    ctrl = NxtOsek(twip.Plant("nxtway-gs", "physics-linear"), 0.004)
    run = simulate_sensors(plant, ctrl, np.zeros(6), NXT, t_end=2.0, seed=1, v_ref=0.2)
    data = log_from_run(run, plant, plant, 1, 0.2, None)
    x = run.result.x
    wheel = (x[:, 0] / 0.04 - x[:, 2]) * 180 / np.pi             # deg of the motor relative to the body
    assert np.all(np.abs(data["count_l"] - wheel) <= 1.0 + 1e-6)   # floor of 1-degree counts
    rate = x[:, 3] * 180 / np.pi + 600
    assert np.abs(data["gyro"] - rate).max() < 6 * NXT.gyro_noise + 0.5


def _bad(tmp_path, name, edit):
    data = {c: np.zeros(200) for c in LOG_COLUMNS}
    data["t"] = np.arange(200) * 0.004
    data["gyro"] = 600 + 5 * np.sin(np.arange(200) / 7)
    data["gyro_offset"][:] = 600
    data["count_l"] = data["count_r"] = np.round(20 * np.sin(np.arange(200) / 20))
    data["battery_mv"][:] = 8000
    data["pwm_l"] = data["pwm_r"] = np.round(30 * np.sin(np.arange(200) / 10))
    edit(data)
    path = tmp_path / f"{name}.csv"
    write_log(path, data)
    return path


BAD = {
    "time": (lambda d: d["t"].__setitem__(50, d["t"][49]), "time is not increasing at row 52"),
    "gap": (lambda d: d["t"].__setitem__(slice(100, None), d["t"][100:] + 0.1), "a gap of"),
    "still": (lambda d: [d[k].__setitem__(slice(None), v) for k, v in
                         (("gyro", 600), ("count_l", 0), ("count_r", 0))], "no excitation"),
    "saturated": (lambda d: [d[k].__setitem__(slice(None), 100) for k in ("pwm_l", "pwm_r")], "saturated"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_log_is_refused_naming_the_problem(tmp_path, case):
    edit, words = BAD[case]
    path = _bad(tmp_path, case, edit)
    with pytest.raises(LogError, match=words):
        read_log(path)


def test_a_good_synthetic_log_passes_the_checks(tmp_path):
    assert read_log(_bad(tmp_path, "good", lambda d: None)).n == 200


def test_missing_columns_exit_2_in_one_line_naming_them(tmp_path):
    path = tmp_path / "short.csv"
    path.write_text("t,gyro,pwm_l\n" + "".join(f"{k * 0.004},600,0\n" for k in range(100)))
    out = _run("identify", "--log", str(path), "--out", str(tmp_path / "me.toml"))
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert "missing columns cmd_forward, cmd_turn, gyro_offset, count_l, count_r, battery_mv, pwm_r" in out.stderr
    assert not (tmp_path / "me.toml").exists()


@pytest.mark.parametrize("case", ["gap", "saturated"])
def test_the_cli_refuses_a_bad_log_with_status_2(tmp_path, case):
    path = _bad(tmp_path, case, BAD[case][0])
    out = _run("identify", "--log", str(path), "--out", str(tmp_path / "me.toml"))
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1 and BAD[case][1] in out.stderr
    assert "Traceback" not in out.stderr


def test_log_out_needs_sensors(tmp_path):
    out = _run("simulate", "--controller", "nxtosek", "--t-end", "1", "--log-out", str(tmp_path / "x.csv"))
    assert out.returncode == 2 and "--log-out" in out.stderr and not (tmp_path / "x.csv").exists()
