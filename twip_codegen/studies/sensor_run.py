"""The sensor-level options of the commands (``--sensors``, ``--sensor KEY=VALUE``, ``--seed``):
resolving them and running and summarising a sensor-level simulation (:mod:`.sensors`)."""

from __future__ import annotations

import numpy as np

from ..core.defaults import DEFAULT_DT

__all__ = ["resolve_sensors", "run_sensors", "sensor_summary", "print_sensor_info", "pwm_reversals"]


def resolve_sensors(args):
    """The sensor model of ``args.sensors`` with ``args.sensor`` overrides (None for ``ideal``);
    ``args.dt`` becomes the sensor model's period when it was not given (else 0.001 s)."""
    from ..model.robot import load_robot
    from ..sim.sensors import load_sensors
    spec = getattr(args, "sensors", "ideal")
    robot = load_robot(args.robot) if spec == "robot" else None
    model = load_sensors(spec, robot, getattr(args, "sensor", None))
    if getattr(args, "dt", None) is None:
        args.dt = model.period if model is not None else DEFAULT_DT
    return model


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


def run_sensors(args, plant, ctrl, x0, sensors, input_offset, v_ref, w_ref):
    """``simulate --sensors``: the run (:func:`.sensors.simulate_sensors`) and its summary."""
    from ..sim.sensors import estimator_design, simulate_sensors
    sr = simulate_sensors(plant, ctrl, x0, sensors, t_end=args.t_end, dt=args.dt, input_offset=input_offset,
                          seed=args.seed, v_ref=v_ref, yaw_rate_ref=w_ref)
    return sr.result, sensor_summary(sr, estimator_design(plant, sensors, args.dt))


def print_sensor_info(info: dict) -> None:
    m, e, p = info["model"], info["estimator_error"], info["pwm"]
    print(f"sensors {m['name']}: gyro {m['gyro_scale']:.4g} counts per rad/s (offset error "
          f"{m['gyro_offset_error']:g}, drift {m['gyro_drift']:g}/s, noise {m['gyro_noise']:g}), encoders "
          f"{m['encoder_counts']:g}/rev, battery {m['battery_voltage']:g} V, delay {m['delay']} periods")
    for key in ("pitch", "pitch_rate", "wheel_speed"):
        print(f"  estimator {key:12s} bias {e[key]['bias']:.3g}, rms {e[key]['rms']:.3g} {e[key]['unit']}"
              if e[key]["rms"] is not None else f"  estimator {key:12s} -")
    print(f"  PWM peak {p['peak']} %, rms {p['rms']:.3g} %, {p['reversals_per_s']:.3g} reversals/s")
    if info["status"]:
        print(f"  balancer status: {', '.join(info['status'])} (0 PWM in those periods)")


#: The report's hard case at the sensor level (issue 21): calibration error, drift and noise.
HARD_CASE = {"gyro_offset_error": 2.0, "gyro_drift": 0.2, "gyro_noise": 1.0}


def sensor_level_report(robot, x0, t_end: float, surface: str = "robust", model: str = "physics",
                        after: float = 1.0, seed: int = 0) -> tuple[dict, list[str]]:
    """The report's sensor-level tables: every comparison row designed at the sensors' period
    (the robot's default sensors, ``nxt`` for the NXTway-GS) and run at the sensor level from
    ``x0`` for ``t_end`` s, with the model's own sensors and with :data:`HARD_CASE`; and its six
    disturbance margins at the sensor level (:func:`.margins.margins` with the model's own
    sensors, noise drawn by ``seed``, on the nonlinear ``physics`` plant).

    Returns the JSON part and the Markdown lines (every number of the lines is in the JSON).
    Per run: up, angle settling time (the report's 2 % convention), tilt rms and estimator pitch
    and wheel-speed rms from ``after`` s on, PWM peak and reversals per second.  Per row:
    ``margins`` (key -> value), ``brackets`` and ``runs``; ``holds_most``: the rows that win the
    most margins (a margin is won within 1 % of the largest, as in the report's verdict).
    """
    from dataclasses import replace

    from ..control import DesignOptions, build_row, comparison_rows
    from ..model.plant import Plant
    from ..sim.metrics import response_metrics
    from ..sim.sensors import ROBOT_SENSORS, SENSOR_PRESETS, simulate_sensors
    from .comparison import _winners
    from .margins import MARGINS, UNITS, margins
    base = SENSOR_PRESETS[ROBOT_SENSORS.get(robot.name, "nxt")]
    if robot.sensors is not None:
        from ..sim.sensors import sensors_from_table
        base = sensors_from_table(robot.sensors, f"{robot.name} [sensors]")
    hard = replace(base, **HARD_CASE, name=base.name + " hard")
    dt = base.period
    design, plant = Plant(robot, "physics-linear"), Plant(robot, model)
    rows, held = {}, {}
    for row in comparison_rows():
        ctrl = build_row(row, design, DesignOptions(dt=dt, surface=surface))
        found = margins(robot, row, dt=dt, ctrl=ctrl, sensors=base, seed=seed)
        held[row] = {k: found[k] for k in ("margins", "brackets", "runs")}
        rows[row] = {}
        for case, sensors in (("nominal", base), ("hard", hard)):
            sr = simulate_sensors(plant, ctrl, list(x0), sensors, t_end=t_end)
            res = sr.result
            late = (res.t >= after) & np.isfinite(res.x[:, 2])
            err = sr.estimator_error(after) if not res.fell else None
            ok = np.isfinite(res.x[:, 2])
            rows[row][case] = {
                "up": not bool(res.fell),
                "angle_settling_time": response_metrics(res)["angle_settling_time"],
                "tilt_rms": float(np.sqrt(np.mean(res.x[late, 2] ** 2))) if late.any() else None,
                "pitch_error_rms": err["pitch"]["rms"] if err else None,
                "wheel_speed_error_rms": err["wheel_speed"]["rms"] if err else None,
                "pwm_peak": int(np.max(np.abs(sr.pwm[ok]))) if ok.any() else 0,
                "pwm_reversals_per_s": pwm_reversals(sr.pwm[ok], res.t[ok])}
    won: dict[str, list[str]] = {}
    for key in MARGINS:
        values = {r: m["margins"][key] for r, m in held.items() if m["margins"][key] > 0}
        for row in _winners(values, True) if values else []:
            won.setdefault(row, []).append(key)
    most = max((len(v) for v in won.values()), default=0)
    holds_most = [r for r in won if len(won[r]) == most] if most else []
    data = {"sensors": base.summary(), "hard_case": dict(HARD_CASE), "period": dt, "after": after,
            "rows": rows, "margins": held, "margins_seed": seed, "margins_won": won,
            "margins_won_count": {r: len(v) for r, v in won.items()}, "margins_win_within": 0.01,
            "margins_count": len(MARGINS), "holds_most": holds_most}

    def cell(v, fmt="{:.3g}"):
        return "-" if v is None else ("inf" if v == float("inf") else fmt.format(v))
    md = ["## Sensor level (gyro counts, encoders, battery, PWM)\n",
          f"Sensors {base.name} (twip_codegen/sim/sensors.py), control period {dt:g} s, every controller "
          "designed at that period; hard case: gyro offset error "
          f"{HARD_CASE['gyro_offset_error']:g} counts, drift {HARD_CASE['gyro_drift']:g} counts/s, noise "
          f"{HARD_CASE['gyro_noise']:g} count rms. Rms values from {after:g} s on.\n",
          "| controller | sensors | up | angle settling (s) | tilt rms (rad) | pitch estimate error rms (rad) "
          "| wheel-speed estimate error rms (m/s) | PWM peak (%) | PWM reversals (1/s) |",
          "|---|---|---|---|---|---|---|---|---|"]
    for row, cases in rows.items():
        for case, r in cases.items():
            md.append(f"| {row} | {case} | {'yes' if r['up'] else 'no'} | {cell(r['angle_settling_time'])} | "
                      f"{cell(r['tilt_rms'])} | {cell(r['pitch_error_rms'])} | {cell(r['wheel_speed_error_rms'])} | "
                      f"{r['pwm_peak']} | {cell(r['pwm_reversals_per_s'])} |")
    md += ["", f"Disturbance margins at the sensor level (sensors {base.name}, seed {seed}, nonlinear plant, "
               "the balancer starting with the run: for tilt and speed it starts believing the robot upright "
               "at rest; `pydoc twip_codegen.studies.margins` for the search):\n",
           "| controller | " + " | ".join(f"{k} ({UNITS[k]})" for k in MARGINS) + " |",
           "|---|" + "---|" * len(MARGINS)]
    for row, m in held.items():
        md.append(f"| {row} | " + " | ".join(cell(m["margins"][k], "{:.4g}") for k in MARGINS) + " |")

    def names(rs):
        return rs[0] if len(rs) == 1 else ", ".join(rs[:-1]) + " and " + rs[-1]
    best = {k: max(held, key=lambda r: held[r]["margins"][k]) for k in MARGINS}
    if not holds_most:
        md += ["", "At the sensor level no controller holds any disturbance.", ""]
        return data, md
    md += ["", f"At the sensor level {names(holds_most)} {'holds' if len(holds_most) == 1 else 'hold'} the most: "
               f"the largest margin (within 1 %) in {most} of the {len(MARGINS)} "
               f"({'; '.join((r + ': ' if len(holds_most) > 1 else '') + ', '.join(won[r]) for r in holds_most)}). "
               "Largest per margin: "
               + "; ".join(f"{k} {best[k]} {held[best[k]]['margins'][k]:.3g} {UNITS[k]}" for k in MARGINS)
               + (f"; nxtosek (what owners run) wins {len(won.get('nxtosek', []))}." if "nxtosek" in held else "."),
           ""]
    return data, md
