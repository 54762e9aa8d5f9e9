"""The floor's forces on the wheels of the 3-D model: each wheel's normal force and the friction
coefficient its contact needs, from the generated ``twip_contact_3d_vector``
(``derive/model3d.py``, ``contact_expressions``: the whole robot's vertical and lateral momentum
and its roll balance about the axle's midpoint; the lateral force split between the wheels in
proportion to their normal forces).  Used by the turn-rate limit of :mod:`twip_codegen.sim.driving`.
"""

from __future__ import annotations

import ctypes

import numpy as np

from ..core.errors import InputError
from .native import as_double_ptr, library

__all__ = ["contact_forces", "MAX_FRICTION"]

MAX_FRICTION = 1.0
"""The friction coefficient a turn may need at most (rubber on a dry floor is about 1)."""


def _function():
    # Its own handle on the symbol (addresses as integers: one call per sample without building
    # six ctypes pointers for it; the arrays are C-contiguous float64, checked by as_double_ptr).
    fn = ctypes.CFUNCTYPE(None, *[ctypes.c_void_p] * 6)(("twip_contact_3d_vector", library()))
    return fn


def contact_forces(plant, x, u, d=None) -> tuple[np.ndarray, np.ndarray]:
    """Normal forces and the friction coefficients needed, per sample.

    Parameters
    ----------
    plant : Plant
        Any model; the forces are those of ``physics-3d`` with the plant's robot.
    x : array (n, 6)
        States ``[Xr, Xr_dot, theta_p, theta_p_dot, delta, delta_dot]``.
    u : array (n, 2)
        Voltages ``[V_L, V_R]`` (V), those the plant received.
    d : array (n, 3), optional
        Disturbance ``[F_L, F_R, F_p]`` (N); default zero.

    Returns
    -------
    normal : ndarray (n, 2)
        ``[N_L, N_R]`` in N (upward force of the floor on each wheel).
    friction : ndarray (n, 2)
        ``sqrt(T_i^2 + S_i^2) / N_i`` of each contact (meaningless where ``N_i <= 0``).
    """
    x = np.ascontiguousarray(np.atleast_2d(np.asarray(x, float)))
    u = np.ascontiguousarray(np.atleast_2d(np.asarray(u, float)))
    n = len(x)
    d = np.zeros((n, 3)) if d is None else np.ascontiguousarray(np.atleast_2d(np.asarray(d, float)))
    if x.shape != (n, 6) or u.shape != (n, 2) or d.shape != (n, 3):
        raise InputError(f"contact_forces needs x (n, 6), u (n, 2), d (n, 3); got {x.shape}, {u.shape}, {d.shape}")
    fn = _function()
    p = np.ascontiguousarray(plant._p, dtype=float)
    normal, friction = np.zeros((n, 2)), np.zeros((n, 2))
    arrays = (x, u, d, normal, friction)
    for a in (p, *arrays):
        as_double_ptr(a)                    # C-contiguous float64, or a TypeError
    base = [a.ctypes.data for a in arrays]
    step = [a.strides[0] for a in arrays]
    address = p.ctypes.data
    for i in range(n):
        fn(address, *(b + i * s for b, s in zip(base, step)))
    return normal, friction
