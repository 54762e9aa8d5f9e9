"""Model ``physics-3d`` a second time: Kane's method (``sympy.physics.mechanics``).

Independent of :mod:`derive.model3d`: here ``sympy.physics.mechanics`` computes the kinematics
(frames turned by ``delta`` and ``theta_p``, points located from each other, velocities by
``v2pt_theory``), the rolling constraints come from the contact points' velocities, and the
equations from the partial velocities; no reaction force is ever written.

Coordinates ``q = [x, y, delta, theta_p, phi_L, phi_R]`` (the axle midpoint on the floor, the
heading, the pitch, the wheels' angles relative to the heading frame).  Speeds: ``v`` (forward,
``O``'s velocity along ``h1``), ``theta_p_dot``, ``delta_dot`` independent; the lateral speed of
``O`` and the wheels' spins dependent, through the three nonholonomic constraints that the
contact points have no velocity along ``h1`` (both wheels) or ``h2``.

Bodies: the chassis (mass ``Mp`` at ``G = O + l b3``, principal inertias ``Jpr, Jp, Jpd`` about
``b1, b2, b3``), two wheels (mass ``Mw``, ``Jw`` about the axle, ``Jwd`` about a diameter) and two
massless rotors spinning at the motor's relative speed ``phi_dot - theta_p_dot`` about the axle
with inertia ``n^2 Jm``, the rotor model of ``physics``.  Loads: gravity; the motor torque
``n Km/R (V - n Ke w_rel) - fm w_rel`` on the wheel and its reaction on the chassis; the floor
friction ``-fw phi_dot`` on each wheel; the disturbances ``F_L, F_R`` at the wheel centres and
``F_p`` at ``G``, along ``h1``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import sympy as sp
from sympy.physics import mechanics as me

from .eliminate import DIST, U, X
from .parameters3d import Jpr, Jwd
from .symbols import PARAMETER_SYMBOLS as P

__all__ = ["KaneModel", "kane_model"]


@dataclass(frozen=True)
class KaneModel:
    """Kane's equations of the 3-D robot, ``M qddot = b`` in the state symbols.

    Attributes
    ----------
    mass_matrix : sympy.Matrix, shape (3, 3)
        Rows and columns ``[v, theta_p_dot, delta_dot]`` (``v = Xr_dot``).
    forcing : sympy.Matrix, shape (3, 1)
    rhs : sympy.Matrix, shape (6, 1)
        ``x_dot`` in ``X``, ``U``, ``DIST`` and the parameters.
    kinetic_energy, potential_energy : sympy.Expr
        From ``sympy.physics.mechanics.kinetic_energy`` of the bodies and gravity, in ``X``, J.
    floor_velocity : sympy.Matrix, shape (2, 1)
        Velocity of the axle's midpoint along the world axes ``N.x, N.y``, m/s.
    """

    mass_matrix: sp.Matrix
    forcing: sp.Matrix
    rhs: sp.Matrix
    kinetic_energy: sp.Expr
    potential_energy: sp.Expr
    floor_velocity: sp.Matrix


@lru_cache(maxsize=None)
def kane_model() -> KaneModel:
    """Derive the 3-D model by Kane's method with nonholonomic rolling constraints."""
    g, Mp, Jp, Jpd, l = (P[k] for k in ("gravity", "body_mass", "body_pitch_inertia",
                                         "body_yaw_inertia", "com_distance"))
    Mw, Jw, r, D = (P[k] for k in ("wheel_mass", "wheel_inertia", "wheel_radius", "track_width"))
    Km, Ke, R, n, Jm, fm, fw = (P[k] for k in ("torque_constant", "back_emf_constant",
                                                "armature_resistance", "gear_ratio",
                                                "rotor_inertia", "motor_friction", "floor_friction"))
    x, y, delta, theta, phi_L, phi_R = me.dynamicsymbols("x y delta theta phi_L phi_R")
    v, lateral, yaw_rate, pitch_rate, spin_L, spin_R = me.dynamicsymbols(
        "v lateral yaw_rate pitch_rate spin_L spin_R")
    V_L, V_R = U
    F_L, F_R, F_p = DIST

    N = me.ReferenceFrame("N")
    H = N.orientnew("H", "Axis", (delta, N.z))
    H.set_ang_vel(N, yaw_rate * N.z)
    B = H.orientnew("B", "Axis", (theta, H.y))
    B.set_ang_vel(H, pitch_rate * H.y)
    wheel_frames, rotor_frames, centres, contacts = {}, {}, {}, {}
    for side, phi, spin in (("L", phi_L, spin_L), ("R", phi_R, spin_R)):
        W = H.orientnew(f"W_{side}", "Axis", (phi, H.y))
        W.set_ang_vel(H, spin * H.y)
        Rot = H.orientnew(f"Rotor_{side}", "Axis", (phi - theta, H.y))
        Rot.set_ang_vel(H, (spin - pitch_rate) * H.y)
        wheel_frames[side], rotor_frames[side] = W, Rot

    O = me.Point("O")
    O.set_vel(N, v * H.x + lateral * H.y)
    G = O.locatenew("G", l * B.z)
    G.v2pt_theory(O, N, B)
    for side, sign in (("L", 1), ("R", -1)):
        C = O.locatenew(f"C_{side}", sign * D / 2 * H.y)
        C.v2pt_theory(O, N, H)
        contact = C.locatenew(f"P_{side}", -r * N.z)
        contact.v2pt_theory(C, N, wheel_frames[side])
        centres[side], contacts[side] = C, contact

    constraints = [contacts["L"].vel(N).dot(H.x), contacts["R"].vel(N).dot(H.x),
                   contacts["L"].vel(N).dot(H.y)]
    kinematics = [x.diff() - (v * sp.cos(delta) - lateral * sp.sin(delta)),
                  y.diff() - (v * sp.sin(delta) + lateral * sp.cos(delta)),
                  delta.diff() - yaw_rate, theta.diff() - pitch_rate,
                  phi_L.diff() - spin_L, phi_R.diff() - spin_R]

    chassis = me.RigidBody("chassis", G, B, Mp, (me.inertia(B, Jpr, Jp, Jpd), G))
    bodies = [chassis]
    loads = [(G, -Mp * g * N.z + F_p * H.x)]
    chassis_torque = 0 * H.y
    for side, voltage, spin, force in (("L", V_L, spin_L, F_L), ("R", V_R, spin_R, F_R)):
        W, C = wheel_frames[side], centres[side]
        bodies.append(me.RigidBody(f"wheel_{side}", C, W, Mw, (me.inertia(W, Jwd, Jw, Jwd), C)))
        Rot = rotor_frames[side]
        bodies.append(me.RigidBody(f"rotor_{side}", C, Rot, 0,
                                   (n**2 * Jm * me.outer(Rot.y, Rot.y), C)))
        relative = spin - pitch_rate
        motor = n * Km / R * (voltage - n * Ke * relative) - fm * relative
        loads.append((W, (motor - fw * spin) * H.y))
        loads.append((C, -Mw * g * N.z + force * H.x))
        chassis_torque -= motor * H.y
    loads.append((B, chassis_torque))

    kane = me.KanesMethod(N, q_ind=[x, y, delta, theta, phi_L, phi_R],
                          u_ind=[v, pitch_rate, yaw_rate], u_dependent=[lateral, spin_L, spin_R],
                          kd_eqs=kinematics, velocity_constraints=constraints)
    fr, frstar = kane.kanes_equations(bodies, loads)

    time = me.dynamicsymbols._t
    dependent = {s: sp.trigsimp(e) for s, e in
                 sp.solve(constraints, [lateral, spin_L, spin_R], dict=True)[0].items()}
    rates = [v.diff(time), pitch_rate.diff(time), yaw_rate.diff(time)]
    dependent_rates = {s.diff(time): e.diff(time) for s, e in dependent.items()}
    to_state = {v: X[1], theta: X[2], pitch_rate: X[3], delta: X[4], yaw_rate: X[5]}

    accelerations = sp.symbols("a_v a_pitch a_yaw")

    def state(expr):
        expr = expr.subs(dependent_rates).subs(dict(zip(rates, accelerations)))
        expr = expr.subs({theta.diff(time): pitch_rate, delta.diff(time): yaw_rate})
        return expr.subs(dependent).subs(to_state)

    equations = (fr + frstar).applyfunc(state)
    mass, forcing = sp.linear_eq_to_matrix(list(equations), list(accelerations))
    angles = (X[4], phi_L, phi_R)
    mass = mass.applyfunc(lambda e: sp.factor(sp.trigsimp(_pythagoras(e, angles))))
    forcing = forcing.applyfunc(lambda e: _pythagoras(e, angles))
    solved = mass.LUsolve(forcing)
    rhs = sp.Matrix([X[1], solved[0], X[3], solved[1], X[5], solved[2]])
    kinetic = _pythagoras(state(me.kinetic_energy(N, *bodies)), angles)
    potential = state(Mp * g * G.pos_from(O).dot(N.z))
    floor = sp.Matrix([state(O.vel(N).dot(N.x)), state(O.vel(N).dot(N.y))])
    return KaneModel(mass, forcing, rhs, kinetic, potential, floor)


def _pythagoras(expr, angles):
    """Remove ``sin(a)^2 + cos(a)^2`` for the angles that cannot matter (heading, wheel angles).

    The heading enters through the kinematic equations of ``x, y`` and the wheel angles through
    the wheels' inertia in their own frames; the physics depends on neither, which is checked:
    an angle left over after the identity is an error.
    """
    numerator, denominator = sp.fraction(sp.together(expr))
    parts = []
    for part in (numerator, denominator):
        part = sp.expand(part)
        for angle in angles:
            part = sp.expand(part.subs(sp.sin(angle) ** 2, 1 - sp.cos(angle) ** 2))
        parts.append(part)
    out = sp.cancel(parts[0] / parts[1])
    if out.has(*angles):
        raise RuntimeError(f"Kane's equations depend on {[a for a in angles if out.has(a)]}")
    return out
