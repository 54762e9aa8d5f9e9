"""Disturbance margins (twip margins): six margins for every registered controller, and the
bisection's answer checked by independent runs of `twip simulate` just below and just above it."""

from __future__ import annotations

import json

import pytest

from twip_codegen.control import controller_names
from twip_codegen.studies.margins import MARGINS, margins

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


def test_simulate_reads_the_robustness_studys_disturbance_options_and_reports_the_layer():
    import numpy as np

    import twip_codegen as twip
    from twip_codegen.control import build
    from twip_codegen.sim.metrics import outside_layer_fraction
    from twip_codegen.studies.robustness import disturbance_forces
    proc = twip_cli("simulate", "--controller", "smc", "--t-end", "3", "--json", "--push", "2,1,0.1",
                    "--wheel-force", "0.5,0.5,1", "--voltage-limit", "7")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    # The same run through the API: the robustness study's force layout, the law designed for 7 V.
    design = twip.Plant("nxtway-gs", "physics-linear")
    ctrl = build("smc", design, u_max=7.0)
    t = np.arange(3001) * 1e-3
    res = twip.simulate(twip.Plant("nxtway-gs"), ctrl, [0, 0.1, 0, 0, 0, 0], t_end=3.0,
                        disturbance=disturbance_forces((2.0, 1.0, 0.1), (0.5, 0.5, 1.0), t))
    np.testing.assert_allclose(np.array(data["x"]), res.x, rtol=0, atol=1e-12)
    assert data["controller"]["voltage_limit"] == 7.0 and np.abs(res.u).max() <= 7.0
    frac = data["sliding"]["outside_layer_fraction"]
    layer = ctrl.boundary_layer
    assert data["sliding"]["boundary_layer"] == layer
    assert frac == outside_layer_fraction(res.sigma, layer) == float(
        np.mean((np.abs(res.sigma) > layer).any(axis=1)))
    assert 0 < frac < 0.05      # the push leaves the layer briefly
    lqr = json.loads(twip_cli("simulate", "--controller", "lqr", "--t-end", "1", "--json").stdout)
    assert lqr["sliding"]["outside_layer_fraction"] is None


def test_margins_in_lockstep_equal_one_controller_at_a_time():
    # margins_of runs every controller's search of a margin in one batch per round; each
    # search must take the same path as margins() alone (same brackets, same number of runs)
    import twip_codegen as twip
    from twip_codegen.studies.comparison import controllers
    from twip_codegen.studies.margins import margins_of
    robot = twip.load_robot("nxtway-gs")
    ctrls = {k: v for k, v in controllers(twip.Plant(robot, "physics-linear")).items()
             if k in ("smc-robust", "lqr", "sta", "nxtosek")}
    together = margins_of(robot, ctrls, 1e-3)
    alone = {name: margins(robot, name, dt=1e-3, ctrl=ctrl) for name, ctrl in ctrls.items()}
    assert together == alone
    assert list(together["lqr"]["margins"]) == list(MARGINS)


def test_twip_margins_gives_the_smaller_of_both_directions_and_both():
    # Issue 33: a margin measured one way only overstated what a law holds the other way.  The CLI's
    # margin is the smaller of both directions, both listed; on the planar model from rest the two
    # agree to the bisection's tolerance (the model is symmetric under x -> -x, u -> -u).
    out = twip_cli("margins", "--controller", "lqr", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    tol = data["settings"]["tolerance"]
    for key in MARGINS:
        ahead, back = data["margins_forward"][key], data["margins_backward"][key]
        assert data["margins"][key] == min(ahead, back)
        assert ahead == pytest.approx(back, rel=2 * tol)
    assert data["surface"] is None          # an LQR has no sliding surface
    text = twip_cli("margins", "--controller", "lqr").stdout
    assert "the smaller of both directions" in text and "backward" in text


def test_margins_from_simulates_x0_explain_its_backward_push():
    # Issue 33: `twip simulate --controller lqr --push=-4.5,1,0.1` fell although the push margin
    # (from rest) was 4.64 N.  From rest the margins say so; from simulate's own x0 (moving
    # forward) `twip margins --x0` gives the backward margin, and `twip simulate` from that x0
    # (an independent run) holds a backward push at 0.97 of it and falls at 1.03.
    text = twip_cli("margins", "--controller", "lqr").stdout
    assert "every run starts from rest" in text
    out = twip_cli("margins", "--controller", "lqr", "--x0=0,0.1,0,0,0,0", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["x0"] == [0, 0.1, 0, 0, 0, 0]
    back = data["margins_backward"]["push_N"]
    assert back < data["margins_forward"]["push_N"]            # not symmetric away from rest
    outcomes = {}
    for factor in (0.97, 1.03):
        proc = twip_cli("simulate", "--controller", "lqr", "--t-end", "6", "--json", "--x0=0,0.1,0,0,0,0",
                        f"--push={-factor * back!r},1,0.1")
        assert proc.returncode == 0, proc.stderr
        outcomes[factor] = json.loads(proc.stdout)["outcome"]
    assert outcomes == {0.97: "up", 1.03: "fell"}, (back, outcomes)
    bad = twip_cli("margins", "--controller", "lqr", "--x0=0,0.1,0")
    assert bad.returncode == 2 and "--x0" in bad.stderr and "Traceback" not in bad.stderr
