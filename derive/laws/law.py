"""What a generated control law is: :class:`Law` and :class:`LawParameter` (see ``derive/laws/registry.py``).

Every law is evaluated once per control period ``dt`` on the measured state ``x`` (6) and its
internal state ``z`` (``state`` entries, updated inside the law):
``u, sigma, z_next = law(x, z, parameters, dt, u_ff, u_max)``.  ``u`` is the voltage *before* the
feed-forward ``u_ff`` (2, V; zero without a reference) and the symmetric saturation
``|u_i| <= u_max``, which the C wrapper adds and applies after a finiteness check.  A law with
``anti_windup`` reads ``u_ff`` and ``u_max`` to hold its integrators while the limit is active
(:func:`conditional_integration`); the others ignore them.  A stateful law
may give ``start(x, parameters)``, the internal state taken at the first call after a reset
(default zeros).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import sympy as sp

__all__ = ["Law", "LawParameter", "SURFACE_PARAMETERS", "conditional_integration"]


@dataclass(frozen=True)
class LawParameter:
    """One constant of a law: a ``rows x cols`` matrix (row-major in C), its unit and meaning."""

    name: str
    rows: int
    cols: int
    unit: str
    doc: str

    @property
    def size(self) -> int:
        return self.rows * self.cols


@dataclass(frozen=True)
class Law:
    """A control law: its C kind name, equations and constants, and its SymPy expressions."""

    name: str
    title: str
    equation: str
    parameters: tuple
    state: int
    state_doc: str
    law: Callable
    start: Callable | None = None
    anti_windup: bool = False

    def as_dict(self, kind: int) -> dict:
        return {"name": self.name, "kind": kind, "title": self.title, "equation": self.equation,
                "state": self.state, "state_doc": self.state_doc, "anti_windup": self.anti_windup,
                "parameters": [dict(name=p.name, rows=p.rows, cols=p.cols, unit=p.unit, doc=p.doc)
                               for p in self.parameters]}


SURFACE_PARAMETERS = (
    LawParameter("C", 2, 6, "sigma per state unit", "sliding surface, eq. (15)"),
    LawParameter("K", 2, 6, "V per state unit", "(CB)^-1 C A, eq. (19)"),
    LawParameter("M", 2, 2, "V/(sigma/s)", "(CB)^-1, eq. (19)"),
)


def _abs(expr):
    """``sympy.Abs(expr)``, with each ``Min``/``Max`` in ``expr`` a placeholder symbol while SymPy
    evaluates it: Abs's sign rules rebuild the whole expression, and rebuilding a ``Min``/``Max``
    compares its arguments (most of the time the super-twisting law took to derive).  Where the
    evaluation gives more than one ``Abs`` of the argument, the plain ``sympy.Abs(expr)``."""
    parts = sorted(expr.atoms(sp.Min, sp.Max), key=sp.default_sort_key)
    placeholders = {part: sp.Dummy(real=True) for part in parts}
    evaluated = sp.Abs(expr.xreplace(placeholders))
    if not parts or not isinstance(evaluated, sp.Abs):
        return evaluated if not parts else sp.Abs(expr)
    back = {s: part for part, s in placeholders.items()}
    return sp.Abs(evaluated.args[0].xreplace(back), evaluate=False)


def conditional_integration(u, u_ff, z, z_next, G, u_max):
    """Anti-windup by conditional integration (clamping): the integrators' step, or none.

    With the voltage the plant is asked for, ``v = u + u_ff`` (before the limit), and the first-order
    effect of the integrators' step on it, ``dv = G (z_next - z)``, the step is taken unless some
    channel ``i`` is beyond the limit and the step would push it further:
    ``|v_i| > u_max`` and ``v_i dv_i > 0``.  Then the whole state is held, ``z_next = z``: while a
    motor is at its limit the integrators do not wind up, and they still unwind (a step that brings
    a saturated channel back is taken).

    Parameters
    ----------
    u, u_ff : sympy.Matrix (2, 1)
        The law's voltage and the feed-forward, V.
    z, z_next : sympy.Matrix (n, 1)
        The state and its unconstrained update.
    G : sympy.Matrix (2, n)
        ``d u / d z``, V per state unit (the law's feed-through of its state).
    u_max : sympy.Symbol
        The voltage limit, V.

    Returns
    -------
    sympy.Matrix (n, 1)
        ``z_next`` or ``z``, as a ``Piecewise`` of the condition.
    """
    v, dv = u + u_ff, G * (z_next - z)
    winding = sp.Or(*[sp.And(_abs(v[i]) > u_max, v[i] * dv[i] > 0) for i in range(v.rows)])
    return sp.Matrix(z.rows, 1, lambda i, _: sp.Piecewise((z[i], winding), (z_next[i], True)))
