"""Disturbance forces on the robot over a run (the ``d`` input of eq. 12): pushes on the chassis
and forces on the wheels, each a rectangular pulse."""

from __future__ import annotations

import numpy as np

__all__ = ["disturbance_forces"]


def disturbance_forces(push: tuple, wheel_force: tuple, t: np.ndarray) -> np.ndarray:
    """Forces ``[F_L, F_R, F_p]`` (n, 3), N, per control period of ``t`` (n+1,): ``push`` on the
    chassis and ``wheel_force`` on both wheels, each ``(force N, start s, duration s)``."""
    d = np.zeros((len(t) - 1, 3))
    for (force, start, duration), columns in ((push, [2]), (wheel_force, [0, 1])):
        on = (t[:-1] >= start) & (t[:-1] < start + duration)
        d[np.ix_(on, columns)] = force
    return d
