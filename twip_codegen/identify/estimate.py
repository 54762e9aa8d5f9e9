"""The grey-box fit: multiple shooting with IPOPT, the sensor model as the output map.

Why multiple shooting (``docs/identify.md``): the robot is open-loop unstable (about 7 1/s), so a
simulation of the plant driven by the logged voltages alone leaves the log within a second and a
single-shooting output error is a landscape of cliffs.  With a shooting node at every balancer call
(``x_k``, shape (6,)) and the continuity ``x_{k+1} = RK4(x_k, u_k, p)`` as equality constraints,
every node stays near the measured trajectory while IPOPT drives the constraints to zero: the
unstable mode is carried by the nodes, not by a long integration.  The plant input is known from
the log (``u_k = pwm_k / 100 * (battery_gain mV_k - battery_offset)``, held for the call), so the
closed loop does not enter the fit (the direct method; with white measurement noise it is
consistent) and the balancer is needed only to check the log and to predict held-out logs
(:mod:`.holdout`).

Output map (the compiled sensor model, ``twip_rt_read_sensors``): ``gyro = round(gyro_scale
theta_p_dot + b)`` with ``b`` the gyro's offset (a parameter per log), ``count = floor(encoder_scale
((Xr -+ D/2 delta)/r - theta_p))``.  Rounding is treated as measurement noise: the residuals are
``gyro - gyro_scale theta_p_dot - b`` (variance ``gyro_noise^2 + 1/12`` counts^2) and ``count + 1/2 -
encoder_scale angle`` (variance ``1/12``; the floor's mean offset of half a count removed).

Parameters are estimated as log factors ``p = p_base exp(theta)`` (scaled: a unit of ``theta`` is
a factor ``e`` on any parameter, so the sensitivities are comparable).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .compiled import step_functions
from .model import encoder_angles, parameter_index

__all__ = ["CANDIDATES", "Problem", "FitResult", "build_problem", "solve", "reduced_sensitivity"]

#: The parameters the fit may move (the ``physics`` model's; not gravity, a constant of nature, nor
#: the gear ratio, a count).  Zero-valued ones in the base stay 0 (a log factor keeps 0 at 0).
CANDIDATES = ("body_mass", "com_distance", "body_pitch_inertia", "body_yaw_inertia", "wheel_mass", "wheel_inertia",
              "wheel_radius", "track_width", "torque_constant", "back_emf_constant", "armature_resistance",
              "rotor_inertia", "motor_friction", "floor_friction")

#: The fit keeps every factor p / p_base within exp(+-FACTOR_BOUND) (0.1 to 10): beyond, a robot is
#: not the base's kind, and the model's terms can overflow on the way.
FACTOR_BOUND = math.log(10.0)


@dataclass
class Problem:
    """The NLP of one fit: CasADi functions of the decision vector ``w`` and how to read it."""

    nlp: dict
    residual: ca.Function          # w -> weighted residuals (N_r,)
    constraint: ca.Function        # (w, []) -> (continuity defects (N_g,), their Jacobian)
    n_state: int                   # leading entries of w: the nodes of every log
    free: tuple                    # keys of the log factors theta, after the states
    n_logs: int                    # gyro offsets, one per log, last
    w0: np.ndarray
    layout: list                   # per log: (start, n) of its nodes in w (6 n entries each)
    sigma: dict                    # the residuals' standard deviations, counts
    functions: dict                # the NLP's jac_g and hess_lag (nlpsol options)


@dataclass
class FitResult:
    """The solution: ``factors`` key -> p / p_base, ``offsets`` per log (counts), ``w``, IPOPT's status."""

    w: np.ndarray
    factors: dict
    offsets: list
    status: str
    iterations: int
    cost: float


def _volts(log, sensors, delay: int) -> np.ndarray:
    u = log.volts(sensors.battery_gain, sensors.battery_offset)
    if delay:
        u = np.vstack([np.zeros((delay, 2)), u[:-delay]])
    return u


def initial_states(log, sensors, base) -> np.ndarray:
    """A first guess of the nodes from the readings alone, (n, 6): the pitch integrated from the gyro
    (nxtOSEK's estimate), the wheel angle from the encoders, rates by central differences."""
    t = log["t"]
    r, D = base.parameters["wheel_radius"], base.parameters["track_width"]
    rate = (log["gyro"] - log["gyro_offset"]) / sensors.gyro_scale
    pitch = np.concatenate([[0.0], np.cumsum(rate[:-1] * np.diff(t))])
    wheel = (log["count_l"] + log["count_r"] + 1.0) / 2 / sensors.encoder_scale + pitch
    xr = r * wheel
    delta = r * (log["count_r"] - log["count_l"]) / sensors.encoder_scale / D
    return np.column_stack([xr, np.gradient(xr, t), pitch, rate, delta, np.gradient(delta, t)])


def _parameters(base, free, theta):
    """``p = p_base exp(theta)`` on the free keys (an MX column in the generated order)."""
    idx = parameter_index()
    p_base = base.vector()
    entries = [ca.MX(float(v)) for v in p_base]
    for j, key in enumerate(free):
        entries[idx[key]] = p_base[idx[key]] * ca.exp(theta[j])
    return ca.vertcat(*entries)


def build_problem(logs, base, sensors, free, substeps: int = 2, prior: float = 0.0, w_init=None,
                  compiled: bool = True) -> Problem:
    """The multiple-shooting NLP over ``logs`` (shared parameters, one gyro offset and one node
    trajectory per log).

    The constraints' Jacobian is assembled from the per-call Jacobians of the RK4 map (one SX
    function mapped over the calls, a few times faster than CasADi's colouring of the mapped
    graph); the Hessian is the constrained Gauss-Newton one, ``J_r' J_r`` (the residuals' curvature
    and the constraints' are left out: the residuals are small at the solution, Bock's choice for
    multiple shooting).

    Parameters
    ----------
    logs : list of BalancerLog
    base : Robot
        The parameters not in ``free`` keep its values; ``free`` ones start from them.
    sensors : SensorModel
        Gyro and encoder scales, noise, battery model, delay.
    free : sequence of str
        Parameter keys estimated (as log factors).
    substeps : int
        RK4 steps per call between two nodes.
    prior : float
        Weight of ``theta^2 / 2`` (a weak pull to the base, to keep a first fit over every candidate
        well posed; 0 for the final fit).
    w_init : array, optional
        A starting point (e.g. an earlier fit's nodes).
    compiled : bool
        The RK4 map from the cached compiled library (:mod:`.compiled`), else CasADi's SX machine.
    """
    m = len(free)
    idx = parameter_index()
    step, jac = step_functions(len(base.vector()), substeps, compiled)
    xs, ps = ca.SX.sym("x", 6), ca.SX.sym("p", len(base.vector()))
    angles = ca.Function("angles", [xs, ps], [encoder_angles(xs, ps)])
    free_cols = [idx[key] for key in free]
    sigma_gyro = math.sqrt(sensors.gyro_noise**2 + 1.0 / 12.0)
    sigma_count = math.sqrt(1.0 / 12.0)
    n_state = 6 * sum(log.n for log in logs)
    theta = ca.MX.sym("theta", m)
    p = _parameters(base, free, theta)
    offsets = ca.MX.sym("b", len(logs))
    states, defects, residuals, w0, layout = [], [], [], [], []
    values, rows, cols = [], [], []
    start = row = 0
    for i, log in enumerate(logs):
        n = log.n
        X = ca.MX.sym(f"X{i}", 6, n)
        states.append(ca.vec(X))
        layout.append((start, n))
        u = ca.DM(_volts(log, sensors, sensors.delay)[:-1].T)
        h = ca.DM(np.diff(log["t"])[None, :])
        pp = ca.repmat(p, 1, n - 1)
        defects.append(ca.vec(X[:, 1:] - step.map(n - 1)(X[:, :-1], u, h, pp)))
        dx, dpp = jac.map(n - 1)(X[:, :-1], u, h, pp)
        # d x_next / d theta_j = d x_next / dp_c p_c (c the free key's column), every call
        dth = ca.vertcat(*[ca.vec(dpp[:, c::len(base.vector())]) * p[c] for c in free_cols]) if m else ca.DM(0, 1)
        k = np.arange(n - 1)
        # identity on x_{k+1}; -dF/dx on x_k; -dF/dtheta on theta (vec order: column-major)
        kk, rr = np.meshgrid(k, np.arange(6), indexing="ij")
        values.append(ca.DM.ones((n - 1) * 6))
        rows.append(row + 6 * kk.ravel() + rr.ravel())
        cols.append(start + 6 * (kk.ravel() + 1) + rr.ravel())
        kk, cc, rr = np.meshgrid(k, np.arange(6), np.arange(6), indexing="ij")
        values.append(-ca.vec(dx))
        rows.append(row + 6 * kk.ravel() + rr.ravel())
        cols.append(start + 6 * kk.ravel() + cc.ravel())
        cc, kk, rr = np.meshgrid(np.arange(m), k, np.arange(6), indexing="ij")
        values.append(-dth)
        rows.append(row + 6 * kk.ravel() + rr.ravel())
        cols.append(n_state + cc.ravel())
        A = angles.map(n)(X, ca.repmat(p, 1, n))
        gyro = (ca.DM(log["gyro"][None, :]) - sensors.gyro_scale * X[3, :] - offsets[i]) / sigma_gyro
        count_l = (ca.DM(log["count_l"][None, :]) + 0.5 - sensors.encoder_scale * A[0, :]) / sigma_count
        count_r = (ca.DM(log["count_r"][None, :]) + 0.5 - sensors.encoder_scale * A[1, :]) / sigma_count
        residuals += [ca.vec(gyro), ca.vec(count_l), ca.vec(count_r)]
        w0.append(initial_states(log, sensors, base).T.reshape(-1, order="F"))
        start += 6 * n
        row += 6 * (n - 1)
    w = ca.vertcat(*states, theta, offsets)
    r = ca.vertcat(*residuals)
    g = ca.vertcat(*defects)
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    order = np.lexsort((rows, cols))              # CasADi stores nonzeros column by column
    sparsity = ca.Sparsity.triplet(row, w.shape[0], rows[order].tolist(), cols[order].tolist())
    jac_g = ca.MX(sparsity, ca.vertcat(*values)[order.tolist()])
    f = 0.5 * ca.sumsqr(r) + 0.5 * prior * ca.sumsqr(theta)
    Jr = ca.jacobian(r, w)
    weights = ca.DM.zeros(w.shape[0])
    weights[n_state:n_state + m] = prior
    H = ca.mtimes(Jr.T, Jr) + ca.diag(weights)
    start_w = np.concatenate(w0 + [np.zeros(m), [float(np.median(lg["gyro_offset"])) for lg in logs]])
    if w_init is not None:
        start_w = np.asarray(w_init, dtype=float)
    p_sym, lam_f, lam_g = ca.MX.sym("p", 0), ca.MX.sym("lam_f"), ca.MX.sym("lam_g", row)
    functions = {"jac_g": ca.Function("nlp_jac_g", [w, p_sym], [g, jac_g], ["x", "p"], ["g", "jac_g_x"]),
                 "hess_lag": ca.Function("nlp_hess_l", [w, p_sym, lam_f, lam_g], [ca.triu(lam_f * H)],
                                         ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])}
    return Problem({"x": w, "f": f, "g": g}, ca.Function("r", [w], [r]), functions["jac_g"],
                   n_state, tuple(free), len(logs), start_w, layout, {"gyro": sigma_gyro, "count": sigma_count},
                   functions)


def solve(problem: Problem, max_iter: int = 200, print_level: int = 0) -> FitResult:
    """IPOPT (MUMPS; the problem's Jacobian and Gauss-Newton Hessian) from ``problem.w0``; the
    continuity defects to zero, the log factors within :data:`FACTOR_BOUND`."""
    opts = {"ipopt.print_level": print_level, "print_time": False, "ipopt.max_iter": max_iter, "ipopt.tol": 1e-6,
            "ipopt.acceptable_tol": 1e-4, "ipopt.acceptable_iter": 3, "ipopt.sb": "yes",
            "ipopt.print_timing_statistics": "yes" if print_level else "no", **problem.functions}
    solver = ca.nlpsol("identify", "ipopt", problem.nlp, opts)
    n_g = problem.nlp["g"].shape[0]
    k, m = problem.n_state, len(problem.free)
    lbx, ubx = np.full(len(problem.w0), -np.inf), np.full(len(problem.w0), np.inf)
    lbx[k:k + m], ubx[k:k + m] = -FACTOR_BOUND, FACTOR_BOUND
    sol = solver(x0=problem.w0, lbx=lbx, ubx=ubx, lbg=np.zeros(n_g), ubg=np.zeros(n_g))
    stats = solver.stats()
    w = np.array(sol["x"]).reshape(-1)
    theta = w[k:k + len(problem.free)]
    return FitResult(w, {key: float(np.exp(v)) for key, v in zip(problem.free, theta)},
                     [float(b) for b in w[k + len(problem.free):]], str(stats["return_status"]),
                     int(stats.get("iter_count", -1)), float(sol["f"]))


def reduced_sensitivity(problem: Problem, w: np.ndarray) -> np.ndarray:
    """The weighted residuals' sensitivity to ``[theta, offsets]`` with the nodes eliminated through
    the linearised continuity constraints, (N_r, n_theta + n_logs).

    With ``Js``, ``Jq`` the residuals' Jacobians over the nodes and the parameters and ``Gs``, ``Gq``
    the constraints', the nodes' response to ``dq`` solves the equality-constrained least squares
    ``min |Js ds + Jq dq|^2, Gs ds + Gq dq = 0``; the KKT system ``[[Js'Js, Gs'], [Gs, 0]]`` is
    sparse and regular when the initial state is observable.  ``J_red = Jq - Js Z``: its Gram matrix
    ``J_red' J_red`` is the Fisher information of ``[theta, offsets]`` (unit-variance residuals).
    """
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla
    wsym = problem.nlp["x"]
    jr = ca.Function("jr", [wsym], [ca.jacobian(problem.residual(wsym), wsym)])
    Jr = jr(w).sparse().tocsc()
    Jg = problem.constraint(w, [])[1].sparse().tocsc()
    k = problem.n_state
    Js, Jq = Jr[:, :k], Jr[:, k:].toarray()
    Gs, Gq = Jg[:, :k], Jg[:, k:].toarray()
    K = sp.bmat([[Js.T @ Js, Gs.T], [Gs, None]], format="csc")
    rhs = np.vstack([Js.T @ Jq, Gq])
    Z = spla.splu(K).solve(rhs)[:k]
    return Jq - Js @ Z
