"""Model ``physics-3d``: the robot in three dimensions, from the Newton-Euler equations of its bodies.

The ``physics`` model (:mod:`derive.freebody`, :mod:`derive.eliminate`) writes the paper's planar
free-body diagrams, eqs. (1)-(11), and leaves out how yaw and pitch couple.  Here the chassis and
both wheels are rigid bodies in 3-D; the wheels roll without slipping (a nonholonomic constraint:
the axle's midpoint ``O`` moves only along the heading), and the drivetrain is that of ``physics``:
:func:`derive.freebody.drivetrain_torque` (back-EMF on the motor's speed relative to the chassis,
gear ratio ``n``, rotor inertia ``n^2 Jm`` and viscous ``fm`` between wheel and chassis) and ``fw``
between wheel and floor.

Frames and state
----------------
World ``N`` (``n3`` up); heading ``H`` (``h1`` forward, ``h2`` to the left along the axle,
``h3 = n3``), turned by ``delta`` about ``n3``; chassis ``B`` (``b2 = h2``, ``b3`` from the axle to
the centre of mass ``G``), pitched by ``theta_p`` about ``h2``: ``b3 = sin(theta_p) h1 +
cos(theta_p) h3``.  ``theta_p > 0`` leans forward, ``delta > 0`` turns counter-clockwise seen from
above.  The left wheel's centre is ``O + D/2 h2``, the right one's ``O - D/2 h2``; each wheel spins
relative to ``H`` at ``phi_dot = (Xr_dot -+ D delta_dot/2)/r`` (rolling: its contact point is at rest).
The state is the 6-vector of eq. (13), ``x = [Xr, Xr_dot, theta_p, theta_p_dot, delta, delta_dot]``,
with ``Xr`` now the distance ``O`` has travelled along its path; the position on the floor follows
from :func:`planar_velocity`, ``x_dot = Xr_dot cos(delta)``, ``y_dot = Xr_dot sin(delta)``.
Input ``u = [V_L, V_R]`` (V); disturbance ``d = [F_L, F_R, F_p]`` (N), along ``h1`` at the wheel
centres and at ``G``, as in ``physics``.

Equations used (components in ``H``; ``dL/dt`` is the rate of an angular momentum in ``N``)
---------------------------------------------------------------------------------------------
wheel ``i``  ``Mw a_i . h1 = H_Ti - H_i + F_i``                      (1), unchanged
             ``Jw phi_ddot_i = C_i - H_Ti r - fw phi_dot_i``         (3), unchanged (``dL/dt . h2``)
             ``Jwd delta_ddot = -Q_i``                                (new, ``dL/dt . h3``)
chassis      ``Mp a_G . h1 = H_L + H_R + F_p``                        (8)
             ``Mp a_G . h2 = Y``                                      (new: lateral axle force)
             ``Mp a_G . h3 = N - Mp g``                               (9)
             ``dL_G/dt . h2 = N l s - (H_L + H_R) l c - (C_L + C_R)`` (10) with 3-D ``L_G``
             ``dL_G/dt . h3 = (H_R - H_L) D/2 - Y l s + Q_L + Q_R``   (11) with 3-D ``L_G``

``H_i, Y_i, N_i`` are the axle force of wheel ``i`` on the chassis along ``h1, h2, h3``
(``Y, N`` their sums), ``Q_i`` the moment about ``h3`` that the axle bearing transmits (it turns
the wheel with the chassis), ``s, c = sin, cos(theta_p)``.  The moments about ``h1`` (roll) are
not used: the chassis cannot roll, and the roll balance only fixes how the normal forces and the
lateral friction split between the wheels.  For the same reason the wheels' and rotors'
gyroscopic moments (``L x omega``, along ``h1`` for a spin about ``h2`` turned about ``h3``) do
not enter the motion.

What is new relative to ``physics`` (see :func:`report_terms`)
----------------------------------------------------------------
- pitch: the centrifugal moment ``(Mp l^2 + Jpr - Jpd) sin cos delta_dot^2`` and, through the
  forward equation, ``Mp l sin delta_dot^2`` (``G`` ahead of the axle circles the turn's axis);
- yaw: the inertia ``Jpd cos^2 + (Jpr + Mp l^2) sin^2 + 2 Jwd + (wheels and rotors as in
  physics)`` depends on ``theta_p``; the pitch-yaw Coriolis term ``2 (Jpr + Mp l^2 - Jpd) sin cos
  theta_p_dot delta_dot`` and the forward-yaw term ``Mp l sin Xr_dot delta_dot`` (the lateral
  force that bends ``G``'s path, acting at ``l sin`` ahead of the axle).
- The mass matrix keeps the structure ``[[m11, m12, 0], [m12, m22, 0], [0, 0, m33(theta_p)]]``.

Anchors
-------
Kim, Kim and Kwak (the issue spells the third author "Kwon"; the paper's title page reads Yoon
Keun Kwak, KAIST), "Dynamic analysis of a nonholonomic two-wheeled inverted pendulum robot",
J. Intelligent and Robotic Systems 44 (2005) 25-46, doi:10.1007/s10846-005-9022-4: taken from it,
the modelling frame: a 3-DOF model of the robot under nonholonomic rolling constraints (forward
motion, pitch and yaw), with which the paper studies how turning affects the robot's stability,
the question the steady-turn test asks here.  Pathak, Franch and Agrawal, "Velocity and position
control of a wheeled inverted pendulum by partial feedback linearization", IEEE T-RO 21(3)
(2005): taken from it, the reduced state (forward speed, pitch, yaw and their rates, with the
planar position by quadrature, ``x_dot = v cos(delta)``, ``y_dot = v sin(delta)``) in which the
dynamics is written once the nonholonomic constraints are eliminated.  Neither paper's equations
were available here term by term: they are not transcribed, and the check of this derivation is
the independent one by Kane's method (:mod:`derive.kane3d`, ``tests/test_model3d.py``), not a
comparison with the papers.  The choices to check first when comparing with either paper: the
inputs are motor voltages through the ``physics``
drivetrain (back-EMF on the relative speed, rotor inertia ``n^2 Jm``, frictions ``fm``, ``fw``,
gearing) instead of ideal wheel torques; the wheels' diametral inertia ``Jwd`` and the
disturbance forces are kept; the chassis' principal axes are taken as ``b1, b2, b3`` (a chassis
symmetric about its mid-plane and with no product of inertia between ``b1`` and ``b3``); the
rotor is kept as in ``physics`` (inertia ``n^2 Jm`` on the motor's relative speed: its
transverse inertia, its share of the chassis' own rotation and its gyroscopic moment are left
out, the last of which would act in roll only).  Derived in this project's conventions and
symbols (eq. (13)'s state, ``theta_p > 0`` forward, ``delta > 0`` counter-clockwise).
"""

from __future__ import annotations

from functools import cached_property, lru_cache

import numpy as np
import sympy as sp

from . import freebody as fb
from . import rational
from .assumptions import MODELS
from .eliminate import DIST, StateSpace, U, X, nonlinear_state_space
from .parameters3d import Jpr, Jwd, with_defaults
from .symbols import PARAMETERS, t

__all__ = [
    "MODEL_NAME", "state_space_3d", "energy_expression", "planar_energy_expression", "energy", "planar_velocity",
    "numeric_rhs", "report_terms", "contact_expressions",
]

MODEL_NAME = "physics-3d"

_PHYSICS = MODELS["physics"]
_ACCEL = sp.symbols("Xddot_r thetaddot_p deltaddot", real=True)
_TIME_SYMBOLS = {}
for _q, _x, _xd, _xdd in zip((fb.Xr, fb.theta_p, fb.delta), X[0::2], X[1::2], _ACCEL):
    _TIME_SYMBOLS.update({sp.diff(_q, t, 2): _xdd, sp.diff(_q, t): _xd, _q: _x})
_SIDES = {"L": 1, "R": -1}      # +1: the wheel at O + D/2 h2 (left)


# ---------------------------------------------------------------------------------------------
# Kinematics, as functions of time, in components along the heading frame H = (h1, h2, h3).

def _transport(vector, heading_rate):
    """Rate in N of a vector given by its H components (H turns at ``heading_rate`` about h3)."""
    return sp.diff(vector, t) + sp.Matrix([0, 0, heading_rate]).cross(vector)


def _kinematics():
    """Positions, velocities and angular velocities of the bodies (H components)."""
    theta, delta = fb.theta_p, fb.delta
    yaw_rate = sp.diff(delta, t)
    s, c = sp.sin(theta), sp.cos(theta)
    b = {1: sp.Matrix([c, 0, -s]), 2: sp.Matrix([0, 1, 0]), 3: sp.Matrix([s, 0, c])}
    v_O = sp.Matrix([sp.diff(fb.Xr, t), 0, 0])               # rolling: no lateral velocity
    r_OG = fb.l * b[3]
    v_G = v_O + _transport(r_OG, yaw_rate)
    a_G = _transport(v_G, yaw_rate)
    wheels = {}
    for side, sign in _SIDES.items():
        r_OC = sign * fb.D / 2 * b[2]
        v_C = v_O + _transport(r_OC, yaw_rate)
        spin = v_C[0] / fb.r                                 # contact point at rest: v_C = r phi_dot
        wheels[side] = dict(v=v_C, a=_transport(v_C, yaw_rate), spin=spin,
                            angle=(fb.Xr - sign * fb.D * delta / 2) / fb.r)
    rotation = sp.Matrix.hstack(b[1], b[2], b[3])            # B components -> H components
    inertia_B = rotation * sp.diag(Jpr, fb.Jp, fb.Jpd) * rotation.T
    omega_B = sp.Matrix([0, sp.diff(theta, t), yaw_rate])
    return dict(yaw_rate=yaw_rate, v_G=v_G, a_G=a_G, wheels=wheels, inertia_B=inertia_B,
                omega_B=omega_B, r_OG=r_OG, s=s, c=c)


# Reaction unknowns.  The chassis feels +A_i (axle force of wheel i), +Q_i h3, -C_i h2.
H_L, H_R, H_TL, H_TR = fb.H_L, fb.H_R, fb.H_TL, fb.H_TR
Y_L, Y_total, N_L, N_total, Q_L, Q_R = sp.symbols("Y_L Y N_L N Q_L Q_R", real=True)
REACTIONS_3D = (H_TL, H_TR, H_L, H_R, Q_L, Q_R, Y_total, N_total)


def free_body_equations_3d() -> dict:
    """The Newton-Euler equations of the three bodies, reaction forces unknown.

    Returns
    -------
    dict
        ``{label: sympy.Eq}`` as functions of time: ``wheel L (1)``, ``wheel L (3)``,
        ``wheel L yaw``, the same for ``R``, ``chassis (8)``, ``chassis lateral``,
        ``chassis (9)``, ``chassis (10)``, ``chassis (11)`` (see the module docstring).
        The split of the lateral and vertical axle forces between the wheels (``Y_L``,
        ``N_L``) drops out; :func:`state_space_3d` checks that.
    """
    k = _kinematics()
    eqs = {}
    traction = {"L": H_TL, "R": H_TR}
    axle = {"L": sp.Matrix([H_L, Y_L, N_L]), "R": sp.Matrix([H_R, Y_total - Y_L, N_total - N_L])}
    bearing = {"L": Q_L, "R": Q_R}
    force = {"L": fb.F_L, "R": fb.F_R}
    voltage = {"L": fb.V_L, "R": fb.V_R}
    torque = {}
    for side, w in k["wheels"].items():
        torque[side] = fb.drivetrain_torque(_PHYSICS, voltage[side], w["angle"])
        L_w = sp.Matrix([0, fb.Jw * w["spin"], Jwd * k["yaw_rate"]])     # axisymmetric wheel
        dL_w = _transport(L_w, k["yaw_rate"])
        contact_arm = sp.Matrix([0, 0, -fb.r])
        contact_force = sp.Matrix([traction[side], sp.Symbol(f"S_{side}"), sp.Symbol(f"Nc_{side}")])
        moment = (sp.Matrix([0, torque[side] - fb.fw * w["spin"], -bearing[side]])
                  + contact_arm.cross(contact_force))
        eqs[f"wheel {side} (1)"] = fb.equation(fb.Mw * w["a"][0], traction[side] - axle[side][0] + force[side])
        eqs[f"wheel {side} (3)"] = fb.equation(dL_w[1], moment[1])
        eqs[f"wheel {side} yaw"] = fb.equation(dL_w[2], moment[2])
    total_axle = axle["L"] + axle["R"]
    a_G = k["a_G"]
    eqs["chassis (8)"] = fb.equation(fb.Mp * a_G[0], total_axle[0] + fb.F_p)
    eqs["chassis lateral"] = fb.equation(fb.Mp * a_G[1], total_axle[1])
    eqs["chassis (9)"] = fb.equation(fb.Mp * a_G[2], total_axle[2] - fb.Mp * fb.g)
    L_G = k["inertia_B"] * k["omega_B"]
    dL_G = _transport(L_G, k["yaw_rate"])
    moment_G = sp.Matrix([0, -(torque["L"] + torque["R"]), bearing["L"] + bearing["R"]])
    for side, sign in _SIDES.items():
        arm = sp.Matrix([0, sign * fb.D / 2, 0]) - k["r_OG"]          # from G to the wheel centre
        moment_G += arm.cross(axle[side])
    eqs["chassis (10)"] = fb.equation(dL_G[1], moment_G[1])
    eqs["chassis (11)"] = fb.equation(dL_G[2], moment_G[2])
    return eqs


def _solve_linear(expr, unknown):
    a, b = sp.linear_eq_to_matrix([sp.expand(expr)], [unknown])
    if a[0] == 0:
        raise RuntimeError(f"{unknown} does not appear in the equation meant to fix it: {expr}")
    return sp.cancel(b[0] / a[0])


def _pythagoras(expr):
    """``sin^2 + cos^2 = 1`` where it shortens ``expr`` (cheap, unlike ``trigsimp``)."""
    s, c = sp.sin(X[2]), sp.cos(X[2])
    other = sp.expand(sp.expand(expr).subs(s ** 2, 1 - c ** 2))
    return other if sp.count_ops(other) < sp.count_ops(expr) else expr


def _symbols(expr):
    """Time functions and their derivatives -> state symbols, by structure (``xreplace``: the same
    result as :func:`derive.eliminate._to_symbols`, without its slow ``subs``)."""
    return sp.expand(expr.xreplace(_TIME_SYMBOLS))


@lru_cache(maxsize=None)
def state_space_3d() -> StateSpace:
    """Eliminate the reactions from :func:`free_body_equations_3d`: ``M(theta_p) qddot = b``.

    The floor's traction ``H_Ti`` from each wheel's rotation (3), the axle force ``H_i`` from its
    translation (1), the bearing moment ``Q_i`` from its yaw, ``N`` from (9), ``Y`` from the
    chassis' lateral equation; pitch about the axle is (10) + l cos(theta_p) (8).  The remaining
    rows (8), (10) about the axle, (11) are linear in ``qddot = [Xr_ddot, theta_p_ddot,
    delta_ddot]``; the 2x2 forward/pitch block and the yaw row are solved separately.

    Returns
    -------
    derive.eliminate.StateSpace
        ``model = "physics-3d"``; ``rhs`` (6x1) in ``X``, ``U``, ``DIST`` and the parameters of
        :data:`derive.symbols.PARAMETERS` and :data:`derive.parameters3d.PARAMETERS_3D`.
    """
    eqs = {key: _symbols(eq.lhs - eq.rhs) for key, eq in free_body_equations_3d().items()}
    reactions = {}
    for side, H_T, H_i, Q in (("L", H_TL, H_L, Q_L), ("R", H_TR, H_R, Q_R)):
        reactions[H_T] = _solve_linear(eqs[f"wheel {side} (3)"], H_T)
        reactions[H_i] = _solve_linear(eqs[f"wheel {side} (1)"].subs(reactions), H_i)
        reactions[Q] = _solve_linear(eqs[f"wheel {side} yaw"], Q)
    reactions[N_total] = _solve_linear(eqs["chassis (9)"], N_total)
    reactions[Y_total] = _solve_linear(eqs["chassis lateral"], Y_total)
    pitch_about_axle = eqs["chassis (10)"] + fb.l * sp.cos(X[2]) * eqs["chassis (8)"]
    remaining = [sp.expand(e.xreplace(reactions)) for e in
                 (eqs["chassis (8)"], pitch_about_axle, eqs["chassis (11)"])]
    leftover = set().union(*(e.free_symbols for e in remaining)) & {Y_L, N_L}
    if leftover:
        raise RuntimeError(f"the split {leftover} of the axle forces did not drop out")
    mass, forcing = sp.linear_eq_to_matrix(remaining, list(_ACCEL))
    mass = mass.applyfunc(lambda e: sp.together(_pythagoras(e)))
    forcing = forcing.applyfunc(sp.expand)
    if mass[0, 2] != 0 or mass[1, 2] != 0 or mass[2, 0] != 0 or mass[2, 1] != 0:
        raise RuntimeError(f"physics-3d: the yaw row is coupled in the mass matrix: {mass}")
    det = sp.together(sp.expand(mass[0, 0] * mass[1, 1] - mass[0, 1] * mass[1, 0]))
    forward = (mass[1, 1] * forcing[0] - mass[0, 1] * forcing[1]) / det
    pitch = (mass[0, 0] * forcing[1] - mass[1, 0] * forcing[0]) / det
    yaw = forcing[2] / mass[2, 2]
    rhs = sp.Matrix([X[1], forward, X[3], pitch, X[5], yaw])
    return _StateSpace3D(MODEL_NAME, rhs, reactions=reactions, mass_matrix=mass, forcing=forcing)


class _StateSpace3D(StateSpace):
    """``f``, ``g``, ``h`` of ``physics-3d`` on first use, as derivatives of ``rhs`` (not cancelled:
    the solved fractions are large), since code generation needs only ``rhs``."""

    @cached_property
    def input_matrix(self) -> sp.Matrix:
        return self.rhs.jacobian(sp.Matrix(U))

    @cached_property
    def disturbance_matrix(self) -> sp.Matrix:
        return self.rhs.jacobian(sp.Matrix(DIST))


@lru_cache(maxsize=None)
def contact_expressions() -> dict:
    """The floor's forces on each wheel and the friction coefficient they need (issue 20, item 6).

    In the state symbols ``X``, the accelerations ``qddot = [Xr_ddot, theta_p_ddot, delta_ddot]``
    (:data:`_ACCEL`; the generated function takes them from the dynamics), ``U``, ``DIST`` and the
    parameters.  Each wheel's contact force is ``T_i h1 + S_i h2 + Nc_i h3`` (traction, lateral,
    normal), at ``O +- D/2 h2 - r h3``:

    - ``T_i = H_Ti``, the traction of the wheel's rotation (3) (:func:`state_space_3d`'s reaction);
    - the whole robot's vertical and lateral momentum: ``Nc_L + Nc_R = (Mp + 2 Mw) g + Mp a_G . h3``
      and ``S_L + S_R = Mp a_G . h2 + Mw (a_L + a_R) . h2`` (the disturbances act along ``h1``);
    - the whole robot's roll balance about ``O`` (``dH_O/dt + v_O x P = sum M_O``, ``. h1``):
      ``D/2 (Nc_L - Nc_R) + r (S_L + S_R) = dH_O/dt . h1`` (weights and disturbances have no moment
      about ``h1`` through ``O``, and ``(v_O x P) . h1 = 0``), with ``H_O`` the chassis'
      ``r_OG x Mp v_G + I_B omega_B`` and each wheel's ``r_OC x Mw v_C + L_w`` (the rotors'
      gyroscopic moment is left out, as in the motion);
    - the split of the lateral force between the wheels is not fixed by rigid bodies; the rule
      here: in proportion to the normal forces, ``S_i = S Nc_i / (Nc_L + Nc_R)``, so that both
      contacts use the same share of their normal force laterally;
    - the friction coefficient each contact needs: ``mu_i = sqrt(T_i^2 + S_i^2) / Nc_i``.

    Returns
    -------
    dict
        ``normal`` (2x1, ``[Nc_L, Nc_R]`` N), ``traction`` (2x1, N), ``lateral`` (``S``, N),
        ``friction`` (2x1, ``[mu_L, mu_R]``), ``accelerations`` (the three symbols).
    """
    k = _kinematics()
    wheels = k["wheels"]
    vertical = (fb.Mp + 2 * fb.Mw) * fb.g + fb.Mp * k["a_G"][2]
    lateral = fb.Mp * k["a_G"][1] + fb.Mw * (wheels["L"]["a"][1] + wheels["R"]["a"][1])
    H_O = k["r_OG"].cross(fb.Mp * k["v_G"]) + k["inertia_B"] * k["omega_B"]
    for side, sign in _SIDES.items():
        w = wheels[side]
        r_OC = sign * fb.D / 2 * sp.Matrix([0, 1, 0])
        H_O += r_OC.cross(fb.Mw * w["v"]) + sp.Matrix([0, fb.Jw * w["spin"], Jwd * k["yaw_rate"]])
    roll = _transport(H_O, k["yaw_rate"])[0]
    vertical, lateral, roll = (_symbols(e) for e in (vertical, lateral, roll))
    difference = 2 * (roll - fb.r * lateral) / fb.D
    normal = sp.Matrix([(vertical + difference) / 2, (vertical - difference) / 2])
    reactions = state_space_3d().reactions
    traction = sp.Matrix([reactions[H_TL], reactions[H_TR]])
    friction = sp.Matrix(2, 1, lambda i, _: sp.sqrt(traction[i] ** 2 + (lateral * normal[i] / vertical) ** 2)
                         / normal[i])
    return {"normal": normal, "traction": traction, "lateral": lateral, "friction": friction,
            "accelerations": _ACCEL}


@lru_cache(maxsize=None)
def energy_expression() -> sp.Expr:
    """Total mechanical energy (J) of the 3-D robot in the state symbols ``X``.

    Kinetic energy of the chassis (``G``'s translation and the rotation ``omega_B . I_B
    omega_B / 2`` with ``omega_B = theta_p_dot h2 + delta_dot h3``), of each wheel (its centre's
    translation, ``Jw phi_dot^2/2`` and ``Jwd delta_dot^2/2``) and of each rotor
    (``n^2 Jm (phi_dot - theta_p_dot)^2/2``), plus ``Mp g l cos(theta_p)``.  Conserved by the
    passive robot (``Km = Ke = fm = fw = 0``, no input, no disturbance).
    """
    k = _kinematics()
    kinetic = fb.Mp * k["v_G"].dot(k["v_G"]) / 2 + (k["omega_B"].T * k["inertia_B"] * k["omega_B"])[0] / 2
    for w in k["wheels"].values():
        relative = w["spin"] - sp.diff(fb.theta_p, t)
        kinetic += (fb.Mw * w["v"].dot(w["v"]) + fb.Jw * w["spin"] ** 2 + Jwd * k["yaw_rate"] ** 2
                    + fb.n ** 2 * fb.Jm * relative ** 2) / 2
    return _symbols(kinetic + fb.Mp * fb.g * fb.l * sp.cos(fb.theta_p))


@lru_cache(maxsize=None)
def planar_energy_expression() -> sp.Expr:
    """Total mechanical energy (J) of the planar ``physics`` model in the state symbols ``X``.

    ``physics`` has the forward/pitch dynamics of this model at zero yaw rate and a decoupled
    yaw with the constant inertia ``M_33`` of its mass matrix (:mod:`derive.eliminate`): its
    energy is :func:`energy_expression` at ``delta_dot = 0`` plus ``M_33 delta_dot^2 / 2``.
    Conserved by the passive robot of that model (``tests/test_independent_physics.py`` writes
    the same energy by hand).
    """
    yaw_inertia = nonlinear_state_space("physics").mass_matrix[2, 2]
    return sp.expand(energy_expression().subs(X[5], 0) + yaw_inertia * X[5] ** 2 / 2)


_ALL = tuple(p.symbol for p in PARAMETERS)
_KEYS = tuple(p.key for p in PARAMETERS)


def _vector(params: dict) -> list:
    full = with_defaults(params)
    return [full[key] for key in _KEYS]


@lru_cache(maxsize=None)
def _energy_function():
    return sp.lambdify([sp.Matrix(X), sp.Matrix(_ALL)], energy_expression(), "numpy")


def energy(x, params: dict):
    """Total energy of the 3-D robot, J.

    Parameters
    ----------
    x : array_like, shape (6,) or (6, N)
        ``[Xr, Xr_dot, theta_p, theta_p_dot, delta, delta_dot]`` (m, m/s, rad, rad/s, rad, rad/s).
    params : dict
        Robot parameters by key; missing 3-D inertias follow :func:`derive.parameters3d.default_inertias`.
    """
    x = np.asarray(x, dtype=float)
    return _energy_function()(x, _vector(params))


@lru_cache(maxsize=None)
def _rhs_function():
    return sp.lambdify([sp.Matrix(X), sp.Matrix(U), sp.Matrix(DIST), sp.Matrix(_ALL)],
                       state_space_3d().rhs, "numpy", cse=True)


def numeric_rhs(params: dict):
    """``f(t, x, u=(0, 0), d=(0, 0, 0)) -> x_dot`` (shape (6,)) for one robot, numpy floats.

    For ``scipy.integrate.solve_ivp``: ``solve_ivp(lambda t, x: f(t, x, u), ...)``.
    """
    p = _vector(params)
    function = _rhs_function()

    def f(time, x, u=(0.0, 0.0), d=(0.0, 0.0, 0.0)):
        return np.asarray(function(x, u, d, p), dtype=float).reshape(6)
    return f


def planar_velocity(x):
    """Velocity of the axle's midpoint on the floor, ``[x_dot, y_dot]`` in m/s (world frame).

    Parameters
    ----------
    x : array_like, shape (6,) or (6, N)
        The state; only ``Xr_dot`` (index 1) and ``delta`` (index 4) are used.
    """
    x = np.asarray(x, dtype=float)
    return np.array([x[1] * np.cos(x[4]), x[1] * np.sin(x[4])])


def report_terms() -> dict:
    """The terms of ``physics-3d`` that ``physics`` does not have, as SymPy expressions.

    The new forcing terms are the centrifugal and Coriolis ones that involve the yaw rate: the
    terms of each row of ``b`` (rows (8), (10) about the axle, (11)) that are quadratic in the
    velocities ``[Xr_dot, theta_p_dot, delta_dot]`` and contain ``delta_dot``.

    Returns
    -------
    dict
        ``mass_matrix`` (3x3), ``yaw_inertia`` (``M[2, 2]``, which depends on ``theta_p``), and
        ``forward_new``, ``pitch_new``, ``yaw_new`` (N, N m, N m).
    """
    ss = state_space_3d()
    velocities = (X[1], X[3], X[5])

    def new(row):
        terms = [term for term in sp.Add.make_args(sp.expand(row))
                 if term.has(X[5]) and sp.Poly(term, *velocities).total_degree() == 2]
        return rational.factor(sp.Add(*terms))

    return dict(mass_matrix=ss.mass_matrix, yaw_inertia=ss.mass_matrix[2, 2],
                forward_new=new(ss.forcing[0]), pitch_new=new(ss.forcing[1]),
                yaw_new=new(ss.forcing[2]))
