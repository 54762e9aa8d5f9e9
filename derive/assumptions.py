"""The named sets of modelling assumptions that the one derivation path takes.

``physics`` (the default model of the toolkit)
    Independent wheels (``x_L = Xr - D delta/2``, ``x_R = Xr + D delta/2``, ``Xr`` the mean of the
    wheel centres); back-EMF on the motor's speed relative to the chassis; rotor inertia ``n^2 Jm``
    and viscous friction ``fm`` acting between wheel and chassis, ``fw`` between wheel and floor;
    gear ratio ``n``.  Nonlinear.

``paper``
    The paper's linear form: the left wheel moves ``omega`` times as far as the right wheel
    (``x_L = omega Xr``, ``Xr`` the right wheel, which is also the chassis' reference point);
    back-EMF on the wheel's absolute speed; no rotor inertia, friction or gearing; yaw from
    eq. (11) alone, with no kinematic link between ``delta`` and the wheels.

``paper-independent``
    The paper's motor and drivetrain (absolute back-EMF, no rotor inertia, friction or gearing)
    on independent wheels.  Its forward/pitch block must equal the paper form at ``omega = 1``;
    the tests use it for that check.

All models here neglect motor inductance and, like the paper's planar free-body diagrams, the
three-dimensional coupling of yaw rate into pitch (centrifugal terms in ``delta_dot^2``).  The
model ``physics-3d`` (:mod:`derive.model3d`, checked by :mod:`derive.kane3d`) keeps that coupling;
its equations are not built from one set of planar assumptions, so it is not in :data:`MODELS`
(its C functions come from :mod:`derive.codegen.physics3d`).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Assumptions", "MODELS"]


@dataclass(frozen=True)
class Assumptions:
    """A named set of modelling assumptions.

    Attributes
    ----------
    name : str
        Model name.
    wheel_coupling : str
        ``"independent"`` or ``"omega"`` (``x_L = omega x_R``).
    back_emf : str
        ``"relative"`` (motor speed relative to the chassis) or ``"absolute"`` (wheel speed).
    drivetrain_losses : bool
        Keep gear ratio ``n``, rotor inertia ``Jm`` and frictions ``fm``, ``fw``; otherwise
        ``n = 1`` and the others are zero.
    """

    name: str
    wheel_coupling: str
    back_emf: str
    drivetrain_losses: bool


MODELS = {
    "physics": Assumptions("physics", "independent", "relative", True),
    "paper": Assumptions("paper", "omega", "absolute", False),
    "paper-independent": Assumptions("paper-independent", "independent", "absolute", False),
}
