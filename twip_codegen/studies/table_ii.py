"""Table II of the paper's comparison: the paper's printed settling times and the text's other
figures, the runs behind the report's own Table II (every comparison row on the nonlinear plant
and its linearisation, :func:`run_comparison`) and the table itself, in Markdown for
``report.md`` (:func:`_table`) and as plain text for the terminal (:func:`table_text`).
"""

from __future__ import annotations

import math

import numpy as np

from ..core.defaults import DEFAULT_DT, DEFAULT_SURFACE, DEFAULT_X0, NEVER, REPORT_T_END
from ..core.errors import InputError
from ..model.plant import NONLINEAR, Plant
from ..model.robot import Robot
from ..sim.metrics import response_metrics
from ..sim.simulate import simulate

__all__ = ["PAPER_TABLE_II", "PAPER_TEXT", "PAPER_TEXT_FIGURES", "QUANTITIES", "MODELS", "controllers_for",
           "run_comparison", "nonlinear_runs", "table_text"]

# Table II as printed (settling times, s), and the text's other figures.
PAPER_TABLE_II = {"position": ("Infinite", 8.7), "speed": ("Infinite", 8.6), "angle": (0.0, 2.3)}
PAPER_TEXT = ("text: position peak 0.018 at 2 s, 'settled at 10.28 s'; angle 'settled ... at 2.7 s'")
PAPER_TEXT_FIGURES = {"position_peak": 0.018, "position_peak_time": 2.0, "position_settled": 10.28,
                      "angle_settled": 2.7}

QUANTITIES = (("position", 0, "Xr (m)"), ("speed", 1, "Xr_dot (m/s)"), ("angle", 2, "theta_p (rad)"))
MODELS = ("physics", "physics-linear")


def controllers_for(plant: Plant, surface: str = DEFAULT_SURFACE, dt: float = DEFAULT_DT) -> dict:
    """The controllers of the comparison (every registered row,
    :func:`twip_codegen.studies.comparison.controllers`), designed for the control period ``dt``."""
    from .comparison import controllers
    return controllers(plant, 1.0 / dt, surface)


def run_comparison(robot: Robot, x0=DEFAULT_X0, t_end: float = REPORT_T_END, dt: float = DEFAULT_DT,
                   input_offset=None, surface: str = "robust", model: str = "physics") -> dict:
    """Simulate every controller on both plants; returns results and metrics by plant and controller.

    ``input_offset``: volts added after each controller (see :func:`~twip_codegen.sim.simulate`).
    ``model``: the nonlinear plant, ``physics`` (the paper's comparison) or ``physics-3d``; the
    other plant is ``physics-linear``, on which the controllers are designed.  The nonlinear
    plant's runs come first (:func:`nonlinear_runs`).
    """
    if model not in NONLINEAR:
        raise InputError(f"model must be one of {', '.join(NONLINEAR)} for the comparison, got {model!r}")
    out = {}
    design = Plant(robot, "physics-linear")
    controllers = controllers_for(design, surface, dt)
    names = list(controllers)
    for plant_model in (model, *MODELS[1:]):
        plant = Plant(robot, plant_model)
        # One batch per plant, a controller per trajectory (a trajectory's result does not depend
        # on its batch: the same numbers as one simulate call per controller).
        batch = simulate(plant, [controllers[name] for name in names],
                         np.tile(np.asarray(x0, float), (len(names), 1)), t_end=t_end, dt=dt,
                         input_offset=input_offset)
        runs = {}
        for i, name in enumerate(names):
            res = _one_run(batch, i)
            runs[name] = {"result": res, "metrics": response_metrics(res), "controller": controllers[name]}
        out[plant_model] = runs
    return out


def _one_run(batch, i: int):
    """Trajectory ``i`` of a batch as a single run's Result (plain numbers, x of shape (n+1, 6))."""
    from ..sim.simulate import Result
    fell = bool(batch.fell[i])
    return Result(batch.t, batch.x[i], batch.u[i], batch.sigma[i], fell,
                  float(batch.fall_time[i]) if fell else None, int(batch.status[i]),
                  None if batch.reference is None else batch.reference[i],
                  fell and bool(batch.integration_unstable[i]), batch.substeps)


def nonlinear_runs(comparison: dict) -> dict:
    """The runs of :func:`run_comparison` on its nonlinear plant (the first)."""
    return next(iter(comparison.values()))


def _fmt(value) -> str:
    if value == "Infinite":                  # the paper's word for a settling time that never came
        return NEVER
    if isinstance(value, str):
        return value
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return NEVER
    return f"{value:.2f}"


def _settling_cell(metrics: dict, quantity: str) -> str:
    """One cell of Table II: "fell", "diverged" (numeric), or the settling time in s."""
    if metrics["fell"]:
        return "diverged" if metrics.get("outcome") == "diverged" else "fell"
    return _fmt(metrics[f"{quantity}_settling_time"])


def _table(comparison: dict) -> list[str]:
    names = list(nonlinear_runs(comparison))
    header = "| settling time (s), 2 % band | " + " | ".join(
        f"{n} ({'linear' if m == 'physics-linear' else 'nonlinear'})" for m in comparison for n in names)
    header += " | paper: uncontrolled | paper: SMC |"
    lines = [header, "|" + "---|" * (2 + len(names) * len(comparison) + 1)]
    for quantity, _, _ in QUANTITIES:
        cells = []
        for model in comparison:
            for n in names:
                cells.append(_settling_cell(comparison[model][n]["metrics"], quantity))
        paper = PAPER_TABLE_II[quantity]
        lines.append(f"| {quantity} | " + " | ".join(cells) + f" | {_fmt(paper[0])} | {_fmt(paper[1])} |")
    return lines


def table_text(data: dict) -> str:
    """Table II as plain text for the terminal."""
    lines = []
    for model, runs in data["results"].items():
        names = list(runs)
        lines.append(f"{'linear' if model == 'physics-linear' else 'nonlinear'} plant ({model}), settling time (s):")
        lines.append(f"  {'':10s}" + "".join(f"{n:>15s}" for n in names) + f"{'paper SMC':>12s}")
        for quantity, _, _ in QUANTITIES:
            cells = [_settling_cell(runs[n]["metrics"], quantity) for n in names]
            lines.append(f"  {quantity:10s}" + "".join(f"{c:>15s}" for c in cells)
                         + f"{_fmt(PAPER_TABLE_II[quantity][1]):>12s}")
    return "\n".join(lines)
