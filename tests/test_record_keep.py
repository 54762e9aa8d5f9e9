"""A batch's record chosen knowingly (issue 38, item 2; ``twip_codegen/sim/record.py``): the size
stated before a run against the arrays a run returns; ``keep="float32"`` against the double
record rounded here (and the stated bound of 2**-24 relative); ``keep="metrics"`` against
``study_metrics_batch`` of the full double record; the chunked runs (several chunks, options per
trajectory sliced per chunk) against one unchunked run, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.core.errors import InputError
from twip_codegen.model.robot import Robot, validate_parameters
from twip_codegen.sim import record as R
from twip_codegen.sim.metrics import study_metrics_batch

N, T_END, DT = 37, 1.5, 1e-3
N_STEPS = round(T_END / DT)


@pytest.fixture(scope="module")
def setup():
    plant = twip.Plant("nxtway-gs", "physics")
    ctrl = twip.SlidingMode.design(twip.Plant("nxtway-gs", "physics-linear"))
    rng = np.random.default_rng(3)
    x0 = np.column_stack([np.zeros(N), rng.normal(0, 0.3, N), rng.normal(0, 0.25, N), np.zeros((N, 3))])
    dist = rng.normal(0, 0.3, (N, N_STEPS, 3))          # per trajectory: sliced per chunk
    full = twip.simulate(plant, ctrl, x0, T_END, DT, disturbance=dist)
    return plant, ctrl, x0, dist, full


@pytest.fixture
def small_chunks(monkeypatch):
    # chunks of 16 trajectories: 16, 16 and 5 here (the last one without the reused record)
    monkeypatch.setattr(R, "CHUNK_BYTES", 16 * (N_STEPS + 1) * 80)


def test_the_estimate_is_the_size_of_the_record_a_run_returns(setup):
    *_, full = setup
    size = R.estimate(N, T_END, DT)
    assert size.bytes == full.x.nbytes + full.u.nbytes + full.sigma.nbytes
    assert size.samples == len(full.t)
    assert R.estimate(N, T_END, DT, keep="float32").bytes * 2 == size.bytes
    assert R.estimate(N, T_END, DT, keep="metrics").bytes == 0
    assert R.estimate(N, T_END, DT, record=10).samples == len(full.t[::10])
    assert str(R.estimate(1000, 10.0)) == "1000 trajectories x 10001 samples of x, u, sigma (float64): 800 MB"


def test_float32_record_is_the_double_record_rounded(setup, small_chunks):
    plant, ctrl, x0, dist, full = setup
    assert full.fell.any() and not full.fell.all()       # falls (NaN in the record) and runs that stay up
    single = twip.simulate(plant, ctrl, x0, T_END, DT, disturbance=dist, keep="float32")
    for name in ("x", "u", "sigma"):
        got, ref = getattr(single, name), getattr(full, name)
        assert got.dtype == np.float32 and got.shape == ref.shape
        np.testing.assert_array_equal(got, ref.astype(np.float32))
        ok = np.isfinite(ref)
        assert np.array_equal(np.isnan(got), np.isnan(ref))
        err = np.abs(got[ok].astype(float) - ref[ok])
        assert np.all(err <= 2.0**-24 * np.abs(ref[ok]) + 2.0**-150)
    for name in ("t", "fell", "fall_time", "status", "integration_unstable"):
        assert np.array_equal(getattr(single, name), getattr(full, name), equal_nan=True)


def test_metrics_only_equals_the_metrics_of_the_full_record(setup, small_chunks):
    plant, ctrl, x0, dist, full = setup
    got = twip.simulate(plant, ctrl, x0, T_END, DT, disturbance=dist, keep="metrics")
    assert isinstance(got, R.BatchMetrics)
    ref = study_metrics_batch(full.t, full.x, full.u)
    assert set(got.metrics) == set(ref)
    for key in ref:
        assert np.array_equal(got.metrics[key], ref[key], equal_nan=True), key
    assert np.array_equal(got.final, full.x[:, -1], equal_nan=True)
    assert np.array_equal(got.fell, full.fell) and np.array_equal(got.fall_time, full.fall_time, equal_nan=True)
    assert np.array_equal(got.status, full.status)


def test_chunks_take_each_trajectorys_own_plant_and_controller(setup, small_chunks):
    plant, ctrl, x0, _, _ = setup
    p = plant.robot.parameters
    plants = [twip.Plant(Robot(f"r{i}", validate_parameters({**p, "body_mass": p["body_mass"] * (0.8 + 0.4 * i / N)},
                                                            f"r{i}"), plant.robot.voltage_limit), "physics")
              for i in range(N)]
    ref = twip.simulate(plants, ctrl, x0, T_END, DT, record=7)
    got = twip.simulate(plants, ctrl, x0, T_END, DT, record=7, keep="float32")
    np.testing.assert_array_equal(got.x, ref.x.astype(np.float32))
    assert got.t.shape == ref.t.shape


def test_an_unknown_record_is_refused(setup):
    plant, ctrl, x0, _, _ = setup
    with pytest.raises(InputError, match="keep = 'float16'"):
        twip.simulate(plant, ctrl, x0, T_END, DT, keep="float16")
    with pytest.raises(InputError, match="out is the float64 record"):
        twip.simulate(plant, ctrl, x0, T_END, DT, keep="metrics", out=(None, None, None))


def test_a_large_record_in_a_plain_mapping_holds_the_same_numbers(setup, monkeypatch):
    import mmap
    plant, ctrl, x0, dist, full = setup
    monkeypatch.setattr(R, "LARGE_RECORD", 1)          # every record a mapping of its own
    mapped = twip.simulate(plant, ctrl, x0, T_END, DT, disturbance=dist)
    base = mapped.x
    while isinstance(base, np.ndarray) and base.base is not None:
        base = base.base
    assert isinstance(base.obj, mmap.mmap) and mapped.x.flags.writeable and mapped.x.flags.c_contiguous
    for name in ("x", "u", "sigma"):
        assert np.array_equal(getattr(mapped, name), getattr(full, name), equal_nan=True)
    assert R.empty((0, 3)).shape == (0, 3)             # nothing to map: numpy's
