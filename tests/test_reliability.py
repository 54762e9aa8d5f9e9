"""Reliability, round two (issue 22): no user file lost, no silent wrong answer, no crash from a
file on disk.  Each test names the class of the issue it covers and what happened before."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen import cli
from twip_codegen.core import files
from twip_codegen.core.errors import InputError
from twip_codegen.model import robot as twip_robot

NOMINAL = Path(twip_robot.PRESET_DIR / "nxtway-gs.toml").read_text()
FAST = ["--t-end", "0.05", "--rate", "100"]


def _robot(text: str, **changes) -> str:
    lines = [line for line in text.splitlines() if line.split("=")[0].strip() not in changes]
    return "\n".join(lines + [f"{k} = {v}" for k, v in changes.items()]) + "\n"


def _fails(capsys, args, *words) -> str:
    """The command exits 2 with one line on stderr holding every word in ``words``."""
    assert cli.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for word in words:
        assert word in err, err
    return err


# -- class 1: outputs destroy what is there -------------------------------------------------------

def test_design_out_keeps_a_users_file_named_like_the_old_temporary(tmp_path, monkeypatch, capsys):
    # Before: `design --out s.toml` wrote through a fixed s.toml.tmp, overwriting it.
    monkeypatch.chdir(tmp_path)
    Path("s.toml.tmp").write_text("mine\n")
    assert cli.main(["design", "--out", "s.toml", "--rate", "100"]) == 0
    assert Path("s.toml.tmp").read_text() == "mine\n"
    assert "C = " in Path("s.toml").read_text()
    assert sorted(os.listdir()) == ["s.toml", "s.toml.tmp"]


def test_outputs_refuse_a_fifo_and_a_device_saying_what_it_is(tmp_path, capsys):
    # Before: --csv / --mat renamed onto a FIFO (and, as root, onto /dev/null).
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    _fails(capsys, ["simulate", *FAST, "--csv", str(fifo)], "--csv", "FIFO")
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    _fails(capsys, ["simulate", *FAST, "--mat", "/dev/null"], "--mat", "character device")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    with pytest.raises(InputError, match="FIFO"):
        with files.atomic_file(fifo):
            pass


def test_output_through_a_symbolic_link_writes_its_target(tmp_path):
    # Before: the link was replaced by a regular file and its target left untouched.
    target = tmp_path / "data" / "run.csv"
    target.parent.mkdir()
    target.write_text("old\n")
    link = tmp_path / "run.csv"
    link.symlink_to(target)
    assert cli.main(["simulate", *FAST, "--csv", str(link)]) == 0
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert target.read_text().startswith("t,Xr")
    assert sorted(os.listdir(target.parent)) == ["run.csv"]


def test_outputs_follow_the_umask(tmp_path):
    # Before: every output 0600 and every folder 0700 whatever the umask.
    old = os.umask(0o027)
    try:
        files._UMASK = 0o027
        files.write_text(tmp_path / "a.txt", "x")
        with files.atomic_folder(tmp_path / "out") as out:
            (out / "f").write_text("y")
        files._UMASK = 0o022
        files.write_text(tmp_path / "b.txt", "x")
    finally:
        os.umask(old)
        files._UMASK = files._read_umask()
    assert stat.S_IMODE(os.stat(tmp_path / "a.txt").st_mode) == 0o640
    assert stat.S_IMODE(os.stat(tmp_path / "out").st_mode) == 0o750
    assert stat.S_IMODE(os.stat(tmp_path / "b.txt").st_mode) == 0o644


def test_every_output_is_checked_before_any_is_written(tmp_path, capsys):
    # Before: `--csv ok.csv --mat /missing/x.mat` wrote ok.csv, then failed.
    ok = tmp_path / "ok.csv"
    _fails(capsys, ["simulate", *FAST, "--csv", str(ok), "--mat", str(tmp_path / "missing" / "x.mat")],
           "--mat", "does not exist")
    assert not ok.exists()
    assert os.listdir(tmp_path) == []


def test_mat_output_is_atomic_and_complete(tmp_path):
    pytest.importorskip("scipy.io")
    from scipy.io import loadmat
    out = tmp_path / "r.mat"
    assert cli.main(["simulate", *FAST, "--mat", str(out)]) == 0
    assert "result" in loadmat(out)
    assert os.listdir(tmp_path) == ["r.mat"]


# -- class 2: silent wrong answers ----------------------------------------------------------------

@pytest.mark.parametrize("first", ["\ufeff0,0.5,0", "0,O.5,0"], ids=["bom", "typo"])
def test_a_first_line_that_fails_to_parse_is_not_a_header(tmp_path, first):
    # Before: a byte-order mark or a typo in the first number made the line a "header", dropped:
    # the schedule started at its second row (or was silently zero).
    from twip_codegen.sim.reference import load_schedule
    path = tmp_path / "s.csv"
    path.write_text(first + "\n2,0.5,0.1\n", encoding="utf-8")
    if "O" in first:
        with pytest.raises(InputError, match=r"s\.csv, line 1, field v: 'O\.5' is not a number"):
            load_schedule(path)
    else:
        s = load_schedule(path)
        assert s.t.tolist() == [0.0, 2.0] and s.v.tolist() == [0.5, 0.5]


def test_a_header_is_a_line_without_numbers_and_errors_name_the_line_and_field(tmp_path):
    from twip_codegen.sim.reference import load_schedule
    path = tmp_path / "s.csv"
    path.write_text("\ufefft,v,w\n# comment\n0,0,0\n1,0.2,x\n", encoding="utf-8")
    with pytest.raises(InputError, match=r"line 4, field w: 'x' is not a number \(in rad/s\)"):
        load_schedule(path)
    path.write_text("t,v,w\n0,0,0\n1,0.2,0.1\n")
    assert load_schedule(path).w.tolist() == [0.0, 0.1]
    path.write_text("t,v,1\n0,0,0\n")                       # a field is a number: not a header
    with pytest.raises(InputError, match="line 1, field time"):
        load_schedule(path)


@pytest.mark.parametrize("body, word", [("t = [0, true]\nv = [0, 1]\nw = [0, 0]\n", "t[1] = True"),
                                        ('t = [0, 1]\nv = [0, "1"]\nw = [0, 0]\n', "v[1] = '1'"),
                                        ("t = [0, 1]\nv = [0, [1]]\nw = [0, 0]\n", "v[1] = [1]"),
                                        ("t = [0]\nv = [0]\nw = [0]\nx = 1\n", "unknown key 'x'")])
def test_toml_schedule_values_are_strictly_typed(tmp_path, body, word):
    # Before: each was refused with a message naming no entry, or (an unknown key) ignored.
    from twip_codegen.sim.reference import load_schedule
    path = tmp_path / "s.toml"
    path.write_text(body)
    with pytest.raises(InputError, match=word.replace("[", r"\[").replace("]", r"\]")):
        load_schedule(path)


def test_report_samples_each_schedule_file_at_its_own_points(tmp_path):
    # Before: `report --v-ref v.csv --yaw-rate-ref w.csv` used v.csv's times only: w's turns vanished.
    from twip_codegen.studies.requests import report_schedule
    (tmp_path / "v.csv").write_text("t,v,w\n0,0.2,0\n4,0.2,0\n")
    (tmp_path / "w.csv").write_text("t,v,w\n0,0,0\n1,0,0\n1,0,0.5\n2,0,0.5\n3,0,0\n")
    s = report_schedule(str(tmp_path / "v.csv"), str(tmp_path / "w.csv"), 4.0)
    t = np.array([0.5, 1.0, 1.5, 2.5, 3.5])
    assert np.allclose(s.at("w", t), [0, 0.5, 0.5, 0.25, 0])
    assert np.allclose(s.at("w", [1.0], left=True), [0.0])        # the step stays a step
    assert np.allclose(s.at("v", t), 0.2)


def test_schedule_samples_are_evaluated_in_one_vectorised_call(monkeypatch):
    # Before: a Python call of Schedule.at per sample (53 us each); now one call; same values.
    from twip_codegen.sim.reference import Schedule, command_samples
    s = Schedule([0, 1, 1, 3], [0, 1, 2, 0], [0, 0, 0, 0])
    t = np.linspace(0, 4, 4001)
    slow = np.array([s.column("v")(tk) for tk in t])
    calls = []
    at = Schedule.at
    monkeypatch.setattr(Schedule, "at", lambda self, *a, **k: calls.append(1) or at(self, *a, **k))
    fast = command_samples(s.column("v"), t, "v_ref", "m/s")
    assert np.array_equal(fast, slow) and len(calls) == 1


def _stiff(tmp_path) -> Path:
    path = tmp_path / "stiff.toml"
    path.write_text(_robot(NOMINAL, name='"stiff"', floor_friction="1", motor_friction="0.3"))
    return path


def test_the_substep_bound_lies_inside_rk4s_stability_region():
    # The stated rule's bound (stability.RK4_BOUND) against |R(z)| <= 1 on the left half-disk,
    # computed here from the RK4 polynomial on a polar grid; and the region ends not far beyond.
    from twip_codegen.model.stability import RK4_BOUND
    r = np.linspace(0, RK4_BOUND, 300)[:, None]
    z = r * np.exp(1j * np.linspace(np.pi / 2, 3 * np.pi / 2, 2001))[None, :]
    gain = np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)
    assert gain.max() <= 1 + 1e-12
    assert abs(1 - 2.8 + 2.8**2 / 2 - 2.8**3 / 6 + 2.8**4 / 24) > 1     # -2.8 is outside


def test_a_stiff_robot_in_range_stays_up(tmp_path, capsys):
    # Before: floor_friction = 1, motor_friction = 0.3 made RK4 unstable at 1 substep
    # (|lambda| dt = 7.8) and the run was reported as a fall at 0.004 s.
    import json

    from twip_codegen.model.plant import Plant
    from twip_codegen.model.stability import RK4_BOUND, fastest_eigenvalue, rk4_substeps
    path = _stiff(tmp_path)
    plant = Plant(str(path))
    n = rk4_substeps(plant, 1e-3)
    assert fastest_eigenvalue(plant) * 1e-3 / n <= RK4_BOUND < fastest_eigenvalue(plant) * 1e-3 / (n - 1)
    assert cli.main(["simulate", "--robot", str(path), "--controller", "lqr", "--t-end", "2", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["outcome"] == "up" and not data["fell"] and data["substeps"] == n
    assert abs(data["final"]["theta_p"]) < 1e-3
    # forcing 1 substep: a numeric divergence, named so, not a fall
    assert cli.main(["simulate", "--robot", str(path), "--controller", "lqr", "--t-end", "0.1",
                     "--substeps", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["outcome"] == "diverged"


def test_robustness_and_report_tables_say_diverged(tmp_path):
    # Before: `diverged` existed in simulate only; robustness and the report called it "fell".
    from twip_codegen.control import LQR
    from twip_codegen.model.plant import Plant
    from twip_codegen.sim.metrics import response_metrics
    from twip_codegen.sim.simulate import simulate
    from twip_codegen.studies.report import _settling_cell
    plant = Plant(str(_stiff(tmp_path)))
    ctrl = LQR(Plant(plant.robot, "physics-linear"))
    res = simulate(plant, ctrl, [0, 0, 0.05, 0, 0, 0], t_end=0.1, dt=1e-3, substeps=1)
    metrics = response_metrics(res)
    assert res.fell and metrics["outcome"] == "diverged"
    assert _settling_cell(metrics, "angle") == "diverged"
    up = simulate(plant, ctrl, [0, 0, 0.05, 0, 0, 0], t_end=0.1, dt=1e-3)
    assert response_metrics(up)["outcome"] == "up"
    from twip_codegen.studies.robustness import summarize
    rows = [{"sample": 0, "lqr": {"fell": True, "diverged": True, "settled": False,
                                  "angle_settling_time": np.inf, "peak_tilt": 1.0, "control_effort": 1.0,
                                  "chattering_sign_changes_per_s": 0.0, "chattering_rms_above_cutoff": 0.0}}]
    assert summarize(rows, None)["lqr"]["diverged"] == 1.0


def test_a_surface_file_knows_its_robot_and_rate(tmp_path, capsys):
    # Before: a surface designed for one robot was used on another without a word.
    out = tmp_path / "s.toml"
    assert cli.main(["design", "--rate", "100", "--out", str(out)]) == 0
    text = out.read_text()
    assert 'robot = "nxtway-gs"' in text and "robot_hash = " in text
    other = _stiff(tmp_path)
    _fails(capsys, ["simulate", *FAST, "--robot", str(other), "--surface", str(out)],
           "designed for robot 'nxtway-gs'", "'stiff'")
    assert cli.main(["simulate", *FAST, "--surface", str(out)]) == 0          # its own robot
    capsys.readouterr()
    out.write_text(text.replace('robot_hash = "', 'robot_hash = "0'))
    _fails(capsys, ["simulate", *FAST, "--surface", str(out)], "hash")


def test_a_surface_files_voltage_limit_cannot_raise_the_robots(tmp_path):
    # Before: voltage_limit = 1e6 in the file overrode the robot's 8 V (14 V were applied).
    from twip_codegen.control.smc import load_surface
    from twip_codegen.model.plant import Plant
    path = tmp_path / "s.toml"
    path.write_text("C = [[1, 1, 1, 1, 0, 0], [0, 0, 0, 0, 2, 1]]\nvoltage_limit = 1e6\n")
    plant = Plant("nxtway-gs", "physics-linear")
    assert load_surface(str(path), plant).u_max == plant.robot.voltage_limit == 8.0
    path.write_text("C = [[1, 1, 1, 1, 0, 0], [0, 0, 0, 0, 2, 1]]\nvoltage_limit = 5\n")
    assert load_surface(str(path), plant).u_max == 5.0


def test_body_inertias_that_no_rigid_body_has_are_refused(tmp_path, capsys):
    # Before: body_roll_inertia = 1e4 was accepted and changed the turning results.
    bad = tmp_path / "bad.toml"
    bad.write_text(_robot(NOMINAL, body_roll_inertia="1e4"))
    _fails(capsys, ["simulate", *FAST, "--robot", str(bad)], "body_roll_inertia", "sum of the other two")
    bad.write_text(_robot(NOMINAL, wheel_inertia="3e-5"))     # axial 3e-5 > 2 * diametral 1.2e-5
    with pytest.raises(twip.RobotError, match="2 wheel_diametral_inertia"):
        twip.load_robot(str(bad))
    twip.load_robot("nxtway-gs")                              # the preset (roll < pitch + yaw) loads


@pytest.mark.parametrize("key", ["gravity", "gear_ratio", "zero"])
def test_a_distribution_on_an_unsampled_key_is_an_error(tmp_path, key):
    # Before: it was ignored without a word.
    from twip_codegen.control.smc_design import parameter_box
    from twip_codegen.model.plant import Plant
    from twip_codegen.model.robot import load_robot
    from twip_codegen.studies.robustness import Study
    robot = load_robot("nxtway-gs")
    if key == "zero":
        path = tmp_path / "z.toml"
        path.write_text(_robot(NOMINAL, motor_friction="0"))
        robot, key = load_robot(str(path)), "motor_friction"
    dist = {key: {"spread": 0.1}}
    with pytest.raises(InputError, match=f"distribution of {key}"):
        Study(samples=1, distributions=dist).validate(robot)
    with pytest.raises(InputError, match=f"distribution of {key}"):
        parameter_box(robot, 0.2, dist)
    assert Plant(robot)                                       # the robot itself is fine


# -- class 3 and 7: files on disk and the environment ---------------------------------------------

def _one_line_build_error(call, *words):
    with pytest.raises(twip.BuildError) as err:
        call()
    text = str(err.value)
    assert len(text.splitlines()) == 1, text
    for word in words:
        assert word in text, text
    return text


def test_a_damaged_cached_library_is_rebuilt_with_one_line(tmp_path, monkeypatch):
    # Before: a truncated library gave SIGBUS (exit 135, no message), a foreign file a traceback.
    import shutil
    import subprocess
    import sys

    from twip_codegen.model import native
    lib = native.library_path()
    # the session's cache holds an intact one (built here if another test of this worker removed it:
    # library() is memoised per process and would not look again)
    native._cached(lib, lambda: native._build(lib))
    assert native._damage(lib) is None
    cache = tmp_path / "cache"
    cache.mkdir()
    # It is damaged under the name of the baseline-only library (TWIP_LANE_BUILDS), which the
    # command then rebuilds: a quarter of the compile of every lane build.
    monkeypatch.setenv("TWIP_CACHE", str(cache))
    monkeypatch.setenv("TWIP_LANE_BUILDS", "baseline")
    copy = native.library_path()
    shutil.copy(lib, copy)
    shutil.copy(native._sidecar(lib), native._sidecar(copy))
    with open(copy, "r+b") as fh:
        fh.truncate(1000)
    assert "1000 bytes" in native._damage(copy)
    copy.write_bytes(b"\x7fELF" + bytes(lib.stat().st_size - 4))          # same size, foreign
    assert "SHA-256" in native._damage(copy)
    with open(copy, "r+b") as fh:
        fh.truncate(1000)
    env = {**os.environ, "TWIP_CACHE": str(cache), "TWIP_NO_EXTENSION": "1"}
    proc = subprocess.run([sys.executable, "-m", "twip_codegen", "simulate", "--t-end", "0.01"],
                          capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.strip().splitlines() == [f"twip: the cached {copy} is damaged (1000 bytes "
                                                f"instead of {lib.stat().st_size}); rebuilding it"]
    assert native._damage(copy) is None


def test_a_warm_cache_needs_no_compiler(monkeypatch):
    # Before: with no compiler (or the cache key's lookup failing) every command failed, calling
    # it "first use".
    from twip_codegen.model import native
    native.library()
    path = native.library_path()
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setattr(native.shutil, "which", lambda name: None)
    assert native.library_path() == path
    native._cached(path, lambda: pytest.fail("rebuilt an intact library"))


def test_cached_files_are_readable_by_others():
    # Before: cached libraries were 0711 (0700 umask-independent temporaries), no shared cache.
    from twip_codegen.model import native
    native.library()
    path = native.library_path()
    assert stat.S_IMODE(path.stat().st_mode) == files.mode(executable=True)
    assert stat.S_IMODE(native._sidecar(path).stat().st_mode) == files.mode()


def test_the_extension_falls_back_to_ctypes_when_it_cannot_be_built(tmp_path, monkeypatch):
    # Before: a read-only cache without the extension broke every command.
    from twip_codegen.model import native
    if native._python_include() is None:
        pytest.skip("no Python.h: the extension is never built here")
    monkeypatch.setenv("TWIP_CACHE", str(tmp_path))
    monkeypatch.delenv("TWIP_NO_EXTENSION", raising=False)
    native.fast_extension.cache_clear()

    def refuse(*args, **kwargs):
        raise twip.BuildError("TWIP_CACHE: cannot write the library into ...: read-only file system")
    monkeypatch.setattr(native, "_build", refuse)
    try:
        assert native.fast_extension() is None
    finally:
        native.fast_extension.cache_clear()


@pytest.fixture
def tree(tmp_path, monkeypatch):
    """A copy of the generated tree as TWIP_GENERATED, the manifest cache cleared around."""
    import shutil

    from twip_codegen.model.generated import generated_dir, manifest
    copy = tmp_path / "tree"
    shutil.copytree(generated_dir(), copy)
    monkeypatch.setenv("TWIP_GENERATED", str(copy))
    monkeypatch.setenv("TWIP_CACHE", str(tmp_path / "cache"))
    manifest.cache_clear()
    yield copy
    manifest.cache_clear()


def test_an_unlisted_header_in_the_generated_tree_cannot_shadow(tree, tmp_path):
    # Before: an extra c/math.h (redefining sin) passed the hash check and was compiled in.
    from twip_codegen.model import native
    (tree / "c" / "math.h").write_text('#error "an unlisted header was included"\n')
    native.verify_generated()                           # the listed files are all intact
    include = native._python_include()
    target = tmp_path / "ext.so"
    native._build(target, native._fast_sources(), ["-I", str(include)] if include else [])
    assert target.is_file() and native._damage(target) is None


@pytest.mark.parametrize("text, words", [("{not json", ["cannot be read as JSON"]),
                                         ("[1, 2]", ["a JSON list"]),
                                         ('{"parameters": []}', ["'state' is missing"]),
                                         (None, ["'files' is str"]),
                                         (None, ["has no 'name'"])], ids=["json", "list", "key", "type", "entry"])
def test_a_malformed_manifest_is_one_line(tree, text, words):
    # Before: four different tracebacks (JSONDecodeError, TypeError, KeyError, RuntimeError).
    import json

    from twip_codegen.model.generated import manifest
    if text is None:
        data = json.loads((tree / "manifest.json").read_text())
        if "files" in words[0]:
            data["files"] = "all"
        else:
            data["state"][0].pop("name")
        text = json.dumps(data)
    (tree / "manifest.json").write_text(text)
    _one_line_build_error(manifest, "manifest.json", *words)


def test_a_fast_math_cc_keeps_the_nan_guard(tmp_path, monkeypatch):
    # Before: CC="cc -ffast-math" removed the guard (u = [8, nan], status OK), and the self-test
    # refused that library.  The guard now tests the bits (twip_all_finite), which -ffast-math keeps:
    # the library passes its NaN-guard self-test and enters the cache.
    from twip_codegen.model import native
    monkeypatch.setenv("TWIP_CACHE", str(tmp_path))
    monkeypatch.setenv("TWIP_LANE_BUILDS", "baseline")       # the guard is the scalar law's
    monkeypatch.setenv("CC", f"{native._compiler()[0]} -ffast-math")
    native._build(native.library_path())
    assert os.listdir(tmp_path) != []


def test_a_library_whose_nan_guard_is_broken_is_refused(tmp_path):
    # The self-test itself, on a stand-in library whose control call ignores a NaN state.
    import subprocess

    from twip_codegen.core.errors import BuildError
    from twip_codegen.model import build
    src = tmp_path / "broken.c"
    src.write_text("void twip_rt_control(int n, const void *c, int cs, void *s, const double *x, double *u,\n"
                   "                     double *sigma, int *status) {\n"
                   "    (void)n; (void)c; (void)cs; (void)s; (void)x; (void)sigma;\n"
                   "    u[0] = 8; u[1] = x[2]; status[0] = 0;\n}\n")
    lib = tmp_path / "broken.so"
    cc = build._compiler()
    subprocess.run([*cc, "-shared", "-fPIC", str(src), "-o", str(lib)], check=True)
    with pytest.raises(BuildError, match="NaN-guard self-test") as err:
        build._self_test(lib, cc)
    assert "nan" in str(err.value) and "\n" not in str(err.value)


def test_a_robot_name_cannot_inject_c_into_the_firmware_bundle(tmp_path):
    # Before: a robot name with */ was pasted into a C comment of twip_config.h (#error injected).
    import json
    import subprocess

    from twip_codegen.model.native import _compiler
    name = 'evil */ #error injected\n#define sin cos /* x'
    robot = tmp_path / "evil.toml"
    robot.write_text(_robot(NOMINAL, name=json.dumps(name)))
    out = tmp_path / "bundle"
    assert cli.main(["export", "--robot", str(robot), "--controller", "lqr", "--t-end", "0.1",
                     "--out", str(out)]) == 0
    config = (out / "twip_config.h").read_text()
    head = config[: config.index("*/") + 2]                 # the first comment, as the compiler sees it
    assert "#error" in head and "#define sin" in head and "\n#define" not in head
    proc = subprocess.run([*_compiler(), "-E", "-I", str(out), str(out / "twip_config.h")],
                          capture_output=True, text=True)
    assert proc.returncode == 0 and "injected" not in proc.stderr, proc.stderr
    assert json.loads((out / "manifest.json").read_text())["robot"] == name    # kept exactly


# -- class 5: the Python API ----------------------------------------------------------------------

def test_control_step_checks_its_array_sizes():
    # Before: it read and wrote past its arrays (a segfault with an ismc law and a short state).
    from twip_codegen.control import IntegralSlidingMode, SlidingMode
    from twip_codegen.model import native
    law = IntegralSlidingMode(SlidingMode.design(twip.Plant("nxtway-gs", "physics-linear")), 1e-3).law()
    _, _, _, state = native.control_step(law, np.zeros((2, 6)))
    for kwargs, word in ((dict(x=np.zeros((5, 6)), state=state), "at least 5 ControllerState"),
                         (dict(x=np.zeros(3)), r"shape \(6,\) or \(N, 6\)"),
                         (dict(x=np.zeros(6), reference=np.zeros(3)), r"reference must have shape \(8,\)"),
                         (dict(x=np.zeros((2, 6)), state=np.zeros(2)), "ctypes array")):
        with pytest.raises(InputError, match=word):
            native.control_step(law, **kwargs)
    u, _, status, _ = native.control_step(law, np.zeros((2, 6)), state=state)     # its own state
    assert u.shape == (2, 2) and list(status) == [0, 0]


def test_numpy_numbers_pass_and_booleans_and_text_do_not():
    # Before: rate=np.int64(1000) was refused by SlidingMode.robust; rate=True, voltage_limit=True,
    # voltage_limit='8' and v_ref=True were accepted (as 1 Hz, 1 V, 8 V, 1 m/s); x0 of text gave a
    # ValueError, omega='1' a TypeError.
    from twip_codegen.control import LQR, SlidingMode
    from twip_codegen.sim.simulate import simulate
    design, plant = twip.Plant("nxtway-gs", "physics-linear"), twip.Plant("nxtway-gs")
    robust = SlidingMode.robust(design, rate=np.int64(1000), voltage_limit=np.float32(8))
    assert robust.rate == 1000.0 and robust.u_max == 8.0
    for kwargs, word in ((dict(rate=True), "rate = True"), (dict(voltage_limit=True), "voltage_limit = True"),
                         (dict(voltage_limit="8"), "voltage_limit = '8'"), (dict(samples=True), "samples")):
        with pytest.raises(InputError, match=word):
            SlidingMode.robust(design, **kwargs)
    lqr = LQR(design)
    for kwargs, word in ((dict(v_ref=True), "v_ref = True"), (dict(x0="abc"), "x0 = 'abc' is text"),
                         (dict(x0=[True] * 6), "booleans")):
        args = {"x0": np.zeros(6), "t_end": 0.01, **kwargs}
        with pytest.raises(InputError, match=word):
            simulate(plant, lqr, **args)
    with pytest.raises(InputError, match="omega = '1'"):
        twip.Plant("nxtway-gs", "paper", omega="1")
    with pytest.raises(InputError, match="booleans"):
        plant.rhs([True] * 6, [0, 0])


# -- class 4: documented uses refused --------------------------------------------------------------

def test_bundle_check_ignores_rounding_noise_of_a_zero_column(tmp_path):
    # Before: a column zero up to rounding (1e-17) was scaled by a 1e-9 floor: a correct double
    # bundle failed `make check` (2e-8 > 1e-9).
    import json
    import shutil
    import subprocess
    import sys

    from twip_codegen.firmware.export import TEMPLATES
    shutil.copy(TEMPLATES / "check.py", tmp_path / "check.py")
    (tmp_path / "manifest.json").write_text(json.dumps({"tolerance": 1e-9}))
    head = "t,Xr,delta\n"
    (tmp_path / "expected.csv").write_text(head + "0,0.1,1e-17\n0.01,0.2,-2e-17\n")
    (tmp_path / "run.csv").write_text(head + "0,0.1,3e-17\n0.01,0.2,0\n")
    run = [sys.executable, str(tmp_path / "check.py"), str(tmp_path / "run.csv"), str(tmp_path / "expected.csv")]
    proc = subprocess.run(run, capture_output=True, text=True)
    assert proc.returncode == 0 and "PASS" in proc.stdout, proc.stdout
    (tmp_path / "run.csv").write_text(head + "0,0.1,1e-6\n0.01,0.2,0\n")     # a real error still fails
    assert subprocess.run(run, capture_output=True, text=True).returncode == 1


def test_the_rates_table_takes_a_sampled_surface_file_at_its_own_rate(tmp_path):
    # Before: `report --surface FILE` refused every sampled surface file (the rates table designs
    # for 1000, 500 and 200 Hz, and a file holds at one).
    from twip_codegen.studies.comparison import run_rates
    out = tmp_path / "s500.toml"
    assert cli.main(["design", "--rate", "500", "--out", str(out)]) == 0
    rates = run_rates(twip.load_robot("nxtway-gs"), np.zeros(6) + [0, 0, 0.05, 0, 0, 0], str(out), t_end=0.1)
    rows = {rate: set(r) for rate, r in rates["controllers"].items()}
    assert "smc-s500" in rows["500"] and "smc-s500" not in rows["1000"] | rows["200"]
    assert rows["1000"] - {"smc-robust"} >= rows["500"] - {"smc-s500"}


def test_robustness_out_accepts_its_own_earlier_output(tmp_path, capsys):
    # Before: its own fractions.png was "foreign": a second run into the same --out was refused.
    out = tmp_path / "study"
    args = ["robustness", "--samples", "1", "--t-end", "0.1", "--rate", "100", "--out", str(out)]
    assert cli.main(args) == 0
    assert (out / "fractions.png").is_file()
    assert cli.main(args) == 0, capsys.readouterr().err


# -- class 6: resources ----------------------------------------------------------------------------

def test_simulate_estimates_its_memory_before_the_work(capsys):
    # Before: `simulate --json --t-end 3000` peaked at 4 GB with no estimate.
    from twip_codegen.core.resources import simulate_memory
    _fails(capsys, ["simulate", "--json", "--t-end", "3000"], "would hold about 4.", "--csv instead")
    assert simulate_memory(3_000_000, json=True) > 4e9 > simulate_memory(3_000_000, json=False)
    assert simulate_memory(10, reference=True) > simulate_memory(10)


def test_workers_are_bounded_and_counted_in_the_memory_estimate(capsys):
    # Before: --workers 1024 was accepted, with no per-worker memory in the estimate.
    from twip_codegen.core.resources import WORKER_BYTES
    from twip_codegen.studies.robustness import Study, max_workers, study_memory
    _fails(capsys, ["robustness", "--workers", "1024", "--samples", "1", "--t-end", "0.1"],
           "workers = 1024", f"1 to {max_workers()}")
    study = Study(samples=1, t_end=0.1, rate=100)
    assert study_memory(study, workers=4) - study_memory(study, workers=None) >= 4 * WORKER_BYTES


@pytest.mark.parametrize("option", ["--robot", "--v-ref", "--surface"])
def test_a_fifo_input_is_refused_without_blocking(tmp_path, capsys, option):
    # Before: input files were read whole with no type check: a FIFO blocked forever.
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)
    _fails(capsys, ["simulate", *FAST, option, str(fifo)], "FIFO", "not a regular file")


def test_an_input_file_beyond_the_size_limit_is_refused(tmp_path, monkeypatch):
    from twip_codegen.sim.reference import load_schedule
    path = tmp_path / "big.csv"
    path.write_text("0,0,0\n" * 100)
    monkeypatch.setattr(files, "MAX_INPUT_BYTES", 100)
    with pytest.raises(InputError, match="600 bytes, more than the 100 bytes"):
        load_schedule(path)


@pytest.mark.parametrize("case", ["lqr-Q", "smc-C", "controller-None", "disturbance", "noise", "robust-x0",
                                  "study-x0", "scaled", "control_step-law"])
def test_api_entry_points_raise_one_clear_error(case):
    # Before: ValueError (could not convert string to float), AttributeError ('NoneType' object
    # has no attribute 'law' / 'to_struct') or TypeError (can't multiply sequence) instead.
    from twip_codegen.control import LQR, SlidingMode
    from twip_codegen.model import native
    from twip_codegen.sim.simulate import simulate
    from twip_codegen.studies.robustness import Study, run_study
    design, plant = twip.Plant("nxtway-gs", "physics-linear"), twip.Plant("nxtway-gs")
    calls = {
        "lqr-Q": lambda: LQR(design, Q="x"),
        "smc-C": lambda: SlidingMode(design, "x", 1, 1),
        "controller-None": lambda: simulate(plant, None, np.zeros(6), t_end=0.01),
        "disturbance": lambda: simulate(plant, LQR(design), np.zeros(6), t_end=0.01, disturbance="x"),
        "noise": lambda: simulate(plant, LQR(design), np.zeros(6), t_end=0.01, noise="x"),
        "robust-x0": lambda: SlidingMode.robust(design, x0="abc"),
        "study-x0": lambda: run_study(twip.load_robot("nxtway-gs"),
                                      Study(samples=1, t_end=0.05, rate=100, x0="abcdef")),
        "scaled": lambda: twip.load_robot("nxtway-gs").scaled({"body_mass": "x"}),
        "control_step-law": lambda: native.control_step(None, np.zeros(6)),
    }
    with pytest.raises(twip.TwipError) as err:
        calls[case]()
    assert len(str(err.value).splitlines()) == 1


def test_sampled_robots_of_a_3d_study_are_rigid_bodies():
    # Before: the 3-D inertias were scaled independently of the planar ones: with +-20 %, 64 of
    # 100 samples around the NXTway-GS were no rigid body (mostly a wheel's axial inertia above
    # twice its diametral one, the nominal being a disc's equality).
    from twip_codegen.model.robot import inertias_consistent, load_robot
    from twip_codegen.studies.robustness import Study, run_batch
    robot = load_robot("nxtway-gs")
    study = Study(samples=20, t_end=0.02, rate=100, model="physics-3d")
    outcomes = run_batch(robot, study, {}, list(range(20)))
    for out in outcomes:
        params = {k: robot.parameters[k] * f for k, f in out["factors"].items()}
        assert inertias_consistent(params), out["sample"]
    # the planar factors do not depend on the redraws: the same as a planar study's
    planar = run_batch(robot, Study(samples=20, t_end=0.02, rate=100), {}, list(range(20)))
    assert all(a["factors"]["body_mass"] == b["factors"]["body_mass"] for a, b in zip(outcomes, planar))


def test_a_planar_study_never_refuses_a_sample_for_its_3d_inertias():
    # Sample 792 of `twip robustness --samples 1000 --spread 0.2 --seed 11` has wheel_inertia near
    # +20 %, which no diametral inertia in the box can match (a disc's axial <= 2 diametral): a
    # planar study, which never reads the 3-D inertias, refused the whole run for it.
    from twip_codegen.model.robot import inertias_consistent, load_robot
    from twip_codegen.studies.robustness import Study, run_batch
    robot = load_robot("nxtway-gs")
    study = Study(samples=1000, spread=0.2, seed=11, t_end=0.02, rate=100)
    (out,) = run_batch(robot, study, {}, [792])
    assert not inertias_consistent({k: robot.parameters[k] * f for k, f in out["factors"].items()})
    with pytest.raises(twip.InputError, match="sample 792"):
        run_batch(robot, Study(samples=1000, spread=0.2, seed=11, t_end=0.02, rate=100, model="physics-3d"),
                  {}, [792])
