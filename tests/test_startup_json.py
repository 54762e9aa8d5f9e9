"""Start-up and JSON as users meet them (issue 38, items 1 and 3): what ``twip simulate --json``
imports (not numpy.ma, not the sensor-level code for ideal sensors, not python-control), the
JSON writer orjson against the standard library's (the same values, strict: no NaN or inf), and
``simulate --json``'s layout (the summary first, the series last, ``--no-series``, a notice on
stderr before a large series).  Speed is measured by ``make bench`` (bench/fresh.py), not here."""

from __future__ import annotations

import contextlib
import io
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from twip_codegen.cli import main
from twip_codegen.core import jsonio

PROBE = r"""
import contextlib, io, json, sys
from twip_codegen.cli import main
out = io.StringIO()
with contextlib.redirect_stdout(out):
    status = main({argv!r})
heavy = ("numpy.ma", "twip_codegen.sim.sensors", "twip_codegen.sim.sensor_model", "control", "scipy", "matplotlib")
print(json.dumps([status, sorted(m for m in sys.modules if m in heavy or m.startswith(tuple(h + "." for h in heavy)))]))
"""


def _imports(argv, tmp_path):
    out = subprocess.run([sys.executable, "-c", PROBE.format(argv=argv)], capture_output=True, text=True,
                         check=True, cwd=tmp_path)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_simulate_json_imports_only_what_the_run_needs(tmp_path):
    status, loaded = _imports(["simulate", "--t-end", "1", "--json"], tmp_path)
    assert status == 0 and loaded == []


def test_the_probe_sees_the_sensor_code_when_sensors_run(tmp_path):
    # the check above can fail: with --sensors nxt the sensor-level modules are loaded
    status, loaded = _imports(["simulate", "--t-end", "0.2", "--sensors", "nxt", "--tuning", "state", "--json"],
                              tmp_path)
    assert status == 0 and "twip_codegen.sim.sensors" in loaded


VALUES = [
    {"a": np.array([1.5, np.nan, np.inf, -np.inf]), "b": np.float32(0.1), "c": np.int64(7),
     "e": float("nan"), "f": [1, 2.5, None, True], "g": (1, 2)},
    {"complex": 1 + 2j, "carr": np.array([1 + 1j, np.nan]), "strided": np.arange(12.0).reshape(3, 4)[:, ::2],
     "fortran": np.asfortranarray(np.arange(6.0).reshape(2, 3)), 3: "int key", "nested": {"x": [np.float64(-0.0)]}},
    {"big": np.random.default_rng(0).normal(size=(50, 6)) * 10.0 ** np.arange(-150, 150, 50), "i32": np.arange(
        5, dtype=np.int32), "f32": np.linspace(0, 1, 7, dtype=np.float32), "empty": np.zeros((0, 3))},
]


@pytest.mark.parametrize("value", VALUES)
def test_orjson_writes_the_values_json_writes(value):
    fast = json.loads(jsonio.encode(value))
    slow = json.loads(jsonio.dumps(value))
    # float32 numbers are written as the shortest text that reads back to the same float32
    for key in [k for k, v in value.items() if getattr(v, "dtype", None) == np.float32]:
        assert np.array_equal(np.float32(fast.pop(key)), np.float32(slow.pop(key)))
    assert fast == slow
    text = jsonio.encode(value).decode()
    assert "NaN" not in text and "Infinity" not in text


def test_float_text_round_trips_exactly():
    x = np.random.default_rng(1).normal(size=1000) * 10.0 ** np.random.default_rng(2).integers(-300, 300, 1000)
    back = np.array(json.loads(jsonio.encode(x)))
    assert np.array_equal(back, x)


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(argv)
    return status, out.getvalue(), err.getvalue()


def test_simulate_json_summary_first_and_no_series_on_request():
    status, text, err = _run(["simulate", "--t-end", "2", "--json"])
    assert status == 0 and err == ""
    full = json.loads(text)
    keys = list(full)
    assert keys[-4:] == ["t", "x", "u", "sigma"] and keys[0] == "fell"
    assert len(full["t"]) == full["samples"] == 2001 and math.isclose(full["t"][-1], 2.0)
    status, short, _ = _run(["simulate", "--t-end", "2", "--json", "--no-series"])
    summary = json.loads(short)
    assert status == 0 and not {"t", "x", "u", "sigma"} & set(summary)
    assert summary == {k: v for k, v in full.items() if k not in ("t", "x", "u", "sigma")}
    assert len(short) < len(text) / 50
    # the size the notice states against the bytes written
    from twip_codegen.control.requests import run_simulate
    from twip_codegen.sim.requests import SimulateRequest
    stated = run_simulate(SimulateRequest(t_end=2.0, json_output=True)).series_bytes()
    assert 0.8 < stated / (len(text) - len(short)) < 1.25


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def _run_at_a_terminal(argv):
    out, err = io.StringIO(), _Terminal()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(argv)
    return status, out.getvalue(), err.getvalue()


def test_a_large_series_is_announced_before_it_is_written(monkeypatch):
    from twip_codegen.cli import simulate as cli_simulate
    from twip_codegen.sim import record
    monkeypatch.setattr(cli_simulate, "SERIES_NOTICE_BYTES", 1e5)     # 1 s of series is about 0.24 MB
    status, text, err = _run_at_a_terminal(["simulate", "--t-end", "1", "--json"])
    assert status == 0 and "the --json time series is about 0.24 MB (1001 samples)" in err
    assert len(err.strip().splitlines()) == 1 and "--no-series" in err
    status, _, err = _run_at_a_terminal(["simulate", "--t-end", "1", "--json", "--no-series"])
    assert status == 0 and err == ""
    status, _, err = _run(["simulate", "--t-end", "1", "--json"])      # not a terminal: the outcome alone
    assert status == 0 and err == ""
    monkeypatch.setattr(record, "NOTICE_BYTES", 1e4)                   # the record's notice, before the run
    status, _, err = _run_at_a_terminal(["simulate", "--t-end", "1", "--no-series", "--json"])
    assert status == 0 and err.strip() == ("twip simulate: the record holds 1 trajectory x 1001 samples of x, u, "
                                           "sigma (float64): 0.0801 MB; a lower --rate holds less")


def test_twip_robots_imports_no_shutil_nor_importlib_resources(tmp_path):
    code = ("import contextlib, io, json, sys\nfrom twip_codegen.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n    assert main(['robots']) == 0\n"
            "print(json.dumps(sorted(m for m in ('shutil', 'tempfile', 'importlib.resources', 'numpy') "
            "if m in sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=tmp_path)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def test_the_help_width_is_shutils(monkeypatch):
    import shutil

    from twip_codegen.cli.parser import _columns
    for value in ("57", "203"):
        monkeypatch.setenv("COLUMNS", value)
        assert _columns() == shutil.get_terminal_size().columns == int(value)
    monkeypatch.delenv("COLUMNS")
    assert _columns() == shutil.get_terminal_size().columns
