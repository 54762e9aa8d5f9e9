"""Shared fixtures and helpers.

Tests that need a tool (a C compiler, the ARM cross-compiler, QEMU) skip when it is missing on a
developer's machine, but fail in CI (``CI=true``), where `make test` must have installed it.

One library cache serves the whole session: under pytest-xdist the controller compiles the runtime
library and the one-state extension once, in the background while the workers start and collect,
and each worker's first test waits for it (a shared lock, :func:`wait_for_prebuild`), instead of
every worker compiling them; the wheel's build (tests/test_install.py, first) does not wait.

``TWIP_FULL_MATRIX=1`` (``make test-full``) runs the whole controller x precision matrix of the
firmware tests under QEMU; by default :func:`matrix` samples it (every controller once, every
precision at least once).
"""

from __future__ import annotations

import fcntl
import os
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import pytest

# One OpenBLAS thread per process: the suite runs a test per core (pytest-xdist) and the matrices
# are small; OpenBLAS's threads on top of that compete for the same cores, spinning while they wait
# (scipy.linalg.expm of 6x6 matrices: 25 times the CPU time of one thread with the machine busy).
# Set before numpy is imported by a test, inherited by the workers and the CLI runs.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
FULL_MATRIX = os.environ.get("TWIP_FULL_MATRIX", "").lower() in ("1", "true", "yes")
PRECISIONS = ("double", "float")
_LOCK_ENV = "TWIP_TEST_PREBUILD_LOCK"
_LANES_ENV = "TWIP_TEST_PREBUILT_LANES"


def require_tool(name: str) -> str:
    """Path of a program; skip the test without it, except in CI where that is a failure."""
    path = shutil.which(name)
    if path is None:
        message = f"{name} is not installed (make test installs it via `make tools`)"
        if IN_CI:
            pytest.fail(message)
        pytest.skip(message)
    return path


def matrix(names, offset: int = 0, precisions=PRECISIONS) -> list[tuple[str, str]]:
    """``(name, precision)`` pairs for a firmware test: every name in every precision with
    ``TWIP_FULL_MATRIX=1``, else each name once, in ``precisions`` taken in turn from ``offset``
    (both occur when there are two names or more; different offsets let the tests of a file pair
    them differently)."""
    names = list(names)
    if FULL_MATRIX:
        return [(n, p) for n in names for p in PRECISIONS]
    return [(n, precisions[(i + offset) % len(precisions)]) for i, n in enumerate(names)]


# Started first: the longest single piece of the suite (the wheel built and installed into a venv).
FIRST = ("test_install.py",)
# Module-scoped fixtures that take seconds to make (a wheel install, a report, firmware bundles,
# a library build, studies): the tests of a module that uses one stay on one worker.
KEEP_TOGETHER = {"installed", "report", "bundle", "libm_library", "study_data", "found", "dropin", "robust"}
# Modules whose tests mostly run the SymPy derivation (test_codegen: compiled vs SymPy): one
# group, so that derive's caches (lru_cache of the models, linearisations, errata) are computed
# once, not once per worker.
DERIVE_GROUP = {"test_derivation.py", "test_generated_drift.py", "test_model3d.py", "test_reference.py",
                "test_codegen.py"}
# Session fixtures whose users join one group, so that the fixture is made once: ``lane_objects``
# (twip_lanes.c in every lane build, the longest compiles of the suite), used by test_codegen.py
# (in the derive group) and test_lane_laws.py; ``sanitized_objects`` (the generated C under ASan
# and UBSan), used by test_codegen.py and test_controllers.py.
SESSION_GROUPS = {"lane_objects": "derive", "sanitized_objects": "derive"}


def _module(item) -> str:
    return item.nodeid.split("::")[0]


@pytest.hookimpl(tryfirst=True)            # before xdist's own hook reads the groups
def pytest_collection_modifyitems(config, items):
    # `make test` distributes single tests (`--dist loadgroup`), except the tests that use one of
    # their module's KEEP_TOGETHER fixtures: those form one group per module (one worker, so the
    # fixture is made once), and the DERIVE_GROUP modules, one group.  Groups are handed out
    # first (`--no-loadscope-reorder` keeps this order), the wheel install before everything; the
    # single tests fill in after them.  A cheap module fixture is made at most once per worker.
    grouped = set()
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        session_group = next((SESSION_GROUPS[name] for name in getattr(info, "names_closure", ())
                              if name in SESSION_GROUPS), None)
        if Path(_module(item)).name in DERIVE_GROUP or session_group:
            item.add_marker(pytest.mark.xdist_group(session_group or "derive"))
            grouped.add(item.nodeid)
            continue
        if info is None:
            continue
        if any(name in KEEP_TOGETHER and any(d.scope == "module" and d.baseid == _module(item) for d in defs)
               for name, defs in info.name2fixturedefs.items()):
            item.add_marker(pytest.mark.xdist_group(Path(_module(item)).stem))
            grouped.add(item.nodeid)
    items.sort(key=lambda item: (Path(_module(item)).name not in FIRST, item.nodeid not in grouped))


def _cache_for(config) -> Path:
    given = os.environ.get("TWIP_TEST_CACHE")
    return Path(given) if given else config._tmp_path_factory.getbasetemp() / "twip-cache"


def pytest_sessionstart(session):
    # The xdist controller (its own pytest_sessionstart, which starts the workers, runs after this
    # one): compile the library into the session's cache while the workers start; they inherit
    # TWIP_TEST_CACHE and the lock's path, and wait on the lock (``wait_for_prebuild``).
    config = session.config
    if os.environ.get("PYTEST_XDIST_WORKER") or not getattr(config.option, "numprocesses", None):
        return
    cache = _cache_for(config)
    lock_path = cache.parent / "twip-prebuild.lock"
    lock = open(lock_path, "w")
    fcntl.flock(lock, fcntl.LOCK_EX)
    os.environ["TWIP_TEST_CACHE"] = str(cache)
    os.environ[_LOCK_ENV] = str(lock_path)
    lanes = cache.parent / "twip-lanes"            # this session's kept lane objects only
    shutil.rmtree(lanes, ignore_errors=True)
    lanes.mkdir()
    os.environ[_LANES_ENV] = str(lanes)
    env = {**os.environ, "TWIP_CACHE": str(cache)}
    # The library's compile runs on every core (native._build), the extension's beside it.
    # Also byte-compile the package once: the CLI runs of the tests are fresh processes, which
    # under PYTHONDONTWRITEBYTECODE=1 would each compile every module they import (0.25 s CPU).
    # The library's lane objects, with GCC's vectorisation report and warnings as errors, are
    # kept for the tests of the lane kernels (tests/ccompile.py, ``lane_objects``): the very
    # objects of the library, not a second compile of them.
    from .ccompile import STRICT
    code = ("import compileall, pathlib, twip_codegen as t; "
            "compileall.compile_dir(pathlib.Path(t.__file__).parent, quiet=1); "
            "import threading; from twip_codegen.model import native; "
            "extension = threading.Thread(target=native.fast_extension); extension.start(); "
            "path = native.library_path(); "
            f"native._cached(path, lambda: native._build(path, keep_lanes={str(lanes)!r}, "
            f"lane_report={[*STRICT, '-fopt-info-vec-optimized']!r})); "
            "native.library(); extension.join()")

    def build():
        try:
            # A failure here is not reported: the tests then compile at first use and say why.
            subprocess.run([sys.executable, "-c", code], env=env, capture_output=True)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
            lock.close()

    config._twip_prebuild = threading.Thread(target=build, daemon=True)
    config._twip_prebuild.start()


def pytest_sessionfinish(session):
    thread = getattr(session.config, "_twip_prebuild", None)
    if thread is not None:
        thread.join()


_prebuild_waited = False


def wait_for_prebuild() -> None:
    """Return once the controller's prebuild of the library is done (at once after the first call
    of this process, and without xdist)."""
    global _prebuild_waited
    lock_path = os.environ.get(_LOCK_ENV)
    if not _prebuild_waited and lock_path and Path(lock_path).exists():
        with open(lock_path) as lock:
            fcntl.flock(lock, fcntl.LOCK_SH)      # returns once the controller's build is done
            fcntl.flock(lock, fcntl.LOCK_UN)
    _prebuild_waited = True


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    # Before every test's fixtures, except in the FIRST modules: tests/test_install.py's wheel is
    # built from the sources by its own compiler runs, beside the prebuild's end instead of after
    # it; its fixture waits (wait_for_prebuild) once the venv is filled, before any of its tests.
    if Path(_module(item)).name not in FIRST:
        wait_for_prebuild()


@pytest.fixture(scope="session")
def lane_objects(tmp_path_factory):
    """``source name -> `` ``twip_lanes.c`` or ``twip_lanes_3d.c`` in every lane build
    (tests/ccompile.py, ``lane_objects``): the prebuild's objects if it kept them, else compiled."""
    from functools import partial

    from .ccompile import lane_objects
    wait_for_prebuild()
    return partial(lane_objects, str(tmp_path_factory.mktemp("lanes")), os.environ.get(_LANES_ENV, ""))


@pytest.fixture(scope="session")
def sanitized_objects(tmp_path_factory):
    """``precision -> object files`` of the generated C under ASan and UBSan (tests/ccompile.py)."""
    from functools import partial

    from .ccompile import sanitized_objects
    return partial(sanitized_objects, str(tmp_path_factory.mktemp("sanitized")))


@pytest.fixture(scope="session")
def nxtway():
    import twip_codegen as twip
    return twip.load_robot("nxtway-gs")


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory, monkeypatch):
    # One library cache per test session, outside the working tree (``TWIP_TEST_CACHE``: a given
    # folder instead, which the mutation runner seeds with the unmutated tree's library, and which
    # the xdist controller sets for its workers).
    cache = os.environ.get("TWIP_TEST_CACHE") or tmp_path_factory.getbasetemp() / "twip-cache"
    monkeypatch.setenv("TWIP_CACHE", str(cache))
