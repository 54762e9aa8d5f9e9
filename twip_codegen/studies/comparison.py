"""The comparison the paper's title promises: every controller, each tuned by a stated rule at the
same voltage budget, under the paper's initial condition, input offsets, a push, a parameter box,
slower controller rates and sensor noise; and a verdict computed from those numbers.

Controllers (:func:`controllers`): every registered comparison row
(:func:`twip_codegen.control.comparison_rows`), each with its own stated design rule, all
limited to the robot's voltage limit; ``smc-robust`` is :meth:`SlidingMode.robust` over +-20 % at
the run's rate (or a surface file).

Scenarios (nonlinear plant; state ``[Xr, Xr_dot, theta_p, theta_p_dot, delta, delta_dot]``):

- ``offset-step`` / ``offset-sine``: a matched voltage offset on both motors, a 1 V step at 1 s and
  a 1 V, 2 Hz sinusoid, from rest, added after each controller and its saturation (``simulate``'s
  ``input_offset``);
- ``push``: an unmatched 1 N horizontal force on the chassis for 0.1 s at 1 s, from rest.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.defaults import (
    BOX_SAMPLES,
    BOX_SEED,
    DEFAULT_DT,
    DEFAULT_RATE,
    DEFAULT_SPREAD,
    DEFAULT_SURFACE,
    LQR_STATE_SCALE,
    NOISE,
    PLANT_DT,
    RATES,
    SCENARIO_SETTINGS,
)
from ..model.plant import Plant
from ..model.robot import Robot
from ..model.stability import outcome
from ..sim.metrics import chattering, settling_time
from ..sim.simulate import integration_substeps, simulate

__all__ = ["SCENARIO_SETTINGS", "BRYSON", "controllers", "run_scenarios", "run_margins",
           "run_box", "run_rates", "quanta_noise", "verdict", "criteria", "both_signs", "family_lines",
           "SCENARIOS", "RATES", "NOISE", "BOX_SAMPLES", "BOX_SPREAD", "BOX_SEED"]

SCENARIOS = {"offset-step": "matched 1 V step on both motors at 1 s",
             "offset-sine": "matched 1 V, 2 Hz sinusoid on both motors",
             "push": "unmatched push: 1 N on the chassis for 0.1 s at 1 s"}
SCENARIO_T_END = SCENARIO_SETTINGS["t_end"]
# LQR tuning (Bryson's rule): largest wanted |x_i|, SI units (one source: defaults.py).
BRYSON = LQR_STATE_SCALE
BOX_SPREAD = DEFAULT_SPREAD


def controllers(plant: Plant, rate: float = DEFAULT_RATE, surface: str = DEFAULT_SURFACE,
                own_rate_only: bool = False) -> dict:
    """Every registered comparison row, designed on ``plant`` (linear model) for ``rate``, in
    table order; ``surface`` (a file) replaces the robust design in row ``smc-robust``.  With
    ``own_rate_only``, a sampled surface file designed for another rate leaves its row out
    (a sampled design holds at its own rate; without it, that is an error)."""
    from ..control import DesignOptions, build, build_row, comparison_rows
    from ..control.surface_file import sampled_rate
    options = DesignOptions(dt=1.0 / rate)
    out = {}
    for row in comparison_rows():
        if row == "smc-robust" and surface != "robust":
            file_rate = sampled_rate(surface) if own_rate_only else None
            if file_rate is not None and abs(file_rate - rate) > 1e-9 * rate:
                continue
            ctrl = build("smc", plant, options, surface=surface)
            out[ctrl.name] = ctrl
        else:
            out[row] = build_row(row, plant, options)
    return out


def _scenario_inputs(name: str, t: np.ndarray):
    """(disturbance forces (n, 3) or None, input offset (n, 2) volts or None) of a scenario."""
    tk, s = t[:-1], SCENARIO_SETTINGS
    volts = s["offset_volts"]
    if name == "offset-step":
        return None, np.outer(volts * (tk >= s["offset_step_at"]), np.ones(2))
    if name == "offset-sine":
        return None, np.outer(volts * np.sin(2 * math.pi * s["offset_sine_hz"] * tk), np.ones(2))
    d = np.zeros((len(tk), 3))
    d[(tk >= s["push_at"]) & (tk < s["push_at"] + s["push_duration"]), 2] = s["push_newton"]
    return d, None


def run_scenarios(robot: Robot, ctrls: dict, dt: float = DEFAULT_DT) -> dict:
    """Per scenario and controller: fell, peaks, the offset left, rms and largest voltage."""
    plant = Plant(robot, "physics")
    n = int(round(SCENARIO_T_END / dt))
    t = np.arange(n + 1) * dt
    out = {}
    names = list(ctrls)
    tail = t >= SCENARIO_T_END - SCENARIO_SETTINGS["tail"]
    for scenario in SCENARIOS:
        dist, offset = _scenario_inputs(scenario, t)
        # one batch per scenario, a controller per trajectory (the same numbers as one run each)
        batch = simulate(plant, [ctrls[name] for name in names], np.zeros((len(names), 6)), t_end=n * dt,
                         dt=dt, disturbance=dist, input_offset=offset)
        rows = {}
        for i, name in enumerate(names):
            x, u, fell = batch.x[i], batch.u[i], bool(batch.fell[i])
            rows[name] = {
                "fell": fell,
                "diverged": outcome(x, fell, fell and bool(batch.integration_unstable[i])) == "diverged",
                "position_peak": float(np.nanmax(np.abs(x[:, 0]))),
                "tilt_peak": float(np.nanmax(np.abs(x[:, 2]))),
                "position_offset": math.inf if fell else float(np.mean(x[tail, 0])),
                "position_rms_tail": math.inf if fell else float(np.sqrt(np.mean(x[tail, 0] ** 2))),
                "max_voltage": float(np.nanmax(np.abs(u)))}
        out[scenario] = rows
    return out


def run_margins(robot: Robot, ctrls: dict, dt: float) -> dict:
    """The disturbance margins (:mod:`twip_codegen.studies.margins`) of every controller but no
    control, in both directions: ``margins`` the smaller of the two, ``margins_forward`` and
    ``margins_backward`` (with their ``brackets_*``) each.  A controller whose sampled closed loop has
    an unstable eigenvalue (:func:`~twip_codegen.studies.fronts.closed_loop`) is not searched: its
    margins are 0 and ``unstable`` is true (staying up for the search's 6 s is not holding)."""
    from .margins import margins_of
    ctrls = {name: ctrl for name, ctrl in ctrls.items() if name != "uncontrolled"}
    from ..control import comparison_rows
    from .fronts import closed_loop
    from .margins import MARGINS
    design = Plant(robot, "physics-linear")
    unstable = {name for name, ctrl in ctrls.items() if not closed_loop(design, ctrl, dt)["stable"]}
    searched = {name: ctrl for name, ctrl in ctrls.items() if name not in unstable}
    ahead, back = (margins_of(robot, searched, dt, sign=s) for s in (1, -1)) if searched else ({}, {})
    rows = comparison_rows()
    out = {}
    for name, ctrl in ctrls.items():       # a row with an unstable pole gets no margins (issue 33)
        if name in unstable:
            zero = {k: 0.0 for k in MARGINS}
            out[name] = {"name": name, "margins": zero, "margins_forward": zero, "margins_backward": zero,
                         "brackets": {k: [0.0, None] for k in MARGINS}, "runs": 0, "unstable": True,
                         "units": {}, "rate_hz": 1.0 / dt, "voltage_limit": ctrl.law().u_max}
        else:
            out[name] = both_signs(ahead[name], back[name])
    for name, ctrl in ctrls.items():       # the row's own surface, none for a law without one
        sliding = ctrl.law().kind in ("smc", "ismc", "sta")
        out[name]["surface"] = rows.get(name, ("", {}))[1].get("surface", DEFAULT_SURFACE) if sliding else None
    return out


def both_signs(ahead: dict, back: dict) -> dict:
    """One margins result (:func:`~twip_codegen.studies.margins.margins`) from its two directions:
    each margin the smaller, its bracket that direction's; both directions kept."""
    out = dict(ahead)
    out["margins"] = {k: min(ahead["margins"][k], back["margins"][k]) for k in ahead["margins"]}
    out["brackets"] = {k: (ahead if ahead["margins"][k] <= back["margins"][k] else back)["brackets"][k]
                       for k in ahead["margins"]}
    out.update(margins_forward=ahead["margins"], margins_backward=back["margins"],
               brackets_forward=ahead["brackets"], brackets_backward=back["brackets"],
               runs=ahead["runs"] + back["runs"], sign="both (the smaller)")
    return out


def run_box(robot: Robot, surface: str = DEFAULT_SURFACE, samples: int = BOX_SAMPLES,
            spread: float = BOX_SPREAD, seed: int = BOX_SEED, rate: float = DEFAULT_RATE) -> dict:
    """The +-spread parameter box (the robustness study): fractions and settling-time spread."""
    from .robustness import Study, run_study
    study = Study(samples=samples, spread=spread, seed=seed, rate=rate, voltage_limit=robot.voltage_limit,
                  push=(0.0, 1.0, 0.1), surface=surface)
    data = run_study(robot, study)
    out = {}
    for name in data["summary"]:
        rows = [s[name] for s in data["samples"]]
        settled = [r for r in rows if r["settled"]]
        spread_of = {}
        for q in ("position", "angle"):
            values = [r[f"{q}_settling_time"] for r in settled]
            spread_of[q] = ([float(np.quantile(values, p)) for p in (0.1, 0.5, 0.9)] if values else None)
        out[name] = {"stay_up": data["summary"][name]["stay_up"],
                     "settled": data["summary"][name]["settle_within"],
                     "position_settling_p10_p50_p90": spread_of["position"],
                     "angle_settling_p10_p50_p90": spread_of["angle"],
                     "samples": [{"fell": r["fell"], "position_settling_time": r["position_settling_time"],
                                  "angle_settling_time": r["angle_settling_time"]} for r in rows]}
    return {"samples": samples, "spread": spread, "seed": seed, "settle_within": study.settle_within,
            "controllers": out}


def quanta_noise(robot: Robot, sensors, dt: float) -> np.ndarray:
    """Full-state measurement noise (standard deviations, SI units, state order) from the sensors'
    quanta at the control period ``dt``: a rounding error of one quantum ``q`` has std ``q/sqrt(12)``.

    Wheel travel per encoder count ``q_x = 2 pi r / counts``: ``Xr`` (mean of both wheels) ``q_x /
    sqrt(24)``; ``Xr_dot`` differenced over a period ``q_x / (dt sqrt(12))``; ``delta = (x_R - x_L)/D``
    ``sqrt(2) q_x / (D sqrt(12))`` and ``delta_dot`` that over ``dt``; ``theta_p_dot``: one gyro
    count ``1/gyro_scale`` rad/s rounded with the gyro's own noise (``gyro_noise`` counts rms);
    ``theta_p``: its integral over one period."""
    r, D = robot.parameters["wheel_radius"], robot.parameters["track_width"]
    q_x = 2 * math.pi * r / sensors.encoder_counts
    rt12 = math.sqrt(12.0)
    gyro = math.hypot(1.0 / rt12, sensors.gyro_noise) / sensors.gyro_scale
    return np.array([q_x / math.sqrt(24.0), q_x / (dt * rt12), gyro * dt, gyro,
                     math.sqrt(2.0) * q_x / (D * rt12), math.sqrt(2.0) * q_x / (D * rt12 * dt)])


def run_rates(robot: Robot, x0, surface: str = DEFAULT_SURFACE, t_end: float = 10.0, seed: int = 1) -> dict:
    """Chattering and settling against the controller rate, without and with sensor noise.

    Every controller is designed again for each rate: the robust surface (the sampled equivalent
    control and the rate rule depend on it), the discrete LQR and LQI (ZOH model at the rate).  The
    noise is the robot's sensors' quanta at each rate (:func:`quanta_noise`).
    """
    from .robot_sensors import NOISE_FLOOR_FACTOR, report_sensors
    plant, design = Plant(robot, "physics"), Plant(robot, "physics-linear")
    sensors = report_sensors(robot)
    out, stds = {}, {}
    for rate in RATES:
        dt = 1.0 / rate
        n = int(round(t_end / dt))
        substeps = integration_substeps(plant, dt, PLANT_DT)    # <= 1 ms, stable
        rng = np.random.default_rng(seed)
        std = quanta_noise(robot, sensors, dt)
        stds[f"{rate:g}"] = std.tolist()
        noise = rng.standard_normal((1, n, 6)) * std
        ctrls = {name: ctrl for name, ctrl in controllers(design, rate, surface, own_rate_only=True).items()
                 if name != "uncontrolled"}
        rows = {name: {} for name in ctrls}
        x0s = np.tile(np.asarray(x0, float), (len(ctrls), 1))
        # One batch per rate and case, every controller a trajectory (a trajectory's result does
        # not depend on its batch: the same numbers as one run per controller).
        # the noise floor of each law: the same noisy loop from rest, NOISE_FLOOR_FACTOR x its largest
        # |tilt| after its first second (the settling band is never narrower: a band under it is never entered)
        rest = simulate(plant, list(ctrls.values()), np.zeros_like(x0s), t_end=n * dt, dt=dt, substeps=substeps,
                        noise=np.repeat(noise, len(ctrls), axis=0))
        half = rest.t >= min(1.0, t_end / 2)           # after its first second
        floors = [math.inf if rest.fell[i] else NOISE_FLOOR_FACTOR * float(np.max(np.abs(rest.x[i, half, 2])))
                  for i in range(len(ctrls))]
        for label, eta in (("clean", None), ("noisy", np.repeat(noise, len(ctrls), axis=0))):
            res = simulate(plant, list(ctrls.values()), x0s, t_end=n * dt, dt=dt, substeps=substeps, noise=eta)
            for i, name in enumerate(ctrls):
                fell = bool(res.fell[i])
                ch = chattering(res.t, res.u[i])
                floor = floors[i] if label == "noisy" else 0.0
                angle = (math.inf if fell or not math.isfinite(floor)
                         else settling_time(res.t, res.x[i, :, 2], final=0.0, floor=floor))
                diverged = outcome(res.x[i], fell, bool(res.integration_unstable[i])) == "diverged"
                rows[name][label] = {"fell": fell, **ch, "angle_settling_time": angle, "diverged": diverged,
                                     **({"noise_floor_rad": floors[i] if math.isfinite(floors[i]) else None}
                                        if label == "noisy" else {})}
        out[f"{rate:g}"] = rows
    return {"rates_hz": list(RATES), "noise_std": stds, "noise_sensors": sensors.name,
            "noise_floor_factor": NOISE_FLOOR_FACTOR, "t_end": t_end,
            "controllers": out}


def _name_list(names) -> str:
    names = list(names)
    if not names:
        return "none"
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


# What each criterion measures, from which number, and whether more is better.
CRITERIA = (("settling", "slowest of position, speed and angle settling, Table II (s)", False),
            ("peak tilt", "peak abs theta_p, Table II run (rad)", False),
            ("peak voltage", "peak abs u, Table II run (V)", False),
            ("effort", "control effort, Table II run (V^2 s)", False),
            ("offset-step", "position offset left by the 1 V step (m)", False),
            ("offset-sine", "rms position under the 1 V sinusoid (m)", False),
            ("push", "peak tilt after the 1 N push (rad)", False),
            ("box", "fraction of the box's robots settled", True),
            ("noise", "voltage above the cutoff at the slowest rate with noise (V rms)", False),
            ("step_offset_V", "largest step offset held (V)", True),
            ("pulse_50ms_V", "largest 50 ms offset pulse held (V)", True),
            ("pulse_100ms_V", "largest 100 ms offset pulse held (V)", True),
            ("push_N", "largest 0.1 s push held (N)", True),
            ("tilt0_rad", "largest initial tilt held (rad)", True),
            ("speed0_mps", "largest initial speed held (m/s)", True))


def criteria(nominal: dict, scenarios: dict, box: dict, rates: dict, margins: dict | None = None) -> dict:
    """Criterion -> {controller: value} for every controller that stays up in it (see CRITERIA);
    no control is left out."""
    out = {}
    up = {n: m for n, m in nominal.items() if not m["fell"] and n != "uncontrolled"}
    out["settling"] = {n: max(m[f"{q}_settling_time"] for q in ("position", "speed", "angle")) for n, m in up.items()}
    out["peak tilt"] = {n: abs(m["angle_peak"]) for n, m in up.items()}
    out["peak voltage"] = {n: m["max_voltage"] for n, m in up.items()}
    out["effort"] = {n: m["control_effort"] for n, m in up.items()}
    for scenario, key in (("offset-step", "position_offset"), ("offset-sine", "position_rms_tail"),
                          ("push", "tilt_peak")):
        out[scenario] = {n: abs(r[key]) for n, r in scenarios[scenario].items()
                         if not r["fell"] and n != "uncontrolled"}
    out["box"] = {n: r["settled"] for n, r in box["controllers"].items() if n != "uncontrolled"}
    slow = rates["controllers"][f"{rates['rates_hz'][-1]:g}"]
    out["noise"] = {n: r["noisy"]["rms_above_cutoff"] for n, r in slow.items() if not r["noisy"]["fell"]}
    for key in ("step_offset_V", "pulse_50ms_V", "pulse_100ms_V", "push_N", "tilt0_rad", "speed0_mps"):
        out[key] = {n: m["margins"][key] for n, m in (margins or {}).items()}
    return {k: v for k, v in out.items() if v}


def _winners(values: dict, more_is_better: bool) -> list[str]:
    """The controllers within 1 % of the best value (ties share a criterion)."""
    best = max(values.values()) if more_is_better else min(values.values())
    if more_is_better:
        return [n for n, v in values.items() if v >= best - 0.01 * abs(best)]
    return [n for n, v in values.items() if v <= best + 0.01 * abs(best)]


def tally(table: dict) -> dict:
    """Controller -> the criteria it wins (within 1 % of the best), from :func:`criteria`."""
    better = {key: more for key, _, more in CRITERIA}
    won: dict[str, list[str]] = {}
    for key, values in table.items():
        for name in _winners(values, better[key]):
            won.setdefault(name, []).append(key)
    return won


def verdict(nominal: dict, scenarios: dict, box: dict, rates: dict, margins: dict | None = None,
            eligible=None, front: dict | None = None) -> list[str]:
    """Sentences saying which controller wins where, every number taken from the arguments.

    ``nominal``: controller -> Table II metrics (nonlinear plant); ``margins``: controller ->
    :func:`twip_codegen.studies.margins.margins` output.  ``eligible``: the rows that may win a
    criterion (stable and certified; default: every row that stays up in Table II); ``front``:
    :func:`twip_codegen.studies.fronts_verdict.front_verdict` of the fronts.  Differences under a
    criterion's absolute tolerance (:data:`~twip_codegen.studies.fronts_verdict.TOLERANCES`) are
    ties, said so; the last sentences group the criteria into families that count once each
    (:func:`~twip_codegen.studies.fronts_verdict.family_tally`).
    """
    lines = []
    up = {n: m for n, m in nominal.items() if not m["fell"]}
    fell = [n for n, m in nominal.items() if m["fell"]]
    may = set(up) - {"uncontrolled"} if eligible is None else set(eligible)

    def pick(values, more=False):
        """The best of the rows that may win (else of all): a barred row is never named best."""
        pool = {n: v for n, v in values.items() if n in may} or values
        return (max if more else min)(pool, key=pool.get)
    if up:
        slowest = {n: max(m[f"{q}_settling_time"] for q in ("position", "speed", "angle")) for n, m in up.items()}
        best = pick(slowest)
        from .fronts_verdict import TOLERANCES, winners
        tol = TOLERANCES["settling"][0]
        tied = [n for n in winners(_only(slowest, may), False, tol) if n != best]
        first = (f"{_name_list([best, *tied])} settle all three quantities first, a tie within {tol:g} s "
                 f"(slowest of the three: " + ", ".join(f"{n} {slowest[n]:.2f} s" for n in [best, *tied]) + ")"
                 if tied else f"{best} settles all three quantities first (slowest of the three "
                 f"{slowest[best]:.2f} s)")
        lines.append("Table II (nominal robot, the paper's initial state; each row at its own tuning): " + first
                     + "; " + "; ".join(f"{n} {slowest[n]:.2f} s" for n in slowest if n not in (best, *tied))
                     + (f"; {_name_list(fell)} fall." if fell else "."))
    for scenario, key, what in (("offset-step", "position_offset", "position offset left"),
                                ("offset-sine", "position_rms_tail", "rms position"),
                                ("push", "tilt_peak", "peak tilt")):
        rows = {n: r for n, r in scenarios[scenario].items() if not r["fell"]}
        if not rows:
            lines.append(f"{SCENARIOS[scenario]}: every controller falls.")
            continue
        score = {n: abs(r[key]) for n, r in rows.items()}
        best = pick(score)
        down = [n for n, r in scenarios[scenario].items() if r["fell"]]
        lines.append(f"{SCENARIOS[scenario]}: {best} has the smallest {what} ({score[best]:.3g}); "
                     + "; ".join(f"{n} {score[n]:.3g}" for n in score if n != best)
                     + (f"; {_name_list(down)} fall" if down else "") + _ties(scenario, _only(score, may), False) + ".")
    rows = box["controllers"]

    def median_angle(n):
        q = rows[n]["angle_settling_p10_p50_p90"]
        return math.inf if q is None else q[1]

    best = max(rows, key=lambda n: (rows[n]["settled"], rows[n]["stay_up"], -median_angle(n)))
    tied = [n for n in rows if n != best and rows[n]["settled"] == rows[best]["settled"]]
    lines.append(f"+-{box['spread']:.0%} parameter box ({box['samples']} robots): {best} settles in "
                 f"{rows[best]['settled']:.1%} of them"
                 + (f", with the shortest median angle settling time ({median_angle(best):.3g} s; "
                    + ", ".join(f"{n} {median_angle(n):.3g} s" for n in tied) + ")" if tied else "")
                 + "; " + "; ".join(f"{n} {rows[n]['settled']:.1%} (up {rows[n]['stay_up']:.1%})"
                                    for n in rows if n != best) + ".")
    slow = f"{rates['rates_hz'][-1]:g}"
    table = rates["controllers"][slow]
    noisy = {n: r["noisy"]["rms_above_cutoff"] for n, r in table.items() if not r["noisy"]["fell"]}
    if noisy:
        calm = pick(noisy)
        lines.append(f"At {slow} Hz with sensor noise, {calm} has the least voltage above the cutoff "
                     f"({noisy[calm]:.3g} V rms); " + "; ".join(f"{n} {noisy[n]:.3g} V" for n in noisy if n != calm)
                     + ".")
    table = criteria(nominal, scenarios, box, rates, margins)
    if up:
        for key, label in (("peak tilt", "peak tilt"), ("peak voltage", "peak voltage"), ("effort", "effort")):
            values = table[key]
            best = pick(values)
            lines.append(f"Table II's run, {label}: {best} is lowest of the rows that may win ({values[best]:.3g}); "
                         + "; ".join(f"{n} {values[n]:.3g}" for n in values if n != best) + ".")
    for key in ("step_offset_V", "pulse_50ms_V", "pulse_100ms_V", "push_N", "tilt0_rad", "speed0_mps"):
        values = table.get(key)
        if not values:
            continue
        best = pick(values, True)
        what = next(text for k, text, _ in CRITERIA if k == key)
        lines.append(f"{what[0].upper() + what[1:]} (the smaller of both directions): {best} {values[best]:.3g}; "
                     + "; ".join(f"{n} {values[n]:.3g}" for n in values if n != best)
                     + _ties(key, _only(values, may), True) + ".")
    return lines + family_lines(table, may, front)


def _only(values: dict, names: set) -> dict:
    return {n: v for n, v in values.items() if n in names}


def _ties(key: str, values: dict, more: bool) -> str:
    """``"; a tie within X unit: a, b"`` when more than one value is within the criterion's
    absolute tolerance of the best, else ``""``."""
    from .fronts_verdict import TOLERANCES, winners
    tol, unit, _ = TOLERANCES[key]
    tied = winners(values, more, tol)
    return f"; a tie within {tol:g} {unit}: {_name_list(tied)}" if len(tied) > 1 else ""


def family_lines(table: dict, eligible: set, front: dict | None) -> list[str]:
    """The verdict's last sentences: who may win, each family's winners, the tally of families."""
    from .fronts_verdict import family_tally
    result = family_tally(table, eligible, front)
    rows = list(dict.fromkeys(n for v in table.values() for n in v))
    barred = [n for n in rows if n not in eligible]
    lines = [f"Who may win (stable closed loop and certified at the sensor level): {_name_list(sorted(eligible))}"
             + (f"; {_name_list(barred)} may not (unstable, uncertified or in a limit cycle), so win nothing." if barred
                else ".")]
    def parts(families):
        out = []
        for family, f in families.items():
            if not f["criteria"]:
                continue
            win = (_name_list(f["winners"]) + f" ({max(f['counts'].values())} of {len(f['criteria'])} criteria)"
                   if f["winners"] else "nobody")
            out.append(f"{family}: {win}")
        return "; ".join(out) or "none"
    alone = result["no_contest"]
    if alone:
        lines.append(f"No contest (one contender only, so no win; {len(alone)} criteria): "
                     + "; ".join(f"{k} ({_name_list(v)} alone)" for k, v in alone.items()) + ".")
    lines.append("Row level (each row at its one own tuning; listed, not counted in the tally): "
                 + parts(result["row_families"]) + ".")
    tally_text = "; ".join(f"{n} {len(v)} ({', '.join(v)})" for n, v in
                           sorted(result["tally"].items(), key=lambda kv: -len(kv[1])))
    lines.append("By family of the fronts (each law over its tuning; a family counts once; within it, the most "
                 "criteria won; ties share): " + parts(result["families"])
                 + ". Families won: " + (tally_text or "none") + ".")
    return lines
