"""The numbers of the linear designs against independent computations (SciPy, python-control), on
the presets and on random physically consistent robots.

- the zero-order hold (``control/discrete.py``'s own expm) against ``scipy.signal.cont2discrete``;
- the sampled equivalent control ``K = (C Gamma)^-1 C (Phi - I)``, ``M = dt (C Gamma)^-1``: what it
  must do, ``C (Phi - Gamma K) = C`` (sigma held), and against its formula with SciPy's ZOH;
- the sampled sliding poles against the eigenvalues of ``Phi - Gamma K`` other than the two at 1;
- the LQR and LQI gains against ``control.dlqr`` on the ZOH model built here, with Bryson's
  weights as the docstrings state them; their closed-loop poles ``s`` with ``exp(s dt) = z``.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
from scipy.signal import cont2discrete

import twip_codegen as twip
from twip_codegen.control import DesignOptions, build
from twip_codegen.control.discrete import sampled_gains, sliding_poles_sampled, zoh
from twip_codegen.core.defaults import LQR_INTEGRAL_SCALE, LQR_STATE_SCALE

from .test_independent_physics import random_robot

DT = 0.004


def _plants():
    rng = np.random.default_rng(370)
    out = [twip.Plant("nxtway-gs", "physics-linear")]
    for i in range(4):
        out.append(twip.Plant(random_robot(rng, f"random{i}"), "physics-linear"))
    return out


PLANTS = _plants()


def _zoh(A, B, dt):
    Phi, Gamma, *_ = cont2discrete((A, B, np.eye(len(A)), np.zeros((len(A), B.shape[1]))), dt, method="zoh")
    return Phi, Gamma


@pytest.mark.parametrize("k", range(len(PLANTS)))
@pytest.mark.parametrize("dt", [0.001, 0.004, 0.02])
def test_zoh_equals_scipys(k, dt):
    A, B = PLANTS[k].linearize()
    Phi, Gamma = zoh(A, B, dt)
    P2, G2 = _zoh(A, B, dt)
    np.testing.assert_allclose(Phi, P2, rtol=1e-11, atol=1e-13 * np.abs(P2).max())
    np.testing.assert_allclose(Gamma, G2, rtol=1e-11, atol=1e-13 * np.abs(G2).max())


@pytest.mark.parametrize("k", range(len(PLANTS)))
def test_sampled_equivalent_control_and_sliding_poles(k):
    plant = PLANTS[k]
    A, B = plant.linearize()
    rng = np.random.default_rng(k)
    C = np.zeros((2, 6))
    C[0, :4] = rng.uniform(0.2, 2.0, 4) * np.array([1, 1, 10, 1])
    C[1, 4:] = rng.uniform(0.2, 2.0, 2)
    Phi, Gamma = _zoh(A, B, DT)
    K, M = sampled_gains(C, Phi, Gamma, DT)
    CG = C @ Gamma
    np.testing.assert_allclose(K, np.linalg.inv(CG) @ C @ (Phi - np.eye(6)), rtol=1e-9,
                               atol=1e-9 * np.abs(K).max())
    np.testing.assert_allclose(M, DT * np.linalg.inv(CG), rtol=1e-9, atol=1e-9 * np.abs(M).max())
    np.testing.assert_allclose(C @ (Phi - Gamma @ K), C, rtol=0, atol=1e-9 * np.abs(C).max())
    z = sliding_poles_sampled(C, K, A, B, DT)
    eig = np.linalg.eigvals(Phi - Gamma @ K)
    near_one = np.argsort(np.abs(eig - 1))[:2]
    assert np.all(np.abs(eig[near_one] - 1) < 1e-6)
    rest = np.sort_complex(np.delete(eig, near_one))
    np.testing.assert_allclose(np.sort_complex(z), rest, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("k", range(len(PLANTS)))
@pytest.mark.parametrize("speed", [1.0, 0.4])
def test_lqr_gain_and_poles_against_python_control(k, speed):
    plant = PLANTS[k]
    lqr = build("lqr", plant, DesignOptions(dt=DT, speed=speed))
    A, B = plant.linearize()
    Phi, Gamma = _zoh(A, B, DT)
    u_max = plant.robot.voltage_limit
    Q = np.diag(speed**2 / np.array(LQR_STATE_SCALE) ** 2)
    K, _, z = control.dlqr(Phi, Gamma, Q, np.eye(2) / u_max**2)
    np.testing.assert_allclose(lqr.K, K, rtol=1e-7, atol=1e-9 * np.abs(K).max())
    np.testing.assert_allclose(np.sort_complex(lqr.eigenvalues_z), np.sort_complex(z), rtol=1e-7, atol=1e-10)
    # the poles in 1/s are log(z) / dt: exp(s dt) gives z back (z near 0 or negative: any branch)
    np.testing.assert_allclose(np.sort_complex(np.exp(lqr.eigenvalues * DT)), np.sort_complex(z.astype(complex)),
                               rtol=1e-7, atol=1e-10)
    assert lqr.u_max == u_max


@pytest.mark.parametrize("k", range(len(PLANTS)))
@pytest.mark.parametrize("integral", [1.0, 8.0])
def test_lqi_gains_against_python_control(k, integral):
    plant = PLANTS[k]
    lqi = build("lqi", plant, DesignOptions(dt=DT, integral=integral))
    A, B = plant.linearize()
    Phi, Gamma = _zoh(A, B, DT)
    S = np.zeros((2, 6))
    S[0, 0] = S[1, 4] = 1.0
    Pa = np.block([[Phi, np.zeros((6, 2))], [DT * S, np.eye(2)]])
    Ga = np.vstack([Gamma, np.zeros((2, 2))])
    scale = np.array(list(LQR_STATE_SCALE) + [s * integral for s in LQR_INTEGRAL_SCALE])
    Ka, _, z = control.dlqr(Pa, Ga, np.diag(1 / scale**2), np.eye(2) / plant.robot.voltage_limit**2)
    np.testing.assert_allclose(lqi.K, Ka[:, :6], rtol=1e-7, atol=1e-9 * np.abs(Ka).max())
    np.testing.assert_allclose(lqi.Ki, Ka[:, 6:], rtol=1e-7, atol=1e-9 * np.abs(Ka).max())
    np.testing.assert_allclose(np.sort_complex(lqi.eigenvalues_z), np.sort_complex(z), rtol=1e-7, atol=1e-10)


@pytest.mark.parametrize("k", range(3))
def test_super_twisting_gains_follow_levants_rule(k):
    """``L_i = sum_j |(CB)_ij| u_max lambda`` (lambda the slowest sliding pole's |Re|),
    ``k1 = 1.5 sqrt(L / G_min)``, ``k2 = 1.1 L``; the designed surface has no box (G_min = 1)."""
    plant = PLANTS[k]
    sta = build("sta", plant, DesignOptions(dt=DT, surface="designed"))
    smc = build("smc", plant, DesignOptions(dt=DT, surface="designed"))
    np.testing.assert_array_equal(sta.C, smc.C)
    A, B = plant.linearize()
    lam = np.min(np.abs(np.real(np.linalg.eigvals(_restricted(smc.C, A - B @ smc.K)))))
    L = np.abs(smc.C @ B).sum(axis=1) * plant.robot.voltage_limit * lam
    np.testing.assert_allclose(sta.L, L, rtol=1e-6)
    np.testing.assert_allclose(sta.root_gain, 1.5 * np.sqrt(L), rtol=1e-6)
    np.testing.assert_allclose(sta.integral_gain, 1.1 * L, rtol=1e-6)


def _restricted(C, Acl):
    """The continuous loop on ``C x = 0`` (the sliding poles), from SciPy's null space."""
    from scipy.linalg import null_space
    N = null_space(C)
    return N.T @ Acl @ N
