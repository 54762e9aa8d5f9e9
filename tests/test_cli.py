"""The twip command line: output formats, and exit status 2 with one line on bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import twip_codegen as twip


def twip_cli(*args):
    env = dict(os.environ)
    return subprocess.run([sys.executable, "-m", "twip_codegen.cli", *args], capture_output=True,
                          text=True, env=env)


def assert_usage_error(args, words=()):
    """The CLI refused ``args``: exit status 2, one line on stderr naming ``words``, no traceback."""
    out = twip_cli(*args)
    assert out.returncode == 2, out.stdout + out.stderr
    assert "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1, out.stderr
    for word in words:
        assert word in out.stderr
    return out


def test_robots_lists_presets():
    out = twip_cli("robots")
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    presets = twip.presets()
    assert [line.split()[0] for line in lines] == list(presets)
    for line, name in zip(lines, presets):
        assert line.split(None, 1)[1].strip() == twip.load_robot(name).description


@pytest.mark.parametrize("model", ["physics", "paper"])
def test_linearize_json_matches_python_api(model):
    out = twip_cli("linearize", "--robot", "nxtway-gs", "--model", model, "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["model"] == model and data["input"] == ["V_L", "V_R"]
    assert data["state"] == ["Xr", "Xr_dot", "theta_p", "theta_p_dot", "delta", "delta_dot"]
    A, B = twip.Plant("nxtway-gs", model).linearize()
    np.testing.assert_array_equal(np.array(data["A"]), A)
    np.testing.assert_array_equal(np.array(data["B"]), B)


def test_linearize_paper_omega_changes_yaw_row():
    one = json.loads(twip_cli("linearize", "--model", "paper", "--json").stdout)
    half = json.loads(twip_cli("linearize", "--model", "paper", "--omega", "0.5", "--json").stdout)
    assert one["A"][5][2] == 0
    np.testing.assert_array_equal(np.array(half["A"]), twip.Plant("nxtway-gs", "paper", omega=0.5).linearize()[0])
    # A63 of the paper form, -D Mp^2 g l^2 (Jw + Mw r^2)(omega - 1) / (2 Jpd det), by hand.
    p = twip.load_robot("nxtway-gs").parameters
    w = 0.5
    Mp, lc, g, Jp, Jpd = (p[k] for k in ("body_mass", "com_distance", "gravity", "body_pitch_inertia",
                                         "body_yaw_inertia"))
    Mw, Jw, r, D = (p[k] for k in ("wheel_mass", "wheel_inertia", "wheel_radius", "track_width"))
    det = (Jp * Jw * (w + 1) + Jp * Mp * r**2 + Jp * Mw * (w + 1) * r**2 + Jw * Mp * lc**2 * (w + 1)
           + Mp * Mw * lc**2 * (w + 1) * r**2)
    a63 = -D * Mp**2 * g * lc**2 * (Jw + Mw * r**2) * (w - 1) / (2 * Jpd * det)
    assert half["A"][5][2] == pytest.approx(a63, rel=1e-12)


def test_rhs_takes_negative_vectors_and_matches_api():
    out = twip_cli("rhs", "--x", "-0.1,0.2,-0.05,0,0,0", "--u", "-1,2", "--d", "-0.5,0,0.1", "--json")
    assert out.returncode == 0, out.stderr
    want = twip.Plant("nxtway-gs").rhs([-0.1, 0.2, -0.05, 0, 0, 0], [-1, 2], [-0.5, 0, 0.1])
    np.testing.assert_allclose(json.loads(out.stdout)["xdot"], want, rtol=1e-15)


@pytest.mark.parametrize("args, words", [
    (["rhs", "--x", "0,0,0", "--u", "0,0"], ["--x", "6"]),
    (["rhs", "--x", "0,0,a,0,0,0", "--u", "0,0"], ["--x", "numbers"]),
    (["rhs", "--x", "0,0,0,0,0,0", "--u", "0,inf"], ["--u", "finite"]),
    (["rhs", "--x", "0,0,0,0,0,0", "--u", "0,0", "--d", "1"], ["--d", "3"]),
    (["linearize", "--robot", "nope"], ["nope", "preset"]),
    (["linearize", "--omega", "nan"], ["omega"]),
])
def test_bad_input_exits_2_without_traceback(args, words):
    assert_usage_error(args, words)


def test_bad_robot_file_exits_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("body_mass = [")
    assert_usage_error(["linearize", "--robot", str(bad)], ["TOML"])


def test_errata_command_prints_every_row():
    out = twip_cli("errata", "--json")
    assert out.returncode == 0
    rows = json.loads(out.stdout)
    assert len(rows) >= 25 and {r["kind"] for r in rows} >= {"OCR", "sign"}
    text = twip_cli("errata")
    assert text.returncode == 0 and f"Errata: {len(rows)} places" in text.stdout
    body = [line for line in text.stdout.splitlines() if line.startswith("- ")]
    assert len(body) == len(rows)
    for line, row in zip(body, rows):
        assert row["where"] in line and f"printed {row['printed']}" in line


def test_simulate_plot_writes_the_runs_png_and_refuses_a_bad_name_before_the_run(tmp_path):
    png = tmp_path / "s.png"
    out = twip_cli("simulate", "--controller", "lqr", "--t-end", "2", "--plot", str(png))
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines()[0] == f"wrote {png}: the run's figure (Result.plot())"
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert (width, height) == (round(11 * 110), round(6.6 * 110))        # Result.plot()'s size at 110 dpi
    assert [p.name for p in tmp_path.iterdir()] == ["s.png"]              # no temporary left
    assert_usage_error(["simulate", "--plot", str(tmp_path / "s.pdf")], ["--plot", ".png"])
    assert_usage_error(["simulate", "--plot", str(tmp_path / "no" / "s.png")], ["--plot", "does not exist"])
    assert not (tmp_path / "s.pdf").exists()
