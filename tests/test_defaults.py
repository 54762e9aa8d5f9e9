"""One set of defaults: every command's --help shows the same default for the same option, and the
defaults are those of twip_codegen.core.defaults (which the API reads too)."""

from __future__ import annotations

import argparse
import re

import twip_codegen.core.defaults as D
from twip_codegen.cli import build_parser
from twip_codegen.control import DesignOptions
from twip_codegen.studies.robustness import Study

# Options whose default differs between commands on purpose, with the command that differs: the
# report's Table II runs 20 s because the paper's position settles at 10.28 s.
DIFFERENT_ON_PURPOSE = {("--t-end", "report"): D.REPORT_T_END,
                        ("--controller", "design"): "all",   # design --sensors: every law by default
                        # identify: the balancer that logged is nxtOSEK's, on the NXT's sensors
                        ("--controller", "identify"): "nxtosek", ("--sensors", "identify"): "nxt"}


def _commands():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def _shown_default(help_text: str, option: str):
    """The default the --help text shows for an option (argparse's '(default: X)'), or None."""
    entries = re.split(r"\n  (?=-)", help_text.split("options:", 1)[1])
    entry = next(e for e in entries if e.split() and e.split()[0].rstrip(",") == option)
    match = re.search(r"\(default:? ([^)]*)\)", re.sub(r"\s+", " ", entry))
    # the value, without a qualifier after it ("0.001, or the sensor model's period with --sensors")
    return re.split(r"[,;]", match.group(1))[0].strip() if match else None


def test_every_command_shows_the_same_default_for_the_same_option():
    seen: dict[str, dict[str, object]] = {}
    for name, command in _commands().items():
        for action in command._actions:
            for option in action.option_strings:
                if option.startswith("--") and option not in ("--help",):
                    seen.setdefault(option, {})[name] = action.default
    compared = 0
    for option, by_command in seen.items():
        values = {c: v for c, v in by_command.items() if (option, c) not in DIFFERENT_ON_PURPOSE}
        defaults = {repr(v) for v in values.values() if v is not None}
        assert len(defaults) <= 1, f"{option} has different defaults: {values}"
        compared += len(values) > 1
        for (opt, command), value in DIFFERENT_ON_PURPOSE.items():
            if opt == option:
                assert by_command[command] == value
    assert compared >= 8      # robot, controller, surface, x0, t-end, dt, rate, spread, ...


def test_help_texts_show_the_defaults_of_the_defaults_module():
    commands = _commands()
    for name in ("simulate", "export", "report", "robustness", "margins"):
        text = commands[name].format_help()
        assert _shown_default(text, "--surface") == D.DEFAULT_SURFACE, name
    # one vocabulary: the rate in Hz everywhere (--dt is a hidden alias, not in the help)
    for name in ("simulate", "report", "margins", "export", "robustness", "design"):
        assert float(_shown_default(commands[name].format_help(), "--rate")) == D.DEFAULT_RATE == 1 / D.DEFAULT_DT
        assert "--dt" not in commands[name].format_help(), name
    assert float(_shown_default(commands["robustness"].format_help(), "--spread")) == D.DEFAULT_SPREAD
    assert f"default {D.DEFAULT_SPREAD:g}" in commands["design"].format_help()


def test_the_api_reads_the_same_defaults():
    options = DesignOptions()
    assert (options.surface, options.dt, options.spread) == (D.DEFAULT_SURFACE, D.DEFAULT_DT, D.DEFAULT_SPREAD)
    study = Study()
    assert (study.surface, study.rate, study.spread, study.t_end) == (
        D.DEFAULT_SURFACE, D.DEFAULT_RATE, D.DEFAULT_SPREAD, D.DEFAULT_T_END)


def test_no_import_circle_between_the_controllers_and_the_robust_design():
    # The controllers build on smc_design, surface_file and law; those import nothing of the
    # controllers or of the registry (at the top or inside a function), and simulate nothing of
    # control/ at all.
    import ast
    from pathlib import Path

    import twip_codegen
    root = Path(twip_codegen.__file__).parent
    laws = {"base", "smc", "ismc", "sta", "lqr", "none", "nxtosek"}
    for name in ("control/smc_design.py", "control/surface_file.py", "control/law.py", "control/surface.py"):
        tree = ast.parse((root / name).read_text())
        imported = [(node.level, node.module or "", [a.name for a in node.names])
                    for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.level]
        bad = [m for m in imported if m[0] == 1 and (m[1] in laws or (not m[1] and set(m[2]) & laws))]
        assert not bad, (name, bad)
        assert not [m for m in imported if m[0] == 1 and not m[1] and not set(m[2]) <= {"design_cache"}], name
    tree = ast.parse((root / "sim" / "simulate.py").read_text())
    imported = [node.module or "" for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)]
    assert not [m for m in imported if m.startswith("control") or ".control" in m], imported
