"""Robust sliding-mode design for sampled control: a computation with stated rules.

The law is the compiled one, eqs. (15)-(23) with saturation::

    sigma = C x,   u = sat(-K x - M k sigma / (|sigma| + phi))

with ``k`` the reaching gain (the paper's rho) and ``phi`` the boundary layer (the paper's delta).
State order ``[Xr, Xr_dot, theta_p, theta_p_dot, delta, delta_dot]``, input ``[V_L, V_R]`` (V).
The design, for a parameter box around the nominal robot, a controller rate and a voltage limit:

1. **Equivalent control.**  Sampled (default): from the zero-order-hold model ``(Phi, Gamma)`` of the
   design model at ``dt = 1 / rate``, ``K = (C Gamma)^-1 C (Phi - I)``, ``M = dt (C Gamma)^-1``, so
   that on the nominal model ``sigma[k+1] = sigma[k] - dt k sigma/(|sigma| + phi)`` exactly.
   Continuous (``sampled=False``): the paper's (19), ``K = (CB)^-1 C A``, ``M = (CB)^-1``.
2. **Surface.**  Placed in regular form (:func:`~twip_codegen.control.surface.place_surface`): with the
   sampled equivalent control on the sampled model, so that the sampled sliding poles are
   ``exp(p dt)`` exactly; with the continuous one on ``(A, B)``.  Poles are given, or searched over
   the family ``p = w (-1, -0.8 +- 0.6j)`` (damping 0.8), yaw pole ``-w``, ``w`` on a geometric grid
   from :data:`W_MAX` down to :data:`W_MIN` (ratio :data:`W_RATIO`): the fastest surface that passes
   every check below is chosen.
3. **Uncertainty, computed over the box** (every corner, up to :data:`MAX_CORNERS`, and
   ``samples`` random robots, from the compiled plants): the input-gain ratio
   ``G = C Gamma_true (C Gamma_nom)^-1`` (diagonal: both motors share parameters) and the matched
   mismatch ``Delta = C f_true(x, -K x)`` along the nominal closed loop's response from ``x0``
   (every robot's compiled linear model; the worst :data:`NONLINEAR_CHECKS` also through the
   compiled nonlinear dynamics), so that ``sigma_dot = Delta - G k sigma / (|sigma| + phi)``.
   The surface is refused if ``G`` comes within :data:`GAIN_FLOOR` of changing sign.
4. **Reaching gain** ``k = margin * max over robots and time of |Delta_i| / G_ii``: every robot of
   the box reaches the band ``|sigma| <= phi / (margin - 1)``.
5. **Boundary layer from the rate rule.**  Inside the layer ``sigma[k+1] = (1 - dt G k / phi) sigma[k]``,
   stable only if ``dt G_max k / phi < 2``; the design takes ``dt G_max k / phi = RATE_RATIO`` (1: no
   sign alternation for any robot of the box, a factor 2 below the limit).
6. **Voltage.**  ``max |u|`` of the unsaturated closed loop from ``x0`` on the nominal robot and on
   the box's worst robots (largest ``|Delta|/G``, smallest and largest ``G``) must stay within the
   voltage limit times :data:`VOLTAGE_HEADROOM`.

Steps 3-6 are iterated (the response depends on ``k`` and ``phi``) until ``k`` meets its own bound.
A box or a limit for which no surface of the family passes is refused with the reason.

The box and its robots (steps 3-4: corners, random robots, their compiled models, the mismatch)
are computed in :mod:`twip_codegen.control.design_box`, the zero-order hold and the sampled
equivalent control in :mod:`twip_codegen.control.discrete`; their names are kept importable from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..core import checks
from ..core.defaults import DEFAULT_RATE, DEFAULT_SPREAD, DEFAULT_X0
from ..core.errors import InputError
from ..model.plant import Plant
from ..model.robot import Robot
from ..model.stability import rk4_substeps
from ..sim.simulate import simulate
from .design_box import (
    FIXED,
    MAX_CORNERS,
    _box_robots,
    _linear_models,
    _mismatch_ratio,
    parameter_box,
    response_points,
)
from .design_box import NONLINEAR_CHECKS as NONLINEAR_CHECKS
from .discrete import sampled_gains, sliding_poles_sampled, zoh
from .law import ControlLaw
from .surface import place_surface

__all__ = ["RobustDesign", "design_robust", "check_design", "parameter_box", "zoh", "sampled_gains",
           "CHECK_ROBOTS", "CHECK_SEED", "CHECK_TILT", "CHECK_SPEED",
           "POLE_FAMILY", "W_MAX", "W_MIN", "W_RATIO", "MARGIN", "RATE_RATIO", "GAIN_FLOOR",
           "VOLTAGE_HEADROOM", "MAX_CORNERS", "FIXED"]

# Shape of the searched sliding poles (scaled by w, 1/s): a real pole and a pair of damping 0.8.
POLE_FAMILY = (-1.0, -0.8 + 0.6j, -0.8 - 0.6j)
W_MAX, W_MIN, W_RATIO = 12.0, 0.5, 0.9
MARGIN = 1.5              # reaching gain over the mismatch bound
RATE_RATIO = 1.0          # dt * G_max * k / phi (stability limit 2)
GAIN_FLOOR = 0.2          # smallest admissible G over the box (G = 1 on the nominal robot)
VOLTAGE_HEADROOM = 0.9    # fraction of the voltage limit the nominal and worst responses may use
HORIZON = 5.0             # s of nominal response along which Delta is evaluated
ITERATIONS = 40
# The certificate's check (check_design): fresh robots of the box, from a seed the design never
# uses, and a stated set of initial states.
CHECK_ROBOTS = 200
CHECK_SEED = 2 ** 32 + 7
CHECK_TILT = 0.1          # rad: theta_p(0) = +-CHECK_TILT from rest
CHECK_SPEED = 0.2         # m/s: Xr_dot(0) = +-CHECK_SPEED from rest


@dataclass
class RobustDesign:
    """What the design chose and why (all SI; sigma-units are those of ``C x``).

    Attributes
    ----------
    C, K, M : arrays (2, 6), (2, 6), (2, 2)
        Surface and equivalent-control gains of the law.
    reaching_gain, boundary_layer, voltage_limit : float
    poles : array (3,) complex
        Requested sliding poles of the forward/pitch surface, 1/s; ``yaw_pole`` the yaw surface's.
    sampled_poles : array (4,) complex
        Eigenvalues of the nominal sampled closed loop on ``sigma = 0`` (z-plane), and
        ``sampled_poles_s = log(z) / dt`` (1/s).
    gain_range : (float, float)
        Smallest and largest ``G_ii`` over the box.
    mismatch_bound : float
        ``max |Delta_i| / G_ii`` over the box and the response, sigma-units/s.
    voltage_needed : float
        V, see step 6.
    """

    C: np.ndarray
    K: np.ndarray
    M: np.ndarray
    reaching_gain: float
    boundary_layer: float
    voltage_limit: float
    poles: np.ndarray
    yaw_pole: float
    sampled_poles: np.ndarray
    sampled_poles_s: np.ndarray
    gain_range: tuple
    mismatch_bound: float
    voltage_needed: float
    rate: float
    sampled: bool
    margin: float
    box: dict
    robots: int
    searched: list = field(default_factory=list)

    def summary(self) -> dict:
        """The design report as plain JSON-ready values."""
        def cpx(z):
            return [[float(v.real), float(v.imag)] for v in np.asarray(z, complex)]
        return {
            "equivalent_control": "sampled (ZOH)" if self.sampled else "continuous (19) through a ZOH",
            "rate_hz": self.rate, "poles": cpx(self.poles), "yaw_pole": self.yaw_pole,
            "sampled_sliding_poles_z": cpx(self.sampled_poles),
            "sampled_sliding_poles_s": cpx(self.sampled_poles_s),
            "reaching_gain": self.reaching_gain, "boundary_layer": self.boundary_layer,
            "gain_range": list(self.gain_range), "mismatch_bound": self.mismatch_bound,
            "margin": self.margin, "rate_ratio": RATE_RATIO,
            "rate_rule": self.rate_rule(),
            "voltage_needed": self.voltage_needed, "voltage_limit": self.voltage_limit,
            "box": self.box, "robots_evaluated": self.robots, "searched": self.searched,
            "C": self.C.tolist(), "K": self.K.tolist(), "M": self.M.tolist()}

    def rate_rule(self) -> float:
        """``dt G_max k / phi`` (must be < 2)."""
        return self.gain_range[1] * self.reaching_gain / (self.rate * self.boundary_layer)


def _surface(A, B, poles, yaw_pole, dt, sampled) -> np.ndarray:
    """Surface C (2, 6): row 1 forward/pitch (common-mode input), row 2 yaw (differential input),
    each scaled so that its last rate coefficient (theta_p_dot, delta_dot) is 1."""
    C = np.zeros((2, 6))
    if sampled:
        Phi, G = zoh(A, B, dt)
        fwd = place_surface(Phi[:4, :4], G[:4, 0] + G[:4, 1], np.exp(np.asarray(poles) * dt),
                            "forward/pitch subsystem")
        yaw = place_surface(Phi[4:, 4:], G[4:, 1] - G[4:, 0], [math.exp(yaw_pole * dt)], "yaw subsystem")
    else:
        fwd = place_surface(A[:4, :4], B[:4, 0] + B[:4, 1], poles, "forward/pitch subsystem")
        yaw = place_surface(A[4:, 4:], B[4:, 1] - B[4:, 0], [yaw_pole], "yaw subsystem")
    C[0, :4] = fwd / fwd[3]
    C[1, 4:] = yaw / yaw[1]
    return C


def _gains(C, A, B, dt, sampled):
    if sampled:
        return sampled_gains(C, *zoh(A, B, dt), dt)
    CB = C @ B
    return np.linalg.solve(CB, C @ A), np.linalg.inv(CB)


class _Refused(Exception):
    """A surface fails a check: ``kind`` names the check, the message says by how much."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


def _evaluate(robot, A, B, Ab, Bb, Gb, params, poles, yaw_pole, dt, sampled, x0, margin, limit, horizon):
    """Design one surface; raises _Refused with the reason when a check fails."""
    C = _surface(A, B, poles, yaw_pole, dt, sampled)
    K, M = _gains(C, A, B, dt, sampled)
    # Input-gain ratio over the box (step 3).
    Gn = zoh(A, B, dt)[1] if sampled else B
    ratio = np.einsum("ij,rjk->rik", C, Gb) @ np.linalg.inv(C @ Gn)
    gains = np.stack([ratio[:, 0, 0], ratio[:, 1, 1]], axis=1)        # (R, 2)
    lo, hi = float(gains.min()), float(gains.max())
    if lo < GAIN_FLOOR:
        raise _Refused("input gain", f"the input gain C B_true (C B_nom)^-1 falls to {lo:.3g} (< {GAIN_FLOOR}) in the "
                       f"box: the reaching law would push {'the wrong way' if lo <= 0 else 'too weakly'}")
    nominal = Plant(robot, "physics")
    n_steps = int(round(horizon / dt))
    points = response_points(dt, n_steps)
    substeps = max(math.ceil(dt / 1e-3 - 1e-9), rk4_substeps(nominal, dt))    # <= 1 ms, stable
    # k and the response depend on each other: k <- margin * bound(k) (2 % over, so that a fixed
    # point is passed in finitely many steps) until k meets the bound of its own response.
    k = 1.0
    for _ in range(ITERATIONS):
        phi = dt * hi * k / RATE_RATIO
        law = ControlLaw("smc", {"C": C, "K": K, "M": M, "reaching_gain": k, "boundary_layer": phi}, math.inf)
        res = simulate(nominal, law, np.asarray(x0, float), t_end=n_steps * dt, dt=dt, substeps=substeps)
        if res.fell:
            raise _Refused("nominal falls", f"the nominal closed loop falls at {res.fall_time:.3g} s from x0")
        ratio = _mismatch_ratio(C, K, Ab, Bb, params, res.x[points], gains)
        bound = float(ratio.max())
        if k >= margin * bound:
            break
        k = max(1.02 * margin * bound, 1e-6)
    else:
        raise _Refused("iterations", f"the reaching gain did not meet its own bound in {ITERATIONS} iterations "
                       f"(last {k:.4g}, bound {bound:.4g})")
    # Voltage needed (step 6): nominal response and the worst robots of the box, unsaturated.
    worst = sorted({int(np.argmax(ratio)), int(np.argmin(gains.min(axis=1))),
                    int(np.argmax(gains.max(axis=1)))})
    keys = list(robot.parameters)
    plants = [Plant(Robot(f"{robot.name}-worst{j}", dict(zip(keys, params[j].tolist())),
                          robot.voltage_limit), "physics") for j in worst]
    law = ControlLaw("smc", {"C": C, "K": K, "M": M, "reaching_gain": k, "boundary_layer": phi}, math.inf)
    batch = simulate(plants, law, np.tile(np.asarray(x0, float), (len(plants), 1)),
                     t_end=n_steps * dt, dt=dt, substeps=max(substeps, rk4_substeps(plants, dt)))
    if np.any(batch.fell):
        raise _Refused("worst robot falls", "a worst-case robot of the box falls even without a voltage limit")
    needed = float(max(np.abs(res.u).max(), np.nanmax(np.abs(batch.u))))
    if needed > VOLTAGE_HEADROOM * limit:
        raise _Refused("voltage", f"needs {needed:.3g} V, more than {VOLTAGE_HEADROOM:g} x the {limit:g} V limit")
    return dict(C=C, K=K, M=M, reaching_gain=k, boundary_layer=phi, gain_range=(lo, hi),
                mismatch_bound=bound, voltage_needed=needed)


def design_robust(plant: Plant, spread: float = DEFAULT_SPREAD, distributions: dict | None = None,
                  rate: float = DEFAULT_RATE, voltage_limit: float | None = None, poles=None,
                  yaw_pole: float | None = None, x0=DEFAULT_X0, sampled: bool = True,
                  margin: float = MARGIN, samples: int = 200, seed: int = 0,
                  horizon: float = HORIZON) -> RobustDesign:
    """The robust design (see the module's rules); raises :class:`InputError` when none exists.

    Parameters
    ----------
    plant : Plant
        Its robot is the nominal robot; the design model is its linearisation (``physics``
        models) or the plant's own linear model.
    spread, distributions
        The parameter box, see :func:`parameter_box`.
    rate : float
        Controller rate, Hz.
    voltage_limit : float, optional
        V; defaults to the robot's.
    poles, yaw_pole : optional
        Three sliding poles (1/s) and the yaw pole; searched over the family when not given.
    x0 : sequence of 6 floats
        Initial state of the nominal response (SI units).
    sampled : bool
        Sampled equivalent control (True) or the continuous one (19).
    margin : float
        Reaching gain over the mismatch bound (> 1).
    samples, seed
        Random robots besides the corners.
    """
    key = (plant.robot.vector().tobytes(), plant.model, plant.robot.voltage_limit, spread,
           repr(sorted((distributions or {}).items())), rate, voltage_limit,
           None if poles is None else tuple(np.asarray(poles, complex).tolist()), yaw_pole,
           tuple(checks.array(x0, "x0", "SI units").reshape(-1).tolist()), sampled, margin, samples, seed, horizon)
    if key not in _CACHE:
        from . import design_cache
        fields = ("robot", "model", "robot_voltage_limit", "spread", "distributions", "rate", "voltage_limit",
                  "poles", "yaw_pole", "x0", "sampled", "margin", "samples", "seed", "horizon")
        inputs = dict(zip(fields, key))
        found = design_cache.load(inputs, RobustDesign)        # on disk: see design_cache
        if found is None:
            found = _design(plant, spread, distributions, rate, voltage_limit, poles, yaw_pole, x0,
                            sampled, margin, samples, seed, horizon)
            design_cache.store(inputs, found)
        _CACHE[key] = found
        while len(_CACHE) > 32:
            _CACHE.pop(next(iter(_CACHE)))
    return replace(_CACHE[key])


_CACHE: dict = {}   # the design is deterministic: one computation per distinct input in a process


def _design(plant, spread, distributions, rate, voltage_limit, poles, yaw_pole, x0, sampled, margin,
            samples, seed, horizon) -> RobustDesign:
    robot = plant.robot
    rate = checks.positive(rate, "rate", "Hz")          # numpy numbers pass, booleans and text do not
    limit = checks.voltage_limit(robot.voltage_limit if voltage_limit is None else voltage_limit,
                                 "voltage_limit")
    if not (checks.is_real(margin) and math.isfinite(margin) and margin > 1):
        raise InputError(f"margin = {margin!r} must be > 1 (reaching gain over the mismatch bound)")
    samples = checks.whole(samples, "samples", 0, 10**6)
    seed = checks.whole(seed, "seed", 0, 2**63 - 1)
    horizon = checks.positive(horizon, "horizon", "s")
    x0 = checks.array(x0, "x0", "SI units")
    if x0.shape != (6,) or not np.all(np.isfinite(x0)):
        raise InputError(f"x0 must be 6 finite numbers, got {x0.tolist()}")
    dt = 1.0 / rate
    box = parameter_box(robot, spread, distributions)
    params = _box_robots(robot, box, samples, seed)
    A, B = plant.linearize()
    Ab, Bb = _linear_models(params)
    Gb = zoh(Ab, Bb, dt)[1] if sampled else Bb
    if plant.model == "paper":
        raise InputError("the robust surface is designed on the physics model (its box is of physical parameters), "
                         "not on the paper's linear form: with --model paper use --surface designed or paper, "
                         "or another law (--controller lqr)")
    if poles is not None:
        poles = np.asarray(poles, dtype=complex)
        yaw = float(POLE_FAMILY[0] * abs(poles).min()) if yaw_pole is None else float(yaw_pole)
        if poles.shape != (3,) or np.any(poles.real >= 0) or not yaw < 0:
            raise InputError(f"sliding poles must be three values with negative real part and a "
                             f"negative yaw pole; got {poles.tolist()}, {yaw}")
        candidates = [(poles, yaw)]
    else:
        count = int(math.floor(math.log(W_MIN / W_MAX) / math.log(W_RATIO))) + 1
        candidates = [(w * np.array(POLE_FAMILY), -w) for w in W_MAX * W_RATIO ** np.arange(count)]
    searched = []
    for cand_poles, cand_yaw in candidates:
        try:
            found = _evaluate(robot, A, B, Ab, Bb, Gb, params, cand_poles, cand_yaw, dt, sampled, x0,
                              margin, limit, horizon)
        except _Refused as why:
            searched.append({"poles": [[float(z.real), float(z.imag)] for z in cand_poles], "refused": str(why),
                             "check": why.kind, "w": float(abs(cand_poles).min())})
            continue
        searched.append({"poles": [[float(z.real), float(z.imag)] for z in cand_poles], "refused": None,
                         "check": None, "w": float(abs(cand_poles).min())})
        zs = sliding_poles_sampled(found["C"], found["K"], A, B, dt)
        return RobustDesign(poles=np.asarray(cand_poles, complex), yaw_pole=float(cand_yaw),
                            sampled_poles=zs, sampled_poles_s=np.sort_complex(np.log(zs.astype(complex)) / dt),
                            rate=float(rate), sampled=sampled, margin=float(margin), box=box,
                            robots=len(params), searched=searched, voltage_limit=limit, **found)
    groups: list[list[dict]] = []
    for entry in searched:                      # consecutive candidates refused by the same check
        if groups and groups[-1][0]["check"] == entry["check"]:
            groups[-1].append(entry)
        else:
            groups.append([entry])
    reasons = "; ".join(
        (f"w = {g[0]['w']:.3g}" if len(g) == 1 else f"w = {g[0]['w']:.3g} .. {g[-1]['w']:.3g}")
        + f": {g[0]['refused']}" for g in groups)
    what = ("the given poles" if poles is not None
            else f"every surface of the family w (-1, -0.8 +- 0.6j), w = {W_MAX:g} .. {W_MIN:g} 1/s,")
    raise InputError(f"no robust sliding-mode design for robot {robot.name} over the box +-{spread:g} "
                     f"at {rate:g} Hz and {limit:g} V: {what} is refused ({reasons})")


def check_design(plant: Plant, design: RobustDesign, robots: int = CHECK_ROBOTS, seed: int = CHECK_SEED,
                 x0=DEFAULT_X0, t_end: float = HORIZON) -> dict:
    """Check a robust design on robots it was not designed on and on a set of initial states.

    The robots: ``robots`` uniform draws from the design's box with ``seed`` (a stream the design's
    own samples, seed ``0`` by default, do not share), none of them the nominal robot or a corner.
    The initial states: the design's ``x0`` and ``-x0``, and from rest ``theta_p(0) = +-CHECK_TILT``
    and ``Xr_dot(0) = +-CHECK_SPEED``.  For every robot and state, on the compiled nonlinear plant
    with the voltage limit, for ``t_end`` s: it stays up, and its angle settles (2 % band).  For
    every robot: the reaching condition ``k >= max |Delta_i| / G_ii`` along the nominal response
    (the design's step 4 without its margin).

    Returns
    -------
    dict
        ``robots``, ``initial_states`` (list of 6-vectors), ``runs``, ``stayed_up``, ``settled``,
        ``reaching_held`` (robots), ``worst_ratio`` (max |Delta|/G over the fresh robots, over k:
        the reaching condition holds where it is <= 1), ``rule`` (what was checked).
    """
    from ..sim.metrics import settling_time
    from .law import ControlLaw
    robot = plant.robot
    x0 = np.asarray(x0, float)
    states = [x0, -x0]
    for k, v in ((2, CHECK_TILT), (1, CHECK_SPEED)):
        for sign in (1.0, -1.0):
            e = np.zeros(6)
            e[k] = sign * v
            states.append(e)
    keys = list(robot.parameters)
    cols = [keys.index(k) for k in design.box]
    widths = np.array(list(design.box.values()))
    rng = np.random.default_rng(seed)
    params = np.tile(robot.vector(), (robots, 1))
    params[:, cols] *= 1.0 + rng.uniform(-1.0, 1.0, size=(robots, len(cols))) * widths
    dt = 1.0 / design.rate
    n_steps = int(round(t_end / dt))
    law = ControlLaw("smc", {"C": design.C, "K": design.K, "M": design.M, "reaching_gain": design.reaching_gain,
                             "boundary_layer": design.boundary_layer}, design.voltage_limit)
    plants = [Plant(Robot(f"{robot.name}-check{j}", dict(zip(keys, params[j].tolist())), robot.voltage_limit),
                    "physics") for j in range(robots)]
    from ..core.defaults import PLANT_DT
    from ..sim.simulate import integration_substeps
    substeps = integration_substeps(plants, dt, PLANT_DT)       # the toolkit's one rule
    up = settled = 0
    for state in states:
        res = simulate(plants, law, np.tile(state, (robots, 1)), t_end=n_steps * dt, dt=dt, substeps=substeps)
        for j in range(robots):
            if not res.fell[j]:
                up += 1
                settled += settling_time(res.t, res.x[j, :, 2], final=0.0) < t_end
    # Reaching condition along the nominal response, as the design evaluates it (step 3-4).
    A, B = plant.linearize()
    Ab, Bb = _linear_models(params)
    Gb = zoh(Ab, Bb, dt)[1] if design.sampled else Bb
    Gn = zoh(A, B, dt)[1] if design.sampled else B
    ratio = np.einsum("ij,rjk->rik", design.C, Gb) @ np.linalg.inv(design.C @ Gn)
    gains = np.stack([ratio[:, 0, 0], ratio[:, 1, 1]], axis=1)
    nominal = simulate(Plant(robot, "physics"), law, x0, t_end=n_steps * dt, dt=dt, substeps=substeps)
    points = response_points(dt, n_steps)
    mismatch = _mismatch_ratio(design.C, design.K, Ab, Bb, params, nominal.x[points], gains)
    held = int(np.sum(mismatch <= design.reaching_gain))
    return {"robots": robots, "seed": seed, "initial_states": [s.tolist() for s in states],
            "runs": robots * len(states), "stayed_up": int(up), "settled": int(settled),
            "reaching_held": held, "worst_ratio": float(mismatch.max() / design.reaching_gain),
            "t_end": t_end, "input_gain_range": [float(gains.min()), float(gains.max())],
            "rule": (f"{robots} fresh robots of the box (seed {seed}, not the design's samples) x "
                     f"{len(states)} initial states (x0, -x0, theta_p(0) = +-{CHECK_TILT:g} rad, "
                     f"Xr_dot(0) = +-{CHECK_SPEED:g} m/s), nonlinear plant, {design.voltage_limit:g} V, "
                     f"{t_end:g} s: stays up, angle settles; reaching condition k >= max |Delta|/G per robot")}
