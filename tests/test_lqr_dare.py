"""The LQR and LQI designs (SciPy's discrete Riccati solver, no python-control at run time)
against python-control's ``dlqr`` on the preset and random physically consistent robots."""

from __future__ import annotations

import numpy as np
import pytest

control = pytest.importorskip("control")

import twip_codegen as twip  # noqa: E402
from twip_codegen.control.lqr import LQI, LQR, dlqr  # noqa: E402
from twip_codegen.control.smc_design import zoh  # noqa: E402
from twip_codegen.core.defaults import LQR_INTEGRAL_SCALE, LQR_STATE_SCALE  # noqa: E402

from .test_independent_physics import random_robot  # noqa: E402

RTOL = 1e-10


def _plants():
    rng = np.random.default_rng(24)
    robots = [twip.load_robot("nxtway-gs")] + [random_robot(rng, f"random{i}") for i in range(5)]
    return [twip.Plant(r, "physics-linear") for r in robots]


PLANTS = _plants()


def _close(ours, theirs):
    np.testing.assert_allclose(ours, theirs, rtol=RTOL, atol=RTOL * np.abs(theirs).max())


@pytest.mark.parametrize("plant", PLANTS, ids=[p.robot.name for p in PLANTS])
@pytest.mark.parametrize("dt", [1e-3, 4e-3, 2e-2])
def test_lqr_and_lqi_equal_python_control_dlqr(plant, dt):
    lqr = LQR(plant, dt)
    Phi, Gamma = zoh(*plant.linearize(), dt)
    K, P, z = control.dlqr(Phi, Gamma, lqr.Q, lqr.R)
    _close(lqr.K, K)
    _close(lqr.eigenvalues_z, np.sort_complex(np.asarray(z, complex)))
    _close(dlqr(Phi, Gamma, lqr.Q, lqr.R)[1], P)

    lqi = LQI(plant, dt)
    S = np.zeros((2, 6))
    S[0, 0] = S[1, 4] = 1.0
    Pa = np.block([[Phi, np.zeros((6, 2))], [dt * S, np.eye(2)]])
    Ga = np.vstack([Gamma, np.zeros((2, 2))])
    scale = np.array(LQR_STATE_SCALE + LQR_INTEGRAL_SCALE)
    Ka, _, za = control.dlqr(Pa, Ga, np.diag(1 / scale**2), lqi.R)
    _close(np.hstack([lqi.K, lqi.Ki]), Ka)
    _close(lqi.eigenvalues_z, np.sort_complex(np.asarray(za, complex)))


def test_dlqr_with_other_weights_equals_python_control():
    rng = np.random.default_rng(7)
    for plant in PLANTS[:3]:
        Phi, Gamma = zoh(*plant.linearize(), 5e-3)
        W = rng.standard_normal((6, 6))
        Q = W @ W.T + 1e-3 * np.eye(6)
        R = np.diag(rng.uniform(0.01, 10, 2))
        K, P, z = dlqr(Phi, Gamma, Q, R)
        Kc, Pc, zc = control.dlqr(Phi, Gamma, Q, R)
        _close(K, Kc)
        _close(P, Pc)
        _close(np.sort_complex(z), np.sort_complex(np.asarray(zc, complex)))
