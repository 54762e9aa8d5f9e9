"""Linear-quadratic regulators: LQR ``u = -K x`` and LQR with integral action on position and
heading (LQI), both by python-control's ``lqr`` on the plant's linear model.

Weights follow Bryson's rule (``defaults.LQR_STATE_SCALE``, ``defaults.LQR_INTEGRAL_SCALE`` and the
voltage limit).  The LQI augments the design model with ``z_dot = [Xr, delta]``.
"""

from __future__ import annotations

import math

import numpy as np

from .. import checks
from ..defaults import LQR_INTEGRAL_SCALE, LQR_STATE_SCALE
from ..errors import InputError
from ..plant import Plant
from .base import ControlLaw, register

__all__ = ["LQR", "LQI"]


def _limit(plant: Plant, u_max) -> float:
    return checks.voltage_limit(plant.robot.voltage_limit if u_max is None else u_max)


def _bryson_r(u_max: float) -> np.ndarray:
    return np.eye(2) / (u_max if math.isfinite(u_max) else 8.0) ** 2


class LQR:
    """Linear-quadratic regulator ``u = -K x`` on the plant's linear model.

    Defaults follow Bryson's rule with 0.1 m, 0.5 m/s, 0.1 rad, 1 rad/s, 0.2 rad, 1 rad/s and 8 V.
    """

    def __init__(self, plant: Plant, Q=None, R=None, u_max: float | None = None):
        import control
        A, B = plant.linearize()
        Q = np.diag(1 / np.array(LQR_STATE_SCALE) ** 2) if Q is None else checks.array(Q, "Q")
        R = np.eye(2) / 8.0**2 if R is None else np.asarray(R, float)
        if Q.shape != (6, 6) or R.shape != (2, 2):
            raise InputError(f"LQR needs Q 6x6 and R 2x2, got {Q.shape} and {R.shape}")
        K, _, _ = control.lqr(A, B, Q, R)
        self.plant, self.K, self.A, self.B, self.name = plant, np.asarray(K), A, B, "lqr"
        self.u_max = _limit(plant, u_max)
        self.eigenvalues = np.sort_complex(np.linalg.eigvals(A - B @ self.K))
        self.stable = bool(np.all(self.eigenvalues.real < 0))

    def law(self) -> ControlLaw:
        return ControlLaw("linear", {"K": self.K}, self.u_max)

    def summary(self) -> dict:
        return {"kind": "linear", "K": self.K.tolist(), "A": self.A.tolist(), "B": self.B.tolist(),
                "voltage_limit": self.u_max}


class LQI:
    """LQR with integral action on ``Xr`` and ``delta``: ``u = -K x - K_i z``, ``z_dot = [Xr, delta]``.

    Parameters
    ----------
    plant : Plant
        Design model (its linearisation).
    dt : float
        Control period, s (forward-Euler integration of ``z``).
    Q : array (8, 8), optional
        Weight of ``[x, z]``; default Bryson's rule (``LQR_STATE_SCALE``, ``LQR_INTEGRAL_SCALE``).
    R : array (2, 2), optional
        Default ``I / 8 V^2``.
    u_max : float, optional
        Voltage limit, V (default the robot's).
    """

    def __init__(self, plant: Plant, dt: float, Q=None, R=None, u_max: float | None = None):
        import control
        A, B = plant.linearize()
        S = np.zeros((2, 6))
        S[0, 0] = S[1, 4] = 1.0
        Aa = np.block([[A, np.zeros((6, 2))], [S, np.zeros((2, 2))]])
        Ba = np.vstack([B, np.zeros((2, 2))])
        scale = np.array(LQR_STATE_SCALE + LQR_INTEGRAL_SCALE)
        Q = np.diag(1 / scale**2) if Q is None else checks.array(Q, "Q")
        R = np.eye(2) / 8.0**2 if R is None else np.asarray(R, float)
        if Q.shape != (8, 8) or R.shape != (2, 2):
            raise InputError(f"LQI needs Q 8x8 (state and the two integrals) and R 2x2, got {Q.shape} and {R.shape}")
        Ka, _, _ = control.lqr(Aa, Ba, Q, R)
        Ka = np.asarray(Ka)
        self.plant, self.A, self.B, self.dt, self.name = plant, A, B, float(dt), "lqi"
        self.K, self.Ki = Ka[:, :6], Ka[:, 6:]
        self.u_max = _limit(plant, u_max)
        self.eigenvalues = np.sort_complex(np.linalg.eigvals(Aa - Ba @ Ka))
        self.stable = bool(np.all(self.eigenvalues.real < 0))
        self.law()

    def law(self) -> ControlLaw:
        return ControlLaw("lqi", {"K": self.K, "Ki": self.Ki}, self.u_max, self.dt)

    def summary(self) -> dict:
        return {"kind": "lqi", "K": self.K.tolist(), "Ki": self.Ki.tolist(), "A": self.A.tolist(),
                "B": self.B.tolist(), "voltage_limit": self.u_max, "dt": self.dt}


register("lqr", lambda plant, o: LQR(plant, u_max=o.u_max), "linear-quadratic regulator (python-control)")
register("lqi", lambda plant, o: LQI(plant, o.dt, u_max=o.u_max),
         "LQR with integral action on position and heading")
