"""ctypes mirrors of the compiled runtime's C types and the signatures of its entry points.

The structs of ``csrc/runtime.c`` (:class:`Simulation`, the plant kinds :data:`PLANT_KINDS`), the
generated controller structs (:func:`controller_types`, built from ``generated/manifest.json``),
the argument and result types :func:`twip_codegen.model.native.library` sets on each entry point
(``_SIGNATURES``, ``_FAST_SIGNATURES``), and the pointers arrays are passed as
(:func:`as_double_ptr`).  Nothing here loads or builds the library; ``tests/test_controllers.py``
checks the mirrors against the C compiler's layout (:func:`twip_codegen.model.native.layout`).
"""

from __future__ import annotations

import ctypes
from functools import lru_cache

import numpy as np

from .generated import manifest

__all__ = ["PLANT_KINDS", "Simulation", "simulation", "controller_types", "as_double_ptr"]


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


def as_double_ptr(a: np.ndarray | None):
    """A ctypes pointer to a C-contiguous float64 array (``None`` stays a NULL pointer)."""
    if a is None:
        return None
    if a.dtype != np.float64 or not a.flags.c_contiguous:
        raise TypeError("internal: arrays passed to C must be C-contiguous float64")
    return a.ctypes.data_as(_D)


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
