"""Verdicts from the fronts (:mod:`.fronts`): Pareto dominance at equal peak voltage and at equal
effort, gated on each point's certificate, with an absolute tolerance per criterion, and the
criteria grouped into families that count once each.

Rules (every number from the run's fronts and rows):

- **Gate.**  Only a certified point (:mod:`.fronts`: stable at full state, the sensor-level
  loop's spectral radius < 1 over the whole timing envelope, no limit cycle at rest) enters a
  front's verdict; a row's own tuning wins a row criterion only when its full-state closed loop
  is stable (eigenvalues) and its law is certified at the sensor level (the report's real-loop
  certificate).  The others are drawn and listed, never winners.
- **A front at a common abscissa.**  :func:`pareto` keeps a front's certified points that no
  other certified point of it beats on both axes (abscissa ``max_voltage`` V or ``effort`` V^2 s,
  ordinate ``settling_time`` s); :func:`front_at` interpolates the ordinate linearly between them
  at a level; above the last point the law keeps its fastest point (a law that needs less voltage
  may still use it), below the first it does not reach the level (None).
- **Levels.**  Peak voltage: :data:`VOLTAGE_FRACTIONS` of the voltage limit and the robust
  SMC's own peak (its Table II run); effort: :data:`EFFORT_QUANTILES` of the certified points'
  efforts at or above the second smallest of the laws' least certified efforts (so that two laws
  at least reach every effort level; one law's many cheap points do not set them).  At each
  level the fastest law wins; laws within the tolerance of the fastest tie.
- **Dominance.**  Front A dominates front B at equal voltage (effort) when A is faster than B by
  more than the tolerance at every level both reach, and they share one at least.
- **Operating point.**  At each voltage level a law's operating point is its fastest certified
  point with at most that peak voltage (plus the voltage tolerance); the box, the push margin and
  the PWM rms are read there.
- **Tolerances** (:data:`TOLERANCES`, absolute): a difference under one is a tie, and said so.
- **No contest.**  A criterion with fewer than two contenders (gated points or rows with a finite
  value) has no winner: a law alone at a level (the only one certified there) is listed, not
  counted as a win.
- **Families** (:data:`FAMILIES`): the tally counts families of *front* criteria (each law over its
  tuning); a family is won by the laws that win the most of its criteria (ties share), so that one
  kind of criterion counts once.  The row criteria (Table II's settling, the scenarios, the row
  margins, the noise: each row at its one own tuning) are grouped the same way into
  :data:`ROW_FAMILIES`, reported as row-level (single tunings) and left out of the tally.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["TOLERANCES", "FAMILIES", "ROW_FAMILIES", "VOLTAGE_FRACTIONS", "EFFORT_QUANTILES", "winners", "contest",
           "pareto", "front_at", "operating_point", "dominance", "front_verdict", "family_tally"]

#: criterion -> (absolute tolerance, unit, more is better)
TOLERANCES = {
    "settling": (0.05, "s", False),
    "offset-step": (1e-3, "m", False),
    "offset-sine": (1e-4, "m", False),
    "push": (0.005, "rad", False),
    "noise": (0.005, "V", False),
    "step_offset_V": (0.05, "V", True),
    "pulse_50ms_V": (0.25, "V", True),
    "pulse_100ms_V": (0.25, "V", True),
    "push_N": (0.05, "N", True),
    "tilt0_rad": (0.01, "rad", True),
    "speed0_mps": (0.01, "m/s", True),
    "front_settling": (0.05, "s", False),
    "front_box_up": (None, "fraction", True),      # one robot of the test box: set by the run
    "front_push_margin_N": (0.1, "N", True),
    "front_pwm_rms": (0.5, "%", False),
    "voltage": (0.05, "V", False),
}
#: family -> the front criteria (by prefix) that belong to it: the tally counts these
FAMILIES = {
    "speed": ("front_settling@V",),
    "effort": ("front_settling@E",),
    "robustness/box": ("front_box_up@V",),
    "margins": ("front_push_margin_N@V",),
    "noise": ("front_pwm_rms@V",),
}
#: row-level family -> the row criteria (each row at its own single tuning): reported, not tallied
ROW_FAMILIES = {
    "speed (rows' own tunings)": ("settling",),
    "margins (rows' own tunings)": ("offset-step", "offset-sine", "push", "step_offset_V", "pulse_50ms_V",
                                    "pulse_100ms_V", "push_N", "tilt0_rad", "speed0_mps"),
    "noise (rows' own tunings)": ("noise",),
}
VOLTAGE_FRACTIONS = (0.25, 0.5, 0.75)
EFFORT_QUANTILES = (0.25, 0.5, 0.75)


def _finite(v) -> bool:
    """A number that is not None, NaN or infinite (report.json writes those as null)."""
    return v is not None and math.isfinite(v)


def winners(values: dict, more_is_better: bool, tolerance: float) -> list[str]:
    """The names whose value is within ``tolerance`` (absolute, strictly less) of the best; None
    and non-finite values never win."""
    ok = {n: v for n, v in values.items() if _finite(v)}
    if not ok:
        return []
    best = max(ok.values()) if more_is_better else min(ok.values())
    return [n for n, v in ok.items() if abs(v - best) < tolerance]


def contest(values: dict, more_is_better: bool, tolerance: float) -> tuple[list[str], list[str]]:
    """``(winners, alone)``: :func:`winners` when two names or more have a finite value; else no
    winner, and ``alone`` the one contender (a walkover is no win)."""
    ok = [n for n, v in values.items() if _finite(v)]
    if len(ok) < 2:
        return [], ok
    return winners(values, more_is_better, tolerance), []


def pareto(points: list[dict], x_key: str = "max_voltage", y_key: str = "settling_time",
           gate: str = "certified") -> list[dict]:
    """The points of one front passing ``gate`` (``certified``, or ``stable``: the full-state loop
    alone) that no other such point beats on both axes (less ``x_key``, less ``y_key``; a tie on
    both keeps the first), sorted by ``x_key``."""
    ok = [p for p in points if p.get(gate) and _finite(p[x_key]) and _finite(p[y_key])]
    ok.sort(key=lambda p: (p[x_key], p[y_key]))
    out, best = [], math.inf
    for p in ok:
        if p[y_key] < best:
            out.append(p)
            best = p[y_key]
    return out


def front_at(points: list[dict], level: float, x_key: str = "max_voltage", y_key: str = "settling_time",
             gate: str = "certified"):
    """The front's ``y_key`` at ``x_key = level`` (see the module): linear between its Pareto
    points, its fastest above the last one, None below the first (or with no point passing
    ``gate``)."""
    front = pareto(points, x_key, y_key, gate)
    if not front or level < front[0][x_key]:
        return None
    xs = np.array([p[x_key] for p in front])
    ys = np.array([p[y_key] for p in front])
    if level >= xs[-1]:
        return float(ys[-1])
    return float(np.interp(level, xs, ys))


def operating_point(points: list[dict], level: float, tolerance: float = TOLERANCES["voltage"][0]):
    """The fastest certified point with ``max_voltage <= level + tolerance`` (None: none)."""
    ok = [p for p in points if p.get("certified") and _finite(p["settling_time"]) and _finite(p["max_voltage"])
          and p["max_voltage"] <= level + tolerance]
    return min(ok, key=lambda p: (p["settling_time"], p["max_voltage"])) if ok else None


def dominance(at_levels: dict, tolerance: float) -> dict:
    """Row -> the rows it dominates, from ``at_levels`` (level -> {row: value or None}, less is
    better): faster by more than ``tolerance`` at every level both reach, one at least."""
    rows = sorted({r for v in at_levels.values() for r in v})
    out = {}
    for a in rows:
        beaten = []
        for b in rows:
            if a == b:
                continue
            shared = [(v[a], v[b]) for v in at_levels.values() if v.get(a) is not None and v.get(b) is not None]
            if shared and all(va < vb - tolerance for va, vb in shared):
                beaten.append(b)
        out[a] = beaten
    return out


def _levels(fronts: dict, voltage_limit: float, smc_peak: float | None) -> tuple[list, list]:
    volts = sorted({round(f * voltage_limit, 6) for f in VOLTAGE_FRACTIONS}
                   | ({round(smc_peak, 6)} if smc_peak is not None and math.isfinite(smc_peak) else set()))
    per_law = {r: [p["effort"] for p in pts if p.get("certified") and _finite(p["effort"])]
               for r, pts in fronts.items()}
    lows = sorted(min(v) for v in per_law.values() if v)
    floor = lows[1] if len(lows) > 1 else (lows[0] if lows else math.inf)   # two laws at least reach it
    efforts = [e for v in per_law.values() for e in v if e >= floor]
    effort_levels = sorted({float(np.quantile(efforts, q)) for q in EFFORT_QUANTILES}) if efforts else []
    return volts, effort_levels


def front_verdict(fronts: dict, voltage_limit: float, smc_peak: float | None = None, box_robots: int = 1) -> dict:
    """The fronts' verdict (see the module): levels, each front's value at each level, the
    winners and ties, the dominance, and the front criteria for :func:`family_tally`."""
    tol_t = TOLERANCES["front_settling"][0]
    volts, efforts = _levels(fronts, voltage_limit, smc_peak)
    at_v = {f"{v:g}": {r: front_at(pts, v) for r, pts in fronts.items()} for v in volts}
    at_e = {f"{e:.3g}": {r: front_at(pts, e, "effort") for r, pts in fronts.items()} for e in efforts}
    # the full-state fronts without the sensor-level gate (stable points): what the gains alone give
    full = {f"{v:g}": {r: front_at(pts, v, gate="stable") for r, pts in fronts.items()} for v in volts}
    criteria: dict[str, dict] = {}
    for level, values in at_v.items():
        criteria[f"front_settling@V{level}"] = values
    for level, values in at_e.items():
        criteria[f"front_settling@E{level}"] = values
    operating = {}
    for v in volts:
        ops = {r: operating_point(pts, v) for r, pts in fronts.items()}
        operating[f"{v:g}"] = {r: None if p is None else {"value": p["value"], "settling_time": p["settling_time"],
                                                          "max_voltage": p["max_voltage"]} for r, p in ops.items()}
        criteria[f"front_box_up@V{v:g}"] = {r: None if p is None else p["box_up"] for r, p in ops.items()}
        criteria[f"front_push_margin_N@V{v:g}"] = {r: None if p is None else p["push_margin_N"] for r, p in ops.items()}
        criteria[f"front_pwm_rms@V{v:g}"] = {r: None if p is None else p["pwm_rms"] for r, p in ops.items()}
    tolerances = {k: (v[0], v[1], v[2]) for k, v in TOLERANCES.items()}
    tolerances["front_box_up"] = (1.0 / max(1, box_robots), "fraction", True)
    won, alone = {}, {}
    for key, values in criteria.items():
        base = key.split("@")[0]
        tol, _, more = tolerances[base]
        won[key], lone = contest(values, more, tol)
        if lone:
            alone[key] = lone
    certified = {r: sum(1 for p in pts if p.get("certified")) for r, pts in fronts.items()}
    return {"voltage_levels": volts, "effort_levels": efforts, "at_voltage": at_v, "at_effort": at_e,
            "at_voltage_full_state": full,
            "winners": won, "no_contest": alone, "criteria": criteria, "operating_points": operating,
            "dominance_at_voltage": dominance(at_v, tol_t), "dominance_at_effort": dominance(at_e, tol_t),
            "certified_points": certified, "points": {r: len(p) for r, p in fronts.items()},
            "tolerances": {k: {"tolerance": v[0], "unit": v[1], "more_is_better": v[2]} for k, v in tolerances.items()}}


def _group(won: dict, groups: dict) -> tuple[dict, dict]:
    families, tally = {}, {}
    for family, members in groups.items():
        keys = [k for k in won if k in members or any(k.startswith(m) for m in members if m.endswith(("@V", "@E")))]
        counts: dict[str, int] = {}
        for k in keys:
            for r in won[k]:
                counts[r] = counts.get(r, 0) + 1
        top = max(counts.values(), default=0)
        best = [r for r, c in counts.items() if c == top] if top else []
        families[family] = {"criteria": keys, "winners": best, "counts": counts}
        for r in best:
            tally.setdefault(r, []).append(family)
    return families, tally


def family_tally(row_criteria: dict, eligible: set, front: dict | None) -> dict:
    """The families' winners and the tally.

    ``row_criteria``: criterion -> {row: value} (:func:`twip_codegen.studies.comparison.criteria`);
    only rows in ``eligible`` (stable and certified) may win them, and only against another
    eligible row (:func:`contest`).  ``front``: :func:`front_verdict` (its winners are already
    gated and contested).  Returns ``won`` (criterion -> winners, ties listed), ``no_contest``
    (criterion -> the lone contender), ``families`` (:data:`FAMILIES`, the front criteria: family
    -> {"criteria": [...], "winners": [...], "counts": {row: n}}), ``row_families``
    (:data:`ROW_FAMILIES`, the same for the rows' own tunings) and ``tally`` (row -> the front
    families it wins; the row families are not counted)."""
    won, alone = {}, {}
    for key, values in row_criteria.items():
        if key not in TOLERANCES:
            continue
        tol, _, more = TOLERANCES[key]
        won[key], lone = contest({r: v for r, v in values.items() if r in eligible}, more, tol)
        if lone:
            alone[key] = lone
    if front:
        won.update(front["winners"])
        alone.update(front.get("no_contest", {}))
    families, tally = _group(won, FAMILIES)
    row_families, _ = _group(won, ROW_FAMILIES)
    return {"won": won, "no_contest": alone, "families": families, "row_families": row_families, "tally": tally}
