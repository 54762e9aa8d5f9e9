"""Design for the loop that runs: every law tuned and certified with its sensors, estimator,
quantisation, PWM, delay, timing envelope and command range.

A law's design rule (Bryson's LQR, the robust surface's search, Levant's gains) is made for the
full state at an exact period.  The robot runs another loop: a gyro in whole counts, encoders in
whole degrees, the estimator (:mod:`twip_codegen.sim.estimator`), PWM in whole per cent, a task
that is late, early or overruns (:mod:`twip_codegen.sim.timing`), and an owner's stick over the
whole command range.  :func:`tune` re-tunes a law for that loop by stated rules:

1. **Candidates.**  The law's knob (:class:`~twip_codegen.control.base.DesignOptions`): ``speed``
   from 1 (the law's own rule) down a geometric grid (ratio :data:`SPEED_RATIO`, floor
   :data:`SPEED_MIN`); at each speed the estimator's speed filter with its rule's 10 degrees of
   phase lag, then :data:`SPEED_PHASES` (less lag, more of the encoders' quantisation in the
   speed: the estimator is part of the design); each of those for lqi with ``integral`` 1, then
   :data:`INTEGRALS`, for smc and ismc with ``layer`` 1,
   then :data:`LAYERS`, for the super-twisting law with every pair of ``layer`` (1, then
   :data:`LAYERS`) and ``correction`` (1, then :data:`CORRECTIONS`).  A law without a knob (nxtOSEK's published gains)
   has one candidate.  The first candidate that passes 2-4 is the design: the least change to
   the law's own rule.  When none passes, the one of smallest worst spectral radius is returned,
   not certified.
2. **Linear certificate** (:mod:`.certificate`): the sampled closed loop (plant held over the true
   period, the compiled estimator and law at the period they assume, the delay) must have a
   spectral radius per call below 1 on the nominal robot in every case of the timing envelope.
   The parameter box is a second, reported level (``box.certified``): the radius below 1 on every
   robot of the design's box at the nominal period (the nominal robot, :data:`BOX_CORNERS` of its
   corners and :data:`BOX_ROBOTS` robots inside it, seed :data:`BOX_SEED`); the search prefers a
   candidate that holds the nominal robot, :data:`SEARCH_ROBOTS` corners and as many inner robots
   of it too, and takes the first one certified for the robot when none does.
   The box over the whole envelope is reported.
3. **At rest** (every run starts at :data:`X0_CHECK`, 1 deg from upright): the sensor-level
   loop on the nonlinear plant, with each of three noise draws (the worst counts), with
   :data:`REST_NOISE` count of
   gyro noise for :data:`CHECK_TIME` s: PWM rms at most :data:`REST_PWM_MAX` % and tilt rms at
   most :data:`REST_TILT_MAX` deg after :data:`SETTLE` s (a law above either is in a limit cycle,
   held by saturation: not up, whatever its fall time).
4. **Held**: every timing case at rest, and full forward and turn commands (+-100 %: nxtOSEK's
   ``CMD_MAX``, :func:`command_range`) as steps at :data:`COMMAND_AT` s under the nominal timing,
   each with the noise draws :data:`SEEDS` (the worst counts),
   and the envelope's worst corner (``slow+overrun``): no fall and tilt rms at most
   :data:`HOLD_MARGIN` times ``max(HOLD_TILT_MIN, HOLD_TILT_FACTOR x nxtOSEK's balancer in the
   same run)`` (the goal's limit, with room for another noise draw).

A law for which no candidate passes is returned with ``certified = False`` and the reasons.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from ..core.errors import InputError
from ..model.plant import Plant
from ..sim.timing import TIMING_CASES, calls_for, schedule
from .base import DesignOptions, build
from .certificate import box_radius, envelope_radius, loop_pieces
from .design_box import _box_robots, _linear_models, parameter_box

__all__ = ["Certificate", "tune", "certify", "command_range", "SPEED_RATIO", "SPEED_MIN", "CORRECTIONS",
           "REST_PWM_MAX", "REST_TILT_MAX", "REST_NOISE", "HOLD_TILT_MIN", "HOLD_TILT_FACTOR", "COMMAND_CASES"]

SPEED_RATIO, SPEED_MIN = 0.85, 0.03
CORRECTIONS = (0.5, 0.25)
SPEED_PHASES = (None, 5.0, 2.5)   # deg of the speed filter's lag at w_c (None: the estimator's rule)
KNOBS = {"lqr": (), "lqi": ("integral",), "smc": ("layer",), "smc-linear": (), "ismc": ("layer",),
         "sta": ("layer", "correction")}
LAYERS = (4.0, 16.0, 64.0)   # the reaching law's linear band widened (DesignOptions.layer)
INTEGRALS = (4.0, 16.0, 64.0)   # the LQI's integral scales widened (DesignOptions.integral)
REST_PWM_MAX = 6.0        # per cent rms at rest: above it, a saturated limit cycle
REST_TILT_MAX = 0.3       # deg rms at rest
REST_NOISE = 1.0          # counts rms of gyro noise at rest
HOLD_TILT_MIN = 0.5       # deg rms
HOLD_TILT_FACTOR = 3.0    # x nxtOSEK's balancer in the same run
HOLD_MARGIN = 0.8         # the design's runs must stay within 0.8 of that limit (another noise draw,
                          # another integrator: tests/test_realloop_dropin.py's bench, must not tip it)
CHECK_TIME = 10.0         # s of true time per run
SETTLE = 2.0              # s left out of the rms
COMMAND_AT = 1.0          # s: the command's step
#: every run starts 1 deg from upright at rest: from the exact equilibrium a law too weak to act
#: at one count of noise would "hold" with 0 PWM (the unstable plant never leaves it)
X0_CHECK = (0.0, 0.0, math.radians(1.0), 0.0, 0.0, 0.0)
BOX_ROBOTS, BOX_CORNERS, BOX_SEED = 512, 512, 2 ** 32 + 31
SEARCH_ROBOTS = 32        # corners and as many inner robots the search prefers holding (the rest certify)
SEEDS = (0, 1, 2)         # noise draws of every run of step 4 (the worst one counts)
#: full commands, as fractions of the range: (name, forward, turn)
COMMAND_CASES = (("forward+100", 1.0, 0.0), ("forward-100", -1.0, 0.0), ("turn+100", 0.0, 1.0),
                 ("turn-100", 0.0, -1.0))
COMMAND_TIMINGS = ("nominal", "slow+overrun")


@dataclass
class Certificate:
    """What :func:`tune` or :func:`certify` found for one law (units in the names)."""

    law: str
    knob: dict
    certified: bool
    reasons: list
    spectral_radius: dict          # nominal robot: case -> radius per call; worst, worst_case
    box: dict                      # the box's robots: at the nominal period and over the envelope
    neutral_modes: int
    rest: dict                     # pwm_rms_percent, tilt_rms_deg, pwm_saturated_fraction
    held: dict                     # run -> {up, fall_time_s, tilt_rms_deg, limit_deg}
    envelope: dict
    command_range: dict
    candidates: int = 0
    rules: dict = field(default_factory=dict)

    def summary(self) -> dict:
        return asdict(self)


def command_range(plant: Plant, dt: float) -> dict:
    """The commands at +-100 % (nxtOSEK's ``CMD_MAX``): speed ``K_THETADOT r`` m/s and the turn rate
    nxtOSEK's ``K_PHIDOT`` gives on this robot, rad/s (:class:`~twip_codegen.control.nxtosek.NxtOsek`)."""
    from .nxtosek import K_THETADOT, NxtOsek
    return {"speed_m_s": K_THETADOT * plant.robot.parameters["wheel_radius"],
            "turn_rad_s": NxtOsek(plant, dt).turn_gain}


def _candidates(name: str):
    extra = KNOBS.get(name)
    if extra is None:
        yield {}
        return
    more = {"layer": LAYERS, "correction": CORRECTIONS, "integral": INTEGRALS}
    speed = 1.0
    while speed >= SPEED_MIN - 1e-12:
        for phase in SPEED_PHASES:
            base = {"speed": speed} if phase is None else {"speed": speed, "speed_filter_phase": phase}
            yield base
            combos = [{}]
            for key in extra:          # every combination of the law's own knobs
                combos = [{**c, key: v} for c in combos for v in (None, *more[key])]
            for combo in combos:
                combo = {k: v for k, v in combo.items() if v is not None}
                if combo:
                    yield {**base, **combo}
        speed = round(speed * SPEED_RATIO, 12)


def _box(robot, sensors):
    """The nominal robot, :data:`BOX_CORNERS` corners of the box (all when fewer; else drawn) and
    :data:`BOX_ROBOTS` robots drawn inside it (seed :data:`BOX_SEED`)."""
    keys = list(robot.parameters)
    box = parameter_box(robot)
    P = _box_robots(robot, box, BOX_ROBOTS, BOX_SEED)
    corners = P[1:len(P) - BOX_ROBOTS]
    if len(corners) > BOX_CORNERS:
        pick = np.random.default_rng(BOX_SEED).choice(len(corners), BOX_CORNERS, replace=False)
        corners = corners[np.sort(pick)]
    P = np.vstack([P[:1], corners, P[len(P) - BOX_ROBOTS:]])
    A, B = _linear_models(P)
    return A, B, [dict(zip(keys, p)) for p in P]


def _rms(a: np.ndarray) -> float:
    a = np.asarray(a, float)
    return float(np.sqrt(np.mean(a ** 2))) if a.size else math.nan


def _run(physics, ctrl, sensors, case: str, forward: float = 0.0, turn: float = 0.0, rng=None,
         seeds=None) -> list:
    """One run of step 4 with each noise seed of ``seeds`` (:data:`SEEDS`), one batch: per seed
    ``(fall time s or None, tilt rms deg after SETTLE, inf after a fall)``."""
    from ..sim.sensors import simulate_sensors
    seeds = list(SEEDS if seeds is None else seeds)
    env, dt = sensors.envelope, sensors.period
    n = calls_for(env, case, CHECK_TIME)
    periods = schedule(env, case, n)
    t = np.concatenate([[0.0], np.cumsum(periods)])
    step = (t >= COMMAND_AT).astype(float)
    v = step * forward * rng["speed_m_s"] if forward else None
    w = step * (-turn) * rng["turn_rad_s"] if turn else None      # +100 %: a right turn (yaw < 0)
    res = simulate_sensors(physics, ctrl, np.tile(X0_CHECK, (len(seeds), 1)), sensors, t_end=n * dt,
                           periods=periods, seed=seeds, v_ref=v, yaw_rate_ref=w).result
    keep = res.t >= SETTLE
    return [(None, math.degrees(_rms(res.x[i, keep, 2]))) if not res.fell[i] else (float(res.fall_time[i]), math.inf)
            for i in range(len(seeds))]


def _runs(physics, ctrl, sensors, rng) -> dict:
    out = {}
    for case in TIMING_CASES:
        out[f"rest/{case}"] = _run(physics, ctrl, sensors, case, rng=rng)
    for timing in COMMAND_TIMINGS:
        for name, fwd, turn in COMMAND_CASES:
            out[f"{name}/{timing}"] = _run(physics, ctrl, sensors, timing, fwd, turn, rng=rng)
    return out


_REFERENCE: dict = {}


def _reference_tilts(design_plant, physics, sensors, rng) -> dict:
    """nxtOSEK's balancer's tilt rms in every run of step 4 (its own algorithm), deg, per seed."""
    key = (design_plant.robot.vector().tobytes(), repr(sensors))
    if key not in _REFERENCE:
        ref = build("nxtosek", design_plant, DesignOptions(dt=sensors.period))
        _REFERENCE[key] = {k: [tilt for _, tilt in runs] for k, runs in _runs(physics, ref, sensors, rng).items()}
    return _REFERENCE[key]


def _rest(physics, ctrl, sensors) -> dict:
    """Step 3 with each noise draw of :data:`SEEDS` (one batch): the worst PWM and tilt rms."""
    from ..sim.sensors import simulate_sensors
    noisy = replace(sensors, gyro_noise=REST_NOISE)
    seeds = [s + 1 for s in SEEDS]
    res = simulate_sensors(physics, ctrl, np.tile(X0_CHECK, (len(seeds), 1)), noisy, t_end=CHECK_TIME,
                           seed=seeds)
    keep = res.result.t >= SETTLE
    fell = bool(np.any(res.result.fell))
    pwm = res.pwm[:, keep].astype(float)
    pwm_rms = max(_rms(pwm[i]) for i in range(len(seeds)))
    tilt = max(math.degrees(_rms(res.result.x[i, keep, 2])) for i in range(len(seeds))) if not fell else math.inf
    return {"pwm_rms_percent": pwm_rms if not fell else math.inf, "tilt_rms_deg": tilt,
            "pwm_saturated_fraction": float(np.mean(np.abs(pwm) >= sensors.pwm_max)) if pwm.size else 1.0,
            "fell": fell, "gyro_noise_counts": REST_NOISE, "seeds": seeds}


def certify(name: str, ctrl, design_plant: Plant, sensors, knob: dict | None = None, box=None,
            full: bool = True, runs: bool = True) -> Certificate:
    """The certificate of a designed controller ``ctrl`` (steps 2-4 of the module's rules).
    ``full``: every step even after one failed; ``runs=False``: the linear step only."""
    dt = sensors.period
    physics = Plant(design_plant.robot, "physics")
    robot = design_plant.robot
    reasons = []
    pieces = loop_pieces(design_plant, ctrl, sensors, dt)
    A0, B0 = design_plant.linearize()
    nominal = envelope_radius(pieces, A0[None], B0[None], [robot.parameters], sensors)
    if nominal["worst"] >= 1:
        reasons.append(f"spectral radius {nominal['worst']:.6f} >= 1 ({nominal['worst_case']} timing)")
    Ab, Bb, params = box if box is not None else _box(robot, sensors)
    at_nominal = float(box_radius(pieces, Ab, Bb, params, sensors, dt).max())
    box_out = {"robots": len(params), "seed": BOX_SEED, "spread": parameter_box(robot),
               "nominal_period": at_nominal, "certified": bool(at_nominal < 1), "reasons": []}
    if at_nominal >= 1:
        box_out["reasons"].append(f"spectral radius {at_nominal:.6f} >= 1 on a robot of the box at the "
                                  "nominal period")
    rng = command_range(design_plant, dt)
    rest, held = {}, {}
    if runs and (not reasons or full):
        rest = _rest(physics, ctrl, sensors)
        if not (rest["pwm_rms_percent"] <= REST_PWM_MAX):
            reasons.append(f"PWM rms at rest {rest['pwm_rms_percent']:.1f} % > {REST_PWM_MAX:g} % "
                           "(a saturated limit cycle)")
        if not (rest["tilt_rms_deg"] <= REST_TILT_MAX):
            reasons.append(f"tilt rms at rest {rest['tilt_rms_deg']:.3f} deg > {REST_TILT_MAX:g} deg")
    if runs and (not reasons or full):
        refs = _reference_tilts(design_plant, physics, sensors, rng)
        for key, runs in _runs(physics, ctrl, sensors, rng).items():
            limits = [max(HOLD_TILT_MIN, HOLD_TILT_FACTOR * r) if math.isfinite(r) else HOLD_TILT_MIN
                      for r in refs[key]]
            ratios = [tilt / lim for (_, tilt), lim in zip(runs, limits)]
            worst = int(np.argmax(ratios))
            fall, tilt = runs[worst]
            up = fall is None and ratios[worst] <= HOLD_MARGIN
            held[key] = {"up": bool(up), "fall_time_s": fall, "tilt_rms_deg": tilt, "limit_deg": limits[worst],
                         "seeds": len(runs)}
            if not up:
                reasons.append(f"{key}: " + (f"falls at {fall:.2f} s" if fall is not None
                                             else f"tilt rms {tilt:.2f} deg > {HOLD_MARGIN:g} x "
                                                  f"{limits[worst]:.2f} deg"))
    if full:
        whole = envelope_radius(pieces, Ab, Bb, params, sensors)
        box_out.update({"envelope": whole["cases"], "worst": whole["worst"], "worst_case": whole["worst_case"]})
    return Certificate(name, dict(knob or {}), not reasons, reasons,
                       {**nominal["cases"], "worst": nominal["worst"], "worst_case": nominal["worst_case"]},
                       box_out, nominal["neutral_modes"], rest, held, sensors.envelope, rng,
                       rules=_rules())


def _rules() -> dict:
    return {"rest_pwm_max_percent": REST_PWM_MAX, "rest_tilt_max_deg": REST_TILT_MAX,
            "rest_gyro_noise_counts": REST_NOISE, "hold_tilt_min_deg": HOLD_TILT_MIN,
            "hold_tilt_factor": HOLD_TILT_FACTOR, "hold_margin": HOLD_MARGIN, "seeds": list(SEEDS),
            "check_time_s": CHECK_TIME, "settle_s": SETTLE,
            "command_at_s": COMMAND_AT, "x0": list(X0_CHECK), "box_robots": 1 + BOX_CORNERS + BOX_ROBOTS,
            "speed_ratio": SPEED_RATIO,
            "speed_min": SPEED_MIN}


_TUNED: dict = {}


@dataclass(frozen=True)
class _Choice:
    """The search's result as the design cache keeps it: the knob and the candidates tried."""

    knob: dict
    candidates: int

    @classmethod
    def from_cache(cls, data: dict) -> "_Choice":
        knob = {str(k): float(v) for k, v in dict(data["knob"]).items()}
        return cls(knob, int(data["candidates"]))


def _build(name, design_plant, options, knob):
    ctrl = build(name, design_plant, replace(options, **{k: v for k, v in knob.items() if k != "speed_filter_phase"}))
    if "speed_filter_phase" in knob:
        ctrl.speed_filter_phase = knob["speed_filter_phase"]
    return ctrl


def tune(name: str, design_plant: Plant, sensors, options: DesignOptions | None = None, progress=None):
    """The law ``name`` re-tuned for the loop that runs (the module's rules): ``(controller,
    Certificate)``.  ``progress(text)`` is told each candidate.  The choice is kept in the design
    cache (:mod:`.design_cache`), so a command after the first rebuilds the chosen law and
    certifies it again (about 0.5 s) instead of searching."""
    from . import design_cache
    options = replace(options or DesignOptions(), dt=sensors.period)
    key = (name, design_plant.robot.vector().tobytes(), design_plant.model, repr(sensors), repr(options))
    if key in _TUNED:
        return _TUNED[key]
    box = _box(design_plant.robot, sensors)
    inputs = {"kind": "realloop", "law": name, "robot": design_plant.robot.vector(), "model": design_plant.model,
              "robot_voltage_limit": design_plant.robot.voltage_limit, "sensors": sensors.summary(),
              "options": {k: (v if not isinstance(v, dict) else sorted(v.items())) for k, v in asdict(options).items()},
              "rules": _rules()}
    found = design_cache.load(inputs, _Choice)
    if found is not None:
        try:
            ctrl = _build(name, design_plant, options, found.knob)
            cert = certify(name, ctrl, design_plant, sensors, found.knob, box, full=True)
            cert.candidates = found.candidates
            _TUNED[key] = (ctrl, cert)
            return ctrl, cert
        except InputError:
            pass
    ctrl, cert = _search(name, design_plant, sensors, options, box, progress, _search_box(box))
    design_cache.store(inputs, _Choice(cert.knob, cert.candidates))
    _TUNED[key] = (ctrl, cert)
    while len(_TUNED) > 64:
        _TUNED.pop(next(iter(_TUNED)))
    return ctrl, cert


def _search_box(box):
    """The search's part of the box: the nominal robot, the first :data:`SEARCH_ROBOTS` corners and
    as many inner robots (the whole box certifies the candidate chosen)."""
    A, B, params = box
    half = SEARCH_ROBOTS
    pick = np.r_[0, 1:1 + half, 1 + BOX_CORNERS:1 + BOX_CORNERS + half]
    pick = pick[pick < len(params)]
    return A[pick], B[pick], [params[i] for i in pick]


def _search(name, design_plant, sensors, options, box, progress, search_box=None):
    search_box = box if search_box is None else search_box
    own = options.surface == "robust" or name not in ("smc", "smc-linear", "ismc", "sta")
    best, count, last_error, refused, fallback = None, 0, None, None, None
    for knob in (_candidates(name) if own else iter([{}])):
        if refused is not None and knob.get("speed") == refused:
            continue                    # the law's rule refused this speed: its other knobs too
        count += 1
        if progress:
            progress(f"{name}: " + (", ".join(f"{k} {v:.3g}" for k, v in knob.items()) or "its own gains"))
        try:
            ctrl = _build(name, design_plant, options, knob)
        except InputError as err:       # the law's own rule refuses this knob (e.g. the surface's voltage)
            last_error, refused = str(err), knob.get("speed")
            continue
        linear = certify(name, ctrl, design_plant, sensors, knob, search_box, full=False, runs=False)
        if linear.reasons or (fallback is not None and not linear.box["certified"]):
            score = (True, linear.spectral_radius["worst"], len(linear.reasons))
            if best is None or score < best[3]:
                best = (ctrl, linear, knob, score)
            continue                    # runs only where they can change the choice
        cert = certify(name, ctrl, design_plant, sensors, knob, search_box, full=False)
        score = (not cert.certified, cert.spectral_radius["worst"], len(cert.reasons))
        if best is None or score < best[3]:
            best = (ctrl, cert, knob, score)
        if cert.certified and cert.box["certified"]:
            fallback = None
            best = (ctrl, cert, knob, score)
            break
        if cert.certified and fallback is None:
            fallback = (ctrl, cert, knob, score)
    if best is None:
        raise InputError(f"{name}: no candidate could be designed for this robot ({last_error})")
    if fallback is not None:            # certified for the robot, none of the candidates holds the box too
        best = fallback
    ctrl, _, knob, _ = best
    cert = certify(name, ctrl, design_plant, sensors, knob, box, full=True)
    cert.candidates = count
    return ctrl, cert
