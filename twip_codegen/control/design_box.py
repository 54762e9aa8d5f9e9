"""The robust design's parameter box and its robots (steps 3-4 of
:mod:`twip_codegen.control.smc_design`): the box's half-widths, its corners and random robots, their
compiled linear and nonlinear models, and the matched mismatch ``Delta = C f_true(x, -K x)``
along a response, per robot."""

from __future__ import annotations

import math

import numpy as np

from ..core import checks
from ..core.defaults import DEFAULT_SPREAD
from ..core.errors import InputError
from ..model.native import PLANT_KINDS, as_double_ptr, library
from ..model.robot import Robot

__all__ = ["parameter_box", "response_points", "FIXED", "MAX_CORNERS", "NONLINEAR_CHECKS"]

MAX_CORNERS = 2 ** 14
FIXED = ("gravity", "gear_ratio")   # not uncertain: a constant of nature, and a count
NONLINEAR_CHECKS = 32     # robots whose mismatch is also evaluated on the nonlinear dynamics
_CHUNK = 1024             # robots per block of the mismatch evaluation (memory, not results)


def parameter_box(robot: Robot, spread: float = DEFAULT_SPREAD, distributions: dict | None = None) -> dict:
    """Relative half-width of each uncertain parameter: ``spread``, or per key ``{"spread": s}``
    (uniform) or ``{"sigma": s}`` (normal, clipped at 3 sigma as the robustness study does)."""
    if not (checks.is_real(spread) and math.isfinite(spread) and 0 <= spread < 1):
        raise InputError(f"spread = {spread} must be in [0, 1): each parameter is scaled by 1 +- spread")
    distributions = distributions or {}
    unknown = sorted(set(distributions) - set(robot.parameters))
    if unknown:
        raise InputError(f"unknown parameter {unknown[0]!r} in the distribution; known: "
                         f"{', '.join(robot.parameters)}")
    checks.sampled_keys(distributions, robot.parameters, FIXED)       # not ignored without a word
    box = {}
    for key, value in robot.parameters.items():
        if key in FIXED or value == 0:
            continue
        dist = distributions.get(key, {"spread": spread})
        if not isinstance(dist, dict) or len(dist) != 1 or set(dist) - {"spread", "sigma"}:
            raise InputError(f"distribution of {key}: give exactly one of spread (uniform) or sigma (normal)")
        (kind, width), = dist.items()
        width = float(width) * (3.0 if kind == "sigma" else 1.0)
        if not (0 <= width < 1):
            raise InputError(f"distribution of {key}: {kind} = {dist[kind]} gives a half-width "
                             f"{width:g} outside [0, 1)")
        if width > 0:
            box[key] = width
    return box


def _box_robots(robot: Robot, box: dict, samples: int, seed: int) -> np.ndarray:
    """Parameter vectors (N, n_parameters): the nominal robot, the corners, random robots."""
    keys = list(robot.parameters)
    nominal = robot.vector()
    cols = [keys.index(k) for k in box]
    widths = np.array(list(box.values()))
    rng = np.random.default_rng(seed)
    m = len(cols)
    if 2 ** m <= MAX_CORNERS:
        signs = ((np.arange(2 ** m)[:, None] >> np.arange(m)) & 1) * 2.0 - 1.0
    else:
        signs = rng.choice([-1.0, 1.0], size=(MAX_CORNERS, m))
    inner = rng.uniform(-1.0, 1.0, size=(samples, m))
    factors = np.vstack([np.zeros((1, m)), signs, inner]) * widths + 1.0
    p = np.tile(nominal, (len(factors), 1))
    p[:, cols] *= factors
    return p


def _linear_models(params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every robot's compiled physics linearisation ``(A, B)``, (R, 6, 6) and (R, 6, 2), in one
    compiled call (``twip_rt_linear_batch``: the same ``twip_linear_physics`` per robot as
    :meth:`Plant.linearize`)."""
    p = np.ascontiguousarray(params, dtype=float)
    n = len(p)
    A, B = np.zeros((n, 6, 6)), np.zeros((n, 6, 2))
    library().twip_rt_linear_batch(n, 0, as_double_ptr(p), 1.0, as_double_ptr(A), as_double_ptr(B), None)
    return A, B


def _dynamics(params: np.ndarray, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Compiled nonlinear ``f(x, u)`` for every robot at every point: (R, P, 6)."""
    R, P = len(params), len(x)
    out = np.empty((R, P, 6))
    lib = library()
    chunk = max(1, 400000 // max(P, 1))
    for s in range(0, R, chunk):
        r = min(R, s + chunk) - s
        p = np.ascontiguousarray(np.repeat(params[s:s + r], P, axis=0))
        xs = np.ascontiguousarray(np.tile(x, (r, 1)))
        us = np.ascontiguousarray(np.tile(u, (r, 1)))
        d = np.zeros((r * P, 3))
        res = np.empty((r * P, 6))
        lib.twip_rt_dynamics(PLANT_KINDS["physics"], r * P, as_double_ptr(p), as_double_ptr(xs), as_double_ptr(us),
                             as_double_ptr(d), as_double_ptr(res))
        out[s:s + r] = res.reshape(r, P, 6)
    return out


def response_points(dt: float, n_steps: int) -> np.ndarray:
    """Samples of the nominal response where Delta is evaluated: every 10 ms for the first second
    (where |x| is largest), then every 100 ms."""
    t = np.arange(n_steps + 1) * dt
    on = (lambda step: np.abs(t / step - np.round(t / step)) < 1e-6)
    return np.nonzero((on(0.01) & (t <= 1.0)) | on(0.1))[0]


def _mismatch_ratio(C, K, Ab, Bb, params, x, gains) -> np.ndarray:
    """Per robot, ``max over the points x of |Delta_i| / G_ii`` (R,), Delta = C f_true(x, -K x).

    Every robot through its compiled linear model; the :data:`NONLINEAR_CHECKS` robots with the
    largest value also through the compiled nonlinear dynamics, keeping the larger of the two.
    """
    u = -x @ K.T
    CA, CB = C @ Ab, C @ Bb                                                       # (R, 2, 6), (R, 2, 2)
    peak = np.empty((len(Ab), 2))                                                 # max over P of |Delta_i|
    for s in range(0, len(Ab), _CHUNK):           # Delta (r, 2, P) a chunk of robots at a time, in cache
        delta = CA[s:s + _CHUNK] @ x.T
        delta += CB[s:s + _CHUNK] @ u.T
        np.abs(delta, out=delta).max(axis=2, out=peak[s:s + _CHUNK])
    ratio = (peak / gains).max(axis=1)
    top = np.argsort(ratio)[-NONLINEAR_CHECKS:]
    f = _dynamics(params[top], x, u)                                              # (T, P, 6)
    nonlinear = (np.abs(f @ C.T).max(axis=1) / gains[top]).max(axis=1)
    ratio[top] = np.maximum(ratio[top], nonlinear)
    return ratio
