"""The super-twisting gains against the robust surface's parameter box (issue 20).

``control/sta.py`` scales the Levant pair by the box's input-gain ratio ``G``; here ``G`` is
computed again, independently, from fresh robots of the box (their own zero-order-hold input
matrices), and the pair is checked on each of them.  The samples of the 1000-robot study that the
nominal rule left in a saturated limit cycle are run to their settling.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

import twip_codegen as twip
from twip_codegen.control import DesignOptions, build
from twip_codegen.control.smc_design import FIXED
from twip_codegen.model.robot import Robot, validate_parameters
from twip_codegen.studies.robustness import Study, run_batch

from .test_controllers import _random_robot

SPREAD = 0.2


def _gamma(robot, dt):
    A, B = twip.Plant(robot, "physics-linear").linearize()
    return expm(np.block([[A, B], [np.zeros((2, 8))]]) * dt)[:6, 6:]


def _fresh(rng, base):
    params = {k: v * (1 + SPREAD * rng.uniform(-1, 1)) if k not in FIXED else v
              for k, v in base.parameters.items()}
    return Robot("fresh", validate_parameters(params, "fresh robot"), base.voltage_limit)


@pytest.mark.parametrize("which", range(3))
def test_levant_pair_holds_on_every_fresh_robot_of_the_box(which):
    rng = np.random.default_rng(23 + which)
    base = twip.load_robot("nxtway-gs")
    nominal = base if which == 0 else _random_robot(rng, base)
    ctrl = build("sta", twip.Plant(nominal, "physics-linear"), DesignOptions(dt=1e-3, spread=SPREAD))
    CG = ctrl.C @ _gamma(nominal, ctrl.dt)
    L0 = np.abs(ctrl.C @ ctrl.B).sum(axis=1) * ctrl.perturbation_rate   # the nominal robot's |f_dot|
    G = np.array([np.diag(ctrl.C @ _gamma(_fresh(rng, nominal), ctrl.dt) @ np.linalg.inv(CG))
                  for _ in range(40)])                                   # (40, 2)
    assert G.min() > 0
    # w' = G w: each robot runs the super-twisting algorithm with gains G k1, G k2, against its own
    # perturbation f = G CB d, |f_dot| <= G L0: the Levant pair on each robot
    assert np.all(G * ctrl.root_gain >= 1.5 * np.sqrt(G * L0) * (1 - 1e-9)), (G.min(), ctrl.gain_range)
    assert np.all(G * ctrl.integral_gain >= 1.1 * G * L0 * (1 - 1e-9)), (G.min(), ctrl.gain_range)
    # and the nominal rule (G ignored) would not hold on them: the test can fail
    assert np.any(G * 1.5 * np.sqrt(L0) < 1.5 * np.sqrt(G * L0))


def test_the_study_samples_of_the_old_limit_cycle_settle():
    # twip robustness --samples 1000 --spread 0.2 --seed 11: samples 101 and 378 stayed up in a
    # 3 s limit cycle at the voltage limit under the nominal gains; both settle within 10 s now.
    robot = twip.load_robot("nxtway-gs")
    study = Study(samples=1000, spread=SPREAD, seed=11, t_end=10.0, rate=1000.0)
    ctrl = build("sta", twip.Plant(robot, "physics-linear"),
                 DesignOptions(dt=1.0 / study.rate, spread=study.spread, x0=tuple(study.x0)))
    for out in run_batch(robot, study, {"sta": ctrl.law()}, [101, 378]):
        assert not out["sta"]["fell"], out["sample"]
        assert out["sta"]["settled"], (out["sample"], out["sta"])
        assert max(out["sta"]["position_settling_time"], out["sta"]["angle_settling_time"]) < 10.0
