"""How many RK4 steps a control period needs, and how a run ended (up, fell or diverged).

**The substep rule.**  The compiled loop integrates the plant with ``substeps`` classical RK4
steps of ``h = dt / substeps`` per control period.  RK4 applied to ``x' = lambda x`` multiplies
the state by ``R(h lambda) = 1 + z + z^2/2 + z^3/6 + z^4/24``; its stability region
``|R(z)| <= 1`` contains the half-disk ``|z| <= 2.6, Re z <= 0`` (checked numerically in
``tests/test_reliability.py``).  The rule keeps every eigenvalue of the plant's linearisation
about upright inside the half-disk of radius :data:`RK4_BOUND` = 2.5::

    substeps = max(1, ceil(|lambda|max * dt / RK4_BOUND))

so that a stiff robot within the allowed ranges (high floor and motor friction: ``|lambda|``
near 8000 /s) is integrated stably instead of blowing up numerically and being reported as a
fall.  The unstable (pitch) eigenvalue enters the same bound, which keeps it accurate as well.
For the nominal NXTway-GS (``|lambda|max`` = 241 /s) it is 1 substep up to dt = 10 ms.

**Outcomes.**  ``diverged``: the run ended (``|theta_p|`` reached pi/2) and either the state
became non-finite or the RK4 step was outside the stability region for a *stable* eigenvalue of
the linearisation (``|R(h lambda)| > 1`` with ``Re lambda < 0``: the integrator, not the robot,
made it grow; :func:`rk4_unstable`), a numeric blow-up; ``fell``: it ended otherwise, a physical
fall; ``up``: it did not end.
"""

from __future__ import annotations

import math

import numpy as np

from ..core import checks

__all__ = ["RK4_BOUND", "fastest_eigenvalue", "rk4_substeps", "rk4_unstable", "unstable_flags", "outcome",
           "OUTCOMES"]

RK4_BOUND = 2.5
OUTCOMES = ("up", "fell", "diverged")


def _eigenvalues(plant) -> np.ndarray:
    """The eigenvalues (1/s) of ``plant``'s linearisation about upright, found once per plant
    (a Plant's model does not change; a study asks for them once per controller)."""
    lam = plant.__dict__.get("_eigenvalues")
    if lam is None:
        A, _ = plant.linearize()
        lam = np.linalg.eigvals(A)
        lam.setflags(write=False)
        plant.__dict__["_eigenvalues"] = lam
    return lam


def fastest_eigenvalue(plants) -> float:
    """``|lambda|max`` (1/s) of the plants' linearisations about upright (``Plant.linearize``)."""
    plants = plants if isinstance(plants, (list, tuple)) else [plants]
    fastest = 0.0
    for plant in plants:
        value = plant.__dict__.get("_fastest_eigenvalue")
        if value is None:
            value = float(np.max(np.abs(_eigenvalues(plant))))
            plant.__dict__["_fastest_eigenvalue"] = value
        fastest = max(fastest, value)
    return fastest


def rk4_substeps(plants, dt: float) -> int:
    """The substeps of the module's rule for one plant or a batch of them at control period
    ``dt`` (s), at most :data:`~twip_codegen.core.checks.MAX_SUBSTEPS`."""
    need = fastest_eigenvalue(plants) * float(dt) / RK4_BOUND
    if not math.isfinite(need):
        return checks.MAX_SUBSTEPS
    return int(min(checks.MAX_SUBSTEPS, max(1, math.ceil(need * (1 - 1e-12)))))


def _rk4_gain(z: np.ndarray) -> np.ndarray:
    return np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)


def rk4_unstable(plant, h: float) -> bool:
    """True if RK4 with step ``h`` (s) amplifies a stable mode of ``plant``'s linearisation:
    ``|R(h lambda)| > 1`` for an eigenvalue with ``Re lambda < 0``."""
    lam = _eigenvalues(plant)
    stable = lam[lam.real < 0]
    return bool(np.any(_rk4_gain(h * stable) > 1 + 1e-12))


def unstable_flags(plants, h: float, fell: np.ndarray) -> np.ndarray:
    """:func:`rk4_unstable` per trajectory, (N,) bool: ``plants`` one per trajectory or one for all,
    ``h`` the RK4 step (s), ``fell`` (N,); computed only when a trajectory fell (only a fall can be
    a numeric divergence)."""
    fell = np.asarray(fell, dtype=bool).reshape(-1)
    unstable = np.zeros(fell.shape, dtype=bool)
    if fell.any():
        flags = [rk4_unstable(p, h) for p in plants]
        unstable[:] = flags if len(flags) == len(fell) else flags[0]
    return unstable


def outcome(x: np.ndarray, fell: bool, integration_unstable: bool = False) -> str:
    """``up``, ``fell`` or ``diverged`` (the module's definitions) of one trajectory ``x``
    (n+1, 6); ``integration_unstable`` is :func:`rk4_unstable` of its plant and step."""
    if not fell:
        return "up"
    if integration_unstable:
        return "diverged"
    ended = ~(np.abs(x[:, 2]) < np.pi / 2)      # also true for NaN
    k = int(np.argmax(ended))
    return "fell" if np.all(np.isfinite(x[k])) else "diverged"
