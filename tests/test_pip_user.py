"""What a pip user meets (issue 23): the packaged documents through commands, the robot file's
keys and template, progress on stderr, the Result API, the files commands write, the examples
run from outside the tree with their defaults."""

from __future__ import annotations

import io
import json
import math
import os
import pty
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen import robot as robot_module
from twip_codegen.generated import generated_dir, parameter_specs
from twip_codegen.progress import Progress, first_build_notice, for_command
from twip_codegen.robot_keys import META_DOCS

from .conftest import require_tool

ROOT = Path(__file__).resolve().parent.parent
CHECKOUT_PATHS = ("generated/", "shared/", "derive/", "README")


def twip_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "twip_codegen", *args], capture_output=True, text=True,
                          cwd=cwd)


def test_errata_points_at_a_command_and_full_prints_the_packaged_file(tmp_path):
    short = twip_cli("errata", cwd=tmp_path)
    assert short.returncode == 0 and "twip errata --full" in short.stdout.splitlines()[0]
    assert not any(p in short.stdout for p in CHECKOUT_PATHS)
    full = twip_cli("errata", "--full", cwd=tmp_path)
    assert full.returncode == 0 and full.stdout == (generated_dir() / "ERRATA.md").read_text()
    rows = json.loads((generated_dir() / "errata.json").read_text())
    assert all(r["where"] in full.stdout for r in rows)


def test_model_prints_the_packaged_model(tmp_path):
    out = twip_cli("model", cwd=tmp_path)
    assert out.returncode == 0 and out.stdout == (generated_dir() / "MODEL.md").read_text()
    assert "theta_p" in out.stdout


def test_robot_keys_list_every_key_with_unit_range_and_default_rule(tmp_path):
    out = twip_cli("robots", "--keys", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    for spec in parameter_specs():
        line = next(ln for ln in lines if ln.split() and ln.split()[0] == spec["key"])
        assert spec["unit"] in line and f"{spec['minimum']:g} to {spec['maximum']:g}" in line
        if spec.get("default_rule"):
            assert "rule:" in line and spec["rule_doc"] in line
        elif spec["default"] is None:
            assert "required" in line
        else:
            assert f"default {spec['default']:g}" in line
    assert set(META_DOCS) == set(robot_module._META)           # the keys the loader accepts
    assert all(any(ln.startswith(key + " ") for ln in lines) for key in META_DOCS)


@pytest.mark.parametrize("preset", ["nxtway-gs", "caltech-segway"])
def test_template_loads_back_as_the_robot(preset, tmp_path):
    from twip_codegen.robot_keys import template_text
    text = template_text(preset)
    path = tmp_path / "my.toml"
    path.write_text(text)
    assert twip.load_robot(path) == twip.load_robot(preset)
    # Every parameter key is in the file, commented where the preset leaves it to its rule.
    assert all(f"{s['key']} = " in text for s in parameter_specs())
    changed = tmp_path / "heavier.toml"
    changed.write_text(re.sub(r"\nbody_mass = \S+", "\nbody_mass = 2.0", text))
    assert twip.load_robot(changed).parameters["body_mass"] == 2.0


def test_template_from_the_command_line_is_the_default_robot(tmp_path):
    out = twip_cli("robots", "--template", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    (tmp_path / "my.toml").write_text(out.stdout)
    assert twip.load_robot(tmp_path / "my.toml") == twip.load_robot("nxtway-gs")
    sim = twip_cli("simulate", "--robot", "my.toml", "--t-end", "0.5", "--json", cwd=tmp_path)
    assert sim.returncode == 0, sim.stderr


def test_packaged_presets_and_printed_text_name_no_checkout_path():
    for path in robot_module.presets().values():
        text = path.read_text()
        assert not any(p in text for p in CHECKOUT_PATHS), path.name
    for module in ("report.py", "sensor_run.py", "cli.py"):
        source = (ROOT / "twip_codegen" / module).read_text()
        assert "README, " not in source and "generated/ERRATA" not in source, module


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_prints_on_a_terminal_only():
    tty, pipe = _Terminal(), io.StringIO()
    for stream in (tty, pipe):
        p = Progress("report", stream=stream)
        p.stage("comparison")
        p.count(3, 10, "robots")
        p.stage("margins")
        p.done()
    lines = tty.getvalue().split("\n")
    assert lines[0] == "twip report: comparison ..."
    assert "\rtwip report: 3/10 robots" in lines[1] and lines[2].startswith("twip report: margins ... (")
    assert lines[-1] == "" and lines[-2].startswith("twip report: done in ")
    assert pipe.getvalue() == ""


def test_progress_is_quiet_with_json(monkeypatch):
    monkeypatch.setattr(sys, "stderr", _Terminal())
    quiet = for_command(type("Args", (), {"command": "margins", "json": True})())
    loud = for_command(type("Args", (), {"command": "margins", "json": False})())
    assert not quiet.enabled and loud.enabled


def test_first_build_notice_when_the_library_is_not_cached(monkeypatch, tmp_path):
    import twip_codegen.native as native
    stream = _Terminal()
    monkeypatch.setattr(native, "library_path", lambda: tmp_path / "libtwip-missing.so")
    first_build_notice(Progress("simulate", stream=stream))
    assert "compiling the generated C once" in stream.getvalue()
    built = tmp_path / "libtwip-built.so"
    built.write_bytes(b"")
    monkeypatch.setattr(native, "library_path", lambda: built)
    stream = _Terminal()
    first_build_notice(Progress("simulate", stream=stream))
    assert stream.getvalue() == ""


def _on_a_terminal(args, cwd):
    """Run the CLI with stderr on a pseudo-terminal; returns (status, stdout, what the terminal got)."""
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "twip_codegen", *args], stdout=subprocess.PIPE,
                            stderr=slave, cwd=cwd)
    os.close(slave)
    got = b""
    while True:
        try:
            chunk = os.read(master, 65536)
        except OSError:                  # the child closed the terminal
            break
        if not chunk:
            break
        got += chunk
    stdout = proc.stdout.read().decode()
    proc.wait()
    os.close(master)
    return proc.returncode, stdout, got.decode()


def test_design_shows_progress_on_a_terminal_and_not_in_a_pipe_or_with_json(tmp_path):
    status, stdout, terminal = _on_a_terminal(["design", "--out", "s.toml"], tmp_path)
    assert status == 0, terminal
    assert "twip design: robust design over the +-0.2 box at 1000 Hz ..." in terminal
    assert "twip design: checking the design on fresh robots" in terminal and "done in" in terminal
    assert "twip design:" not in stdout and "wrote s.toml" in stdout
    status, stdout, terminal = _on_a_terminal(["design", "--json"], tmp_path)
    assert status == 0 and terminal == "" and json.loads(stdout)["robot"] == "nxtway-gs"
    piped = twip_cli("design", cwd=tmp_path)
    assert piped.returncode == 0 and piped.stderr == ""


def test_result_names_repr_and_fall_time():
    plant = twip.Plant("nxtway-gs")
    ctrl = twip.LQR(twip.Plant("nxtway-gs", "physics-linear"))
    up = twip.simulate(plant, ctrl, [0, 0.1, 0, 0, 0, 0], t_end=1.0)
    assert up.time is up.t and up.outputs is up.x and up.outputs.shape == (1001, 6)
    assert up.fall_time is None and not up.fell
    text = repr(up)
    assert len(text) < 160 and "array(" not in text and "\n" not in text
    assert "1 trajectory" in text and "1001 samples" in text and "stayed up" in text
    down = twip.simulate(plant, twip.Uncontrolled(), [0, 0, 0.3, 0, 0, 0], t_end=3.0)
    assert down.fell and isinstance(down.fall_time, float) and 0 < down.fall_time < 3.0
    assert f"fell at {down.fall_time:.4g} s" in repr(down)
    batch = twip.simulate(plant, ctrl, np.array([[0, 0.1, 0, 0, 0, 0], [0, 0, 1.4, 0, 0, 0]]), t_end=1.0)
    assert list(batch.fell) == [False, True] and math.isnan(batch.fall_time[0]) and batch.fall_time[1] > 0
    assert "2 trajectories" in repr(batch) and "1 of 2 fell" in repr(batch)


def test_simulate_json_fall_time_is_null_when_up_and_files_written_are_named(tmp_path):
    out = twip_cli("simulate", "--controller", "lqr", "--t-end", "1", "--json", "--mat", "r.mat", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["fall_time"] is None and data["fell"] is False
    assert "wrote r.mat" in out.stderr and (tmp_path / "r.mat").stat().st_size > 1000
    text = twip_cli("simulate", "--controller", "lqr", "--t-end", "1", "--mat", "s.mat", "--csv", "s.csv",
                    cwd=tmp_path)
    assert text.returncode == 0, text.stderr
    assert "wrote s.mat" in text.stdout and "wrote s.csv" in text.stdout
    assert (tmp_path / "s.csv").read_text().startswith("t,Xr,")


def test_export_api_error_names_the_argument_not_a_flag(tmp_path):
    from twip_codegen.export import export
    design = twip.Plant("nxtway-gs", "physics-linear")
    with pytest.raises(twip.InputError) as err:
        export(design.robot, twip.LQR(design), tmp_path / "missing" / "fw", t_end=1.0)
    assert str(err.value).startswith("out ") and "--out" not in str(err.value)


@pytest.mark.parametrize("name", ["simulate_and_plot", "compare_controllers", "python_control_interop",
                                  "export_firmware"])
def test_examples_run_from_outside_the_tree_with_their_defaults(name, tmp_path):
    if name == "export_firmware":
        for tool in ("arm-none-eabi-gcc", "qemu-system-arm", "make"):
            require_tool(tool)
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / f"{name}.py")], capture_output=True,
                          text=True, cwd=tmp_path, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    made = list((tmp_path / "example-output").iterdir())
    assert made, proc.stdout
    if name == "export_firmware":
        assert "PASS" in proc.stdout and (tmp_path / "example-output" / "fw" / "app.elf").is_file()
