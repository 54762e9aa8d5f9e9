"""The robustness study as a sampler, the metrics against hand-computed values, the linear
model's disturbance term and booleans in robot files."""

from __future__ import annotations

import math

import numpy as np
import pytest

import twip_codegen as twip
import twip_codegen.studies.robustness as rb
from twip_codegen.core.errors import RobotError
from twip_codegen.sim.metrics import (
    control_effort,
    response_metrics,
    rms_above_cutoff,
    settling_time,
    sign_changes_per_s,
)
from twip_codegen.sim.simulate import Result
from twip_codegen.studies.robustness import Study, _disturbance, _factors, run_study

from .test_cli import assert_usage_error


@pytest.fixture(scope="module")
def robot():
    return twip.load_robot("nxtway-gs")


def draw(study, keys, samples):
    return np.array([_factors(study, keys, np.random.default_rng([study.seed, i])) for i in range(samples)])


# ---------------------------------------------------------------------------------------------
# Factor distribution
# ---------------------------------------------------------------------------------------------

def test_uniform_factors_cover_the_spread_with_the_uniform_variance(robot):
    keys = list(robot.parameters)
    f = draw(Study(spread=0.2, seed=7), keys, 4000)
    free = [j for j, k in enumerate(keys) if k not in rb.FIXED]
    fixed = [j for j, k in enumerate(keys) if k in rb.FIXED]
    assert {keys[j] for j in fixed} == {"gravity", "gear_ratio"}
    np.testing.assert_array_equal(f[:, fixed], 1.0)
    g = f[:, free]
    assert g.min() >= 0.8 and g.max() <= 1.2
    # The range is used: each parameter comes within 1 % of both ends.
    assert np.all(g.min(axis=0) < 0.802) and np.all(g.max(axis=0) > 1.198)
    # Uniform on [1 - s, 1 + s]: mean 1, standard deviation s / sqrt(3) (4000 draws: ~1.1 %).
    np.testing.assert_allclose(g.mean(axis=0), 1.0, atol=0.01)
    np.testing.assert_allclose(g.std(axis=0), 0.2 / math.sqrt(3), rtol=0.05)


def test_factors_are_independent_between_robots_and_parameters(robot):
    keys = list(robot.parameters)
    f = draw(Study(spread=0.3, seed=11), keys, 3000)
    free = [j for j, k in enumerate(keys) if k not in rb.FIXED]
    corr = np.corrcoef(f[:, free].T)
    off = corr[~np.eye(len(free), dtype=bool)]
    assert np.abs(off).max() < 0.08                     # 3000 draws: |r| ~ 0.018 each
    lag = np.corrcoef(f[:-1, free].ravel(), f[1:, free].ravel())[0, 1]
    assert abs(lag) < 0.05                              # robot i says nothing of robot i + 1
    assert len({tuple(row) for row in f}) == len(f)      # no two robots alike
    other_seed = draw(Study(spread=0.3, seed=12), keys, 50)
    assert not np.allclose(other_seed, f[:50])


def test_per_parameter_distributions(robot):
    keys = list(robot.parameters)
    study = Study(spread=0.1, seed=2, distributions={"body_mass": {"sigma": 0.05},
                                                     "com_distance": {"spread": 0.3}})
    f = draw(study, keys, 4000)
    mass, com = f[:, keys.index("body_mass")], f[:, keys.index("com_distance")]
    other = f[:, keys.index("wheel_radius")]
    # Normal with relative std 0.05, clipped at 3 sigma (std of the clipped normal: 0.9865 sigma).
    np.testing.assert_allclose(mass.std(), 0.05 * 0.9865, rtol=0.05)
    assert mass.min() >= 1 - 0.15 and mass.max() <= 1 + 0.15
    assert np.mean(np.abs(mass - 1) > 0.05) == pytest.approx(0.317, abs=0.03)   # normal tails
    assert com.min() >= 0.7 and com.max() <= 1.3 and com.max() > 1.29
    np.testing.assert_allclose(com.std(), 0.3 / math.sqrt(3), rtol=0.05)
    assert other.min() >= 0.9 and other.max() <= 1.1 and other.max() > 1.099


def test_each_sample_simulates_the_robot_its_factors_describe(robot, monkeypatch):
    seen = []
    real = rb.simulate

    def spy(plants, law, x0, **kw):
        seen.append(([p.parameter_vector for p in plants], kw["disturbance"]))
        return real(plants, law, x0, **kw)

    monkeypatch.setattr(rb, "simulate", spy)
    study = Study(samples=6, spread=0.2, seed=4, t_end=0.05, push=(1.5, 0.01, 0.02),
                  wheel_force=(-0.3, 0.02, 0.01))
    data = run_study(robot, study, batch_size=6)
    nominal = robot.vector()
    keys = list(robot.parameters)
    assert len(seen) == len(rb.CONTROLLERS)
    for vectors, dist in seen:
        for sample, vector in zip(data["samples"], vectors):
            factors = np.array([sample["factors"][k] for k in keys])
            np.testing.assert_allclose(vector, nominal * factors, rtol=1e-15)
        np.testing.assert_array_equal(dist, _disturbance(study, np.arange(51) * 1e-3))
    assert len({tuple(v) for v in seen[0][0]}) == 6


# ---------------------------------------------------------------------------------------------
# Disturbances where they are declared
# ---------------------------------------------------------------------------------------------

def test_push_on_the_chassis_and_wheel_force_on_both_wheels():
    t = np.arange(1001) * 1e-3
    # Start and end between samples: the push holds over periods 101-150, the wheel force 301-500.
    d = _disturbance(Study(push=(2.0, 0.1005, 0.05), wheel_force=(-0.7, 0.3005, 0.2)), t)
    assert d.shape == (1000, 3)
    on_push, on_wheel = np.zeros(1000, bool), np.zeros(1000, bool)
    on_push[101:151] = True
    on_wheel[301:501] = True
    np.testing.assert_array_equal(d[:, 2], np.where(on_push, 2.0, 0.0))
    np.testing.assert_array_equal(d[:, 0], np.where(on_wheel, -0.7, 0.0))
    np.testing.assert_array_equal(d[:, 1], d[:, 0])
    assert on_push.sum() == 50 and on_wheel.sum() == 200
    step = _disturbance(Study(wheel_force=(0.4, 0.0, math.inf)), t)
    np.testing.assert_array_equal(step[:, :2], 0.4)


def test_wheel_force_moves_the_robot_as_two_wheel_forces_do():
    # Through the study's own path: a wheel force F on both wheels equals E [F, F, 0].
    plant = twip.Plant("nxtway-gs", "physics-linear")
    E = plant.disturbance_matrix
    t = np.arange(301) * 1e-3
    d = _disturbance(Study(wheel_force=(0.5, 0.0, math.inf)), t)
    res = twip.simulate(plant, twip.Uncontrolled(), np.zeros(6), t_end=0.3, dt=1e-3, disturbance=d)
    ref = twip.simulate(plant, twip.Uncontrolled(), np.zeros(6), t_end=0.3, dt=1e-3,
                        disturbance=lambda tk: [0.5, 0.5, 0.0])
    np.testing.assert_array_equal(res.x, ref.x)
    assert abs(E[1, 0] - E[1, 1]) < 1e-12 * abs(E[1, 0]) and abs(res.x[-1, 0]) > 1e-4


# ---------------------------------------------------------------------------------------------
# settled and stay_up recomputed from the samples
# ---------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def study_data(robot):
    study = Study(samples=12, spread=0.25, seed=5, t_end=6.0, settle_within=3.0,
                  push=(0.3, 0.5, 0.1))
    return study, run_study(robot, study)


def test_settled_and_stay_up_follow_from_the_samples(study_data):
    study, data = study_data
    mixed = False
    for name in rb.CONTROLLERS:
        rows = [s[name] for s in data["samples"]]
        for r in rows:
            assert r["settled"] == ((not r["fell"]) and max(r["position_settling_time"],
                                                             r["angle_settling_time"]) <= study.settle_within)
            if r["fell"]:
                assert r["position_settling_time"] == r["angle_settling_time"] == math.inf
        s = data["summary"][name]
        assert s["stay_up"] == pytest.approx(np.mean([not r["fell"] for r in rows]), abs=0)
        assert s["settle_within"] == pytest.approx(np.mean([r["settled"] for r in rows]), abs=0)
        settled = [r["angle_settling_time"] for r in rows if r["settled"]]
        if settled:
            assert s["angle_settling_time_median"] == pytest.approx(float(np.median(settled)), abs=0)
        mixed |= 0 < np.mean([r["settled"] for r in rows]) < 1
    assert mixed, "the study should have settled and unsettled robots to test the rule on"


def test_a_sample_recomputed_alone_gives_the_same_outcome(robot, study_data):
    study, data = study_data
    laws, _ = rb._laws(robot, study)
    keys = list(robot.parameters)
    for sample in data["samples"][:4]:
        params = {k: robot.parameters[k] * sample["factors"][k] for k in keys}
        plant = twip.Plant(twip.Robot("one", params, robot.voltage_limit), "physics")
        for name in ("lqr", "smc-designed"):
            res = twip.simulate(plant, laws[name], study.x0, t_end=study.t_end, dt=1 / study.rate,
                                disturbance=_disturbance(study, np.arange(6001) * 1e-3))
            got = sample[name]
            assert got["fell"] == res.fell
            if not res.fell:
                assert got["angle_settling_time"] == settling_time(res.t, res.x[:, 2])
                assert got["position_settling_time"] == settling_time(res.t, res.x[:, 0])
            assert got["peak_tilt"] == pytest.approx(np.nanmax(np.abs(res.x[:, 2])), rel=1e-12)
            assert got["control_effort"] == pytest.approx(control_effort(res.t, res.u), rel=1e-12)


# ---------------------------------------------------------------------------------------------
# Metrics against hand-computed values
# ---------------------------------------------------------------------------------------------

def test_settling_time_by_hand():
    t = np.arange(100) * 0.5
    y = np.zeros(100)
    y[:3] = [5.0, -4.0, 1.0]            # band 2 % of 5 = 0.1: last sample outside is index 2
    y[3] = 0.09
    assert settling_time(t, y, final=0.0) == 1.5
    y[90] = 0.2                          # leaves the band at index 90 of 100: settles at t[91]
    assert settling_time(t, y, final=0.0) == t[91]
    y[97] = 0.2                          # ... in the last 5 % of the record: not settled
    assert settling_time(t, y, final=0.0) == math.inf
    assert settling_time(t, np.full(100, 3.0)) == 0.0
    # Without a given equilibrium, y_final is the mean of the last 10 %: a record that sits at 1
    # settles by the same rule, and appending more settled samples does not move the answer.
    z = 1.0 + np.where(np.arange(200) < 10, 2.0, 0.0)
    tz = np.arange(200) * 0.5
    assert settling_time(tz, z) == tz[10] == settling_time(tz[:150], z[:150])


def test_effort_is_the_integral_of_u_squared():
    t = np.arange(11) * 0.01
    u = np.full((11, 2), 2.0)
    u[-1] = 100.0                        # the last sample is not held over any period
    assert control_effort(t, u) == pytest.approx(8.0 * 0.01 * 10, rel=1e-12)
    t2 = np.arange(11) * 0.02
    assert control_effort(t2, u) == pytest.approx(2 * control_effort(t, u), rel=1e-12)


def test_chattering_counts_reversals_of_the_voltage_increment():
    t = np.arange(11) * 0.1                         # 1 s
    u = np.zeros((11, 2))
    u[:, 0] = [0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0]    # increments +1, -1, ...: 9 reversals
    u[:, 1] = np.arange(11) * 0.5                   # a ramp: no reversal
    assert sign_changes_per_s(t, u) == pytest.approx(9.0, rel=1e-12)
    assert sign_changes_per_s(t, u[:, 1]) == 0.0
    # Increments below the threshold (1 mV) are not counted.
    assert sign_changes_per_s(t, 1e-4 * u[:, 0]) == 0.0
    # A smooth signal has no rms above the cut-off; a sample-rate square wave has nearly all of it.
    tt = np.arange(2000) * 1e-3
    assert rms_above_cutoff(tt, np.sin(2 * np.pi * 1.0 * tt)) < 1e-3
    square = np.where(np.arange(2000) % 2 == 0, 1.0, -1.0)
    assert rms_above_cutoff(tt, square) == pytest.approx(1.0, rel=0.05)


def _result(x, u, fell=False):
    t = np.arange(len(x)) * 0.01
    return Result(t, x, u, np.zeros_like(u), fell, math.nan, 0)


def test_response_metrics_use_the_measured_speed():
    n = 400
    t = np.arange(n) * 0.01
    x = np.zeros((n, 6))
    x[:, 0] = -0.3 * (1 - np.exp(-3 * t))           # position: its derivative is not the speed
    x[:, 1] = 0.8 * np.exp(-t)                      # the speed state
    x[:, 2] = 0.05 * np.exp(-2 * t) * np.cos(5 * t)
    u = np.ones((n, 2))
    m = response_metrics(_result(x, u))
    assert m["speed_peak"] == 0.8 and m["speed_peak_time"] == 0.0
    # Settling is to the equilibrium x = 0 that every controller regulates to.
    assert m["speed_settling_time"] == settling_time(t, x[:, 1], final=0.0) > 1.0
    assert m["position_settling_time"] == settling_time(t, x[:, 0], final=0.0) > 1.0
    assert m["position_peak"] == x[-1, 0] < -0.29 and m["position_peak_time"] == t[-1]   # negative
    assert m["angle_peak"] == 0.05
    assert m["control_effort"] == pytest.approx(2 * 0.01 * (n - 1), rel=1e-12)
    assert m["max_voltage"] == 1.0 and not m["fell"]


def test_response_metrics_of_a_fall_are_infinite():
    n = 200
    x = np.zeros((n, 6))
    m = response_metrics(_result(x, np.zeros((n, 2)), fell=True))
    assert m["fell"]
    assert m["position_settling_time"] == m["speed_settling_time"] == m["angle_settling_time"] == math.inf


# ---------------------------------------------------------------------------------------------
# The linear model's disturbance term
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("model", ["physics-linear", "paper"])
def test_linear_rhs_has_the_disturbance_term(model):
    lin = twip.Plant("nxtway-gs", model)
    phys = twip.Plant("nxtway-gs", "physics")
    rng = np.random.default_rng(9)
    x, u, d = rng.normal(size=6), rng.normal(size=2), rng.normal(size=3)
    A, B = lin.linearize()
    E = lin.disturbance_matrix
    np.testing.assert_allclose(lin.rhs(x, u, d), A @ x + B @ u + E @ d, rtol=1e-13, atol=1e-13)
    # At upright, the nonlinear model is linear in d: its response to d alone is E d.
    zero = np.zeros(6)
    if model == "physics-linear":
        np.testing.assert_allclose(phys.rhs(zero, [0, 0], d) - phys.rhs(zero, [0, 0]), E @ d, rtol=1e-12)
    assert np.abs(lin.rhs(zero, [0, 0], d)).max() > 0.1


# ---------------------------------------------------------------------------------------------
# Booleans in robot files
# ---------------------------------------------------------------------------------------------

def _robot_file(tmp_path, line):
    text = (twip.presets()["nxtway-gs"]).read_text()
    key = line.split("=")[0].strip()
    lines = [ln for ln in text.splitlines() if not ln.startswith(key + " ") and not ln.startswith(key + "=")]
    path = tmp_path / "bool.toml"
    path.write_text("\n".join(lines + [line]) + "\n")
    return path


@pytest.mark.parametrize("line", ["body_mass = true", "motor_friction = false"])
def test_boolean_parameter_is_refused(tmp_path, line):
    path = _robot_file(tmp_path, line)
    with pytest.raises(RobotError, match=line.split()[0] + ".*not a number"):
        twip.load_robot(path)
    assert_usage_error(["linearize", "--robot", str(path)], [line.split()[0], "not a number"])
