"""The sensors a study runs a robot with (:func:`report_sensors`) and the settling band's floor in a
noisy loop (:data:`NOISE_FLOOR_FACTOR`): shared by the report's sensor level, its rates study and
the fronts."""

from __future__ import annotations

from dataclasses import replace

__all__ = ["NOISE_FLOOR_FACTOR", "report_sensors"]

#: the settling band's floor in a noisy loop: this many times the largest |theta_p| of the same loop at
#: rest (after its start-up), rad
NOISE_FLOOR_FACTOR = 1.0


def report_sensors(robot):
    """The sensors of the report's sensor level for ``robot``: its file's ``[sensors]`` table, else its
    preset's (``ROBOT_SENSORS``), else the NXT's sensor types with a battery that gives the robot's
    own voltage limit at 100 % PWM (named so: a robot that declares no sensors, e.g. the Caltech
    Segway, is not run at the NXT's 8 V full scale)."""
    from ..sim.sensors import ROBOT_SENSORS, SENSOR_PRESETS, sensors_from_table
    if robot.sensors is not None:
        return sensors_from_table(robot.sensors, f"{robot.name} [sensors]")
    if robot.name in ROBOT_SENSORS:
        return SENSOR_PRESETS[ROBOT_SENSORS[robot.name]]
    nxt = SENSOR_PRESETS["nxt"]
    battery = (robot.voltage_limit + nxt.battery_offset) / (1000.0 * nxt.battery_gain)
    return replace(nxt, battery_voltage=battery, name=f"nxt types at {robot.voltage_limit:g} V full scale")
