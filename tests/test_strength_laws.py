"""Every compiled control law against our own numpy implementation of its stated equation, over a
run of random states with a reference, its integrators and its anti-windup included; the implicit
super-twisting step against an independent root solve (SciPy's ``brentq``) of its implicit equation.

The statements (``derive/laws/*.py``, the C wrapper of ``generated/c/twip.c``): the law acts on
``e = x - x_ref``, its value plus the feed-forward ``u_ff`` is checked and saturated,
``u = clip(law(e) + u_ff, -u_max, u_max)``; a law with state takes its step unless some motor
``i`` is beyond ``u_max`` (``|v_i| > u_max``, ``v = law(e) + u_ff``) and the step would push it
further (``v_i dv_i > 0``, ``dv = G (z_next - z)``, ``G = du/dz``), the whole state then held.

- linear: ``u = -K e``;
- smc (15)-(23): ``sigma = C e``, ``u = -K e - M rho sigma / (|sigma| + delta)``;
- lqi: ``u = -K e - Ki z``, ``z_next = z + dt [e_Xr, e_delta]``, ``z(0) = 0``, ``G = -Ki``;
- ismc: ``s = C e``, ``sigma = s + z``, ``u = -K e - M Lambda s - M (H sigma + rho sigma/(|sigma|+delta))``,
  ``z_next = z + dt Lambda s``, ``z(0) = -C e(0)``, ``G = -M (H + rho diag(delta / (|sigma_i|+delta)^2))``;
- sta (implicit, Brogliato-Polyakov-Efimov 2020): ``s = sigma + dt (-k1 |s|^(1/2) sign(s) + w_next)``,
  ``w_next = w - dt k2 xi``, ``xi in Sgn(s)``; ``v = (s - sigma) / dt``, ``u = -K e + M v``, ``G = M``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

import twip_codegen as twip
from twip_codegen.control import DesignOptions, build
from twip_codegen.model.native import control_step

DT = 0.004
STEPS = 120
TOL = 1e-9          # V, and sigma units: rounding only (the law's operations in another order)


@pytest.fixture(scope="module")
def design():
    return twip.Plant("nxtway-gs", "physics-linear")


def _sta_step(sigma, w, k1, k2, h):
    """One channel: ``(v, w_next)`` from a root solve of the implicit equation in ``s``."""
    def F(s):                    # s - sigma - h (-k1 sqrt|s| sign s + w - h k2 sign s), for s != 0
        return s - sigma - h * w + h * k1 * math.sqrt(abs(s)) * math.copysign(1, s) + h * h * k2 * math.copysign(1, s)
    tiny = 1e-300
    if F(tiny) > 0 and F(-tiny) < 0:          # no root off zero: s = 0, xi from 0 = a - h^2 k2 xi
        s, xi = 0.0, (sigma + h * w) / (h * h * k2)
    else:
        lo, hi = (tiny, 1.0) if F(tiny) <= 0 else (-1.0, -tiny)
        while F(lo) * F(hi) > 0:
            lo, hi = (lo, hi * 2) if lo > 0 else (lo * 2, hi)
        s = brentq(F, lo, hi, xtol=1e-300, rtol=4 * np.finfo(float).eps, maxiter=500)
        xi = math.copysign(1, s)
    w_next = w - h * k2 * xi
    return (s - sigma) / h, w_next


def _law(kind, p, e, z, dt, started):
    """``(u_raw, sigma, z_next, G)``: the law's value before the feed-forward and the limit."""
    if kind == "linear":
        return -p["K"] @ e, np.zeros(2), None, None
    C, K, M = p.get("C"), p["K"], p.get("M")
    if kind == "smc":
        sigma = C @ e
        return -K @ e - M @ (p["reaching_gain"] * sigma / (np.abs(sigma) + p["boundary_layer"])), sigma, None, None
    if kind == "lqi":
        z = np.zeros(2) if not started else z
        return -K @ e - p["Ki"] @ z, np.zeros(2), z + dt * e[[0, 4]], -p["Ki"]
    if kind == "ismc":
        s = C @ e
        z = -s if not started else z
        sigma = s + z
        lam, H = np.diag(p["integral_rate"]), np.diag(p["surface_rate"])
        rho, delta = p["reaching_gain"], p["boundary_layer"]
        u = -K @ e - M @ lam @ s - M @ (H @ sigma + rho * sigma / (np.abs(sigma) + delta))
        G = -M @ (H + rho * np.diag(delta / (np.abs(sigma) + delta) ** 2))
        return u, sigma, z + dt * lam @ s, G
    if kind == "sta":
        sigma = C @ e
        z = np.zeros(2) if not started else z
        steps = [_sta_step(sigma[i], z[i], p["root_gain"][i], p["integral_gain"][i], dt) for i in range(2)]
        v = np.array([s[0] for s in steps])
        return -K @ e + M @ v, sigma, np.array([s[1] for s in steps]), M
    raise AssertionError(kind)


def _ours(law, xs, refs, rule_with_feed_forward=True):
    """Our run of ``law`` over states ``xs`` (n, 6) with references ``refs`` (n, 8) (False: the
    anti-windup judges the law's voltage alone, a wrong rule the tests must tell apart)."""
    p, u_max, dt = law.constants, law.u_max, law.dt
    z, started, out, sigmas = np.zeros(2), False, [], []
    for x, r in zip(xs, refs):
        e = x - r[:6]
        raw, sigma, z_next, G = _law(law.kind, p, e, z, dt, started)
        if law.kind in ("ismc",) and not started:
            z = -(p["C"] @ e)
        v = raw + r[6:]
        if z_next is not None:
            dv = G @ (z_next - (z if started or law.kind == "ismc" else np.zeros(2)))
            judged = v if rule_with_feed_forward else raw
            held = np.any((np.abs(judged) > u_max) & (judged * dv > 0))
            z = z if held else z_next
        started = True
        out.append(np.clip(v, -u_max, u_max))
        sigmas.append(sigma)
    return np.array(out), np.array(sigmas)


def _theirs(law, xs, refs):
    state, us, sigmas = None, [], []
    for x, r in zip(xs, refs):
        u, sigma, status, state = control_step(law, x, state, r)
        assert status == 0
        us.append(u)
        sigmas.append(sigma)
    return np.array(us), np.array(sigmas)


def _run(seed: int, scale: float):
    rng = np.random.default_rng(seed)
    # a wandering state (integrators accumulate) and a reference with feed-forward
    xs = np.cumsum(rng.normal(0, 1, (STEPS, 6)) * np.array([0.002, 0.01, 0.002, 0.02, 0.004, 0.02]), axis=0)
    xs += rng.normal(0, 1, (STEPS, 6)) * np.array([0.001, 0.01, 0.002, 0.05, 0.002, 0.05])
    refs = np.zeros((STEPS, 8))
    refs[:, 0] = np.cumsum(np.full(STEPS, 0.02 * DT))
    refs[:, 1] = 0.02
    refs[:, 4] = np.cumsum(np.full(STEPS, -0.03 * DT))
    refs[:, 5] = -0.03
    refs[:, 6:] = rng.uniform(-0.5, 0.5, 2)
    return xs * scale, refs


@pytest.mark.parametrize("name", ["lqr", "smc", "lqi", "ismc", "sta", "smc-linear"])
@pytest.mark.parametrize("scale", [0.3, 6.0])          # inside the limit; saturating (the anti-windup)
def test_compiled_law_equals_its_stated_equation_over_a_run(design, name, scale):
    ctrl = build(name, design, DesignOptions(dt=DT, surface="designed"))
    law = ctrl.law()
    for seed in (1, 2):
        xs, refs = _run(seed, scale)
        u, sigma = _theirs(law, xs, refs)
        want_u, want_sigma = _ours(law, xs, refs)
        np.testing.assert_allclose(u, want_u, rtol=1e-9, atol=TOL, err_msg=f"{name} u")
        if law.kind in ("smc", "sta"):
            np.testing.assert_allclose(sigma, want_sigma, rtol=1e-9, atol=TOL, err_msg=f"{name} sigma")
        if scale > 1:
            assert np.any(np.abs(u) == law.u_max), "the saturating run must reach the limit"
        else:
            assert np.mean(np.abs(u) < law.u_max) > 0.9, "the run inside the limit must stay mostly inside it"


def test_implicit_super_twisting_across_its_cases(design):
    """Both cases of the implicit step (on the surface within ``dt^2 k2``, and off it on either
    side), over states chosen near the edge ``|sigma + dt w| = dt^2 k2``: the compiled law's u and
    its next call against the root solve; with a unit surface and no K so that v is seen bare."""
    sta = build("sta", design, DesignOptions(dt=DT, surface="designed")).law()
    k1, k2 = sta.root_gain, sta.integral_gain
    C = np.zeros((2, 6))
    C[0, 0] = C[1, 4] = 1.0
    law = twip.ControlLaw("sta", {"C": C, "K": np.zeros((2, 6)), "M": np.eye(2), "root_gain": k1,
                                  "integral_gain": k2}, 1e6, DT)
    rng = np.random.default_rng(4)
    edge = DT**2 * k2
    cases = 0
    for _ in range(300):
        factor = rng.choice([rng.uniform(0, 0.999), rng.uniform(1.001, 1.2), rng.uniform(1.2, 1e4)])
        sigma = factor * edge * rng.choice([-1, 1], 2)
        x = np.zeros(6)
        x[0], x[4] = sigma
        u, _, status, state = control_step(law, x)            # w = 0: a = sigma
        want = np.array([_sta_step(sigma[i], 0.0, k1[i], k2[i], DT)[0] for i in range(2)])
        np.testing.assert_allclose(u, want, rtol=1e-9, atol=1e-12 * np.max(np.abs(want)) + 1e-15)
        w1 = np.array([_sta_step(sigma[i], 0.0, k1[i], k2[i], DT)[1] for i in range(2)])
        x2 = x * rng.uniform(-1, 1)
        u2, _, _, _ = control_step(law, x2, state)
        want2 = np.array([_sta_step(x2[[0, 4]][i], w1[i], k1[i], k2[i], DT)[0] for i in range(2)])
        np.testing.assert_allclose(u2, want2, rtol=1e-9, atol=1e-12 * np.max(np.abs(want2)) + 1e-15)
        cases += int(np.any(np.abs(sigma) <= edge)) + 2 * int(np.any(np.abs(sigma) > edge))
    assert cases > 300


def test_nxtoseks_full_state_law_is_its_published_feedback_on_wheel_angle_and_pitch(design):
    """nxtOSEK's volts ``K_F (ref - [theta, psi, theta_dot, psi_dot]) + K_I int(theta_ref - theta)``
    with ``theta = Xr / r`` (the wheels' mean angle) over a run on the full state, its integral
    our own sum; the turn gain from the linear model's yaw row (delta_dot = -B6 dV / A66 for
    K_PHIDOT % differential of the NXT's 8 V full scale)."""
    K_F, K_I, K_PHIDOT = np.array([-0.870303, -31.9978, -1.1566, -2.78873]), -0.44721, 25.0
    ctrl = build("nxtosek", design, DesignOptions(dt=DT))
    law = ctrl.law()
    r = design.robot.parameters["wheel_radius"]
    xs, _ = _run(7, 0.3)
    state, integral = None, 0.0
    for x in xs:
        u, _, status, state = control_step(law, x, state)
        theta = x[0] / r
        want = -(K_F @ np.array([theta, x[2], x[1] / r, x[3]])) + K_I * -integral
        np.testing.assert_allclose(u, np.clip([want, want], -law.u_max, law.u_max), rtol=1e-12, atol=1e-12)
        integral += DT * theta
    A, B = design.linearize()
    dv = K_PHIDOT / 100 * (0.001089 * 8000 - 0.625)
    assert ctrl.turn_gain == pytest.approx(abs((B[5, 0] - B[5, 1]) * dv / A[5, 5]), rel=1e-12)


@pytest.mark.parametrize("u_ff", [0.3, -0.3])
def test_anti_windup_judges_the_voltage_with_the_feed_forward(u_ff):
    """States that put the law's own voltage just inside the limit and the voltage asked of the
    plant (with the feed-forward) just beyond it, or the reverse, then states well inside it
    (where the integrals show in the voltage): the integrators are held exactly when
    ``|u + u_ff| > u_max`` and the step pushes further (our run of the rule decides)."""
    K = np.zeros((2, 6))
    K[:, 0] = -100.0
    Ki = np.array([[-50.0, 0.0], [-50.0, 0.0]])
    law = twip.ControlLaw("lqi", {"K": K, "Ki": Ki}, 8.0, DT)
    rng = np.random.default_rng(9)
    xs = np.zeros((STEPS, 6))
    xs[:, 0] = rng.uniform(0.077, 0.083, STEPS) * np.sign(u_ff)      # u = 100 Xr: 7.7 to 8.3 V
    xs[STEPS // 2:, 0] = 0.01 * np.sign(u_ff)      # then inside the limit: the integrals show in u
    refs = np.zeros((STEPS, 8))
    refs[:, 6:] = u_ff
    u, _ = _theirs(law, xs, refs)
    want, _ = _ours(law, xs, refs)
    np.testing.assert_allclose(u, want, rtol=1e-12, atol=1e-12)
    wrong, _ = _ours(law, xs, refs, rule_with_feed_forward=False)
    assert np.abs(want - wrong).max() > 0.1           # the run tells the two rules apart
