"""ctypes mirrors of the sensor-level C structs (``generated/c/twip_balance.h``, ``csrc/runtime.c``)
and the sensor entry points of the runtime library.

``tests/test_sensors.py`` checks each mirror against the C compiler's layout (:func:`layout`).
"""

from __future__ import annotations

import ctypes

__all__ = ["BalanceConfig", "SensorModelStruct", "SensorSimStruct", "Sensors", "Commands", "Actuators", "layout"]


class BalanceConfig(ctypes.Structure):
    """Mirror of ``twip_balance_config`` (double)."""

    _fields_ = [("algorithm", ctypes.c_int), ("has_accel", ctypes.c_int)] + [
        (n, ctypes.c_double) for n in (
            "dt", "gyro_scale", "encoder_scale", "wheel_radius", "track_width", "speed_alpha",
            "offset_wn", "accel_gain", "gyro_offset", "gyro_min", "gyro_max", "encoder_jump",
            "battery_gain", "battery_offset", "battery_min", "pwm_max")] + [
        ("ref_gain", ctypes.c_double * 6), ("nxt", ctypes.c_double * 8), ("turn_gain", ctypes.c_double),
        ("command_alpha", ctypes.c_double)]


class SensorModelStruct(ctypes.Structure):
    """Mirror of ``twip_rt_sensor_model``."""

    _fields_ = [(n, ctypes.c_double) for n in (
        "gyro_scale", "encoder_scale", "gyro_min", "gyro_max", "battery_mv", "wheel_radius",
        "track_width")] + [("delay", ctypes.c_int), ("has_accel", ctypes.c_int)]


_D, _I = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)


class SensorSimStruct(ctypes.Structure):
    """Mirror of ``twip_rt_sensor_sim``."""

    _fields_ = [("model", ctypes.c_void_p), ("model_stride", ctypes.c_int),
                ("config", ctypes.c_void_p), ("config_stride", ctypes.c_int),
                ("gyro_bias", _D), ("accel_noise", _D), ("commands", _D), ("commands_stride", ctypes.c_int),
                ("x_hat_out", _D), ("pwm_out", _I), ("periods", _D), ("periods_stride", ctypes.c_int)]


class Sensors(ctypes.Structure):
    _fields_ = [("gyro", ctypes.c_double), ("encoder", ctypes.c_double * 2), ("battery", ctypes.c_double),
                ("accel_pitch", ctypes.c_double)]


class Commands(ctypes.Structure):
    _fields_ = [("speed", ctypes.c_double), ("turn_rate", ctypes.c_double)]


class Actuators(ctypes.Structure):
    _fields_ = [("pwm", ctypes.c_int * 2), ("volts", ctypes.c_double * 2), ("status", ctypes.c_int)]


def _configure(lib):
    if getattr(lib, "_twip_sensors_ready", False):
        return lib
    lib.twip_rt_simulate_sensors.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    lib.twip_rt_sensor_layout.argtypes = [ctypes.c_int, ctypes.POINTER(ctypes.c_long), ctypes.c_int]
    lib.twip_rt_read_sensors.argtypes = [ctypes.c_void_p, _D, ctypes.c_double, ctypes.c_double, ctypes.c_void_p]
    lib.twip_rt_balancer_init.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    lib.twip_rt_balancer_step.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, _D]
    lib._twip_sensors_ready = True
    return lib


def _lib():
    from ..model.native import library
    return _configure(library())


def layout(which: int) -> list[int]:
    """``twip_rt_sensor_layout``: the C sizes and offsets the mirrors are checked against."""
    out = (ctypes.c_long * 40)()
    n = _lib().twip_rt_sensor_layout(which, out, 40)
    return list(out[:n])
