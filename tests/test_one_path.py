"""One numerical path (issue 24): a study's figures on the lanes and twip_sin/twip_cos against
the former path (one trajectory at a time, libm's sin and cos).

The former path is rebuilt here: the same runtime library compiled with ``-DTWIP_SINCOS_LIBM``
(``generated/c/twip_sincos.h`` then maps twip_sin/twip_cos to libm's) and run with
``lanes=False``.  Stated tolerance: the fractions (stay up, settled, diverged) equal, the
continuous figures (peak tilt, control effort, chattering RMS) within 1e-9 relative, the
settling times within one control period, the sign-change counts within 1 %.
"""

from __future__ import annotations

import ctypes
import importlib

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.model import native
from twip_codegen.studies import robustness
from twip_codegen.studies.robustness import Study, run_study

simulate_module = importlib.import_module("twip_codegen.sim.simulate")   # the package exports the function

STUDY = dict(samples=16, spread=0.2, seed=11, t_end=3.0, push=(0.5, 0.5, 0.1), noise=(0, 0, 1e-4, 1e-3, 0, 0))


@pytest.fixture(scope="module")
def libm_library(tmp_path_factory):
    path = tmp_path_factory.mktemp("libm") / "libtwip-libm.so"
    # The former path is scalar (lanes=False below): the baseline lane build only.
    with pytest.MonkeyPatch.context() as m:
        m.setenv("TWIP_LANE_BUILDS", "baseline")
        native._build(path, extra=["-DTWIP_SINCOS_LIBM"])
    lib = ctypes.CDLL(str(path))
    for name, (args, res) in native._SIGNATURES.items():
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = args, res
    return lib


def _former_path(monkeypatch, lib):
    """simulate() on the libm library, one trajectory at a time."""
    original = simulate_module.simulate
    monkeypatch.setattr(simulate_module, "library", lambda: lib)
    monkeypatch.setattr(robustness, "simulate", lambda *a, **kw: original(*a, **{**kw, "lanes": False}))


def test_the_libm_build_is_the_former_path(libm_library):
    """The rebuilt library really uses libm: its sin differs from twip_sin somewhere in the last bit."""
    x = np.random.default_rng(2).uniform(-1.6, 1.6, 20000)
    s_new, c_new, s_old, c_old = (np.empty_like(x) for _ in range(4))
    p = native.as_double_ptr
    native.library().twip_rt_sincos(len(x), p(x), p(s_new), p(c_new))
    libm_library.twip_rt_sincos(len(x), p(x), p(s_old), p(c_old))
    np.testing.assert_array_equal(s_old, np.sin(x))
    assert np.any(s_new != s_old) or np.any(c_new != c_old)
    assert np.all(np.abs(s_new - s_old) <= np.spacing(np.abs(s_old)))


def test_a_study_agrees_with_the_former_scalar_libm_path(monkeypatch, libm_library):
    robot = twip.load_robot("nxtway-gs")
    new = run_study(robot, Study(**STUDY))
    with monkeypatch.context() as m:
        _former_path(m, libm_library)
        old = run_study(robot, Study(**STUDY))
    dt = 1.0 / Study(**STUDY).rate
    compared = differ = 0
    for a, b in zip(new["samples"], old["samples"]):
        for name in (k for k in a if isinstance(a[k], dict) and "fell" in a[k]):
            ra, rb = a[name], b[name]
            assert ra["fell"] == rb["fell"] and ra["settled"] == rb["settled"], (a["sample"], name)
            assert ra["diverged"] == rb["diverged"]
            for key in ("peak_tilt", "control_effort", "chattering_rms_above_cutoff"):
                differ += ra[key] != rb[key]
                assert ra[key] == pytest.approx(rb[key], rel=1e-9, abs=1e-300), (a["sample"], name, key)
            for key in ("position_settling_time", "angle_settling_time"):
                if np.isfinite(rb[key]):
                    assert abs(ra[key] - rb[key]) <= dt * (1 + 1e-9), (a["sample"], name, key)
                else:
                    assert ra[key] == rb[key]
            assert ra["chattering_sign_changes_per_s"] == pytest.approx(rb["chattering_sign_changes_per_s"],
                                                                         rel=1e-2, abs=1.0)
            compared += 1
    assert compared >= STUDY["samples"] * 3
    assert differ > 0                       # two computations (the last bits differ), not one
    for name, sa in new["summary"].items():
        for key in ("stay_up", "settle_within", "diverged"):
            assert sa[key] == old["summary"][name][key], (name, key)
