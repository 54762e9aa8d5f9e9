"""Super-twisting sliding mode (``derive/laws/sta.py``) on the sliding-mode surface.

``sigma = C x``, ``u = sat(-K x + M v)``, ``v = -k1 |sigma|^(1/2) sign(sigma) + w``,
``w_next = w - dt k2 sign(sigma)``, channel by channel; on the design model ``sigma_dot = v + f``.

Design rule (Levant 1998; Moreno and Osorio 2012): for a matched perturbation with
``|f_i_dot| <= L_i``, ``k1 = 1.5 sqrt(L)`` and ``k2 = 1.1 L``.  ``f = CB d`` for an input
disturbance ``d`` in volts; the design assumes ``|d_dot| <= u_max lambda`` (a disturbance that can
sweep the whole voltage range within one time constant ``1/lambda`` of the slowest sliding mode,
``lambda = min |Re(eig)|`` of (20)), so ``L_i = sum_j |(CB)_ij| u_max lambda``.

Uncertain input gain (the robust surface's parameter box).  On a robot of the box
``sigma_dot = f + G v`` with ``G = C Gamma_true (C Gamma_nom)^-1`` diagonal and constant, its range
``[G_min, G_max]`` computed by :func:`~twip_codegen.control.smc_design.design_robust` (``gain_range``).
With ``w' = G w`` this is the super-twisting algorithm with gains ``G k1``, ``G k2``, and the
disturbance enters as ``f = G CB d``, so that robot's own bound is ``|f_dot| <= G L``.  The Levant
pair for that robot, ``G k1 >= 1.5 sqrt(G L)`` and ``G k2 >= 1.1 G L``, holds on every robot of the
box when ``k1 = 1.5 sqrt(L / G_min)`` and ``k2 = 1.1 L`` (``G_max`` does not enter: a larger gain
meets a proportionally larger perturbation).  Without a box (the designed and paper surfaces)
``G_min = 1`` and the rule is the nominal one.  (The nominal rule on the robust surface, ``G``
ignored, left 4 of 1000 robots of +-20 % in a saturated limit cycle: those with ``G_11`` near 0.5,
where ``G k1`` fell below ``1.5 sqrt(G L)``.)
"""

from __future__ import annotations

import math

import numpy as np

from ..core.errors import InputError
from .base import ControlLaw, DesignOptions, register
from .smc import SlidingMode, surface

__all__ = ["SuperTwisting"]


class SuperTwisting:
    """Super-twisting on the surface of a :class:`SlidingMode`.

    Parameters
    ----------
    smc : SlidingMode
        Its surface ``C``, gains ``K``, ``M`` and voltage limit (the reaching law is not used).
    dt : float
        Control period, s.
    perturbation_rate : float, optional
        Bound on ``|d_dot|`` of the matched input disturbance, V/s; default ``u_max lambda``
        (with no voltage limit, the robot's ``voltage_limit`` stands for ``u_max``).
    correction : float
        In (0, 1]: the law's ``M`` times it.  Inside ``|sigma + dt w| <= dt^2 k2`` the implicit
        discretisation gives ``v = -sigma / dt``, deadbeat on the design model; a fraction
        ``c`` leaves ``sigma[k+1] = (1 - c) sigma[k]`` there (the real-loop tuning lowers it when the
        estimator's lag makes the deadbeat loop oscillate).
    """

    def __init__(self, smc: SlidingMode, dt: float, perturbation_rate: float | None = None,
                 correction: float = 1.0):
        if not (isinstance(correction, (int, float)) and not isinstance(correction, bool)
                and 0 < correction <= 1):
            raise InputError(f"correction = {correction!r} (the super-twisting correction per period) "
                             "must be in (0, 1]")
        self.correction = float(correction)
        slowest = float(np.min(np.abs(smc.eigenvalues.real)))
        u_ref = smc.u_max if math.isfinite(smc.u_max) else smc.plant.robot.voltage_limit
        rate = u_ref * slowest if perturbation_rate is None else float(perturbation_rate)
        if not (math.isfinite(rate) and rate > 0):
            raise InputError(f"perturbation rate = {rate} V/s must be a positive finite number")
        CB = smc.C @ smc.B
        report = getattr(smc, "design_report", None)
        g_min, g_max = (float(g) for g in report.gain_range) if report is not None else (1.0, 1.0)
        if not (0 < g_min <= g_max and math.isfinite(g_max)):
            raise InputError(f"input-gain range [{g_min}, {g_max}] of the surface's box must be "
                             "positive and finite")
        L = np.abs(CB).sum(axis=1) * rate
        self.smc, self.dt, self.perturbation_rate, self.L = smc, float(dt), rate, L
        self.gain_range = (g_min, g_max)
        self.root_gain, self.integral_gain = 1.5 * np.sqrt(L / g_min), 1.1 * L
        self.name = "sta"
        self.A, self.B, self.C, self.u_max = smc.A, smc.B, smc.C, smc.u_max
        self.eigenvalues, self.stable = smc.eigenvalues, smc.stable
        self.law()

    def law(self) -> ControlLaw:
        s = self.smc
        return ControlLaw("sta", {"C": s.C, "K": s.K, "M": self.correction * s.M, "root_gain": self.root_gain,
                                  "integral_gain": self.integral_gain}, s.u_max, self.dt)

    def summary(self) -> dict:
        out = self.smc.summary()
        out.pop("reaching_gain", None)
        out.pop("boundary_layer", None)
        return {**out, "kind": "sta", "root_gain": self.root_gain.tolist(),
                "integral_gain": self.integral_gain.tolist(), "perturbation_rate": self.perturbation_rate,
                "L": self.L.tolist(), "gain_range": list(self.gain_range), "dt": self.dt,
                "rule": "k1 = 1.5 sqrt(L / G_min), k2 = 1.1 L, L_i = sum_j |(CB)_ij| |d_dot|max "
                        "(Levant; Moreno-Osorio; G_min the box's smallest input-gain ratio)"}


def _build(plant, options: DesignOptions) -> SuperTwisting:
    smc = surface(plant, options)
    law = SuperTwisting(smc, options.dt, correction=options.correction)
    if options.layer != 1.0:       # Levant's gains for a perturbation rate `layer` times larger
        law = SuperTwisting(smc, options.dt, perturbation_rate=law.perturbation_rate * options.layer,
                            correction=options.correction)
    return law


register("sta", _build, "super-twisting sliding mode on --surface (Levant gains)")
