"""CasADi functions of the 3-D model ``physics-3d`` and of the robots' energy.

Appended by :func:`derive.codegen.build_functions` to the planar functions, in the same inputs
(``x`` (6), ``u`` (2), ``d`` (3), the parameter vector ``p`` of :data:`derive.symbols.PARAMETERS`,
whose last two entries only this model uses):

- ``dynamics_3d``: ``x_dot`` of ``physics-3d`` (:func:`derive.model3d.state_space_3d`);
- ``dynamics_jacobian_3d``: its ``df/dx`` (6x6), ``df/du`` (6x2) and ``df/dd`` (6x3), by
  CasADi's automatic differentiation of the translated expression (row-major);
- ``rk4_step_3d``: one RK4 step of it, input held;
- ``energy`` and ``energy_3d``: the total mechanical energy (J) of ``physics`` and of
  ``physics-3d`` (:func:`derive.model3d.energy_expression`,
  :func:`derive.model3d.planar_energy_expression`), conserved by a passive robot.
"""

from __future__ import annotations

import casadi as ca

from .model3d import contact_expressions, energy_expression, planar_energy_expression, state_space_3d

__all__ = ["functions_3d", "DOCS_3D"]

DOCS_3D = {
    "dynamics_3d": "physics-3d model: xdot = f(x, u, d) of the chassis and wheels in 3-D",
    "dynamics_jacobian_3d": "df/dx (6x6), df/du (6x2) and df/dd (6x3) of the physics-3d model",
    "rk4_step_3d": "one RK4 step of the physics-3d model, input held (zero-order hold)",
    "energy": "total mechanical energy [J] of the physics model (kinetic + Mp g l cos theta_p)",
    "energy_3d": "total mechanical energy [J] of the physics-3d model (kinetic + Mp g l cos theta_p)",
    "contact_3d": "physics-3d: each wheel's normal force [N] (left, right) and the friction coefficient "
                  "its contact needs (left, right), derive.model3d.contact_expressions",
}


def _row_major(m: ca.SX) -> ca.SX:
    return ca.reshape(m.T, m.numel(), 1)


def functions_3d(prefix: str, x: ca.SX, u: ca.SX, d: ca.SX, p: ca.SX, dt: ca.SX,
                 translate) -> list[tuple[ca.Function, str]]:
    """The functions of this module as ``(casadi.Function, doc)``, named ``prefix + name``.

    Parameters
    ----------
    prefix : str
    x, u, d, p, dt : casadi.SX
        The symbols of :func:`derive.codegen.build_functions` (shapes 6, 2, 3, n_p, 1).
    translate : callable
        SymPy matrix or expression -> CasADi SX column in those symbols (the shared translator,
        so that subexpressions common with the planar model translate once).
    """
    xdot = translate(state_space_3d().rhs)
    dynamics = ca.Function(prefix + "dynamics_3d", [x, u, d, p], [xdot],
                           ["x", "u", "d", "p"], ["xdot"])
    jacobian = ca.Function(prefix + "dynamics_jacobian_3d", [x, u, d, p],
                           [_row_major(ca.densify(ca.jacobian(xdot, v))) for v in (x, u, d)],
                           ["x", "u", "d", "p"], ["dfdx", "dfdu", "dfdd"])

    def f(z):
        return dynamics(z, u, d, p)

    k1 = f(x)
    k2 = f(x + dt / 2 * k1)
    k3 = f(x + dt / 2 * k2)
    k4 = f(x + dt * k3)
    rk4 = ca.Function(prefix + "rk4_step_3d", [x, u, d, p, dt],
                      [x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)],
                      ["x", "u", "d", "p", "dt"], ["x_next"])
    energy = ca.Function(prefix + "energy", [x, p], [translate(planar_energy_expression())],
                         ["x", "p"], ["energy"])
    energy_3d = ca.Function(prefix + "energy_3d", [x, p], [translate(energy_expression())],
                            ["x", "p"], ["energy"])
    contact = contact_expressions()
    rhs = state_space_3d().rhs
    accelerations = dict(zip(contact["accelerations"], (rhs[1], rhs[3], rhs[5])))
    contact_3d = ca.Function(prefix + "contact_3d", [x, u, d, p],
                             [translate(contact[key].xreplace(accelerations)) for key in ("normal", "friction")],
                             ["x", "u", "d", "p"], ["normal", "friction"])
    functions = (dynamics, jacobian, rk4, energy, energy_3d, contact_3d)
    return [(fn, DOCS_3D[fn.name()[len(prefix):]]) for fn in functions]
