"""The compiled runtime library, loaded with ctypes, and its one-state calls from Python.

:func:`library` is the generated C and the runtime's own (``csrc/``) as a shared library: a
platform wheel carries it, built with the wheel from the sources and flags of
:mod:`twip_codegen.model.build` (``CMakeLists.txt`` reads them through ``_buildspec.py``), and it is
used when its recorded key matches the sources of the package (:func:`_prebuilt`).  Otherwise (a
source tree, an editable install, a ``TWIP_GENERATED`` tree with other C) it is built on first use
into the cache (:mod:`twip_codegen.model.build`, :mod:`twip_codegen.model.cache`: the private copy,
the sidecars, the self-test).  Its structs and signatures are mirrored in
:mod:`twip_codegen.model.runtime_types`.  No SymPy or CasADi is imported.

The one-state calls (:class:`PlantBlock`, :class:`CompiledLaw`) go through the CPython extension
``csrc/fastcall.c`` (:func:`fast_extension`) when it is there.  It is optional: when it cannot be
built or cached (no headers, a read-only cache), the one-state calls fall back to ctypes.

The names of the build, the cache and the mirrors that callers reach here (``native.library_path``,
``native.CFLAGS``, ``native.Simulation``, ...) are kept importable from this module.
"""

from __future__ import annotations

import ctypes
import importlib.util
import json
import os
import shutil  # noqa: F401  (native.shutil: tests make the compiler lookup fail through it)
import sys
import threading
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..core.errors import BuildError, InputError

# A name imported ``as`` itself is not used here: it is kept importable from here (native.name).
from .build import CFLAGS as CFLAGS
from .build import (
    _build,
    _fast_sources,
    _python_include,
    fast_extension_path,
    library_path,
    prebuilt_keys,
    verify_generated,
)
from .build import _compiler as _compiler
from .build import _lane_defines as _lane_defines
from .build import _lane_flags as _lane_flags
from .build import c_sources as c_sources
from .build import chosen_lane_builds as chosen_lane_builds
from .build import lane_builds as lane_builds
from .build import lane_sources as lane_sources
from .cache import _cached, _damage
from .cache import _sidecar as _sidecar
from .cache import cache_dir as cache_dir
from .generated import manifest, package_path
from .runtime_types import _FAST_SIGNATURES, _I, _SIGNATURES, PLANT_KINDS, as_double_ptr, controller_types
from .runtime_types import Simulation as Simulation
from .runtime_types import simulation as simulation

__all__ = ["library", "library_path", "cache_dir", "c_sources", "verify_generated", "as_double_ptr",
           "Simulation", "PLANT_KINDS", "controller_types", "layout", "control_step", "fast_library",
           "PlantBlock", "CompiledLaw"]


def files(package: str):
    """``importlib.resources.files(package)``; for this package on disk its folder
    (:func:`~twip_codegen.model.generated.package_path`), without importing importlib.resources."""
    if package == "twip_codegen" and Path(__file__).is_file():
        return package_path()
    from importlib.resources import files as resource_files
    return resource_files(package)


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
    try:
        for name, (args, res) in _SIGNATURES.items():
            fn = getattr(lib, name)
            fn.argtypes, fn.restype = args, res
    except AttributeError as err:     # another valid shared object in its place (issue 34)
        raise BuildError(f"{path} is not the runtime library ({str(err).rpartition(': ')[2]}); "
                         "delete it to rebuild") from None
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


def layout(which: int) -> list[int]:
    """``twip_rt_layout``: sizes and offsets of a struct as the C compiler lays it out."""
    out = (ctypes.c_long * 32)()
    n = library().twip_rt_layout(which, out, 32)
    return list(out[:n])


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
        self._physics = kind == "physics"     # the extension calls the physics model's prepared functions
        self._extension = False               # not looked up yet (None: there is none)

    @property
    def extension(self):
        """:func:`fast_extension` for the physics model (None otherwise, or without one), looked up
        at the first one-state call: a command that only simulates batches does not load it."""
        if self._extension is False:
            self._extension = fast_extension() if self._physics else None
        return self._extension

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
        ext = self._extension
        if ext is False:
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
        ext = self._extension
        if ext is False:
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
