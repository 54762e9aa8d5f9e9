"""Integral sliding mode (``derive/laws/ismc.py``): no reaching phase, no steady-state error under a
constant matched disturbance.

On the sliding-mode surface ``s = C x`` (``K = (CB)^-1 C A``, ``M = (CB)^-1``)::

    sigma = s + z,   z(0) = -C x(0),   z_next = z + dt Lambda s
    u = sat(-K x - M Lambda s - M H sigma - M k sigma/(|sigma| + phi))

Design rule: ``Lambda = diag(lambda, lambda)`` with ``lambda`` the slowest decay rate of the
surface's sliding dynamics, ``min |Re(eig)|`` of (20), so that the integral's pole is no faster
than the sliding motion itself; ``H = diag(eta, eta)`` with the surface rate

    eta = max(lambda, min(SURFACE_RATE_PER_PERIOD / dt, u_max / (||M||_inf phi) - k / phi))

``SURFACE_RATE_PER_PERIOD / dt`` (0.05/dt, 50 1/s at 1 kHz) is the fastest rate the sampled loop of
``sigma`` follows with a wide margin; the second bound holds the voltage box: at the edge of the
boundary layer, ``|sigma_i| = phi``, the discontinuous part ``M (H sigma + k sigma/(|sigma| + phi))``
asks at most ``||M||_inf (eta phi + k) <= u_max`` (``||.||_inf`` the largest row sum), so inside the
layer the surface term alone never drives a motor to its limit.  ``lambda`` is the floor (a
reaching gain that alone fills the box leaves the integral rate).  On the NXTway-GS's robust
surface at 1 kHz and 8 V the box bound is 74 1/s, so eta = 50 1/s; at 4 V it falls below
lambda, and eta = lambda.  Without the
reaching law each ``(s_i, z_i)`` adds poles at ``-lambda`` and ``-eta``.

Saturation: the generated law holds ``z`` while a motor is beyond ``u_max`` and the step would push
it further (conditional integration, ``derive/laws/law.py``).
"""

from __future__ import annotations

import numpy as np

from ..core.errors import InputError
from .base import ControlLaw, DesignOptions, register
from .smc import SlidingMode, surface

__all__ = ["IntegralSlidingMode", "SURFACE_RATE_PER_PERIOD", "surface_rate_rule"]

# eta dt: the rate at which sigma absorbs a matched disturbance, per control period.  The sampled
# loop sigma_{k+1} = (1 - eta dt) sigma_k + dt CB d is stable for eta dt < 2; 0.05 keeps it far
# from that bound (the hold's delay dt/2 costs 1.4 degrees of phase at eta).
SURFACE_RATE_PER_PERIOD = 0.05


def surface_rate_rule(smc: SlidingMode, dt: float, integral_rate: float) -> float:
    """The surface rate ``eta`` (1/s) of the module's rule: the sampled-loop bound
    ``SURFACE_RATE_PER_PERIOD / dt``, the voltage-box bound ``u_max / (||M||_inf phi) - k / phi``
    (no bound for an infinite ``u_max``), and ``integral_rate`` as the floor."""
    sampled = SURFACE_RATE_PER_PERIOD / float(dt)
    phi, k = smc.boundary_layer, smc.reaching_gain
    if np.isfinite(smc.u_max):
        box = smc.u_max / (float(np.abs(smc.M).sum(axis=1).max()) * phi) - k / phi
        sampled = min(sampled, box)
    return float(max(integral_rate, sampled))


class IntegralSlidingMode:
    """Integral sliding mode on the surface of a :class:`SlidingMode`.

    Parameters
    ----------
    smc : SlidingMode
        Its surface ``C``, gains ``K``, ``M``, reaching gain, boundary layer and voltage limit.
    dt : float
        Control period, s (forward-Euler integration of ``z``).
    integral_rate, surface_rate : float, optional
        ``lambda`` and ``eta`` in 1/s (> 0); default: the rules above.
    """

    def __init__(self, smc: SlidingMode, dt: float, integral_rate: float | None = None,
                 surface_rate: float | None = None):
        slowest = float(np.min(np.abs(smc.eigenvalues.real)))
        rate = slowest if integral_rate is None else float(integral_rate)
        if not (np.isfinite(rate) and rate > 0):
            raise InputError(f"integral rate lambda = {rate} 1/s must be > 0 (the surface's slowest "
                             f"sliding rate is {slowest:.3g} 1/s)")
        eta = surface_rate_rule(smc, dt, rate) if surface_rate is None else float(surface_rate)
        if not (np.isfinite(eta) and eta > 0):
            raise InputError(f"surface rate eta = {eta} 1/s must be > 0")
        self.smc, self.dt, self.integral_rate, self.surface_rate = smc, float(dt), rate, eta
        self.name = "ismc"
        self.A, self.B, self.C, self.u_max = smc.A, smc.B, smc.C, smc.u_max
        Lam, H = rate * np.eye(2), eta * np.eye(2)
        # Closed loop on the design model, state [x, z]: the sliding poles, -lambda and -eta per channel.
        Acl = np.block([[smc.A - smc.B @ (smc.K + smc.M @ (Lam + H) @ smc.C), -smc.B @ smc.M @ H],
                        [Lam @ smc.C, np.zeros((2, 2))]])
        self.eigenvalues = np.sort_complex(np.linalg.eigvals(Acl))
        self.stable = bool(np.all(self.eigenvalues.real < 0))
        self.law()   # validates dt and the numbers

    def law(self) -> ControlLaw:
        s = self.smc
        return ControlLaw("ismc", {"C": s.C, "K": s.K, "M": s.M,
                                   "integral_rate": [self.integral_rate, self.integral_rate],
                                   "surface_rate": [self.surface_rate, self.surface_rate],
                                   "reaching_gain": s.reaching_gain, "boundary_layer": s.boundary_layer},
                          s.u_max, self.dt)

    def summary(self) -> dict:
        return {**self.smc.summary(), "kind": "ismc", "integral_rate": self.integral_rate,
                "surface_rate": self.surface_rate, "dt": self.dt,
                "rule": "lambda = min |Re| of the sliding eigenvalues, "
                        f"eta = max(lambda, min({SURFACE_RATE_PER_PERIOD:g}/dt, u_max/(||M||_inf phi) - k/phi)); "
                        "z(0) = -C x(0); z held while a motor beyond u_max "
                        "would be pushed further (conditional integration)"}


def _build(plant, options: DesignOptions) -> IntegralSlidingMode:
    return IntegralSlidingMode(surface(plant, options), options.dt)


register("ismc", _build, "integral sliding mode on --surface (sigma(0) = 0, integral action)")
