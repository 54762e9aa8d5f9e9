"""Build and load the generated C as a shared library (ctypes).

The generated sources are first checked against the hashes in ``generated/manifest.json`` (a hand
edit is an error, not silently compiled).  The library is built on first use, by the C compiler
``$CC`` (default: ``cc``, ``gcc`` or ``clang`` on the PATH), into a cache keyed by a hash of the
sources and the compiler command: ``$TWIP_CACHE`` if set, else the user cache folder of
:func:`platformdirs.user_cache_dir` (``$XDG_CACHE_HOME/twip-codegen``, by default
``~/.cache/twip-codegen``, on Linux).  It is written to a temporary name and renamed, so that a
failed or concurrent build never leaves a half-written library.  No SymPy or CasADi is imported.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shlex
import shutil
import subprocess
from functools import lru_cache
from importlib.resources import files
from pathlib import Path

import numpy as np

from .errors import BuildError
from .files import atomic_file
from .generated import generated_dir, manifest, regenerate_hint

__all__ = ["library", "library_path", "cache_dir", "c_sources", "verify_generated", "as_double_ptr",
           "Simulation", "controller_types", "layout", "control_step"]

_CSRC = Path(str(files(__package__) / "csrc"))
CFLAGS = ["-O2", "-std=c99", "-fPIC", "-shared", "-pthread"]


def c_sources() -> list[Path]:
    """The C files compiled into the runtime library."""
    c_dir = generated_dir() / "c"
    return [c_dir / "twip_cas.c", c_dir / "twip.c", _CSRC / "runtime.c"]


def verify_generated() -> None:
    """Raise :class:`BuildError` if a generated file differs from its manifest hash."""
    files = manifest()["files"]
    root = generated_dir()
    for name, digest in files.items():
        path = root / name
        if not path.is_file():
            raise BuildError(f"{path} is missing: {regenerate_hint()}")
        if hashlib.sha256(path.read_bytes()).hexdigest() != digest:
            raise BuildError(f"{path} does not match the hash in {root / 'manifest.json'} (edited by hand?): "
                             f"{regenerate_hint()}")


def _compiler() -> list[str]:
    """The C compiler command: ``$CC`` (may carry flags, e.g. ``ccache gcc``) or the first found."""
    env = os.environ.get("CC", "").strip()
    if env:
        try:
            cmd = shlex.split(env)
        except ValueError as err:
            raise BuildError(f"CC={env!r} cannot be parsed as a command ({err})") from None
        if Path(cmd[0]).is_dir() or shutil.which(cmd[0]) is None:
            raise BuildError(f"CC={env!r} is not an executable C compiler (a folder, missing, or not "
                             "executable); set CC to one, e.g. CC=gcc, or unset it")
        return cmd
    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if not cc:
        raise BuildError("no C compiler found to build the generated code on first use: install gcc "
                         "(e.g. `apt-get install gcc`) or set CC")
    return [cc]


def cache_dir() -> Path:
    """Where compiled libraries are kept: ``$TWIP_CACHE``, else the user cache folder."""
    env = os.environ.get("TWIP_CACHE")
    if env:
        return Path(env)
    from platformdirs import user_cache_dir
    return Path(user_cache_dir("twip-codegen", appauthor=False))


def library_path() -> Path:
    """Where the library for the current sources lives (built or not)."""
    cc = _compiler()
    digest = hashlib.sha256()
    for part in [*cc, *CFLAGS]:
        digest.update(part.encode() + b"\0")
    for src in c_sources() + sorted((generated_dir() / "c").glob("*.h")):
        digest.update(src.read_bytes() + b"\0")
    return cache_dir() / f"libtwip-{digest.hexdigest()[:20]}.so"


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


def _build(target: Path) -> None:
    cc = _compiler()
    _cache_folder(target.parent)
    try:
        with atomic_file(target) as tmp:
            cmd = [*cc, *CFLAGS, "-I", str(generated_dir() / "c"), *map(str, c_sources()), "-lm",
                   "-o", str(tmp)]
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
    except OSError as err:
        raise BuildError(f"TWIP_CACHE: cannot write the library into {target.parent}: "
                         f"{(err.strerror or str(err)).lower()}") from None


_D = ctypes.POINTER(ctypes.c_double)
_I = ctypes.POINTER(ctypes.c_int)


class Simulation(ctypes.Structure):
    """Mirror of ``twip_rt_simulation`` in ``csrc/runtime.c`` (same fields, same order)."""

    _fields_ = [("n_traj", ctypes.c_int), ("n_steps", ctypes.c_int), ("substeps", ctypes.c_int),
                ("linear_plant", ctypes.c_int), ("n_threads", ctypes.c_int), ("dt", ctypes.c_double),
                ("p", _D), ("p_stride", ctypes.c_int),
                ("A", _D), ("B", _D), ("E", _D), ("lin_stride", ctypes.c_int),
                ("controller", ctypes.c_void_p), ("controller_stride", ctypes.c_int),
                ("x0", _D), ("disturbance", _D), ("disturbance_stride", ctypes.c_int),
                ("input_offset", _D), ("input_offset_stride", ctypes.c_int), ("noise", _D),
                ("x_out", _D), ("u_out", _D), ("sigma_out", _D),
                ("status_out", _I), ("fell_step", _I)]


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
    "twip_rt_dynamics": ([ctypes.c_int, _D, _D, _D, _D, _D], None),
    "twip_rt_jacobian": ([ctypes.c_int, _D, _D, _D, _D, _D, _D], None),
    "twip_rt_rk4_step": ([ctypes.c_int, _D, _D, _D, _D, ctypes.c_double, _D], None),
    "twip_rt_linear": ([ctypes.c_int, _D, ctypes.c_double, _D, _D, _D], None),
    "twip_rt_smc_gains": ([_D, _D, _D, _D, _D], ctypes.c_int),
    "twip_rt_control": ([ctypes.c_int, ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p, _D, _D, _D, _I], None),
    "twip_rt_simulate": ([ctypes.POINTER(Simulation)], ctypes.c_int),
}


@lru_cache(maxsize=None)
def library() -> ctypes.CDLL:
    """The compiled runtime library, built if needed, with argument types set."""
    verify_generated()
    path = library_path()
    if not path.is_file():
        _build(path)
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


def as_double_ptr(a: np.ndarray | None):
    """A ctypes pointer to a C-contiguous float64 array (``None`` stays a NULL pointer)."""
    if a is None:
        return None
    if a.dtype != np.float64 or not a.flags.c_contiguous:
        raise TypeError("internal: arrays passed to C must be C-contiguous float64")
    return a.ctypes.data_as(_D)


def control_step(law, x, state=None):
    """One compiled control call of ``law`` (a ControlLaw) on states ``x`` (6,) or (N, 6).

    ``state`` is a ctypes array of ``ControllerState`` (one per row of ``x``) to continue from;
    a fresh (reset) one is made if None.  Returns ``(u, sigma, status, state)`` with ``u``,
    ``sigma`` of shape (2,) or (N, 2) and ``status`` an int or (N,) int array.
    """
    x = np.asarray(x, dtype=float)
    single = x.ndim == 1
    xs = np.ascontiguousarray(np.atleast_2d(x))
    n = len(xs)
    _, state_type, _ = controller_types()
    if state is None:
        state = (state_type * n)()
    c = law.to_struct()
    u, sigma = np.zeros((n, 2)), np.zeros((n, 2))
    status = np.zeros(n, dtype=np.int32)
    library().twip_rt_control(n, ctypes.cast(ctypes.pointer(c), ctypes.c_void_p), 0,
                              ctypes.cast(state, ctypes.c_void_p), as_double_ptr(xs), as_double_ptr(u),
                              as_double_ptr(sigma), status.ctypes.data_as(_I))
    if single:
        return u[0], sigma[0], int(status[0]), state
    return u, sigma, status, state
