"""Build and load the generated C as a shared library (ctypes).

The generated sources are first checked against the hashes in ``generated/manifest.json`` (a hand
edit is an error, not silently compiled).  A platform wheel carries the library and the extension,
built with the wheel from these sources and flags (``CMakeLists.txt`` reads them here, through
``_buildspec.py``); they are used when their recorded key matches the sources of the package
(:func:`_prebuilt`).  Otherwise (a source tree, an editable install, a ``TWIP_GENERATED`` tree with
other C) the library is built on first use, by the C compiler
``$CC`` (default: ``cc``, ``gcc`` or ``clang`` on the PATH), into a cache keyed by a hash of the
sources and the compiler command: ``$TWIP_CACHE`` if set, else the user cache folder of
:func:`platformdirs.user_cache_dir` (``$XDG_CACHE_HOME/twip-codegen``, by default
``~/.cache/twip-codegen``, on Linux).  It is written to a temporary name and renamed, so that a
failed or concurrent build never leaves a half-written library.  No SymPy or CasADi is imported.

What is on disk is not trusted:

- The C is compiled from a **private copy** of the files the manifest lists (each hashed as it is
  copied), so that an unlisted file in the generated tree (a ``c/math.h`` of its own) can never
  take part in a build.
- Every cached file has a sidecar ``<name>.sha256`` with its size and SHA-256, written after it;
  a cached file whose size or hash differs (truncated, replaced) is rebuilt, with one line on
  stderr, before it is loaded (a truncated library would crash the process when mapped).
- The compiler is looked up only when a build is needed (a warm cache works without one); the
  cache key holds ``$CC`` as given.
- A new library must pass a **self-test** before it enters the cache: a control call on a NaN
  state must report it and apply 0 V.  A ``CC`` whose flags remove that guard
  (``-ffast-math``, ``-ffinite-math-only``) is refused with the reason.
- The CPython extension is optional: when it cannot be built or cached (no headers, a read-only
  cache), the one-state calls fall back to ctypes.
- Cached files get the umask's permissions (0755 by the usual umask 022), so that a cache can
  be shared.
"""

from __future__ import annotations

import ctypes
import hashlib
import importlib.util
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import threading
from functools import lru_cache
from importlib.resources import files
from pathlib import Path

import numpy as np

from ..core.errors import BuildError, InputError
from ..core.files import atomic_file
from .generated import generated_dir, manifest, regenerate_hint

__all__ = ["library", "library_path", "cache_dir", "c_sources", "verify_generated", "as_double_ptr",
           "Simulation", "PLANT_KINDS", "controller_types", "layout", "control_step", "fast_library",
           "PlantBlock", "CompiledLaw"]

_CSRC = Path(str(files(__package__) / "csrc"))
# -ffp-contract=off: no FMA contraction, so that the scalar step and every lane build of the lane
# kernel (lane_builds) execute the same IEEE operations and agree bit for bit.
CFLAGS = ["-O2", "-std=c99", "-ffp-contract=off", "-fPIC", "-shared", "-pthread"]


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


def verify_generated() -> None:
    """Raise :class:`BuildError` if a generated file differs from its manifest hash."""
    for name, digest in manifest()["files"].items():
        _listed_bytes(name, digest)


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


def cache_dir() -> Path:
    """Where compiled libraries are kept: ``$TWIP_CACHE``, else the user cache folder."""
    env = os.environ.get("TWIP_CACHE")
    if env:
        return Path(env)
    from platformdirs import user_cache_dir
    return Path(user_cache_dir("twip-codegen", appauthor=False))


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


def _prebuilt(kind: str) -> Path | None:
    """The ``kind`` (``"library"`` or ``"extension"``) the wheel carries in ``twip_codegen/_prebuilt/``,
    or None (a source tree, an editable install, ``$TWIP_GENERATED`` with other C): used only when
    ``prebuilt.json`` records the key of the sources this package holds (:func:`prebuilt_keys`) and
    the file matches its sidecar; else the first-use compile into the cache runs (one line on
    stderr when the file is damaged)."""
    folder = Path(str(files("twip_codegen") / "_prebuilt"))
    try:
        record = json.loads((folder / "prebuilt.json").read_text())[kind]
        path, key = folder / record["file"], record["key"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if key != prebuilt_keys()[kind]:
        return None
    reason = _damage(path)
    if reason is not None:
        print(f"twip: the installed {path} is damaged ({reason}); compiling the C into the cache instead "
              "(reinstall twip-codegen to repair)", file=sys.stderr)
        return None
    return path


def _cache_folder(folder: Path) -> None:
    """Create the cache folder, or raise :class:`BuildError` saying why ``TWIP_CACHE`` is unusable."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise BuildError(f"TWIP_CACHE: {folder} is a file, not a folder; point TWIP_CACHE at a "
                         "folder") from None
    except OSError as err:
        raise BuildError(f"TWIP_CACHE: cannot create the cache folder {folder}: "
                         f"{(err.strerror or str(err)).lower()}") from None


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
    if platform.machine().lower() in ("x86_64", "amd64"):
        builds += [base + ["-mavx2", *(f"-D{name}={name}_avx2" for name in LANE_SYMBOLS)],
                   base + ["-mavx512f", *(f"-D{name}={name}_avx512" for name in LANE_SYMBOLS)]]
    return builds


# The functions of generated/c/twip_lanes.c and twip_lanes_3d.c, renamed in its AVX2 and AVX-512 builds.
LANE_SYMBOLS = ("twip_rk4_step_lanes", "twip_rk4_step_3d_lanes", "twip_control_lanes")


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


def _sidecar(path: Path) -> Path:
    return path.with_name(path.name + ".sha256")


def _write_sidecar(target: Path, data: bytes) -> None:
    """``<target>.sha256``: ``<size> <sha256>`` of the file about to be renamed onto ``target``
    (written first: a target without a matching sidecar is rebuilt, never trusted)."""
    from ..core.files import write_text
    write_text(_sidecar(target), f"{len(data)} {hashlib.sha256(data).hexdigest()}\n", "TWIP_CACHE")


def _damage(path: Path) -> str | None:
    """Why the cached file ``path`` cannot be trusted, or None if its size and hash match its
    sidecar."""
    if not path.is_file():
        return "missing"              # (also: TWIP_CACHE is a file; the build says so)
    try:
        size, digest = _sidecar(path).read_text().split()
        st = path.stat()
    except FileNotFoundError:
        return "it has no size and hash record"
    except (OSError, ValueError):
        return "its size and hash record is unreadable"
    if st.st_size != int(size):
        return f"{st.st_size} bytes instead of {size}"
    with open(path, "rb") as fh:
        if hashlib.file_digest(fh, "sha256").hexdigest() != digest:
            return "its SHA-256 differs from the one recorded at build"
    return None


def _cached(path: Path, build) -> None:
    """Make sure ``path`` is an intact cached file: build it if missing, rebuild it (one line on
    stderr) if damaged."""
    reason = _damage(path)
    if reason is None:
        return
    if reason != "missing":
        print(f"twip: the cached {path} is damaged ({reason}); rebuilding it", file=sys.stderr)
    build()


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
    proc = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True)
    if proc.returncode != 0 or proc.stdout.strip():
        why = proc.stdout.strip() or (proc.stderr.strip().splitlines() or [f"exit {proc.returncode}"])[-1]
        raise BuildError(f"the library built with {shlex.join(cc)} fails the NaN-guard self-test ({why}): "
                         "the compiler's flags drop the checks of non-finite values (-ffast-math or "
                         "-ffinite-math-only?); set CC without them")


_D = ctypes.POINTER(ctypes.c_double)
_I = ctypes.POINTER(ctypes.c_int)


PLANT_KINDS = {"physics": 0, "linear": 1, "physics-3d": 2}
"""``enum twip_rt_plant`` of ``csrc/runtime.c``: the plant ``twip_rt_simulate`` integrates."""


class Simulation(ctypes.Structure):
    """Mirror of ``twip_rt_simulation`` in ``csrc/runtime.c`` (same fields, same order)."""

    _fields_ = [("n_traj", ctypes.c_int), ("n_steps", ctypes.c_int), ("substeps", ctypes.c_int),
                ("plant", ctypes.c_int), ("n_threads", ctypes.c_int), ("lanes", ctypes.c_int),
                ("dt", ctypes.c_double),
                ("p", _D), ("p_stride", ctypes.c_int),
                ("A", _D), ("B", _D), ("E", _D), ("lin_stride", ctypes.c_int),
                ("controller", ctypes.c_void_p), ("controller_stride", ctypes.c_int),
                ("x0", _D), ("disturbance", _D), ("disturbance_stride", ctypes.c_int),
                ("input_offset", _D), ("input_offset_stride", ctypes.c_int),
                ("reference", _D), ("reference_stride", ctypes.c_int), ("noise", _D),
                ("x_out", _D), ("u_out", _D), ("sigma_out", _D),
                ("status_out", _I), ("fell_step", _I), ("record", ctypes.c_int)]


_POINTER_SLOTS = {name: (getattr(Simulation, name).offset // ctypes.sizeof(ctypes.c_void_p),
                         np.int32 if kind is _I else np.float64)
                  for name, kind in Simulation._fields_ if kind in (_D, _I)}


def _address(a: np.ndarray) -> int:
    """The address of ``a``'s data: through the buffer protocol (a quarter of the cost of
    ``a.ctypes.data``, which builds an object per call), or ctypes' for a read-only or empty array."""
    try:
        return ctypes.addressof(ctypes.c_char.from_buffer(a))
    except (TypeError, ValueError):
        return a.ctypes.data


def simulation(arrays: dict, controller, **values) -> Simulation:
    """A :class:`Simulation` with the scalar fields ``values``, the controller array ``controller``
    (a ctypes array of ``Controller``) and the array fields from ``arrays`` (name -> C-contiguous
    float64, or int32 for ``status_out`` and ``fell_step``; None or absent: NULL).  The addresses
    are written into the struct as integers (a ctypes pointer object per field costs more than
    the rest of a one-period simulation's Python side)."""
    sim = Simulation(**values)
    words = (ctypes.c_void_p * (ctypes.sizeof(Simulation) // ctypes.sizeof(ctypes.c_void_p))).from_buffer(sim)
    for name, a in arrays.items():
        if a is None:
            continue
        slot, dtype = _POINTER_SLOTS[name]
        if a.dtype != dtype or not a.flags.c_contiguous:
            raise TypeError(f"internal: {name} must be a C-contiguous {np.dtype(dtype).name} array")
        words[slot] = _address(a)
    sim.controller = ctypes.addressof(controller)
    sim._keep = (arrays, controller)          # the memory stays alive as long as the struct
    return sim


@lru_cache(maxsize=None)
def controller_types():
    """``(Controller, ControllerState, kinds)``: ctypes mirrors of the generated ``twip_controller``
    and ``twip_controller_state``, built from the laws listed in ``generated/manifest.json``, and
    ``{kind name: (number, law entry of the manifest)}``."""
    laws = manifest()["controllers"]
    members = []
    for law in laws:
        if law["parameters"]:
            fields = [(p["name"], ctypes.c_double * (p["rows"] * p["cols"])) for p in law["parameters"]]
            members.append((law["name"], type(f"{law['name']}_constants", (ctypes.Structure,),
                                              {"_fields_": fields})))
    union = type("controller_law", (ctypes.Union,), {"_fields_": members})
    controller = type("Controller", (ctypes.Structure,), {
        "_fields_": [("kind", ctypes.c_int), ("u_max", ctypes.c_double), ("dt", ctypes.c_double),
                     ("law", union)],
        "__doc__": "Mirror of the generated twip_controller."})
    state = type("ControllerState", (ctypes.Structure,), {
        "_fields_": [("z", ctypes.c_double * manifest()["max_controller_state"]),
                     ("started", ctypes.c_int)],
        "__doc__": "Mirror of the generated twip_controller_state."})
    return controller, state, {law["name"]: (law["kind"], law) for law in laws}


def layout(which: int) -> list[int]:
    """``twip_rt_layout``: sizes and offsets of a struct as the C compiler lays it out."""
    out = (ctypes.c_long * 32)()
    n = library().twip_rt_layout(which, out, 32)
    return list(out[:n])


_SIGNATURES = {
    "twip_rt_n_parameter": ([], ctypes.c_int),
    "twip_rt_layout": ([ctypes.c_int, ctypes.POINTER(ctypes.c_long), ctypes.c_int], ctypes.c_int),
    # the plant's entry points: kind (PLANT_KINDS), n, then the arrays; -1 for a kind without them
    "twip_rt_dynamics": ([ctypes.c_int, ctypes.c_int, _D, _D, _D, _D, _D], ctypes.c_int),
    "twip_rt_jacobian": ([ctypes.c_int, ctypes.c_int, _D, _D, _D, _D, _D, _D, _D], ctypes.c_int),
    "twip_rt_energy": ([ctypes.c_int, ctypes.c_int, _D, _D, _D], ctypes.c_int),
    "twip_rt_rk4_step": ([ctypes.c_int, ctypes.c_int, _D, _D, _D, _D, ctypes.c_double, _D], ctypes.c_int),
    "twip_rt_linear": ([ctypes.c_int, _D, ctypes.c_double, _D, _D, _D], None),
    "twip_rt_linear_batch": ([ctypes.c_int, ctypes.c_int, _D, ctypes.c_double, _D, _D, _D], None),
    "twip_rt_smc_gains": ([_D, _D, _D, _D, _D], ctypes.c_int),
    "twip_rt_control": ([ctypes.c_int, ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p, _D, _D, _D, _I], None),
    "twip_rt_control_ref": ([ctypes.c_int, ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p, _D, _D, _D, _D, _I],
                            None),
    "twip_rt_control_lanes": ([ctypes.c_int, ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p, _D, _D, _D, _D, _I],
                              ctypes.c_int),
    "twip_rt_simulate": ([ctypes.POINTER(Simulation)], ctypes.c_int),
    "twip_rt_block_layout": ([ctypes.POINTER(ctypes.c_long), ctypes.c_int], ctypes.c_int),
    "twip_rt_n_prepared": ([ctypes.c_int], ctypes.c_int),
    "twip_rt_lanes_kernel": ([], ctypes.c_int),
    "twip_rt_prepare": ([ctypes.c_int, _D, _D], ctypes.c_int),
    "twip_rt_sincos": ([ctypes.c_int, _D, _D, _D], None),
    # metrics.py's zero-phase high-pass: n_rec, m, channels, n_sections, sos, zi, edge, ends, u, work, out
    "twip_rt_sosfiltfilt": ([ctypes.c_int] * 4 + [_D, _D, ctypes.c_int, _I, _D, _D, _D], ctypes.c_int),
    # metrics.py's study_metrics_batch (csrc/metrics.c): n_rec, m, t, x, u, band, tail, threshold,
    # position and angle settling, peak tilt, effort, sign changes, ends, work; then the rms
    "twip_rt_study_metrics": ([ctypes.c_int, ctypes.c_int, _D, _D, _D, ctypes.c_double, ctypes.c_int,
                               ctypes.c_double, _D, _D, _D, _D, _D, _I, _D], ctypes.c_int),
    "twip_rt_study_rms": ([ctypes.c_int, ctypes.c_int, _D, _I, _I, ctypes.c_int, _D, _D, ctypes.c_int, _D],
                          ctypes.c_int),
}
# The one-state entry points, called through fast_library() with raw addresses (ints).
_FAST_SIGNATURES = {
    "twip_rt_block_dynamics": ([ctypes.c_int, ctypes.c_void_p], ctypes.c_int),
    "twip_rt_block_jacobian": ([ctypes.c_int, ctypes.c_void_p], ctypes.c_int),
    "twip_rt_control_one": ([ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p], ctypes.c_int),
}


@lru_cache(maxsize=None)
def library() -> ctypes.CDLL:
    """The compiled runtime library, built if needed, with argument types set."""
    verify_generated()
    path = _prebuilt("library")
    if path is None:
        path = library_path()
        _cached(path, lambda: _build(path))
    try:
        lib = ctypes.CDLL(str(path))
    except OSError as err:
        raise BuildError(f"cannot load {path}: {err}; delete it to rebuild") from None
    for name, (args, res) in _SIGNATURES.items():
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = args, res
    n_par = len(manifest()["parameters"])
    if lib.twip_rt_n_parameter() != n_par:
        raise BuildError(f"{path} has {lib.twip_rt_n_parameter()} parameters, the manifest {n_par}")
    return lib


@lru_cache(maxsize=None)
def fast_library() -> ctypes.PyDLL:
    """The same library loaded as a ``ctypes.PyDLL``, for the one-state calls from Python.

    A PyDLL call keeps the GIL: the C work is a few hundred nanoseconds, less than releasing and
    taking the GIL again, and it keeps the preallocated buffers of :class:`PlantBlock` and
    :class:`CompiledLaw` consistent with the lock that guards them.  The batch loop
    (``twip_rt_simulate``) goes through :func:`library`, a ``CDLL``, which releases the GIL.
    """
    lib = ctypes.PyDLL(library()._name)     # the file library() loaded (TWIP_CACHE may have changed)
    for name, (args, res) in _FAST_SIGNATURES.items():
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = args, res
    return lib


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


@lru_cache(maxsize=None)
def fast_extension():
    """The CPython extension ``csrc/fastcall.c`` for one-state calls (the wheel's, or built on
    first use), or None.

    None when there is no prebuilt one and this Python has no development headers (``Python.h``;
    Debian: ``python3-dev``), with ``TWIP_NO_EXTENSION=1``, or when it cannot be built, cached or
    loaded (a read-only cache, a compiler without the headers): the one-state calls then go through ctypes
    (:class:`PlantBlock`), a few microseconds slower, with the same numbers.
    """
    include = _python_include()
    if os.environ.get("TWIP_NO_EXTENSION", "").strip() not in ("", "0"):
        return None
    verify_generated()
    path = _prebuilt("extension")
    if path is None and include is None:
        return None
    try:
        if path is None:
            path = fast_extension_path()
            _cached(path, lambda: _build(path, _fast_sources(), ["-I", str(include)]))
        spec = importlib.util.spec_from_file_location("_twip_fastcall", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    except (BuildError, OSError, ImportError):
        return None                                   # the ctypes path does the same work
    return module


class PlantBlock:
    """One-state calls of a nonlinear plant (``physics``, ``physics-3d``) from Python without overhead.

    Holds the robot's prepared constants of its kind (``twip_rt_prepare``: ``twip_prepare`` or
    ``twip_prepare_3d``, computed once here from the parameter vector ``p``); ``rhs(x, u, d)``
    and ``jacobian(x, u, d)`` take float64 arrays x (6,), u (2,), d (3,) or None, C-contiguous
    (the caller checked the shapes), and return new arrays, or None when an array does not suit
    (the caller then takes its general path).  For ``physics`` through :func:`fast_extension`
    when it is available (the arrays go to C by the buffer protocol, no copies); else through
    ctypes on one preallocated block of doubles (``twip_rt_block_layout``: the prepared
    constants, x, u, d and the outputs, so that a call converts one argument), copy in and out
    under a lock so that Python threads may share a plant.

    Parameters
    ----------
    p : ndarray, shape (n_p,)
        The robot's parameter vector.
    kind : str
        A nonlinear key of :data:`PLANT_KINDS`.
    """

    def __init__(self, p: np.ndarray, kind: str = "physics"):
        out = (ctypes.c_long * 9)()
        library().twip_rt_block_layout(out, 9)
        o_p, o_x, o_u, o_d, o_xdot, o_dfdx, o_dfdu, o_dfdd, size = out
        self.kind = PLANT_KINDS[kind]
        self.block = np.zeros(size)
        p = np.ascontiguousarray(p, dtype=float)
        if library().twip_rt_prepare(self.kind, as_double_ptr(p), as_double_ptr(self.block[o_p:o_x])) < 0:
            raise InputError(f"plant kind {kind!r} has no generated functions (the nonlinear ones: "
                             "physics, physics-3d)")
        self.x, self.u, self.d = self.block[o_x:o_u], self.block[o_u:o_d], self.block[o_d:o_xdot]
        self.xdot = self.block[o_xdot:o_dfdx]
        self.dfdx = self.block[o_dfdx:o_dfdu].reshape(6, 6)
        self.dfdu = self.block[o_dfdu:o_dfdd].reshape(6, 2)
        self.dfdd = self.block[o_dfdd:size].reshape(6, 3)
        self.address = self.block.ctypes.data
        self.params_address = self.block[o_p:o_x].ctypes.data
        self.lock = threading.Lock()
        self.d_is_zero = True
        lib = fast_library()
        self._dynamics, self._jacobian = lib.twip_rt_block_dynamics, lib.twip_rt_block_jacobian
        # the extension calls the physics model's prepared functions
        self.extension = fast_extension() if kind == "physics" else None

    def _load(self, x, u, d) -> None:
        np.copyto(self.x, x)
        np.copyto(self.u, u)
        if d is not None:
            np.copyto(self.d, d)
            self.d_is_zero = False
        elif not self.d_is_zero:
            self.d.fill(0.0)
            self.d_is_zero = True

    def rhs(self, x, u, d):
        """``x_dot`` (6,) of one state, or None if an array does not suit."""
        ext = self.extension
        if ext is not None:
            out = np.empty(6)
            try:
                ext.dynamics(self.params_address, x, u, d, out)
            except (ValueError, BufferError):
                return None
            return out
        with self.lock:
            self._load(x, u, d)
            self._dynamics(self.kind, self.address)
            return self.xdot.copy()

    def jacobian(self, x, u, d):
        """``(df/dx (6, 6), df/du (6, 2))`` of one state, or None if an array does not suit."""
        ext = self.extension
        if ext is not None:
            dfdx, dfdu = np.empty((6, 6)), np.empty((6, 2))
            try:
                ext.jacobian(self.params_address, x, u, d, dfdx, dfdu)
            except (ValueError, BufferError):
                return None
            return dfdx, dfdu
        with self.lock:
            self._load(x, u, d)
            self._jacobian(self.kind, self.address)
            return self.dfdx.copy(), self.dfdu.copy()


class CompiledLaw:
    """A control law ready for repeated one-state calls from Python, with its own state.

    ``step(x)`` is one call of the compiled ``twip_control`` on the measured state ``x`` (6,)
    (``[Xr, Xr_dot, theta_p, theta_p_dot, delta, delta_dot]``, eq. 13): it advances the law's
    integrators and returns the voltages ``u`` (2,) in V (a new array); ``sigma`` and
    ``status`` hold the last call's sliding variable and status.  The controller struct is
    built once (``law.to_struct()``), the buffers are preallocated.  ``reset()`` restarts the
    state, as at the start of a trajectory.
    """

    def __init__(self, law):
        _, state_type, _ = controller_types()
        self.law = law
        self._c = law.to_struct()
        self.state = state_type()
        self._io = np.zeros(10)
        self._x, self._u, self._sigma = self._io[:6], self._io[6:8], self._io[8:10]
        self._addresses = (ctypes.addressof(self._c), ctypes.addressof(self.state), self._io.ctypes.data)
        self._call = fast_library().twip_rt_control_one
        self._ext = fast_extension()
        self._lock = threading.Lock()
        self.status = 0

    def reset(self) -> None:
        """Restart the law's state (integrators zero, not started)."""
        ctypes.memset(ctypes.addressof(self.state), 0, ctypes.sizeof(self.state))

    @property
    def sigma(self) -> np.ndarray:
        """The sliding variable of the last call (2,)."""
        return self._sigma.copy()

    def step(self, x) -> np.ndarray:
        """One control call on ``x`` (6,): the voltages ``[V_L, V_R]`` (V)."""
        if type(x) is not np.ndarray or x.shape != (6,):
            x = np.asarray(x, dtype=float)
            if x.shape != (6,):
                raise InputError(f"x must have 6 entries [Xr, Xr_dot, theta_p, theta_p_dot, delta, "
                                 f"delta_dot], got shape {x.shape}")
        if self._ext is not None and x.dtype == np.float64 and x.flags.c_contiguous:
            u, sigma = np.empty(2), self._sigma
            self.status = self._ext.control(self._addresses[0], self._addresses[1], x, u, sigma)
            return u
        with self._lock:
            np.copyto(self._x, x)
            self.status = self._call(*self._addresses)
            return self._u.copy()


def as_double_ptr(a: np.ndarray | None):
    """A ctypes pointer to a C-contiguous float64 array (``None`` stays a NULL pointer)."""
    if a is None:
        return None
    if a.dtype != np.float64 or not a.flags.c_contiguous:
        raise TypeError("internal: arrays passed to C must be C-contiguous float64")
    return a.ctypes.data_as(_D)


def control_step(law, x, state=None, reference=None):
    """One compiled control call of ``law`` (a ControlLaw) on states ``x`` (6,) or (N, 6).

    ``state`` is a ctypes array of ``ControllerState`` (one per row of ``x``) to continue from;
    a fresh (reset) one is made if None.  ``reference`` (8,) or (N, 8), ``[x_ref (6), u_ff (2)]``
    (:mod:`twip_codegen.sim.reference`), calls ``twip_control_ref``; None is the zero reference.
    Returns ``(u, sigma, status, state)`` with ``u``, ``sigma`` of shape (2,) or (N, 2) and
    ``status`` an int or (N,) int array.
    """
    from ..core import checks
    if not callable(getattr(law, "to_struct", None)):
        raise InputError(f"law must be a ControlLaw (a controller's law()), got {law!r}")
    x = checks.array(x, "x", "SI units")
    single = x.ndim == 1
    if x.ndim not in (1, 2) or x.shape[-1] != 6:
        raise InputError(f"x must have shape (6,) or (N, 6) [Xr, Xr_dot, theta_p, theta_p_dot, delta, "
                         f"delta_dot], got {x.shape}")
    xs = np.ascontiguousarray(np.atleast_2d(x))
    n = len(xs)
    _, state_type, _ = controller_types()
    if state is None:
        state = (state_type * n)()
    elif not (isinstance(state, ctypes.Array) and state._type_ is state_type and len(state) >= n):
        raise InputError(f"state must be a ctypes array of at least {n} ControllerState (one per row "
                         f"of x; the 4th value control_step returns), got {type(state).__name__}"
                         + (f" of {len(state)}" if isinstance(state, ctypes.Array) else ""))
    if reference is not None:
        reference = checks.array(reference, "reference", "SI units")
        if reference.shape not in ((8,), (n, 8)):
            raise InputError(f"reference must have shape (8,) or ({n}, 8) [x_ref (6), u_ff (2)], got "
                             f"{reference.shape}")
    c = law.to_struct()
    u, sigma = np.zeros((n, 2)), np.zeros((n, 2))
    status = np.zeros(n, dtype=np.int32)
    if reference is None:
        library().twip_rt_control(n, ctypes.cast(ctypes.pointer(c), ctypes.c_void_p), 0,
                                  ctypes.cast(state, ctypes.c_void_p), as_double_ptr(xs), as_double_ptr(u),
                                  as_double_ptr(sigma), status.ctypes.data_as(_I))
    else:
        ref = np.ascontiguousarray(np.broadcast_to(reference, (n, 8)))
        library().twip_rt_control_ref(n, ctypes.cast(ctypes.pointer(c), ctypes.c_void_p), 0,
                                      ctypes.cast(state, ctypes.c_void_p), as_double_ptr(xs),
                                      as_double_ptr(ref), as_double_ptr(u), as_double_ptr(sigma),
                                      status.ctypes.data_as(_I))
    if single:
        return u[0], sigma[0], int(status[0]), state
    return u, sigma, status, state
