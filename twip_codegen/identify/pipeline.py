"""``identify``: a robot's parameters from logs of its balancer (``twip identify``).

Steps (each stated in ``docs/identify.md``):

1. The nodes at the base robot's parameters (:func:`.estimate.build_problem` with nothing free):
   the state trajectory the base model fits best, a start for what follows.
2. Identifiability: the reduced sensitivity of the weighted residuals to every candidate's log
   factor (:data:`.estimate.CANDIDATES`, those non-zero in the base), the gyro offsets projected
   out; its singular values relative to the largest, and the rank at :data:`RANK_TOL`.  A pivoted
   QR picks that many parameters (Golub-Klema-Stewart subset selection): the identifiable ones; the
   others are said and kept at the base's values.
3. The fit of the identifiable parameters and the gyro offsets (IPOPT, multiple shooting).
4. Fisher information at the solution: ``F = J_red' J_red / s^2`` with ``s^2`` the residuals'
   variance per degree of freedom; standard deviations of the log factors (relative standard
   deviations of the parameters), correlations, the pairs whose correlation exceeds
   :data:`TRADE_OFF`.
5. Each held-out log: the identified robot and the base in the closed loop with the log's balancer
   (:mod:`.holdout`), NRMSE per signal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from ..core.errors import InputError
from .estimate import CANDIDATES, build_problem, reduced_sensitivity, solve

__all__ = ["identify", "Identification", "RANK_TOL", "TRADE_OFF"]

#: A direction of the (scaled) sensitivity whose singular value is below this fraction of the largest
#: is one the data cannot resolve: its parameters change the fit by less than 1e-5 of what the best
#: resolved one does (a gap of three or more decades separates the two groups in every log tried).
RANK_TOL = 1e-5
#: Pairs of estimates whose correlation exceeds this in magnitude are reported as trading off.
TRADE_OFF = 0.9


@dataclass
class Identification:
    """What :func:`identify` found (every number in SI units; ``factors`` relative to the base)."""

    base: object
    robot: object
    free: tuple
    fixed: tuple
    factors: dict
    relative_std: dict
    correlation: np.ndarray
    trade_offs: list
    singular_values: list
    null_directions: list
    gyro_offsets: list
    residual_rms: dict
    status: str
    iterations: int
    replay: list = field(default_factory=list)
    holdout: list = field(default_factory=list)
    logs: list = field(default_factory=list)
    adjusted: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """A JSON-ready summary."""
        from .sampler import unstable_pole
        specs = self.base.parameters
        return {
            "base": self.base.name, "logs": self.logs,
            "estimates": {k: {"value": self.robot.parameters[k], "base": specs[k], "factor": self.factors[k],
                              "relative_std": self.relative_std[k]} for k in self.free},
            "fixed_at_base": list(self.fixed),
            "not_separable": self.null_directions,
            "singular_values": self.singular_values,
            "correlation": {"keys": list(self.free), "matrix": self.correlation.tolist()},
            "trade_offs": self.trade_offs,
            "gyro_offsets": self.gyro_offsets,
            "residual_rms": self.residual_rms,
            "unstable_pole": {"identified": unstable_pole(self.robot), "base": unstable_pole(self.base)},
            "solver": {"status": self.status, "iterations": self.iterations},
            "replay_match": self.replay,
            "holdout": self.holdout,
            "adjusted": self.adjusted,
        }


def _subset(J: np.ndarray, keys: list, n_offsets: int, tol: float):
    """Rank and pivoted-QR subset of the parameter columns of ``J`` (the offsets projected out)."""
    Jp, Jb = J[:, :len(keys)], J[:, len(keys):]
    if n_offsets:
        Jp = Jp - Jb @ np.linalg.lstsq(Jb, Jp, rcond=None)[0]
    s = np.linalg.svd(Jp, compute_uv=False)
    rel = s / s[0] if s[0] > 0 else s
    rank = int(np.sum(rel > tol))
    _, _, order = scipy.linalg.qr(Jp, pivoting=True, mode="economic")
    free = [keys[i] for i in order[:rank]]
    # what the data cannot separate: the null directions of the scaled sensitivity, as the
    # parameters they mix (entries over 0.2 of the direction's largest)
    _, _, vt = np.linalg.svd(Jp, full_matrices=False)
    directions = []
    for v in vt[rank:]:
        big = np.abs(v) > 0.2 * np.abs(v).max()
        directions.append({keys[i]: float(v[i]) for i in np.flatnonzero(big)})
    return free, rel.tolist(), directions


def identify(base, logs, sensors, controller: str = "nxtosek", holdout=(), substeps: int = 2,
             rank_tol: float = RANK_TOL, max_iter: int = 200, measured=()) -> Identification:
    """Identify the robot that produced ``logs`` (see the module docstring).

    Parameters
    ----------
    base : Robot
        The starting point and the values of what the data cannot separate.
    logs : list of BalancerLog
        Fit on these (shared parameters; one gyro offset and one trajectory each).
    sensors : SensorModel
        The robot's sensors (scales, noise, battery model, delay); its period must be the logs'.
    controller : str
        The balancer that ran (``nxtosek`` or a law of this toolkit, built for ``base``).
    holdout : list of BalancerLog
        Logs kept out of the fit, on which the closed-loop fit is measured.
    measured : sequence of str
        Parameters the owner measured (a ruler's track width, a scale's mass): kept at the base's
        values, not candidates.
    """
    from ..model.plant import Plant
    from .holdout import balancer_for, closed_loop_log, nrmse, replay_match
    for log in list(logs) + list(holdout):
        if abs(log.period - sensors.period) > 0.05 * sensors.period:
            raise InputError(f"log {log.path}: its period is {log.period:.4g} s but the sensors' is "
                             f"{sensors.period:.4g} s: give the sensors of the robot that logged it (--sensors)")
    design = Plant(base, "physics-linear")
    ctrl = balancer_for(controller, design, sensors, sensors.period)
    replay = [replay_match(log, design, ctrl, sensors) for log in logs]

    stage0 = build_problem(logs, base, sensors, (), substeps)
    first = solve(stage0, max_iter)
    unknown = sorted(set(measured) - set(CANDIDATES))
    if unknown:
        raise InputError(f"--measured {unknown[0]!r} is not a parameter the fit can move; those are: "
                         f"{', '.join(CANDIDATES)}")
    candidates = [k for k in CANDIDATES if base.parameters[k] != 0 and k not in measured]
    w = np.concatenate([first.w[:stage0.n_state], np.zeros(len(candidates)), first.offsets])
    J = reduced_sensitivity(build_problem(logs, base, sensors, candidates, substeps, w_init=w), w)
    free, rel, directions = _subset(J, candidates, len(logs), rank_tol)

    problem = build_problem(logs, base, sensors, free, substeps,
                            w_init=np.concatenate([first.w[:stage0.n_state], np.zeros(len(free)), first.offsets]))
    fit = solve(problem, max_iter)
    robot, adjusted = _consistent(base.scaled(fit.factors))
    Jf = reduced_sensitivity(problem, fit.w)
    residual = np.asarray(problem.residual(fit.w)).reshape(-1)
    dof = max(residual.size - 6 * len(logs) - Jf.shape[1], 1)     # initial states, parameters, offsets
    s2 = float(residual @ residual) / dof                 # ~1 when the stated noise model holds
    cov = s2 * np.linalg.pinv(Jf.T @ Jf)
    m = len(free)
    std = np.sqrt(np.maximum(np.diag(cov)[:m], 0.0))
    corr = cov[:m, :m] / np.outer(std, std) if m else np.zeros((0, 0))
    trade = [{"pair": [free[i], free[j]], "correlation": float(corr[i, j])}
             for i in range(m) for j in range(i + 1, m) if abs(corr[i, j]) > TRADE_OFF]
    rms = _residual_rms(residual, logs, problem.sigma)

    out = Identification(base=base, robot=robot, free=tuple(free),
                         fixed=tuple(k for k in CANDIDATES if k not in free), factors=fit.factors,
                         relative_std={k: float(v) for k, v in zip(free, std)}, correlation=corr,
                         trade_offs=trade, singular_values=rel, null_directions=directions,
                         gyro_offsets=fit.offsets, residual_rms=rms, status=fit.status,
                         iterations=fit.iterations, replay=replay, logs=[lg.path for lg in logs],
                         adjusted=adjusted)
    for log in holdout:
        fits = {}
        for name, candidate in (("identified", robot), ("base", base)):
            fits[name] = nrmse(log.data, closed_loop_log(candidate, log, design, ctrl, sensors), log.period)
        out.holdout.append({"log": log.path, "nrmse": fits})
    if not math.isfinite(s2):
        raise InputError("the fit's residuals are not finite: the log does not fit this model")
    return out


def _consistent(robot):
    """The 3-D model's inertias, which planar logs do not see, moved as little as the triangle
    inequalities of :data:`~twip_codegen.model.robot.INERTIA_TRIANGLES` need after the planar ones
    changed (roll within ``|Jp - Jpd|`` and ``Jp + Jpd``, a wheel's diametral at least half its axial
    inertia); returns the robot and what was moved (key -> (before, after))."""
    from dataclasses import replace
    p = dict(robot.parameters)
    jp, jpd = p["body_pitch_inertia"], p["body_yaw_inertia"]
    moves = {}
    roll = min(max(p["body_roll_inertia"], abs(jp - jpd)), jp + jpd)
    wheel = max(p["wheel_diametral_inertia"], p["wheel_inertia"] / 2)
    for key, value in (("body_roll_inertia", roll), ("wheel_diametral_inertia", wheel)):
        if value != p[key]:
            moves[key] = (p[key], value)
            p[key] = value
    return (replace(robot, parameters=p) if moves else robot), moves


def _residual_rms(residual: np.ndarray, logs, sigma: dict) -> dict:
    """The residuals' rms per signal, counts (gyro, encoders)."""
    parts, k = {"gyro": [], "count": []}, 0
    for log in logs:
        n = log.n
        parts["gyro"].append(residual[k:k + n] * sigma["gyro"])
        parts["count"].append(residual[k + n:k + 3 * n] * sigma["count"])
        k += 3 * n
    return {key: float(np.sqrt(np.mean(np.concatenate(v) ** 2))) for key, v in parts.items()}
