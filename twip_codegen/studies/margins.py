"""Disturbance margins: the largest disturbance of each kind a closed loop holds, by bisection.

A run starts from rest (or from the initial state being measured) on the nonlinear ``physics``
plant, the controller designed on ``physics-linear`` for the run's rate and voltage limit, and
"holds" if ``|theta_p|`` stays below pi/2 (the state finite) for ``MARGIN_SETTINGS["t_end"]`` s.
The six margins (JSON keys, units):

- ``step_offset_V``: a matched offset added to both motor voltages (after the controller and its
  saturation) from ``start`` s on;
- ``pulse_50ms_V``, ``pulse_100ms_V``: the same offset for 50 ms and 100 ms only;
- ``push_N``: a horizontal force on the chassis for ``push_duration`` s from ``start``;
- ``tilt0_rad``: the initial pitch ``theta_p(0)`` (the rest at zero);
- ``speed0_mps``: the initial speed ``Xr_dot(0)``.

The disturbances act forward (``sign = 1``) or backward (``sign = -1``); the values are magnitudes.
The planar model without friction is symmetric under ``x -> -x, u -> -u``, so the two agree there;
at the sensor level they differ (the gyro rounds, the encoders floor), and the report's sensor
level gives both.

Search (one threshold assumed: every value below it holds, every value above falls).  Round 1
runs ``candidates`` values on a geometric grid ``h0 4^(i-3)``, ``i = 0 .. candidates-1`` (``h0``
per margin: the voltage limit, 1 N, 0.5 rad, 1 m/s), clipped to the margin's cap; while every
candidate holds the grid moves up by ``4^candidates`` until the cap.  Each later round runs
``candidates`` equally spaced values inside the bracket ``[largest held, smallest fallen]``,
shrinking it ``candidates + 1`` times.  The search stops when the bracket's width is at most
``tolerance`` (1 %) of its upper end, or below ``1e-6 h0`` (a margin of about 0, e.g. no control).
Each round is one batched simulation (the compiled loop's threads).  The margin reported is the
bracket's lower end, a value that was run and held; the bracket is reported with it.

At the sensor level (``sensors``, a :class:`~twip_codegen.sim.sensors.SensorModel`): the same six
margins with the closed loop of :func:`twip_codegen.sim.sensors.simulate_sensors` (gyro counts,
encoders, battery, the estimator, the law, whole per cent PWM), at the sensors' period.  The
offsets add to the volts the PWM gives; the balancer starts with the run, so for ``tilt0_rad``
and ``speed0_mps`` it does not know the initial state (its estimate starts at rest, upright, as
nxtOSEK's does).  Every candidate of a search sees one draw of the gyro's noise and drift
(``seed``), so the candidates differ only in the disturbance.
"""

from __future__ import annotations

import math
import sys

import numpy as np

from ..control import DesignOptions, build
from ..core.defaults import DEFAULT_DT, DEFAULT_SURFACE, DEFAULT_X0, MARGIN_SETTINGS, PLANT_DT
from ..core.errors import InputError, InternalError
from ..model.plant import Plant
from ..model.robot import Robot, load_robot
from ..sim.simulate import integration_substeps, simulate

__all__ = ["MARGINS", "margins", "margins_of", "held", "UNITS"]

MARGINS = ("step_offset_V", "pulse_50ms_V", "pulse_100ms_V", "push_N", "tilt0_rad", "speed0_mps")
UNITS = {"step_offset_V": "V", "pulse_50ms_V": "V", "pulse_100ms_V": "V", "push_N": "N",
         "tilt0_rad": "rad", "speed0_mps": "m/s"}
ABSOLUTE_FLOOR = 1e-6     # of h0: below it a margin is 0 for this search


def _start_and_cap(key: str, u_max: float) -> tuple[float, float]:
    """``(h0, cap)`` of a margin: the first grid's centre and the largest value tried."""
    if key.endswith("_V"):
        return u_max, 1000.0 * u_max
    return {"push_N": (1.0, 1e4), "tilt0_rad": (0.5, math.pi / 2), "speed0_mps": (1.0, 100.0)}[key]


def _inputs(key: str, values: np.ndarray, t: np.ndarray, settings: dict, state=None):
    """``(x0 (N, 6), disturbance (N, n, 3) or None, input offset (N, n, 2) or None)`` for a batch;
    every run starts from ``state`` (default: rest, zeros), the initial tilt and speed added to it."""
    n_traj, tk = len(values), t[:-1]
    x0 = np.tile(np.zeros(6) if state is None else np.asarray(state, float), (n_traj, 1))
    start = settings["start"]
    if key == "tilt0_rad":
        x0[:, 2] += values
        return x0, None, None
    if key == "speed0_mps":
        x0[:, 1] += values
        return x0, None, None
    if key == "push_N":
        on = (tk >= start) & (tk < start + settings["push_duration"])
        d = np.zeros((n_traj, len(tk), 3))
        d[:, on, 2] = values[:, None]
        return x0, d, None
    duration = {"step_offset_V": math.inf, "pulse_50ms_V": settings["pulses"][0],
                "pulse_100ms_V": settings["pulses"][1]}[key]
    on = (tk >= start - 1e-12) & (tk < start + duration - 1e-12)
    offset = np.zeros((n_traj, len(tk), 2))
    offset[:, on, :] = values[:, None, None]
    return x0, None, offset


def held(plant: Plant, controller, key: str, values, dt: float = DEFAULT_DT,
         settings: dict | None = None, sensors=None, seed: int = 0, state=None) -> np.ndarray:
    """Whether each of ``values`` (of margin ``key``, its unit) is held: one batched simulation
    (at the sensor level with ``sensors``, one draw of their noise by ``seed``).

    Returns
    -------
    ndarray of bool (N,)
        True where the robot stays up (and the state finite) for ``settings["t_end"]`` s; every
        run from ``state`` (default: rest).
    """
    settings = {**MARGIN_SETTINGS, **(settings or {})}
    values = np.atleast_1d(np.asarray(values, float))
    n = int(round(settings["t_end"] / dt))
    t = np.arange(n + 1) * dt
    x0, dist, offset = _inputs(key, values, t, settings, state)
    substeps = integration_substeps(plant, dt, PLANT_DT)      # the rule of every closed loop
    if sensors is not None:
        from ..sim.sensors import simulate_sensors
        res = simulate_sensors(plant, controller, x0, sensors, t_end=n * dt, dt=dt, substeps=substeps,
                               disturbance=dist, input_offset=offset, seed=seed, same_noise=True).result
    else:
        res = simulate(plant, controller, x0, t_end=n * dt, dt=dt, substeps=substeps, disturbance=dist,
                       input_offset=offset)
    finite = np.all(np.isfinite(res.x[:, -1, :]), axis=1)
    return ~np.asarray(res.fell) & finite


def _bisection(key, u_max, settings, progress=False):
    """The search of one margin (see the module) as a generator: it yields each round's
    candidates, is sent whether each held (bool array), and returns ``{"value", "bracket",
    "runs", "rounds", "capped"}``."""
    h0, cap = _start_and_cap(key, u_max)
    c, tol = int(settings["candidates"]), float(settings["tolerance"])
    lo, hi, runs, rounds = 0.0, None, 0, 0
    grid = h0 * 4.0 ** (np.arange(c) - 3)
    while True:
        if hi is None:
            cand = np.unique(np.minimum(grid, cap))
        else:
            cand = lo + (hi - lo) * np.arange(1, c + 1) / (c + 1)
        ok = yield cand
        runs, rounds = runs + len(cand), rounds + 1
        fallen = cand[~ok]
        if len(fallen):
            hi = float(fallen.min())
            below = cand[ok & (cand < hi)]
            lo = max(lo, float(below.max())) if len(below) else lo
        else:
            lo = float(cand.max())
            if hi is None:
                if lo >= cap:
                    break
                grid = lo * 4.0 ** (np.arange(c) + 1)
        if progress:
            print(f"\r  {key}: [{lo:.4g}, {hi if hi is not None else math.inf:.4g}] after {rounds} rounds",
                  end="", file=sys.stderr, flush=True)
        if hi is not None and (hi - lo <= tol * hi or hi <= ABSOLUTE_FLOOR * h0):
            break
    if progress:
        print(file=sys.stderr)
    return {"value": lo, "bracket": [lo, hi], "runs": runs, "rounds": rounds, "capped": hi is None}


def _search(plant, controller, key, u_max, dt, settings, progress, sensors=None, seed=0, sign=1, state=None):
    search = _bisection(key, u_max, settings, progress)
    cand = next(search)
    while True:
        try:
            cand = search.send(held(plant, controller, key, sign * cand, dt, settings, sensors, seed, state))
        except StopIteration as done:
            return done.value


def _zeros_checked(plant: Plant, controller, name: str, found: dict, dt: float) -> None:
    """Every margin 0 is an answer only if the closed loop does not balance: it falls from the
    paper's x0 in :func:`simulate` (its own substeps).  Otherwise the search integrated
    differently from the simulation (issue 34: 0.0 everywhere, exit 0), a bug."""
    if len(found) < 2 or any(value > 0 for value in found.values()):
        return
    n = int(round(MARGIN_SETTINGS["t_end"] / dt))
    res = simulate(plant, controller, np.asarray(DEFAULT_X0, float), t_end=n * dt, dt=dt)
    if not bool(np.asarray(res.fell).any()):
        raise InternalError(f"every margin of {name} is 0, yet its closed loop stays up from x0 = "
                            f"{list(DEFAULT_X0)} in the simulation; the search's runs disagree with "
                            "it (a bug: please report it with the robot file)")


def _header(robot: Robot, controller: str, ctrl, surface: str, dt: float, settings: dict) -> dict:
    return {"robot": robot.name, "controller": controller, "name": getattr(ctrl, "name", controller),
            "surface": surface, "rate_hz": 1.0 / dt, "voltage_limit": ctrl.law().u_max,
            "settings": {k: list(v) if isinstance(v, tuple) else v for k, v in settings.items()},
            "units": dict(UNITS), "margins": {}, "brackets": {}, "runs": 0, "sign": 1, "x0": [0.0] * 6}


def _surface(ctrl, surface: str):
    """The ``--surface`` a law runs on: ``surface`` for the sliding-mode laws, None for the others."""
    return surface if ctrl.law().kind in ("smc", "ismc", "sta") else None


def _limit(ctrl, robot: Robot) -> float:
    limit = ctrl.law().u_max
    return limit if math.isfinite(limit) else robot.voltage_limit


def margins_of(robot: Robot, ctrls: dict, dt: float = DEFAULT_DT, keys=MARGINS,
               settings: dict | None = None, surface: str = DEFAULT_SURFACE, sign: int = 1) -> dict:
    """:func:`margins` of several designed controllers (name -> Controller) on one robot, the
    same results: the searches of one margin run in lockstep, each round one batched simulation
    of every controller's candidates (a trajectory's result does not depend on its batch).
    ``sign``: as :func:`margins` (-1: every disturbance the other way; magnitudes)."""
    if sign not in (1, -1):
        raise InputError(f"sign = {sign!r} must be 1 or -1 (the direction of every disturbance)")
    settings = {**MARGIN_SETTINGS, **(settings or {})}
    plant = Plant(robot, "physics")
    out = {name: {**_header(robot, name, ctrl, _surface(ctrl, surface), dt, settings), "sign": int(sign)}
           for name, ctrl in ctrls.items()}
    n = int(round(settings["t_end"] / dt))
    t = np.arange(n + 1) * dt
    substeps = integration_substeps(plant, dt, PLANT_DT)
    for key in keys:
        searches = {name: _bisection(key, _limit(ctrl, robot), settings) for name, ctrl in ctrls.items()}
        cands = {name: next(search) for name, search in searches.items()}
        while cands:
            names = list(cands)
            values = np.concatenate([cands[name] for name in names])
            x0, dist, offset = _inputs(key, sign * values, t, settings)
            laws = [ctrls[name] for name in names for _ in cands[name]]
            res = simulate(plant, laws, x0, t_end=n * dt, dt=dt, substeps=substeps, disturbance=dist,
                           input_offset=offset)
            ok = ~np.asarray(res.fell) & np.all(np.isfinite(res.x[:, -1, :]), axis=1)
            start = 0
            for name in names:
                part = ok[start:start + len(cands[name])]
                start += len(cands[name])
                try:
                    cands[name] = searches[name].send(part)
                except StopIteration as done:
                    del cands[name]
                    out[name]["margins"][key] = done.value["value"]
                    out[name]["brackets"][key] = done.value["bracket"]
                    out[name]["runs"] += done.value["runs"]
    if set(keys) == set(MARGINS):
        for name, ctrl in ctrls.items():
            _zeros_checked(plant, ctrl, name, out[name]["margins"], dt)
    return out


def margins(robot: Robot | str, controller: str, surface: str = DEFAULT_SURFACE, dt: float | None = DEFAULT_DT,
            u_max: float | None = None, keys=MARGINS, progress: bool = False, settings: dict | None = None,
            ctrl=None, sensors=None, seed: int = 0, sign: int = 1, x0=None) -> dict:
    """The six disturbance margins of a registered controller (see the module).

    Parameters
    ----------
    robot : Robot or str
        Preset name, TOML file or Robot.
    controller : str
        Registered CLI name (``twip simulate --controller``).
    surface : str
        ``--surface`` of the sliding-mode laws.
    dt : float or None
        Control period, s (None: the sensors' period, or ``DEFAULT_DT`` without sensors).
    u_max : float, optional
        Voltage limit the law is designed for and limited to, V (default: the robot's).
    ctrl : Controller, optional
        A controller already designed (then ``controller`` only names it).
    sensors : SensorModel, optional
        The margins at the sensor level (see the module); None: the full state.
    seed : int
        Seed of the sensors' noise and drift (with ``sensors``).
    sign : int
        ``1`` (the disturbances as the module states them) or ``-1``: each disturbance the other way
        (a negative offset, a push backwards, a tilt and a speed backwards).  The values found are
        magnitudes either way.  At the sensor level the two differ (the gyro rounds, the encoders
        floor, the estimator starts at rest), and with friction and commands also at full state.
    x0 : sequence of 6 float, optional
        The state every run starts from (SI, ``[Xr, Xr_dot, theta_p, theta_p_dot, delta,
        delta_dot]``; the initial tilt and speed of ``tilt0_rad``, ``speed0_mps`` added to it).
        None: from rest, where the planar model is symmetric and both directions agree; from a
        moving or tilted state they differ (``twip simulate``'s default x0 moves forward).

    Returns
    -------
    dict
        ``margins`` (key -> value in its unit), ``brackets`` (key -> [held, fell]; fell None when
        every value up to the cap held), ``units``, ``settings``, ``runs``, ``x0`` (the start
        state; zeros: from rest); with ``sensors`` also ``sensors`` (the model's summary) and ``seed``.
    """
    robot = robot if isinstance(robot, Robot) else load_robot(robot)
    if sensors is not None:
        if dt is None:
            dt = sensors.period
        elif abs(dt - sensors.period) > 1e-9 * sensors.period:
            raise InputError(f"--rate {1 / dt:g} Hz differs from the sensors' rate {1 / sensors.period:g} Hz "
                             f"(period {sensors.period:g} s); leave out --rate or set period in [sensors]")
    dt = DEFAULT_DT if dt is None else dt
    settings = {**MARGIN_SETTINGS, **(settings or {})}
    unknown = sorted(set(keys) - set(MARGINS))
    if unknown:
        raise InputError(f"unknown margin {unknown[0]!r}; the margins are {', '.join(MARGINS)}")
    design = Plant(robot, "physics-linear")
    if ctrl is None:
        ctrl = build(controller, design, DesignOptions(surface=surface, dt=dt, u_max=u_max))
    limit = _limit(ctrl, robot)
    plant = Plant(robot, "physics")
    out = _header(robot, controller, ctrl, _surface(ctrl, surface), dt, settings)
    if sign not in (1, -1):
        raise InputError(f"sign = {sign!r} must be 1 or -1 (the direction of every disturbance)")
    if sensors is not None:
        out.update(sensors=sensors.summary(), seed=int(seed))
    out["sign"] = int(sign)
    state = None if x0 is None else np.asarray(x0, float)
    if state is not None and (state.shape != (6,) or not np.all(np.isfinite(state))):
        raise InputError(f"x0 = {list(np.ravel(state))} must be 6 finite numbers (SI units, the state order)")
    out["x0"] = [0.0] * 6 if state is None else [float(v) for v in state]
    for key in keys:
        found = _search(plant, ctrl, key, limit, dt, settings, progress, sensors, seed, sign, state)
        out["margins"][key] = found["value"]
        out["brackets"][key] = found["bracket"]
        out["runs"] += found["runs"]
    if sensors is None:
        _zeros_checked(plant, ctrl, controller, out["margins"], dt)
    return out


def margins_text(data: dict) -> str:
    """The margins as lines for the terminal."""
    s = data["settings"]
    lines = [f"disturbance margins of {data['name']} on robot {data['robot']} ({data['rate_hz']:g} Hz, "
             f"{data['voltage_limit']:g} V): held = up for {s['t_end']:g} s, disturbances from "
             f"{s['start']:g} s; bisection to {s['tolerance']:.0%} ({data['runs']} runs)"
             + (f"; at the sensor level, sensors {data['sensors']['name']} (seed {data['seed']})"
                if "sensors" in data else "")]
    x0 = data.get("x0") or [0.0] * 6
    lines.append("  every run starts " + ("from rest (x = 0; tilt0 and speed0 are the initial state itself); from "
                                          "rest the planar model is symmetric, so forward and backward agree; a run "
                                          "from another state (twip simulate's default x0) can fall at less: "
                                          "--x0 measures from it" if not any(x0) else
                                          f"from x0 = [{', '.join(f'{v:g}' for v in x0)}] (SI; tilt0 and speed0 "
                                          "added to it)"))
    both = "margins_forward" in data
    if both:
        lines.append("  each margin the smaller of both directions (forward / backward: a positive or negative "
                     "offset, a push forward or backward, tilt and speed forward or backward)")
    for key, value in data["margins"].items():
        lo, hi = data["brackets"][key]
        lines.append(f"  {key:15s} {value:10.4g} {UNITS[key]:4s} (held {lo:.4g}, "
                     + (f"falls at {hi:.4g}" if hi is not None else "held up to the search's cap")
                     + (f"; forward {data['margins_forward'][key]:.4g}, backward {data['margins_backward'][key]:.4g})"
                        if both else ")"))
    return "\n".join(lines)
