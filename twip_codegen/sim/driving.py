"""Driving by speed and turn-rate commands: tracking measures, the figure-eight, the turn-rate limit.

The figure-eight of ``twip report`` (:func:`figure_eight`): from rest, accelerate to the cruising
speed ``v_c`` = 0.3 m/s in 2 s, drive straight 1 s, turn left at ``w_c`` = 1.0 rad/s for one full
circle (radius ``v_c / w_c`` = 0.3 m), right for one full circle, straight 1 s, decelerate to rest
in 2 s and stand 2 s.  The commands are linear between the schedule's points
(:class:`~twip_codegen.sim.reference.Schedule`); each turn ramps in and out over 0.5 s and holds so
that its yaw-rate integral is exactly ``2 pi``.  The controllers are designed on the planar linear
model (``physics-linear``); the plant is the 3-D one when the runtime has it.

The turn-rate limit (:func:`turn_rate_limit`): accelerate to ``v_c`` in 2 s, ramp the yaw rate to
``w`` in 1 s and hold it 4 s.  A rate is *tracked* if the robot stays up and, over the last
``TRACK_WINDOW`` = 3 s (4 s to 7 s, 1 s after the ramp), the yaw rate stays within
``TRACK_TOLERANCE`` = 5 % of ``w``: ``|delta_dot - w| <= 0.05 w``.  Bisection over ``w`` in
``[0, W_MAX]`` (7 steps: 0.094 rad/s) for the highest tracked rate, all controllers in one batch;
it assumes one threshold (tracked below, not above).  Surviving is not tracking: a robot that
turns at 4.6 rad/s when asked for 12 with a motor at its limit fails.  A turn also fails if, at any
sample of the run (checked every ``CONTACT_STRIDE`` = 10 periods), a wheel's normal force is
``<= 0`` (it lifts) or a contact needs a friction coefficient above ``MAX_FRICTION`` = 1
(:mod:`twip_codegen.model.contact`, generated from ``derive/model3d.py``).
"""

from __future__ import annotations

import math

import numpy as np

from ..model.contact import MAX_FRICTION, contact_forces
from ..model.plant import MODELS, Plant
from .reference import Schedule, reference_arrays, reference_gain
from .simulate import simulate

__all__ = ["CRUISE_SPEED", "TURN_RATE", "TRACKING_AFTER", "W_MAX", "BISECTION_STEPS", "TRACK_TOLERANCE",
           "TRACK_WINDOW", "turn_tracked",
           "DRIVE_MODEL", "figure_eight", "tracking_metrics", "path_xy", "run_figure_eight",
           "turn_rate_limit"]

CRUISE_SPEED = 0.3        # m/s
TURN_RATE = 1.0           # rad/s
RAMP = 0.5                # s, turn-in and turn-out of each circle
TRACKING_AFTER = 3.0      # s: the tracking errors of simulate --json are measured from here on
W_MAX = 12.0              # rad/s, upper end of the turn-rate bisection
TRACK_TOLERANCE = 0.05    # a turn rate is tracked within 5 % of the command ...
TRACK_WINDOW = 3.0        # s ... over the last 3 s of the 7 s run
CONTACT_STRIDE = 10       # periods between the checks of the wheels' contact forces
BISECTION_STEPS = 7       # resolution W_MAX / 2**7 = 0.094 rad/s
DRIVE_MODEL = "physics-3d" if "physics-3d" in MODELS else "physics"


def figure_eight(v_c: float = CRUISE_SPEED, w_c: float = TURN_RATE, ramp: float = RAMP) -> Schedule:
    """The figure-eight schedule (module docstring), points ``(t s, v m/s, w rad/s)``."""
    hold = 2 * math.pi / w_c - ramp          # ramp in + hold + ramp out: integral w = 2 pi
    t, v, w = [0.0, 2.0, 3.0], [0.0, v_c, v_c], [0.0, 0.0, 0.0]
    for sign in (1.0, -1.0):
        t0 = t[-1]
        t += [t0 + ramp, t0 + ramp + hold, t0 + 2 * ramp + hold]
        v += [v_c] * 3
        w += [sign * w_c, sign * w_c, 0.0]
    t0 = t[-1]
    t += [t0 + 1.0, t0 + 3.0, t0 + 5.0]
    v += [v_c, 0.0, 0.0]
    w += [0.0, 0.0, 0.0]
    return Schedule(np.array(t), np.array(v), np.array(w), source="figure-eight")


def tracking_metrics(res, after: float = TRACKING_AFTER) -> dict:
    """Speed and yaw-rate tracking of one run from ``after`` s on, peak lean and voltage.

    Returns a dict: ``speed_error_rms``, ``speed_error_max`` (m/s, ``Xr_dot - v_ref``),
    ``yaw_rate_error_rms``, ``yaw_rate_error_max`` (rad/s, ``delta_dot - w_ref``), each also
    ``..._relative`` (over the largest command magnitude in the window; None for a zero command),
    ``peak_lean`` (rad, max ``|theta_p|`` over the run), ``peak_lean_after`` (from ``after`` on),
    ``peak_voltage`` (V, max ``|u|``), ``fell`` and ``after``.  The errors are None if it fell.
    """
    ref = res.reference if res.reference is not None else np.zeros((len(res.t), 8))
    window = res.t >= after - 1e-9 * max(1.0, after)
    def peak(values):
        values = np.abs(values[np.isfinite(values)])
        return float(values.max()) if values.size else None

    out = {"after": after, "fell": bool(res.fell), "peak_lean": peak(res.x[:, 2]),
           "peak_lean_after": peak(res.x[window, 2]), "peak_voltage": peak(res.u)}
    for key, k in (("speed", 1), ("yaw_rate", 5)):
        if res.fell or not window.any():
            out.update({f"{key}_error_{m}": None for m in ("rms", "max", "rms_relative", "max_relative")})
            continue
        err = res.x[window, k] - ref[window, k]
        scale = float(np.max(np.abs(ref[window, k])))
        rms, peak = float(np.sqrt(np.mean(err ** 2))), float(np.max(np.abs(err)))
        out[f"{key}_error_rms"], out[f"{key}_error_max"] = rms, peak
        out[f"{key}_error_rms_relative"] = rms / scale if scale > 0 else None
        out[f"{key}_error_max_relative"] = peak / scale if scale > 0 else None
    return out


def path_xy(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The path seen from above, (n+1, 2) in m: ``d/dt [X, Y] = Xr_dot [cos delta, sin delta]``
    integrated by the trapezoid rule from the origin (heading 0 along +X)."""
    rate = x[:, 1:2] * np.column_stack([np.cos(x[:, 4]), np.sin(x[:, 4])])
    steps = 0.5 * (rate[1:] + rate[:-1]) * np.diff(t)[:, None]
    return np.vstack([np.zeros((1, 2)), np.cumsum(steps, axis=0)])


def _drive_plant(robot) -> Plant:
    return Plant(robot, DRIVE_MODEL)


def run_figure_eight(robot, controllers: dict, dt: float = 1e-3, schedule: Schedule | None = None,
                     model: str | None = None) -> dict:
    """Every controller on the figure-eight (one batch); returns ``{name: {result, metrics}}``
    and the schedule and model under ``"_schedule"``, ``"_model"``."""
    schedule = schedule or figure_eight()
    plant = Plant(robot, model) if model else _drive_plant(robot)
    t_end = round(float(schedule.t[-1]) / dt) * dt
    names = list(controllers)
    n = len(names)
    t = np.arange(int(round(t_end / dt)) + 1) * dt
    res = simulate(plant, [controllers[k] for k in names], np.zeros((n, 6)), t_end=t_end, dt=dt,
                   v_ref=schedule.at("v", t), yaw_rate_ref=schedule.at("w", t))
    out = {}
    for i, name in enumerate(names):
        one = _pick(res, i)
        out[name] = {"result": one, "metrics": tracking_metrics(one)}
    return {"runs": out, "schedule": schedule, "model": plant.model, "t_end": t_end}


def _pick(res, i):
    from .simulate import Result
    return Result(res.t, res.x[i], res.u[i], res.sigma[i], bool(res.fell[i]),
                  float(res.fall_time[i]) if res.fell[i] else None,
                  int(res.status[i]), None if res.reference is None else res.reference[i])


def turn_rate_limit(robot, controllers: dict, dt: float = 1e-3, v_c: float = CRUISE_SPEED,
                    w_max: float = W_MAX, steps: int = BISECTION_STEPS, model: str | None = None) -> dict:
    """Bisection for the highest yaw rate each controller tracks at cruising speed ``v_c``.

    Returns ``{name: {"tracked_up_to": w (highest tried that was tracked, rad/s; None if even
    w = 0 fails), "fails_at": w (lowest tried that was not, None if w_max was tracked),
    "failure": "fell", "error", "lifts" or "slips" (how it failed at fails_at)}}`` plus
    ``"_settings"``.  Tracked:
    :func:`turn_tracked` (up, and within ``TRACK_TOLERANCE`` of ``w`` for the last ``TRACK_WINDOW``).
    """
    plant = Plant(robot, model) if model else _drive_plant(robot)
    t_end = 7.0
    n_steps = int(round(t_end / dt))
    t = np.arange(n_steps + 1) * dt
    v = np.clip(t / 2.0, 0.0, 1.0) * v_c
    ramp = np.clip((t - 2.0) / 1.0, 0.0, 1.0)
    gain = reference_gain(*Plant(robot, "physics-linear").linearize())
    names = list(controllers)
    lo, hi = np.zeros(len(names)), np.full(len(names), float(w_max))
    ok_zero, how_zero = _tracks(plant, controllers, names, np.zeros(len(names)), v, ramp, gain, t_end, dt)
    ok_max, how_max = _tracks(plant, controllers, names, np.full(len(names), w_max), v, ramp, gain, t_end, dt)
    how_hi = np.array(how_max, dtype=object)
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        ok, how = _tracks(plant, controllers, names, mid, v, ramp, gain, t_end, dt)
        how_hi = np.where(ok, how_hi, np.array(how, dtype=object))
        hi = np.where(ok, hi, mid)
        lo = np.where(ok, mid, lo)
    out = {}
    for i, name in enumerate(names):
        if not ok_zero[i]:
            out[name] = {"tracked_up_to": None, "fails_at": 0.0, "failure": how_zero[i]}
        elif ok_max[i]:
            out[name] = {"tracked_up_to": float(w_max), "fails_at": None, "failure": None}
        else:
            out[name] = {"tracked_up_to": float(lo[i]), "fails_at": float(hi[i]), "failure": str(how_hi[i])}
    out["_settings"] = {"cruise_speed": v_c, "w_max": w_max, "bisection_steps": steps, "t_end": t_end,
                        "model": plant.model, "tolerance": TRACK_TOLERANCE, "window": TRACK_WINDOW,
                        "profile": "v ramps 0 -> v_c over 0-2 s, w ramps 0 -> w over 2-3 s, held to 7 s; "
                                   f"tracked: up and |delta_dot - w| <= {TRACK_TOLERANCE:g} w over the last "
                                   f"{TRACK_WINDOW:g} s, no wheel lifting (normal force <= 0) and no contact "
                                   f"needing friction above {MAX_FRICTION:g}"
                                   + ("" if plant.model == "physics-3d" else " (not checked: planar plant)")}
    return out


def turn_tracked(res, w: float, t_end: float, plant=None) -> tuple[bool, str | None]:
    """Whether one run tracked the yaw rate ``w``: up, and ``|delta_dot - w| <= TRACK_TOLERANCE w``
    over ``[t_end - TRACK_WINDOW, t_end]``; with ``plant``, also no wheel's normal force ``<= 0``
    and no contact needing a friction coefficient above ``MAX_FRICTION`` (every
    ``CONTACT_STRIDE`` samples).  Returns ``(tracked, None)`` or ``(False, why)``, ``why`` one of
    ``fell``, ``lifts``, ``slips``, ``error``; ``w = 0`` is tracked if the robot stays up."""
    if res.fell:
        return False, "fell"
    if plant is not None:
        normal, friction = contact_forces(plant, res.x[::CONTACT_STRIDE], res.u[::CONTACT_STRIDE])
        if np.any(normal <= 0):
            return False, "lifts"
        if np.any(friction > MAX_FRICTION):
            return False, "slips"
    if w == 0:
        return True, None
    window = res.t >= t_end - TRACK_WINDOW - 1e-9
    err = np.max(np.abs(res.x[window, 5] - w))
    return (True, None) if err <= TRACK_TOLERANCE * abs(w) else (False, "error")


def _tracks(plant, controllers, names, w_values, v, ramp, gain, t_end, dt):
    refs = np.stack([reference_arrays(gain, v, w * ramp, dt) for w in w_values])
    res = simulate(plant, [controllers[k] for k in names], np.zeros((len(names), 6)), t_end=t_end,
                   dt=dt, reference=refs)
    contact = plant if plant.model == "physics-3d" else None
    verdicts = [turn_tracked(_pick(res, i), float(w), t_end, contact) for i, w in enumerate(w_values)]
    return np.array([ok for ok, _ in verdicts]), [how for _, how in verdicts]


def driving_files() -> list[str]:
    """The figures :func:`driving_figures` writes."""
    return ["drive_path.png", "drive_lean.png", "drive_voltage.png"]


def driving_figures(drive: dict, out) -> list[str]:
    """The path seen from above, the lean and the voltages of every controller on the schedule.

    A controller that falls is drawn up to its fall, with a cross there; the lean panel is scaled
    to the controllers that stay up.
    """
    from ..core.extras import require
    Figure = require("matplotlib.figure", "the report's figures").Figure
    runs = drive["runs"]
    colors = {name: f"C{i}" for i, name in enumerate(runs)}
    styles = dict(zip(runs, ["-", "-", "--", "-", ":", "-.", (0, (5, 2)), (0, (3, 1, 1, 1))] * 2))
    first = next(iter(runs.values()))["result"]
    ref = first.reference
    ref_xy = path_xy(first.t, ref[:, :6])
    label = {n: n + (f" (falls at {r['result'].fall_time:.2f} s)" if r["result"].fell else "")
             for n, r in runs.items()}

    fig = Figure(figsize=(7.5, 6), layout="constrained")
    ax = fig.subplots()
    ax.plot(ref_xy[:, 0], ref_xy[:, 1], color="0.6", linewidth=5, alpha=0.5, label="commanded path")
    for name, run in runs.items():
        r = run["result"]
        xy = path_xy(r.t, np.nan_to_num(r.x) if not r.fell else r.x)
        ok = np.all(np.isfinite(xy), axis=1)
        ax.plot(xy[ok, 0], xy[ok, 1], linestyle=styles[name], color=colors[name], label=label[name])
        if r.fell and ok.any():
            last = np.flatnonzero(ok)[-1]
            ax.plot(xy[last, 0], xy[last, 1], "x", color=colors[name], markersize=10, mew=2)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("X (m)")
    ax.set_ylabel("Y (m)")
    ax.set_title(f"figure-eight seen from above, {drive['model']} plant (start at the origin, heading +X)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.savefig(out / "drive_path.png", dpi=110)

    fig = Figure(figsize=(9, 4), layout="constrained")
    ax = fig.subplots()
    up = [n for n in runs if not runs[n]["result"].fell]
    scale = max([float(np.max(np.abs(runs[n]["result"].x[:, 2]))) for n in up] or [0.1]) or 0.1
    for name, run in runs.items():
        r = run["result"]
        ax.plot(r.t, r.x[:, 2], linestyle=styles[name], color=colors[name], label=label[name])
    ax.set_ylim(-1.2 * scale, 1.2 * scale)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("theta_p (rad)")
    ax.set_title("lean on the figure-eight (scaled to the controllers that stay up)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    fig.savefig(out / "drive_lean.png", dpi=110)

    fig = Figure(figsize=(9, 5.5), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    for j, ax in enumerate(axes):
        for name in up:
            r = runs[name]["result"]
            ax.plot(r.t, r.u[:, j], linestyle=styles[name], color=colors[name], label=name, linewidth=1)
        ax.set_ylabel(("V_L", "V_R")[j] + " (V)")
        ax.grid(True, alpha=0.3)
    axes[0].set_title("motor voltages on the figure-eight (controllers that stay up)")
    axes[0].legend(fontsize=7, loc="upper right", ncol=2)
    axes[1].set_xlabel("t (s)")
    fig.savefig(out / "drive_voltage.png", dpi=110)
    return driving_files()


def driving_table(drive: dict, limits: dict) -> list[str]:
    """Markdown rows: tracking errors, peak lean and voltage, and the highest turn rate tracked."""
    def num(value, fmt="{:.3g}"):
        return "-" if value is None else fmt.format(value)

    lines = ["| controller | speed error rms / max (m/s) | yaw-rate error rms / max (rad/s) "
             "| peak lean (rad) | peak voltage (V) | turn rate tracked within 5 % for 3 s (rad/s) |",
             "|---|---|---|---|---|---|"]
    for name, run in drive["runs"].items():
        m, lim = run["metrics"], limits[name]
        if m["fell"]:
            cells = [f"falls at {run['result'].fall_time:.2f} s", "-", "-", num(m["peak_voltage"])]
        else:
            cells = [f"{num(m['speed_error_rms'])} / {num(m['speed_error_max'])}",
                     f"{num(m['yaw_rate_error_rms'])} / {num(m['yaw_rate_error_max'])}",
                     num(m["peak_lean"]), num(m["peak_voltage"])]
        if lim["tracked_up_to"] is None:
            turn = "falls at w = 0 (without turning)"
        elif lim["fails_at"] is None:
            turn = f"{num(lim['tracked_up_to'])} (highest tried)"
        else:
            why = {"fell": "falls", "error": "error > 5 %", "lifts": "a wheel lifts",
                   "slips": "needs friction > 1"}[lim["failure"]]
            turn = f"{num(lim['tracked_up_to'])} ({why} at {num(lim['fails_at'])})"
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {turn} |")
    return lines


def driving_json(drive: dict, limits: dict) -> dict:
    """The report.json entry of the driving scenario (every number the report prints)."""
    s = drive["schedule"]
    return {"model": drive["model"], "t_end": drive["t_end"], "cruise_speed": CRUISE_SPEED,
            "turn_rate": TURN_RATE, "ramp": RAMP, "tracking_after": TRACKING_AFTER,
            "schedule": {"t": s.t.tolist(), "v": s.v.tolist(), "w": s.w.tolist()},
            "controllers": {name: {**run["metrics"], "fall_time": run["result"].fall_time}
                            for name, run in drive["runs"].items()},
            "turn_rate_limit": limits}
