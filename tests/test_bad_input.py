"""Hostile input to the command line: every case is one line on stderr, exit status 2, no traceback,
and nothing left behind (issue 13, parts 2, 4 and 5).

Each case runs in-process through ``twip_codegen.cli.main`` in a fresh folder that holds a few
prepared things to misuse: ``folder/`` (a folder), ``file`` (a text file), ``binary.toml`` (bytes
that are not text), ``user/`` (a folder with someone's own file) and robot files with values that
pass a type check but not a physical one.  ``{tmp}`` in an argument is that folder; ``{ro}`` is a
place that cannot be written (a read-only folder, or ``/sys`` when running as root, for whom
permission bits do not apply); ``{unreadable}`` a file that cannot be read.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen import cli
from twip_codegen.control import LQR, SlidingMode
from twip_codegen.core import checks
from twip_codegen.model.robot import PRESET_DIR
from twip_codegen.sim.simulate import simulate
from twip_codegen.studies import report, robustness

ROOT = os.geteuid() == 0 if hasattr(os, "geteuid") else False
FAST = ["--t-end", "0.1", "--rate", "100"]             # ten control periods
STUDY = ["robustness", "--samples", "1", "--t-end", "0.1", "--rate", "100"]

NOMINAL = Path(PRESET_DIR / "nxtway-gs.toml").read_text()


def _robot(text: str, **changes) -> str:
    lines = [line for line in text.splitlines() if line.split("=")[0].strip() not in changes]
    return "\n".join(lines + [f"{k} = {v}" for k, v in changes.items()]) + "\n"


@pytest.fixture
def place(tmp_path, monkeypatch):
    """A folder with things to misuse; the working directory during the case."""
    (tmp_path / "folder").mkdir()
    (tmp_path / "file").write_text("not a folder\n")
    (tmp_path / "binary.toml").write_bytes(bytes(range(256)) * 4)
    (tmp_path / "user").mkdir()
    (tmp_path / "user" / "notes.txt").write_text("someone's own file\n")
    (tmp_path / "true_limit.toml").write_text(_robot(NOMINAL, voltage_limit="true"))
    (tmp_path / "heavy.toml").write_text(_robot(NOMINAL, body_mass="1e308"))
    (tmp_path / "light.toml").write_text(_robot(NOMINAL, body_mass="1e-300"))
    (tmp_path / "bool_mass.toml").write_text(_robot(NOMINAL, body_mass="true"))
    (tmp_path / "surface_bool.toml").write_text(
        "C = [[1, 1, 1, 1, 0, 0], [0, 0, 0, 0, 2, 1]]\nreaching_gain = true\nboundary_layer = 0.4\n")
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.fixture
def read_only(tmp_path):
    """A folder nobody may write into (``/sys`` for root, who ignores permission bits)."""
    if ROOT:
        yield Path("/sys")
        return
    folder = tmp_path / "read-only"
    folder.mkdir()
    folder.chmod(0o555)
    yield folder
    folder.chmod(0o755)


@pytest.fixture
def unreadable(tmp_path):
    """A file that exists and cannot be read (``/proc/self/mem`` for root: reading it fails)."""
    if ROOT:
        yield Path("/proc/self/mem")
        return
    path = tmp_path / "secret.toml"
    path.write_text("body_mass = 1\n")
    path.chmod(0)
    yield path
    path.chmod(0o644)


def tree(folder: Path) -> dict:
    """Every path under ``folder`` with its size (files) or None (folders)."""
    return {p.relative_to(folder).as_posix(): (p.stat().st_size if p.is_file() else None)
            for p in sorted(folder.rglob("*"))}


def run(argv, capsys) -> tuple[int, str, str]:
    try:
        status = cli.main(argv)
    except SystemExit as exc:                  # argparse's own usage errors
        status = exc.code
    out = capsys.readouterr()
    return status, out.out, out.err


# (id, arguments, words the one line must contain).  Paths: see the module docstring.
CASES = [
    # Part 2: files and folders the user names.
    ("csv-missing-parent", ["simulate", *FAST, "--csv", "{tmp}/nonexistent/x.csv"], ["--csv", "does not exist"]),
    ("csv-is-folder", ["simulate", *FAST, "--csv", "{tmp}/folder"], ["--csv", "folder"]),
    ("csv-parent-is-file", ["simulate", *FAST, "--csv", "{tmp}/file/x.csv"], ["--csv", "is a file"]),
    ("csv-read-only", ["simulate", *FAST, "--csv", "{ro}/x.csv"], ["--csv", "cannot write"]),
    ("robot-is-folder", ["linearize", "--robot", "{tmp}/folder"], ["robot", "folder"]),
    ("robot-binary", ["linearize", "--robot", "{tmp}/binary.toml"], ["robot", "binary"]),
    ("robot-unreadable", ["linearize", "--robot", "{unreadable}"], ["robot", "cannot be read"]),
    ("surface-is-folder", ["simulate", *FAST, "--surface", "{tmp}/folder"], ["--surface", "folder"]),
    ("surface-binary", ["simulate", *FAST, "--surface", "{tmp}/binary.toml"], ["--surface", "binary"]),
    ("surface-unreadable", ["simulate", *FAST, "--surface", "{unreadable}"], ["--surface", "cannot be read"]),
    ("export-surface-folder", ["export", "--surface", "{tmp}/folder", "--out", "{tmp}/bundle"],
     ["--surface", "folder"]),
    ("distribution-is-folder", [*STUDY, "--distribution", "{tmp}/folder"], ["distribution", "folder"]),
    ("distribution-binary", [*STUDY, "--distribution", "{tmp}/binary.toml"], ["distribution", "binary"]),
    ("report-out-is-file", ["report", *FAST, "--out", "{tmp}/file"], ["--out", "is a file"]),
    ("report-out-missing-parent", ["report", *FAST, "--out", "{tmp}/no/such/report"], ["--out", "does not exist"]),
    ("report-out-read-only", ["report", *FAST, "--out", "{ro}/report"], ["--out", "cannot write"]),
    ("report-out-user-folder", ["report", *FAST, "--out", "{tmp}/user"], ["--out", "notes.txt", "--force"]),
    ("export-out-is-file", ["export", "--t-end", "0.1", "--out", "{tmp}/file"], ["--out", "is a file"]),
    ("export-out-missing-parent", ["export", "--t-end", "0.1", "--out", "{tmp}/no/such/bundle"],
     ["--out", "does not exist"]),
    ("export-out-read-only", ["export", "--t-end", "0.1", "--out", "{ro}/bundle"], ["--out", "cannot write"]),
    ("robustness-out-is-file", [*STUDY, "--out", "{tmp}/file"], ["--out", "is a file"]),
    ("robustness-out-missing-parent", [*STUDY, "--out", "{tmp}/no/such/study"], ["--out", "does not exist"]),
    ("robustness-out-user-folder", [*STUDY, "--out", "{tmp}/user"], ["--out", "notes.txt"]),
    # Part 4: no silent wrong answers.
    ("t-end-below-dt", ["simulate", "--t-end", "0.5", "--rate", "1.25"], ["--t-end", "shorter than one"]),
    ("t-end-not-multiple", ["simulate", "--t-end", "1.05", "--rate", "10"], ["--t-end", "whole", "1 s or 1.1 s"]),
    ("report-t-end-not-multiple", ["report", "--t-end", "1.05", "--rate", "10", "--out", "{tmp}/r"], ["whole number"]),
    ("export-t-end-not-multiple", ["export", "--t-end", "1.0005", "--out", "{tmp}/b"], ["--t-end", "whole number"]),
    ("robustness-t-end-not-multiple", ["robustness", "--samples", "1", "--t-end", "0.105", "--rate", "100"],
     ["t_end", "whole number"]),
    ("robot-voltage-limit-true", ["linearize", "--robot", "{tmp}/true_limit.toml"], ["voltage_limit", "number"]),
    ("robot-mass-true", ["linearize", "--robot", "{tmp}/bool_mass.toml"], ["body_mass", "not a number"]),
    ("robot-mass-1e308", ["linearize", "--json", "--robot", "{tmp}/heavy.toml"], ["body_mass", "kg", "allowed"]),
    ("robot-mass-1e-300", ["linearize", "--json", "--robot", "{tmp}/light.toml"], ["body_mass", "kg", "allowed"]),
    ("surface-reaching-gain-true", ["simulate", *FAST, "--surface", "{tmp}/surface_bool.toml"], ["reaching_gain"]),
    # Part 5: bounded memory and time; overflowing numbers.
    ("report-memory", ["report", "--t-end", "1000", "--rate", "10000", "--out", "{tmp}/r"], ["GB", "--t-end"]),
    ("robustness-t-end-1e9", ["robustness", "--t-end", "1e9"], ["t_end", "control periods"]),
    ("robustness-memory", ["robustness", "--t-end", "1e5"], ["GB"]),
    ("robustness-huge-samples", ["robustness", "--samples", "100000000000"], ["samples"]),
    ("robustness-many-samples", ["robustness", "--samples", "1000000000"], ["GB"]),
    ("simulate-t-end-1e308", ["simulate", "--t-end", "1e308", "--rate", "1000"], ["--t-end", "control periods"]),
    ("robustness-rate-inf", ["robustness", "--rate", "inf"], ["rate", "finite"]),
    ("robustness-rate-huge", ["robustness", "--rate", "1e300"], ["rate", "allowed"]),
    ("robustness-seed-negative", [*STUDY, "--seed", "-1"], ["seed", "-1"]),
    ("robustness-seed-huge", [*STUDY, "--seed", str(2**64)], ["seed"]),
    ("export-rate-inf", ["export", "--rate", "inf", "--out", "{tmp}/b"], ["--rate"]),
    ("robustness-scheduler-malformed", [*STUDY, "--scheduler", "not a scheduler::"], ["--scheduler"]),
]


@pytest.mark.parametrize("argv, words", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_and_leaves_nothing(argv, words, place, read_only, unreadable, capsys):
    argv = [a.format(tmp=place, ro=read_only, unreadable=unreadable) for a in argv]
    before = tree(place)
    status, out, err = run(argv, capsys)
    assert status == 2, (status, out, err)
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    for word in words:
        assert word in err, err
    assert tree(place) == before              # nothing written, nothing half-written


def test_unreachable_scheduler_is_one_line_within_the_timeout(place, capsys, monkeypatch):
    import time
    monkeypatch.setattr(robustness, "SCHEDULER_TIMEOUT", 2.0)
    t0 = time.monotonic()
    status, out, err = run([*STUDY, "--scheduler", "tcp://127.0.0.1:9"], capsys)   # discard port
    assert status == 2 and len(err.strip().splitlines()) == 1 and "--scheduler" in err, err
    assert time.monotonic() - t0 < 2.0 + 20.0      # the stated timeout plus start-up, not minutes


def test_an_unreachable_scheduler_leaves_no_half_made_client_behind():
    # A failed Client lives on in reference cycles; collected later from a thread that the next
    # Client is starting, its __del__ deadlocks with that Client (distributed's loop-runner lock).
    import gc

    from twip_codegen.core.errors import InputError
    from twip_codegen.studies.dask_runner import _client
    Client = pytest.importorskip("dask.distributed").Client
    gc.disable()                                   # only _client's own collection may run
    try:
        with pytest.raises(InputError, match="cannot reach a Dask scheduler"):
            _client("tcp://127.0.0.1:9", 0.5)
        assert not [o for o in gc.get_objects() if isinstance(o, Client)]
    finally:
        gc.enable()


def test_rhs_json_has_no_nan_or_infinity_tokens(capsys):
    status, out, err = run(["rhs", "--json", "--x", "0,0,0,1e200,0,1e200", "--u", "0,0"], capsys)
    assert status == 0, err

    def refuse(token):
        raise AssertionError(f"non-standard JSON token {token}")
    data = json.loads(out, parse_constant=refuse)
    assert data["status"] == "non-finite" and None in data["xdot"]


def test_simulate_reports_a_numeric_blow_up_as_diverged_not_fell(capsys):
    # An enormous but finite speed with theta_p = 0: the state overflows to inf/NaN while the robot
    # is upright; that is a blow-up of the numbers, not a fall.
    argv = ["simulate", "--controller", "none", "--x0", "0,1e307,0,0,0,1e307", *FAST]
    status, out, err = run([*argv, "--json"], capsys)
    assert status == 0, err
    data = json.loads(out, parse_constant=lambda t: pytest.fail(f"token {t}"))
    assert data["outcome"] == "diverged" and data["fell"] is True
    status, out, err = run(argv, capsys)
    assert "diverged" in out and "the robot fell" not in out


# The Python API: the same rules, with numpy scalars accepted as the real numbers they are.

@pytest.fixture(scope="module")
def design():
    return twip.Plant("nxtway-gs", "physics-linear")


@pytest.mark.parametrize("make, words", [
    (lambda p: SlidingMode.design(p, poles=(-1, -2 + 1j, -3)), ["conjugate", "-2+1j"]),
    (lambda p: SlidingMode.design(p, poles=(-1 + 1j, -1 + 1j, -3)), ["conjugate"]),
    (lambda p: LQR(p, u_max=math.nan), ["u_max", "nan", "not a number"]),
    (lambda p: LQR(p, u_max=-1), ["u_max", "> 0"]),
    (lambda p: LQR(p, u_max=True), ["u_max", "not a number"]),
    (lambda p: SlidingMode.design(p, u_max=math.nan), ["u_max"]),
    (lambda p: SlidingMode.design(p, reaching_gain=True), ["reaching_gain"]),
    (lambda p: simulate(p, LQR(p), np.zeros(6), 1.0, 1e-3, substeps=2**31), ["substeps", "allowed"]),
    (lambda p: simulate(p, LQR(p), np.zeros(6), 1.0, 1e-3, substeps=True), ["substeps"]),
    (lambda p: simulate(p, twip.ControlLaw(u_max=math.nan), np.zeros(6), 1.0, 1e-3), ["u_max", "nan"]),
    (lambda p: twip.ControlLaw(u_max=True), ["u_max", "not a number"]),
    (lambda p: simulate(p, LQR(p), np.zeros(6), 1.0, 1.5), ["shorter than one control period"]),
    (lambda p: simulate(p, LQR(p), np.zeros(6), 1.05, 0.1), ["whole number", "1 s or 1.1 s"]),
    (lambda p: simulate(p, LQR(p), np.zeros(6), 1e308, 1e-10), ["control periods"]),
])
def test_api_refuses_silent_wrong_answers(design, make, words):
    with pytest.raises(twip.InputError) as err:
        make(design)
    for word in words:
        assert word in str(err.value), str(err.value)


def test_api_accepts_numpy_scalars(design):
    ctrl = SlidingMode.design(design, reaching_gain=np.float32(0.171), boundary_layer=np.float64(0.4376),
                              u_max=np.int64(8))
    assert ctrl.u_max == 8.0 and ctrl.reaching_gain == pytest.approx(0.171, rel=1e-7)
    a = simulate(design, ctrl, np.zeros(6) + [0, 0.1, 0, 0, 0, 0], t_end=np.int64(1), dt=np.float32(1e-3),
                 substeps=np.int64(2))
    b = simulate(design, ctrl, [0, 0.1, 0, 0, 0, 0], t_end=1.0, dt=float(np.float32(1e-3)), substeps=2)
    np.testing.assert_array_equal(a.x, b.x)
    LQR(design, u_max=np.float32(8))
    study = robustness.Study(samples=np.int64(2), seed=np.int64(1), t_end=np.float32(0.5), rate=np.int64(100))
    study.validate(design.robot)


def test_complex_poles_in_conjugate_pairs_are_accepted(design):
    ctrl = SlidingMode.design(design, poles=(-3 + 1j, -3, -3 - 1j))
    np.testing.assert_allclose(np.sort_complex(np.round(ctrl.eigenvalues, 6)),
                               np.sort_complex([-3 - 1j, -3, -3 + 1j, -2]), atol=1e-6)


def test_the_manifest_bounds_every_parameter_and_the_presets_are_inside():
    from twip_codegen.model.generated import parameter_specs
    for spec in parameter_specs():
        assert 0 <= spec["minimum"] < spec["maximum"] < math.inf, spec
        assert (spec["minimum"] > 0) == (spec["constraint"] == "positive"), spec
    for name in twip.presets():
        robot = twip.load_robot(name)
        for spec in parameter_specs():
            assert spec["minimum"] <= robot.parameters[spec["key"]] <= spec["maximum"]


def test_every_robot_at_the_bounds_has_a_finite_model():
    """The corners of the allowed box (each parameter at its minimum or maximum, 200 random
    corners) give finite linear models: the bounds are what keeps the model from overflowing."""
    from twip_codegen.model.generated import parameter_specs
    from twip_codegen.model.robot import Robot, validate_parameters
    specs = parameter_specs()
    rng = np.random.default_rng(13)
    for _ in range(200):
        values = {s["key"]: s["minimum"] if pick else s["maximum"]
                  for s, pick in zip(specs, rng.integers(0, 2, len(specs)))}
        robot = Robot("corner", validate_parameters(values, "corner"))
        A, B = twip.Plant(robot, "physics").linearize()      # Plant refuses a non-finite model
        assert np.all(np.isfinite(A)) and np.all(np.isfinite(B))


def test_memory_estimates_scale_with_the_command():
    # Against peaks measured with /usr/bin/time -v (maximum resident set size) on `twip report`
    # with 4 comparison rows: 1.43 GB at --t-end 100 --dt 1e-4 (1e6 steps), 12.7 GB at --t-end 1000
    # --dt 1e-4 (issue 13); the kept results scale with the rows, the 150 MB interpreter does not.
    from twip_codegen.control import comparison_rows
    scale = len(comparison_rows()) / 4
    assert report.report_memory(1_000_000) == pytest.approx(0.15e9 + (1.43e9 - 0.15e9) * scale, rel=0.1)
    assert report.report_memory(10_000_000) == pytest.approx(0.15e9 + (12.7e9 - 0.15e9) * scale, rel=0.1)
    assert report.report_memory(20_000) < checks.MEMORY_BUDGET     # the default report runs
    study = robustness.Study()
    assert robustness.study_memory(study) < checks.MEMORY_BUDGET


@pytest.mark.parametrize("env, words", [
    ({"TWIP_CACHE": "{tmp}/file"}, ["TWIP_CACHE", "is a file"]),
    ({"TWIP_CACHE": "{tmp}/file/cache"}, ["TWIP_CACHE"]),
    ({"TWIP_CACHE": "{ro}/cache"}, ["TWIP_CACHE"]),
    ({"CC": "/nonexistent/cc"}, ["CC", "not an executable"]),
    ({"CC": "{tmp}/folder"}, ["CC", "not an executable"]),
], ids=["cache-is-file", "cache-under-file", "cache-read-only", "cc-missing", "cc-is-folder"])
def test_bad_build_environment_is_one_line(env, words, place, read_only):
    # In a fresh process: the library is built (and its cache folder made) at first use.
    import subprocess
    import sys
    full = dict(os.environ, TWIP_CACHE=str(place / "fresh-cache"))
    full.update({k: v.format(tmp=place, ro=read_only) for k, v in env.items()})
    before = tree(place)
    res = subprocess.run([sys.executable, "-m", "twip_codegen.cli", "linearize"], capture_output=True,
                         text=True, env=full, cwd=place)
    assert res.returncode == 2, res.stdout + res.stderr
    assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr
    for word in words:
        assert word in res.stderr, res.stderr
    assert {k: v for k, v in tree(place).items() if not k.startswith("fresh-cache")} == before
