"""Disturbance margins (twip margins): six margins for every registered controller, and the
bisection's answer checked by independent runs of `twip simulate` just below and just above it."""

from __future__ import annotations

import json

import pytest

from twip_codegen.controllers import controller_names
from twip_codegen.margins import MARGINS, margins

from .test_cli import twip_cli


def test_margins_json_gives_the_six_margins_for_every_registered_controller():
    for name in controller_names():
        proc = twip_cli("margins", "--controller", name, "--json")
        assert proc.returncode == 0, proc.stderr
        data = json.loads(proc.stdout)
        assert list(data["margins"]) == list(MARGINS), name
        for key, value in data["margins"].items():
            lo, hi = data["brackets"][key]
            assert value == lo >= 0
            # Within the stated tolerance: the bracket's width at most 1 % of its upper end (or a
            # margin of about 0, for no control).
            assert hi is not None and (hi - lo <= 0.01 * hi or hi < 1e-5), (name, key, lo, hi)
        if name != "none":
            assert all(v > 0 for v in data["margins"].values()), (name, data["margins"])


def _simulate_args(key: str, value: float) -> list[str]:
    if key == "step_offset_V":
        return ["--input-offset", f"{value!r},{value!r},1"]
    if key == "pulse_50ms_V":
        return ["--input-offset", f"{value!r},{value!r},1,0.05"]
    if key == "push_N":
        return ["--push", f"{value!r},1,0.1"]
    if key == "tilt0_rad":
        return [f"--x0=0,0,{value!r},0,0,0"]
    raise AssertionError(key)


@pytest.mark.parametrize("controller, key", [("lqr", "step_offset_V"), ("smc", "push_N"),
                                             ("ismc", "pulse_50ms_V"), ("lqi", "tilt0_rad")])
def test_simulate_holds_at_097_and_falls_at_103_of_a_margin(controller, key):
    margin = margins("nxtway-gs", controller, keys=[key])["margins"][key]
    outcomes = {}
    for factor in (0.97, 1.03):
        args = ["--x0=0,0,0,0,0,0"] if key != "tilt0_rad" else []
        proc = twip_cli("simulate", "--controller", controller, "--t-end", "6", "--json", *args,
                        *_simulate_args(key, factor * margin))
        assert proc.returncode == 0, proc.stderr
        outcomes[factor] = json.loads(proc.stdout)["outcome"]
    assert outcomes == {0.97: "up", 1.03: "fell"}, (controller, key, margin, outcomes)
