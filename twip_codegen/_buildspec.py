"""What the wheel build compiles, read from :mod:`twip_codegen.model.build` (one source for sources and flags).

``CMakeLists.txt`` runs this file from the source tree at wheel build time::

    python twip_codegen/_buildspec.py spec OUT.cmake   # the sources and flags, as CMake variables
    python twip_codegen/_buildspec.py selftest LIB     # the NaN-guard self-test of a built library
    python twip_codegen/_buildspec.py record DIR       # DIR/prebuilt.json (keys) and the sidecars

so that the prebuilt library is compiled from ``build.c_sources()`` with ``build.CFLAGS`` and the
lane builds of ``build.lane_builds()``, the one-state extension from ``build._fast_sources()``,
exactly as the first-use compile of :mod:`twip_codegen.model.native` (through
:mod:`twip_codegen.model.build`) would.  It loads ``build`` without running the package's
``__init__`` (its run-time dependencies are not in the build environment: numpy is) and ignores
``$TWIP_GENERATED`` (the wheel carries the repository's ``generated/``).
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import os
import sys
import sysconfig
from pathlib import Path


def _build():
    """:mod:`twip_codegen.model.build` of this source tree, without the package's ``__init__``."""
    if __package__:
        from .model import build
        return build
    here = Path(__file__).resolve().parent
    spec = importlib.util.spec_from_file_location("twip_codegen", here / "__init__.py",
                                                  submodule_search_locations=[str(here)])
    sys.modules["twip_codegen"] = importlib.util.module_from_spec(spec)     # not executed
    return importlib.import_module("twip_codegen.model.build")


def spec() -> dict:
    """``{"runtime": ..., "lanes": ..., "fastcall": ..., "include": ...}``: what to compile, with
    which flags (lists of strings, paths absolute with ``/``)."""
    build = _build()
    build.verify_generated()                     # a hand-edited generated file is not built
    c_dir = build.generated_dir() / "c"
    builds = build.lane_builds()
    # -shared is the build system's (the platform's shared-library or module flag); the rest
    # goes to the compiler and to the link, as in build._build's one command.
    flags = [f for f in build.CFLAGS if f != "-shared"]
    return {
        "runtime": {"sources": [p.as_posix() for p in build.c_sources()],
                    "flags": [*flags, *build._lane_defines(builds)]},
        "lanes": {"sources": [p.as_posix() for p in build.lane_sources()],
                  "builds": [build._lane_flags(b) for b in builds]},
        "fastcall": {"sources": [p.as_posix() for p in build._fast_sources()], "flags": flags},
        "include": c_dir.as_posix(),
    }


def _cmake_list(values: list[str]) -> str:
    for v in values:
        if any(c in v for c in ';"\\$'):
            raise SystemExit(f"_buildspec: {v!r} cannot be passed to CMake")
    return '"' + ";".join(values) + '"'


def write_cmake(out: Path) -> None:
    """The spec as ``set(TWIP_...)`` lines for CMakeLists.txt to include."""
    s = spec()
    lines = [f"set(TWIP_RUNTIME_SOURCES {_cmake_list(s['runtime']['sources'])})",
             f"set(TWIP_RUNTIME_FLAGS {_cmake_list(s['runtime']['flags'])})",
             f"set(TWIP_LANES_SOURCES {_cmake_list(s['lanes']['sources'])})",
             f"set(TWIP_LANE_BUILDS {len(s['lanes']['builds'])})",
             *(f"set(TWIP_LANE_FLAGS_{n} {_cmake_list(b)})" for n, b in enumerate(s["lanes"]["builds"])),
             f"set(TWIP_FAST_SOURCES {_cmake_list(s['fastcall']['sources'])})",
             f"set(TWIP_FAST_FLAGS {_cmake_list(s['fastcall']['flags'])})",
             f"set(TWIP_INCLUDE {_cmake_list([s['include']])})",
             f"set(TWIP_SPEC_INPUTS {_cmake_list(_inputs())})"]
    out.write_text("\n".join(lines) + "\n")


def _inputs() -> list[str]:
    """Files whose change must re-run the spec (CMake's configure dependencies): ``model/build.py``
    (the sources and flags), this file, the C sources and the manifest."""
    build = _build()
    here = Path(build.__file__).parent
    return sorted({(here / "build.py").as_posix(), Path(__file__).resolve().as_posix(),
                   *(p.as_posix() for p in build.c_sources()), *(p.as_posix() for p in build._fast_sources()),
                   *(p.as_posix() for p in build.lane_sources()),
                   (build.generated_dir() / "manifest.json").as_posix()})


def self_test(library: Path) -> None:
    """The first-use build's NaN-guard self-test on a library the build system made (exit 1 with its
    message)."""
    build = _build()
    try:
        build._self_test(library, ["the wheel build's C compiler"])
    except build.BuildError as err:
        raise SystemExit(f"_buildspec: {err}") from None


def record(folder: Path) -> None:
    """Write ``prebuilt.json`` (file name and key of the library and the extension found in
    ``folder``) and the size-and-hash sidecar of each, as :func:`twip_codegen.model.native._prebuilt`
    reads them."""
    build = _build()
    keys = build.prebuilt_keys()
    ext = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    found = {"library": [p for p in folder.iterdir() if p.name.startswith(("libtwip", "twip"))
                         and p.suffix in (".so", ".dylib", ".dll")],
             "extension": [p for p in folder.iterdir() if p.name == "_twip_fastcall" + ext]}
    data = {}
    for kind, paths in found.items():
        if len(paths) != 1:
            raise SystemExit(f"_buildspec: expected one {kind} in {folder}, found {[p.name for p in paths]}")
        build._write_sidecar(paths[0], paths[0].read_bytes())
        data[kind] = {"file": paths[0].name, "key": keys[kind]}
    (folder / "prebuilt.json").write_text(json.dumps(data, indent=1) + "\n")


def main(argv: list[str]) -> None:
    os.environ.pop("TWIP_GENERATED", None)
    if len(argv) == 1 and argv[0] == "json":
        print(json.dumps(spec(), indent=1))
    elif len(argv) == 2 and argv[0] == "spec":
        write_cmake(Path(argv[1]))
    elif len(argv) == 2 and argv[0] == "selftest":
        self_test(Path(argv[1]))
    elif len(argv) == 2 and argv[0] == "record":
        record(Path(argv[1]))
    else:
        raise SystemExit("usage: python twip_codegen/_buildspec.py json | spec OUT.cmake | selftest LIB "
                         "| record DIR")


if __name__ == "__main__":
    main(sys.argv[1:])
