"""The 3-D model ``physics-3d``: Newton-Euler (derive.model3d) against Kane's method (derive.kane3d),
energy, reduction to ``physics``, linearisation, and the lean of a steady turn."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, fsolve

from derive import model3d, parameters3d
from derive.eliminate import DIST, U, X, nonlinear_state_space
from derive.errata import reference_robot
from derive.kane3d import kane_model
from derive.linearize import OPERATING_POINT, linear_model
from derive.symbols import PARAMETER_SYMBOLS as P
from derive.symbols import PARAMETERS
from derive.units import SYMBOL_DIMENSIONS, dimension, parse_unit

Jpr, Jwd = parameters3d.Jpr, parameters3d.Jwd
ALL = tuple(p.symbol for p in PARAMETERS)          # the 3-D inertias are the last two
KEYS = tuple(p.key for p in PARAMETERS)
NXTWAY = {p.key: reference_robot()[p.symbol] for p in PARAMETERS}


def random_robot(rng) -> dict:
    """A physically plausible robot by key: NXTway-GS values times log-uniform factors in [e^-1, e].

    The 3-D inertias are their default rule times their own factor; the drivetrain losses are
    drawn in [0, 2] times the preset's (or 1e-3 where the preset has 0).
    """
    robot = {}
    for p in PARAMETERS:
        base = NXTWAY[p.key]
        if p.constraint == "nonnegative":
            robot[p.key] = float(rng.uniform(0, 2)) * (base or 1e-3)
        else:
            robot[p.key] = base * float(np.exp(rng.uniform(-1, 1)))
    for key, value in parameters3d.default_inertias(robot).items():
        robot[key] = value * float(np.exp(rng.uniform(-1, 1)))
    return robot


def vector(robot: dict) -> list[float]:
    return [parameters3d.with_defaults(robot)[k] for k in KEYS]


# -- the two derivations -----------------------------------------------------------------------

def test_kane_mass_matrix_and_forcing_are_the_newton_euler_rows_negated():
    # Kane's generalised equations for v, theta_p_dot, delta_dot (fr + fr* = 0) are, term by term,
    # the Newton-Euler rows (8), (10) about the axle, (11) with the opposite sign.
    ne, kane = model3d.state_space_3d(), kane_model()
    assert (kane.mass_matrix + ne.mass_matrix).applyfunc(
        lambda e: sp.trigsimp(sp.cancel(e))) == sp.zeros(3, 3)
    assert (kane.forcing + ne.forcing).applyfunc(
        lambda e: sp.trigsimp(sp.cancel(e))) == sp.zeros(3, 1)


def test_kane_and_newton_euler_accelerations_agree_at_1000_random_robots_and_states():
    ne = sp.lambdify([X, U, DIST, ALL], model3d.state_space_3d().rhs, "numpy", cse=True)
    kane = sp.lambdify([X, U, DIST, ALL], kane_model().rhs, "numpy", cse=True)
    rng = np.random.default_rng(15)
    errors = []
    for _ in range(1000):
        p = vector(random_robot(rng))
        x = [rng.uniform(-1, 1), rng.uniform(-2, 2), rng.uniform(-np.pi, np.pi), rng.uniform(-5, 5),
             rng.uniform(-np.pi, np.pi), rng.uniform(-5, 5)]
        u, d = rng.uniform(-8, 8, 2), rng.uniform(-1, 1, 3)
        a, b = (np.asarray(f(x, u, d, p), dtype=float).ravel() for f in (ne, kane))
        assert np.all(np.isfinite(a)) and np.all(np.isfinite(b)), (a, b)
        errors.append(np.max(np.abs(a - b)) / np.max(np.abs(a)))
    assert max(errors) < 1e-10, max(errors)


def test_energy_expression_equals_kane_bodies_kinetic_plus_potential():
    # model3d writes T + V by hand from its kinematics; Kane's side sums
    # sympy.physics.mechanics.kinetic_energy over its five bodies.
    kane = kane_model()
    difference = model3d.energy_expression() - kane.kinetic_energy - kane.potential_energy
    assert sp.trigsimp(sp.cancel(difference)) == 0


def test_energy_function_evaluates_the_expression():
    kane = kane_model()
    independent = sp.lambdify([X, ALL], kane.kinetic_energy + kane.potential_energy, "numpy")
    rng = np.random.default_rng(3)
    for _ in range(20):
        robot = random_robot(rng)
        x = rng.uniform(-2, 2, 6)
        assert model3d.energy(x, robot) == pytest.approx(independent(x, vector(robot)), rel=1e-12)


def test_planar_velocity_is_the_axle_midpoints_velocity_in_kanes_kinematics():
    floor = sp.lambdify([X], kane_model().floor_velocity, "numpy")
    rng = np.random.default_rng(4)
    for _ in range(20):
        x = rng.uniform(-4, 4, 6)
        np.testing.assert_allclose(model3d.planar_velocity(x), np.ravel(floor(x)), rtol=1e-14,
                                   atol=1e-14)


# -- energy of the passive robot -----------------------------------------------------------------

PASSIVE = {"torque_constant": 0.0, "back_emf_constant": 0.0, "motor_friction": 0.0,
           "floor_friction": 0.0}
# Falling from near upright while turning (tumbles through the hanging position), and swinging
# about the hanging position while turning: both exercise every 3-D term.
PASSIVE_STARTS = [[0.0, 0.3, 0.2, 0.5, 0.0, 3.0], [0.0, -0.2, 2.6, 0.0, 0.0, -4.0]]
ENERGY_TOLERANCE = 1e-9   # of the energy scale Mp g l, over 10 s


def _passive_drift(rhs, robot, x0):
    f = model3d.numeric_rhs(robot) if rhs is None else rhs
    sol = solve_ivp(f, (0.0, 10.0), x0, method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
    assert sol.success, sol.message
    times = np.linspace(0.0, 10.0, 2001)
    states = sol.sol(times)
    e = model3d.energy(states, robot)
    scale = robot["body_mass"] * robot["gravity"] * robot["com_distance"]
    return float(np.max(np.abs(e - e[0])) / scale), states


@pytest.mark.parametrize("x0", PASSIVE_STARTS)
def test_passive_robot_keeps_its_energy_for_10_s(x0):
    robot = {**NXTWAY, **PASSIVE}
    drift, states = _passive_drift(None, robot, x0)
    assert drift < ENERGY_TOLERANCE, drift
    # The run is not trivial: the pitch covers a wide range and the yaw rate stays large.
    assert np.ptp(states[2]) > 1.0 and np.min(np.abs(states[5])) > 0.1


def test_energy_check_detects_a_missing_centrifugal_pitch_term():
    # The same check on a model without the (Mp l^2 + Jpr - Jpd) sin cos delta_dot^2 moment fails.
    ss = model3d.state_space_3d()
    m, b = ss.mass_matrix, ss.forcing
    wrong_b1 = b[1] - model3d.report_terms()["pitch_new"]
    det = m[0, 0] * m[1, 1] - m[0, 1] ** 2
    wrong = sp.Matrix([X[1], (m[1, 1] * b[0] - m[0, 1] * wrong_b1) / det, X[3],
                       (m[0, 0] * wrong_b1 - m[1, 0] * b[0]) / det, X[5], b[2] / m[2, 2]])
    function = sp.lambdify([X, U, DIST, ALL], wrong, "numpy", cse=True)
    robot = {**NXTWAY, **PASSIVE}
    p = vector(robot)
    drift, _ = _passive_drift(
        lambda t, x: np.asarray(function(x, (0, 0), (0, 0, 0), p), dtype=float).ravel(),
        robot, PASSIVE_STARTS[0])
    assert drift > 1e3 * ENERGY_TOLERANCE, drift


# -- reduction to physics and linearisation ------------------------------------------------------

def test_zero_yaw_rate_reduces_forward_and_pitch_to_physics():
    three_d = model3d.state_space_3d().rhs.subs(X[5], 0)
    physics = nonlinear_state_space("physics").rhs
    for i in (1, 3):
        assert sp.cancel(three_d[i] - physics[i]) == 0, i
        assert not three_d[i].has(Jpr, Jwd)


def test_linearisation_equals_physics_with_the_wheels_diametral_inertia_in_yaw():
    # About upright the lean-dependent yaw inertia Jpd cos^2 + (Jpr + Mp l^2) sin^2 is Jpd, and
    # every delta_dot^2 and theta_p_dot delta_dot term has zero derivative; what remains new is
    # the wheels' own yaw inertia 2 Jwd.  So: rows 1-4 (forward, pitch) equal physics exactly,
    # and rows 5-6 equal physics with Jpd replaced by Jpd + 2 Jwd; Jpr does not appear.
    rhs = model3d.state_space_3d().rhs
    physics = linear_model("physics")
    yaw_inertia = {P["body_yaw_inertia"]: P["body_yaw_inertia"] + 2 * Jwd}
    for variables, planar in ((X, physics.A), (U, physics.B), (DIST, physics.E)):
        jac = rhs.jacobian(sp.Matrix(variables)).subs(OPERATING_POINT)
        assert not jac.has(Jpr)
        assert (jac[:4, :] - planar[:4, :]).applyfunc(sp.cancel) == sp.zeros(4, len(variables))
        assert (jac[4:, :] - planar[4:, :].subs(yaw_inertia)).applyfunc(sp.cancel) == sp.zeros(
            2, len(variables))


def test_mass_matrix_structure_and_lean_dependent_yaw_inertia():
    Mp, Jp, Jpd, lc = (P[k] for k in ("body_mass", "body_pitch_inertia", "body_yaw_inertia",
                                      "com_distance"))
    Mw, Jw, r, D, n, Jm = (P[k] for k in ("wheel_mass", "wheel_inertia", "wheel_radius",
                                          "track_width", "gear_ratio", "rotor_inertia"))
    s, c = sp.sin(X[2]), sp.cos(X[2])
    rotor = n**2 * Jm
    expected = sp.Matrix([
        [Mp + 2 * Mw + 2 * (Jw + rotor) / r**2, Mp * lc * c - 2 * rotor / r, 0],
        [Mp * lc * c - 2 * rotor / r, Jp + Mp * lc**2 + 2 * rotor, 0],
        [0, 0, Jpd * c**2 + (Jpr + Mp * lc**2) * s**2 + 2 * Jwd
         + D**2 / (2 * r**2) * (Mw * r**2 + Jw + rotor)]])
    assert (model3d.state_space_3d().mass_matrix - expected).applyfunc(
        lambda e: sp.simplify(e)) == sp.zeros(3, 3)
    terms = model3d.report_terms()
    assert sp.simplify(terms["pitch_new"] - (Mp * lc**2 + Jpr - Jpd) * s * c * X[5]**2) == 0
    assert sp.simplify(terms["forward_new"] - Mp * lc * s * X[5]**2) == 0
    assert sp.simplify(terms["yaw_new"] + (2 * (Jpr + Mp * lc**2 - Jpd) * s * c * X[3]
                                           + Mp * lc * s * X[1]) * X[5]) == 0


def test_every_row_of_the_3d_equations_is_dimensionally_consistent():
    units = ["m", "m/s", "rad", "rad/s", "rad", "rad/s"]
    dims = dict(SYMBOL_DIMENSIONS)
    dims.update({p.symbol: parse_unit(p.unit) for p in parameters3d.PARAMETERS_3D})
    dims.update({s: parse_unit(u) for s, u in zip(X, units)})
    dims.update({s: parse_unit("V") for s in U})
    dims.update({s: parse_unit("N") for s in DIST})
    ss = model3d.state_space_3d()
    acceleration = [parse_unit(units[i]) / parse_unit("s") ** 2 for i in (0, 2, 4)]
    for i in range(3):
        row = dimension(sp.expand(ss.forcing[i]), dims)
        for j in range(3):
            if ss.mass_matrix[i, j] != 0:
                got = dimension(sp.expand(ss.mass_matrix[i, j]), dims) * acceleration[j]
                assert sp.simplify(got / row) == 1, (i, j, got, row)


# -- steady turn ---------------------------------------------------------------------------------

def predicted_lean(robot, speed, yaw_rate, push):
    """The lean of a steady turn, from the balance of moments about the axle (by hand).

    In a steady turn (``Xr_dot = v``, ``delta_dot = w``, ``theta_p`` constant) the centre of mass
    ``G``, ``l sin(theta)`` ahead of the axle, circles the turn's axis: its acceleration along the
    heading is ``-l sin w^2``, so the axle forces sum to ``H = -Mp l sin w^2 - F_p``.  Each wheel
    turns at constant speed: ``H_i = H_Ti`` and ``C_i = r H_Ti + fw phi_dot_i``, so the motors
    exert ``C_L + C_R = r H + 2 fw v / r``.  The chassis' angular momentum about ``G`` turns with
    the heading: ``dL_G/dt . h2 = (Jpd - Jpr) sin cos w^2``.  Its pitch balance about ``G``,
    ``(Jpd - Jpr) s c w^2 = Mp g l s - H l c - (C_L + C_R)``, becomes

        Mp g l s + (Mp l^2 + Jpr - Jpd) s c w^2 + Mp l r s w^2 + F_p (l c + r) = 2 fw v / r

    gravity, the two centrifugal moments (the body's, and that of the traction force which bends
    ``G``'s path, acting at the wheel radius), the push, and the torque that holds the speed against
    the floor friction.  The wheels' and rotors' gyroscopic moments (spin about h2 turned about h3)
    point along h1, roll, and are taken by the normal forces: they do not appear.
    """
    g, Mp, lc, r = (robot[k] for k in ("gravity", "body_mass", "com_distance", "wheel_radius"))
    full = parameters3d.with_defaults(robot)
    inertia = Mp * lc**2 + full["body_roll_inertia"] - full["body_yaw_inertia"]
    fw, w = robot["floor_friction"], yaw_rate

    def balance(theta):
        s, c = np.sin(theta), np.cos(theta)
        return (Mp * g * lc * s + inertia * s * c * w**2 + Mp * lc * r * s * w**2
                + push * (lc * c + r) - 2 * fw * speed / r)

    return brentq(balance, -1.2, 1.2, xtol=1e-15)


def model_lean(robot, speed, yaw_rate, push):
    """Lean and voltages at which the model's accelerations vanish in the steady turn."""
    f = model3d.numeric_rhs(robot)

    def residual(z):
        theta, v_left, v_right = z
        xdot = f(0.0, [0.0, speed, theta, 0.0, 0.0, yaw_rate], (v_left, v_right), (0.0, 0.0, push))
        return [xdot[1], xdot[3], xdot[5]]

    z = fsolve(residual, [0.0, 1.0, 1.0], xtol=1e-13)
    assert np.max(np.abs(residual(z))) < 1e-11, residual(z)
    return z


@pytest.mark.parametrize("speed, yaw_rate, floor_friction, push", [
    (0.5, 3.0, 0.002, 0.0), (-0.4, -4.0, 0.003, 0.0), (0.3, 2.0, 0.0, -0.5), (0.6, 5.0, 0.001, 0.2)])
def test_steady_turn_leans_by_the_moment_balance(speed, yaw_rate, floor_friction, push):
    robot = {**NXTWAY, "floor_friction": floor_friction}
    lean, v_left, v_right = model_lean(robot, speed, yaw_rate, push)
    expected = predicted_lean(robot, speed, yaw_rate, push)
    assert lean == pytest.approx(expected, abs=1e-10)
    # The turn's moments matter at this tolerance: without them the lean would be elsewhere.
    assert abs(predicted_lean(robot, speed, 0.0, push) - expected) > 1e-4
    assert abs(v_right - v_left) > 1e-3 * abs(yaw_rate)      # a differential voltage turns it


# -- the two 3-D inertias ------------------------------------------------------------------------

def test_default_inertias_of_the_preset_from_its_documented_dimensions():
    # Yamamoto's NXTway-GS: body height 0.144 m, width 0.14 m, mass 0.6 kg; wheel Jw = Mw r^2/2.
    rule = parameters3d.default_inertias(NXTWAY)
    assert rule["body_roll_inertia"] == pytest.approx(0.6 * (0.144**2 + 0.14**2) / 12, rel=1e-12)
    assert rule["wheel_diametral_inertia"] == pytest.approx(0.03 * 0.04**2 / 4, rel=1e-12)
    full = parameters3d.with_defaults({**NXTWAY, "body_roll_inertia": 3e-3})
    assert full["body_roll_inertia"] == 3e-3 and full["wheel_diametral_inertia"] == rule[
        "wheel_diametral_inertia"]


def test_a_missing_planar_parameter_is_named():
    robot = dict(NXTWAY)
    del robot["body_mass"]
    with pytest.raises(ValueError, match=r"'body_mass' \(kg\) is missing"):
        parameters3d.with_defaults(robot)
