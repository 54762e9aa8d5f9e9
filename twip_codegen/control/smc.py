"""Sliding-mode control, eqs. (15)-(23): the designed surface and the paper's printed one.

``sigma = C x``, ``u = sat(-K x - M k sigma / (|sigma| + phi))`` with ``K = (CB)^-1 C A`` and
``M = (CB)^-1`` (``k`` the reaching gain, the paper's rho; ``phi`` the boundary layer, the paper's
delta, a name the runtime keeps for the yaw angle).  State order
``[Xr, Xr_dot, theta_p, theta_p_dot, delta, delta_dot]``, input ``[V_L, V_R]`` in V.
"""

from __future__ import annotations

import math

import numpy as np

from ..core import checks
from ..core.defaults import (
    DEFAULT_BOUNDARY_LAYER,
    DEFAULT_POLES,
    DEFAULT_RATE,
    DEFAULT_REACHING_GAIN,
    DEFAULT_SPREAD,
    DEFAULT_X0,
    DEFAULT_YAW_POLE,
    PAPER_BOUNDARY_LAYER,
    PAPER_REACHING_GAIN,
    PAPER_SURFACE,
)
from ..core.errors import InputError
from ..model.native import as_double_ptr, library
from ..model.plant import Plant
from .base import ControlLaw, DesignOptions, register
from .smc_design import design_robust, sampled_gains, sliding_poles_sampled, zoh
from .surface import place_surface
from .surface_file import read_surface

__all__ = ["SlidingMode", "sliding_eigenvalues", "surface", "load_surface"]


def sliding_eigenvalues(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Eigenvalues of the sliding dynamics (20) on ``sigma = C x = 0``, shape (4,).

    Computed in regular form: an orthogonal ``T`` with ``T B = [0; B2]``, then the eigenvalues
    of ``A11 - A12 C2^-1 C1`` (``C T' = [C1 C2]``); the same as the nonzero eigenvalues of
    ``(I - B (CB)^-1 C) A``.
    """
    Q, _ = np.linalg.qr(B, mode="complete")
    T = np.vstack([Q[:, 2:].T, Q[:, :2].T])          # rows: null space of B' first
    At, Ct = T @ A @ T.T, C @ T.T
    C1, C2 = Ct[:, :4], Ct[:, 4:]
    reduced = At[:4, :4] - At[:4, 4:] @ np.linalg.solve(C2, C1)
    return np.sort_complex(np.linalg.eigvals(reduced))


class SlidingMode:
    """Sliding-mode controller, eqs. (15)-(23), with its design model.

    Parameters
    ----------
    plant : Plant
        Whose linear model (A, B) is the design model of the equivalent control (19).
    C : array (2, 6)
        Sliding surface.
    reaching_gain, boundary_layer : float
        Reaching gain (the paper's rho, in sigma-units per second) and boundary layer (the paper's
        delta, in sigma-units) of the reaching law (22); both must be > 0.
    u_max : float, optional
        Symmetric voltage limit in V; defaults to the robot's ``voltage_limit``.
    name : str
    rate : float, optional
        Controller rate in Hz: when given, the equivalent control is the sampled one
        (:func:`~twip_codegen.control.smc_design.sampled_gains`, exact through the zero-order hold) and
        ``eigenvalues`` are the sampled sliding poles as ``log(z) / dt``; otherwise (19).
    """

    def __init__(self, plant: Plant, C, reaching_gain: float, boundary_layer: float,
                 u_max: float | None = None, name: str = "smc", rate: float | None = None):
        C = checks.array(C, "C (sliding surface, 2x6)").copy()
        if C.shape != (2, 6):
            raise InputError(f"sliding surface C must be 2x6 (2 inputs, 6 states), got shape {C.shape}")
        if not np.all(np.isfinite(C)):
            raise InputError("sliding surface C must be finite")
        for label, value in (("reaching_gain", reaching_gain), ("boundary_layer", boundary_layer)):
            if not (checks.is_real(value) and math.isfinite(value) and value > 0):
                raise InputError(
                    f"{label} = {value} must be a positive constant (eq. 22). The paper prints "
                    f"delta = {PAPER_BOUNDARY_LAYER} (boundary layer) and rho = {PAPER_REACHING_GAIN} "
                    "(reaching gain), although its text calls both "
                    "positive: with delta < 0 the law divides by zero at |sigma| = -delta, with "
                    "rho < 0 it drives sigma away from the surface. Use their magnitudes.")
        self.plant, self.C = plant, C
        self.reaching_gain, self.boundary_layer = float(reaching_gain), float(boundary_layer)
        self.u_max = checks.voltage_limit(plant.robot.voltage_limit if u_max is None else u_max)
        self.name = name
        self.A, self.B = plant.linearize()
        CB = C @ self.B
        self.cb_condition = float(np.linalg.cond(CB))
        if not np.isfinite(self.cb_condition) or self.cb_condition > 1e12:
            raise InputError(f"C B is singular (condition number {self.cb_condition:.3g}): the "
                             "equivalent control (19) does not exist for this surface")
        K, M = np.zeros((2, 6)), np.zeros((2, 2))
        status = library().twip_rt_smc_gains(as_double_ptr(np.ascontiguousarray(C)),
                                             as_double_ptr(self.A), as_double_ptr(self.B),
                                             as_double_ptr(K), as_double_ptr(M))
        if status != 0:
            raise InputError("C B is singular: the equivalent control (19) does not exist")
        self.K, self.M = K, M
        self.eigenvalues = sliding_eigenvalues(self.A, self.B, C)
        self.rate = None if rate is None else checks.positive(rate, "controller rate", "Hz")
        if rate is not None:
            rate = self.rate
            self.K, self.M = sampled_gains(C, *zoh(self.A, self.B, 1.0 / rate), 1.0 / rate)
            z = sliding_poles_sampled(C, self.K, self.A, self.B, 1.0 / rate).astype(complex)
            self.eigenvalues = np.sort_complex(np.log(z) * rate)
        self.stable = bool(np.all(self.eigenvalues.real < 0))

    @classmethod
    def design(cls, plant: Plant, poles=DEFAULT_POLES, yaw_pole: float = DEFAULT_YAW_POLE,
               reaching_gain: float = DEFAULT_REACHING_GAIN,
               boundary_layer: float = DEFAULT_BOUNDARY_LAYER, u_max=None):
        """A surface placed by pole placement on the sliding dynamics.

        The forward/pitch surface (row 1) is placed in regular form (python-control's ``place``,
        :func:`~twip_codegen.control.surface.place_surface`) on the common-mode
        input ``V_L = V_R`` so that its sliding dynamics have ``poles`` (three, 1/s); the yaw
        surface (row 2) is ``-yaw_pole delta + delta_dot``.  Row 1 is scaled so that its
        ``theta_p_dot`` coefficient is 1, like the yaw row's ``delta_dot``.  ``reaching_gain`` and
        ``boundary_layer`` default to the magnitudes of the paper's rho and delta.
        """
        poles = checks.conjugate_poles(poles, 3, "sliding poles")
        yaw_pole = checks.real(yaw_pole, "yaw_pole", "1/s")
        if not yaw_pole < 0:
            raise InputError(f"yaw_pole = {yaw_pole:g} 1/s must be < 0 (a stable yaw surface)")
        A, B = plant.linearize()
        b = B[:4, 0] + B[:4, 1]
        c = place_surface(A[:4, :4], b, poles, "forward/pitch subsystem")
        c = c / c[3]
        C = np.zeros((2, 6))
        C[0, :4] = c
        C[1, 4:] = [-yaw_pole, 1.0]
        return cls(plant, C, reaching_gain, boundary_layer, u_max, name="smc-designed")

    @classmethod
    def paper(cls, plant: Plant, u_max=None):
        """The paper's printed surface Ca, Cb, with ``|rho|`` and ``|delta|`` (the printed signs are wrong)."""
        return cls(plant, PAPER_SURFACE, abs(PAPER_REACHING_GAIN), abs(PAPER_BOUNDARY_LAYER), u_max,
                   name="smc-paper")

    @classmethod
    def robust(cls, plant: Plant, spread: float = DEFAULT_SPREAD, distributions: dict | None = None,
               rate: float = DEFAULT_RATE, voltage_limit: float | None = None, **options):
        """The robust design for sampled control over a parameter box
        (:func:`~twip_codegen.control.smc_design.design_robust`; its report is ``design_report``)."""
        report = design_robust(plant, spread, distributions, rate, voltage_limit, **options)
        ctrl = cls(plant, report.C, report.reaching_gain, report.boundary_layer, report.voltage_limit,
                   name="smc-robust", rate=rate if report.sampled else None)
        ctrl.design_report = report
        return ctrl

    def law(self) -> ControlLaw:
        return ControlLaw("smc", {"C": self.C, "K": self.K, "M": self.M, "reaching_gain": self.reaching_gain,
                                  "boundary_layer": self.boundary_layer}, self.u_max)

    def reaching(self) -> str:
        """Theorem 1's reaching condition, as far as it can be evaluated here."""
        return ("with the exact equivalent control and no uncertainty (f = 0), "
                "sigma' sigma_dot = -k sum sigma_i^2/(|sigma_i| + phi) < 0 for sigma != 0 "
                "(k the reaching gain, phi the boundary layer): the reaching condition holds "
                "(k > 0, phi > 0); saturation can break it")

    def summary(self) -> dict:
        return {"kind": "smc", "C": self.C.tolist(), "reaching_gain": self.reaching_gain,
                "boundary_layer": self.boundary_layer,
                "A": self.A.tolist(), "B": self.B.tolist(), "voltage_limit": self.u_max,
                "cb_condition": self.cb_condition,
                "equivalent_control": (f"sampled (ZOH) at {self.rate:g} Hz" if self.rate
                                       else "continuous (19) through a ZOH"),
                **({"design": self.design_report.summary()} if hasattr(self, "design_report") else {})}


def load_surface(spec: str, plant: Plant, rate: float = DEFAULT_RATE, u_max: float | None = None,
                 spread: float = DEFAULT_SPREAD, distributions: dict | None = None, x0=DEFAULT_X0,
                 reaching_gain: float = DEFAULT_REACHING_GAIN,
                 boundary_layer: float = DEFAULT_BOUNDARY_LAYER, speed: float = 1.0) -> SlidingMode:
    """The sliding-mode controller that ``--surface spec`` names, designed on ``plant``.

    Parameters
    ----------
    spec : str
        ``robust`` (:meth:`SlidingMode.robust` over the box ``spread`` / ``distributions`` at
        ``rate`` and ``u_max``, nominal response from ``x0``), ``designed`` (pole placement, with
        ``reaching_gain`` and ``boundary_layer``), ``paper`` (the printed surface with the
        magnitudes of the printed constants) or a surface file
        (:func:`~twip_codegen.control.surface_file.read_surface`; its own gains).
    rate : float
        The run's controller rate, Hz.
    u_max : float, optional
        Voltage limit, V (default: the robot's; a file's limit lowers it, never raises it).
    speed : float
        ``robust`` only: the sliding poles (and the yaw pole) are ``speed`` times those the
        search picks, the reaching gain and boundary layer then follow the design's rules.
    """
    if spec == "designed":
        return SlidingMode.design(plant, reaching_gain=reaching_gain, boundary_layer=boundary_layer,
                                  u_max=u_max)
    if spec == "paper":
        return SlidingMode.paper(plant, u_max=u_max)
    if spec == "robust":
        if speed != 1.0:
            first = SlidingMode.robust(plant, spread=spread, distributions=distributions, rate=rate,
                                       voltage_limit=u_max, x0=tuple(x0)).design_report
            return SlidingMode.robust(plant, spread=spread, distributions=distributions, rate=rate,
                                      voltage_limit=u_max, x0=tuple(x0),
                                      poles=tuple(complex(p) * speed for p in first.poles),
                                      yaw_pole=first.yaw_pole * speed)
        return SlidingMode.robust(plant, spread=spread, distributions=distributions, rate=rate,
                                  voltage_limit=u_max, x0=tuple(x0))
    f = read_surface(spec, rate, robot=plant.robot, u_max=u_max)    # refuses another robot's file
    return SlidingMode(plant, f["C"], f["reaching_gain"], f["boundary_layer"], f["voltage_limit"],
                       name=f["name"], rate=f["rate"])


def surface(plant: Plant, options: DesignOptions) -> SlidingMode:
    """The sliding-mode controller of ``options.surface`` (:func:`load_surface` with the options)."""
    if (options.speed, options.layer) != (1.0, 1.0) and options.surface != "robust":
        raise InputError(f"speed = {options.speed:g}, layer = {options.layer:g}: the tuning knobs act on the "
                         f"robust surface; surface {options.surface!r} has its own (leave them at 1)")
    smc = load_surface(options.surface, plant, rate=1.0 / options.dt, u_max=options.u_max,
                       spread=options.spread, distributions=options.distributions, x0=options.x0,
                       reaching_gain=options.reaching_gain, boundary_layer=options.boundary_layer,
                       speed=options.speed)
    if options.layer != 1.0:
        if not (checks.is_real(options.layer) and math.isfinite(options.layer) and options.layer >= 1):
            raise InputError(f"layer = {options.layer!r} must be a number >= 1 (the reaching gain and the "
                             "boundary layer are scaled by it together)")
        wide = SlidingMode(plant, smc.C, smc.reaching_gain * options.layer, smc.boundary_layer * options.layer,
                           smc.u_max, name=smc.name, rate=smc.rate)
        wide.design_report, wide.layer = smc.design_report, float(options.layer)
        return wide
    return smc


register("smc", surface, "sliding mode, eqs. (15)-(23), on --surface",
         rows={"smc-robust": {"surface": "robust"}, "smc-designed": {"surface": "designed"},
               "smc-paper": {"surface": "paper"}})
