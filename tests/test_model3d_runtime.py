"""``physics-3d`` through the generated C and the runtime: compiled vs SymPy, float vs double,
energy, reduction to ``physics``, linearisation, and the steady-turn lean of a simulated robot.

The references are independent of the code under test: the SymPy expressions of
``derive/model3d.py`` (the C is translated from them by CasADi, then compiled), Kane's method
(``derive/kane3d.py``) for the energy, the hand-written energy of
``tests/test_independent_physics.py`` for ``physics``, and the moment balance of a steady turn
written by hand in ``tests/test_model3d.py``.
"""

from __future__ import annotations

import ctypes
from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

import twip_codegen as twip
from derive import model3d, parameters3d
from derive.eliminate import X
from derive.kane3d import kane_model
from derive.symbols import PARAMETERS
from twip_codegen.control import ControlLaw
from twip_codegen.model.native import PLANT_KINDS, as_double_ptr, library
from twip_codegen.model.plant import Plant
from twip_codegen.model.robot import Robot

from . import test_independent_physics as independent
from .ccompile import link_shim
from .test_model3d import predicted_lean, random_robot

KEYS = [p.key for p in PARAMETERS]
NXTWAY = twip.load_robot("nxtway-gs")


def random_points(seed: int, n: int):
    """``n`` random (robot vector, state, input, disturbance), robots as in test_model3d."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        robot = random_robot(rng)
        p = np.array([parameters3d.with_defaults(robot)[k] for k in KEYS])
        x = rng.uniform([-1, -2, -1.5, -5, -np.pi, -5], [1, 2, 1.5, 5, np.pi, 5])
        yield p, x, rng.uniform(-8, 8, 2), rng.uniform(-1, 1, 3)


def compiled_3d(p, x, u, d) -> np.ndarray:
    out = np.zeros(6)
    library().twip_rt_dynamics(PLANT_KINDS["physics-3d"], 1,
                               *(as_double_ptr(np.ascontiguousarray(a, dtype=float)) for a in (p, x, u, d)),
                               as_double_ptr(out))
    return out


def test_compiled_3d_dynamics_agree_with_sympy_at_random_robots_and_states():
    sympy_rhs = model3d._rhs_function()
    for p, x, u, d in random_points(21, 500):
        want = np.asarray(sympy_rhs(x, u, d, p), dtype=float).ravel()
        # Relative 1e-10 of each entry, with a floor at 1e-10 of the vector's size.
        np.testing.assert_allclose(compiled_3d(p, x, u, d), want, rtol=1e-10,
                                   atol=1e-10 * np.abs(want).max())


@lru_cache(maxsize=None)
def float_library(tmp: str):
    shim = Path(tmp) / "shim3d.c"
    shim.write_text('#include "twip_f32.h"\n'
                    "void f32_dynamics_3d(const float *p, const float *x, const float *u,\n"
                    "                     const float *d, float *xd) {\n"
                    "  twip_f32_dynamics_3d((const twip_f32_params *)p, x, u, d, xd);\n}\n")
    lib = ctypes.CDLL(str(link_shim(shim, Path(tmp) / "libf32_3d.so", "float")))
    lib.f32_dynamics_3d.argtypes = [ctypes.POINTER(ctypes.c_float)] * 5
    return lib


FLOAT_TOLERANCE = 2e-4   # of max |x_dot|: as for physics (tests/test_codegen.py), same determinant


def test_float_3d_dynamics_agree_with_double(tmp_path_factory):
    """Single precision against the double reference at 500 random points.

    Tolerance 2e-4 of the largest entry of ``x_dot``, as for ``physics``: unit round-off 6e-8,
    the pitch determinant's near-cancellation (condition ~1e2) and some 600 operations.
    """
    lib = float_library(str(tmp_path_factory.mktemp("f32_3d")))
    fp = ctypes.POINTER(ctypes.c_float)
    worst = 0.0
    for p, x, u, d in random_points(22, 500):
        ref = compiled_3d(p, x, u, d)
        arrays = [np.ascontiguousarray(a, dtype=np.float32) for a in (p, x, u, d, np.zeros(6))]
        lib.f32_dynamics_3d(*[a.ctypes.data_as(fp) for a in arrays])
        worst = max(worst, np.abs(arrays[4] - ref).max() / np.abs(ref).max())
    print(f"physics-3d float vs double: worst error {worst:.2e} of max |x_dot|")
    assert worst < FLOAT_TOLERANCE


def test_zero_yaw_rate_3d_equals_physics_in_the_forward_and_pitch_rows():
    planar = Plant(NXTWAY, "physics")
    for p, x, u, d in random_points(23, 200):
        x = x.copy()
        x[5] = 0.0
        robot = Robot("r", dict(zip(KEYS, p)))
        want = Plant(robot, "physics").rhs(x, u, d)
        got = Plant(robot, "physics-3d").rhs(x, u, d)
        np.testing.assert_allclose(got[:4], want[:4], rtol=1e-12, atol=1e-12 * np.abs(want).max())
    # ... and with a yaw rate they differ (the check can fail).
    x = np.array([0, 0.2, 0.3, 0, 0, 2.0])
    assert abs(Plant(NXTWAY, "physics-3d").rhs(x, [0, 0])[3] - planar.rhs(x, [0, 0])[3]) > 1e-2


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_linearisation_of_the_3d_model_is_physics_linear_with_the_wheels_yaw_inertia(seed):
    # About upright rows 1-4 equal physics-linear; rows 5-6 have Jpd + 2 Jwd (test_model3d.py
    # shows it symbolically).  Here: the generated Jacobian, through Plant.linearize.
    robot = NXTWAY if seed == 0 else Robot("r", dict(zip(KEYS, next(random_points(seed, 1))[0])))
    three_d = Plant(robot, "physics-3d")
    p = robot.parameters
    heavier = replace(robot, parameters={**p, "body_yaw_inertia": p["body_yaw_inertia"]
                                         + 2 * p["wheel_diametral_inertia"]})
    planar = Plant(heavier, "physics-linear")
    for got, want in zip((*three_d.linearize(), three_d.disturbance_matrix),
                         (*planar.linearize(), planar.disturbance_matrix)):
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12 * np.abs(want).max())
    # Without the wheels' yaw inertia the yaw rows differ.
    assert not np.allclose(three_d.linearize()[1][5], Plant(robot, "physics-linear").linearize()[1][5],
                           rtol=1e-6)


def test_generated_3d_jacobian_agrees_with_finite_differences():
    plant = Plant(NXTWAY, "physics-3d")
    rng = np.random.default_rng(24)
    for _ in range(20):
        x, u = rng.uniform(-1, 1, 6), rng.uniform(-3, 3, 2)
        dfdx, dfdu = plant.jacobian(x, u)
        h = 1e-6
        fd = np.array([(plant.rhs(x + h * e, u) - plant.rhs(x - h * e, u)) / (2 * h) for e in np.eye(6)]).T
        np.testing.assert_allclose(dfdx, fd, rtol=1e-5, atol=1e-5)
        fdu = np.array([(plant.rhs(x, u + h * e) - plant.rhs(x, u - h * e)) / (2 * h) for e in np.eye(2)]).T
        np.testing.assert_allclose(dfdu, fdu, rtol=1e-5, atol=1e-6)


# -- energy --------------------------------------------------------------------------------------

def test_plant_energy_3d_equals_kanes_energy():
    kane = kane_model()
    reference = sp.lambdify([X, [p.symbol for p in PARAMETERS]],
                            kane.kinetic_energy + kane.potential_energy, "numpy")
    for p, x, _, _ in random_points(25, 50):
        plant = Plant(Robot("r", dict(zip(KEYS, p))), "physics-3d")
        assert plant.energy(x) == pytest.approx(float(reference(x, p)), rel=1e-12)


def test_plant_energy_of_physics_equals_the_hand_written_energy():
    rng = np.random.default_rng(26)
    for robot in independent.robots():
        xs = rng.uniform(-2, 2, (20, 6))
        np.testing.assert_allclose(Plant(robot, "physics").energy(xs),
                                   independent.energy(robot, xs), rtol=1e-12)


class StateFeedback:
    """``u = -K x`` with a given K (for the tests' own closed loops)."""

    name = "state-feedback"

    def __init__(self, K):
        self.K = np.asarray(K, dtype=float)

    def law(self) -> ControlLaw:
        return ControlLaw("linear", {"K": self.K})


PASSIVE = {"torque_constant": 0.0, "back_emf_constant": 0.0, "motor_friction": 0.0,
           "floor_friction": 0.0}
RK4_ENERGY_TOLERANCE = 1e-8    # of |Mp g l| over 10 s of RK4 at 1 ms (its truncation: 7e-10 measured)


@pytest.mark.parametrize("model", ["physics-3d", "physics"])
def test_passive_robot_keeps_its_energy_for_10_s_through_the_runtime(model):
    # No motor constants, no friction, no input: only the bodies.  g < 0 puts the centre of mass
    # below the axle, so that the passive robot swings about upright instead of falling (the
    # runtime ends a run at |theta_p| = pi/2) while turning fast: every 3-D term is exercised.
    # (Robot is built directly: these values are outside the robot files' ranges on purpose.)
    p = {**NXTWAY.parameters, **PASSIVE, "gravity": -9.81}
    plant = Plant(Robot("passive", p), model)
    res = twip.simulate(plant, StateFeedback(np.zeros((2, 6))), [0.0, 0.3, 0.6, 0.0, 0.0, 4.0],
                        t_end=10.0, dt=1e-3)
    assert not res.fell
    energy = plant.energy(res.x)
    scale = abs(p["body_mass"] * p["gravity"] * p["com_distance"])
    drift = float(np.max(np.abs(energy - energy[0])) / scale)
    print(f"{model}: passive energy drift {drift:.2e} of Mp g l over 10 s")
    assert drift < RK4_ENERGY_TOLERANCE
    assert np.ptp(res.x[:, 2]) > 0.8 and np.min(np.abs(res.x[:, 5])) > 0.5   # not trivial


def test_energy_drift_check_detects_friction():
    p = {**NXTWAY.parameters, **PASSIVE, "gravity": -9.81, "floor_friction": 1e-4}
    plant = Plant(Robot("lossy", p), "physics-3d")
    res = twip.simulate(plant, StateFeedback(np.zeros((2, 6))), [0.0, 0.3, 0.6, 0.0, 0.0, 4.0],
                        t_end=10.0, dt=1e-3)
    energy = plant.energy(res.x)
    scale = abs(p["body_mass"] * p["gravity"] * p["com_distance"])
    assert (energy[0] - energy[-1]) / scale > 1e3 * RK4_ENERGY_TOLERANCE


# -- steady turn in the runtime simulation --------------------------------------------------------

def test_simulated_steady_turn_leans_by_the_moment_balance():
    # A balancing robot driven into a steady turn: LQR on the pitch and the forward speed only
    # (no feedback on Xr, delta, delta_dot), and a constant voltage offset, common and
    # differential.  After the transient the speed, yaw rate and lean are constant; the lean
    # must be the one where gravity, the centrifugal moments and the floor friction balance
    # (predicted_lean, by hand), at the simulated speed and yaw rate.  Floor friction makes the
    # lean nonzero (the motors' torque that holds the speed tilts the body).
    robot = replace(NXTWAY, parameters={**NXTWAY.parameters, "floor_friction": 0.002})
    K = twip.LQR(Plant(robot, "physics-linear")).K.copy()
    K[:, [0, 4, 5]] = 0.0
    res = twip.simulate(Plant(robot, "physics-3d"), StateFeedback(K), np.zeros(6), t_end=20.0,
                        dt=1e-3, input_offset=[6.0 - 2.5, 6.0 + 2.5])
    assert not res.fell
    tail = res.x[-2000:]                                    # the last 2 s
    speed, yaw_rate, lean = (float(np.mean(tail[:, k])) for k in (1, 5, 2))
    assert np.ptp(tail[:, 1]) < 1e-6 and np.ptp(tail[:, 5]) < 1e-6 and np.ptp(tail[:, 2]) < 1e-8
    assert abs(yaw_rate) > 2.0 and abs(speed) > 0.05          # a real turn
    params = robot.parameters
    expected = predicted_lean(params, speed, yaw_rate, 0.0)
    print(f"steady turn: v = {speed:.4g} m/s, w = {yaw_rate:.4g} rad/s, lean {lean:.6g} rad, "
          f"predicted {expected:.6g} rad")
    assert lean == pytest.approx(expected, abs=1e-9)
    # The centrifugal moments matter at this tolerance.
    assert abs(predicted_lean(params, speed, 0.0, 0.0) - expected) > 1e-4


def test_cli_simulate_on_the_3d_plant_reports_the_lean_and_the_floor_path(capsys):
    import json

    from twip_codegen.cli import main
    assert main(["simulate", "--model", "physics-3d", "--controller", "lqr", "--x0",
                 "0,0.2,0.05,0,0,3", "--t-end", "3", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    x, t = np.array(data["x"]), np.array(data["t"])
    assert data["model"] == "physics-3d" and data["outcome"] == "up"
    assert data["peak_lean"] == pytest.approx(np.max(np.abs(x[:, 2])), rel=1e-12)
    # The floor path: x_dot = Xr_dot cos(delta), y_dot = Xr_dot sin(delta), by the trapezoidal rule.
    vx, vy = x[:, 1] * np.cos(x[:, 4]), x[:, 1] * np.sin(x[:, 4])
    trapezoid = [float(np.sum((v[1:] + v[:-1]) / 2 * np.diff(t))) for v in (vx, vy)]
    assert [data["path"]["x"][-1], data["path"]["y"][-1]] == pytest.approx(trapezoid, rel=1e-9, abs=1e-12)
    assert abs(data["path"]["y"][-1]) > 1e-4            # it turned: the path leaves the x axis


@pytest.mark.parametrize("precision", ["double", "float"])
def test_firmware_runs_the_3d_plant_under_qemu_like_the_host(precision, tmp_path):
    # The exported bundle's closed loop integrates twip[_f32]_rk4_step_3d_prepared on the emulated
    # Cortex-M4F; its rows must match the host's physics-3d run (not the planar one).
    from twip_codegen.firmware.export import TOLERANCE, export

    from .test_export import qemu_rows, tools
    tools()
    design = Plant(NXTWAY, "physics-linear")
    ctrl = twip.LQR(design)
    x0, t_end, rate = np.array([0.0, 0.2, 0.05, 0.0, 0.0, 3.0]), 3.0, 1000.0
    out = tmp_path / "fw"
    data = export(NXTWAY, ctrl, out, precision=precision, rate=rate, x0=x0, t_end=t_end,
                  model="physics-3d")
    assert data["model"] == "physics-3d" and data["plant_step"].endswith("_rk4_step_3d_prepared")
    rows = qemu_rows(out)
    hosts = {}
    for model in ("physics-3d", "physics"):
        res = twip.simulate(Plant(NXTWAY, model), ctrl, x0, t_end=t_end, dt=1 / rate)
        hosts[model] = np.column_stack([res.t, res.x, res.u])[::10]

    def worst(host):
        return (np.abs(rows - host).max(axis=0) / np.maximum(np.abs(host).max(axis=0), 1e-12)).max()

    assert worst(hosts["physics-3d"]) <= TOLERANCE[precision]
    assert worst(hosts["physics"]) > max(TOLERANCE[precision], 100 * worst(hosts["physics-3d"]))


def test_robustness_on_the_3d_plant_samples_the_same_robots_with_their_inertias():
    from twip_codegen.studies.robustness import Study, run_study
    study = dict(samples=6, spread=0.1, seed=5, t_end=1.0, x0=(0.0, 0.1, 0.05, 0.0, 0.0, 2.0))
    planar = run_study(NXTWAY, Study(**study))
    three_d = run_study(NXTWAY, Study(**study, model="physics-3d"))
    for a, b in zip(planar["samples"], three_d["samples"]):
        # Same sampled robots (the 3-D inertias come from a stream of their own, which the 3-D
        # study draws again until the sample is a rigid body; the planar study never reads them) ...
        three_d_keys = ("body_roll_inertia", "wheel_diametral_inertia")
        assert ({k: v for k, v in a["factors"].items() if k not in three_d_keys}
                == {k: v for k, v in b["factors"].items() if k not in three_d_keys})
        assert a["factors"]["body_roll_inertia"] != 1.0 and a["factors"]["wheel_diametral_inertia"] != 1.0
        # ... on another plant: turning at 2 rad/s changes the pitch response.
        assert a["lqr"]["peak_tilt"] != b["lqr"]["peak_tilt"]
    assert three_d["study"]["model"] == "physics-3d"
    with pytest.raises(twip.InputError, match="model = 'paper'.*physics, physics-3d"):
        run_study(NXTWAY, Study(**study, model="paper"))
