"""The balancer log: one CSV row per call of nxtOSEK's ``balance_control``, its inputs and outputs.

Header (:data:`LOG_COLUMNS`): ``t`` (s, the call's time), ``cmd_forward``, ``cmd_turn`` (per cent,
-100..100: ``cmd_forward`` 100 is ``K_THETADOT r`` m/s forward, ``cmd_turn`` 100 is the drop-in's
``turn_gain`` rad/s to the right), ``gyro`` (raw counts), ``gyro_offset`` (counts, the offset the
balancer subtracts), ``count_l``, ``count_r`` (motor encoder counts, degrees on the NXT, relative to
the body), ``battery_mv`` (mV), ``pwm_l``, ``pwm_r`` (per cent, what the balancer returned).

:func:`read_log` refuses a log the identification cannot use with one line naming the problem
(:class:`LogError`); :func:`write_log` writes one (atomically); :func:`log_from_run` turns a
sensor-level simulation (:func:`twip_codegen.sim.sensors.simulate_sensors`) into the rows the
balancer saw (``twip simulate --sensors ... --log-out``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.errors import InputError

__all__ = ["LOG_COLUMNS", "BalancerLog", "LogError", "read_log", "write_log", "log_from_run",
           "MIN_EXCITATION", "GAP_FACTOR"]

LOG_COLUMNS = ("t", "cmd_forward", "cmd_turn", "gyro", "gyro_offset", "count_l", "count_r", "battery_mv",
               "pwm_l", "pwm_r")
#: A step between two rows longer than this many times the median period is a gap (rows lost).
GAP_FACTOR = 3.0
#: The least spread of the data that says the robot moved: the gyro's standard deviation, counts
#: (about 1 deg/s on the NXT) and the encoders' range, counts.
MIN_EXCITATION = {"gyro": 1.0, "count": 5.0}
_MIN_ROWS = 50


class LogError(InputError):
    """A balancer log the identification cannot use (the message names the file and the problem)."""


@dataclass(frozen=True)
class BalancerLog:
    """A checked log: ``data`` column -> array (n,), ``path`` where it came from."""

    data: dict
    path: str = ""

    @property
    def n(self) -> int:
        return len(self.data["t"])

    @property
    def period(self) -> float:
        """The median time between two calls, s."""
        return float(np.median(np.diff(self.data["t"])))

    def __getitem__(self, key):
        return self.data[key]

    def volts(self, battery_gain: float, battery_offset: float) -> np.ndarray:
        """The motor voltages each row's PWM gives, (n, 2) V: ``pwm / 100 * (gain mV - offset)``
        (nxtOSEK's battery model, ``balancer_param.c``; the compiled balancer's volts)."""
        vbat = battery_gain * self.data["battery_mv"] - battery_offset
        return np.column_stack([self.data["pwm_l"], self.data["pwm_r"]]) / 100.0 * vbat[:, None]

    def window(self, start: int, stop: int) -> "BalancerLog":
        """Rows ``start:stop`` as a log of their own (time kept)."""
        return BalancerLog({k: v[start:stop] for k, v in self.data.items()}, self.path)


def read_log(path, pwm_max: float = 100.0) -> BalancerLog:
    """Read and check a balancer log (CSV with the header :data:`LOG_COLUMNS`, in any order).

    Raises
    ------
    LogError
        Missing file or columns, a value that is not a finite number, fewer than 50 rows, time not
        increasing, a gap (a step over :data:`GAP_FACTOR` times the median period), a log that never
        excites the robot (:data:`MIN_EXCITATION`), PWM saturated at ``+-pwm_max`` throughout.
    """
    path = Path(path)
    where = str(path)
    if not path.is_file():
        raise LogError(f"log {where}: no such file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise LogError(f"log {where}: cannot be read as text ({type(err).__name__})") from None
    lines = [line for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise LogError(f"log {where}: empty (expected the header {','.join(LOG_COLUMNS)})")
    header = [h.strip() for h in lines[0].split(",")]
    missing = [c for c in LOG_COLUMNS if c not in header]
    if missing:
        raise LogError(f"log {where}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                       f"(the header must name {','.join(LOG_COLUMNS)})")
    rows = []
    for number, line in enumerate(lines[1:], start=2):
        cells = line.split(",")
        if len(cells) != len(header):
            raise LogError(f"log {where}: row {number} has {len(cells)} fields, the header {len(header)}")
        try:
            rows.append([float(c) for c in cells])
        except ValueError:
            raise LogError(f"log {where}: row {number} has a field that is not a number: {line.strip()!r}") from None
    if len(rows) < _MIN_ROWS:
        raise LogError(f"log {where}: {len(rows)} rows, at least {_MIN_ROWS} are needed (one per balancer call)")
    table = np.array(rows)
    if not np.all(np.isfinite(table)):
        bad = int(np.argwhere(~np.isfinite(table))[0, 0]) + 2
        raise LogError(f"log {where}: row {bad} has a value that is not finite")
    data = {c: table[:, header.index(c)] for c in LOG_COLUMNS}
    check_log(data, where, pwm_max)
    return BalancerLog(data, where)


def check_log(data: dict, where: str, pwm_max: float = 100.0) -> None:
    """The checks of :func:`read_log` on columns already parsed (``where`` names the log)."""
    t = data["t"]
    step = np.diff(t)
    if np.any(step <= 0):
        k = int(np.argmax(step <= 0))
        raise LogError(f"log {where}: time is not increasing at row {k + 3} (t = {t[k]:.6g} s, then "
                       f"{t[k + 1]:.6g} s)")
    period = float(np.median(step))
    if np.any(step > GAP_FACTOR * period):
        k = int(np.argmax(step > GAP_FACTOR * period))
        raise LogError(f"log {where}: a gap of {step[k]:.4g} s after t = {t[k]:.6g} s (the median period is "
                       f"{period:.4g} s; rows were lost: log every call)")
    if np.any(data["battery_mv"] <= 0):
        raise LogError(f"log {where}: battery_mv must be > 0 mV (got {data['battery_mv'].min():g})")
    pwm = np.column_stack([data["pwm_l"], data["pwm_r"]])
    if np.all(np.abs(pwm) >= pwm_max):
        raise LogError(f"log {where}: the PWM is saturated (at +-{pwm_max:g} %) throughout: the motors' "
                       "voltage is not known from it, and the robot was not balancing")
    gyro_spread = float(np.std(data["gyro"]))
    count_range = float(max(np.ptp(data["count_l"]), np.ptp(data["count_r"])))
    if gyro_spread < MIN_EXCITATION["gyro"] and count_range < MIN_EXCITATION["count"]:
        raise LogError(f"log {where}: no excitation: the gyro varies by {gyro_spread:.3g} counts rms and the "
                       f"encoders by {count_range:g} counts (at least {MIN_EXCITATION['gyro']:g} counts rms or "
                       f"{MIN_EXCITATION['count']:g} counts are needed): drive the robot (forward and turn "
                       "commands, steps) or push it while logging")


def write_log(path, data: dict, what: str = "--log-out") -> None:
    """Write ``data`` (column -> array, :data:`LOG_COLUMNS`) as a log CSV, atomically."""
    from ..core import files
    table = np.column_stack([np.asarray(data[c], dtype=float) for c in LOG_COLUMNS])
    fmt = ["%.6f", "%.4f", "%.4f"] + ["%.10g"] * (len(LOG_COLUMNS) - 3)
    with files.atomic_file(path, what) as tmp:
        np.savetxt(tmp, table, delimiter=",", header=",".join(LOG_COLUMNS), comments="", fmt=fmt)


def log_from_run(run, plant, design_plant, seed, v_ref=None, yaw_rate_ref=None) -> dict:
    """The log rows of a single sensor-level run (:class:`~twip_codegen.sim.sensors.SensorResult`).

    Parameters
    ----------
    run : SensorResult
        One trajectory of :func:`~twip_codegen.sim.sensors.simulate_sensors` (no seed list).
    plant : Plant
        The simulated robot (its wheel radius and track width enter the encoders).
    design_plant : Plant
        The robot the balancer was built for: its ``turn_gain`` scales ``cmd_turn`` as the drop-in's.
    seed : int
        The run's seed: the gyro's noise is drawn again as the run drew it.
    v_ref, yaw_rate_ref : commands as :func:`simulate_sensors` took them (m/s, rad/s), optional.

    Returns
    -------
    dict
        Column -> array (n+1,), the columns of :data:`LOG_COLUMNS`.
    """
    from ..control.nxtosek import K_THETADOT, NxtOsek
    from ..sim.reference import command_samples
    from ..sim.sensors import gyro_bias, read_sensors
    res, sensors = run.result, run.sensors
    if res.x.ndim != 2:
        raise InputError("log_from_run takes one trajectory, not a batch")
    t = res.t
    bias = gyro_bias(sensors, t, 1, np.random.default_rng(seed))[0]
    rows = np.zeros((len(t), 3))
    for k in range(len(t)):
        if not np.all(np.isfinite(res.x[k])):
            raise InputError(f"the run diverged at t = {t[k]:.4g} s: no log of it can be written")
        reading = read_sensors(plant, sensors, res.x[k], bias[k])
        rows[k] = reading["gyro"], reading["encoder"][0], reading["encoder"][1]
    r = plant.robot.parameters["wheel_radius"]      # the balancer's command is wheel rad/s: v / r
    turn_gain = NxtOsek(design_plant, sensors.period).turn_gain
    v = command_samples(v_ref, t, "v_ref", "m/s")
    w = command_samples(yaw_rate_ref, t, "yaw_rate_ref", "rad/s")
    return {"t": t, "cmd_forward": 100.0 * v / (K_THETADOT * r),
            "cmd_turn": -100.0 * w / turn_gain if turn_gain > 0 else np.zeros_like(t),
            "gyro": rows[:, 0], "gyro_offset": np.full(len(t), sensors.gyro_offset + sensors.gyro_offset_error),
            "count_l": rows[:, 1], "count_r": rows[:, 2],
            "battery_mv": np.full(len(t), 1000.0 * sensors.battery_voltage),
            "pwm_l": run.pwm[:, 0].astype(float), "pwm_r": run.pwm[:, 1].astype(float)}
