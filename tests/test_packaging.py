"""Where the data and the compiled runtime live, what a user is told when something is missing."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import twip_codegen as twip
from twip_codegen import extras, generated, native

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
    pyproject = (Path(__file__).resolve().parent.parent / "pyproject.toml").read_text()
    assert 'dynamic = ["version"]' in pyproject and 'attr = "twip_codegen.__version__"' in pyproject
