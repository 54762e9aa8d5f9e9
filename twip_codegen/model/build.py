"""Compiling the generated C: the sources and flags, the lane builds, the cache keys, the build.

What is compiled and how is stated here once: the first-use compile (:func:`_build`, called by
:mod:`twip_codegen.model.native`) and the wheel's build (``CMakeLists.txt`` reads these sources and
flags through ``_buildspec.py``) use the same functions.  The C compiler is ``$CC`` (default:
``cc``, ``gcc`` or ``clang`` on the PATH); a library is written into the cache
(:mod:`twip_codegen.model.cache`) under a key hashing the sources and the compiler command, to a
temporary name and renamed, so that a failed or concurrent build never leaves a half-written
library.  No SymPy or CasADi is imported.

What is on disk is not trusted:

- The generated sources are first checked against the hashes in ``generated/manifest.json`` (a
  hand edit is an error, not silently compiled: :func:`verify_generated`).
- The C is compiled from a **private copy** of the files the manifest lists (each hashed as it is
  copied), so that an unlisted file in the generated tree (a ``c/math.h`` of its own) can never
  take part in a build.
- The compiler is looked up only when a build is needed (a warm cache works without one); the
  cache key holds ``$CC`` as given.
- A new library must pass a **self-test** before it enters the cache: a control call on a NaN
  state must report it and apply 0 V.  A ``CC`` whose flags remove that guard
  (``-ffast-math``, ``-ffinite-math-only``) is refused with the reason.
"""

from __future__ import annotations

import hashlib
import os
import shlex
import shutil
import sys
import sysconfig
import tempfile
from pathlib import Path

from ..core.errors import BuildError
from ..core.files import atomic_file
from .cache import _cache_folder, _write_sidecar, cache_dir, clear_special
from .generated import generated_dir, manifest, package_path, regenerate_hint
from .runtime_types import controller_types

__all__ = ["CFLAGS", "c_sources", "verify_generated", "library_path", "prebuilt_keys", "lane_sources",
           "lane_builds", "chosen_lane_builds", "fast_extension_path"]

_CSRC = package_path("model", "csrc")
# -ffp-contract=off: no FMA contraction, so that the scalar step and every lane build of the lane
# kernel (lane_builds) execute the same IEEE operations and agree bit for bit.
CFLAGS = ["-O2", "-std=c99", "-ffp-contract=off", "-fPIC", "-shared", "-pthread"]

def _machine() -> str:
    """``platform.machine()`` (``os.uname``'s where there is one: no import of platform at start-up)."""
    if hasattr(os, "uname"):
        return os.uname().machine
    import platform
    return platform.machine()


def c_sources() -> list[Path]:
    """The C files compiled into the runtime library."""
    c_dir = generated_dir() / "c"
    return [c_dir / "twip_cas.c", c_dir / "twip.c", c_dir / "twip_est_cas.c", c_dir / "twip_balance.c",
            c_dir / "twip_est_lanes.c", _CSRC / "runtime.c", _CSRC / "metrics.c"]


def _listed_bytes(name: str, digest: str) -> bytes:
    """The content of the generated file ``name`` if it matches its manifest hash."""
    root = generated_dir()
    path = root / name
    if not path.is_file():
        raise BuildError(f"{path} is missing: {regenerate_hint()}")
    try:
        data = path.read_bytes()
    except OSError as err:
        raise BuildError(f"{path} cannot be read ({(err.strerror or str(err)).lower()}): "
                         f"{regenerate_hint()}") from None
    if hashlib.sha256(data).hexdigest() != digest:
        raise BuildError(f"{path} does not match the hash in {root / 'manifest.json'} (edited by hand?): "
                         f"{regenerate_hint()}")
    return data


_VERIFIED: set = set()     # the generated trees found intact, each as (root, (name, digest, stat)...)


def verify_generated() -> None:
    """Raise :class:`BuildError` if a generated file differs from its manifest hash.

    Each file is hashed once per process for each state of it (path, size, modification time in
    ns, inode: an edit changes one of them), not at every library load (the runtime library and
    the extension each verify: about 10 ms of a command's start-up per verification)."""
    root = generated_dir()
    try:
        state = (str(root), tuple((name, digest, _stat(root / name)) for name, digest in manifest()["files"].items()))
    except OSError:
        state = None                     # a file missing: _listed_bytes says which
    if state is not None and state in _VERIFIED:
        return
    for name, digest in manifest()["files"].items():
        _listed_bytes(name, digest)
    if state is not None and settled(entry[2][1] for entry in state[1]):
        _VERIFIED.add(state)


def _stat(path: Path) -> tuple:
    st = path.stat()
    return st.st_size, st.st_mtime_ns, st.st_ino


def settled(mtimes_ns) -> bool:
    """No file was modified in the last 2 s: a file system's clock can be coarse (a few ms), so an
    edit right after a write may keep the size and the time; such a state is not remembered (as
    git does with its racily clean index entries)."""
    import time
    return max(mtimes_ns, default=0) < time.time_ns() - 2_000_000_000


def _listed_c() -> dict[str, str]:
    """``{file name: sha256}`` of the generated C the manifest lists (``c/...``)."""
    return {name[2:]: digest for name, digest in sorted(manifest()["files"].items())
            if name.startswith("c/") and "/" not in name[2:]}


def _private_copy(folder: Path) -> tuple[Path, Path]:
    """Copy the listed generated C (checked against the manifest as it is read) and the
    runtime's own C into ``folder``; returns ``(folder/c, folder/csrc)``.  Only these files
    are seen by the compiler: nothing else of the generated tree can be included."""
    c_dir, csrc = folder / "c", folder / "csrc"
    c_dir.mkdir()
    csrc.mkdir()
    for name, digest in _listed_c().items():
        (c_dir / name).write_bytes(_listed_bytes("c/" + name, digest))
    for src in sorted(_CSRC.iterdir()):
        if src.suffix in (".c", ".h"):
            (csrc / src.name).write_bytes(src.read_bytes())
    return c_dir, csrc


def _in_copy(src: Path, c_dir: Path, csrc: Path) -> Path:
    """Where a source of the generated tree or of ``csrc/`` is in the private copy."""
    if src.parent == _CSRC:
        return csrc / src.name
    if src.name in _listed_c() and src.parent == generated_dir() / "c":
        return c_dir / src.name
    raise BuildError(f"internal: {src} is neither a listed generated file nor a runtime source")


def _compiler() -> list[str]:
    """The C compiler command: ``$CC`` (may carry flags, e.g. ``ccache gcc``) or the first found."""
    env = os.environ.get("CC", "").strip()
    if env:
        try:
            cmd = shlex.split(env)
        except ValueError as err:
            raise BuildError(f"CC={env!r} cannot be parsed as a command ({err})") from None
        if not cmd:
            raise BuildError(f"CC={env!r} names no command; set CC to a C compiler, e.g. CC=gcc, or unset it")
        if Path(cmd[0]).is_dir() or shutil.which(cmd[0]) is None:
            raise BuildError(f"CC={env!r} is not an executable C compiler (a folder, missing, or not "
                             "executable); set CC to one, e.g. CC=gcc, or unset it")
        return cmd
    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if not cc:
        raise BuildError("no C compiler found to build the generated code (the cache holds no "
                         "library for these sources): install gcc (e.g. `apt-get install gcc`) or set CC")
    return [cc]


def _compiler_key() -> str:
    """The compiler part of a cache key: ``$CC`` as given (no lookup: a warm cache needs no
    compiler), or ``default`` for the first of cc, gcc, clang."""
    return os.environ.get("CC", "").strip() or "default"


def _key(parts: list[str], compiler: str | None = None) -> str:
    """A cache key: the compiler (default :func:`_compiler_key`), the parts, the listed generated C
    and the runtime's C, hashed (by their manifest hashes: the files themselves are checked by
    :func:`verify_generated`)."""
    digest = hashlib.sha256()
    for part in [compiler or _compiler_key(), *parts]:
        digest.update(part.encode() + b"\0")
    for name, file_digest in _listed_c().items():
        digest.update(f"{name}={file_digest}".encode() + b"\0")
    for src in sorted(_CSRC.iterdir()):
        if src.suffix in (".c", ".h"):
            digest.update(src.name.encode() + b"=" + src.read_bytes() + b"\0")
    return digest.hexdigest()[:20]


def library_path() -> Path:
    """Where the library for the current sources lives (built or not)."""
    return cache_dir() / f"libtwip-{_key([*CFLAGS, *(flag for build in chosen_lane_builds() for flag in build)])}.so"


def prebuilt_keys() -> dict[str, str]:
    """The keys a library and extension built into the wheel must carry to be used (as
    :func:`_key`, with the build system in place of the compiler): ``{"library": ..., "extension": ...}``."""
    ext = sysconfig.get_config_var("EXT_SUFFIX") or ""
    return {"library": _key([*CFLAGS, *(flag for build in lane_builds() for flag in build)], "prebuilt"),
            "extension": _key([*CFLAGS, "fastcall", ext], "prebuilt")}


def _lane_flags(build: list[str]) -> list[str]:
    """The compile flags of one lane build (:func:`lane_builds`): its own and the common ones."""
    return [*build, "-std=c99", "-fPIC"]


def _lane_defines(builds: list[list[str]]) -> list[str]:
    """Defines of ``runtime.c`` for these lane builds (the CPU dispatch when there are several)."""
    return ["-DTWIP_RT_LANE_VARIANTS"] if len(builds) > 1 else []


def lane_sources() -> list[Path]:
    """The lane kernels (the vectorised RK4 over lanes), compiled once per :func:`lane_builds`:
    ``twip_lanes.c`` (physics) and ``twip_lanes_3d.c`` (physics-3d)."""
    c_dir = generated_dir() / "c"
    return [c_dir / "twip_lanes.c", c_dir / "twip_lanes_3d.c"]


def lane_builds() -> list[list[str]]:
    """Flags of each build of the lane kernels (:func:`lane_sources`): -O3
    -fopenmp-simd -fno-trapping-math so that GCC vectorises the lane loop, the inline branch-free
    ``twip_sin`` and ``twip_cos`` (``twip_sincos.h``) included (-fno-trapping-math lets it turn
    their selects into blends; no value changes), and -ffp-contract=off so that no build fuses a
    multiply-add the scalar code does not (every build equals the scalar step bit for bit);
    -fno-math-errno (sqrt without the errno branch) and -fno-tree-pre (partial redundancy
    elimination would turn the laws' anti-windup selects back into branches, which stops the
    vectoriser), neither of which changes a value, so that the laws' lane loops
    (``twip_control_lanes``) vectorise too; on
    x86-64 also an AVX2 and an AVX-512 build under other names, which the runtime picks by the
    CPU it runs on (``twip_rt_lanes_kernel``)."""
    base = ["-O3", "-fopenmp-simd", "-fno-trapping-math", "-fno-math-errno", "-fno-tree-pre", "-ffp-contract=off"]
    builds = [base]
    if _machine().lower() in ("x86_64", "amd64"):
        builds += [base + ["-mavx2", *(f"-D{name}={name}_avx2" for name in LANE_SYMBOLS)],
                   base + ["-mavx512f", *(f"-D{name}={name}_avx512" for name in LANE_SYMBOLS)]]
    return builds


# The functions of generated/c/twip_lanes.c and twip_lanes_3d.c, renamed in its AVX2 and AVX-512 builds.
LANE_SYMBOLS = ("twip_rk4_step_lanes", "twip_rk4_step_lanes_h", "twip_rk4_step_3d_lanes", "twip_control_lanes")


def chosen_lane_builds() -> list[list[str]]:
    """The lane builds a first-use compile makes (part of the cache key): all of :func:`lane_builds`,
    or with ``TWIP_LANE_BUILDS=baseline`` the first only (about 5 s of compiling instead of 19 s on
    x86-64, for a ``TWIP_GENERATED`` tree being iterated on; the lane loops then run in the
    baseline build, with the same numbers bit for bit).  ``TWIP_LANE_BUILDS=all`` or unset: all.
    A wheel's library always holds all of them (:func:`prebuilt_keys`)."""
    builds = lane_builds()
    value = os.environ.get("TWIP_LANE_BUILDS", "").strip().lower()
    if value in ("", "all"):
        return builds
    if value == "baseline":
        return builds[:1]
    raise BuildError(f"TWIP_LANE_BUILDS={os.environ['TWIP_LANE_BUILDS']!r} is not a choice of lane builds: "
                     "use 'all' (the default: every build the platform has) or 'baseline' (the first only)")


def _run_compiler(cc: list[str], cmd: list[str]) -> str:
    """Run one compile ``cmd``; the compiler's messages (stderr), or :class:`BuildError`."""
    try:
        import subprocess
        proc = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as err:
        raise BuildError(f"cannot run the C compiler {shlex.join(cc)} ({err.strerror}): "
                         "set CC to a C compiler (e.g. gcc)") from None
    if proc.returncode != 0:
        lines = [line for line in proc.stderr.splitlines() if line.strip()] or ["no message"]
        first = next((line for line in lines if "error" in line), lines[0])
        raise BuildError(f"compiling the generated C with {shlex.join(cc)} failed "
                         f"(exit {proc.returncode}): {first}; command: {shlex.join(cmd)}")
    return proc.stderr


def _run_compilers(cc: list[str], commands: list[list[str]], start: list[int]) -> list[str]:
    """Run the compile ``commands`` at once on the CPUs this process may use, started in the order
    of the indices ``start``; their messages, in the order of ``commands``; the first failure in
    that order is raised as :func:`_run_compiler` says it."""
    from concurrent.futures import ThreadPoolExecutor
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    with ThreadPoolExecutor(max(1, min(len(commands), cpus))) as pool:
        futures = {i: pool.submit(_run_compiler, cc, commands[i]) for i in start}
        try:
            return [futures[i].result() for i in range(len(commands))]
        except BaseException:
            pool.shutdown(cancel_futures=True)         # the compiles not yet started
            raise


def _build(target: Path, sources: list[Path] | None = None, extra: list[str] = (),
           keep_lanes: Path | None = None, lane_report: list[str] = ()) -> None:
    """Compile ``sources`` (default: the runtime library's, with the lane kernel's builds) into
    the shared library ``target``, atomically, from a private copy of the listed files; the
    runtime library must pass :func:`_self_test` first.  Writes the sidecar of ``target``.

    For the tests only (tests/conftest.py's prebuild): ``keep_lanes``, a folder that receives a
    copy of every lane object, ``<stem><n>.o`` for lane build ``n``, and the compiler's messages
    of it, ``<stem><n>.txt``; ``lane_report``, flags added to the lane compiles that report and
    do not change the code (GCC's ``-fopt-info-vec-optimized``, warnings as errors), so that the
    tests check the very objects of the library."""
    cc = _compiler()
    runtime = sources is None
    sources = c_sources() if runtime else sources
    _cache_folder(target.parent)
    clear_special(target)
    if sys.stderr is not None and sys.stderr.isatty():
        print(f"twip: compiling the C of {generated_dir()} with {shlex.join(cc)} into {target.parent} "
              "(once for these sources; 10-40 s)", file=sys.stderr, flush=True)
    try:
        with atomic_file(target, "TWIP_CACHE", executable=True) as tmp, \
                tempfile.TemporaryDirectory() as work:
            c_dir, csrc = _private_copy(Path(work))
            include = ["-I", str(c_dir)]
            lane_objects, defines, jobs = [], [], []
            if runtime:
                builds = chosen_lane_builds()
                for n, flags in enumerate(builds):
                    for src in lane_sources():
                        obj = str(Path(work) / f"{src.stem}{n}.o")
                        jobs.append([*cc, *_lane_flags(flags), *lane_report, *include, "-c", str(c_dir / src.name),
                                     "-o", obj])
                        lane_objects.append(obj)
                defines = _lane_defines(builds)
            # Every source to its own object, on every core (the lane builds take most of the time),
            # then one link: the same objects, in the same order, as one compile-and-link command.
            objects = []
            for n, src in enumerate(sources):
                objects.append(str(Path(work) / f"src{n}_{Path(src).stem}.o"))
                jobs.append([*cc, *(f for f in CFLAGS if f != "-shared"), *defines, *include, *extra, "-c",
                             str(_in_copy(Path(src), c_dir, csrc)), "-o", objects[-1]])
            lanes = len(lane_objects)            # the widest lane builds, the longest compiles, first
            messages = _run_compilers(cc, jobs, [*range(lanes)][::-1] + [*range(lanes, len(jobs))])
            if keep_lanes is not None:
                for obj, text in zip(lane_objects, messages):
                    shutil.copyfile(obj, Path(keep_lanes) / Path(obj).name)
                    Path(keep_lanes, Path(obj).stem + ".txt").write_text(text)
            _run_compiler(cc, [*cc, *CFLAGS, *extra, *objects, *lane_objects, "-lm", "-o", str(tmp)])
            if runtime:
                _self_test(tmp, cc)
            _write_sidecar(target, tmp.read_bytes())
    except OSError as err:
        raise BuildError(f"TWIP_CACHE: cannot write the library into {target.parent}: "
                         f"{(err.strerror or str(err)).lower()}") from None


def _self_test(path: Path, cc: list[str]) -> None:
    """Refuse a freshly built library whose NaN guard does not work: a linear law (all gains 1)
    called on a NaN and on an infinite state must return status 1 and 0 V.  Run in a child
    process (a broken library must not stay mapped here)."""
    controller, _, kinds = controller_types()
    kind, law = kinds["linear"]
    sizes = [p["rows"] * p["cols"] for p in law["parameters"]]
    code = (f"import ctypes, sys\nlib = ctypes.CDLL(sys.argv[1])\n"
            f"D = ctypes.c_double\nsizes = {sizes!r}\nstate = {manifest()['max_controller_state']}\n"
            "class C(ctypes.Structure):\n"
            "    _fields_ = [('kind', ctypes.c_int), ('u_max', D), ('dt', D),\n"
            "                ('law', D * max(sum(sizes), 1) * 1)]\n"
            "class S(ctypes.Structure):\n"
            "    _fields_ = [('z', D * state), ('started', ctypes.c_int)]\n"
            "bad = []\n"
            "for value in (float('nan'), float('inf')):\n"
            f"    c = C(); c.kind = {kind}; c.u_max = 8.0; c.dt = 1e-3\n"
            "    for i in range(sum(sizes)): c.law[0][i] = 1.0\n"
            "    s = S(); x = (D * 6)(0, 0.1, value, 0, 0, 0); u = (D * 2)(); sg = (D * 2)()\n"
            "    st = (ctypes.c_int * 1)()\n"
            "    lib.twip_rt_control(1, ctypes.byref(c), 0, ctypes.byref(s), x, u, sg, st)\n"
            "    if st[0] != 1 or u[0] != 0 or u[1] != 0:\n"
            "        bad.append(f'theta_p = {value} gave status {st[0]} and u = [{u[0]}, {u[1]}]')\n"
            "print('; '.join(bad))\n")
    import subprocess
    proc = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True)
    if proc.returncode != 0 or proc.stdout.strip():
        why = proc.stdout.strip() or (proc.stderr.strip().splitlines() or [f"exit {proc.returncode}"])[-1]
        raise BuildError(f"the library built with {shlex.join(cc)} fails the NaN-guard self-test ({why}): "
                         "the compiler's flags drop the checks of non-finite values (-ffast-math or "
                         "-ffinite-math-only?); set CC without them")


def _python_include() -> Path | None:
    """The folder holding ``Python.h`` for this interpreter, or None (no development headers)."""
    include = sysconfig.get_paths().get("include")
    return Path(include) if include and (Path(include) / "Python.h").is_file() else None


def fast_extension_path() -> Path:
    """Where the extension for the current sources, compiler and Python lives (built or not)."""
    key = _key([*CFLAGS, "fastcall", sys.version, sysconfig.get_config_var("EXT_SUFFIX") or "",
                str(_python_include())])
    return cache_dir() / f"twip_fastcall-{key}{sysconfig.get_config_var('EXT_SUFFIX') or '.so'}"


def _fast_sources() -> list[Path]:
    c_dir = generated_dir() / "c"
    return [c_dir / "twip_cas.c", c_dir / "twip.c", _CSRC / "fastcall.c"]
