"""Super-twisting (Levant's second-order sliding mode) on the paper's surface, as SymPy expressions,
discretised implicitly.

With ``sigma = C x`` (15), ``K = (CB)^-1 C A`` and ``M = (CB)^-1`` (19), the control
``u = -K x + M v`` gives ``sigma_dot = v + f`` on the design model, ``f`` the matched perturbation
in sigma units.  The super-twisting algorithm, channel by channel:

- ``v_i = -k1_i |sigma_i|^(1/2) sign(sigma_i) + w_i``
- ``w_i_dot = -k2_i sign(sigma_i)``

is continuous in ``u`` (the discontinuity is integrated) and reaches ``sigma = sigma_dot = 0`` in
finite time for ``|f_dot| <= L`` when, e.g., ``k1 = 1.5 sqrt(L)``, ``k2 = 1.1 L`` (Levant 1998;
Moreno and Osorio 2012 give the Lyapunov proof); the runtime chooses ``L`` from the design model.
A constant ``f`` is absorbed by ``w`` (``w -> -f``), so a constant matched disturbance leaves
``C x = 0`` and hence no steady-state error in ``Xr`` and ``delta``.

Sampled every ``h = dt``, the explicit (forward-Euler) algorithm reverses its voltage at every
sample near ``sigma = 0`` (``sign(sigma_k)`` switches each period: 498 reversals/s at 1 kHz on the
NXTway-GS without noise).  This law is the *implicit* discretisation (Brogliato, Polyakov and
Efimov, "The implicit discretization of the super-twisting sliding-mode control algorithm", IEEE
TAC 65(8), 2020): the switching terms are evaluated at the predicted ``s = sigma_{k+1}`` of the
nominal ``sigma_{k+1} = sigma_k + h v_k``::

    s = sigma_k + h (-k1 |s|^(1/2) sign(s) + w_{k+1}),   w_{k+1} = w_k - h k2 xi,   xi in Sgn(s)

(``Sgn`` the set-valued sign).  With ``a = sigma_k + h w_k`` it has one solution, in closed form:

- ``|a| <= h^2 k2``: ``s = 0``, ``xi = a / (h^2 k2)``;
- otherwise ``sign(s) = xi = sign(a)`` and ``r = |s|^(1/2)`` solves ``r^2 + h k1 r = |a| - h^2 k2``:
  ``r = 2 (|a| - h^2 k2) / (sqrt(h^2 k1^2 + 4 (|a| - h^2 k2)) + h k1)`` (no cancellation);

so ``xi = clip(a / (h^2 k2), -1, 1)``, ``w_{k+1} = w_k - h k2 xi`` and
``v_k = -k1 r sign(a) + w_{k+1}``.  Near the surface (``|a| <= h^2 k2``) this is ``v_k = -sigma_k/h``,
which puts ``sigma`` on zero in one period on the design model without a reversal; far from it, it
is the continuous algorithm.  ``w(0) = 0``.  Anti-windup: conditional integration
(:func:`derive.laws.law.conditional_integration`) with ``G = M``, the feed-through of ``w`` in ``u``.
"""

from __future__ import annotations

import sympy as sp

from .law import SURFACE_PARAMETERS, Law, LawParameter, conditional_integration

__all__ = ["implicit_step", "control_law", "LAW"]


def implicit_step(sigma, w, k1, k2, h):
    """One channel of the implicit super-twisting step: ``(v_k, w_{k+1})`` (see the module)."""
    a = sigma + h * w
    xi = sp.Min(sp.Max(a / (h**2 * k2), -1), 1)
    excess = sp.Max(sp.Abs(a) - h**2 * k2, 0)
    r = 2 * excess / (sp.sqrt(h**2 * k1**2 + 4 * excess) + h * k1)
    w_next = w - h * k2 * xi
    return -k1 * r * sp.sign(a) + w_next, w_next


def control_law(x, w, C, K, M, k1, k2, dt, u_ff, u_max):
    """``(u, sigma, w_next)`` before saturation; ``k1``, ``k2`` are 2x1."""
    sigma = C * x                                                            # (15)
    steps = [implicit_step(sigma[i], w[i], k1[i], k2[i], dt) for i in range(2)]
    v = sp.Matrix([s[0] for s in steps])
    w_next = sp.Matrix([s[1] for s in steps])
    u = -K * x + M * v
    return u, sigma, conditional_integration(u, u_ff, w, w_next, M, u_max)


LAW = Law(
    name="sta", title="super-twisting sliding mode, implicit discretisation",
    equation="sigma = C x, a = sigma + dt w, xi = clip(a/(dt^2 k2), -1, 1), w_next = w - dt k2 xi, "
             "v = -k1 r sign(a) + w_next with r^2 + dt k1 r = max(|a| - dt^2 k2, 0), u = -K x + M v; "
             "w held while a motor beyond u_max would be pushed further",
    parameters=SURFACE_PARAMETERS + (
        LawParameter("root_gain", 2, 1, "sigma^(1/2)/s", "k1 of each channel, > 0"),
        LawParameter("integral_gain", 2, 1, "sigma/s^2", "k2 of each channel, > 0")),
    state=2, state_doc="w: the integrated switching term, sigma/s",
    law=lambda x, w, p, dt, u_ff, u_max: control_law(x, w, p["C"], p["K"], p["M"], p["root_gain"],
                                                     p["integral_gain"], dt, u_ff, u_max),
    anti_windup=True)
