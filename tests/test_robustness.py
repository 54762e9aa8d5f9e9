"""Robustness study: reproducibility, Dask equality, disturbance inputs, bad input."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import scipy.linalg

import twip_codegen as twip
from twip_codegen.core.jsonio import json_safe
from twip_codegen.studies.robustness import Study, _disturbance, _factors, run_study

from .test_cli import assert_usage_error, twip_cli

SMALL = dict(samples=24, spread=0.05, seed=3, t_end=3.0, push=(0.5, 0.5, 0.1), noise=(0, 0, 1e-4, 1e-3, 0, 0))


@pytest.fixture(scope="module")
def robot():
    return twip.load_robot("nxtway-gs")


def dump(data):
    return json.dumps(json_safe(data), sort_keys=True)


def test_same_seed_same_json_and_batching_does_not_matter(robot):
    a = run_study(robot, Study(**SMALL), batch_size=5)
    b = run_study(robot, Study(**SMALL), batch_size=24)
    assert dump(a) == dump(b)
    c = run_study(robot, Study(**{**SMALL, "seed": 4}))
    # Another seed draws other factors for every sample (not merely some other number).
    for sa, sc in zip(a["samples"], c["samples"]):
        assert sa["factors"]["body_mass"] != sc["factors"]["body_mass"]
        assert sa["lqr"]["peak_tilt"] != sc["lqr"]["peak_tilt"]


def test_in_process_equals_two_worker_dask_cluster(robot):
    import dask.distributed  # noqa: F401  (a pinned dependency: missing is a failure, not a skip)
    local = run_study(robot, Study(**SMALL), batch_size=6)
    before = dict(os.environ)
    distributed = run_study(robot, Study(**SMALL), workers=2, batch_size=6)
    assert dump(local) == dump(distributed)
    # distributed's Nanny writes OMP_NUM_THREADS=1 (and more) into this process's environment to
    # spawn its workers; left there, every later batch of this process would run on one thread
    assert dict(os.environ) == before


def test_nominal_robot_outcomes(robot):
    data = run_study(robot, Study(samples=4, spread=0.0, t_end=12.0))
    s = data["summary"]
    assert s["uncontrolled"]["stay_up"] == 0.0 and s["smc-paper"]["stay_up"] == 0.0
    assert s["smc-designed"]["stay_up"] == 1.0 and s["lqr"]["stay_up"] == 1.0


def test_a_larger_reaching_gain_makes_the_designed_smc_robust(robot):
    base = dict(samples=40, spread=0.2, seed=1, t_end=6.0)
    paper_gain = run_study(robot, Study(**base))["summary"]["smc-designed"]["stay_up"]
    large = Study(**base, smc_reaching_gain=50.0, smc_boundary_layer=0.05)
    large_gain = run_study(robot, large)["summary"]["smc-designed"]["stay_up"]
    assert paper_gain < 0.3 < 0.7 < large_gain


def test_push_gives_the_linear_impulse_response():
    plant = twip.Plant("nxtway-gs", "physics-linear")
    A, E = plant.linearize()[0], plant.disturbance_matrix
    study = Study(push=(2.0, 0.05, 0.002), t_end=0.3)
    dt = 1e-4
    t = np.arange(int(round(0.3 / dt)) + 1) * dt
    d = _disturbance(study, t)
    assert np.count_nonzero(d[:, 2]) == 20 and np.all(d[:, :2] == 0)
    res = twip.simulate(plant, twip.Uncontrolled(), np.zeros(6), t_end=0.3, dt=dt, disturbance=d)
    impulse = E @ np.array([0, 0, 2.0 * 0.002])          # N s: a short push is an impulse
    for k in (1000, 2000, 3000):
        tk = res.t[k] - (0.05 + 0.001)                    # from the middle of the push
        np.testing.assert_allclose(res.x[k], scipy.linalg.expm(A * tk) @ impulse, rtol=2e-3, atol=1e-9)


@pytest.mark.parametrize("args, words", [
    (["--spread", "-0.1"], ["spread"]),
    (["--spread", "1.5"], ["spread"]),
    (["--samples", "0"], ["samples"]),
    (["--rate", "0"], ["rate"]),
    (["--noise", "0,0,-1,0,0,0"], ["noise"]),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], ["not both"]),
])
def test_bad_input_exits_2(args, words):
    defaults = ["--t-end", "0.5"] + ([] if "--samples" in args else ["--samples", "2"])
    assert_usage_error(["robustness", *defaults, *args], words)


def test_unknown_parameter_in_distribution_file(tmp_path):
    path = tmp_path / "dist.toml"
    path.write_text("[body_mas]\nspread = 0.2\n")
    assert_usage_error(["robustness", "--samples", "2", "--t-end", "0.5", "--distribution", str(path)],
                       ["body_mas", "known"])


def test_cli_writes_summary_json_and_histograms(tmp_path):
    path = tmp_path / "dist.toml"
    path.write_text("[body_mass]\nsigma = 0.05\n[com_distance]\nspread = 0.1\n")
    out = twip_cli("robustness", "--samples", "8", "--t-end", "2", "--distribution", str(path),
                   "--push", "-1,0.5,0.1", "--out", str(tmp_path / "out"), "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert len(data["samples"]) == 8 and data["study"]["push"] == [-1.0, 0.5, 0.1]
    # The factors the CLI reports are those of the sampler with the file's distributions:
    # body_mass normal (sigma 0.05), com_distance uniform +-0.1, the rest the default +-0.1.
    # The 3-D model's inertias come from a stream of their own, after the planar parameters: on
    # this planar study its first draw (only a physics-3d study redraws them until the sample is a
    # rigid body, test_reliability).
    from twip_codegen.model.robot import rule_keys
    nominal = twip.load_robot("nxtway-gs").parameters
    keys = [k for k in nominal if k not in rule_keys()]
    study = Study(spread=data["study"]["spread"], seed=data["study"]["seed"],
                  distributions={"body_mass": {"sigma": 0.05}, "com_distance": {"spread": 0.1}})
    for i, sample in enumerate(data["samples"]):
        want = _factors(study, keys, np.random.default_rng([study.seed, i]))
        np.testing.assert_array_equal([sample["factors"][k] for k in keys], want)
        want_3d = _factors(study, list(rule_keys()), np.random.default_rng([study.seed, i, 3]))
        np.testing.assert_array_equal([sample["factors"][k] for k in rule_keys()], want_3d)
    assert len({s["factors"]["com_distance"] for s in data["samples"]}) == 8
    for name in ("robustness.md", "robustness.json", "fractions.png", "settling_time.png", "peak_tilt.png"):
        assert (tmp_path / "out" / name).is_file()


SUBSTEPS = dict(samples=40, spread=0.1, seed=5, t_end=3.0, rate=100.0, plant_dt=0.01)
# The summary against the earlier rule (every sample of a batch at the batch's largest substep
# count): fractions within 3 robots of 40, medians within 5 % (measured: 2 robots, 3.1 %).
FRACTION_TOL, MEDIAN_RTOL = 3 / 40, 0.05


def test_each_sample_has_its_own_substeps(robot):
    """At 100 Hz the RK4 rule (stability.rk4_substeps) gives some of these robots 1 substep and
    others 2 (the nominal robot's fastest eigenvalue, 241 /s, is near the rule's edge at 250 /s):
    a sample's figures are its own, however the samples are batched."""
    from twip_codegen.model.plant import Plant
    from twip_codegen.model.robot import Robot
    from twip_codegen.model.stability import rk4_substeps
    one = run_study(robot, Study(**SUBSTEPS), batch_size=1)
    counts = {rk4_substeps(Plant(Robot("s", {k: v * s["factors"][k] for k, v in robot.parameters.items()},
                                       robot.voltage_limit)), 0.01) for s in one["samples"]}
    assert counts == {1, 2}
    assert dump(one) == dump(run_study(robot, Study(**SUBSTEPS), batch_size=40))
    assert dump(one) == dump(run_study(robot, Study(**SUBSTEPS), batch_size=7))


def test_own_substeps_against_the_batch_maximum(robot):
    """The change of the substep rule, bounded: every sample at the batch's largest count (2, as
    plant_dt = 5 ms gives) against each at its own."""
    own = run_study(robot, Study(**SUBSTEPS))["summary"]
    batch_max = run_study(robot, Study(**{**SUBSTEPS, "plant_dt": 0.005}))["summary"]
    assert own != batch_max                      # the rule did change numbers here
    for name, new in own.items():
        old = batch_max[name]
        for key in ("stay_up", "settle_within", "diverged"):
            assert abs(new[key] - old[key]) <= FRACTION_TOL + 1e-12, (name, key)
        for key in ("angle_settling_time_median", "peak_tilt_median", "control_effort_median"):
            if old[key] is None or new[key] is None:
                assert old[key] == new[key], (name, key)
            else:
                assert new[key] == pytest.approx(old[key], rel=MEDIAN_RTOL, abs=1e-9), (name, key)


SENSOR_STUDY = dict(samples=24, spread=0.1, seed=2, t_end=3.0, rate=250.0, sensors="nxt")


def test_sensor_level_study_does_not_depend_on_its_batches(robot):
    """At the sensor level each sample's gyro and accelerometer noise is its own stream
    ([seed, i, 11]), so its figures are the same in any batch (the noise was drawn from one
    stream per batch before: a sample's noise depended on its place in its batch)."""
    small = {**SENSOR_STUDY, "samples": 5, "t_end": 0.5}
    one = run_study(robot, Study(**small), batch_size=1)
    assert dump(one) == dump(run_study(robot, Study(**small), batch_size=5))
    assert dump(one) == dump(run_study(robot, Study(**small), batch_size=2))


def test_per_trajectory_seeds_draw_what_each_trajectory_draws_alone():
    from twip_codegen.sim.sensors import load_sensors, simulate_sensors
    robot = twip.load_robot("nxtway-gs")
    plant, model = twip.Plant(robot, "physics"), load_sensors("nxt", robot)
    ctrl = twip.LQR(twip.Plant(robot, "physics-linear"), dt=model.period)
    x0 = np.array([[0, 0, 0.05, 0, 0, 0], [0, 0.1, -0.02, 0, 0, 0], [0, 0, 0.1, 0, 0, 0]])
    seeds = [[3, 0, 11], [3, 1, 11], 17]
    batch = simulate_sensors(plant, ctrl, x0, model, t_end=0.5, seed=seeds)
    for i, seed in enumerate(seeds):
        alone = simulate_sensors(plant, ctrl, x0[i:i + 1], model, t_end=0.5, seed=[seed])
        assert batch.result.x[i].tobytes() == alone.result.x[0].tobytes()
    # an int among them draws what the one-seed path draws for a trajectory alone
    plain = simulate_sensors(plant, ctrl, x0[2], model, t_end=0.5, seed=17)
    assert batch.result.x[2].tobytes() == plain.result.x.tobytes()
    with pytest.raises(twip.InputError, match="one per trajectory"):
        simulate_sensors(plant, ctrl, x0, model, t_end=0.5, seed=seeds[:2])


# The sensor-level summary with each sample's own noise stream against the earlier draws (one
# stream per batch, seeded seed * 1000003 + its first sample): other draws of the same noise, so
# fractions within 3 robots of 24, the medians of the peak tilt within 10 % and of the effort,
# where most robots stay up, within 20 % (measured: 2 robots, 7 %, 12 %).
SENSOR_FRACTION_TOL, SENSOR_TILT_RTOL, SENSOR_EFFORT_RTOL = 3 / 24, 0.10, 0.20


def test_sensor_noise_streams_against_the_batch_stream(robot, monkeypatch):
    import twip_codegen.sim.sensors as sensors
    new = run_study(robot, Study(**SENSOR_STUDY))["summary"]
    simulate_sensors = sensors.simulate_sensors

    def batch_stream(*args, seed, **kwargs):           # the earlier seeding, for the batch of 24
        return simulate_sensors(*args, seed=SENSOR_STUDY["seed"] * 1000003 + seed[0][1], **kwargs)

    monkeypatch.setattr(sensors, "simulate_sensors", batch_stream)
    old = run_study(robot, Study(**SENSOR_STUDY))["summary"]
    assert new != old
    for name, a in new.items():
        b = old[name]
        for key in ("stay_up", "settle_within", "diverged"):
            assert abs(a[key] - b[key]) <= SENSOR_FRACTION_TOL + 1e-12, (name, key)
        assert a["peak_tilt_median"] == pytest.approx(b["peak_tilt_median"], rel=SENSOR_TILT_RTOL), name
        if min(a["stay_up"], b["stay_up"]) > 0.5:
            assert a["control_effort_median"] == pytest.approx(b["control_effort_median"],
                                                               rel=SENSOR_EFFORT_RTOL), name


def test_reused_result_arrays_give_the_fresh_arrays_numbers(robot):
    """A study run in-process writes its simulations into reused arrays (robustness._Buffers):
    bit for bit what the fresh arrays of run_batch give (its samples with falls, noise and a push
    among them), and simulate(out=...) over arrays full of other numbers equals a fresh call."""
    from twip_codegen.studies.robustness import _Buffers, _laws, run_batch
    study = Study(**SMALL)
    laws, _ = _laws(robot, study)
    fresh = run_batch(robot, study, laws, list(range(SMALL["samples"])))
    reused = run_study(robot, study, batch_size=8)       # three batches through the same arrays
    assert dump(reused["samples"]) == dump(fresh)
    assert any(s["uncontrolled"]["fell"] for s in fresh) and not all(s["lqr"]["fell"] for s in fresh)
    plants = [twip.Plant(robot, "physics")] * 3
    x0 = np.array([[0, 0, 0.1, 0, 0, 0], [0, 0, 1.2, 0, 0, 0], [0, 0, -0.05, 0, 0, 0]])
    ctrl = twip.SlidingMode.design(twip.Plant(robot, "physics-linear"))
    want = twip.simulate(plants, ctrl, x0, t_end=0.5, dt=1e-3)
    buffers = _Buffers()
    out = buffers.take(3, 501)
    for a in out:
        a.fill(7.0)
    got = twip.simulate(plants, ctrl, x0, t_end=0.5, dt=1e-3, out=out)
    assert got.x is out[0] and got.fell.any() and not got.fell.all()
    for name in ("x", "u", "sigma"):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name))
    assert buffers.take(3, 501) is out                   # nothing pending: the same set again


def test_simulate_out_must_fit():
    plant = twip.Plant(twip.load_robot("nxtway-gs"), "physics")
    ctrl = twip.LQR(twip.Plant(plant.robot, "physics-linear"))
    x0 = np.zeros((2, 6))
    with pytest.raises(twip.InputError, match="out must be"):
        twip.simulate(plant, ctrl, x0, t_end=0.1, dt=1e-2,
                      out=(np.empty((2, 11, 6)), np.empty((2, 11, 2)), np.empty((2, 10, 2))))
