"""nxtOSEK's published balancer: what NXTway-GS and EV3 owners run (``shared/paper/ROBOTS.md``,
"The nxtOSEK balancer"; gains from ``balancer_param.c`` as in ``shared/TOOLCHAIN.md``).

Its gains are the published numbers, not a design: Yamamoto's continuous LQR on
``[theta, psi, theta_dot, psi_dot, integral of theta]`` (wheel angle, pitch) for the NXTway-GS.
On another robot they are still those numbers (it is what an owner would run).

- At the sensor level (``--sensors``) it runs its own algorithm in ``twip_balance.c``
  (``TWIP_BAL_NXTOSEK``): pitch integrated from ``gyro - gyro_offset`` with the fixed calibrated
  offset, wheel angle ``theta = mean(count / K_e + psi)``, wheel speed from a low-pass of
  ``theta`` (``A_D``) differenced, the integral of the wheel-angle error, a reference from the
  low-passed speed command (``A_R``), ``volts = K_F (ref - state) + K_I integral``,
  ``PWM = 100 volts / (0.001089 mV - 0.625)``, the turn ``+-K_PHIDOT cmd_turn / 100``, saturated
  and truncated to whole per cent.
- With the full state (``--sensors ideal``) it is the same law on the state, as the generated
  ``lqi`` kind: ``u = -K x - K_i z``, ``z = integral of [Xr, delta]``, with
  ``K = [K_F0/r, K_F2/r, K_F1, K_F3, 0, 0]`` on each motor (``theta = Xr / r``) and
  ``K_i = [K_I / r, 0]``; no yaw feedback (nxtOSEK has none).
"""

from __future__ import annotations

import numpy as np

from ..core import checks
from .base import ControlLaw, register

__all__ = ["NxtOsek", "K_F", "K_I", "A_D", "A_R", "K_THETADOT", "K_PHIDOT"]

K_F = (-0.870303, -31.9978, -1.1566, -2.78873)   # V/rad, V/rad, V s/rad, V s/rad
K_I = -0.44721                                     # V/(rad s)
A_D = 0.8                                          # wheel-angle low-pass factor
A_R = 0.996                                        # speed-command low-pass factor
K_THETADOT = 7.5                                   # rad/s of the wheels at command 100
K_PHIDOT = 25.0                                    # PWM per cent of a full turn command


class NxtOsek:
    """The nxtOSEK balancer on a robot (its planar linear model for the turn gain), at period dt."""

    name = "nxtosek"

    def __init__(self, plant, dt: float, u_max: float | None = None):
        r = plant.robot.parameters["wheel_radius"]
        self.plant, self.dt = plant, float(dt)
        self.u_max = checks.voltage_limit(plant.robot.voltage_limit if u_max is None else u_max)
        row = [K_F[0] / r, K_F[2] / r, K_F[1], K_F[3], 0.0, 0.0]
        self.K = np.array([row, row])
        self.Ki = np.array([[K_I / r, 0.0], [K_I / r, 0.0]])
        A, B = plant.linearize()
        S = np.zeros((2, 6))
        S[0, 0] = S[1, 4] = 1.0
        Aa = np.block([[A, np.zeros((6, 2))], [S, np.zeros((2, 2))]])
        Ba = np.vstack([B, np.zeros((2, 2))])
        eig = np.linalg.eigvals(Aa - Ba @ np.hstack([self.K, self.Ki]))
        self.eigenvalues = np.sort_complex(eig)
        # the yaw integrator and yaw angle stay at 0 (no yaw feedback): stable up to those
        self.stable = bool(np.all(eig.real[np.abs(eig) > 1e-9] < 0))
        # The turn rate a full turn command gives (K_PHIDOT % differential at 8 V nominal
        # full scale) in the yaw row of the linear model: delta_dot = -B6 dV / A66.
        from ..sim.sensors import SENSOR_PRESETS
        dv = K_PHIDOT / 100 * SENSOR_PRESETS["nxt"].full_scale_voltage
        a66 = A[5, 5]
        yaw = abs((B[5, 0] * dv - B[5, 1] * dv) / a66) if a66 < 0 else 0.0
        self.turn_gain = float(yaw)
        self.balance = {"algorithm": "nxtosek", "numbers": [*K_F, K_I, A_D, A_R, K_PHIDOT],
                        "turn_gain": self.turn_gain, "speed_gain": K_THETADOT * r}

    def law(self) -> ControlLaw:
        return ControlLaw("lqi", {"K": self.K, "Ki": self.Ki}, self.u_max, self.dt)

    def summary(self) -> dict:
        return {"kind": "lqi", "source": "nxtOSEK balancer_param.c (published gains)",
                "K_F": list(K_F), "K_I": K_I, "A_D": A_D, "A_R": A_R, "K_THETADOT": K_THETADOT,
                "K_PHIDOT": K_PHIDOT, "K": self.K.tolist(), "Ki": self.Ki.tolist(),
                "voltage_limit": self.u_max, "dt": self.dt, "turn_gain": self.turn_gain,
                "speed_gain": K_THETADOT * self.plant.robot.parameters["wheel_radius"]}


register("nxtosek", lambda plant, o: NxtOsek(plant, o.dt, u_max=o.u_max),
         "nxtOSEK's published balancer (its gains; its own estimator at the sensor level)")
