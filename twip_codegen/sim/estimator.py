"""The sensor-level balancer's numbers: the estimator's design and ``twip_balance_config``.

``twip_balancer_step`` (``generated/c/twip_balance.c``: the estimator of ``derive/laws/estimator.py``,
the controller's law, the battery compensation and the quantisation) is configured per robot,
controller, sensor model and period by :func:`balance_config`; the estimator's gains come from
:func:`estimator_design`.

Estimator design rules (per robot and rate; stated, not tuned):

- ``w_c = 2 p_u``: the bandwidth a balancing loop needs at least, ``p_u`` the linear model's
  unstable pole (the rate at which the robot falls, 7.44 1/s for the NXTway-GS);
- wheel-speed filter: time constant ``tau_v = tan(phi_v) / w_c`` (``phi_v`` = 10 degrees of
  phase lag at ``w_c``, or the phase a controller's real-loop tuning chose, its
  ``speed_filter_phase``), at least one period; ``a = dt / (tau_v + dt)`` (0.253 at 4 ms for the
  NXTway-GS, where nxtOSEK uses 0.2);
- gyro-offset tracker: natural frequency ``w_b = w_c / 50`` (0.30 rad/s for the NXTway-GS),
  damping 1: well below the balance loop, whose slow poles are near 1-2 rad/s, since the
  tracker high-passes the pitch (at ``w_c / 20`` the robust SMC, ISMC and STA fell within
  2.5 s at 4 ms with the ``nxt`` sensors; at ``w_c / 50`` all stayed up, also with a 2-count
  offset error, 0.2 counts/s drift and 1 count noise);
- accelerometer (when declared): complementary crossover ``k_a = w_c / 20``;
- command shaping: the speed and turn commands through a first-order low-pass of time constant
  :data:`COMMAND_TAU` (1 s: nxtOSEK's ``A_R = 0.996`` at 4 ms, ``tau = dt / (1 - A_R)``), so that
  every law takes a full-range stick step as an nxtOSEK owner's robot takes it
  (``command_alpha = tau / (tau + dt)``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..core.errors import InputError
from .sensor_ctypes import BalanceConfig
from .sensor_model import SensorModel

__all__ = ["EstimatorDesign", "estimator_design", "nxtosek_gains", "balance_config", "COMMAND_TAU"]

_TAU_V_PHASE = math.radians(10.0)   # speed filter's phase lag at w_c
_BANDWIDTH_FACTOR = 2.0             # w_c = 2 p_u
_TRACKER_RATIO = 50.0               # w_b = w_c / 50
_ACCEL_RATIO = 20.0                 # k_a = w_c / 20
_ENCODER_JUMP_SPEED = 200.0         # rad/s of a motor: a larger change in one period is a fault
_BATTERY_MIN = 1.0                  # V of full-scale voltage below which no PWM is given
#: s: the commands' low-pass (nxtOSEK's A_R = 0.996 at 4 ms)
COMMAND_TAU = 1.0


@dataclass(frozen=True)
class EstimatorDesign:
    """The estimator's gains by the rules of this module's docstring."""

    unstable_pole: float      # 1/s
    bandwidth: float          # w_c, rad/s
    speed_tau: float          # s
    speed_alpha: float        # 1
    offset_wn: float          # rad/s
    accel_gain: float         # 1/s (0 without an accelerometer)

    def summary(self) -> dict:
        return asdict(self)


def estimator_design(plant, sensors: SensorModel, dt: float, speed_phase: float | None = None) -> EstimatorDesign:
    """The estimator's gains for a robot (its planar linear model) at period ``dt``; ``speed_phase``
    the speed filter's phase lag at ``w_c``, deg (default 10)."""
    from ..model.plant import Plant
    A, _ = Plant(plant.robot, "physics-linear").linearize()
    eig = np.linalg.eigvals(A)
    p_u = float(max(eig.real.max(), 0.0))
    if p_u <= 0:
        p_u = 1.0 / dt / 100          # a stable robot: a loop at a hundredth of the rate
    w_c = _BANDWIDTH_FACTOR * p_u
    phase = _TAU_V_PHASE if speed_phase is None else math.radians(float(speed_phase))
    if not 0 < phase < math.pi / 2:
        raise InputError(f"speed filter phase = {math.degrees(phase):g} deg must be in (0, 90) deg")
    tau = max(math.tan(phase) / w_c, dt)
    return EstimatorDesign(p_u, w_c, tau, dt / (tau + dt), w_c / _TRACKER_RATIO,
                           w_c / _ACCEL_RATIO if sensors.accelerometer else 0.0)


def nxtosek_gains(controller) -> dict | None:
    """The nxtOSEK algorithm's numbers of a controller that runs it (``controller.balance``)."""
    return getattr(controller, "balance", None)


def balance_config(plant, controller, sensors: SensorModel, dt: float) -> BalanceConfig:
    """The ``twip_balance_config`` of a robot, controller and sensor model at period ``dt``."""
    from ..model.plant import Plant
    from .reference import reference_gain
    design = estimator_design(plant, sensors, dt, getattr(controller, "speed_filter_phase", None))
    robot = plant.robot.parameters
    A, B = Plant(plant.robot, "physics-linear").linearize()
    try:
        G = reference_gain(A, B)
    except InputError:
        G = np.zeros((3, 2))
    c = BalanceConfig()
    c.algorithm, c.has_accel = 0, int(sensors.accelerometer)
    c.dt, c.gyro_scale, c.encoder_scale = dt, sensors.gyro_scale, sensors.encoder_scale
    c.wheel_radius, c.track_width = robot["wheel_radius"], robot["track_width"]
    c.speed_alpha, c.offset_wn, c.accel_gain = design.speed_alpha, design.offset_wn, design.accel_gain
    c.gyro_offset = sensors.gyro_offset + sensors.gyro_offset_error
    c.gyro_min, c.gyro_max = sensors.gyro_min, sensors.gyro_max
    c.encoder_jump = _ENCODER_JUMP_SPEED * dt * sensors.encoder_scale
    c.battery_gain, c.battery_offset = sensors.battery_gain, sensors.battery_offset
    c.battery_min, c.pwm_max = _BATTERY_MIN, sensors.pwm_max
    c.command_alpha = COMMAND_TAU / (COMMAND_TAU + dt)
    for i, v in enumerate(np.asarray(G, float).reshape(-1)):
        c.ref_gain[i] = v
    nxt = nxtosek_gains(controller)
    estimate = getattr(controller, "nxtosek_estimate", None)
    if nxt is not None or estimate is not None:
        # 1: nxtOSEK's algorithm whole; 2: its estimate, then the controller's law (estimate: the
        # published numbers a controller carries to run its law on nxtOSEK's estimator)
        c.algorithm = 1 if nxt is not None else 2
        for i, v in enumerate((nxt or estimate)["numbers"]):
            c.nxt[i] = v
        c.turn_gain = (nxt or estimate)["turn_gain"]
    return c
