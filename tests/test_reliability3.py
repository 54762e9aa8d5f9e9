"""Reliability, round three (issue 34): a folder is an earlier output only by its manifest, one
integration rule for every closed loop, settings in their physical ranges, every number checked,
no hang on a cache or a network resource.  Each test names the class of the issue it covers and
what happened before."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen import cli
from twip_codegen.core import checks, files
from twip_codegen.core.errors import InputError
from twip_codegen.model import robot as twip_robot

from .test_reliability import FAST, _fails, _robot

ROOT = Path(__file__).resolve().parents[1]
STUDY = ["robustness", "--samples", "1", "--t-end", "0.1", "--rate", "100"]


def _template(tmp_path, name: str, **changes) -> Path:
    """``twip robots --template`` with ``changes`` (the issue's stiff and geared robots)."""
    from twip_codegen.model.robot_keys import template_text
    path = tmp_path / name
    path.write_text(_robot(template_text(), **changes))
    return path


# -- class 2: a folder is an earlier output only when it holds the command's manifest ------------

@pytest.mark.parametrize("command, own", [("report", "report.md"), ("robustness", "robustness.json")])
def test_a_users_file_named_like_an_output_is_not_an_earlier_output(tmp_path, capsys, monkeypatch, command, own):
    # Before: `report --out notes` with the user's own notes/report.md replaced it without --force.
    from twip_codegen.studies import report
    monkeypatch.setattr(report, "write_report", lambda *a, **k: pytest.fail("the report ran"))
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / own).write_text("mine\n")
    args = ["report", "--out", str(notes)] if command == "report" else [*STUDY, "--out", str(notes)]
    _fails(capsys, args, "not an earlier output of twip " + command, files.MANIFEST, "--force")
    assert (notes / own).read_text() == "mine\n" and sorted(os.listdir(notes)) == [own]


def test_a_folder_in_place_of_an_output_file_is_refused_before_the_work(tmp_path, capsys, monkeypatch):
    # Before: report.json as a folder: the report ran to the end, then left six figures and no report.
    from twip_codegen.studies import report
    monkeypatch.setattr(report, "write_report", lambda *a, **k: pytest.fail("the report ran"))
    out = tmp_path / "r"
    (out / "report.json").mkdir(parents=True)
    _fails(capsys, ["report", "--out", str(out), "--force"], "report.json", "a folder")
    assert os.listdir(out) == ["report.json"]


def test_an_earlier_output_holds_its_manifest_and_is_replaced(tmp_path, capsys):
    out = tmp_path / "study"
    assert cli.main([*STUDY, "--out", str(out)]) == 0
    manifest = json.loads((out / files.MANIFEST).read_text())
    assert manifest["command"] == "robustness" and "robustness.json" in manifest["files"]
    assert cli.main([*STUDY, "--out", str(out)]) == 0, capsys.readouterr().err
    # Another command's output is not this one's earlier output.
    _fails(capsys, ["report", "--out", str(out)], "not an earlier output of twip report")


def test_two_writers_of_one_new_folder_do_not_merge(tmp_path):
    # Before: two exports started at once into one new folder both exited 0 with their files merged.
    target = tmp_path / "out"
    with pytest.raises(InputError, match="created by another process"):
        with files.atomic_folder(target) as second:
            (second / "b").write_text("second")
            with files.atomic_folder(target) as first:
                (first / "a").write_text("first")
    assert os.listdir(target) == ["a"]
    assert sorted(os.listdir(tmp_path)) == ["out"]            # the refused one left no temporary


def test_two_writers_of_one_existing_folder_are_refused(tmp_path):
    target = tmp_path / "out"
    target.mkdir()
    with pytest.raises(InputError, match="appeared in it"):
        with files.atomic_folder(target) as second:
            (second / "Makefile").write_text("second")
            with files.atomic_folder(target) as first:
                (first / "Makefile").write_text("first")
    assert (target / "Makefile").read_text() == "first"


def test_a_full_disk_names_the_output_not_a_source_file(tmp_path, monkeypatch, capsys):
    # Before: "no space left on device: .../generated/c/twip_f32.c" (the source being copied).
    import errno
    import shutil
    def full(src, dst, *a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", str(src))
    monkeypatch.setattr(shutil, "copyfile", full)
    monkeypatch.setattr(shutil, "copy2", full)
    monkeypatch.setattr(shutil, "copy", full)
    err = _fails(capsys, ["export", "--controller", "lqr", "--out", str(tmp_path / "ex")],
                 "no space left on device while writing", "ex")
    assert "generated" not in err
    assert os.listdir(tmp_path) == []


def test_an_os_error_in_a_background_child_comes_back_as_itself():
    # Before: a full disk while the report's animation was drawn was a RuntimeError's traceback.
    import errno

    from twip_codegen.core import background
    def write():
        raise OSError(errno.ENOSPC, "No space left on device", "robot.gif")
    with pytest.raises(OSError) as caught:
        background.start(write).result()
    assert caught.value.errno == errno.ENOSPC and caught.value.filename == "robot.gif"


# -- class 3: one integration rule for every closed loop ----------------------------------------

def test_margins_of_a_stiff_robot_are_not_zero(tmp_path, capsys):
    # Before: every margin 0.0, exit 0 (margins took ceil(dt / 1 ms) substeps, not the stiffness rule).
    stiff = _template(tmp_path, "stiff.toml", floor_friction=1.0, motor_friction=0.3)
    assert cli.main(["margins", "--robot", str(stiff), "--controller", "lqr", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["margins"]["step_offset_V"] > 1.0 and data["margins"]["tilt0_rad"] > 0.2
    assert data["margins"]["speed0_mps"] > 0.3


def test_one_substep_rule_in_simulate_and_the_studies(tmp_path):
    from twip_codegen.core.defaults import PLANT_DT
    from twip_codegen.model.plant import Plant
    from twip_codegen.model.stability import rk4_substeps
    from twip_codegen.sim.simulate import integration_substeps
    stiff = Plant(twip_robot.load_robot(_template(tmp_path, "s.toml", floor_friction=1.0, motor_friction=0.3)))
    assert integration_substeps(stiff, 1e-3) == rk4_substeps(stiff, 1e-3) > 1
    assert integration_substeps(stiff, 1e-3, PLANT_DT) == rk4_substeps(stiff, 1e-3)
    nominal = Plant("nxtway-gs")
    assert integration_substeps(nominal, 0.01) == 1 and integration_substeps(nominal, 0.01, PLANT_DT) == 10


def test_all_zero_margins_of_a_balancing_loop_are_an_error(monkeypatch):
    from twip_codegen.core.errors import InternalError
    from twip_codegen.studies import margins as margins_module
    monkeypatch.setattr(margins_module, "held", lambda plant, ctrl, key, values, *a, **k:
                        np.zeros(len(np.atleast_1d(values)), bool))
    with pytest.raises(InternalError, match="every margin of lqr is 0"):
        margins_module.margins("nxtway-gs", "lqr")
    assert margins_module.margins("nxtway-gs", "none")["margins"]["tilt0_rad"] == 0   # no control: an answer


def test_the_nxtosek_host_check_integrates_a_stiff_robot_stably(tmp_path, capsys):
    # Before: "the host's sensor-level closed loop falls at t = 0.004 s" (1 substep at 4 ms).
    stiff = _template(tmp_path, "stiff.toml", floor_friction=1.0, motor_friction=0.3)
    # (--uncertified: with this much friction the loop has a slow unstable pair, radius 1.00003 per
    # call, a 250 s oscillation growing 0.008 1/s, which the real-loop certificate refuses; the
    # host check is what this test is about)
    assert cli.main(["export", "--api", "nxtosek", "--robot", str(stiff), "--controller", "lqr",
                     "--uncertified", "--out", str(tmp_path / "nx")]) == 0, capsys.readouterr().err


# -- class 4: every setting in its physical range and type --------------------------------------

@pytest.mark.parametrize("overrides, words", [
    (["pwm_max=1000", "battery_voltage=1.5"], ["pwm_max = 1000", "at most 100"]),
    (["battery_voltage=0.5"], ["battery_voltage = 0.5 V", "100 % PWM", "more than 0 V"]),
    (["accelerometer=maybe"], ["accelerometer = 'maybe'", "true/false, yes/no, on/off, 1/0"]),
    (["period=2"], ["period = 2 s", "allowed: 1e-06 to 1 s"]),
])
def test_sensor_settings_outside_their_range_are_refused(capsys, overrides, words):
    # Before: pwm_max = 1000 on a 1.5 V battery stayed "up" at 572 % PWM; "maybe" meant off.
    args = ["simulate", "--sensors", "nxt", "--t-end", "0.1"]
    for item in overrides:
        args += ["--sensor", item]
    _fails(capsys, args, *words)


@pytest.mark.parametrize("word, value", [("on", True), ("Yes", True), ("1", True), ("TRUE", True),
                                         ("off", False), ("no", False), ("0", False), ("false", False)])
def test_sensor_booleans_are_spelled_as_booleans(word, value):
    # Before: --sensor accelerometer=on silently meant off.
    from twip_codegen.sim.sensor_model import load_sensors
    assert load_sensors("nxt", overrides=[f"accelerometer={word}"]).accelerometer is value
    assert checks.boolean(word, "x") is value


@pytest.mark.parametrize("api", ["firmware", "nxtosek"])
def test_export_refuses_a_rate_that_is_not_a_number(tmp_path, capsys, api):
    # Before: `export --api nxtosek --rate=nan` was accepted (nan differs from nothing).
    _fails(capsys, ["export", "--api", api, "--rate=nan", "--out", str(tmp_path / "x")], "--rate = nan")
    assert os.listdir(tmp_path) == []


# -- class 6: every number of the CLI and the API checked, no traceback -------------------------

@pytest.mark.parametrize("args, words", [
    (["simulate", "--controller", "lqr", "--voltage-limit", "1e-8", "--t-end", "0.1"], ["1e-08 V", "0.001 to 1e+06 V"]),
    (["simulate", "--controller", "lqi", "--voltage-limit", "1e156", "--t-end", "0.1"], ["1e+156 V", "LQR and LQI"]),
    (["margins", "--controller", "lqr", "--voltage-limit", "1e-7"], ["1e-07 V"]),
    (["simulate", "--controller", "lqr", "--rate", "0.1", "--t-end", "10"], ["--rate = 0.1 Hz", "1 to 1e+06 Hz"]),
    (["export", "--rate", "0.001", "--out", "{tmp}/x"], ["--rate = 0.001 Hz", "1 to 1e+06 Hz"]),
    (["robustness", "--rate", "0.001", "--samples", "1"], ["--rate = 0.001 Hz"]),
    (["design", "--rate", "0.001"], ["--rate = 0.001 Hz"]),
    (["report", "--rate", "0.1", "--out", "{tmp}/r"], ["--rate = 0.1 Hz"]),
    (["simulate", "--sensors", "nxt", "--seed", "-1", "--t-end", "0.1"], ["--seed = -1", "allowed: 0 to"]),
    (["margins", "--sensors", "nxt", "--seed", "-1"], ["--seed = -1"]),
])
def test_numbers_out_of_range_are_one_line(tmp_path, capsys, args, words):
    # Before: LinAlgError, OverflowError, "SVD did not converge", numpy's ValueError: tracebacks.
    _fails(capsys, [a.format(tmp=tmp_path) for a in args], *words)
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("request_of, field, value, words", [
    ("SimulateRequest", "dt", True, ["--dt = True", "not a number"]),
    ("SimulateRequest", "t_end", "10", ["--t-end = '10'"]),
    ("SimulateRequest", "seed", -1, ["--seed = -1"]),
    ("SimulateRequest", "json_output", "no", ["json_output = 'no'", "True or False"]),
    ("SimulateRequest", "voltage_limit", float("nan"), ["--voltage-limit = nan"]),
    ("MarginsRequest", "dt", 1j, ["--dt = 1j"]),
    ("ReportRequest", "dt", 10.0, ["--dt = 10 s"]),
    ("RobustnessRequest", "samples", 1.5, ["--samples = 1.5", "whole number"]),
    ("RobustnessRequest", "rate", float("inf"), ["--rate = inf"]),
])
def test_api_requests_check_their_numbers(request_of, field, value, words):
    # Before: SimulateRequest(dt=True) ran at 1 s; a negative seed was numpy's ValueError.
    extra = {"out": "unused"} if request_of == "ReportRequest" else {}
    with pytest.raises(InputError) as caught:
        getattr(twip, request_of)(**{field: value, **extra})
    for word in words:
        assert word in str(caught.value), caught.value


@pytest.mark.parametrize("kwargs, words", [
    ({"input_offset": np.array([["a", "b"]] * 5)}, ["input_offset", "text"]),
    ({"input_offset": np.ones((5, 2), bool)}, ["input_offset", "booleans"]),
    ({"input_offset": np.ones((5, 2), complex)}, ["input_offset", "complex"]),
    ({"input_offset": [[1.0, 2.0], [3.0]]}, ["input_offset", "regular array"]),
    ({"input_offset": lambda t: "ab"}, ["input_offset(t)", "text"]),
    ({"disturbance": lambda t: [1j, 0, 0]}, ["disturbance(t)", "complex"]),
    ({"v_ref": np.ones(6, bool)}, ["v_ref", "booleans"]),
    ({"v_ref": 1j}, ["v_ref", "complex"]),
    ({"reference": "x"}, ["reference", "text"]),
])
def test_simulate_refuses_text_booleans_complex_and_ragged_inputs(kwargs, words):
    # Before: string and bool arrays ran as offsets; complex and ragged ones were numpy's errors.
    from twip_codegen.control.lqr import LQR
    from twip_codegen.model.plant import Plant
    plant = Plant("nxtway-gs")
    with pytest.raises(InputError) as caught:
        twip.simulate(plant, LQR(Plant("nxtway-gs", "physics-linear"), 0.01), np.zeros(6),
                      t_end=0.05, dt=0.01, **kwargs)
    for word in words:
        assert word in str(caught.value), caught.value


# -- class 5: every read of a cache or a network resource bounded and of regular files ----------

def test_a_scheduler_that_accepts_and_never_answers_is_one_line_within_its_timeout(tmp_path):
    # Before: still waiting at 105 s (distributed bounds the connection, not its handshake read).
    import socket
    import threading

    from twip_codegen.model import native
    native.library()                  # in the session's cache: the command compiles nothing
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(4)
    held = []
    threading.Thread(target=lambda: [held.append(listener.accept()) for _ in range(4)], daemon=True).start()
    address = f"tcp://127.0.0.1:{listener.getsockname()[1]}"
    proc = subprocess.run([sys.executable, "-m", "twip_codegen.cli", *STUDY, "--scheduler", address],
                          capture_output=True, text=True, timeout=60, cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": str(ROOT), "TWIP_NO_EXTENSION": "1"})
    listener.close()
    assert proc.returncode == 2, proc.stderr
    err = proc.stderr.strip()
    assert len(err.splitlines()) == 1 and "within 10 s" in err and address in err, err


def _cache_copy(tmp_path, monkeypatch):
    """The session's runtime library copied into a fresh TWIP_CACHE: (the copy's path, the original)."""
    import shutil

    from twip_codegen.model import native
    lib = native.library_path()
    native._cached(lib, lambda: native._build(lib))
    monkeypatch.setenv("TWIP_CACHE", str(tmp_path / "cache"))
    (tmp_path / "cache").mkdir()
    copy = native.library_path()
    shutil.copy(lib, copy)
    shutil.copy(native._sidecar(lib), native._sidecar(copy))
    return copy, lib


def test_a_fifo_in_place_of_a_sidecar_is_not_read_and_is_replaced(tmp_path, monkeypatch):
    # Before: every command waited for ever on the FIFO's open.
    from twip_codegen.model import cache
    copy, lib = _cache_copy(tmp_path, monkeypatch)
    sidecar = cache._sidecar(copy)
    sidecar.unlink()
    os.mkfifo(sidecar)
    code = (f"from pathlib import Path; from twip_codegen.model import cache; "
            f"print(cache._damage(Path({str(copy)!r})))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert "not a regular file" in proc.stdout, proc.stderr
    cache._write_sidecar(copy, copy.read_bytes())
    assert sidecar.is_file() and cache._damage(copy) is None


def test_another_shared_object_in_place_of_the_library_is_one_line(tmp_path, monkeypatch):
    # Before: AttributeError: ... undefined symbol: twip_rt_n_parameter (a traceback).
    import _ctypes
    import hashlib
    copy, _ = _cache_copy(tmp_path, monkeypatch)
    data = Path(_ctypes.__file__).read_bytes()
    copy.write_bytes(data)
    copy.with_name(copy.name + ".sha256").write_text(f"{len(data)} {hashlib.sha256(data).hexdigest()}\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "TWIP_NO_EXTENSION": "1"}
    proc = subprocess.run([sys.executable, "-m", "twip_codegen.cli", "simulate", "--t-end", "0.01"],
                          capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 2, proc.stderr
    err = proc.stderr.strip()
    assert len(err.splitlines()) == 1 and "is not the runtime library" in err and "delete it" in err, err


def test_twip_cache_blank_or_with_a_tilde(tmp_path, monkeypatch):
    # Before: folders named " " and "~" in the current directory.
    from twip_codegen.core.errors import BuildError
    from twip_codegen.model.cache import cache_dir
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("TWIP_CACHE", "~/x")
    assert cache_dir() == tmp_path / "x"
    monkeypatch.setenv("TWIP_CACHE", " ")
    with pytest.raises(BuildError, match="TWIP_CACHE = ' ' is blank"):
        cache_dir()


@pytest.mark.parametrize("option", ["--robot", "--v-ref", "--surface", "--sensors"])
def test_toml_nested_500_deep_is_one_line(tmp_path, capsys, option):
    # Before: RecursionError from tomllib, a traceback, for every TOML input.
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "{a = " * 500 + "1" + "}" * 500 + "\n")
    _fails(capsys, ["simulate", *FAST, option, str(deep)], "500 deep", "at most 64")


def test_toml_depth_skips_strings_and_comments():
    from twip_codegen.core.parse import toml_depth
    assert toml_depth('x = "' + "[" * 100 + '"\n# ' + "{" * 100 + "\ny = [[1], [2]]\n") == 2
    assert toml_depth("x = " + "[" * 70 + "]" * 70) == 70
