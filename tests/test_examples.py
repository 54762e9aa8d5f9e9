"""Every script in examples/ runs (python-control's style: main(), figures written to a temp folder),
uses the recommended defaults (the robust surface) and ships in the wheel (CMakeLists.txt installs
examples/ as ``twip_codegen/examples``; tests/test_install.py's wheel is checked for them)."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest

from .conftest import require_tool

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def load(name):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_example_is_tested():
    tested = {"simulate_and_plot", "compare_controllers", "export_firmware", "python_control_interop"}
    assert {p.stem for p in EXAMPLES.glob("*.py")} == tested


def test_the_examples_use_the_recommended_controller():
    # the robust surface (the commands' default), never the designed one alone
    for name in ("simulate_and_plot", "compare_controllers", "export_firmware"):
        assert "SlidingMode.robust(" in (EXAMPLES / f"{name}.py").read_text(), name


def test_the_examples_ship_in_the_wheel():
    cmake = (EXAMPLES.parent / "CMakeLists.txt").read_text()
    assert "install(DIRECTORY examples/ DESTINATION twip_codegen/examples" in cmake


def test_simulate_and_plot(tmp_path):
    out = load("simulate_and_plot").main(tmp_path)
    assert not out["result"].fell and math.isfinite(out["metrics"]["angle_settling_time"])
    assert out["figure"].axes and out["metrics"]["max_voltage"] <= 8.0 + 1e-9      # the robot's limit
    assert all(f.stat().st_size > 1000 for f in out["files"])


def test_compare_controllers(tmp_path):
    out = load("compare_controllers").main(tmp_path, samples=3, seed=1)
    assert set(out["metrics"]) == {"smc-robust", "smc-designed", "smc-paper", "lqr"}
    assert all(len(rows) == 4 for rows in out["metrics"].values())
    # LQR keeps every one of these robots up; the paper's printed surface is unstable on the nominal.
    assert not any(m["fell"] for m in out["metrics"]["lqr"])
    assert not any(m["fell"] for m in out["metrics"]["smc-robust"])
    assert out["metrics"]["smc-paper"][0]["fell"]
    assert (tmp_path / "comparison.png").stat().st_size > 1000


def test_export_firmware(tmp_path):
    for tool in ("arm-none-eabi-gcc", "qemu-system-arm", "make"):
        require_tool(tool)
    out = load("export_firmware").main(tmp_path)
    assert out["checked"] is True and (out["bundle"] / "app.elf").is_file()


def test_python_control_interop(tmp_path):
    out = load("python_control_interop").main(tmp_path)
    assert out["jacobian_error"] < 1e-6 and out["loop_error"] < 1e-6
    assert all(f.stat().st_size > 500 for f in out["files"])


@pytest.fixture(autouse=True)
def _no_windows(monkeypatch):
    monkeypatch.setenv("MPLBACKEND", "Agg")
