"""``twip identify`` on logs of random physically consistent robots that are not the preset (issue #36).

Each robot (:func:`twip_codegen.identify.sampler.perturbed_robot`: another body, tyres, motor, its
inertias by the preset's shape rules) balances under nxtOSEK's published balancer built for the
NXTway-GS preset, as an owner's robot does; its 16 s log (command steps forward and turning, the
``nxt`` sensors' quantisation and noise) is identified from the preset.  Checked against the truth
the log came from, an independent computation: the open-loop unstable pole, the linear model's
entries the readings determine, and the closed-loop fit on a held-out log against the preset's.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("casadi")

import twip_codegen as twip  # noqa: E402
from twip_codegen.control.nxtosek import NxtOsek  # noqa: E402
from twip_codegen.identify import identify, read_log  # noqa: E402
from twip_codegen.identify.log import log_from_run, write_log  # noqa: E402
from twip_codegen.identify.sampler import perturbed_robot, unstable_pole  # noqa: E402
from twip_codegen.sim.sensors import SENSOR_PRESETS, simulate_sensors  # noqa: E402

pytestmark = pytest.mark.xdist_group("identify")     # one fit at a time: each takes both cores' share

ROOT = Path(__file__).resolve().parents[1]
NXT = SENSOR_PRESETS["nxt"]
POLE_RTOL = 0.03          # the goal: the unstable pole within 3 %
ENTRY_RTOL = 0.05         # the determined entries of A and B
NRMSE_RATIO = 0.5         # held-out tilt NRMSE at most half the preset's
MIN_POLE_CHANGE = 0.08    # robots whose pole is at least 8 % from the preset's (the preset's error)


def _log(robot, path, seed, t_end, step):
    """A log of ``robot`` under nxtOSEK's gains for the preset: speed and turn steps every ``step`` s."""
    design = twip.Plant("nxtway-gs", "physics-linear")
    plant = twip.Plant(robot)
    t = np.arange(round(t_end / 0.004) + 1) * 0.004
    rng = np.random.default_rng(seed)
    v, w = np.zeros_like(t), np.zeros_like(t)
    for edge in np.arange(1.0, t_end, step):
        v[t >= edge], w[t >= edge] = rng.uniform(-0.25, 0.25), rng.uniform(-1.5, 1.5)
    run = simulate_sensors(plant, NxtOsek(design, 0.004), np.zeros(6), NXT, t_end=t_end, seed=seed, v_ref=v,
                           yaw_rate_ref=w)
    assert not run.result.fell
    write_log(path, log_from_run(run, plant, design, seed, v, w))
    return path


def _determined(robot) -> np.ndarray:
    """What gyro and encoders determine: the forward/pitch block of A and B (Xr = r x wheel angle, r
    fixed by gravity's torque against the wheels' coupling), the yaw damping, the yaw input gain in
    encoder units (delta D / r: the yaw angle itself needs the track width)."""
    A, B = twip.Plant(robot, "physics-linear").linearize()
    p = robot.parameters
    return np.array([A[1, 1], A[1, 2], A[1, 3], A[3, 1], A[3, 2], A[3, 3], B[1, 0], B[3, 0], A[5, 5],
                     B[5, 0] * p["track_width"] / p["wheel_radius"]])


@pytest.fixture(scope="module", params=[11, 12])
def case(request, tmp_path_factory):
    folder = tmp_path_factory.mktemp(f"identify{request.param}")
    robot = perturbed_robot("nxtway-gs", request.param, min_pole_change=MIN_POLE_CHANGE, name=f"owner{request.param}")
    return robot, _log(robot, folder / "run.csv", request.param, 16.0, 1.0), \
        _log(robot, folder / "holdout.csv", 1000 + request.param, 10.0, 1.5), folder


def test_the_pole_and_the_determined_entries_are_the_true_robots(case):
    robot, log, holdout, _ = case
    base = twip.load_robot("nxtway-gs")
    assert abs(unstable_pole(base) / unstable_pole(robot) - 1) >= MIN_POLE_CHANGE
    result = identify(base, [read_log(log)], NXT, holdout=[read_log(holdout)])
    assert result.status == "Solve_Succeeded" and result.replay == [1.0]
    assert abs(unstable_pole(result.robot) / unstable_pole(robot) - 1) < POLE_RTOL
    np.testing.assert_allclose(_determined(result.robot), _determined(robot), rtol=ENTRY_RTOL)
    # the quantisation and noise the fit assumed are what it left: gyro 0.5 rms + 1/12, counts 1/12
    assert 0.8 < result.residual_rms["gyro"] / np.sqrt(NXT.gyro_noise**2 + 1 / 12) < 1.2
    assert 0.8 < result.residual_rms["count"] / np.sqrt(1 / 12) < 1.2
    fit = result.holdout[0]["nrmse"]
    assert fit["identified"]["tilt"] <= NRMSE_RATIO * fit["base"]["tilt"], fit
    assert set(result.free) | set(result.fixed) == set(result.factors) | set(result.fixed)
    assert len(result.free) < 9 and result.null_directions       # some parameters cannot be separated


def test_the_cli_writes_a_robot_the_toolkit_takes_and_its_box(case):
    from twip_codegen.control.design_box import parameter_box
    from twip_codegen.control.distributions import load_distributions
    robot, log, holdout, folder = case
    out = folder / "mine.toml"
    proc = subprocess.run([sys.executable, "-m", "twip_codegen", "identify", "--log", str(log), "--measured",
                           "track_width", "--out", str(out), "--json"], capture_output=True, text=True,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}, timeout=900)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert "track_width" not in summary["estimates"] and "track_width" in summary["fixed_at_base"]
    mine = twip.load_robot(out)
    assert abs(unstable_pole(mine) / unstable_pole(robot) - 1) < POLE_RTOL
    assert mine.parameters["track_width"] == twip.load_robot("nxtway-gs").parameters["track_width"]
    text = out.read_text()
    assert str(log) in text and "relative std" in text
    box = parameter_box(mine, 0.2, load_distributions(folder / "mine.uncertainty.toml"))
    for key, estimate in summary["estimates"].items():
        assert box[key] == pytest.approx(3 * max(estimate["relative_std"], 0.005), rel=1e-5)
    assert box["body_pitch_inertia"] == 0.2 or "body_pitch_inertia" in summary["estimates"]
