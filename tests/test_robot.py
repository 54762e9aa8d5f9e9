"""Robot files: presets, validation messages that name key, value, unit and range."""

from __future__ import annotations

import math

import pytest

import twip_codegen as twip
from twip_codegen.robot import PRESET_DIR

NXT = (PRESET_DIR / "nxtway-gs.toml").read_text()


def write(tmp_path, text):
    path = tmp_path / "robot.toml"
    path.write_text(text)
    return path


def test_preset_loads_with_documented_values():
    robot = twip.load_robot("nxtway-gs")
    assert robot.voltage_limit == 8.0
    p = robot.parameters
    assert p["body_mass"] == 0.6 and p["wheel_radius"] == 0.04 and p["gear_ratio"] == 1.0
    assert math.isclose(p["body_pitch_inertia"], 0.6 * 0.072**2 / 3, rel_tol=1e-9)
    assert math.isclose(p["wheel_inertia"], 0.03 * 0.04**2 / 2, rel_tol=1e-9)
    assert math.isclose(p["body_yaw_inertia"], 0.6 * (0.14**2 + 0.04**2) / 12, rel_tol=1e-9)
    assert "nxtway-gs" in twip.presets()


def test_defaults_fill_optional_keys(tmp_path):
    text = "\n".join(line for line in NXT.splitlines()
                     if not line.startswith(("gear_ratio", "rotor_inertia", "motor_friction",
                                             "floor_friction", "voltage_limit")))
    robot = twip.load_robot(write(tmp_path, text))
    assert robot.parameters["gear_ratio"] == 1.0 and robot.parameters["rotor_inertia"] == 0.0
    assert robot.voltage_limit == math.inf


@pytest.mark.parametrize("change, words", [
    (("body_mass = 0.6", "body_mass = -0.6"), ["body_mass", "-0.6", "kg", "> 0"]),
    (("wheel_radius = 0.04", "wheel_radius = 0.0"), ["wheel_radius", "m", "> 0"]),
    (("armature_resistance = 6.69", "armature_resistance = nan"), ["armature_resistance", "not finite"]),
    (("motor_friction = 0.0022", "motor_friction = -1e-3"), ["motor_friction", "N m s/rad", ">= 0"]),
    (("rotor_inertia = 1e-5", "rotor_inertia = 0.0"), None),
    (("torque_constant = 0.317", "torque_constnt = 0.317"), ["torque_constnt", "typo"]),
    (("back_emf_constant = 0.468", "# (removed)"), ["missing", "back_emf_constant", "V s/rad"]),
    (("gravity = 9.81", 'gravity = "9.81"'), ["gravity", "not a number", "m/s^2"]),
    (("voltage_limit = 8.0", "voltage_limit = -8.0"), ["voltage_limit", "V", "> 0"]),
])
def test_validation_messages(tmp_path, change, words):
    old, new = change
    assert old in NXT
    path = write(tmp_path, NXT.replace(old, new, 1))
    if words is None:
        twip.load_robot(path)
        return
    with pytest.raises(twip.RobotError) as err:
        twip.load_robot(path)
    for word in words:
        assert word in str(err.value)


def test_not_toml_and_unknown_preset(tmp_path):
    with pytest.raises(twip.RobotError, match="not a valid TOML"):
        twip.load_robot(write(tmp_path, "this is = = not toml"))
    with pytest.raises(twip.RobotError, match="neither a preset"):
        twip.load_robot("no-such-robot")


def test_scaled_robot_is_validated():
    robot = twip.load_robot("nxtway-gs")
    assert robot.scaled({"body_mass": 2.0}).parameters["body_mass"] == 1.2
    with pytest.raises(twip.RobotError, match="unknown parameter"):
        robot.scaled({"mass": 2.0})
    with pytest.raises(twip.RobotError, match="body_mass"):
        robot.scaled({"body_mass": -1.0})
