"""Disturbance margins at the sensor level (``twip margins --sensors``): the bisection's margin
against separate single-trajectory sensor-level runs built by hand (0.97x the margin holds, 1.03x
falls), the shared noise draw of a margin's candidates, and the options' checks."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.cli import main
from twip_codegen.control import DesignOptions, build
from twip_codegen.core.defaults import MARGIN_SETTINGS
from twip_codegen.core.errors import InputError
from twip_codegen.sim import sensors as S
from twip_codegen.studies.margins import held, margins

DT = 0.004
SEED = 11
#: noisier and drifting sensors, so that the seed's draw matters
SENSORS = replace(S.SENSOR_PRESETS["nxt"], gyro_noise=1.0, gyro_drift=0.2, gyro_offset_error=1.0)
KEYS = ("step_offset_V", "push_N", "tilt0_rad")


@pytest.fixture(scope="module")
def design():
    return twip.Plant("nxtway-gs", "physics-linear")


@pytest.fixture(scope="module")
def plant():
    return twip.Plant("nxtway-gs", "physics")


@pytest.fixture(scope="module", params=["smc", "nxtosek"])
def found(request, design):
    ctrl = build(request.param, design, DesignOptions(surface="robust", dt=DT))
    data = margins("nxtway-gs", request.param, dt=DT, ctrl=ctrl, sensors=SENSORS, seed=SEED, keys=KEYS)
    return ctrl, data


def _single_run(plant, ctrl, key, value):
    """One sensor-level run of ``value`` of margin ``key``, its disturbance built here (not by
    margins._inputs); True when the robot stays up."""
    s = MARGIN_SETTINGS
    n = int(round(s["t_end"] / DT))
    tk = np.arange(n) * DT
    x0, offset, push = np.zeros(6), None, None
    if key == "step_offset_V":
        offset = np.where((tk >= s["start"] - 1e-12)[:, None], value, 0.0) * np.ones((n, 2))
    elif key == "push_N":
        push = np.zeros((n, 3))
        push[(tk >= s["start"]) & (tk < s["start"] + s["push_duration"]), 2] = value
    else:
        x0[2] = value
    sr = S.simulate_sensors(plant, ctrl, x0, SENSORS, t_end=n * DT, substeps=math.ceil(DT / 1e-3 - 1e-9),
                            disturbance=push, input_offset=offset, seed=SEED)
    return not sr.result.fell and bool(np.all(np.isfinite(sr.result.x[-1])))


@pytest.mark.parametrize("key", KEYS)
def test_margin_holds_below_and_falls_above(found, plant, key):
    ctrl, data = found
    m = data["margins"][key]
    lo, hi = data["brackets"][key]
    assert m > 0 and hi is not None and lo == m
    assert hi - lo <= MARGIN_SETTINGS["tolerance"] * hi
    assert _single_run(plant, ctrl, key, 0.97 * m)
    assert not _single_run(plant, ctrl, key, 1.03 * m)


def test_candidates_share_one_noise_draw(found, plant):
    """Each candidate of a batch is the run a single trajectory with the same seed gives."""
    ctrl, _ = found
    x0 = np.zeros((3, 6))
    x0[:, 2] = [0.01, 0.05, 0.1]
    batch = S.simulate_sensors(plant, ctrl, x0, SENSORS, t_end=1.0, seed=SEED, same_noise=True)
    for i in range(3):
        one = S.simulate_sensors(plant, ctrl, x0[i], SENSORS, t_end=1.0, seed=SEED)
        np.testing.assert_allclose(batch.result.x[i], one.result.x, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(batch.pwm[i], one.pwm)
    # without same_noise each trajectory draws its own noise
    apart = S.simulate_sensors(plant, ctrl, np.zeros((2, 6)), SENSORS, t_end=1.0, seed=SEED)
    assert not np.array_equal(apart.pwm[0], apart.pwm[1])


def test_sensor_level_differs_from_full_state(found, design):
    """The sensors cost margin: the full-state search at the same period gives another number."""
    ctrl, data = found
    full = held(twip.Plant("nxtway-gs", "physics"), ctrl, "tilt0_rad", [data["margins"]["tilt0_rad"] * 1.03], DT)
    assert full[0]     # the full state still holds what the sensor level drops


def test_period_must_match_the_sensors():
    with pytest.raises(InputError, match="period"):
        margins("nxtway-gs", "lqr", dt=0.001, sensors=SENSORS, keys=("tilt0_rad",))


def test_cli_margins_sensors(capsys):
    assert main(["margins", "--controller", "lqr", "--sensors", "nxt", "--sensor", "gyro_noise=1",
                 "--seed", "3", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["sensors"]["gyro_noise"] == 1.0 and data["seed"] == 3 and data["rate_hz"] == pytest.approx(250)
    assert set(data["margins"]) == {"step_offset_V", "pulse_50ms_V", "pulse_100ms_V", "push_N", "tilt0_rad",
                                    "speed0_mps"}
    assert main(["margins", "--controller", "lqr", "--sensors", "nxt", "--rate", "1000"]) == 2
    assert "period" in capsys.readouterr().err


def test_report_sensor_level_margins(design):
    """The report's sensor-level margins are :func:`margins`'s, for every row, and its sentence
    names the row that wins the most margins counted here (among the certified rows: a law that
    is not certified for the loop that runs wins nothing)."""
    from twip_codegen.control import comparison_rows
    from twip_codegen.model.robot import load_robot
    from twip_codegen.studies.margins import MARGINS
    from twip_codegen.studies.sensor_run import sensor_level_report
    data, md = sensor_level_report(load_robot("nxtway-gs"), [0.0, 0.1, 0, 0, 0, 0], 2.0)
    assert set(data["margins"]) == set(comparison_rows()) and "nxtosek" in data["margins"]
    nxt = S.SENSOR_PRESETS["nxt"]
    ctrl = build("nxtosek", design, DesignOptions(dt=nxt.period))
    direct = margins("nxtway-gs", "nxtosek", dt=nxt.period, ctrl=ctrl, sensors=nxt, seed=0)
    back = margins("nxtway-gs", "nxtosek", dt=nxt.period, ctrl=ctrl, sensors=nxt, seed=0, sign=-1)
    assert data["margins"]["nxtosek"]["margins_forward"] == direct["margins"]
    assert data["margins"]["nxtosek"]["margins_backward"] == back["margins"]
    # each margin the smaller of both directions (issue 33)
    assert data["margins"]["nxtosek"]["margins"] == {k: min(direct["margins"][k], back["margins"][k])
                                                     for k in MARGINS}
    certified = {row for row, c in data["certificates"].items() if c["certified"]}
    assert {"smc-robust", "lqr", "lqi", "smc-linear", "ismc", "sta"} <= certified
    assert "uncontrolled" not in certified and "smc-paper" not in certified
    rows = {row: m for row, m in data["margins"].items() if row in certified}
    wins = {row: sum(m["margins"][k] > 0 and m["margins"][k] >= 0.99 * max(o["margins"][k] for o in rows.values())
                     for k in MARGINS) for row, m in rows.items()}
    top = max(wins.values())
    assert top > 0 and sorted(data["holds_most"]) == sorted(r for r, w in wins.items() if w == top)
    text = "\n".join(md)
    assert f"At the sensor level {data['holds_most'][0]}" in text
    for row, m in data["margins"].items():
        assert f"| {row} | {m['margins']['step_offset_V']:.4g} |" in text
