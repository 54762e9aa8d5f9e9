"""The caltech-segway preset (issue 20, item 9): its numbers against the lumped planar model that
Molnar, Kiss, Ames and Orosz publish for the same robot (arXiv:2112.08445: m0 = 52.71 kg,
L = 0.169 m, J0 = 5.108 kg m^2, Km = 2 x 1.262 N m/V, R = 0.195 m, bt = 2 x 1.225 N s), and every
registered controller designed by its rules, without retuning, on it."""

from __future__ import annotations

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.control import DesignOptions, build, controller_names


@pytest.fixture(scope="module")
def robot():
    return twip.load_robot("caltech-segway")


def test_preset_reproduces_the_published_lumped_model(robot):
    p = robot.parameters
    m0 = p["body_mass"] + 2 * p["wheel_mass"] + 2 * p["wheel_inertia"] / p["wheel_radius"] ** 2
    J0 = p["body_pitch_inertia"] + p["body_mass"] * p["com_distance"] ** 2
    assert m0 == pytest.approx(52.71, abs=0.005)
    assert J0 == pytest.approx(5.108, abs=0.001)
    assert p["com_distance"] == pytest.approx(0.169, abs=0.001)      # 0.16845 in [S]
    assert p["wheel_radius"] == 0.195
    # The lumped motor: torque per volt Kt n / R and damping Kt Ke n^2 / R (per wheel).
    n, R = p["gear_ratio"], p["armature_resistance"]
    assert p["torque_constant"] * n / R == pytest.approx(1.262, abs=0.0005)
    damping = p["torque_constant"] * p["back_emf_constant"] * n ** 2 / R + p["motor_friction"]
    assert damping / p["wheel_radius"] == pytest.approx(1.225, abs=0.0005)     # b = bt/2 in N s
    assert robot.voltage_limit == 20.0


# nxtosek is left out: its gains are nxtOSEK's published numbers for the NXTway-GS (no design
# rule to apply to another robot); they do not hold this one (in `twip report --robot
# caltech-segway`'s 20 s run it falls).
@pytest.mark.parametrize("name", [n for n in controller_names() if n not in ("none", "nxtosek")])
def test_every_controller_holds_it_by_its_design_rule(name, robot):
    ctrl = build(name, twip.Plant(robot, "physics-linear"), DesignOptions(dt=1e-3, surface="robust"))
    res = twip.simulate(twip.Plant(robot, "physics"), ctrl, [0, 0.1, 0, 0, 0, 0], t_end=10.0)
    assert not res.fell
    assert np.max(np.abs(res.u)) <= robot.voltage_limit
    assert np.abs(res.x[-1, 2]) < 1e-2
