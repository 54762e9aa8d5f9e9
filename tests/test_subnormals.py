"""Long runs do not slow down from subnormal numbers (issue 13 part 5).

The C batch loop flushes subnormals to zero (``csrc/runtime.c``: MXCSR FTZ/DAZ on x86, FPCR.FZ on
AArch64) and restores the caller's mode.  Timing is measured by hand (see the commit and the
report), not asserted; these tests check what the flush may and may not change: results differ
from IEEE gradual underflow by less than 1e-300 in absolute value (subnormals are below
2.3e-308, and the flushed tail stays near the subnormal range), no subnormal survives in the
output, and numpy keeps gradual underflow after a simulation.
"""

from __future__ import annotations

import platform

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.control import LQR
from twip_codegen.sim.simulate import simulate

TINY = np.finfo(float).tiny          # smallest normal double, 2.2e-308
FLUSHING = platform.machine().lower() in ("x86_64", "amd64", "i686", "i386", "aarch64", "arm64")


def _stepwise(plant, ctrl, x0, n_steps, dt):
    """The same closed loop on the linear plant in numpy (RK4 with u held), outside the flushed
    C loop: IEEE gradual underflow throughout."""
    A, B = plant.linearize()
    law = ctrl.law()
    x = np.array(x0, float)
    xs = [x.copy()]
    for _ in range(n_steps):
        Bu = B @ np.clip(-law.K @ x, -law.u_max, law.u_max)
        k1 = A @ x + Bu
        k2 = A @ (x + dt / 2 * k1) + Bu
        k3 = A @ (x + dt / 2 * k2) + Bu
        k4 = A @ (x + dt * k3) + Bu
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        xs.append(x.copy())
    return np.array(xs)


@pytest.fixture(scope="module")
def loop():
    plant = twip.Plant("nxtway-gs", "physics-linear")
    ctrl = LQR(plant)
    # A state that starts near the bottom of the normal range enters the subnormal range within
    # seconds, as a long run's tail does after a thousand seconds.
    x0 = [0.0, 1e-305, 1e-306, 0.0, 0.0, 1e-305]
    n, dt = 10000, 1e-3
    return simulate(plant, ctrl, x0, t_end=n * dt, dt=dt), _stepwise(plant, ctrl, x0, n, dt)


def test_flushing_changes_results_by_less_than_1e300(loop):
    batched, stepwise = loop
    assert np.any((stepwise != 0) & (np.abs(stepwise) < TINY)), "the reference never went subnormal"
    np.testing.assert_allclose(batched.x, stepwise, rtol=0, atol=1e-300)


@pytest.mark.skipif(not FLUSHING, reason="subnormals are flushed on x86 and AArch64 only")
def test_no_subnormal_survives_the_batched_loop(loop):
    batched, _ = loop
    x = batched.x
    assert not np.any((x != 0) & (np.abs(x) < TINY))


def test_gradual_underflow_is_restored_after_a_simulation(loop):
    a = np.array([1e-300])
    assert (a * 1e-10)[0] != 0.0 and (a * 1e-10)[0] < TINY     # numpy still has subnormals


@pytest.mark.skipif(not FLUSHING, reason="subnormals are flushed on x86 and AArch64 only")
def test_every_worker_thread_flushes_subnormals():
    # MXCSR / FPCR are per thread: each worker must set the flush itself.  Eight copies of the
    # decaying run on three threads: every copy, whichever thread ran it, is free of subnormals
    # and equals the one-thread run.
    plant = twip.Plant("nxtway-gs", "physics-linear")
    ctrl = LQR(plant)
    x0 = np.tile([0.0, 1e-305, 1e-306, 0.0, 0.0, 1e-305], (8, 1))
    threaded = simulate(plant, ctrl, x0, t_end=5.0, threads=3)
    single = simulate(plant, ctrl, x0[0], t_end=5.0, threads=1)
    assert not np.any((threaded.x != 0) & (np.abs(threaded.x) < TINY))
    for x in threaded.x:
        np.testing.assert_array_equal(x, single.x)
    a = np.array([1e-300])
    assert (a * 1e-10)[0] != 0.0       # the calling thread's mode is restored
