"""Where the data and the compiled runtime live, what a user is told when something is missing."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

import twip_codegen as twip
from twip_codegen.core import extras
from twip_codegen.model import build, generated, native

from .conftest import require_tool


@pytest.fixture
def fresh_manifest():
    generated.manifest.cache_clear()
    yield
    generated.manifest.cache_clear()


def one_line(message: str) -> bool:
    return len(str(message).strip().splitlines()) == 1


def test_twip_generated_overrides_the_location(tmp_path, monkeypatch, fresh_manifest):
    copy = tmp_path / "tree"
    shutil.copytree(generated.generated_dir(), copy)
    monkeypatch.setenv("TWIP_GENERATED", str(copy))
    assert generated.generated_dir() == copy
    assert native.c_sources()[0].parent == copy / "c"
    (copy / "manifest.json").unlink()
    with pytest.raises(twip.BuildError, match="TWIP_GENERATED") as err:
        generated.manifest()
    assert one_line(err.value)


def test_checkout_hint_is_make_derive_and_installed_hint_is_reinstall(monkeypatch):
    monkeypatch.delenv("TWIP_GENERATED", raising=False)
    assert generated.in_checkout()          # the tests run from the checkout
    assert "make derive" in generated.regenerate_hint()
    monkeypatch.setattr(generated, "in_checkout", lambda: False)
    hint = generated.regenerate_hint()
    assert "reinstall" in hint and "derive" not in hint


def test_cache_honours_xdg_cache_home(tmp_path, monkeypatch):
    monkeypatch.delenv("TWIP_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert native.cache_dir() == tmp_path / "xdg" / "twip-codegen"
    assert native.library_path().parent == tmp_path / "xdg" / "twip-codegen"
    monkeypatch.setenv("TWIP_CACHE", str(tmp_path / "mine"))
    assert native.cache_dir() == tmp_path / "mine"


def test_unwritable_cache_is_one_line(tmp_path, monkeypatch):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("TWIP_CACHE", str(blocker / "cache"))   # (root ignores permission bits)
    with pytest.raises(twip.BuildError, match="TWIP_CACHE") as err:
        native._build(native.library_path())
    assert one_line(err.value) and str(blocker / "cache") in str(err.value)


def test_cc_that_does_not_exist_is_one_line(monkeypatch):
    monkeypatch.setenv("CC", "no-such-compiler-xyz")
    with pytest.raises(twip.BuildError, match="CC='no-such-compiler-xyz'") as err:
        native._build(native.library_path())
    assert one_line(err.value)


def test_cc_that_fails_is_one_line(tmp_path, monkeypatch):
    require_tool("false")
    monkeypatch.setenv("TWIP_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", "false")
    with pytest.raises(twip.BuildError, match="with false failed") as err:
        native._build(native.library_path())
    assert one_line(err.value) and not list(tmp_path.glob("*.tmp"))


def test_cc_with_flags_is_split_like_a_shell(tmp_path, monkeypatch):
    gcc = require_tool("gcc")
    monkeypatch.setenv("TWIP_CACHE", str(tmp_path))
    monkeypatch.setenv("TWIP_LANE_BUILDS", "baseline")     # every compile goes through $CC all the same
    monkeypatch.setenv("CC", f"{gcc} -DTWIP_UNUSED_MACRO=1")
    path = native.library_path()
    monkeypatch.setenv("CC", gcc)
    assert native.library_path() != path          # the flags are part of the cache key
    monkeypatch.setenv("CC", f"{gcc} -DTWIP_UNUSED_MACRO=1")
    native._build(path)
    assert path.is_file()


def test_missing_extra_names_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)     # import matplotlib -> ImportError
    monkeypatch.delitem(sys.modules, "matplotlib.figure", raising=False)
    with pytest.raises(twip.MissingExtraError, match=r"twip-codegen\[plot\]") as err:
        extras.require("matplotlib.figure", "plots")
    assert one_line(err.value) and isinstance(err.value, ImportError)


def test_report_without_matplotlib_is_one_line_before_simulating(tmp_path):
    code = ("import sys; sys.modules['matplotlib'] = None\n"
            "from twip_codegen.cli import main\n"
            f"sys.exit(main(['report', '--out', {str(tmp_path / 'r')!r}]))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and one_line(out.stderr), out.stderr
    assert "twip-codegen[plot]" in out.stderr and not (tmp_path / "r").exists()


def test_version_and_help_defaults():
    out = subprocess.run([sys.executable, "-m", "twip_codegen", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == f"twip {twip.__version__}"
    text = subprocess.run([sys.executable, "-m", "twip_codegen", "simulate", "--help"], capture_output=True,
                          text=True).stdout
    assert "duration, s (default: 10.0)" in text and "(default: physics)" in text
    assert "(default: None)" not in text and "(default: False)" not in text


def test_version_is_one_source():
    import tomllib
    pyproject = tomllib.loads((Path(__file__).resolve().parent.parent / "pyproject.toml").read_text())
    assert pyproject["project"]["dynamic"] == ["version"]
    assert pyproject["tool"]["scikit-build"]["metadata"]["version"] == {
        "provider": "scikit_build_core.metadata.regex", "input": "twip_codegen/__init__.py"}


def test_build_spec_is_native_py_run_without_the_package():
    # CMakeLists.txt runs _buildspec.py as a script (no package __init__, no TWIP_GENERATED): what
    # it prints is what model/build.py compiles at first use, file for file and flag for flag.
    root = Path(__file__).resolve().parent.parent
    script = str(root / "twip_codegen" / "_buildspec.py")
    # Neither the package's __init__ (its public names load the controllers) nor SciPy or python-control
    # may be needed.
    code = ("import runpy, sys\n"
            "for name in ('twip_codegen.control', 'scipy', 'control'): sys.modules[name] = None\n"
            f"sys.argv = [{script!r}, 'json']; runpy.run_path(sys.argv[0], run_name='__main__')\n")
    env = {**os.environ, "TWIP_GENERATED": "/nonexistent"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=root)
    assert out.returncode == 0, out.stderr
    spec = json.loads(out.stdout)
    flags = [f for f in native.CFLAGS if f != "-shared"]
    assert spec["runtime"]["sources"] == [p.as_posix() for p in native.c_sources()]
    assert spec["runtime"]["flags"] == flags + native._lane_defines(native.lane_builds())
    assert spec["lanes"]["builds"] == [native._lane_flags(b) for b in native.lane_builds()]
    assert spec["lanes"]["sources"] == [p.as_posix() for p in native.lane_sources()]
    assert spec["fastcall"] == {"sources": [p.as_posix() for p in native._fast_sources()], "flags": flags}
    assert "-O2" in flags and spec["include"] == (root / "generated" / "c").as_posix()


@pytest.fixture
def prebuilt_package(tmp_path, monkeypatch):
    """A package folder whose ``_prebuilt/`` holds this session's library and extension with the
    ``prebuilt.json`` and sidecars that ``_buildspec.py record`` writes; native looks there."""
    from twip_codegen import _buildspec
    lib, ext = Path(native.library()._name), native.fast_extension()
    if ext is None:
        pytest.skip("no extension here (no Python headers)")
    folder = tmp_path / "pkg" / "_prebuilt"
    folder.mkdir(parents=True)
    shutil.copy(lib, folder / "libtwip.so")
    shutil.copy(ext.__file__, folder / ("_twip_fastcall" + sysconfig.get_config_var("EXT_SUFFIX")))
    _buildspec.record(folder)
    monkeypatch.setattr(native, "files", lambda package: tmp_path / "pkg")
    return folder


def test_prebuilt_files_are_used_when_their_key_matches(prebuilt_package, capsys):
    assert native._prebuilt("library") == prebuilt_package / "libtwip.so"
    assert native._prebuilt("extension").parent == prebuilt_package
    assert capsys.readouterr().err == ""


def test_prebuilt_files_with_another_key_are_not_used(prebuilt_package, monkeypatch, capsys):
    record = json.loads((prebuilt_package / "prebuilt.json").read_text())
    record["library"]["key"] = "0" * 20                    # built from other sources
    (prebuilt_package / "prebuilt.json").write_text(json.dumps(record))
    assert native._prebuilt("library") is None and native._prebuilt("extension") is not None
    monkeypatch.setattr(build, "lane_builds", lambda: [["-O3"]])     # other flags in build.py
    assert native._prebuilt("extension") is not None and native.prebuilt_keys()["library"] != "0" * 20
    assert capsys.readouterr().err == ""


def test_a_damaged_prebuilt_library_is_one_line_and_not_used(prebuilt_package, capsys):
    with open(prebuilt_package / "libtwip.so", "r+b") as fh:
        fh.truncate(1000)
    assert native._prebuilt("library") is None
    err = capsys.readouterr().err
    assert one_line(err) and "damaged (1000 bytes" in err and "reinstall" in err


def test_no_prebuilt_folder_is_the_first_use_compile(tmp_path, monkeypatch):
    monkeypatch.setattr(native, "files", lambda package: tmp_path)
    assert native._prebuilt("library") is None and native._prebuilt("extension") is None
    (tmp_path / "_prebuilt").mkdir()
    (tmp_path / "_prebuilt" / "prebuilt.json").write_text("{not json")
    assert native._prebuilt("library") is None


def test_first_use_compile_says_what_it_does_on_a_terminal(tmp_path, monkeypatch):
    import io

    class Terminal(io.StringIO):
        def isatty(self):
            return True
    monkeypatch.setenv("TWIP_CACHE", str(tmp_path))
    monkeypatch.setattr(build, "_run_compiler", lambda cc, cmd: (_ for _ in ()).throw(twip.BuildError("stop")))
    monkeypatch.setattr(sys, "stderr", Terminal())
    with pytest.raises(twip.BuildError, match="stop"):
        native._build(native.library_path())
    said = sys.stderr.getvalue()
    assert one_line(said) and "twip: compiling the C of" in said and str(tmp_path) in said


def test_pythonpath_wins_over_the_editable_install(tmp_path):
    # make setup's editable install is a plain .pth (_build/backend.py): a copy of the package on
    # PYTHONPATH (how tests/mutation/run.py tests a mutant) is the one imported, not the checkout.
    root = Path(__file__).resolve().parent.parent
    shutil.copytree(root / "twip_codegen", tmp_path / "twip_codegen",
                    ignore=shutil.ignore_patterns("__pycache__"))
    out = subprocess.run([sys.executable, "-c", "import twip_codegen; print(twip_codegen.__file__)"],
                         capture_output=True, text=True, cwd=tmp_path.parent,
                         env={**os.environ, "PYTHONPATH": str(tmp_path)})
    assert out.returncode == 0, out.stderr
    assert Path(out.stdout.strip()) == tmp_path / "twip_codegen" / "__init__.py"


def test_build_time_self_test_passes_the_library_and_refuses_a_broken_one(tmp_path):
    # CMakeLists.txt runs this after linking: a failing library fails the wheel build.
    script = Path(__file__).resolve().parent.parent / "twip_codegen" / "_buildspec.py"
    lib = Path(native.library()._name)
    good = subprocess.run([sys.executable, str(script), "selftest", str(lib)], capture_output=True, text=True)
    assert good.returncode == 0 and good.stderr == "", good.stderr
    broken = tmp_path / "libtwip.so"
    broken.write_bytes(lib.read_bytes()[:1000])
    bad = subprocess.run([sys.executable, str(script), "selftest", str(broken)], capture_output=True, text=True)
    assert bad.returncode != 0 and "NaN-guard self-test" in bad.stderr and one_line(bad.stderr), bad.stderr
