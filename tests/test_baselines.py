"""Fair baselines: LQR and LQI designed for the run's rate settle at 200 Hz and 100 Hz too."""

from __future__ import annotations

import json

import pytest

from .test_cli import twip_cli


@pytest.mark.parametrize("controller", ["lqr", "lqi"])
@pytest.mark.parametrize("dt", ["0.005", "0.01"])
def test_discrete_lqr_and_lqi_settle_within_3_s_at_slow_rates(controller, dt):
    proc = twip_cli("simulate", "--controller", controller, "--dt", dt, "--x0=0,0.1,0,0,0,0", "--t-end", "20",
                    "--json")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["outcome"] == "up"
    times = [data["metrics"][f"{q}_settling_time"] for q in ("position", "speed", "angle")]
    assert all(t is not None and t < 3.0 for t in times), times
    # Designed for the run's rate: the JSON's controller says so.
    assert data["controller"]["dt"] == float(dt)
