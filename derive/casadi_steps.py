"""CasADi forms shared by the planar and 3-D code generation (:mod:`derive.codegen`,
:mod:`derive.codegen3d`): a matrix flattened row by row, and one classical RK4 step."""

from __future__ import annotations

import casadi as ca

__all__ = ["row_major", "rk4"]


def row_major(m: ca.SX) -> ca.SX:
    """Flatten a CasADi matrix row by row (CasADi itself is column-major)."""
    return ca.reshape(m.T, m.numel(), 1)


def rk4(f, x0: ca.SX, dt: ca.SX) -> ca.SX:
    """One classical RK4 step of ``x' = f(x)`` from ``x0`` over ``dt``, the input held (zero-order
    hold): the state after the step."""
    k1 = f(x0)
    k2 = f(x0 + dt / 2 * k1)
    k3 = f(x0 + dt / 2 * k2)
    k4 = f(x0 + dt * k3)
    return x0 + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
