"""Independent checks of the physics: written by hand from mechanics, never from ``derive/``.

Two sources that share nothing with the derivation's code:

* a power balance: the robot's total energy, written from the bodies' velocities, changes along
  the compiled model (``Plant.rhs``) at the rate of the motors' shaft power minus the friction
  losses plus the work of the disturbance forces;
* Yamamoto's published NXTway-GS equations ("NXTway-GS Model-Based Design", 2008) and the gains
  of the published balancer (``nxtOSEK balancer_param.c``).

State ``[Xr, Xr_dot, theta_p, theta_p_dot, delta, delta_dot]``, input ``[V_L, V_R]`` (V),
disturbance ``[F_L, F_R, F_p]`` (N).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

import twip_codegen as twip
from twip_codegen.model.robot import Robot, validate_parameters

# Tolerances.  The balance is an identity of the model: only rounding separates the two sides.
POWER_RTOL = 1e-9          # of the sum of the magnitudes of the power terms
YAMAMOTO_RTOL = 1e-10      # entries of A and B against the published equations


def random_robot(rng: np.random.Generator, name: str = "random") -> Robot:
    """A physically consistent robot: inertias from masses and sizes, Km = Ke in SI units."""
    r = rng.uniform(0.02, 0.12)
    Mw = rng.uniform(0.02, 0.5)
    Mp = rng.uniform(0.3, 6.0)
    com = rng.uniform(0.03, 0.4)
    D = rng.uniform(0.08, 0.5)
    k = rng.uniform(0.05, 0.6)
    p = {
        "gravity": 9.81, "body_mass": Mp, "com_distance": com,
        "body_pitch_inertia": Mp * com**2 * rng.uniform(0.1, 0.5),
        "body_yaw_inertia": Mp * D**2 * rng.uniform(0.05, 0.2),
        "wheel_mass": Mw, "wheel_radius": r, "wheel_inertia": Mw * r**2 * rng.uniform(0.3, 1.0),
        "track_width": D, "torque_constant": k, "back_emf_constant": k,
        "armature_resistance": rng.uniform(0.5, 10.0), "gear_ratio": rng.uniform(1.5, 40.0),
        "rotor_inertia": rng.uniform(1e-7, 1e-4), "motor_friction": rng.uniform(1e-4, 1e-2),
        "floor_friction": rng.uniform(1e-4, 1e-2),
    }
    return Robot(name, validate_parameters(p, name), 12.0)


def robots():
    rng = np.random.default_rng(16)
    return [twip.load_robot("nxtway-gs")] + [random_robot(rng, f"random{i}") for i in range(6)]


# ---------------------------------------------------------------------------------------------
# The power balance
# ---------------------------------------------------------------------------------------------

def _values(robot):
    p = robot.parameters
    return {k: p[k] for k in p}


def paper_robot(robot):
    """The paper form's assumptions as a robot: direct drive, no rotor inertia, no friction."""
    p = dict(robot.parameters, gear_ratio=1.0, rotor_inertia=0.0, motor_friction=0.0, floor_friction=0.0)
    return Robot(robot.name + "-paper", p, robot.voltage_limit)


def energy(robot, x, linear=False):
    """Total energy, J, of a state (N, 6); complex-safe (for complex-step derivatives).

    Wheels (translation and rotation), rotors (``Jm`` spinning at ``n`` times the wheel's speed
    relative to the chassis), chassis (translation of its centre of mass, pitch and yaw rotation)
    and the chassis' potential energy.  ``linear``: the quadratic energy about upright (the
    energy whose rate the linear model conserves exactly).
    """
    p = _values(robot)
    Xr, Xd, th, thd, dl, dld = (x[:, k] for k in range(6))
    r, D, n = p["wheel_radius"], p["track_width"], p["gear_ratio"]
    Mp, lc, g = p["body_mass"], p["com_distance"], p["gravity"]
    E = 0
    for side in (-1, 1):                                   # left wheel at Xr - D delta / 2
        v = Xd + side * D / 2 * dld                        # wheel centre speed
        w = v / r                                          # wheel angular speed (rolling)
        E = E + 0.5 * p["wheel_mass"] * v**2 + 0.5 * p["wheel_inertia"] * w**2
        E = E + 0.5 * p["rotor_inertia"] * (n * (w - thd)) ** 2
    cos = 1 - th**2 / 2 if linear else np.cos(th)
    lever = 1 if linear else np.cos(th)
    # Centre of mass at (Xr + l sin th, l cos th): velocity (Xd + l cos th thd, -l sin th thd).
    v_com2 = Xd**2 + 2 * Xd * lc * lever * thd + lc**2 * thd**2
    E = E + 0.5 * Mp * v_com2 + 0.5 * p["body_pitch_inertia"] * thd**2
    E = E + 0.5 * p["body_yaw_inertia"] * dld**2
    return E + Mp * g * lc * cos


def energy_rate(robot, x, xdot, linear=False):
    """dE/dt = grad E . x_dot, the gradient by complex step (exact to rounding)."""
    h = 1e-30
    rate = np.zeros(len(x))
    for k in range(6):
        xc = x.astype(complex)
        xc[:, k] += 1j * h
        rate += energy(robot, xc, linear).imag / h * xdot[:, k]
    return rate


def power(robot, x, u, d, linear=False, emf="relative"):
    """The power into the robot, W, and the sum of the magnitudes of its terms (for a tolerance).

    Each motor: current ``I = (V - n Ke w_rel)/R`` from the back-EMF of the motor turning at
    ``n w_rel`` (``w_rel`` the wheel's speed relative to the chassis); its shaft power
    ``n Km I w_rel`` (which is the electrical power ``V I`` minus the copper loss ``I^2 R`` when
    ``Km = Ke``).  Losses ``fm w_rel^2`` (between chassis and wheel) and ``fw w^2`` (wheel and
    floor).  Disturbances: ``F_L``, ``F_R`` at the wheel centres, ``F_p`` at the chassis' centre
    of mass.
    """
    p = _values(robot)
    Xd, th, thd, dld = x[:, 1], x[:, 2], x[:, 3], x[:, 5]
    r, D, n = p["wheel_radius"], p["track_width"], p["gear_ratio"]
    Km, Ke, R = p["torque_constant"], p["back_emf_constant"], p["armature_resistance"]
    total, scale = 0, 0
    for i, side in enumerate((-1, 1)):
        v = Xd + side * D / 2 * dld
        w = v / r
        w_rel = w - thd
        current = (u[:, i] - n * Ke * (w_rel if emf == "relative" else w)) / R
        terms = [n * Km * current * w_rel, -p["motor_friction"] * w_rel**2,
                 -p["floor_friction"] * w**2, d[:, i] * v]
        total = total + sum(terms)
        scale = scale + sum(np.abs(t) for t in terms)
    lever = 1 if linear else np.cos(th)
    push = d[:, 2] * (Xd + p["com_distance"] * lever * thd)
    return total + push, scale + np.abs(push)


def random_points(rng, n, amplitude=1.0):
    x = rng.uniform(-1, 1, (n, 6)) * amplitude * np.array([1.0, 1.0, 1.2, 3.0, 1.0, 3.0])
    u = rng.uniform(-10, 10, (n, 2))
    d = rng.uniform(-3, 3, (n, 3))
    return x, u, d


def balance_residual(robot, model, x, u, d):
    linear = model != "physics"
    xdot = twip.Plant(robot, model).rhs(x, u, d)
    rate = energy_rate(robot, x, xdot, linear)
    supplied, scale = power(robot, x, u, d, linear)
    return np.abs(rate - supplied) / np.maximum(scale, 1e-12)


@pytest.mark.parametrize("robot", robots(), ids=lambda r: r.name)
def test_energy_changes_at_the_rate_of_motor_power_minus_losses_plus_disturbance_work(robot):
    rng = np.random.default_rng(1)
    x, u, d = random_points(rng, 200)
    worst = balance_residual(robot, "physics", x, u, d).max()
    assert worst < POWER_RTOL, f"power balance off by {worst:.3g} of the power terms"


@pytest.mark.parametrize("robot", robots(), ids=lambda r: r.name)
def test_linear_model_conserves_the_quadratic_energy(robot):
    # The linear model's x_dot = A x + B u + E d is the first-order part of the nonlinear one:
    # the quadratic energy about upright changes exactly at the power computed with the
    # kinematics at upright (cos theta_p = 1), to rounding.
    rng = np.random.default_rng(2)
    x, u, d = random_points(rng, 200)
    worst = balance_residual(robot, "physics-linear", x, u, d).max()
    assert worst < POWER_RTOL, f"quadratic power balance off by {worst:.3g}"


@pytest.mark.parametrize("robot", robots()[:3], ids=lambda r: r.name)
def test_paper_form_conserves_the_quadratic_energy_of_forward_and_pitch(robot):
    # The paper form at omega = 1 (both wheels at Xr): its assumptions are direct drive, back-EMF
    # on the wheel's absolute speed and no losses.  Its yaw has no kinematic link to the wheels
    # (eq. 11 alone), so the balance is of the forward/pitch motion: delta_dot = 0.
    rng = np.random.default_rng(4)
    x, u, d = random_points(rng, 200)
    x[:, 5] = 0
    xdot = twip.Plant(robot, "paper", omega=1.0).rhs(x, u, d)
    ideal = paper_robot(robot)
    rate = energy_rate(ideal, x, xdot, linear=True)
    supplied, scale = power(ideal, x, u, d, linear=True, emf="absolute")
    worst = (np.abs(rate - supplied) / scale).max()
    assert worst < POWER_RTOL, f"paper form's power balance off by {worst:.3g}"


def test_balance_check_sees_a_small_error():
    # The check is sensitive: a 1 % error in one acceleration is far outside the tolerance.
    robot = twip.load_robot("nxtway-gs")
    rng = np.random.default_rng(3)
    x, u, d = random_points(rng, 50)
    xdot = twip.Plant(robot, "physics").rhs(x, u, d)
    xdot[:, 3] *= 1.01
    supplied, scale = power(robot, x, u, d)
    assert (np.abs(energy_rate(robot, x, xdot) - supplied) / scale).max() > 1e3 * POWER_RTOL


# ---------------------------------------------------------------------------------------------
# Yamamoto's NXTway-GS equations
# ---------------------------------------------------------------------------------------------

def yamamoto_linear(robot):
    """A (6x6), B (6x2) in this project's state, from Yamamoto's E, F, G, H and yaw equation.

    Yamamoto: theta the mean wheel angle (from the vertical; the motor turns by theta - psi),
    psi the body pitch, phi the yaw (right wheel ahead positive), inputs [v_l, v_r]:
    ``E [th'', psi''] + F [th', psi'] + G [th, psi] = H [v_l, v_r]`` and
    ``I phi'' + J phi' = K (v_r - v_l)``.  Here ``Xr = R theta``, ``theta_p = psi``,
    ``delta = phi``.  ``beta`` with ``n^2`` (see below).
    """
    p = robot.parameters
    m, R, M, W = p["wheel_mass"], p["wheel_radius"], p["body_mass"], p["track_width"]
    L, Jpsi, Jphi, Jw = p["com_distance"], p["body_pitch_inertia"], p["body_yaw_inertia"], p["wheel_inertia"]
    n, Jm, Rm, Kt, Kb = (p[k] for k in ("gear_ratio", "rotor_inertia", "armature_resistance",
                                        "torque_constant", "back_emf_constant"))
    fm, fw, g = p["motor_friction"], p["floor_friction"], p["gravity"]
    alpha = n * Kt / Rm
    # Yamamoto prints beta = n Kt Kb / Rm + fm, with his n = 1.  For a geared motor the back-EMF
    # is Kb times the motor's speed, n times the wheel's relative speed, so the damping is
    # n^2 Kt Kb / Rm (as the rotor inertia is n^2 Jm): the two agree at n = 1 (the preset); the
    # random robots (n from 1.5 to 40) use the geared form.
    beta = n**2 * Kt * Kb / Rm + fm
    E = np.array([[(2 * m + M) * R**2 + 2 * Jw + 2 * n**2 * Jm, M * L * R - 2 * n**2 * Jm],
                  [M * L * R - 2 * n**2 * Jm, M * L**2 + Jpsi + 2 * n**2 * Jm]])
    F = np.array([[2 * (beta + fw), -2 * beta], [-2 * beta, 2 * beta]])
    G = np.array([[0, 0], [0, -M * g * L]])
    H = np.array([[alpha, alpha], [-alpha, -alpha]])
    Iy = m * W**2 / 2 + Jphi + W**2 / (2 * R**2) * (Jw + n**2 * Jm)
    Jy = W**2 / (2 * R**2) * (beta + fw)
    Ky = W / (2 * R) * alpha
    # [theta, psi] = S [Xr, theta_p]
    S = np.diag([1 / R, 1.0])
    Si, Ei = np.linalg.inv(S), np.linalg.inv(E)
    A, B = np.zeros((6, 6)), np.zeros((6, 2))
    A[0, 1] = A[2, 3] = A[4, 5] = 1
    acc_q = -Si @ Ei @ G @ S           # [Xr'', theta_p''] per [Xr, theta_p]
    acc_qd = -Si @ Ei @ F @ S          # per [Xr', theta_p']
    acc_u = Si @ Ei @ H
    for row, k in ((1, 0), (3, 1)):
        A[row, [0, 2]] = acc_q[k]
        A[row, [1, 3]] = acc_qd[k]
        B[row] = acc_u[k]
    A[5, 5] = -Jy / Iy
    B[5] = [-Ky / Iy, Ky / Iy]
    return A, B


@pytest.mark.parametrize("robot", robots(), ids=lambda r: r.name)
def test_physics_linear_model_equals_yamamotos_published_equations(robot):
    A, B = twip.Plant(robot, "physics-linear").linearize()
    A_y, B_y = yamamoto_linear(robot)
    np.testing.assert_allclose(A, A_y, rtol=YAMAMOTO_RTOL, atol=YAMAMOTO_RTOL * np.abs(A_y).max())
    np.testing.assert_allclose(B, B_y, rtol=YAMAMOTO_RTOL, atol=YAMAMOTO_RTOL * np.abs(B_y).max())


# The published balancer (nxtOSEK balancer_param.c, RCX motorcycle tire r = 0.04 m): continuous
# LQR on [theta, psi, theta_dot, psi_dot, integral of theta], Q = diag(1, 6e5, 1, 1, 4e2),
# R = 1e3 I.  K_F[2] (the wheel-speed gain) is printed after scaling by 0.9.
PUBLISHED_K_F = np.array([-0.870303, -31.9978, -1.1566, -2.78873])
PUBLISHED_K_I = -0.44721
VELOCITY_SCALE = 0.9
# Measured agreement with our linear model of the preset (which equals Yamamoto's equations to
# 1e-10, see above): K_I to 1e-5 (it is fixed by Q and R alone), the wheel-speed gain to 1 %
# after the 0.9 scaling, the other three to 7 % (1.042, 0.936, 0.991 of ours).  Yamamoto's E, F,
# G, H with the printed parameters give the same numbers as ours, so the difference is in the
# numbers the published design was run with, not in the equations.
BALANCER_RTOL = {"K_I": 1e-5, "theta_dot": 0.01, "others": 0.07}


def balancer_gains(robot):
    A, B = twip.Plant(robot, "physics-linear").linearize()
    r = robot.parameters["wheel_radius"]
    T = np.zeros((4, 6))                       # [theta, psi, theta', psi'] from our state
    T[0, 0], T[1, 2], T[2, 1], T[3, 3] = 1 / r, 1, 1 / r, 1
    A1, B1 = T @ A @ np.linalg.pinv(T), T @ B
    Abar = np.zeros((5, 5))
    Abar[:4, :4], Abar[4, 0] = A1, 1
    Bbar = np.vstack([B1, np.zeros((1, 2))])
    Q, R = np.diag([1, 6e5, 1, 1, 4e2]), 1e3 * np.eye(2)
    P = scipy.linalg.solve_continuous_are(Abar, Bbar, Q, R)
    K = np.linalg.solve(R, Bbar.T @ P)
    np.testing.assert_allclose(K[0], K[1], rtol=1e-9)   # both wheels get the same gains
    return K[0, :4], K[0, 4]


def test_published_balancer_gains_from_our_linear_model():
    K_F, K_I = balancer_gains(twip.load_robot("nxtway-gs"))
    K_F = K_F * np.array([1, 1, VELOCITY_SCALE, 1])
    np.testing.assert_allclose(K_I, PUBLISHED_K_I, rtol=BALANCER_RTOL["K_I"])
    np.testing.assert_allclose(K_F[2], PUBLISHED_K_F[2], rtol=BALANCER_RTOL["theta_dot"])
    np.testing.assert_allclose(K_F[[0, 1, 3]], PUBLISHED_K_F[[0, 1, 3]], rtol=BALANCER_RTOL["others"])
    # "scaled by 0.9" is the wheel-speed gain: unscaled it is 11 % off, beyond the tolerance.
    unscaled = K_F[2] / VELOCITY_SCALE
    assert abs(unscaled / PUBLISHED_K_F[2] - 1) > 0.1
