"""``simulate(record=k)``: every k-th sample, equal to the full record sliced ``[::k]`` bit for bit
(the C loop stores only those rows, one trajectory at a time and in the lanes alike), with
the fall, the status and the NaN rows after a fall the full run's."""

from __future__ import annotations

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.core.errors import InputError

X0 = np.array([0, 0.1, 0, 0, 0, 0])


@pytest.fixture(scope="module")
def setup():
    plant = twip.Plant("nxtway-gs", "physics")
    ctrl = twip.SlidingMode.design(twip.Plant("nxtway-gs", "physics-linear"))
    return plant, ctrl


def _same(a, b):
    """Equal bit for bit, NaN where the other is NaN (a fall's rows)."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    assert np.array_equal(a.view(np.uint8), b.view(np.uint8)) if a.dtype == float else np.array_equal(a, b)


def _check(full, part, k):
    for name in ("t", "x", "u", "sigma"):
        _same(getattr(part, name), getattr(full, name)[..., ::k, :] if name != "t" else full.t[::k])
    assert np.array_equal(part.fell, full.fell) and np.array_equal(part.status, full.status)
    assert np.array_equal(np.nan_to_num(part.fall_time, nan=-1.0) if part.fall_time is not None else -1,
                          np.nan_to_num(full.fall_time, nan=-1.0) if full.fall_time is not None else -1)
    if full.reference is not None:
        _same(part.reference, full.reference[..., ::k, :])


@pytest.mark.parametrize("k", [1, 2, 7, 10, 1000, 5000])
def test_record_equals_the_full_record_sliced(setup, k):
    plant, ctrl = setup
    full = twip.simulate(plant, ctrl, X0, 2.0, 1e-3)
    _check(full, twip.simulate(plant, ctrl, X0, 2.0, 1e-3, record=k), k)


@pytest.mark.parametrize("k", [3, 10, 64])
@pytest.mark.parametrize("lanes", [False, True])
def test_record_of_a_batch_with_falls_noise_offset_and_reference(setup, k, lanes):
    # Some robots fall (large tilts; the fall lands on and between stored samples), with noise,
    # an input offset and a speed command: every output the full run's, sliced.
    plant, ctrl = setup
    rng = np.random.default_rng(4)
    n = 11
    x0 = np.tile(X0, (n, 1))
    x0[:, 2] = np.linspace(-0.9, 0.9, n)
    t_end, dt = 1.0, 1e-3
    noise = rng.normal(0, 1e-3, (n, 1000, 6))
    kw = dict(noise=noise, input_offset=[0.02, -0.01], v_ref=0.1, lanes=lanes)
    full = twip.simulate(plant, ctrl, x0, t_end, dt, **kw)
    assert full.fell.any() and not full.fell.all()
    _check(full, twip.simulate(plant, ctrl, x0, t_end, dt, record=k, **kw), k)


def test_record_on_the_linear_and_3d_plants(setup):
    _, ctrl = setup
    for model in ("physics-linear", "physics-3d"):
        plant = twip.Plant("nxtway-gs", model)
        full = twip.simulate(plant, ctrl, X0, 1.0, 1e-3)
        _check(full, twip.simulate(plant, ctrl, X0, 1.0, 1e-3, record=4), 4)
    # a batch of 9 (the lanes on physics-3d: a full group of 8 and one), some falling
    x0 = np.tile(X0, (9, 1))
    x0[:, 2] = np.linspace(-0.9, 0.9, 9)
    plant = twip.Plant("nxtway-gs", "physics-3d")
    full = twip.simulate(plant, ctrl, x0, 1.0, 1e-3, lanes=True)
    assert full.fell.any() and not full.fell.all()
    _check(full, twip.simulate(plant, ctrl, x0, 1.0, 1e-3, lanes=True, record=6), 6)


@pytest.mark.parametrize("record", [0, -1, 1.5, True, "2"])
def test_record_must_be_a_whole_number_from_one(setup, record):
    plant, ctrl = setup
    with pytest.raises(InputError, match="record"):
        twip.simulate(plant, ctrl, X0, 0.1, 1e-3, record=record)
