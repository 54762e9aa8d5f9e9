"""The report's sensor-level study: every comparison row designed for the loop that runs and
certified (:func:`twip_codegen.control.realloop.tune`: the robust surface's laws and LQR/LQI
re-tuned, the designed and paper surfaces and nxtOSEK's gains certified as they are), run at the
sensor level (:func:`twip_codegen.sim.sensors.simulate_sensors`) with the model's own sensors
and with a hard case, and its disturbance margins at the sensor level.  A row is up only when
its run stays up *and* its law is certified: "did not fall" alone is never up.

The summary of one sensor-level run (``simulate --sensors``) is
:mod:`twip_codegen.sim.sensor_summary`; the options ``--sensors`` and ``--sensor`` are read by
:func:`twip_codegen.sim.requests.sensor_model`."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..core.defaults import NEVER
from ..sim.sensor_summary import pwm_reversals
from .robot_sensors import NOISE_FLOOR_FACTOR, report_sensors

__all__ = ["HARD_CASE", "sensor_level_report"]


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
    ``margins`` (key -> value: the smaller of both directions), ``margins_forward`` and
    ``margins_backward``, ``brackets`` (forward) and ``runs``; ``holds_most``: the rows that win the
    most margins (the smaller of both directions; a margin is won within 1 % of the largest).
    """
    from ..control import DesignOptions, build_row, comparison_rows
    from ..control.realloop import tune
    from ..model.plant import Plant
    from ..sim.metrics import settling_time
    from ..sim.sensors import simulate_sensors
    from .comparison import _winners
    from .margins import MARGINS, UNITS, margins
    base = report_sensors(robot)
    hard = replace(base, **HARD_CASE, name=base.name + " hard")
    dt = base.period
    design, plant = Plant(robot, "physics-linear"), Plant(robot, model)
    rows, held, certs = {}, {}, {}
    for row, (name, overrides) in comparison_rows().items():
        options = DesignOptions(dt=dt, surface=overrides.get("surface", surface))
        if name == "none":
            ctrl, cert = build_row(row, design, options), None
        else:
            ctrl, cert = tune(name, design, base, options)
        certs[row] = _certificate(cert)
        found = margins(robot, row, dt=dt, ctrl=ctrl, sensors=base, seed=seed)
        back = margins(robot, row, dt=dt, ctrl=ctrl, sensors=base, seed=seed, sign=-1)
        held[row] = {k: found[k] for k in ("brackets", "runs")}
        held[row].update(margins={k: min(found["margins"][k], back["margins"][k]) for k in found["margins"]},
                         margins_forward=found["margins"], margins_backward=back["margins"],
                         brackets_backward=back["brackets"],
                         runs=found["runs"] + back["runs"])
        rows[row] = {}
        for case, sensors in (("nominal", base), ("hard", hard)):
            # the noise floor: the same loop from rest, its largest |tilt| from `after` on
            rest = simulate_sensors(plant, ctrl, np.zeros(6), sensors, t_end=t_end).result
            quiet = rest.t >= after
            floor = (NOISE_FLOOR_FACTOR * float(np.max(np.abs(rest.x[quiet, 2])))
                     if not rest.fell else float("inf"))
            sr = simulate_sensors(plant, ctrl, list(x0), sensors, t_end=t_end)
            res = sr.result
            late = (res.t >= after) & np.isfinite(res.x[:, 2])
            err = sr.estimator_error(after) if not res.fell else None
            ok = np.isfinite(res.x[:, 2])
            rows[row][case] = {
                "up": not bool(res.fell) and bool(certs[row]["certified"]), "fell": bool(res.fell),
                "angle_settling_time": (float("inf") if res.fell or not np.isfinite(floor)
                                        else settling_time(res.t, res.x[:, 2], final=0.0, floor=floor)),
                "noise_floor_rad": floor if np.isfinite(floor) else None,
                "tilt_rms": float(np.sqrt(np.mean(res.x[late, 2] ** 2))) if late.any() else None,
                "pitch_error_rms": err["pitch"]["rms"] if err else None,
                "wheel_speed_error_rms": err["wheel_speed"]["rms"] if err else None,
                "pwm_peak": int(np.max(np.abs(sr.pwm[ok]))) if ok.any() else 0,
                "pwm_reversals_per_s": pwm_reversals(sr.pwm[ok], res.t[ok])}
    won: dict[str, list[str]] = {}
    for key in MARGINS:          # only certified laws win: a margin of a law in a limit cycle is not one
        values = {r: m["margins"][key] for r, m in held.items() if m["margins"][key] > 0 and certs[r]["certified"]}
        for row in _winners(values, True) if values else []:
            won.setdefault(row, []).append(key)
    most = max((len(v) for v in won.values()), default=0)
    holds_most = [r for r in won if len(won[r]) == most] if most else []
    data = {"sensors": base.summary(), "hard_case": dict(HARD_CASE), "period": dt, "after": after,
            "noise_floor_factor": NOISE_FLOOR_FACTOR, "band": 0.02,
            "rows": rows, "certificates": certs, "margins": held, "margins_seed": seed, "margins_won": won,
            "margins_won_count": {r: len(v) for r, v in won.items()}, "margins_win_within": 0.01,
            "margins_count": len(MARGINS), "holds_most": holds_most}

    def cell(v, fmt="{:.3g}", infinite="inf"):
        return "-" if v is None else (infinite if v == float("inf") else fmt.format(v))
    md = ["## Sensor level (gyro counts, encoders, battery, PWM)\n",
          f"Sensors {base.name} (twip_codegen/sim/sensors.py), control period {dt:g} s, every controller "
          "designed for the loop that runs at that period (its certificate below; up: the run stayed up "
          "and the law is certified); hard case: gyro offset error "
          f"{HARD_CASE['gyro_offset_error']:g} counts, drift {HARD_CASE['gyro_drift']:g} counts/s, noise "
          f"{HARD_CASE['gyro_noise']:g} count rms. Rms values from {after:g} s on. Angle settling: the 2 % band, "
          f"never narrower than the noise floor (the largest |theta_p| of the same loop from rest after {after:g} s"
          + (f", times {NOISE_FLOOR_FACTOR:g}" if NOISE_FLOOR_FACTOR != 1 else "") + ").\n",
          "| controller | sensors | up | angle settling (s) | tilt rms (rad) | pitch estimate error rms (rad) "
          "| wheel-speed estimate error rms (m/s) | PWM peak (%) | PWM reversals (1/s) |",
          "|---|---|---|---|---|---|---|---|---|"]
    for row, cases in rows.items():
        for case, r in cases.items():
            settle = cell(r["angle_settling_time"], infinite=NEVER)
            md.append(f"| {row} | {case} | {'yes' if r['up'] else 'no'} | {settle} | "
                      f"{cell(r['tilt_rms'])} | {cell(r['pitch_error_rms'])} | {cell(r['wheel_speed_error_rms'])} | "
                      f"{r['pwm_peak']} | {cell(r['pwm_reversals_per_s'])} |")
    env = base.envelope
    md += ["", f"Certificates (`twip design --sensors {base.name}`; `pydoc twip_codegen.control.realloop` for "
               f"the rules): the sampled closed loop's spectral radius per call on the nominal robot, worst over "
               f"the timing envelope ({1000 * env['period_min']:g}-{1000 * env['period_max']:g} ms, a period of "
               f"{1000 * env['overrun_period']:g} ms every {env['overrun_every']}th call), and on the "
               "parameter box's robots at the nominal period. The certificate requires the first < 1 (with "
               "the rest rule and the runs held); the box's radius is a reported level, not a requirement (a "
               "row certified with a box radius >= 1 is certified for the nominal robot only). PWM and tilt "
               "rms at rest with 1 count of gyro noise (a saturated limit cycle above 6 %); the runs held "
               "(every timing case at rest, +-100 % forward and turn commands):\n",
           "| controller | certified | knob | spectral radius | box at the period | PWM rms at rest (%) "
           "| tilt rms at rest (deg) | runs held | why not |",
           "|---|---|---|---|---|---|---|---|---|"]
    for row, c in certs.items():
        if c["certified"] is None:
            continue
        md.append(f"| {row} | {'yes' if c['certified'] else 'no'} | {c['knob_text']} | "
                  f"{c['spectral_radius']:.4f} | {c['box_radius']:.4f} | {cell(c['rest_pwm_rms'], '{:.1f}')} | "
                  f"{cell(c['rest_tilt_rms_deg'], '{:.2f}')} | {c['held']} of {c['runs']} | "
                  f"{'; '.join(c['reasons'][:2]) or '-'} |")
    md += ["", f"Disturbance margins at the sensor level, forward (sensors {base.name}, seed {seed}, nonlinear plant, "
               "every run from rest, the balancer starting with the run: for tilt and speed it starts believing "
               "the robot upright at rest; `pydoc twip_codegen.studies.margins` for the search):\n",
           "| controller | " + " | ".join(f"{k} ({UNITS[k]})" for k in MARGINS) + " |",
           "|---|" + "---|" * len(MARGINS)]
    for row, m in held.items():
        md.append(f"| {row} | " + " | ".join(cell(m["margins_forward"][k], "{:.4g}") for k in MARGINS) + " |")
    md += ["", "The same margins backward (each disturbance the other way: a negative offset, a push, tilt and "
               "speed backwards; magnitudes). At the sensor level the two directions differ:\n",
           "| controller | " + " | ".join(f"{k} ({UNITS[k]})" for k in MARGINS) + " |",
           "|---|" + "---|" * len(MARGINS)]
    for row, m in held.items():
        md.append(f"| {row} | " + " | ".join(cell(m["margins_backward"][k], "{:.4g}") for k in MARGINS) + " |")
    fwd = {row: m["margins_forward"] for row, m in held.items()}
    gaps = {row: max(abs(fwd[row][k] - m["margins_backward"][k]) / max(fwd[row][k], m["margins_backward"][k])
                     for k in MARGINS if max(fwd[row][k], m["margins_backward"][k]) > 0)
            for row, m in held.items() if any(fwd[row][k] > 0 for k in MARGINS)}
    if gaps:
        widest = max(gaps, key=gaps.get)
        md += ["", f"The widest difference between the directions: {widest}, {100 * gaps[widest]:.0f} % of the larger "
                   "margin."]

    def names(rs):
        return rs[0] if len(rs) == 1 else ", ".join(rs[:-1]) + " and " + rs[-1]
    best = {k: max(held, key=lambda r: held[r]["margins"][k]) for k in MARGINS}
    if not holds_most:
        md += ["", "At the sensor level no controller holds any disturbance.", ""]
        return data, md
    md += ["", f"At the sensor level {names(holds_most)} {'holds' if len(holds_most) == 1 else 'hold'} the most: "
               f"the largest margin (within 1 %) in {most} of the {len(MARGINS)} "
               f"({'; '.join((r + ': ' if len(holds_most) > 1 else '') + ', '.join(won[r]) for r in holds_most)}). "
               "Largest per margin (the smaller of both directions): "
               + "; ".join(f"{k} {best[k]} {held[best[k]]['margins'][k]:.3g} {UNITS[k]}" for k in MARGINS)
               + (f"; nxtosek (what owners run) wins {len(won.get('nxtosek', []))}." if "nxtosek" in held else "."),
           ""]
    return data, md


def _certificate(cert) -> dict:
    """The report's part of a :class:`~twip_codegen.control.realloop.Certificate` (None: a row with
    no law, ``uncontrolled``)."""
    if cert is None:
        return {"certified": None, "spectral_radius": None, "reasons": ["no controller"], "knob": {},
                "knob_text": "-", "box_radius": None, "rest_pwm_rms": None, "rest_tilt_rms_deg": None,
                "held": 0, "runs": 0, "envelope": None, "command_range": None, "timing": None}
    return {"certified": bool(cert.certified), "spectral_radius": cert.spectral_radius["worst"],
            "spectral_radius_cases": {k: v for k, v in cert.spectral_radius.items()
                                      if k not in ("worst", "worst_case")},
            "box_radius": cert.box["nominal_period"], "box_envelope_radius": cert.box.get("worst"),
            "box_robots": cert.box["robots"], "neutral_modes": cert.neutral_modes,
            "rest_pwm_rms": cert.rest.get("pwm_rms_percent"), "rest_tilt_rms_deg": cert.rest.get("tilt_rms_deg"),
            "held": sum(1 for h in cert.held.values() if h["up"]), "runs": len(cert.held),
            "runs_held": {k: h["up"] for k, h in cert.held.items()}, "envelope": cert.envelope,
            "command_range": cert.command_range, "knob": cert.knob,
            "knob_text": ", ".join(f"{k} {v:.3g}" for k, v in cert.knob.items()) or "its own",
            "reasons": list(cert.reasons)}
