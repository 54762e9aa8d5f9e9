"""The sampled closed loop as it runs, linearised: its spectral radius over the timing envelope
and the parameter box (the linear half of a law's certificate, :mod:`.realloop`).

One period of the loop (``csrc/runtime.c``, ``simulate_trajectory_sensors``): the sensors read
the true state ``x`` (6, eq. 13 order); the estimator (``generated/c/twip_est_cas.c``, the
derivation of ``derive/laws/estimator.py``) updates its state ``z`` (5) and gives ``x_hat``; the
law (``twip_control``) gives volts ``u`` from ``x_hat`` and its own state ``w`` (its integrators);
the volts reach the plant ``delay`` periods later and are held while the plant runs for the true
period ``h``.  Without the quantisation, the clamps and the saturation every piece is linear
about the upright rest, so one period is a matrix ``T(h)`` on ``[x, z, w, queued volts]`` and the
loop is locally stable at a constant true period ``h`` iff the spectral radius ``rho(T(h)) < 1``;
with an overrun every ``N``-th call the loop is periodic and its radius per call is
``rho(T(h_over) T(h)^(N - 1))^(1/N)``.

How each piece is obtained (no equation is written twice):

- the plant: the compiled physics linearisation of each robot (``twip_rt_linear_batch``), held
  over ``h`` (:func:`~twip_codegen.control.discrete.zoh`);
- the sensors: gyro ``K_g theta_p_dot`` counts about its offset, encoders
  ``K_e ((Xr -+ D delta / 2) / r - theta_p)`` counts (the formulas of ``read_sensors_lanes``
  without the rounding; ``tests/test_certificate.py`` checks them against the compiled readings);
- the estimator and the law: their compiled C differentiated numerically (the estimator is
  linear, so its columns are exact; the law is differentiated at the upright rest by central
  differences of a millionth of each state's scale), at the period the balancer assumes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.defaults import LQR_STATE_SCALE
from ..model.native import as_double_ptr, control_step
from ..model.runtime_types import controller_types
from ..sim.estimator import balance_config
from ..sim.sensor_ctypes import _lib
from ..sim.timing import TIMING_CASES, case_periods
from .discrete import zoh

__all__ = ["LoopPieces", "loop_pieces", "sensor_matrix", "transition", "radius_per_call", "envelope_radius",
           "box_radius",
           "neutral_modes", "NEUTRAL_TOL"]

_N_Z, _N_Y = 5, 4                 # estimator state, readings (estimator_step's inputs)
_STEP = 1e-6                      # central-difference step, in units of each state's scale
_SLOW_GRID = 9                    # constant true periods checked across [period_min, period_max]
#: eigenvalues this close to 1 are neutral equilibria (:func:`neutral_modes`), not motions
NEUTRAL_TOL = 1e-7


@dataclass(frozen=True)
class LoopPieces:
    """The balancer's linear pieces, from its compiled code at the period it assumes.

    ``z_next = Ez z + Ey y``, ``x_hat = Hz z + Hy y`` (the estimator; ``y`` = gyro, encoders left
    and right in counts about their rest values, accelerometer pitch); ``u = Kx x_hat + Kw w``,
    ``w_next = Wx x_hat + Ww w`` (the law, ``w`` its integrators, ``n_w`` of them).
    """

    Ez: np.ndarray
    Ey: np.ndarray
    Hz: np.ndarray
    Hy: np.ndarray
    Kx: np.ndarray
    Kw: np.ndarray
    Wx: np.ndarray
    Ww: np.ndarray
    delay: int
    has_accel: bool

    @property
    def size(self) -> int:
        """Entries of the loop's state ``[x (6), z (5), w, queued volts (2 delay)]``."""
        return 6 + _N_Z + self.Ww.shape[0] + 2 * self.delay


def _estimator(cfg) -> tuple[np.ndarray, ...]:
    """The compiled estimator step's matrices, column by column (it is linear: no constant)."""
    lib = _lib()
    gains = np.array([cfg.gyro_scale, cfg.encoder_scale, cfg.wheel_radius, cfg.track_width, cfg.speed_alpha,
                      cfg.offset_wn, cfg.accel_gain if cfg.has_accel else 0.0])
    dt = np.array([cfg.dt])
    cols = np.eye(_N_Z + _N_Y)
    out = np.zeros((_N_Z + _N_Y, _N_Z + 6))
    for j in range(_N_Z + _N_Y):
        z = np.ascontiguousarray(cols[j, :_N_Z])
        y = np.ascontiguousarray(cols[j, _N_Z:])
        res = np.zeros(_N_Z + 6)
        lib.twip_estimator_step_lanes(1, 1, as_double_ptr(z), as_double_ptr(y), as_double_ptr(gains),
                                      as_double_ptr(dt), as_double_ptr(res))
        out[j] = res
    M = out.T                                       # (11, 9): rows z_next then x_hat
    return M[:_N_Z, :_N_Z], M[:_N_Z, _N_Z:], M[_N_Z:, :_N_Z], M[_N_Z:, _N_Z:]


def _law(law) -> tuple[np.ndarray, ...]:
    """The compiled law's derivatives at the upright rest, by central differences."""
    n_w = law.state_size
    scales = np.concatenate([np.asarray(LQR_STATE_SCALE, float), np.ones(n_w) * 1e-2])
    n = 6 + n_w
    _, state_type, _ = controller_types()
    rows = 2 * n
    states = (state_type * rows)()
    x = np.zeros((rows, 6))
    for j in range(n):
        for s, sign in ((2 * j, 1.0), (2 * j + 1, -1.0)):
            states[s].started = 1
            if j < 6:
                x[s, j] = sign * _STEP * scales[j]
            else:
                states[s].z[j - 6] = sign * _STEP * scales[j]
    u, _, _, after = control_step(law, x, states)
    w = np.array([[after[s].z[i] for i in range(n_w)] for s in range(rows)]).reshape(rows, n_w)
    du = (u[0::2] - u[1::2]).T / (2 * _STEP * scales)        # (2, n)
    dw = (w[0::2] - w[1::2]).T / (2 * _STEP * scales)        # (n_w, n)
    return du[:, :6], du[:, 6:], dw[:, :6], dw[:, 6:]


def _nxtosek(cfg) -> tuple[np.ndarray, ...]:
    """nxtOSEK's own algorithm (``nxtosek_step`` of ``twip_balance.c``, the published balancer)
    linearised at rest, written from its published form (:mod:`twip_codegen.control.nxtosek`)
    with the config's numbers; ``tests/test_certificate.py`` checks it against the compiled
    balancer.  Its state ``z = [integral of the wheel-angle error, theta_ref, the speed command's
    low-pass, psi, theta's low-pass]``; its "estimate" ``[theta, theta_dot, psi, psi_dot,
    integral, theta_ref]`` and volts ``K_F (ref - state) + K_I integral`` on both motors."""
    kf0, kf1, kf2, kf3, ki, a_d, a_r = (float(cfg.nxt[i]) for i in range(7))
    dt, kg, ke = float(cfg.dt), float(cfg.gyro_scale), float(cfg.encoder_scale)
    # theta = (enc_l + enc_r) / (2 K_e) + psi; psi_dot = gyro / K_g (about the offset)
    th_z, th_y = np.zeros(_N_Z), np.array([0.0, 0.5 / ke, 0.5 / ke, 0.0])
    th_z[3] = 1.0
    pd_y = np.array([1.0 / kg, 0.0, 0.0, 0.0])
    lpf_z, lpf_y = (1 - a_d) * th_z, (1 - a_d) * th_y          # theta's low-pass, new
    lpf_z[4] += a_d
    Ez, Ey = np.zeros((_N_Z, _N_Z)), np.zeros((_N_Z, _N_Y))
    Ez[0], Ey[0] = -dt * th_z, -dt * th_y                    # integral += (theta_ref - theta) dt
    Ez[0, 0] += 1.0
    Ez[0, 1] += dt
    Ez[1, 1], Ez[1, 2] = 1.0, dt * a_r                         # theta_ref integrates the command's low-pass
    Ez[2, 2] = a_r
    Ez[3, 3], Ey[3] = 1.0, dt * pd_y
    Ez[4], Ey[4] = lpf_z, lpf_y
    Hz, Hy = np.zeros((6, _N_Z)), np.zeros((6, _N_Y))
    Hz[0], Hy[0] = th_z, th_y
    Hz[1], Hy[1] = (lpf_z - np.eye(_N_Z)[4]) / dt, lpf_y / dt
    Hz[2, 3] = 1.0
    Hy[3] = pd_y
    Hz[4, 0] = Hz[5, 1] = 1.0
    row = np.array([-kf0, -kf2, -kf1, -kf3, ki, kf0])
    return Ez, Ey, Hz, Hy, np.vstack([row, row]), np.zeros((2, 0)), np.zeros((0, 6)), np.zeros((0, 0))


def loop_pieces(plant, controller, sensors, dt: float) -> LoopPieces:
    """The balancer's pieces for a design plant, controller and sensor model at period ``dt``
    (a controller that runs nxtOSEK's own algorithm at the sensor level: that algorithm's)."""
    cfg = balance_config(plant, controller, sensors, dt)
    if cfg.algorithm == 1:
        return LoopPieces(*_nxtosek(cfg), int(sensors.delay), bool(sensors.accelerometer))
    if cfg.algorithm == 2:          # nxtOSEK's estimate in eq. (13)'s order, then the law
        Ez, Ey, Hz_n, Hy_n = _nxtosek(cfg)[:4]
        r, d, ke = float(cfg.wheel_radius), float(cfg.track_width), float(cfg.encoder_scale)
        Hz, Hy = np.zeros((6, _N_Z)), np.zeros((6, _N_Y))
        Hz[0], Hy[0], Hz[1], Hy[1] = r * Hz_n[0], r * Hy_n[0], r * Hz_n[1], r * Hy_n[1]
        Hz[2], Hy[2], Hz[3], Hy[3] = Hz_n[2], Hy_n[2], Hz_n[3], Hy_n[3]
        Hy[4, 1], Hy[4, 2] = -r / (ke * d), r / (ke * d)        # the heading from the encoders
        Kx, Kw, Wx, Ww = _law(controller.law())
        return LoopPieces(Ez, Ey, Hz, Hy, Kx, Kw, Wx, Ww, int(sensors.delay), bool(sensors.accelerometer))
    Ez, Ey, Hz, Hy = _estimator(cfg)
    Kx, Kw, Wx, Ww = _law(controller.law())
    return LoopPieces(Ez, Ey, Hz, Hy, Kx, Kw, Wx, Ww, int(sensors.delay), bool(sensors.accelerometer))


def sensor_matrix(params: dict, sensors) -> np.ndarray:
    """``y = S x``: the readings (4) of the true state about the rest, counts (no rounding, no
    range), with the true robot's wheel radius and track width."""
    r, half = params["wheel_radius"], 0.5 * params["track_width"]
    kg, ke = sensors.gyro_scale, sensors.encoder_scale
    S = np.zeros((_N_Y, 6))
    S[0, 3] = kg
    S[1, 0], S[1, 4], S[1, 2] = ke / r, -ke * half / r, -ke
    S[2, 0], S[2, 4], S[2, 2] = ke / r, ke * half / r, -ke
    if sensors.accelerometer:
        S[3, 2] = 1.0
    return S


def transition(Phi: np.ndarray, Gamma: np.ndarray, S: np.ndarray, pieces: LoopPieces) -> np.ndarray:
    """One period's matrix on ``[x, z, w, queue]`` for the plant held as ``(Phi, Gamma)``:
    ``Phi`` (..., 6, 6), ``Gamma`` (..., 6, 2), ``S`` (..., 4, 6) give ``T`` (..., n, n), a batch of
    robots at once."""
    p = pieces
    n_w, d = p.Ww.shape[0], p.delay
    n = p.size
    batch = np.broadcast_shapes(Phi.shape[:-2], Gamma.shape[:-2], S.shape[:-2])
    ix, iz, iw, iq = 0, 6, 6 + _N_Z, 6 + _N_Z + n_w
    T = np.zeros(batch + (n, n))
    # the estimate from the state and this period's readings, then the volts
    Xh = np.zeros(batch + (6, n))
    Xh[..., :, iz:iw] = p.Hz
    Xh[..., :, ix:iz] = p.Hy @ S
    U = p.Kx @ Xh
    U[..., :, iw:iq] += p.Kw
    T[..., iz:iw, iz:iw] = p.Ez
    T[..., iz:iw, ix:iz] = p.Ey @ S
    T[..., iw:iq, :] = p.Wx @ Xh
    T[..., iw:iq, iw:iq] += p.Ww
    T[..., ix:iz, ix:iz] = Phi
    if d == 0:
        T[..., ix:iz, :] += Gamma @ U
    else:
        T[..., ix:iz, iq + 2 * (d - 1):iq + 2 * d] = Gamma        # the oldest queued volts act now
        T[..., iq:iq + 2, :] = U
        for k in range(1, d):
            T[..., iq + 2 * k:iq + 2 * k + 2, iq + 2 * (k - 1):iq + 2 * k] = np.eye(2)
    return T


def _radius(M: np.ndarray, power: int) -> np.ndarray:
    lam = np.linalg.eigvals(M)
    neutral = np.abs(lam - 1.0) < NEUTRAL_TOL
    return np.where(neutral, 0.0, np.abs(lam)).max(axis=-1) ** (1.0 / power)


def radius_per_call(T_base: np.ndarray, T_over: np.ndarray | None = None, every: int = 0) -> np.ndarray:
    """Spectral radius per call, (...): ``rho(T)``, or with an overrun every ``every``-th call
    ``rho(T_over T^(every - 1))^(1/every)``; ``T_*`` (..., n, n).  Eigenvalues within
    :data:`NEUTRAL_TOL` of 1 are left out (see :func:`neutral_modes`)."""
    if not every:
        return _radius(T_base, 1)
    return _radius(T_over @ np.linalg.matrix_power(T_base, every - 1), every)


def neutral_modes(T: np.ndarray) -> int:
    """Eigenvalues of ``T`` (n, n) at 1 to within :data:`NEUTRAL_TOL`: equilibria the loop cannot
    tell apart, not motions.  Without an accelerometer a constant error of the integrated pitch
    is one (the estimator sees the pitch only through its rate; the loop settles with the robot
    upright, its estimate and its position offset together), as nxtOSEK's balancer has; a law
    without heading feedback adds the heading."""
    return int(np.sum(np.abs(np.linalg.eigvals(T) - 1.0) < NEUTRAL_TOL))


def box_radius(pieces: LoopPieces, A: np.ndarray, B: np.ndarray, params: list[dict], sensors, h: float) -> np.ndarray:
    """The loop's spectral radius per call of each robot ``(A, B)`` (R, 6, 6), (R, 6, 2) at one
    constant true period ``h`` s, (R,)."""
    S = np.stack([sensor_matrix(p, sensors) for p in params])
    Phi, Gamma = zoh(A, B, h)
    return radius_per_call(transition(Phi, Gamma, S, pieces))


def envelope_radius(pieces: LoopPieces, A: np.ndarray, B: np.ndarray, params: list[dict], sensors) -> dict:
    """The loop's spectral radius per call for robots ``(A, B)`` (R, 6, 6), (R, 6, 2) with
    parameters ``params`` (R dicts) over the sensor model's timing envelope.

    Returns
    -------
    dict
        ``cases``: case -> worst radius over the robots (the ``fast`` and ``slow`` cases are the
        worst over a grid of constant periods from ``period_min`` to ``period`` and from
        ``period`` to ``period_max``); ``worst``, ``worst_case``, ``worst_robot`` (the index into
        the robots); ``nominal``: the first robot at the nominal period.
    """
    env = sensors.envelope
    S = np.stack([sensor_matrix(p, sensors) for p in params])
    cache: dict[float, np.ndarray] = {}

    def T_of(h: float) -> np.ndarray:
        if h not in cache:
            Phi, Gamma = zoh(A, B, h)
            cache[h] = transition(Phi, Gamma, S, pieces)
        return cache[h]

    cases, where = {}, {}
    for case in TIMING_CASES:
        base, over, every = case_periods(env, case)
        if case in ("fast", "slow"):
            grid = np.linspace(env["period"], base, _SLOW_GRID)[1:] if base != env["period"] else [base]
            rho = np.max([radius_per_call(T_of(float(h))) for h in grid], axis=0)
        else:
            rho = radius_per_call(T_of(base), T_of(over) if every else None, every)
        cases[case] = float(rho.max())
        where[case] = int(np.argmax(rho))
    worst_case = max(cases, key=cases.get)
    T0 = T_of(env["period"])[0]
    return {"cases": cases, "worst": cases[worst_case], "worst_case": worst_case,
            "worst_robot": where[worst_case], "nominal": float(radius_per_call(T0)), "neutral_modes": neutral_modes(T0)}

