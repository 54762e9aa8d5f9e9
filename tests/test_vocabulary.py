"""One vocabulary across the commands: the rate as ``--rate`` in Hz everywhere (``--dt`` a hidden
alias for one release, with a one-line notice), the report's row names wherever a controller is
named, the same ``--model`` choices, help text for every option, errors that say the fix, and a
robot out of range for its motors refused by name; the terminal summary rounded with units."""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import re

import pytest

from twip_codegen import cli
from twip_codegen.cli.output import quantity, value_lines
from twip_codegen.core import checks
from twip_codegen.core.defaults import NEVER
from twip_codegen.model.plant import MODELS, NONLINEAR
from twip_codegen.model.robot_keys import template_text


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = cli.main(argv)
        except SystemExit as done:              # argparse's usage errors (one line, status 2)
            status = done.code
    return status, out.getvalue(), err.getvalue()


def _commands():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def test_every_option_has_help_and_the_rate_is_in_hz_everywhere():
    for name, command in _commands().items():
        for action in command._actions:
            if action.option_strings == ["--dt"]:
                assert action.help == argparse.SUPPRESS, name          # hidden: the old spelling
                continue
            if "-h" in action.option_strings:
                continue
            assert action.help and len(action.help) > 3, (name, action.option_strings)
        text = command.format_help()
        assert "--dt" not in text, name
        if name in ("simulate", "report", "margins", "export", "design", "robustness"):
            assert "--rate RATE" in text and "Hz" in text, name
        # no default said twice: a help text that states its default gets no "(default: X)" added
        formatter = command._get_formatter()
        for action in command._actions:
            if action.help and "default" in action.help:
                assert formatter._get_help_string(action) == action.help, (name, action.option_strings)


def test_every_command_with_a_model_lists_what_it_accepts_in_the_same_names():
    seen = {}
    for name, command in _commands().items():
        for action in command._actions:
            if "--model" in action.option_strings:
                seen[name] = tuple(action.choices)
    # the same names in the same order everywhere; a command that runs a nonlinear plant lists those alone
    assert seen == {"linearize": MODELS, "simulate": MODELS, "report": NONLINEAR, "export": NONLINEAR,
                    "robustness": NONLINEAR}
    for name in ("report", "export", "robustness"):
        status, _, err = _run([name, "--model", "paper", "--out", "nowhere"])
        assert status == 2 and len(err.strip().splitlines()) == 1 and "'physics', 'physics-3d'" in err, err


def test_an_option_a_command_does_not_take_names_that_commands_help():
    status, _, err = _run(["design", "--model", "physics"])
    assert status == 2 and err.strip() == ("twip design: error: unrecognized arguments: --model physics "
                                           "(see twip design --help)"), err


def test_dt_is_a_deprecated_alias_of_rate_with_a_one_line_notice():
    argv = ["simulate", "--controller", "lqr", "--t-end", "0.02", "--json"]
    new = _run(argv + ["--rate", "500"])
    old = _run(argv + ["--dt", "0.002"])
    assert new[0] == old[0] == 0 and new[2] == ""
    assert json.loads(new[1]) == json.loads(old[1])
    notice = old[2].strip().splitlines()
    assert len(notice) == 1 and "--dt is deprecated" in notice[0] and "--rate 500" in notice[0]
    status, _, err = _run(argv + ["--rate", "500", "--dt", "0.002"])
    assert status == 2 and "give --rate alone" in err
    for other in (["--t-end", "1x"], ["--robot", "nosuch"]):        # another error: that line alone
        status, _, err = _run(argv + ["--dt", "0.002"] + other)
        assert status == 2 and len(err.strip().splitlines()) == 1 and "deprecated" not in err, err


def test_a_row_name_is_its_controller_and_surface():
    base = ["simulate", "--t-end", "0.05", "--json"]
    status, by_row, _ = _run(base + ["--controller", "smc-designed"])
    status2, by_options, _ = _run(base + ["--controller", "smc", "--surface", "designed"])
    assert status == status2 == 0 and json.loads(by_row)["x"] == json.loads(by_options)["x"]
    assert json.loads(by_row)["x"] != json.loads(_run(base + ["--controller", "smc-paper"])[1])["x"]


@pytest.mark.parametrize("argv, words", [
    (["simulate", "--t-end", "10s"], ["'10s': write 10; the unit is s"]),
    (["simulate", "--rate", "1kHz"], ["write the number alone, in Hz"]),
    (["simulate", "--v-ref", "0.3m/s", "--t-end", "1"], ["write 0.3; the unit is m/s"]),
    (["simulate", "--model", "paper", "--t-end", "1"], ["--surface designed", "--controller lqr"]),
])
def test_errors_say_the_fix_in_one_line(argv, words):
    status, _, err = _run(argv)
    assert status == 2 and len(err.strip().splitlines()) == 1, err
    assert all(w in err for w in words), err


def _robot_file(tmp_path, body_mass):
    path = tmp_path / "mine.toml"
    path.write_text(re.sub(r"\nbody_mass = \S+", f"\nbody_mass = {body_mass!r}", template_text()))
    return path


def test_a_robot_its_motors_cannot_hold_is_refused_by_name(tmp_path):
    # 600 kg on the NXT's motors: it used to "fall" with exit status 0.
    status, _, err = _run(["simulate", "--robot", str(_robot_file(tmp_path, 600.0)), "--controller", "lqr"])
    assert status == 2 and "out of range for its motors" in err and "body_mass 600 kg" in err, err
    # The threshold is the stated rule: the body mass at which the motors hold exactly 1 degree.
    from twip_codegen import load_robot
    p = dict(load_robot("nxtway-gs").parameters)
    stall = 2 * p["gear_ratio"] * p["torque_constant"] * 8.0 / p["armature_resistance"]
    edge = stall / (math.sin(checks.MIN_HOLDING_TILT) * p["gravity"] * p["com_distance"])
    assert checks.holding_tilt({**p, "body_mass": 1.01 * edge}, 8.0) < checks.MIN_HOLDING_TILT
    assert checks.holding_tilt({**p, "body_mass": 0.99 * edge}, 8.0) > checks.MIN_HOLDING_TILT
    assert checks.holding_tilt(p, 8.0) == math.pi / 2                     # the preset holds any tilt
    assert checks.holding_tilt(p, math.inf) == math.pi / 2


def test_the_template_is_named_after_its_file(tmp_path):
    from twip_codegen import load_robot
    path = _robot_file(tmp_path, 0.6)
    robot = load_robot(path)
    assert robot.name == "mine" and "nxtway-gs" in robot.source


def test_terminal_values_are_rounded_with_units_and_aligned():
    assert quantity(0.018429823973887004, "m") == "0.01843 m"
    assert quantity(float("inf"), "s") == "never" == NEVER
    assert quantity(None) == "-" and quantity(True) == "True"
    lines = value_lines({"a": 1.0, "long_name": 2.5e-7, "c": 3}, {"a": "s", "long_name": "V"})
    assert [line.index(v) for line, v in zip(lines, ("1 s", "2.5e-07 V", "3"))] == [13, 13, 13]
    status, out, _ = _run(["simulate", "--t-end", "1"])
    assert status == 0 and "position_peak" in out
    peak = next(line for line in out.splitlines() if "position_peak " in line)
    value = re.fullmatch(r"\s+position_peak\s+(\S+) m", peak).group(1)
    assert 0 < len(value.split("e")[0].replace("-", "").replace(".", "").lstrip("0")) <= 4, peak   # 4 digits


def test_a_settling_time_that_never_came_is_one_word_everywhere():
    from twip_codegen.studies.report_tables import _cell
    from twip_codegen.studies.table_ii import PAPER_TABLE_II, _fmt
    inf = float("inf")
    assert PAPER_TABLE_II["position"][0] == "Infinite"            # as printed; shown in our word
    row = {"fell": False, "angle_settling_time": inf, "max_voltage": inf}
    assert _fmt("Infinite") == _fmt(inf) == _cell(row, "angle_settling_time") == quantity(inf, "s") == NEVER
    assert _cell(row, "max_voltage") == "inf" and quantity(inf, "V") == "inf V"   # not a time: not "never"
    assert _fmt(8.7) == "8.70"


def test_design_sensors_says_which_row_its_smc_is():
    for argv, row in ((["--controller", "smc-designed"], "smc-designed"), (["--controller", "smc"], "smc-robust")):
        status, out, err = _run(["design", "--sensors", "nxt", *argv])
        assert status == 0, err
        line = next(x for x in out.splitlines() if x.startswith("smc: "))
        assert f"the row {row} of simulate and report" in line and "ismc" not in line, line
        simulated = _run(["simulate", "--sensors", "nxt", "--t-end", "0.02", *argv])[1]
        assert f"controller {row}," in simulated.splitlines()[0]


def test_who_takes_robot_rate_and_controller_is_what_the_readme_says():
    takes = {opt: {name for name, c in _commands().items() if any(opt in a.option_strings for a in c._actions)}
             for opt in ("--robot", "--rate", "--controller")}
    loops = {"simulate", "design", "margins", "report", "robustness", "export"}
    assert takes["--rate"] == loops and loops <= takes["--robot"]
    assert takes["--controller"] == {"simulate", "design", "margins", "export", "identify"}
    identify = next(a for a in _commands()["identify"]._actions if "--controller" in a.option_strings)
    assert "smc-robust" not in identify.choices                       # a law's name only (README)
