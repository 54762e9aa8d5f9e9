"""Linear-quadratic regulators designed for the run's controller rate and voltage limit: LQR
``u = -K x`` and LQR with integral action on position and heading (LQI), by the discrete Riccati
equation on the zero-order-hold model at ``dt`` (:func:`dlqr`: python-control's ``dlqr`` by
SciPy's ``solve_discrete_are``, tested against it; importing python-control costs 1.5 s of
start-up) (the law is sampled and held, as the sliding-mode laws are redesigned per rate); and
``smc-linear``, the robust sliding mode's inner linear law.

Weights follow Bryson's rule: ``Q = diag(1 / LQR_STATE_SCALE^2)`` (``defaults.py``), the input's
``R = I / u_max^2`` from the voltage limit the law is designed for.  The LQI's ``z = [int Xr,
int delta]`` is integrated as the generated law does, ``z[k+1] = z[k] + dt [Xr, delta][k]``, so its
design model is ``[x; z][k+1] = [[Phi, 0], [dt S, I]] [x; z][k] + [Gamma; 0] u[k]``.  ``dlqr``
minimises ``sum x'Qx + u'Ru`` per sample; the continuous cost's ``dt`` scales ``Q`` and ``R``
alike and leaves ``K`` unchanged, so as ``dt -> 0`` the gains tend to the continuous LQR's.
"""

from __future__ import annotations

import math

import numpy as np

from ..core import checks
from ..core.defaults import DEFAULT_DT, LQR_INTEGRAL_SCALE, LQR_STATE_SCALE
from ..core.errors import InputError
from ..model.plant import Plant
from .base import ControlLaw, register
from .smc import surface
from .smc_design import zoh

__all__ = ["LQR", "LQI", "InnerLinear", "bryson_r", "dlqr"]


def dlqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray):
    """Discrete LQR: ``(K, P, z)`` minimising ``sum x'Qx + u'Ru`` for ``x[k+1] = A x[k] + B u[k]``.

    ``P`` (n, n) solves the discrete algebraic Riccati equation (SciPy's ``solve_discrete_are``),
    ``K = (R + B'PB)^-1 B'PA`` (m, n), ``z`` the closed-loop eigenvalues of ``A - B K``: what
    ``control.dlqr`` returns (``tests/test_lqr_dare.py`` compares them).
    """
    from scipy.linalg import solve_discrete_are
    P = solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(B.T @ P @ B + R, B.T @ P @ A)
    return K, P, np.linalg.eigvals(A - B @ K)


def _limit(plant: Plant, u_max) -> float:
    """The voltage limit a Bryson design takes: ``inf`` (the robot's scale then) or a finite
    value in :data:`~twip_codegen.core.checks.DESIGN_VOLTAGE_RANGE`, where ``R = I / u_max^2``
    is a weight the Riccati solver can take (at 1e-7 V it finds no finite solution, at 1e155 V
    ``u_max^2`` overflows)."""
    limit = checks.voltage_limit(plant.robot.voltage_limit if u_max is None else u_max)
    low, high = checks.DESIGN_VOLTAGE_RANGE
    if math.isfinite(limit) and not low <= limit <= high:
        raise InputError(f"voltage limit (--voltage-limit or the robot's voltage_limit) = {limit:g} V is out "
                         f"of range for the LQR and LQI designs (allowed: {low:g} to {high:g} V, or none)")
    return limit


def bryson_r(u_max: float, plant: Plant) -> np.ndarray:
    """Bryson's input weight ``I / u_max^2`` (with no limit, the robot's ``voltage_limit``)."""
    scale = u_max if math.isfinite(u_max) else plant.robot.voltage_limit
    return np.eye(2) / scale ** 2


def _speed(speed) -> float:
    if not (checks.is_real(speed) and math.isfinite(speed) and speed > 0):
        raise InputError(f"speed = {speed!r} (the tuning knob, 1 = Bryson's rule) must be a positive number")
    return float(speed)


def _dt(dt) -> float:
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0):
        raise InputError(f"control period dt = {dt} s must be a positive number (the LQR is designed "
                         "on the zero-order-hold model at dt)")
    return dt


class LQR:
    """Discrete linear-quadratic regulator ``u[k] = -K x[k]`` for the control period ``dt``.

    Parameters
    ----------
    plant : Plant
        Design model (its linearisation ``A`` (6, 6), ``B`` (6, 2)).
    dt : float
        Control period, s; ``K`` minimises the cost on the ZOH model ``(Phi, Gamma)`` at ``dt``.
    Q, R : arrays (6, 6), (2, 2), optional
        Default Bryson's rule (``LQR_STATE_SCALE``, ``R = I / u_max^2``).
    u_max : float, optional
        Voltage limit, V (default the robot's); also sets the default ``R``.
    speed : float
        Tuning knob (> 0): the default ``Q`` times ``speed^2`` (Bryson's scales over ``speed``).
    """

    rule = "discrete LQR (dlqr on the ZOH model at dt), Bryson: Q = diag(1/scale^2), R = I/u_max^2"

    def __init__(self, plant: Plant, dt: float = DEFAULT_DT, Q=None, R=None, u_max: float | None = None,
                 speed: float = 1.0):
        A, B = plant.linearize()
        self.u_max = _limit(plant, u_max)
        self.dt = _dt(dt)
        self.speed = _speed(speed)
        Q = np.diag(self.speed**2 / np.array(LQR_STATE_SCALE) ** 2) if Q is None else checks.array(Q, "Q")
        R = bryson_r(self.u_max, plant) if R is None else np.asarray(R, float)
        if Q.shape != (6, 6) or R.shape != (2, 2):
            raise InputError(f"LQR needs Q 6x6 and R 2x2, got {Q.shape} and {R.shape}")
        Phi, Gamma = zoh(A, B, self.dt)
        K, _, z = dlqr(Phi, Gamma, Q, R)
        self.plant, self.K, self.A, self.B, self.name = plant, np.asarray(K), A, B, "lqr"
        self.Q, self.R = Q, R
        self.eigenvalues_z = np.sort_complex(np.asarray(z, complex))
        # Closed-loop poles as log(z)/dt, 1/s (comparable with the continuous designs).
        self.eigenvalues = np.sort_complex(np.log(self.eigenvalues_z) / self.dt)
        self.stable = bool(np.all(np.abs(self.eigenvalues_z) < 1))

    def law(self) -> ControlLaw:
        return ControlLaw("linear", {"K": self.K}, self.u_max)

    def summary(self) -> dict:
        return {"kind": "linear", "K": self.K.tolist(), "A": self.A.tolist(), "B": self.B.tolist(),
                "voltage_limit": self.u_max, "dt": self.dt, "R": self.R.tolist(), "speed": self.speed,
                "closed_loop_poles_s": self.eigenvalues.tolist(), "rule": self.rule}


class LQI:
    """Discrete LQR with integral action on ``Xr`` and ``delta``: ``u = -K x - K_i z``.

    Parameters
    ----------
    plant : Plant
        Design model (its linearisation).
    dt : float
        Control period, s (forward-Euler integration of ``z`` and the ZOH design model).
    Q : array (8, 8), optional
        Weight of ``[x, z]``; default Bryson's rule (``LQR_STATE_SCALE``, ``LQR_INTEGRAL_SCALE``).
    R : array (2, 2), optional
        Default ``I / u_max^2``.
    u_max : float, optional
        Voltage limit, V (default the robot's).
    speed : float
        Tuning knob (> 0): the default ``Q`` times ``speed^2``.
    integral : float
        The integrals' scales (``LQR_INTEGRAL_SCALE``) times ``integral`` (>= 1): slower integral action.
    """

    rule = ("discrete LQR on the ZOH model augmented with z[k+1] = z[k] + dt [Xr, delta], Bryson: "
            "Q = diag(1/scale^2) with the integrals' scales, R = I/u_max^2")

    def __init__(self, plant: Plant, dt: float, Q=None, R=None, u_max: float | None = None,
                 speed: float = 1.0, integral: float = 1.0):
        A, B = plant.linearize()
        self.u_max = _limit(plant, u_max)
        self.dt = _dt(dt)
        self.speed = _speed(speed)
        S = np.zeros((2, 6))
        S[0, 0] = S[1, 4] = 1.0
        Phi, Gamma = zoh(A, B, self.dt)
        Pa = np.block([[Phi, np.zeros((6, 2))], [self.dt * S, np.eye(2)]])
        Ga = np.vstack([Gamma, np.zeros((2, 2))])
        if not (checks.is_real(integral) and math.isfinite(integral) and integral >= 1):
            raise InputError(f"integral = {integral!r} (the integrals' scale factor) must be a number >= 1")
        self.integral = float(integral)
        scale = np.array(LQR_STATE_SCALE + tuple(s * self.integral for s in LQR_INTEGRAL_SCALE))
        Q = np.diag(self.speed**2 / scale**2) if Q is None else checks.array(Q, "Q")
        R = bryson_r(self.u_max, plant) if R is None else np.asarray(R, float)
        if Q.shape != (8, 8) or R.shape != (2, 2):
            raise InputError(f"LQI needs Q 8x8 (state and the two integrals) and R 2x2, got {Q.shape} and {R.shape}")
        Ka, _, z = dlqr(Pa, Ga, Q, R)
        Ka = np.asarray(Ka)
        self.plant, self.A, self.B, self.name = plant, A, B, "lqi"
        self.K, self.Ki, self.R = Ka[:, :6], Ka[:, 6:], R
        self.eigenvalues_z = np.sort_complex(np.asarray(z, complex))
        self.eigenvalues = np.sort_complex(np.log(self.eigenvalues_z) / self.dt)
        self.stable = bool(np.all(np.abs(self.eigenvalues_z) < 1))
        self.law()

    def law(self) -> ControlLaw:
        return ControlLaw("lqi", {"K": self.K, "Ki": self.Ki}, self.u_max, self.dt)

    def summary(self) -> dict:
        return {"kind": "lqi", "K": self.K.tolist(), "Ki": self.Ki.tolist(), "A": self.A.tolist(),
                "B": self.B.tolist(), "voltage_limit": self.u_max, "dt": self.dt, "R": self.R.tolist(),
                "speed": self.speed, "integral": self.integral,
                "closed_loop_poles_s": self.eigenvalues.tolist(), "rule": self.rule}


class InnerLinear:
    """A sliding-mode law's inner linear law as plain state feedback, ``u = -(K + (k/phi) M C) x``.

    Inside its boundary layer (``|sigma_i| <= phi``, where the robust SMC spends nearly all its
    time) the reaching law ``k sigma/(|sigma| + phi)`` is about ``(k/phi) sigma``, so the SMC is
    this linear law there.

    Parameters
    ----------
    smc : SlidingMode
        Its ``C``, ``K``, ``M``, reaching gain ``k``, boundary layer ``phi`` and voltage limit.
    """

    rule = "u = -(K + (k/phi) M C) x: the sliding mode's law inside its boundary layer"

    def __init__(self, smc):
        self.smc, self.name = smc, "smc-linear"
        self.K = smc.K + (smc.reaching_gain / smc.boundary_layer) * smc.M @ smc.C
        self.u_max, self.A, self.B = smc.u_max, smc.A, smc.B
        dt = 1.0 / smc.rate if smc.rate else None
        if dt:
            Phi, Gamma = zoh(self.A, self.B, dt)
            z = np.linalg.eigvals(Phi - Gamma @ self.K).astype(complex)
            self.eigenvalues = np.sort_complex(np.log(z) / dt)
            self.stable = bool(np.all(np.abs(z) < 1))
        else:
            self.eigenvalues = np.sort_complex(np.linalg.eigvals(self.A - self.B @ self.K))
            self.stable = bool(np.all(self.eigenvalues.real < 0))

    def law(self) -> ControlLaw:
        return ControlLaw("linear", {"K": self.K}, self.u_max)

    def summary(self) -> dict:
        return {"kind": "linear", "K": self.K.tolist(), "A": self.A.tolist(), "B": self.B.tolist(),
                "voltage_limit": self.u_max, "rule": self.rule, "of": self.smc.summary()}


def _inner(plant, options):
    return InnerLinear(surface(plant, options))


register("lqr", lambda plant, o: LQR(plant, o.dt, u_max=o.u_max, speed=o.speed),
         "discrete linear-quadratic regulator for the run's rate and voltage limit (discrete Riccati equation)")
register("lqi", lambda plant, o: LQI(plant, o.dt, u_max=o.u_max, speed=o.speed, integral=o.integral),
         "discrete LQR with integral action on position and heading")
register("smc-linear", _inner, "the sliding mode's inner linear law K + (k/phi) M C on --surface, "
         "as plain state feedback")
