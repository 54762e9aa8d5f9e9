"""CI step: the platform wheel, installed into a fresh virtual environment, works with no compiler.

Builds the sdist and, from it, the wheel once (scikit-build-core compiling the runtime library and the
one-state extension) from a copy of the checkout (derive/ and tests/ included in the copy, so that leaving them out of
the wheel is checked), installs it with the ``[plot]`` extra into a new venv (dependencies resolved
by pip from its declared ranges, pinned by constraints.txt, from pip's cache when warm) with ``CC``
unset and a PATH that holds no C compiler (the venv's bin and a folder of links to make, the ARM
cross-compiler and QEMU only), and, from a folder outside any checkout, runs the README's commands
and Python snippet.  The last test checks that nothing was compiled into the cache on the way.
One venv serves every step of this module.  Deselect with ``-m "not install"`` when iterating.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest

import twip_codegen as twip

from .conftest import require_tool, wait_for_prebuild

pytestmark = pytest.mark.install

ROOT = Path(__file__).resolve().parent.parent


def _run(cmd, cwd, env, timeout=900):
    proc = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)
    return proc


def _ok(proc):
    assert proc.returncode == 0, f"{proc.args}\nstdout:\n{proc.stdout[-3000:]}\nstderr:\n{proc.stderr[-3000:]}"
    return proc


HOST_COMPILERS = ("cc", "gcc", "clang", "c99", "tcc")
# What the no-compiler PATH holds beside the venv's bin: the firmware step's tools (its Makefile).
FIRMWARE_TOOLS = ("make", "arm-none-eabi-gcc", "arm-none-eabi-ld", "arm-none-eabi-nm", "arm-none-eabi-size",
                  "qemu-system-arm")


def _no_compiler_path(folder: Path, bin_dir: Path) -> str:
    """A PATH of the venv's bin and ``folder`` (links to the firmware tools that exist): no host C
    compiler on it (checked)."""
    folder.mkdir()
    for tool in FIRMWARE_TOOLS:
        found = shutil.which(tool)
        if found:
            (folder / tool).symlink_to(found)
    path = f"{bin_dir}{os.pathsep}{folder}"
    assert not [c for c in HOST_COMPILERS if shutil.which(c, path=path)], path
    return path


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """``(wheel, venv bin folder, folder outside the tree, environment)``: the environment has no
    ``CC`` and no host C compiler on its PATH."""
    require_tool("cc")            # building the wheel compiles (users of the wheel need none)
    require_tool("cmake")
    work = tmp_path_factory.mktemp("install")
    src = work / "src"
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "build", "dist", ".venv", "*.pyc")
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE", "constraints.txt", "CMakeLists.txt"):
        shutil.copy2(ROOT / name, src / name)
    for name in ("twip_codegen", "generated", "derive", "tests", "_build", "examples"):
        shutil.copytree(ROOT / name, src / name, ignore=ignore)
    # PYTHONDONTWRITEBYTECODE dropped: the venv's Python writes the bytecode of what it imports,
    # as a user's does, since pip does not compile the venv's packages (``--no-compile`` below).
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "TWIP_GENERATED", "VIRTUAL_ENV", "PYTHONHOME", "CC", "PYTHONDONTWRITEBYTECODE")}
    env.update(PIP_CONSTRAINT=str(ROOT / "constraints.txt"), PIP_DISABLE_PIP_VERSION_CHECK="1",
               TWIP_CACHE=str(work / "cache"), MPLBACKEND="Agg")
    # As a release is made: the sdist first, the platform wheel built from it (so the sdist builds).
    _ok(_run([sys.executable, "-m", "build", "--sdist", "--outdir", work / "sdist", src], work, env))
    (sdist,) = (work / "sdist").glob("twip_codegen-*.tar.gz")
    _ok(_run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", work / "dist", sdist], work, env))
    (wheel,) = (work / "dist").glob("twip_codegen-*.whl")
    # A venv without pip of its own (ensurepip would install one), filled by this pip (--python).
    _ok(_run([sys.executable, "-m", "venv", "--without-pip", work / "venv"], work, env))
    bin_dir = work / "venv" / "bin"
    env["PATH"] = _no_compiler_path(work / "tools", bin_dir)
    # --no-compile: pip byte-compiles none of the venv's packages (9 CPU-s of the suite for SciPy,
    # matplotlib, CasADi, ... of which the commands below import a part, compiled when imported).
    _ok(_run([sys.executable, "-m", "pip", "--python", bin_dir / "python", "install", "--quiet", "--no-compile",
              f"{wheel}[plot]"], work, env))
    outside = work / "user"
    outside.mkdir()
    wait_for_prebuild()             # this module's tests start before it (tests/conftest.py)
    return wheel, bin_dir, outside, env


def test_wheel_has_package_data_and_no_derive(installed):
    wheel = installed[0]
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert tops == {"twip_codegen", f"twip_codegen-{twip.__version__}.dist-info"}, tops
    assert not [n for n in names if n.startswith(("derive/", "tests/", "generated/"))]
    generated = {p.relative_to(ROOT / "generated").as_posix() for p in (ROOT / "generated").rglob("*") if p.is_file()}
    template_dir = ROOT / "twip_codegen" / "firmware" / "templates" / "firmware"
    templates = {p.name for p in template_dir.iterdir() if p.is_file()}
    assert {f"twip_codegen/_generated/{g}" for g in generated} <= set(names)
    assert {"manifest.json", "errata.json", "ERRATA.md", "MODEL.md", "c/twip_f32.c", "c/twip.h",
            "casadi/twip_dynamics.casadi"} <= generated
    assert {f"twip_codegen/firmware/templates/firmware/{t}" for t in templates} <= set(names)
    # The example scripts ship too (CMakeLists.txt; tests/test_examples.py runs them from the checkout).
    assert {f"twip_codegen/examples/{p.name}" for p in (ROOT / "examples").glob("*.py")} <= set(names)
    # The compiled part: the runtime library and the extension for this Python, with their keys.
    ext = sysconfig.get_config_var("EXT_SUFFIX")
    prebuilt = json.loads(zipfile.ZipFile(wheel).read("twip_codegen/_prebuilt/prebuilt.json"))
    assert prebuilt["library"]["file"] == "libtwip.so" and prebuilt["extension"]["file"] == f"_twip_fastcall{ext}"
    assert {f"twip_codegen/_prebuilt/{f}{s}" for f in ("libtwip.so", f"_twip_fastcall{ext}")
            for s in ("", ".sha256")} <= set(names)
    tag = f"cp{sys.version_info.major}{sys.version_info.minor}"
    assert f"-{tag}-{tag}-linux_" in wheel.name, wheel.name            # a platform wheel
    assert {"Makefile", "main.c", "check.py", "mps2-an386.ld", "startup.c", "twip_config.h"} <= templates
    assert "twip_codegen/model/csrc/runtime.c" in names and "twip_codegen/model/robots/nxtway-gs.toml" in names
    # Every file of the package folder, a new subpackage's too (pyproject.toml lists them by name).
    package = {f"twip_codegen/{p.relative_to(ROOT / 'twip_codegen').as_posix()}"
               for p in (ROOT / "twip_codegen").rglob("*")
               if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc"}
    assert package <= set(names), ("not in the wheel (see [tool.scikit-build] wheel.packages and "
                                   f"wheel.exclude in pyproject.toml): {sorted(package - set(names))}")
    assert f"twip_codegen-{twip.__version__}.dist-info/licenses/LICENSE" in names
    metadata = zipfile.ZipFile(wheel).read(f"twip_codegen-{twip.__version__}.dist-info/METADATA").decode()
    requires = [line for line in metadata.splitlines() if line.startswith("Requires-Dist:")]
    # Ranges for users, not the exact pins of constraints.txt.
    assert requires and not [r for r in requires if "==" in r.split(";")[0]], requires


def test_installed_package_is_used_and_derive_is_absent(installed):
    _, bin_dir, outside, env = installed
    code = ("import importlib.util, twip_codegen.model.generated as g, twip_codegen as t\n"
            "print(t.__file__); print(g.generated_dir()); print(importlib.util.find_spec('derive'))")
    lines = _ok(_run([bin_dir / "python", "-c", code], outside, env)).stdout.splitlines()
    venv = bin_dir.parent
    assert Path(lines[0]).is_relative_to(venv) and Path(lines[1]).is_relative_to(venv)
    assert lines[1].endswith("_generated") and lines[2] == "None"


def test_version_and_module_entry_point(installed):
    _, bin_dir, outside, env = installed
    assert _ok(_run(["twip", "--version"], outside, env)).stdout.strip() == f"twip {twip.__version__}"
    out = _ok(_run([bin_dir / "python", "-m", "twip_codegen", "robots"], outside, env)).stdout
    assert "nxtway-gs" in out


def test_simulate_json_equals_the_checkout(installed):
    _, _, outside, env = installed
    args = ["twip", "simulate", "--surface", "designed", "--json", "--t-end", "3"]   # the default is robust
    data = json.loads(_ok(_run(args, outside, env)).stdout)
    plant = twip.Plant("nxtway-gs")
    here = twip.simulate(plant, twip.SlidingMode.design(twip.Plant(plant.robot, "physics-linear")),
                         [0, 0.1, 0, 0, 0, 0], t_end=3.0)
    # Same sources, same compiler and flags: the installed runtime computes the same numbers.
    np.testing.assert_allclose(np.array(data["x"]), here.x, rtol=1e-12, atol=1e-15)
    assert data["fell"] is False


def test_report_from_outside_the_tree(installed):
    _, _, outside, env = installed
    _ok(_run(["twip", "report", "--t-end", "2", "--out", "r"], outside, env))     # packaging, not the study
    # Exactly the report's files (tests/test_report.py checks the folder rules with them).
    from twip_codegen.studies.report import report_files
    assert sorted(p.name for p in (outside / "r").iterdir()) == sorted(report_files())
    report = (outside / "r" / "report.md").read_text()
    assert "np.float64" not in report and "Initial state x0 = [0.0, 0.1, 0.0, 0.0, 0.0, 0.0]" in report
    for name in ("report.json", "position.png", "robot.gif"):
        assert (outside / "r" / name).stat().st_size > 1000, name
    assert "![robot.gif](robot.gif)" in report


def test_export_relative_out_runs_on_the_emulated_board(installed):
    _, _, outside, env = installed
    for tool in ("arm-none-eabi-gcc", "qemu-system-arm", "make"):
        require_tool(tool)
    # The command line: the default bundle, built and checked on QEMU (no host compiler).
    _ok(_run(["twip", "export", "--out", "fw"], outside, env))
    check = _ok(_run(["make", "-C", "fw", "run", "check"], outside, env))
    assert "PASS" in check.stdout
    out = _ok(_run(["twip", "export", "--precision", "float", "--out", "fw32", "--report"], outside, env))
    assert "instructions/call" in out.stdout


def test_readme_python_snippet_runs(installed):
    _, bin_dir, outside, env = installed
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("\n## Python\n"):]
    snippet = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    _ok(_run([bin_dir / "python", "-c", snippet], outside, env))


def test_missing_extra_is_one_line_naming_it(installed):
    _, _, outside, env = installed
    # [parallel] is not installed here: Dask is needed only for --workers.
    out = _run(["twip", "robustness", "--samples", "2", "--t-end", "1", "--workers", "1"], outside, env)
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "twip-codegen[parallel]" in out.stderr
    # Without --workers it needs nothing beyond the required dependencies.
    _ok(_run(["twip", "robustness", "--samples", "2", "--t-end", "1"], outside, env))


def test_broken_install_says_reinstall_not_make_derive(installed):
    _, bin_dir, outside, env = installed
    code = "import twip_codegen.model.generated as g; print(g.generated_dir())"
    data = Path(_ok(_run([bin_dir / "python", "-c", code], outside, env)).stdout.strip())
    manifest = data / "manifest.json"
    hidden = data / "manifest.json.hidden"
    manifest.rename(hidden)
    try:
        out = _run(["twip", "simulate", "--t-end", "1"], outside, env)
    finally:
        hidden.rename(manifest)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert "reinstall" in out.stderr and "make derive" not in out.stderr


def test_simulate_json_default(installed):
    _, _, outside, env = installed
    data = json.loads(_ok(_run(["twip", "simulate", "--json"], outside, env)).stdout)
    assert np.isfinite(np.array(data["x"])).all()


def test_a_changed_tree_falls_back_to_the_first_use_compile(installed, tmp_path):
    # TWIP_GENERATED with other C than the wheel's: its key differs, so the prebuilt library is
    # not used; here there is no compiler, so the fallback says so in one line.
    _, bin_dir, outside, env = installed
    code = "import twip_codegen.model.generated as g; print(g.generated_dir())"
    packaged = Path(_ok(_run([bin_dir / "python", "-c", code], outside, env)).stdout.strip())
    tree, same = tmp_path / "tree", tmp_path / "same"
    shutil.copytree(packaged, tree)
    shutil.copytree(packaged, same)
    twip_c = tree / "c" / "twip.c"
    twip_c.write_text(twip_c.read_text() + "\n/* a user's tree */\n")
    manifest = json.loads((tree / "manifest.json").read_text())
    manifest["files"]["c/twip.c"] = hashlib.sha256(twip_c.read_bytes()).hexdigest()
    (tree / "manifest.json").write_text(json.dumps(manifest))
    out = _run(["twip", "simulate", "--t-end", "0.1"], outside, {**env, "TWIP_GENERATED": str(tree)})
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert "no C compiler found" in out.stderr
    # The wheel's own tree, given as TWIP_GENERATED, has the wheel's key: no compiler needed.
    _ok(_run(["twip", "simulate", "--t-end", "0.1"], outside, {**env, "TWIP_GENERATED": str(same)}))


def test_the_prebuilt_files_were_used_and_nothing_was_compiled(installed):
    # Last in this module: every command above ran with no compiler and left no library in the cache.
    _, bin_dir, outside, env = installed
    code = ("from twip_codegen.model import native\n"
            "print(native.library()._name); print(native.fast_extension().__file__)")
    lines = _ok(_run([bin_dir / "python", "-c", code], outside, env)).stdout.splitlines()
    venv = bin_dir.parent
    assert [Path(p).parent.name for p in lines] == ["_prebuilt", "_prebuilt"], lines
    assert all(Path(p).is_relative_to(venv) for p in lines), lines
    cache = Path(env["TWIP_CACHE"])
    assert not (cache.exists() and [p.name for p in cache.iterdir() if ".so" in p.name]), list(cache.iterdir())
