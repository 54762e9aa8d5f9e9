"""Each law over its own tuning: a front of points (knob value -> peak voltage, settling time, box,
margin, sensor-level PWM, certificate), so that a comparison compares laws, not gain choices.

A law at one tuning point says little: a slower LQR needs less voltage, a faster sliding mode more.
:func:`fronts` sweeps each comparison row's knob(s) over a stated range (:data:`KNOBS`) and
measures every point the same way (state ``[Xr, Xr_dot, theta_p, theta_p_dot, delta, delta_dot]``,
SI units, volts ``[V_L, V_R]``):

- ``lqr`` / ``lqi``: a grid of Bryson scales :func:`bryson_scales`, the discrete LQR (LQI) on the
  ZOH model, ``R = I / u_max^2``: the position's aggressiveness ``a`` (its scale ``0.1/a`` m, and for
  LQI the position integral's ``LQR_INTEGRAL_SCALE[0]/a``), the wheel speed's scale
  ``speed_scale`` (m/s) and the pitch's ``pitch_scale`` (rad; the pitch rate's ten times it, rad/s):
  three knobs, so that the front is the best of a family of Bryson weightings, not of one line
  through it;
- ``smc-robust``, ``ismc``, ``sta``: the robust surface's sliding-pole ``speed`` (its poles times
  ``speed``, <= 1: faster poles leave the design's box) and the reaching gain's factor
  (``DesignOptions.layer``: the reaching gain and the boundary layer times it, by the design's
  layer rule); ``smc-linear``: ``speed`` only (it has no reaching law outside its layer);
- ``nxtosek``: one gain scale on every published gain (``K_F``, ``K_I``; at the sensor level its
  own algorithm with the scaled numbers);
- ``smc-designed``, ``smc-paper``: their own point (the paper's constants; no knob).

Per point (:data:`POINT_KEYS`): ``max_voltage`` (V) and ``effort`` (V^2 s) and ``settling_time``
(s; the slowest of position, speed and angle, the report's 2 % rule, final value 0) of the run
from the report's ``x0`` on the nonlinear plant; the horizon is :data:`HORIZON_TIME_CONSTANTS`
time constants of the slowest closed-loop pole, rounded up to one of :data:`HORIZONS`;
stability by the eigenvalues of the sampled closed loop (the plant held over ``dt``, the compiled
law linearised at rest, :func:`closed_loop`): an unstable point gets no settling time, no margin
and wins nothing; ``box_up``: the fraction of :data:`TEST_BOX_ROBOTS` robots of a +-:data:`TEST_BOX_SPREAD`
box (wider than the robust design's +-20 % box, another seed) that stay up from ``x0`` for
:data:`BOX_TIME` s; ``push_margin_N``: the largest 0.1 s push held, the smaller of both signs
(:func:`~twip_codegen.studies.margins.margins_of`, both listed); at the sensor level (the robot's
sensors, the law designed again at their period with the same knob): the certificate's linear
step (spectral radius of the sampled loop on the nominal robot, worst over the timing envelope,
:func:`twip_codegen.control.realloop.certify`: the real loop's criterion, < 1; the radius at the
nominal period is listed beside it) and its rest rule (PWM and tilt rms at rest with
1 count of gyro noise, :data:`~twip_codegen.control.realloop.REST_PWM_MAX` % and
:data:`~twip_codegen.control.realloop.REST_TILT_MAX` deg: above them a limit cycle), ``pwm_rms``
(per cent) of that rest run.  ``certified``: stable, the envelope's radius < 1 and the rest rule
(the certificate's steps 2 and 3; its command runs, step 4, are run for the rows' own tunings only,
in the sensor level section; the parameter box's radius is, as there, a reported level, not a
requirement); ``envelope_certified``: the same (kept for report.json's readers); ``reason``: why
not (empty exactly when certified).  Every run of a kind is one batched simulation.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..core.defaults import DEFAULT_DT, DEFAULT_X0, LQR_INTEGRAL_SCALE, LQR_STATE_SCALE, MARGIN_SETTINGS
from ..core.errors import InputError
from ..model.plant import Plant
from ..model.robot import Robot

__all__ = ["KNOBS", "POINT_KEYS", "HORIZONS", "HORIZON_TIME_CONSTANTS", "TEST_BOX_SPREAD", "TEST_BOX_ROBOTS",
           "TEST_BOX_SEED", "BOX_TIME", "bryson_scales", "build_point", "closed_loop", "horizon_for", "fronts",
           "front_sensors"]

SMC_SPEEDS = (0.35, 0.45, 0.55, 0.7, 0.85, 1.0)
#: the Bryson family's grid: position aggressiveness, wheel-speed scale (m/s), pitch scale (rad)
BRYSON_KNOBS = (("aggressiveness", tuple(float(v) for v in np.geomspace(0.125, 8.0, 7))),
                ("speed_scale", (0.5, 2.0, 8.0, 32.0)), ("pitch_scale", (1.0, 100.0)))
#: row -> ((knob name, values), ...): the grid of each law's tuning (a product of the knobs' values)
KNOBS = {
    "lqr": BRYSON_KNOBS,
    "lqi": BRYSON_KNOBS,
    "smc-robust": (("speed", SMC_SPEEDS), ("reaching_gain", (1.0, 4.0))),
    "smc-linear": (("speed", SMC_SPEEDS),),
    "ismc": (("speed", SMC_SPEEDS), ("reaching_gain", (1.0, 4.0))),
    "sta": (("speed", SMC_SPEEDS), ("reaching_gain", (1.0, 4.0))),
    "nxtosek": (("gain_scale", tuple(float(v) for v in np.geomspace(0.5, 2.0, 7))),),
    "smc-designed": (("own", (1.0,)),),
    "smc-paper": (("own", (1.0,)),),
}
POINT_KEYS = ("knob", "value", "max_voltage", "effort", "settling_time", "stable", "radius", "slowest_pole", "horizon",
              "box_up", "push_margin_N", "push_margin_both_N", "pwm_rms", "tilt_rms_deg", "spectral_radius",
              "spectral_radius_nominal", "speed_filter_phase", "certified", "envelope_certified", "reason")
REFINE_STEPS = 3                 # bisections of the Bryson rows' aggressiveness at each line's edge
PITCH_RATE_PER_PITCH = 10.0      # the Bryson family's pitch-rate scale per pitch scale (rad/s per rad)
HORIZON_TIME_CONSTANTS = 10.0     # the run lasts this many time constants of the slowest pole ...
HORIZONS = (5.0, 10.0, 20.0, 40.0)   # ... rounded up to one of these, s (the last: at most)
TEST_BOX_SPREAD, TEST_BOX_ROBOTS, TEST_BOX_SEED = 0.3, 24, 2 ** 32 + 77
BOX_TIME = 6.0                    # s, as the margins' runs
REST_TIME, REST_SEED = 6.0, 1       # s of the sensor-level rest run, and its noise seed
PUSH_TOLERANCE = 0.02             # the push margin's bisection tolerance (the report's margins: 1 %)
NEUTRAL = 1e-6                    # eigenvalues this close to 1: neutral equilibria (the heading), no motion


def bryson_scales(aggressiveness: float, integral: bool = False, speed_scale: float = LQR_STATE_SCALE[1],
                  pitch_scale: float = 1.0) -> np.ndarray:
    """The front's Bryson scales (SI, state order; with ``integral`` the two integrals' after):
    position ``0.1 / a`` m (and its integral ``LQR_INTEGRAL_SCALE[0] / a`` m s), wheel speed
    ``speed_scale`` m/s, pitch ``pitch_scale`` rad and pitch rate :data:`PITCH_RATE_PER_PITCH` times
    it (rad/s), yaw and yaw rate as ``LQR_STATE_SCALE``."""
    a = float(aggressiveness)
    s = np.array(LQR_STATE_SCALE, float)
    s[0] /= a
    s[1] = float(speed_scale)
    s[2], s[3] = float(pitch_scale), PITCH_RATE_PER_PITCH * float(pitch_scale)
    if integral:
        s = np.concatenate([s, [LQR_INTEGRAL_SCALE[0] / a, LQR_INTEGRAL_SCALE[1]]])
    return s


def _grid(row: str) -> list[dict]:
    combos = [{}]
    for key, values in KNOBS[row]:
        combos = [{**c, key: v} for c in combos for v in values]
    return combos


def build_point(row: str, knob: dict, design: Plant, dt: float):
    """The controller of front ``row`` at ``knob`` (a point of :data:`KNOBS`) on the design plant,
    for period ``dt``; raises :class:`InputError` when the law's own rule refuses the knob."""
    from ..control import DesignOptions, build, build_row
    from ..control.lqr import LQI, LQR
    if row in ("lqr", "lqi"):
        scales = bryson_scales(knob["aggressiveness"], row == "lqi", knob.get("speed_scale", LQR_STATE_SCALE[1]),
                               knob.get("pitch_scale", 1.0))
        return (LQR if row == "lqr" else LQI)(design, dt, Q=np.diag(1.0 / scales ** 2))
    if row == "nxtosek":
        ctrl = build("nxtosek", design, DesignOptions(dt=dt))
        g = float(knob["gain_scale"])
        ctrl.K, ctrl.Ki = ctrl.K * g, ctrl.Ki * g
        numbers = list(ctrl.balance["numbers"])
        numbers[:5] = [v * g for v in numbers[:5]]           # K_F (4) and K_I, the published gains
        ctrl.balance = {**ctrl.balance, "numbers": numbers}
        return ctrl
    if row in ("smc-designed", "smc-paper"):
        return build_row(row, design, DesignOptions(dt=dt))
    name = "smc" if row == "smc-robust" else row
    return build(name, design, DesignOptions(dt=dt, speed=knob["speed"], layer=knob.get("reaching_gain", 1.0)))


def closed_loop(design: Plant, ctrl, dt: float) -> dict:
    """The sampled closed loop about the upright rest: the plant (the design plant's linearisation)
    held over ``dt``, the compiled law differentiated at rest
    (:mod:`twip_codegen.control.certificate`), on ``[x, w]`` (``w`` the law's integrators).

    Returns ``stable`` (every eigenvalue but the neutral ones, within :data:`NEUTRAL` of 1, inside
    the unit circle), ``radius`` and ``slowest_pole`` (the largest real part of ``log(z)/dt``
    over the non-neutral eigenvalues ``z``, 1/s)."""
    from ..control.certificate import _law
    from ..control.discrete import zoh
    A, B = design.linearize()
    Phi, Gamma = zoh(A, B, dt)
    Kx, Kw, Wx, Ww = _law(ctrl.law())
    T = np.block([[Phi + Gamma @ Kx, Gamma @ Kw], [Wx, Ww]])
    z = np.linalg.eigvals(T)
    moving = z[np.abs(z - 1.0) >= NEUTRAL]
    radius = float(np.abs(moving).max()) if moving.size else 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.log(moving.astype(complex)) / dt
    return {"stable": bool(radius < 1.0), "radius": radius,
            "slowest_pole": float(s.real.max()) if s.size else -math.inf}


def horizon_for(slowest_pole: float) -> float:
    """The run's length, s: :data:`HORIZON_TIME_CONSTANTS` time constants of the slowest pole
    (``-1/slowest_pole``), rounded up to one of :data:`HORIZONS`, at most the last."""
    if not slowest_pole < 0:
        return HORIZONS[0]
    want = HORIZON_TIME_CONSTANTS / -slowest_pole
    return next((h for h in HORIZONS if h >= want), HORIZONS[-1])


def front_sensors(robot: Robot):
    """The sensor model of ``robot`` the fronts' sensor level uses (the report's sensor level's,
    :func:`~twip_codegen.studies.robot_sensors.report_sensors`)."""
    from .robot_sensors import report_sensors
    return report_sensors(robot)


def _test_box(robot: Robot) -> list[Plant]:
    from ..control.design_box import _box_robots
    keys = list(robot.parameters)
    box = {k: TEST_BOX_SPREAD for k, v in robot.parameters.items() if k not in ("gravity", "gear_ratio") and v != 0}
    P = _box_robots(robot, box, TEST_BOX_ROBOTS, TEST_BOX_SEED)[-TEST_BOX_ROBOTS:]
    base = robot.vector()
    return [Plant(robot.scaled({k: p[i] / base[i] for i, k in enumerate(keys) if base[i] != 0}), "physics")
            for p in P]


def _nominal_runs(robot, points, x0, dt):
    """Peak voltage, effort and settling of every stable point, one batch per horizon."""
    from ..sim.metrics import control_effort_batch, settling_time_batch
    from ..sim.simulate import simulate
    plant = Plant(robot, "physics")
    for horizon in HORIZONS:
        idx = [i for i, p in enumerate(points) if p["ctrl"] is not None and p["horizon"] == horizon]
        if not idx:
            continue
        n = int(round(horizon / dt))
        res = simulate(plant, [points[i]["ctrl"] for i in idx], np.tile(np.asarray(x0, float), (len(idx), 1)),
                       t_end=n * dt, dt=dt)
        effort = control_effort_batch(res.t, res.u)
        slowest = np.max([settling_time_batch(res.t, res.x[:, :, k], final=0.0) for k in (0, 1, 2)], axis=0)
        for j, i in enumerate(idx):
            fell = bool(res.fell[j])
            points[i].update(max_voltage=float(np.nanmax(np.abs(res.u[j]))), effort=float(effort[j]),
                             fell=fell, settling_time=math.inf if fell or not points[i]["stable"]
                             else float(slowest[j]))


def _box_runs(robot, points, x0, dt):
    from ..sim.simulate import simulate
    plants = _test_box(robot)
    idx = [i for i, p in enumerate(points) if p["ctrl"] is not None]
    n = int(round(BOX_TIME / dt))
    ctrls = [points[i]["ctrl"] for i in idx for _ in plants]
    res = simulate([pl for _ in idx for pl in plants], ctrls, np.tile(np.asarray(x0, float), (len(ctrls), 1)),
                   t_end=n * dt, dt=dt, record=n)
    up = ~np.asarray(res.fell).reshape(len(idx), len(plants))
    for j, i in enumerate(idx):
        points[i]["box_up"] = float(up[j].mean())


def _push_margins(robot, points, dt):
    from .margins import margins_of
    ctrls = {str(i): p["ctrl"] for i, p in enumerate(points) if p["ctrl"] is not None and p["certified"]}
    if not ctrls:
        return
    settings = {"tolerance": PUSH_TOLERANCE}
    both = [margins_of(robot, ctrls, dt, keys=("push_N",), settings=settings, sign=s) for s in (1, -1)]
    for key in ctrls:
        values = [b[key]["margins"]["push_N"] for b in both]
        points[int(key)].update(push_margin_N=min(values), push_margin_both_N=values)


def _sensor_level(robot, rows_points, sensors):
    """Each point designed again at the sensors' period with the same knob: the certificate's
    linear step (the estimator's speed filter of the smallest worst radius among the real-loop
    tuning's :data:`~twip_codegen.control.realloop.SPEED_PHASES`) and its rest rule."""
    from ..control.realloop import REST_NOISE, REST_PWM_MAX, REST_TILT_MAX, SETTLE, SPEED_PHASES, X0_CHECK, certify
    from ..sim.sensors import simulate_sensors
    dt = sensors.period
    design, physics = Plant(robot, "physics-linear"), Plant(robot, "physics")
    A0, B0 = design.linearize()
    box = (A0[None], B0[None], [robot.parameters])
    live = []
    for row, p in rows_points:
        if p["ctrl"] is None:
            continue
        name = {"smc-robust": "smc", "smc-designed": "smc", "smc-paper": "smc"}.get(row, row)
        try:
            ctrl = build_point(row, p["knob_values"], design, dt)
        except InputError as err:
            p.update(reason=f"no design at {dt:g} s: {err}")
            continue
        best = None
        for phase in (SPEED_PHASES if row != "nxtosek" else (None,)):
            ctrl.speed_filter_phase = phase
            cert = certify(name, ctrl, design, sensors, dict(p["knob_values"]), box, full=False, runs=False)
            if best is None or cert.spectral_radius["worst"] < best[0].spectral_radius["worst"]:
                best = (cert, phase)
        cert, phase = best
        ctrl.speed_filter_phase = phase
        p.update(spectral_radius=float(cert.spectral_radius["worst"]),
                 spectral_radius_nominal=float(cert.spectral_radius["nominal"]), speed_filter_phase=phase,
                 envelope_reason="; ".join(cert.reasons))
        live.append((p, ctrl))
    if not live:
        return
    noisy = replace(sensors, gyro_noise=REST_NOISE)
    res = simulate_sensors(physics, [c for _, c in live], np.tile(X0_CHECK, (len(live), 1)), noisy, t_end=REST_TIME,
                           seed=[REST_SEED] * len(live))
    keep = res.result.t >= SETTLE
    for j, (p, _) in enumerate(live):
        fell = bool(res.result.fell[j])
        pwm = res.pwm[j, keep].astype(float)
        p["pwm_rms"] = math.inf if fell else float(np.sqrt(np.mean(pwm ** 2)))
        tilt = math.inf if fell else math.degrees(float(np.sqrt(np.mean(res.result.x[j, keep, 2] ** 2))))
        p["tilt_rms_deg"] = tilt
        reasons = []
        if not p["stable"]:
            reasons.append(f"unstable at full state (eigenvalue radius {p['radius']:.4f} >= 1)")
        if not p["spectral_radius"] < 1:        # the real loop's criterion: the whole timing envelope
            reasons.append(f"unstable at the sensor level (spectral radius {p['spectral_radius']:.4f} >= 1 over "
                           f"the timing envelope; {p['spectral_radius_nominal']:.4f} at the nominal period)")
        if fell:
            reasons.append("falls at rest at the sensor level")
        elif p["pwm_rms"] > REST_PWM_MAX:
            reasons.append(f"PWM rms at rest {p['pwm_rms']:.1f} > {REST_PWM_MAX:g} (per cent; a limit cycle)")
        elif tilt > REST_TILT_MAX:
            reasons.append(f"tilt rms at rest {tilt:.3g} deg > {REST_TILT_MAX:g} deg (a limit cycle)")
        p.update(certified=not reasons, envelope_certified=not reasons, reason="; ".join(reasons))


def _new_point(row: str, knob: dict, design: Plant, dt: float) -> dict:
    p = {"knob": " x ".join(knob), "value": next(iter(knob.values())), "knob_values": knob, "max_voltage": math.nan,
         "effort": math.nan, "settling_time": math.inf, "stable": False, "slowest_pole": math.nan,
         "horizon": HORIZONS[0], "box_up": 0.0, "push_margin_N": None, "push_margin_both_N": None,
         "pwm_rms": math.inf, "tilt_rms_deg": math.inf, "spectral_radius": math.nan,
         "spectral_radius_nominal": math.nan,
         "speed_filter_phase": None, "envelope_certified": False, "envelope_reason": "", "certified": False,
         "reason": "", "ctrl": None, "radius": math.nan, "fell": True}
    try:
        p["ctrl"] = build_point(row, knob, design, dt)
    except InputError as err:
        p["reason"] = f"no design: {err}"
    if p["ctrl"] is not None:
        cl = closed_loop(design, p["ctrl"], dt)
        p.update(stable=cl["stable"], radius=cl["radius"], slowest_pole=cl["slowest_pole"],
                 horizon=horizon_for(cl["slowest_pole"]) if cl["stable"] else HORIZONS[0])
    return p


def _measure(robot, flat, x0, dt, sensor_level):
    """Every measurement of the points ``flat`` ((row, point) pairs), in batches."""
    points = [p for _, p in flat]
    _nominal_runs(robot, points, x0, dt)
    _box_runs(robot, points, x0, dt)
    if sensor_level:
        _sensor_level(robot, flat, front_sensors(robot))
    else:
        for p in points:
            p.update(certified=bool(p["stable"]),
                     reason=p["reason"] or ("" if p["stable"] else "unstable at full state"))
    _push_margins(robot, points, dt)
    for _, p in flat:
        if p["fell"] and p["certified"]:
            p.update(certified=False, envelope_certified=False, reason="falls from x0")


def _edges(row, points) -> list[dict]:
    """The refinement's next knobs of a Bryson row: on each line of its grid (the knobs but the
    aggressiveness fixed), the geometric midpoint between the most aggressive certified point and
    the next more aggressive point measured (not certified); none where the line has no such pair."""
    lines: dict = {}
    for p in points:
        k = p["knob_values"]
        lines.setdefault(tuple((n, v) for n, v in k.items() if n != "aggressiveness"), []).append(p)
    out = []
    for key, line in lines.items():
        line.sort(key=lambda p: p["knob_values"]["aggressiveness"])
        good = [i for i, p in enumerate(line) if p["certified"]]
        if not good or good[-1] + 1 >= len(line):
            continue
        lo, hi = (line[good[-1]]["knob_values"]["aggressiveness"], line[good[-1] + 1]["knob_values"]["aggressiveness"])
        out.append({"aggressiveness": math.sqrt(lo * hi), **dict(key)})
    return out


def fronts(robot: Robot, x0=DEFAULT_X0, dt: float = DEFAULT_DT, rows=None, sensor_level: bool = True,
           grid: dict | None = None) -> dict:
    """The fronts of the comparison rows ``rows`` (default: every row of :data:`KNOBS` that is
    registered) on ``robot``: row -> list of points (:data:`POINT_KEYS`; see the module), in grid
    order, then the refinement's points: for the Bryson rows (``lqr``, ``lqi``),
    :data:`REFINE_STEPS` rounds of bisection (geometric) of the aggressiveness at each grid line's
    edge of certification (:func:`_edges`), where the fastest certified points of a line are.
    ``sensor_level=False`` leaves out the sensor-level certificate (``certified`` then only says the
    full-state loop is stable).  ``grid``: row -> a list of knob dicts measured instead of the
    row's :data:`KNOBS` grid (other points of the same family, by the same rules; not refined)."""
    from ..control import comparison_rows
    known = comparison_rows()
    rows = [r for r in KNOBS if r in known] if rows is None else list(rows)
    design = Plant(robot, "physics-linear")
    flat = [(row, _new_point(row, knob, design, dt)) for row in rows for knob in (grid or {}).get(row) or _grid(row)]
    _measure(robot, flat, x0, dt, sensor_level)
    refine = [r for r in rows if r in ("lqr", "lqi") and not (grid or {}).get(r)]
    for _ in range(REFINE_STEPS if refine else 0):
        new = [(row, _new_point(row, knob, design, dt)) for row in refine
               for knob in _edges(row, [p for r, p in flat if r == row])]
        if not new:
            break
        _measure(robot, new, x0, dt, sensor_level)
        flat += new
    out: dict = {row: [] for row in rows}
    for row, p in flat:
        p["value"] = p["knob_values"] if len(p["knob_values"]) > 1 else p["value"]
        out[row].append({k: p[k] for k in POINT_KEYS})
    return out


def settings() -> dict:
    """The fronts' rules as numbers (for report.json)."""
    return {"knobs": {row: [[k, list(v)] for k, v in knobs] for row, knobs in KNOBS.items()},
            "pitch_rate_per_pitch": PITCH_RATE_PER_PITCH, "horizon_time_constants": HORIZON_TIME_CONSTANTS,
            "horizons": list(HORIZONS), "test_box_spread": TEST_BOX_SPREAD, "test_box_robots": TEST_BOX_ROBOTS,
            "test_box_seed": TEST_BOX_SEED, "box_time": BOX_TIME, "push_tolerance": PUSH_TOLERANCE,
            "push_duration": MARGIN_SETTINGS["push_duration"], "refine_steps": REFINE_STEPS}
