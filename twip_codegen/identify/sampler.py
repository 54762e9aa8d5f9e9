"""Physically consistent robots around a base robot: an owner's robot that is not the preset.

:func:`perturbed_robot` changes what an owner changes (another battery's mass, a taller body,
other tyres, another motor's constants) and rebuilds the inertias from the shapes by the rules the
NXTway-GS preset states (Yamamoto 2008: the body a uniform slab, ``Jp = Mp l^2 / 3`` with
``l = H / 2``, ``Jpd = Mp (D^2 + depth^2) / 12``; the wheels discs, ``Jw = Mw r^2 / 2``), so every
robot drawn is one a rigid body can be.  It keeps only robots that the balancer the owner runs
(nxtOSEK's published gains) holds up in its linear model, as an owner's robot that balances.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.errors import RobotError
from ..model.robot import Robot, check_inertias, load_robot, validate_parameters

__all__ = ["perturbed_robot", "unstable_pole", "SHAPE_SPREAD"]

#: Each shape quantity is the base's times a log-uniform factor in [1/(1+s), 1+s].
SHAPE_SPREAD = {"body_mass": 0.35, "height": 0.8, "depth": 0.2, "track_width": 0.15, "wheel_mass": 0.3,
                "wheel_radius": 0.25, "torque_constant": 0.15, "back_emf_constant": 0.15,
                "armature_resistance": 0.2, "rotor_inertia": 0.4, "motor_friction": 0.4}


def unstable_pole(robot) -> float:
    """The open-loop unstable pole of the ``physics-linear`` model, 1/s (largest real eigenvalue)."""
    from ..model.plant import Plant
    A, _ = Plant(robot, "physics-linear").linearize()
    return float(np.max(np.linalg.eigvals(A).real))


def perturbed_robot(base: Robot | str = "nxtway-gs", rng: np.random.Generator | int = 0, scale: float = 1.0,
                    min_pole_change: float = 0.0, name: str = "perturbed", attempts: int = 1000) -> Robot:
    """A random physically consistent robot near ``base`` (see the module docstring).

    Parameters
    ----------
    base : Robot or preset name
    rng : numpy Generator or seed
    scale : float
        Multiplies every spread of :data:`SHAPE_SPREAD`.
    min_pole_change : float
        Keep only robots whose unstable pole differs from the base's by at least this fraction.
    attempts : int
        Draws before giving up.

    Returns
    -------
    Robot
        Validated (ranges, inertia triangle inequalities), held up by nxtOSEK's gains.
    """
    from ..control.nxtosek import NxtOsek
    from ..model.plant import Plant
    base = load_robot(base)
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    b = base.parameters
    base_pole = unstable_pole(base)
    height = 2 * b["com_distance"]
    # the depth the base's yaw inertia implies by the slab rule (Jpd = Mp (D^2 + depth^2) / 12)
    depth = math.sqrt(max(12 * b["body_yaw_inertia"] / b["body_mass"] - b["track_width"] ** 2, 1e-6))
    for _ in range(attempts):
        f = {k: math.exp(rng.uniform(-1, 1) * math.log1p(s * scale)) for k, s in SHAPE_SPREAD.items()}
        Mp, H, dep, D = b["body_mass"] * f["body_mass"], height * f["height"], depth * f["depth"], \
            b["track_width"] * f["track_width"]
        Mw, r = b["wheel_mass"] * f["wheel_mass"], b["wheel_radius"] * f["wheel_radius"]
        com = H / 2
        params = dict(b, body_mass=Mp, com_distance=com, body_pitch_inertia=Mp * com**2 / 3,
                      body_yaw_inertia=Mp * (D**2 + dep**2) / 12, wheel_mass=Mw, wheel_radius=r,
                      wheel_inertia=Mw * r**2 / 2, track_width=D,
                      torque_constant=b["torque_constant"] * f["torque_constant"],
                      back_emf_constant=b["back_emf_constant"] * f["back_emf_constant"],
                      armature_resistance=b["armature_resistance"] * f["armature_resistance"],
                      rotor_inertia=b["rotor_inertia"] * f["rotor_inertia"],
                      motor_friction=b["motor_friction"] * f["motor_friction"],
                      body_roll_inertia=Mp * (H**2 + dep**2) / 12, wheel_diametral_inertia=Mw * r**2 / 4)
        try:
            params = validate_parameters(params, name)
            check_inertias(params, name)
        except RobotError:          # a body no rigid slab is (a short, wide one): draw again
            continue
        robot = Robot(name, params, base.voltage_limit, description=f"a random robot near {base.name}",
                      source="twip_codegen.identify.sampler.perturbed_robot")
        if abs(unstable_pole(robot) / base_pole - 1) < min_pole_change:
            continue
        if NxtOsek(Plant(robot, "physics-linear"), 0.004).stable:
            return robot
    raise ValueError(f"no robot near {base.name} in {attempts} draws is held up by nxtOSEK's gains with its "
                     f"pole {min_pole_change:.0%} from the base's")
