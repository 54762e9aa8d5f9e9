"""The fronts (each law over its own tuning) and their verdicts, against independent computations:
SciPy's discrete Riccati solution and a plain RK4 loop of the compiled plant, hand-computed
Pareto fronts and interpolations, and a Python copy of the LQI's anti-windup rule."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

import twip_codegen as twip
from twip_codegen.control import DesignOptions, build
from twip_codegen.core.defaults import DEFAULT_X0
from twip_codegen.studies.fronts import closed_loop, fronts, horizon_for
from twip_codegen.studies.fronts_verdict import contest, dominance, family_tally, front_at, pareto, winners

from .test_independent_physics import random_robot

DT = 1e-3
EIG_ATOL = 1e-9          # eigenvalues of the sampled closed loop, ours against SciPy's
SETTLE_ATOL = 0.05       # s: the front's settling against a plain RK4 loop (one step per period)


def _point(v, t, certified=True, effort=None):
    return {"max_voltage": v, "settling_time": t, "certified": certified, "stable": True,
            "effort": v if effort is None else effort, "box_up": 1.0, "push_margin_N": 1.0, "pwm_rms": 1.0,
            "value": v}


# ---------------------------------------------------------------------------------------------
# The verdict's rules, at the edges of their tolerances
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("gap, tie", [(0.05 - 1e-9, True), (0.05 + 1e-9, False), (0.0, True), (0.2, False)])
def test_a_difference_under_the_tolerance_is_a_tie(gap, tie):
    values = {"a": 1.0, "b": 1.0 + gap, "c": 3.0, "d": None, "e": math.inf}
    assert winners(values, False, 0.05) == (["a", "b"] if tie else ["a"])
    # more is better: the mirror image
    assert winners({k: (-v if v is not None else None) for k, v in values.items()}, True, 0.05) == (
        ["a", "b"] if tie else ["a"])


def test_pareto_keeps_the_certified_points_nothing_beats_and_interpolates_between_them():
    pts = [_point(2.0, 3.0), _point(3.0, 3.5), _point(4.0, 2.0), _point(5.0, 1.0, certified=False),
           _point(6.0, 1.5), _point(6.0, 1.4)]
    front = pareto(pts)
    assert [(p["max_voltage"], p["settling_time"]) for p in front] == [(2.0, 3.0), (4.0, 2.0), (6.0, 1.4)]
    # by hand: halfway between (2, 3) and (4, 2) is 2.5; beyond the last point its value; below the first none
    assert front_at(pts, 3.0) == pytest.approx(2.5, abs=1e-15)
    assert front_at(pts, 5.0) == pytest.approx(1.7, abs=1e-15)
    assert front_at(pts, 9.0) == 1.4
    assert front_at(pts, 2.0 - 1e-12) is None
    assert front_at([_point(1.0, 1.0, certified=False)], 5.0) is None      # the gate: nothing certified


@pytest.mark.parametrize("gap, dominates", [(0.05 + 1e-9, True), (0.05 - 1e-9, False)])
def test_dominance_needs_more_than_the_tolerance_at_every_shared_level(gap, dominates):
    at = {"2": {"a": 1.0, "b": 1.0 + gap}, "4": {"a": 0.5, "b": 0.9}, "6": {"a": 0.4, "b": None}}
    assert dominance(at, 0.05)["a"] == (["b"] if dominates else [])
    assert dominance(at, 0.05)["b"] == []
    assert dominance({"2": {"a": 1.0, "b": None}}, 0.05)["a"] == []          # no shared level: no verdict


def test_a_family_counts_once_only_eligible_rows_win_and_row_criteria_are_not_tallied():
    # Six row margins won by "lqr", the row settling by "smc": row level, listed but not tallied;
    # the front criteria: three settling levels won by "smc", one push margin by "lqr": 1 to 1.
    table = {"settling": {"smc": 1.0, "lqr": 2.0, "bad": 0.5},
             **{k: {"smc": 1.0, "lqr": 2.0, "bad": 9.0} for k in ("step_offset_V", "pulse_50ms_V", "pulse_100ms_V",
                                                                 "push_N", "tilt0_rad", "speed0_mps")}}
    front = {"winners": {"front_settling@V2": ["smc"], "front_settling@V4": ["smc"], "front_settling@V6": ["smc"],
                         "front_push_margin_N@V4": ["lqr"]}, "no_contest": {}}
    out = family_tally(table, {"smc", "lqr"}, front)
    rows = out["row_families"]
    assert rows["margins (rows' own tunings)"]["winners"] == ["lqr"]
    assert rows["margins (rows' own tunings)"]["counts"]["lqr"] == 6
    assert rows["speed (rows' own tunings)"]["winners"] == ["smc"]     # "bad" settles faster but may not win
    assert out["families"]["speed"]["counts"] == {"smc": 3} and out["families"]["margins"]["winners"] == ["lqr"]
    assert out["tally"] == {"smc": ["speed"], "lqr": ["margins"]}
    assert "bad" not in out["tally"]
    assert family_tally(table, {"smc", "lqr"}, None)["tally"] == {}    # row criteria alone win no family


@pytest.mark.parametrize("others, alone", [({}, True), ({"b": None}, True), ({"b": math.inf}, True),
                                           ({"b": 9.0}, False)])
def test_a_criterion_with_one_contender_is_no_contest(others, alone):
    won, lone = contest({"a": 1.0, **others}, False, 0.05)
    assert (won, lone) == (([], ["a"]) if alone else (["a"], []))
    # a row criterion with one eligible contender: no win, listed as no contest
    out = family_tally({"settling": {"a": 1.0, "x": 0.5, **others}}, {"a", "b"}, None)
    assert out["won"]["settling"] == ([] if alone else ["a"])
    assert ("settling" in out["no_contest"]) == alone


# ---------------------------------------------------------------------------------------------
# Stability by eigenvalues, against SciPy
# ---------------------------------------------------------------------------------------------

def _zoh(A, B, dt):
    M = scipy.linalg.expm(np.block([[A, B], [np.zeros((2, 8))]]) * dt)
    return M[:6, :6], M[:6, 6:]


@pytest.mark.parametrize("robot", [twip.load_robot("nxtway-gs"), random_robot(np.random.default_rng(33), "r33")],
                         ids=["nxtway-gs", "random"])
def test_closed_loop_eigenvalues_are_scipys_for_an_lqr(robot):
    design = twip.Plant(robot, "physics-linear")
    ctrl = build("lqr", design, DesignOptions(dt=DT))
    A, B = design.linearize()
    Phi, Gamma = _zoh(A, B, DT)
    Q, R = np.diag(1 / np.array([0.1, 0.5, 0.1, 1.0, 0.2, 1.0]) ** 2), np.eye(2) / robot.voltage_limit ** 2
    P = scipy.linalg.solve_discrete_are(Phi, Gamma, Q, R)
    K = np.linalg.solve(R + Gamma.T @ P @ Gamma, Gamma.T @ P @ Phi)
    z = np.linalg.eigvals(Phi - Gamma @ K)
    cl = closed_loop(design, ctrl, DT)
    assert cl["stable"] and cl["radius"] == pytest.approx(np.abs(z).max(), abs=EIG_ATOL)
    assert cl["slowest_pole"] == pytest.approx(np.max(np.log(z.astype(complex)).real) / DT, rel=1e-6)
    assert horizon_for(cl["slowest_pole"]) >= min(40.0, 10.0 / -cl["slowest_pole"])


def test_the_papers_surface_is_unstable_by_its_eigenvalues_and_gets_nothing():
    robot = twip.load_robot("nxtway-gs")
    out = fronts(robot, rows=["smc-paper"], sensor_level=False)["smc-paper"]
    (p,) = out
    assert not p["stable"] and p["slowest_pole"] > 0 and not p["certified"]
    assert p["settling_time"] == math.inf and p["push_margin_N"] is None


# ---------------------------------------------------------------------------------------------
# The fronts' numbers, against a plain loop; the independent Bryson sweep
# ---------------------------------------------------------------------------------------------

def _rk4_runs(plant, Ks, x0, u_max, t_end, dt=DT):
    """A plain RK4 loop (one step per period) of the compiled plant's right-hand side for a batch
    of gains ``Ks`` (N, 2, 6): peak |u| (V) and the slowest settling time of position, speed,
    angle (the report's 2 % rule, final value 0)."""
    n = int(round(t_end / dt))
    x = np.tile(np.asarray(x0, float), (len(Ks), 1))
    xs, peak = np.empty((n + 1, len(Ks), 6)), np.zeros(len(Ks))
    xs[0] = x
    for k in range(n):
        u = np.clip(-np.einsum("nij,nj->ni", Ks, x), -u_max, u_max)
        peak = np.maximum(peak, np.abs(u).max(axis=1))
        k1 = plant.rhs(x, u)
        k2 = plant.rhs(x + dt / 2 * k1, u)
        k3 = plant.rhs(x + dt / 2 * k2, u)
        k4 = plant.rhs(x + dt * k3, u)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        xs[k + 1] = x
    t = np.arange(n + 1) * dt
    settle = []
    for i in range(len(Ks)):
        worst = 0.0
        for q in (0, 1, 2):
            e = np.abs(xs[:, i, q])
            if not np.all(np.isfinite(e)) or np.any(np.abs(xs[:, i, 2]) >= np.pi / 2):
                worst = math.inf
                break
            out = np.nonzero(e > 0.02 * e.max())[0]
            last = out[-1] if out.size else -1
            worst = max(worst, math.inf if last >= n - max(1, (n + 1) // 20) else t[last + 1])
        settle.append(worst)
    return peak, np.array(settle)


def test_at_the_robust_smcs_peak_the_gated_lqr_front_settles_as_fast_as_a_wider_plain_bryson_sweep():
    # The independent check of issue 33, on the front the report prints (gated at the sensor level):
    # a plain Bryson dlqr sweep, wider than the front's grid and off it (position 1.5 cm to 1.2 m,
    # wheel speed 0.15 to 12 m/s, pitch 0.5 to 50 rad; SciPy's Riccati solution on a ZOH of the
    # linearisation, a plain RK4 loop of the compiled plant), its designs within the robust SMC's
    # own peak voltage gated by the same certificate; the best certified one settles no faster than
    # the report's front at that voltage.  A coarse or one-line front fails here.
    robot = twip.load_robot("nxtway-gs")
    x0 = np.array(DEFAULT_X0, float)
    design, plant = twip.Plant(robot, "physics-linear"), twip.Plant(robot, "physics")
    smc = build("smc", design, DesignOptions(dt=DT))
    peak_smc = float(np.nanmax(np.abs(twip.simulate(plant, smc, x0, t_end=20.0, dt=DT).u)))
    front = fronts(robot, x0, DT, rows=["lqr"])["lqr"]          # sensor_level=True: the report's gate
    assert all(p["reason"] == "" and p["spectral_radius"] < 1 for p in front if p["certified"])
    assert all(p["reason"] for p in front if not p["certified"])
    ours = front_at(front, peak_smc)
    assert ours is not None
    A, B = design.linearize()
    Phi, Gamma = _zoh(A, B, DT)
    u_max = robot.voltage_limit
    scales, Ks = [], []
    for xs in np.geomspace(0.015, 1.2, 10):
        for vs in np.geomspace(0.15, 12.0, 4):
            for ps in (0.5, 50.0):
                Q = np.diag(1 / np.array([xs, vs, ps, 10 * ps, 0.2, 1.0]) ** 2)
                R = np.eye(2) / u_max ** 2
                P = scipy.linalg.solve_discrete_are(Phi, Gamma, Q, R)
                Ks.append(np.linalg.solve(R + Gamma.T @ P @ Gamma, Gamma.T @ P @ Phi))
                scales.append((xs, vs, ps))
    peak, settle = _rk4_runs(plant, np.array(Ks), x0, u_max, 20.0)
    within = [i for i in range(len(Ks)) if peak[i] <= peak_smc]
    grid = [{"aggressiveness": 0.1 / scales[i][0], "speed_scale": scales[i][1], "pitch_scale": scales[i][2]}
            for i in within]
    gated = fronts(robot, x0, DT, rows=["lqr"], grid={"lqr": grid})["lqr"]
    certified = [(i, p) for i, p in zip(within, gated) if p["certified"]]
    assert certified
    for i, p in certified:       # the same design, measured by the project and by the plain loop
        assert p["max_voltage"] == pytest.approx(peak[i], abs=0.05)
        assert p["settling_time"] == pytest.approx(settle[i], abs=SETTLE_ATOL)
    plain_best = min(settle[i] for i, _ in certified)
    assert ours <= plain_best + SETTLE_ATOL, (ours, plain_best)


@pytest.mark.parametrize("seed", [3, 5])
def test_fronts_on_random_robots_agree_with_a_plain_loop(seed):
    robot = random_robot(np.random.default_rng(seed), f"random{seed}")
    x0 = np.array([0, 0.1, 0, 0, 0, 0.0])
    out = fronts(robot, x0, DT, rows=["lqr", "nxtosek"], sensor_level=False)
    plant = twip.Plant(robot, "physics")
    lqr = out["lqr"]
    assert len(lqr) == 56 and all(set(p) >= {"knob", "value", "max_voltage", "settling_time"} for p in lqr)
    from twip_codegen.studies.fronts import build_point
    design = twip.Plant(robot, "physics-linear")
    for p in lqr[::9]:
        if not p["stable"]:
            assert p["settling_time"] == math.inf and p["push_margin_N"] is None
            continue
        K = build_point("lqr", p["value"], design, DT).K
        peak, settle = _rk4_runs(plant, K[None], x0, robot.voltage_limit, p["horizon"])
        assert p["max_voltage"] == pytest.approx(peak[0], abs=0.05)
        if math.isfinite(settle[0]):
            assert p["settling_time"] == pytest.approx(settle[0], abs=SETTLE_ATOL)
        assert 0.0 <= p["box_up"] <= 1.0
        if p["push_margin_N"] is not None:
            a, b = p["push_margin_both_N"]
            assert p["push_margin_N"] == min(a, b) and a == pytest.approx(b, rel=0.03)   # a symmetric plant


# ---------------------------------------------------------------------------------------------
# Anti-windup: the LQI without it falls where the compiled law (with it) holds
# ---------------------------------------------------------------------------------------------

def _lqi_loop(plant, K, Ki, u_max, x0, t_end, anti_windup, dt=DT):
    """The LQI written here from its equations (u = -K x - Ki z, z += dt [Xr, delta]; with
    anti-windup the step is skipped while a motor beyond u_max would be pushed further), the plant
    by a plain RK4 step per period; returns the states (n+1, 6) up to a fall, and whether it fell."""
    x, z, xs = np.asarray(x0, float), np.zeros(2), [np.asarray(x0, float)]
    for _ in range(int(round(t_end / dt))):
        u = -K @ x - Ki @ z
        z_next = z + dt * np.array([x[0], x[4]])
        if not (anti_windup and np.any((np.abs(u) > u_max) & (u * (-Ki @ (z_next - z)) > 0))):
            z = z_next
        v = np.clip(u, -u_max, u_max)
        k1 = plant.rhs(x, v)
        k2 = plant.rhs(x + dt / 2 * k1, v)
        k3 = plant.rhs(x + dt / 2 * k2, v)
        k4 = plant.rhs(x + dt * k3, v)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        xs.append(x)
        if not abs(x[2]) < np.pi / 2:
            return np.array(xs), True
    return np.array(xs), False


def test_lqi_without_anti_windup_falls_where_the_law_with_it_holds():
    robot = twip.load_robot("nxtway-gs")
    design, plant = twip.Plant(robot, "physics-linear"), twip.Plant(robot, "physics")
    ctrl = build("lqi", design, DesignOptions(dt=DT))
    x0 = np.array([0.2, 0, 0, 0, 0, 0.0])      # 20 cm from where it must stand: saturated for a while
    t_end = 8.0
    res = twip.simulate(plant, ctrl, x0, t_end=t_end, dt=DT)
    with_aw, fell_aw = _lqi_loop(plant, ctrl.K, ctrl.Ki, ctrl.law().u_max, x0, t_end, True)
    without, fell_without = _lqi_loop(plant, ctrl.K, ctrl.Ki, ctrl.law().u_max, x0, t_end, False)
    # the loop here is the compiled law (two implementations of one rule)
    assert not res.fell and not fell_aw
    np.testing.assert_allclose(with_aw, res.x, atol=1e-9)
    # without the rule the integrators wind up: a much larger overshoot, then a fall
    assert fell_without
    assert np.min(without[:, 0]) < 2 * np.min(res.x[:, 0]) < 0


# ---------------------------------------------------------------------------------------------
# Sensors per robot, noise from the quanta, the settling band above the noise floor
# ---------------------------------------------------------------------------------------------

def test_a_robot_without_sensors_of_its_own_runs_at_its_own_full_scale():
    from twip_codegen.studies.robot_sensors import report_sensors
    caltech = twip.load_robot("caltech-segway")
    s = report_sensors(caltech)
    assert s.full_scale_voltage == pytest.approx(caltech.voltage_limit, rel=1e-12)      # 20 V, not the NXT's 8
    assert report_sensors(twip.load_robot("nxtway-gs")).name == "nxt"


def test_full_state_noise_is_the_sensors_quanta():
    from twip_codegen.sim.sensors import SENSOR_PRESETS
    from twip_codegen.studies.comparison import quanta_noise
    robot = twip.load_robot("nxtway-gs")
    s = SENSOR_PRESETS["nxt"]
    r, D = robot.parameters["wheel_radius"], robot.parameters["track_width"]
    count = 2 * np.pi * r / 360.0                     # one degree of wheel, m
    for dt in (1e-3, 5e-3):
        std = quanta_noise(robot, s, dt)
        # by hand: a uniform rounding error of q has variance q^2/12; a speed differences two of them
        assert std[0] == pytest.approx(count / np.sqrt(24), rel=1e-12)
        assert std[1] == pytest.approx(count / dt / np.sqrt(12), rel=1e-12)
        assert std[3] == pytest.approx(np.sqrt(1 / 12 + s.gyro_noise ** 2) * np.pi / 180, rel=1e-12)
        assert std[5] == pytest.approx(np.sqrt(2) * count / (D * dt * np.sqrt(12)), rel=1e-12)


@pytest.mark.parametrize("floor, want", [(0.0, 0.3), (0.05 + 1e-12, 0.2), (0.1 + 1e-12, 0.1)])
def test_the_settling_band_is_never_under_its_floor(floor, want):
    from twip_codegen.sim.metrics import settling_time
    t = np.arange(11) * 0.1
    y = np.array([1.0, 0.1, 0.05, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    # by hand: the 2 % band is 0.02: inside for good from t = 0.3; a floor just above 0.05 from 0.2;
    # just above 0.1 from 0.1 (y(0) = 1 is outside every band)
    assert settling_time(t, y, final=0.0, floor=floor) == pytest.approx(want)


def test_the_verdict_says_so_when_no_row_may_win():
    # A robot on which no law is certified (the Caltech Segway's report, issue 33): the verdict names
    # nobody instead of failing.
    from twip_codegen.studies.comparison import family_lines
    lines = family_lines({"settling": {"a": 1.0, "b": 2.0}}, set(), None)
    assert lines[0].startswith("Who may win (stable closed loop and certified at the sensor level): none; a and b")
    assert lines[-1].endswith("Families won: none.")
