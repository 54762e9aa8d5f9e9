"""What a log says about a robot model: the balancer's replay and the held-out fit.

- :func:`replay_match`: the logged readings fed through the known balancer (the compiled
  ``twip_balancer``, as the firmware runs it) give the logged PWM: the share of rows where both
  wheels agree within 1 %.  A low share says the log is not from that balancer (or its rows are
  shifted), whatever the fit says.
- :func:`closed_loop_log`: the candidate robot in the closed loop with the same balancer (built for
  the base robot, as the firmware was), the log's commands, battery and period, the sensor model's
  quantisation and noise; its log, in the log's format.
- :func:`nrmse`: per signal, ``|y_log - y_model| / |y_log - mean(y_log)|`` (0 a perfect fit, 1 no
  better than the mean), over the signals of :func:`signals`: ``tilt`` (deg, the gyro integrated
  after its mean, as the balancer integrates it), ``tilt_rate`` (the gyro, counts), ``wheel``
  (mean encoder count), ``yaw`` (encoder difference, counts), ``pwm`` (mean, per cent).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

__all__ = ["balancer_for", "replay_match", "closed_loop_log", "signals", "nrmse", "SIGNALS"]

SIGNALS = ("tilt", "tilt_rate", "wheel", "yaw", "pwm")


def balancer_for(controller: str, design_plant, sensors, dt: float):
    """The controller the log's firmware ran: nxtOSEK's published balancer, or a law of this
    toolkit designed and tuned for the base robot's loop as ``twip export --api nxtosek`` does."""
    if controller == "nxtosek":
        from ..control.nxtosek import NxtOsek
        return NxtOsek(design_plant, dt)
    from ..control import DesignOptions
    from ..control.realloop import tune
    ctrl, _ = tune(controller, design_plant, sensors, DesignOptions(dt=dt))
    return ctrl


def _commands(log, plant, turn_gain: float):
    from ..control.nxtosek import K_THETADOT
    r = plant.robot.parameters["wheel_radius"]
    return log["cmd_forward"] / 100.0 * K_THETADOT * r, -log["cmd_turn"] / 100.0 * turn_gain


def replay_match(log, design_plant, controller, sensors) -> float:
    """Share of rows (0..1) where the balancer, fed the logged readings, returns the logged PWM
    (both wheels within 1 %)."""
    from ..control.nxtosek import NxtOsek
    from ..sim.sensors import Balancer
    bal = Balancer(design_plant, controller, sensors, sensors.period)
    v, w = _commands(log, design_plant, NxtOsek(design_plant, sensors.period).turn_gain)
    ok = 0
    for k in range(log.n):
        _, pwm, _, _ = bal.step(log["gyro"][k], log["count_l"][k], log["count_r"][k], log["battery_mv"][k],
                                speed=v[k], turn_rate=w[k])
        ok += abs(pwm[0] - log["pwm_l"][k]) <= 1 and abs(pwm[1] - log["pwm_r"][k]) <= 1
    return ok / log.n


def closed_loop_log(robot, log, design_plant, controller, sensors, seed: int = 0) -> dict:
    """The log ``robot`` gives in the closed loop with the log's balancer and commands (see the
    module docstring); its gyro's true offset is the log's mean reading."""
    from ..control.nxtosek import NxtOsek
    from ..model.plant import Plant
    from ..sim.sensors import simulate_sensors
    from .log import log_from_run
    plant = Plant(robot)
    dt = log.period
    offset = float(np.mean(log["gyro"]))
    model = replace(sensors, period=dt, gyro_offset=offset,
                    gyro_offset_error=float(np.median(log["gyro_offset"])) - offset,
                    battery_voltage=float(np.mean(log["battery_mv"])) / 1000.0)
    turn_gain = NxtOsek(design_plant, dt).turn_gain
    v, w = _commands(log, plant, turn_gain)
    t_end = dt * (log.n - 1)
    run = simulate_sensors(plant, controller, np.zeros(6), model, t_end=t_end, dt=dt, seed=seed, v_ref=v,
                           yaw_rate_ref=w)
    return log_from_run(run, plant, design_plant, seed, v, w)


def signals(data: dict, period: float) -> dict:
    """The compared signals of a log (see the module docstring), each (n,)."""
    gyro = np.asarray(data["gyro"], dtype=float)
    return {"tilt": np.cumsum(gyro - gyro.mean()) * period,      # counts s = deg on the NXT's 1 count/(deg/s)
            "tilt_rate": gyro,
            "wheel": (np.asarray(data["count_l"]) + np.asarray(data["count_r"])) / 2,
            "yaw": np.asarray(data["count_r"]) - np.asarray(data["count_l"]),
            "pwm": (np.asarray(data["pwm_l"]) + np.asarray(data["pwm_r"])) / 2}


def nrmse(log_data: dict, model_data: dict, period: float) -> dict:
    """Per signal of :func:`signals`: ``|y - y_model| / |y - mean(y)|`` (None for a constant signal)."""
    a, b = signals(log_data, period), signals(model_data, period)
    out = {}
    for key in SIGNALS:
        n = min(len(a[key]), len(b[key]))
        y, m = a[key][:n], b[key][:n]
        spread = float(np.linalg.norm(y - y.mean()))
        out[key] = float(np.linalg.norm(y - m) / spread) if spread > 0 else None
    return out
