"""Compiling the generated C in the tests: the shim libraries of the prepared-path tests and the
lane builds of ``twip_lanes.c``, each made once per test process.

``shim_library`` serves tests/test_codegen.py (``physics``) and tests/test_model3d_prepared.py
(``physics-3d``): a C shim of ``full_*`` and ``prepared_*`` functions over the same arguments,
linked with the generated C of one precision, which ``scalar_objects`` compiles once per process
for every shim and C program of the tests.  ``sanitized_objects`` (the generated C of one
precision under ASan and UBSan) serves the C programs of tests/test_codegen.py and
tests/test_controllers.py.  ``lane_objects`` serves the tests that need ``twip_lanes.c``
(tests/test_codegen.py, tests/test_lane_laws.py) or ``twip_lanes_3d.c``
(tests/test_model3d_prepared.py) in every build of :func:`twip_codegen.model.native.lane_builds` (GCC's
vectorisation report and the objects): under xdist the runtime library's own objects, which the
session's prebuild keeps (tests/conftest.py), else compiled here.  The tests that use the
``sanitized_objects`` or ``lane_objects`` fixtures are in one xdist group (tests/conftest.py),
so that a compile the prebuild did not make is made once.
"""

from __future__ import annotations

import atexit
import ctypes
import shutil
import subprocess
import tempfile
from functools import lru_cache
from pathlib import Path

from twip_codegen.model import native
from twip_codegen.model.generated import generated_dir

from .conftest import require_tool

C_DIR = generated_dir() / "c"
STRICT = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror"]
SOURCES = {"double": ["twip_cas.c", "twip.c"], "float": ["twip_f32_cas.c", "twip_f32.c"]}


def sanitize_flags(precision: str) -> list[str]:
    """The flags of the sanitized builds of the generated C (ASan, UBSan, warnings as errors)."""
    return [*STRICT, "-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
            *(["-DTWIP_TEST_F32"] if precision == "float" else []), "-I", str(C_DIR)]


def run(cmd, **kw):
    """Run ``cmd``; its output, after asserting that it succeeded."""
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    assert proc.returncode == 0, f"{' '.join(map(str, cmd))}\n{proc.stdout}\n{proc.stderr}"
    return proc


@lru_cache(maxsize=None)
def scalar_objects(precision: str) -> tuple[str, ...]:
    """The generated C of ``precision`` (``SOURCES``) compiled once per test process with the
    runtime library's flags (``native.CFLAGS`` without ``-shared``: -O2, -ffp-contract=off, -fPIC)
    and strictly (``STRICT``: warnings are errors, flags that do not change the code): the object
    files, which every shim library and C program of the tests links (a private folder, removed
    at exit); tests/test_codegen.py's strict -O2 compile of these sources."""
    cc = require_tool("gcc")
    folder = tempfile.mkdtemp(prefix=f"twip-scalar-{precision}-")
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    objects = []
    for src in SOURCES[precision]:
        objects.append(str(Path(folder) / f"{Path(src).stem}.o"))
        run([cc, *(f for f in native.CFLAGS if f != "-shared"), *STRICT, "-I", str(C_DIR), "-c", str(C_DIR / src),
             "-o", objects[-1]])
    return tuple(objects)


def shim_library(template: str, stem: str, tmp: str, precision: str) -> ctypes.CDLL:
    """``template`` (C, formatted with ``real``, ``pre`` (``twip_`` or ``twip_f32_``) and ``h``
    (its header)) compiled at -O2 and linked with the generated C of ``precision``
    (:func:`scalar_objects`) into ``tmp/lib<stem>_<precision>.so``."""
    real, pre, h = (("double", "twip_", "twip.h") if precision == "double"
                    else ("float", "twip_f32_", "twip_f32.h"))
    shim = Path(tmp) / f"{stem}_{precision}.c"
    shim.write_text(template.format(real=real, pre=pre, h=h))
    return ctypes.CDLL(str(link_shim(shim, Path(tmp) / f"lib{stem}_{precision}.so", precision)))


def link_shim(shim: Path, so: Path, precision: str) -> Path:
    """The C file ``shim`` compiled with the runtime library's flags and linked with the generated C
    of ``precision`` (:func:`scalar_objects`) into the shared library ``so``."""
    cc = require_tool("gcc")
    run([cc, *native.CFLAGS, "-I", str(C_DIR), str(shim), *scalar_objects(precision), "-lm", "-o", str(so)])
    return so


@lru_cache(maxsize=None)
def lane_objects(folder: str, prebuilt: str = "", source: str = "twip_lanes.c"
                 ) -> tuple[tuple[tuple[str, ...], Path, str], ...]:
    """``source`` (a file of :func:`native.lane_sources`) in every build of :func:`native.lane_builds`,
    with the build's flags (``native._lane_flags``, its renaming ``-D``s included, as the runtime
    library has it), strictly (``STRICT``: warnings are errors) and with GCC's report of the
    vectorised loops: ``(flags, object, report)`` for each build, in order.

    The objects of the runtime library itself when the session's prebuild (tests/conftest.py)
    kept them in ``prebuilt`` (``native._build``'s ``keep_lanes``, compiled with these report
    flags); else (a run without xdist, a warm cache, a prebuild that failed) compiled here
    into ``folder``, with the same flags."""
    stem = Path(source).stem
    builds = native.lane_builds()
    kept = [(Path(prebuilt) / f"{stem}{n}.o", Path(prebuilt) / f"{stem}{n}.txt") for n in range(len(builds))]
    if prebuilt and native.chosen_lane_builds() == builds and all(o.exists() and t.exists() for o, t in kept):
        return tuple((tuple(flags), obj, text.read_text()) for flags, (obj, text) in zip(builds, kept))
    cc = require_tool("gcc")
    out = []
    for n, flags in enumerate(builds):
        obj = Path(folder) / f"{stem}{n}.o"
        proc = run([cc, *native._lane_flags(flags), *STRICT, "-fopt-info-vec-optimized", "-I", str(C_DIR), "-c",
                    str(C_DIR / source), "-o", str(obj)])
        out.append((tuple(flags), obj, proc.stderr))
    return tuple(out)


@lru_cache(maxsize=None)
def sanitized_objects(folder: str, precision: str) -> tuple[str, ...]:
    """The generated C of ``precision`` (``SOURCES``) compiled once with :func:`sanitize_flags`:
    the object files, for the C programs of the tests to link."""
    cc = require_tool("gcc")
    objects = []
    for src in SOURCES[precision]:
        objects.append(str(Path(folder) / f"{precision}_{src}.o"))
        run([cc, *sanitize_flags(precision), "-c", str(C_DIR / src), "-o", objects[-1]])
    return tuple(objects)
