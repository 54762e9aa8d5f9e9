"""Start-up (issue 23): what ``import twip_codegen`` and the light commands load, and the
hand-written single-input pole placement that keeps python-control out of the design.

Speed itself is measured by ``make bench`` (its start-up table), not asserted here.
"""

from __future__ import annotations

import json
import subprocess
import sys

import control
import numpy as np
import pytest
import scipy.signal

from twip_codegen.control.surface import place_single_input

HEAVY = ("control", "matplotlib", "scipy.signal", "dask", "pandas")

PROBE = r"""
import contextlib, io, json, sys
{code}
print(json.dumps(sorted(m for m in sys.modules if m in {heavy!r} or m.split(".")[0] in {heavy!r})))
"""


def _loaded(code: str, tmp_path) -> list:
    out = subprocess.run([sys.executable, "-c", PROBE.format(code=code, heavy=HEAVY)], capture_output=True,
                         text=True, check=True, cwd=tmp_path)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("code", [
    "import twip_codegen",
    "from twip_codegen.cli import main\n"
    "with contextlib.redirect_stdout(io.StringIO()):\n    assert main(['robots']) == 0",
    "from twip_codegen.cli import build_parser\nbuild_parser()",
])
def test_light_paths_do_not_import_heavy_modules(code, tmp_path):
    assert _loaded(code, tmp_path) == []


@pytest.mark.parametrize("argv", [["robots"], ["robots", "--keys"], ["robots", "--template"]])
def test_twip_robots_runs_without_numpy(argv, tmp_path):
    # `twip robots` lists the presets from their TOML files: numpy is not imported at all.
    code = ("import contextlib, io, json, sys\nfrom twip_codegen.cli import main\n"
            f"with contextlib.redirect_stdout(io.StringIO()) as out:\n    assert main({argv!r}) == 0\n"
            "print(json.dumps([out.getvalue(), 'numpy' in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=tmp_path)
    text, numpy_loaded = json.loads(out.stdout.strip().splitlines()[-1])
    assert not numpy_loaded
    assert ("nxtway-gs" in text) if argv == ["robots"] else text.strip()
    # the same output as with numpy loaded first (the probe can fail)
    import contextlib
    import io

    from twip_codegen.cli import main
    with contextlib.redirect_stdout(io.StringIO()) as again:
        assert main(list(argv)) == 0
    assert again.getvalue() == text


def test_booleans_are_not_numbers_with_or_without_numpy():
    # checks.is_real and checks.whole refuse numpy's bool_ as they refuse bool (numpy loaded here).
    from twip_codegen.core import checks
    from twip_codegen.core.errors import InputError
    assert not checks.is_real(np.bool_(True)) and not checks.is_real(True)
    assert checks.is_real(np.float32(1.5)) and checks.is_real(np.int64(2)) and checks.is_real(3)
    with pytest.raises(InputError):
        checks.whole(np.bool_(True), "n")
    assert checks.whole(np.int64(4), "n") == 4


def test_the_probe_sees_a_heavy_import(tmp_path):
    # The check above can fail: a command that plots loads matplotlib, and the probe says so.
    assert "matplotlib" in _loaded("import matplotlib.figure", tmp_path)


def test_public_names_load_on_first_use():
    import twip_codegen as twip
    import twip_codegen.sim.simulate  # noqa: F401  (the module of that name: the function stays)
    from twip_codegen.model.plant import Plant
    from twip_codegen.sim.simulate import Result
    assert twip.Plant is Plant and twip.Result is Result and callable(twip.simulate)
    assert set(twip.__all__) <= set(dir(twip))
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        twip.nothing       # noqa: B018


def _random_pair(rng, n, sampled):
    A, b = rng.normal(size=(n, n)), rng.normal(size=n)
    if sampled:                               # a transition matrix at 1 kHz: close to I
        A, b = np.eye(n) + 1e-3 * A, 1e-3 * b
    return A, b


@pytest.mark.parametrize("sampled", [False, True])
@pytest.mark.parametrize("seed", range(6))
def test_single_input_placement_equals_python_control_and_scipy(seed, sampled):
    rng = np.random.default_rng(seed)
    n = 1 + seed % 4
    A, b = _random_pair(rng, n, sampled)
    wanted = [-1.0 - rng.uniform(), -2.0 + 1.5j, -2.0 - 1.5j, -3.0][:n] if n != 2 else [-1.5, -2.5]
    poles = np.exp(np.asarray(wanted) * 1e-3) if sampled else np.asarray(wanted)
    k = place_single_input(A, b, poles)
    ref = np.asarray(control.place(A, b.reshape(-1, 1), poles)).reshape(-1)
    scale = np.abs(ref).max()
    np.testing.assert_allclose(k, ref, rtol=1e-6, atol=1e-9 * scale)
    if n > 1:
        sp = scipy.signal.place_poles(A, b.reshape(-1, 1), poles).gain_matrix.reshape(-1)
        np.testing.assert_allclose(k, sp, rtol=1e-6, atol=1e-9 * scale)
    got = np.sort_complex(np.linalg.eigvals(A - np.outer(b, k)))
    np.testing.assert_allclose(got, np.sort_complex(poles), atol=1e-8 * max(1.0, np.abs(poles).max()))


def test_single_input_placement_refuses_an_uncontrollable_pair():
    A = np.diag([1.0, 2.0, 3.0])
    assert place_single_input(A, np.array([1.0, 1.0, 0.0]), [-1, -2, -3]) is None
    assert place_single_input(A, np.zeros(3), [-1, -2, -3]) is None
