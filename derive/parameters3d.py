"""The two inertias of ``physics-3d`` beyond the planar ones, and their default rules.

They are the last two entries of :data:`derive.symbols.PARAMETERS` (so the generated C's parameter
vector holds them); a robot that lacks them gets them from :func:`default_inertias`.  Used by the
Newton-Euler model (:mod:`derive.model3d`) and by its independent check by Kane's method
(:mod:`derive.kane3d`), which thus share only the symbols.
"""

from __future__ import annotations

from functools import lru_cache

import sympy as sp

from .symbols import PARAMETERS, Parameter

__all__ = ["PARAMETERS_3D", "SYMBOLS_3D", "Jpr", "Jwd", "default_inertias", "with_defaults"]

# The two inertias the 3-D model needs beyond the planar ones: the last two entries of
# derive.symbols.PARAMETERS (the generated C's parameter vector), with their default rules.
PARAMETERS_3D: tuple[Parameter, ...] = tuple(p for p in PARAMETERS if p.default_rule is not None)
"""Chassis and wheel inertias of the 3-D model (units, ranges and default rules in derive.symbols).

``body_roll_inertia`` ``Jpr`` (kg m^2, > 0)
    About the axis ``b1`` through ``G`` (forward when upright).  ``body_pitch_inertia`` ``Jp`` is
    about ``b2`` and ``body_yaw_inertia`` ``Jpd`` about ``b3`` (vertical when upright), all
    through ``G``.  Default rule for robots that lack it (:func:`default_inertias`): the chassis
    is a uniform box of height ``2 l`` (``G`` at mid-height) and width the track ``D``,
    ``Jpr = Mp ((2 l)^2 + D^2)/12``.  NXTway-GS preset: height 0.144 m and width 0.14 m
    (Yamamoto 2008, the body dimensions behind the preset's ``Jpd``, see shared/paper/NOTES.md)
    give ``Jpr = 0.6 (0.144^2 + 0.14^2)/12 = 2.0168e-3`` kg m^2.
``wheel_diametral_inertia`` ``Jwd`` (kg m^2, > 0)
    Default rule: a thin disc or ring, ``Jwd = Jw/2`` (perpendicular-axis theorem).  NXTway-GS:
    ``Jw = Mw r^2/2 = 2.4e-5`` (Yamamoto 2008) gives ``Jwd = 1.2e-5`` kg m^2.
"""

SYMBOLS_3D = {p.key: p.symbol for p in PARAMETERS_3D}
Jpr = SYMBOLS_3D["body_roll_inertia"]
Jwd = SYMBOLS_3D["wheel_diametral_inertia"]


def default_inertias(params: dict) -> dict:
    """The default rule for the two 3-D inertias of a robot that lacks them.

    Parameters
    ----------
    params : dict
        Robot parameters by key (SI units, as in robot files); needs ``body_mass``,
        ``com_distance``, ``track_width`` and ``wheel_inertia``.

    Returns
    -------
    dict
        ``body_roll_inertia = Mp ((2 l)^2 + D^2)/12`` (box of height ``2 l``, width ``D``) and
        ``wheel_diametral_inertia = Jw/2`` (thin disc), kg m^2.
    """
    return {p.key: float(rule(*(params[key] for key in keys)))
            for p, (rule, keys) in zip(PARAMETERS_3D, _rules())}


@lru_cache(maxsize=None)
def _rules():
    """Each 3-D parameter's default rule as a plain function, and the keys it reads."""
    out = []
    for p in PARAMETERS_3D:
        symbols = sorted(p.default_rule.free_symbols, key=str)
        keys = [next(q.key for q in PARAMETERS if q.symbol == s) for s in symbols]
        out.append((sp.lambdify(symbols, p.default_rule, "math"), keys))
    return out


def with_defaults(params: dict) -> dict:
    """All parameters of the 3-D model by key: planar defaults, then the 3-D default rule.

    Raises
    ------
    ValueError
        Naming the key, when a required planar parameter is missing.
    """
    out = {}
    for p in PARAMETERS:
        if p.default_rule is not None:
            continue
        if p.key in params:
            out[p.key] = float(params[p.key])
        elif p.default is not None:
            out[p.key] = float(p.default)
        else:
            raise ValueError(f"robot parameter {p.key!r} ({p.unit}) is missing; it is required")
    rule = default_inertias(out)
    for p in PARAMETERS_3D:
        out[p.key] = float(params.get(p.key, rule[p.key]))
    return out
