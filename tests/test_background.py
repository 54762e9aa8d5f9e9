"""twip_codegen.core.background: a forked child's value, its errors, and the same in-process."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from twip_codegen.core import background
from twip_codegen.core.errors import InputError


def _pid_and_sum(values):
    return os.getpid(), float(np.sum(values))


def _bad_input():
    raise InputError("x = 3 m must be below 2 m")


def _bug():
    return 1 / 0


def _slow(path):
    time.sleep(30)
    path.write_text("too late")


@pytest.mark.parametrize("enabled", [True, False])
def test_the_value_comes_back_from_the_child_or_from_here(enabled):
    job = background.start(_pid_and_sum, np.arange(5.0), enabled=enabled)
    pid, total = job.result()
    assert total == 10.0
    assert (pid != os.getpid()) == (enabled and background.forking())


@pytest.mark.parametrize("enabled", [True, False])
def test_errors_are_raised_by_result(enabled):
    with pytest.raises(InputError, match="x = 3 m must be below 2 m"):
        background.start(_bad_input, enabled=enabled).result()
    with pytest.raises((RuntimeError, ZeroDivisionError), match="ZeroDivisionError|division by zero"):
        background.start(_bug, enabled=enabled).result()


@pytest.mark.skipif(not background.forking(), reason="no fork on this platform")
def test_a_cancelled_child_writes_nothing(tmp_path):
    job = background.start(_slow, tmp_path / "late.txt")
    t0 = time.perf_counter()
    job.cancel()
    assert time.perf_counter() - t0 < 10
    assert not (tmp_path / "late.txt").exists()
    with pytest.raises(RuntimeError, match="cancelled"):
        job.result()
