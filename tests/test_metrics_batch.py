"""The batch metrics (numpy over the trajectory axis) against the one-record functions, record
by record: on closed-loop batches where some robots fall (NaN tails) and on edge cases."""

from __future__ import annotations

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.sim.metrics import (
    chattering,
    chattering_batch,
    control_effort,
    control_effort_batch,
    rms_above_cutoff,
    rms_above_cutoff_batch,
    settling_time,
    settling_time_batch,
    sign_changes_per_s,
    sign_changes_per_s_batch,
)

# Relative tolerance for the control effort (a sum over the record in another loop order can move
# the last bits); the settling times, reversal rates and filtered rms are equal bit for bit.
RTOL = 1e-12


def _batch(name):
    """Sampled robots from upright to falling (tilts up to 1.4 rad), 2 s at 1 kHz."""
    rng = np.random.default_rng(5)
    design = twip.Plant("nxtway-gs", "physics-linear")
    ctrl = twip.SlidingMode.design(design) if name == "smc" else twip.LQR(design)
    x0 = np.zeros((12, 6))
    x0[:, 2] = np.linspace(0.0, 1.4, 12)
    x0[:, 1] = rng.normal(0, 0.1, 12)
    return twip.simulate(twip.Plant("nxtway-gs", "physics"), ctrl, x0, 2.0, 1e-3)


@pytest.mark.parametrize("name", ["smc", "lqr"])
def test_batch_metrics_equal_the_one_record_functions(name):
    res = _batch(name)
    assert res.fell.any() and not res.fell.all()          # both kinds of record in the batch
    t = res.t
    for k in (0, 2):
        for final in (None, 0.0):
            batch = settling_time_batch(t, res.x[:, :, k], final=final)
            one = [settling_time(t, x[:, k], final=final) for x in res.x]
            assert batch.tolist() == one
    np.testing.assert_allclose(control_effort_batch(t, res.u), [control_effort(t, u) for u in res.u],
                               rtol=RTOL)
    assert sign_changes_per_s_batch(t, res.u).tolist() == [sign_changes_per_s(t, u) for u in res.u]
    # the hand-written batch of scipy's sosfiltfilt: the same numbers bit for bit
    assert rms_above_cutoff_batch(t, res.u).tolist() == [rms_above_cutoff(t, u) for u in res.u]
    both = chattering_batch(t, res.u)
    for j, u in enumerate(res.u):
        one = chattering(t, u)
        assert both["sign_changes_per_s"][j] == one["sign_changes_per_s"]
        assert both["rms_above_cutoff"][j] == one["rms_above_cutoff"]


def test_batch_metrics_on_edge_cases():
    rng = np.random.default_rng(1)
    t = np.arange(101) * 0.01
    y = np.stack([np.zeros(101),                         # constant: settles at once (0)
                  np.exp(-t),                             # settles
                  np.sin(40 * t),                         # never settles
                  np.where(t < 0.5, np.nan, 0.0),         # not finite: inf
                  rng.normal(size=101)])
    assert settling_time_batch(t, y).tolist() == [settling_time(t, r) for r in y]
    u = rng.normal(size=(6, 101, 2))
    u[1, 2:] = np.nan           # a fall after 2 samples: too short for either measure
    u[2, 20:] = np.nan          # shorter than the filter needs, long enough for reversals
    u[3, 60:, 1] = np.nan       # one channel
    u[4, 0] = np.nan            # nothing finite
    assert sign_changes_per_s_batch(t, u).tolist() == [sign_changes_per_s(t, r) for r in u]
    assert rms_above_cutoff_batch(t, u).tolist() == [rms_above_cutoff(t, r) for r in u]
    np.testing.assert_allclose(control_effort_batch(t, u), [control_effort(t, r) for r in u], rtol=RTOL)
    assert rms_above_cutoff_batch(t, u)[[1, 2, 4]].tolist() == [0.0, 0.0, 0.0]


def test_rms_batch_on_uneven_times_groups_records_by_their_rate():
    # jittered sample times: prefixes of other lengths have other median periods (other designs)
    rng = np.random.default_rng(2)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.9e-3, 1.1e-3, 400))])
    u = rng.normal(size=(5, 401, 2))
    for j, end in enumerate((401, 300, 120, 60, 31)):
        u[j, end:] = np.nan
    one = [rms_above_cutoff(t, r) for r in u]
    assert len({1 / np.median(np.diff(t[:e])) for e in (401, 300, 120, 60, 31)}) > 1
    assert rms_above_cutoff_batch(t, u).tolist() == one


def test_robustness_outcomes_equal_the_one_record_computation():
    # what robustness._record writes per sample against the per-trajectory loop it replaced
    from twip_codegen.model.stability import outcome
    from twip_codegen.studies.robustness import _record
    res = _batch("smc")
    t = res.t
    outcomes = [{"sample": j} for j in range(len(res.x))]
    _record(outcomes, "smc", res, t, 1.5)
    for j, out in enumerate(outcomes):
        x, u, fell = res.x[j], res.u[j], bool(res.fell[j])
        pos = np.inf if fell else settling_time(t, x[:, 0])
        ang = np.inf if fell else settling_time(t, x[:, 2])
        want = {"fell": fell, "diverged": outcome(x, fell, res.integration_unstable[j]) == "diverged",
                "position_settling_time": pos, "angle_settling_time": ang,
                "settled": (not fell) and max(pos, ang) <= 1.5,
                "peak_tilt": float(np.nanmax(np.abs(x[:, 2]))),
                "control_effort": control_effort(t, u),
                **{f"chattering_{k}": v for k, v in chattering(t, u).items()}}
        got = out["smc"]
        assert got.keys() == want.keys()
        assert got.pop("control_effort") == pytest.approx(want.pop("control_effort"), rel=RTOL)
        assert got == want


def _old_record(outcomes, name, res, t, settle_within):
    """The per-trajectory loop robustness.run_batch ran before the batch metrics."""
    from twip_codegen.model.stability import outcome
    for j, out in enumerate(outcomes):
        x, u = res.x[j], res.u[j]
        fell = bool(res.fell[j])
        pos = np.inf if fell else settling_time(t, x[:, 0])
        ang = np.inf if fell else settling_time(t, x[:, 2])
        out[name] = {"fell": fell, "diverged": outcome(x, fell, res.integration_unstable[j]) == "diverged",
                     "position_settling_time": pos, "angle_settling_time": ang,
                     "settled": (not fell) and max(pos, ang) <= settle_within,
                     "peak_tilt": float(np.nanmax(np.abs(x[:, 2]))),
                     "control_effort": control_effort(t, u),
                     **{f"chattering_{k}": v for k, v in chattering(t, u).items()}}


def test_a_small_study_equals_the_per_trajectory_computation(monkeypatch):
    from twip_codegen.studies import robustness
    robot = twip.load_robot("nxtway-gs")
    study = robustness.Study(samples=5, spread=0.2, seed=11, t_end=3.0, voltage_limit=robot.voltage_limit,
                             push=(1.0, 1.0, 0.1))
    new = robustness.run_study(robot, study, batch_size=3)
    monkeypatch.setattr(robustness, "_record", _old_record)
    old = robustness.run_study(robot, study, batch_size=3)
    assert [s["sample"] for s in new["samples"]] == list(range(5))
    for a, b in zip(new["samples"], old["samples"]):
        assert list(a) == list(b)                            # the rows in the same order
        for name in robustness.controller_rows():
            ra, rb = dict(a[name]), dict(b[name])
            assert ra.pop("control_effort") == pytest.approx(rb.pop("control_effort"), rel=RTOL)
            assert ra == rb, name
    assert any(s["uncontrolled"]["fell"] for s in new["samples"])
    for name, m in new["summary"].items():
        for key, value in m.items():
            assert value == pytest.approx(old["summary"][name][key], rel=RTOL), (name, key)
