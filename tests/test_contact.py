"""The wheels' normal forces and friction need of physics-3d (generated from
derive/model3d.py contact_expressions) against independent balances written here by hand:

- at rest upright, each wheel carries half the weight, ``(Mp/2 + Mw) g``;
- in a steady turn (speed ``v``, yaw rate ``w``, lean constant), vertical momentum gives
  ``N_L + N_R = (Mp + 2 Mw) g`` and the roll balance about the axle's midpoint
  ``N_R - N_L = 2 v w (Mp (l cos theta_p + r) + 2 Mw r + 2 Jw/r) / D`` (centrifugal load transfer
  plus the spinning wheels' gyroscopic moment; the left wheel is the inner one of a left turn);
  the lateral force is the centripetal ``(Mp + 2 Mw) v w``, split in proportion to ``N_i``.
"""

from __future__ import annotations

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.control import DesignOptions, build
from twip_codegen.model.contact import contact_forces
from twip_codegen.model.robot import Robot, validate_parameters


def _robots():
    base = twip.load_robot("nxtway-gs")
    rng = np.random.default_rng(23)
    out = [base, twip.load_robot("caltech-segway")]
    for _ in range(3):
        params = {k: v * (1 + 0.3 * rng.uniform(-1, 1)) if k not in ("gravity", "gear_ratio") else v
                  for k, v in base.parameters.items()}
        out.append(Robot("random", validate_parameters(params, "random robot"), base.voltage_limit))
    return out


@pytest.mark.parametrize("robot", _robots(), ids=lambda r: r.name)
def test_each_wheel_carries_half_the_weight_at_rest(robot):
    p = robot.parameters
    normal, friction = contact_forces(twip.Plant(robot, "physics-3d"), np.zeros((1, 6)), np.zeros((1, 2)))
    np.testing.assert_allclose(normal[0], (p["body_mass"] / 2 + p["wheel_mass"]) * p["gravity"], rtol=1e-12)
    np.testing.assert_allclose(friction[0], 0.0, atol=1e-12)


@pytest.mark.parametrize("name, v, w", [("nxtway-gs", 0.3, 2.0), ("nxtway-gs", 0.2, -3.0),
                                         ("caltech-segway", 1.0, 1.0)])
def test_steady_turn_normal_forces_follow_the_moment_balance(name, v, w):
    robot = twip.load_robot(name)
    p = robot.parameters
    ctrl = build("lqr", twip.Plant(robot, "physics-linear"), DesignOptions(dt=1e-3))
    t = np.arange(12001) * 1e-3
    plant = twip.Plant(robot, "physics-3d")
    res = twip.simulate(plant, ctrl, np.zeros(6), t_end=12.0, v_ref=v * np.clip(t / 2, 0, 1),
                        yaw_rate_ref=w * np.clip(t - 2, 0, 1))
    assert not res.fell
    x, u = res.x[-1], res.u[-1]
    xdot = plant(0.0, x, u)
    assert np.max(np.abs(xdot[[1, 3, 5]])) < 1e-6                  # a steady turn
    speed, rate, lean = x[1], x[5], x[2]
    Mp, Mw, g, arm, r, D, Jw = (p[k] for k in ("body_mass", "wheel_mass", "gravity", "com_distance",
                                              "wheel_radius", "track_width", "wheel_inertia"))
    total = (Mp + 2 * Mw) * g
    transfer = 2 * speed * rate * (Mp * (arm * np.cos(lean) + r) + 2 * Mw * r + 2 * Jw / r) / D
    normal, friction = contact_forces(plant, x[None], u[None])
    np.testing.assert_allclose(normal[0], [(total - transfer) / 2, (total + transfer) / 2], rtol=1e-6)
    # The lateral share of each contact is the centripetal force over the weight: a lower bound
    # of the friction it needs (the traction adds to it).
    lateral = (Mp + 2 * Mw) * speed * rate / total
    assert np.all(friction[0] >= abs(lateral) * (1 - 1e-6))
    assert np.all(friction[0] <= abs(lateral) * 1.5 + 0.01)


def test_a_turn_that_lifts_a_wheel_fails_the_turn_rate_table():
    from twip_codegen.sim.driving import turn_tracked
    robot = twip.load_robot("nxtway-gs")
    plant = twip.Plant(robot, "physics-3d")
    ctrl = build("lqr", twip.Plant(robot, "physics-linear"), DesignOptions(dt=1e-3))
    t = np.arange(7001) * 1e-3
    res = twip.simulate(plant, ctrl, np.zeros(6), t_end=7.0, v_ref=0.3 * np.clip(t / 2, 0, 1),
                        yaw_rate_ref=2.0 * np.clip(t - 2, 0, 1))
    assert turn_tracked(res, 2.0, 7.0, plant) == (True, None)
    lifted = res.__class__(res.t, res.x.copy(), res.u, res.sigma, res.fell, res.fall_time, res.status,
                           res.reference)
    lifted.x[3000:, 1] = 40.0            # an impossible speed in the turn: the inner wheel lifts
    normal, _ = contact_forces(plant, lifted.x[3000:3001], lifted.u[3000:3001])
    assert normal[0, 0] <= 0
    assert turn_tracked(lifted, 2.0, 7.0, plant) == (False, "lifts")


def test_a_turn_that_stays_up_but_lags_is_not_tracked():
    # The robust SMC asked for 8 rad/s at 0.3 m/s stays up but turns slower, a motor at its limit.
    from twip_codegen.sim.driving import turn_tracked
    robot = twip.load_robot("nxtway-gs")
    plant = twip.Plant(robot, "physics-3d")
    ctrl = build("smc", twip.Plant(robot, "physics-linear"), DesignOptions(dt=1e-3, surface="robust"))
    t = np.arange(7001) * 1e-3
    res = twip.simulate(plant, ctrl, np.zeros(6), t_end=7.0, v_ref=0.3 * np.clip(t / 2, 0, 1),
                        yaw_rate_ref=8.0 * np.clip(t - 2, 0, 1))
    assert not res.fell
    late = t >= 4.0
    assert np.max(np.abs(res.x[late, 5] - 8.0)) > 0.05 * 8.0          # by hand: it lags
    assert turn_tracked(res, 8.0, 7.0, plant) == (False, "error")
