"""Saturation (issue 20, item 5): the anti-windup of the generated ismc, sta and lqi laws, the
implicit super-twisting and the ISMC's surface-rate rule.

The anti-windup rule (``derive/laws/law.py``): the integrators' step is not taken when a channel of
``v = u + u_ff`` is beyond ``u_max`` and ``G dz`` (``G = du/dz``) pushes it further.  Here ``G``
is measured independently, by finite differences of the compiled law in ``z`` (a law without a
limit), and the rule is checked on the compiled law with the limit (for the implicit STA the rule's
``G`` is the stated ``M``, not the derivative).
"""

from __future__ import annotations

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.control import ControlLaw, DesignOptions, build
from twip_codegen.control.ismc import SURFACE_RATE_PER_PERIOD
from twip_codegen.model.native import control_step, controller_types
from twip_codegen.sim.metrics import sign_changes_per_s

DT = 1e-3


@pytest.fixture(scope="module")
def design():
    return twip.Plant("nxtway-gs", "physics-linear")


def _step(claw, x, z, reference=None):
    """One call of the compiled law from the internal state ``z`` (started)."""
    state = (controller_types()[1] * 1)()
    for i, v in enumerate(z):
        state[0].z[i] = v
    state[0].started = 1
    u, _, status, after = control_step(claw, x, state, reference=reference)
    assert status == 0
    return u, np.array([after[0].z[i] for i in range(claw.state_size)])


@pytest.mark.parametrize("name", ["ismc", "sta", "lqi"])
def test_integrators_are_held_exactly_when_a_saturated_motor_would_be_pushed_further(name, design):
    ctrl = build(name, design, DesignOptions(dt=DT))
    law = ctrl.law()
    free = ControlLaw(law.kind, law.constants, 1e12, law.dt)       # same law, no limit in reach
    rng = np.random.default_rng(5)
    held = taken = 0
    for _ in range(300):
        x = rng.normal(scale=[0.2, 0.5, 0.1, 1.0, 0.3, 1.0])
        z = rng.normal(scale=0.5, size=2)
        u_ff = rng.normal(scale=3.0, size=2)
        ref = np.concatenate([np.zeros(6), u_ff])
        v, z_free = _step(free, x, z, ref)     # the voltage asked for: law + feed-forward, no limit
        G = np.empty((2, 2))
        if name == "sta":
            # The stated direction of the implicit STA: M, the feed-through of w in u = -K x + M v.
            G[:] = law.M
        for j in range(2 if name != "sta" else 0):
            e = np.zeros(2)
            e[j] = 1e-6
            G[:, j] = (_step(free, x, z + e, ref)[0] - _step(free, x, z - e, ref)[0]) / 2e-6
        dv = G @ (z_free - z)
        beyond = np.abs(v) > law.u_max
        if np.any(beyond & (np.abs(dv) <= 1e-9 * (np.abs(G) @ np.abs(z_free - z)))):
            continue            # dv_i = 0 up to rounding (for the STA it can be 0 exactly): either way
        winding = np.any(beyond & (v * dv > 0))
        u, z_next = _step(law, x, z, ref)
        np.testing.assert_allclose(u, np.clip(v, -law.u_max, law.u_max), rtol=1e-12, atol=1e-12)
        if winding:
            np.testing.assert_array_equal(z_next, z)
            held += 1
        else:
            np.testing.assert_allclose(z_next, z_free, rtol=1e-12, atol=1e-15)
            taken += 1
    assert held > 20 and taken > 20, (held, taken)


def _pulse_survives(ctrl, volts, duration, t_end=4.0):
    n = int(round(t_end / DT))
    t = np.arange(n) * DT
    offset = np.zeros((n, 2))
    offset[(t >= 1.0) & (t < 1.0 + duration)] = volts
    res = twip.simulate(twip.Plant("nxtway-gs"), ctrl, [0, 0.1, 0, 0, 0, 0], t_end=t_end, dt=DT,
                        input_offset=offset)
    return not res.fell


@pytest.mark.parametrize("name, duration", [("ismc", 0.2), ("sta", 0.05)])
def test_sliding_modes_ride_out_a_minus_7_volt_pulse(name, duration, design):
    # Without the anti-windup both fell (issue 20: ISMC held 6.4 V for 0.2 s, STA 5.9 V for 50 ms).
    ctrl = build(name, design, DesignOptions(dt=DT, surface="robust"))
    assert _pulse_survives(ctrl, -7.0, duration)
    assert not _pulse_survives(ctrl, -16.0, duration)        # and the study can fail


def test_implicit_super_twisting_does_not_reverse_at_every_sample(design):
    # Explicit Euler: 497 reversals/s at 1 kHz, here without noise.
    ctrl = build("sta", design, DesignOptions(dt=DT, surface="robust"))
    res = twip.simulate(twip.Plant("nxtway-gs"), ctrl, [0, 0.1, 0, 0, 0, 0], t_end=5.0, dt=DT)
    assert not res.fell
    assert sign_changes_per_s(res.t, res.u) < 10


def test_ismc_surface_rate_rule_holds_the_voltage_box(design):
    for u_max in (8.0, 5.0, 4.0):
        for dt in (1e-3, 5e-3):
            ctrl = build("ismc", design, DesignOptions(dt=dt, u_max=u_max, surface="robust"))
            s = ctrl.smc
            edge = np.abs(s.M).sum(axis=1).max() * (ctrl.surface_rate * s.boundary_layer + s.reaching_gain)
            if ctrl.surface_rate > ctrl.integral_rate:      # above the floor the box holds
                assert edge <= u_max * (1 + 1e-12)
                assert ctrl.surface_rate <= SURFACE_RATE_PER_PERIOD / dt * (1 + 1e-12)
            else:
                assert ctrl.surface_rate == ctrl.integral_rate
