"""The timing envelope as schedules of true periods: what a real control task does to the loop.

A balancer assumes its period (``SensorModel.period``, nxtOSEK's 4 ms); the task that calls it
is late or early (another clock, other tasks) and now and then overruns.  A *schedule* is the
true time from each call to the next, s, shape ``(n_steps,)``, which
:func:`~twip_codegen.sim.sensors.simulate_sensors` takes as ``periods``: the plant runs that long
between two calls while the balancer's estimator and law still integrate with their own ``dt``.

The cases of a sensor model's envelope (:attr:`SensorModel.envelope`, declared in ``[sensors]``
or by its rule):

- ``nominal``: every period as assumed;
- ``fast``, ``slow``: every period ``period_min`` or ``period_max`` (a clock off by that much);
- ``overrun``: nominal with one ``overrun_period`` every ``overrun_every``-th call;
- ``slow+overrun``: ``period_max`` with the overruns (the envelope's worst corner).
"""

from __future__ import annotations

import numpy as np

from ..core.errors import InputError

__all__ = ["TIMING_CASES", "schedule", "case_periods", "calls_for"]

#: the envelope's cases, in the order reports list them
TIMING_CASES = ("nominal", "fast", "slow", "overrun", "slow+overrun")


def case_periods(envelope: dict, case: str) -> tuple[float, float | None, int]:
    """``(base period, overrun period or None, overrun every)`` of one case, s."""
    if case not in TIMING_CASES:
        raise InputError(f"timing case {case!r} is not one of {', '.join(TIMING_CASES)}")
    base = {"nominal": envelope["period"], "fast": envelope["period_min"], "slow": envelope["period_max"],
            "overrun": envelope["period"], "slow+overrun": envelope["period_max"]}[case]
    every = envelope["overrun_every"] if case.endswith("overrun") else 0
    return base, (envelope["overrun_period"] if every else None), every


def schedule(envelope: dict, case: str, n_steps: int) -> np.ndarray:
    """The true periods of ``n_steps`` calls in one case of ``envelope``, s, shape (n_steps,):
    the overrun falls on calls ``every - 1``, ``2 every - 1``, ... (the 10th, 20th, ...)."""
    base, over, every = case_periods(envelope, case)
    out = np.full(int(n_steps), float(base))
    if every:
        out[every - 1::every] = over
    return out


def calls_for(envelope: dict, case: str, t_end: float) -> int:
    """The number of calls whose schedule covers ``t_end`` s of true time in ``case``."""
    base, over, every = case_periods(envelope, case)
    mean = base if not every else ((every - 1) * base + over) / every
    return max(1, int(np.ceil(t_end / mean - 1e-9)))
