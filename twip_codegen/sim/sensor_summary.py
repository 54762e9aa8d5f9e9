"""The summary of a sensor-level run (:func:`.sensors.simulate_sensors`): what ``simulate --json``
reports of it (the sensor model, the estimator's design and error, the PWM) and the meanings of
the balancer's status bits."""

from __future__ import annotations

import numpy as np

__all__ = ["STATUS_BITS", "status_text", "pwm_reversals", "sensor_summary"]


#: the TWIP_BAL_* status bits of generated/c/twip_balance.h (0 PWM while one is set)
STATUS_BITS = {8: "gyro saturated", 16: "encoder jump", 32: "battery low", 64: "non-finite reading"}


def status_text(status: int) -> list[str]:
    """The meanings of a sensor-level status (the law's own statuses 1-4 as ``law status N``)."""
    out = [text for bit, text in STATUS_BITS.items() if status & bit]
    if status & 7:
        out.append(f"law status {status & 7}")
    return out


def pwm_reversals(pwm: np.ndarray, t: np.ndarray) -> float:
    """Sign reversals of the PWM per second, mean over the two wheels (zeros skipped), up to a fall."""
    pwm = np.asarray(pwm)
    out = []
    for j in range(pwm.shape[-1]):
        s = np.sign(pwm[:, j])
        s = s[s != 0]
        out.append(float(np.count_nonzero(s[1:] != s[:-1])))
    duration = float(t[-1] - t[0]) if len(t) > 1 else 1.0
    return float(np.mean(out)) / duration


def sensor_summary(sr, design, after: float = 1.0) -> dict:
    """What ``simulate --json`` reports of a sensor-level run: the sensor model, the estimator's
    design and error (bias, rms, lag), the PWM's peak, rms and reversals per second."""
    res = sr.result
    ok = np.isfinite(res.x[:, 2])
    pwm = sr.pwm[ok]
    return {"model": sr.sensors.summary(), "estimator": design.summary(),
            "estimator_error": sr.estimator_error(min(after, float(res.t[-1]) / 2)),
            "pwm": {"peak": int(np.max(np.abs(pwm))) if pwm.size else 0,
                    "rms": float(np.sqrt(np.mean(pwm.astype(float) ** 2))) if pwm.size else 0.0,
                    "reversals_per_s": pwm_reversals(pwm, res.t[ok]), "unit": "%"},
            "status": status_text(int(np.max(res.status))),
            "x_hat": sr.x_hat, "pwm_samples": sr.pwm}
