"""Robot files: presets, validation messages that name key, value, unit and range."""

from __future__ import annotations

import math

import pytest

import twip_codegen as twip
from twip_codegen.model.robot import PRESET_DIR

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


# -- the 3-D model's inertias: robot-table keys with ranges and a default rule -------------------

ROLL, WHEEL_DIAMETRAL = "body_roll_inertia", "wheel_diametral_inertia"


def without(text: str, *keys: str) -> str:
    return "\n".join(line for line in text.splitlines() if not line.startswith(keys))


def test_preset_3d_inertias_are_the_box_and_disc_of_its_documented_dimensions():
    # Yamamoto's NXTway-GS: body height 0.144 m, width 0.14 m, mass 0.6 kg; Jw = Mw r^2 / 2.
    p = twip.load_robot("nxtway-gs").parameters
    assert math.isclose(p[ROLL], 0.6 * (0.144**2 + 0.14**2) / 12, rel_tol=1e-12)
    assert math.isclose(p[WHEEL_DIAMETRAL], 0.03 * 0.04**2 / 4, rel_tol=1e-12)
    assert twip.load_robot("nxtway-gs").from_rule == ()


def test_omitted_3d_inertias_follow_the_default_rule_and_say_so(tmp_path):
    text = without(NXT, ROLL, WHEEL_DIAMETRAL).replace("body_mass = 0.6", "body_mass = 0.9")
    robot = twip.load_robot(write(tmp_path, text))
    p = robot.parameters
    # The rule written out here by hand: a box of height 2 l and width D; a thin disc.
    assert math.isclose(p[ROLL], 0.9 * ((2 * 0.072) ** 2 + 0.14**2) / 12, rel_tol=1e-12)
    assert math.isclose(p[WHEEL_DIAMETRAL], 0.000024 / 2, rel_tol=1e-12)
    assert robot.from_rule == (ROLL, WHEEL_DIAMETRAL)
    note = robot.rule_note()
    assert ROLL in note and WHEEL_DIAMETRAL in note and "kg m^2" in note and "default rule" in note
    # Given ones are kept; the planar parameters are unchanged by the new keys.
    given = twip.load_robot(write(tmp_path, without(NXT, WHEEL_DIAMETRAL)))
    assert given.parameters[ROLL] == 0.0020168 and given.from_rule == (WHEEL_DIAMETRAL,)
    assert list(given.parameters)[-2:] == [ROLL, WHEEL_DIAMETRAL] and len(given.vector()) == 18


def test_the_runtime_rule_is_the_derivations_rule():
    # One source: derive/symbols.py writes the rule into the manifest; derive.parameters3d evaluates
    # the SymPy expression, the runtime the manifest's monomials.
    from derive import parameters3d
    from twip_codegen.model.generated import parameter_specs
    from twip_codegen.model.robot import rule_value
    base = {k: v for k, v in twip.load_robot("nxtway-gs").parameters.items()
            if k not in (ROLL, WHEEL_DIAMETRAL)}
    specs = {s["key"]: s for s in parameter_specs()}
    for scale in (0.5, 1.0, 3.0):
        values = {k: v * scale for k, v in base.items()}
        expected = parameters3d.default_inertias(values)
        for key in (ROLL, WHEEL_DIAMETRAL):
            assert math.isclose(rule_value(specs[key], values), expected[key], rel_tol=1e-14)


@pytest.mark.parametrize("key, value, words", [
    (ROLL, "0.0", ["body_roll_inertia = 0", "kg m^2", "> 0", "1e-10 to 10000 kg m^2"]),
    (ROLL, "2e4", ["body_roll_inertia = 20000 kg m^2", "outside", "1e-10 to 10000 kg m^2"]),
    (WHEEL_DIAMETRAL, "-1e-5", ["wheel_diametral_inertia = -1e-05 kg m^2", "> 0", "allowed"]),
    (WHEEL_DIAMETRAL, "true", ["wheel_diametral_inertia = True", "not a number"]),
])
def test_bad_3d_inertia_is_one_line_naming_key_value_unit_and_range(tmp_path, capsys, key, value, words):
    from twip_codegen.cli import main
    path = write(tmp_path, without(NXT, key) + f"\n{key} = {value}\n")
    assert main(["linearize", "--robot", str(path)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    for word in words:
        assert word in err, err


def test_a_default_rule_outside_the_range_is_refused_with_what_to_do(tmp_path):
    # A tiny wheel inertia is allowed (1e-12), but half of it is below the diametral range.
    text = without(NXT, WHEEL_DIAMETRAL).replace("wheel_inertia = 0.000024", "wheel_inertia = 1.5e-12")
    with pytest.raises(twip.RobotError, match=r"wheel_diametral_inertia is missing and its default rule "
                                              r"\(a thin disc.*\) gives 7.5e-13 kg m\^2.*give "
                                              r"wheel_diametral_inertia"):
        twip.load_robot(write(tmp_path, text))


def test_load_robot_takes_a_robot_as_it_is():
    # every request's `robot` may be a preset name, a file or a Robot (twip_codegen/*/requests.py)
    robot = twip.load_robot("nxtway-gs")
    assert twip.load_robot(robot) is robot
