"""Loading the compiled code: hash checks, clear errors, no SymPy at run time, interop."""

from __future__ import annotations

import shutil
import subprocess
import sys

import control
import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.model import native
from twip_codegen.model.generated import generated_dir, manifest
from twip_codegen.sim.simulate import simulate


def test_runtime_imports_neither_sympy_nor_casadi():
    code = ("import sys, twip_codegen as t\n"
            "p = t.Plant('nxtway-gs'); c = t.SlidingMode.design(t.Plant('nxtway-gs', 'physics-linear'))\n"
            "r = t.simulate(p, c, [0, 0.1, 0, 0, 0, 0], t_end=1.0)\n"
            "assert not r.fell\n"
            "bad = [m for m in ('sympy', 'casadi', 'derive') if m in sys.modules]\n"
            "assert not bad, bad\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


def test_hand_edited_generated_file_is_refused(tmp_path, monkeypatch):
    copy = tmp_path / "generated"
    shutil.copytree(generated_dir(), copy)
    path = copy / "c" / "twip.c"
    path.write_text(path.read_text() + "\n/* edited */\n")
    monkeypatch.setenv("TWIP_GENERATED", str(copy))
    manifest.cache_clear()
    try:
        with pytest.raises(twip.BuildError, match="make derive"):
            native.verify_generated()
    finally:
        manifest.cache_clear()


def test_missing_compiler_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("TWIP_CACHE", str(tmp_path))
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setattr(native.shutil, "which", lambda name: None)
    with pytest.raises(twip.BuildError, match="no C compiler"):
        native._build(native.library_path())      # looked up when a build is needed, not before


def test_library_is_cached_by_source_hash(tmp_path, monkeypatch):
    # The baseline lane build only (TWIP_LANE_BUILDS, a cache key of its own): the caching is the
    # same for every choice of lane builds; the session's library has them all.
    import ctypes
    monkeypatch.setenv("TWIP_CACHE", str(tmp_path))
    every = native.library_path()
    monkeypatch.setenv("TWIP_LANE_BUILDS", "baseline")
    path = native.library_path()
    assert path.parent == tmp_path and not path.exists()
    assert (path != every) == (len(native.lane_builds()) > 1)
    native._build(path)
    assert path.is_file() and not list(tmp_path.glob("*.tmp"))
    assert native.library_path() == path
    assert ctypes.CDLL(str(path)).twip_rt_lanes_kernel() == 0        # the baseline kernel runs


@pytest.mark.parametrize("value, builds", [("", "every"), ("all", "every"), (" Baseline ", "first"),
                                           ("avx2", None), ("none", None)])
def test_lane_builds_are_chosen_by_twip_lane_builds(monkeypatch, value, builds):
    monkeypatch.setenv("TWIP_LANE_BUILDS", value)
    if builds is None:
        with pytest.raises(twip.BuildError, match=f"TWIP_LANE_BUILDS='{value}'.*'all'.*'baseline'"):
            native.chosen_lane_builds()
        return
    want = native.lane_builds() if builds == "every" else native.lane_builds()[:1]
    assert native.chosen_lane_builds() == want
    keys = native.prebuilt_keys()                  # a wheel's library holds every lane build
    monkeypatch.delenv("TWIP_LANE_BUILDS")
    assert native.prebuilt_keys() == keys


def test_statespace_and_nlsys_interop():
    plant = twip.Plant("nxtway-gs", "physics")
    sys_lin = plant.to_statespace()
    assert sys_lin.input_labels == ["V_L", "V_R"] and sys_lin.state_labels[2] == "theta_p"
    # python-control linearises the nonlinear compiled rhs numerically; the state space comes
    # from the generated linearisation (a different generated function): the two must agree.
    nl = control.nlsys(plant, None, states=6, inputs=2, outputs=6)
    numeric = control.linearize(nl, np.zeros(6), np.zeros(2))
    for got, want in ((sys_lin.A, numeric.A), (sys_lin.B, numeric.B)):
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6 * np.abs(want).max())
    # Away from upright the two differ (the model is nonlinear): the comparison can fail.
    tilted = control.linearize(nl, np.array([0, 0, 0.6, 0, 0, 0]), np.zeros(2))
    assert np.abs(tilted.A - sys_lin.A).max() > 1e-2 * np.abs(sys_lin.A).max()


def test_batch_of_robots_equals_single_runs():
    nominal = twip.load_robot("nxtway-gs")
    heavy = nominal.scaled({"body_mass": 1.3, "com_distance": 1.1})
    plants = [twip.Plant(nominal), twip.Plant(heavy)]
    ctrl = twip.SlidingMode.design(twip.Plant(nominal, "physics-linear"))
    x0 = np.array([[0, 0.1, 0, 0, 0, 0]] * 2)
    batch = simulate(plants, ctrl, x0, t_end=2.0)
    for i, p in enumerate(plants):
        np.testing.assert_array_equal(batch.x[i], simulate(p, ctrl, x0[i], t_end=2.0).x)
    assert not np.array_equal(batch.x[0], batch.x[1])


def test_non_finite_state_gives_zero_volts():
    from twip_codegen.model.native import control_step
    ctrl = twip.SlidingMode.design(twip.Plant("nxtway-gs", "physics-linear"))
    x = np.array([0, 0.1, np.nan, 0, 0, 0])
    u, sigma, status, _ = control_step(ctrl.law(), x)
    assert status == 1 and np.all(u == 0)
