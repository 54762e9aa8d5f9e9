"""The paper's comparison: Table II and figures 3-8, for any robot, and the comparison around it.

Controllers: every registered comparison row (:func:`twip_codegen.control.comparison_rows`):
no control; sliding mode on the robust surface (``smc-robust``, ``ismc``, ``sta``, and its inner
linear law ``smc-linear``) and on the designed and the paper's printed surfaces (``smc-designed``,
``smc-paper``); the discrete LQR and LQI; each designed for the run's rate and voltage limit by its
stated rule (the report prints each one's numbers).  Plants: the nonlinear physics model and its
linearisation.  The default initial condition follows the paper: "for speed, the starting point
has been chosen at 0.1", i.e. ``Xr_dot(0) = 0.1 m/s``.

Here: writing the report's folder (:func:`write_report`, the public entry), the files it writes
(:func:`report_files`) and its memory (:func:`report_memory`).  Its parts: Table II's runs and
table (:mod:`~twip_codegen.studies.table_ii`), the controllers' tuning
(:mod:`~twip_codegen.studies.report_tuning`), the other tables
(:mod:`~twip_codegen.studies.report_tables`) and the figures
(:mod:`~twip_codegen.studies.report_figures`); what was imported from here is still importable from here.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..control import comparison_rows
from ..core import background
from ..core.defaults import DEFAULT_DT, DEFAULT_X0, MARGIN_SETTINGS, REPORT_T_END
from ..core.extras import require
from ..core.files import MANIFEST, atomic_folder
from ..core.jsonio import json_safe
from ..model.generated import generated_dir
from ..model.robot import Robot
from ..sim.driving import driving_figures, driving_files, driving_json, run_figure_eight, turn_rate_limit
from .comparison import BOX_SAMPLES, BOX_SPREAD, SCENARIO_SETTINGS, SCENARIOS
from .report_figures import (
    _animated,
    _comparison_figures,  # noqa: F401 -- kept importable from here
    _figures_and_animation,
    _shown,  # noqa: F401 -- kept importable from here
    _study_figures,
)
from .report_fronts import draw_fronts, fronts_md
from .report_tables import _box_table, _companion_table, _driving_md, _margins_table, _rates_table, _scenario_table
from .report_tuning import _tuning
from .table_ii import (
    MODELS,
    PAPER_TABLE_II,
    PAPER_TEXT,
    PAPER_TEXT_FIGURES,
    QUANTITIES,
    _settling_cell,  # noqa: F401 -- kept importable from here
    _table,
    controllers_for,  # noqa: F401 -- kept importable from here
    nonlinear_runs,
    run_comparison,
    table_text,  # noqa: F401 -- kept importable from here
)

__all__ = ["PAPER_TABLE_II", "run_comparison", "write_report", "report_files",
           "report_memory"]

SIGNALS = ("voltage", "sigma")


def report_files() -> list[str]:
    """The names ``write_report`` writes (a folder holding only these, its manifest
    :data:`~twip_codegen.core.files.MANIFEST` among them, is an earlier report)."""
    return ["report.md", "report.json", MANIFEST, *(f"{q}.png" for q, _, _ in QUANTITIES),
            *(f"{s}.png" for s in SIGNALS), "margins.png", "robustness.png", "fronts.png", "robot.gif",
            *driving_files()]


def report_memory(n_steps: int) -> float:
    """Peak memory of :func:`write_report` with ``n_steps`` control periods per run, bytes.

    Every run (2 plants x the controllers) keeps its trajectories, ``(n_steps + 1) x 10``
    doubles (x, u, sigma); the metrics and the figures make working copies of about as much
    again; the interpreter with numpy, matplotlib and python-control is about 150 MB.  Measured
    peaks with the 4 rows of that time: 1.43 GB at 1e6 steps (``--t-end 100 --dt 1e-4``,
    estimate 1.43 GB) and 12.7 GB at 1e7 steps (``--t-end 1000 --dt 1e-4``, issue 13; estimate
    12.95 GB); the estimate scales with the number of comparison rows.  At most three child
    processes run beside the rest at once (``write_report(parallel=True)``): the parameter box,
    whose study's memory (:func:`~twip_codegen.studies.robustness_setup.study_memory` at the box's size and
    the default rate) is added, the sensor level (batches of a few 6 s runs) and the drawing of
    Table II's figures, which reads the parent's trajectories (shared pages, not copied); the
    margins' and box's figures are drawn in a fourth after the box's has ended.  The children's
    own pages are :data:`CHILD_BYTES` twice.
    """
    from .robustness_setup import Study, study_memory
    return (2.0 * len(MODELS) * len(comparison_rows()) * (n_steps + 1) * 10 * 8 + 150e6
            + study_memory(Study(samples=BOX_SAMPLES)) + 2 * CHILD_BYTES)


# Private pages of a forked child (the pages it writes: matplotlib's drawing, the study's
# Python objects); the study's arrays are counted on their own.  A round figure: the private
# pages (Private_Clean + Private_Dirty of /proc/PID/smaps_rollup, largest seen, default report,
# two runs) were 86-99 MB for Table II's drawing, 32-46 MB for the box's child beyond its study's
# arrays and 15-61 MB for the sensor level's (about 200 MB for the three, which run at once),
# counted as two of these; the margins' and box's figures (a fourth, after the box's) 44 MB.
CHILD_BYTES = 100e6


def write_report(robot: Robot, out: Path, x0=DEFAULT_X0, t_end: float = REPORT_T_END, dt: float = DEFAULT_DT,
                 input_offset=None, surface: str = "robust", box_samples: int = BOX_SAMPLES,
                 model: str = "physics", schedule=None, progress=None, parallel: bool = True) -> dict:
    """Write ``report.md``, ``report.json`` and the PNG figures into ``out``; returns the JSON data.

    ``progress``: a :class:`~twip_codegen.core.progress.Progress` told each stage (default: silent).
    ``parallel``: run the parameter box and the sensor level in two child processes from the
    start, draw Table II's figures and the animation in a third once its runs are done and the
    margins' and the box's figures in a fourth once the box is back, while this process runs
    the scenarios, rates, margins, driving and tuning and draws the driving figures
    (:mod:`twip_codegen.core.background`, Linux; the same results); False: everything in this
    process, in order.

    Every number in ``report.md`` is one of ``report.json`` (a test checks it).  Everything is
    written into a temporary folder beside ``out`` first and moved into place at the end
    (:func:`~twip_codegen.core.files.atomic_folder`), so a failure or a signal leaves no half-written
    report.  ``out``'s parent folder must exist.  ``schedule`` (a
    :class:`~twip_codegen.sim.reference.Schedule`) replaces the driving scenario's figure-eight.
    """
    from ..core.progress import NULL
    from ..sim.metrics import CHATTER_CUTOFF
    from .comparison import run_box, run_margins, run_rates, run_scenarios, verdict
    from .fronts import fronts
    from .sensor_run import sensor_level_report  # the rows at the sensor level (issue 21)
    stage = (progress or NULL).stage
    if not (parallel and background.forking()):
        require("matplotlib.figure", "the report's figures")   # before the simulations, not after
    with atomic_folder(Path(out), command="report") as tmp:
        # Children beside this process (twip_codegen.core.background): the parameter box and the
        # sensor level need only the robot and start at once, Table II's figures and the
        # animation need only its runs, the figures of the margins and the box start when the
        # box is back (its child has ended); this process meanwhile runs the other scenarios and
        # draws the driving figures.
        jobs = []
        try:
            import scipy.linalg  # noqa: F401 -- every process designs with it: imported once, before the forks
            stage("the parameter box and the sensor level (in the background)")
            jobs.append(background.start(run_box, robot, surface, samples=box_samples, rate=1.0 / dt,
                                         enabled=parallel))
            jobs.append(background.start(sensor_level_report, robot, x0, t_end, surface, model,
                                         enabled=parallel))
            jobs.append(background.start(fronts, robot, x0, dt, enabled=parallel))
            boxing, sensing, fronting = jobs
            require("matplotlib.figure", "the report's figures")   # an error here ends the children
            stage("designing the controllers and the comparison (Table II)")
            comparison = run_comparison(robot, x0, t_end, dt, input_offset, surface, model)
            runs = nonlinear_runs(comparison)
            ctrls = {name: run["controller"] for name, run in runs.items()}
            stage("Table II's figures and the animation (in the background)")
            shown = _animated(runs)
            jobs.append(background.start(_figures_and_animation, comparison, tmp, robot, shown,
                                         enabled=parallel))
            drawing = jobs[-1]
            stage("input offsets and a push")
            scenarios = run_scenarios(robot, ctrls, dt)
            stage("control rates")
            rates = run_rates(robot, x0, surface)
            stage("disturbance margins")
            margins = run_margins(robot, ctrls, dt)
            stage("driving: the figure-eight and the turn-rate limit")
            drive = run_figure_eight(robot, ctrls, dt, schedule)
            limits = turn_rate_limit(robot, ctrls, dt)
            driving = driving_json(drive, limits)
            stage("the controllers' tuning and the robust design's certificate")
            tuning, tuning_lines = _tuning(comparison, robot)
            stage("waiting for the parameter box")
            extra = {"scenarios": scenarios, "box": boxing.result(), "rates": rates, "margins": margins}
            stage("the margins' and the box's figures (in the background) and the driving figures")
            jobs.append(background.start(_study_figures, comparison, extra, tmp, enabled=parallel))
            study_drawing = jobs[-1]
            driving_files_drawn = driving_figures(drive, tmp)
            stage("waiting for the sensor level")
            sensor_level, sensor_md = sensing.result()
            stage("waiting for the fronts")
            front_data = fronting.result()
            stage("waiting for the figures and the animation")
            comparison_files, animation_file = drawing.result()
            study_files = study_drawing.result()
        except BaseException:
            for job in jobs:
                job.cancel()           # nothing goes on writing into the folder being removed
            raise
        nominal = {name: run["metrics"] for name, run in runs.items()}
        extra.update(_front_part(robot, runs, front_data, sensor_level, dt))
        extra["verdict"] = verdict(nominal, extra["scenarios"], extra["box"], extra["rates"], extra["margins"],
                                   eligible=extra["eligible"], front=extra["front_verdict"])
        fronts_file = draw_fronts(front_data, extra["front_verdict"], tmp, robot.voltage_limit)
        comparison_files = comparison_files + study_files + [fronts_file]
        figures = comparison_files + driving_files_drawn + [animation_file]
        data = {"robot": robot.name, "model": model, "x0": [float(v) for v in x0], "t_end": t_end, "dt": dt,
                "voltage_limit": robot.voltage_limit, "band": 0.02, "tail_fraction_not_settled": 0.05,
                "settling_convention": "first time after which |y - y_final| stays within 2 % of "
                                       "max |y - y_final|, y_final = 0 (the equilibrium every "
                                       "controller regulates to); inf if the last 5 % of the record "
                                       "leaves the band",
                "paper_table_ii": PAPER_TABLE_II, "paper_text": PAPER_TEXT,
                "paper_text_figures": PAPER_TEXT_FIGURES, "tuning": tuning,
                "scenario_settings": SCENARIO_SETTINGS, "chatter_cutoff_hz": CHATTER_CUTOFF,
                "box_spread": BOX_SPREAD, "results": {}, "comparison": extra, "driving": driving,
                "sensor_level": sensor_level}
        for model, model_runs in comparison.items():
            data["results"][model] = {}
            for name, run in model_runs.items():
                ctrl = run["controller"]
                data["results"][model][name] = {
                    "metrics": run["metrics"],
                    "sliding_eigenvalues": list(getattr(ctrl, "eigenvalues", [])),
                    "stable_design": bool(getattr(ctrl, "stable", False))}
        errata = json.loads((generated_dir() / "errata.json").read_text())
        box = extra["box"]
        md = [f"# The paper's comparison on robot `{robot.name}`\n",
              f"Initial state x0 = {data['x0']} (the paper: 'for speed, the starting point has been "
              f"chosen at 0.1'), {t_end:g} s at a {dt:g} s control period, RK4, zero-order hold, "
              f"voltage limit {robot.voltage_limit:g} V. Settling time: {data['settling_convention']}. "
              f"Plants: {' and '.join(comparison)} (controllers designed on physics-linear); the "
              "scenarios, the parameter box and the rates below are on physics.\n",
              "## Table II\n", *_table(comparison), "",
              f"Paper's text besides Table II: {PAPER_TEXT}.\n",
              "Table II's companion (the same runs, nonlinear plant): how hard each controller works for its "
              "settling time. 'outside the layer': the fraction of samples with any |sigma_i| > phi.\n",
              *_companion_table(comparison, tuning), "",
              f"## Controllers and their tuning rules (one voltage budget, {robot.voltage_limit:g} V)\n",
              *tuning_lines, "",
              f"## Disturbance margins (nonlinear plant, {robot.voltage_limit:g} V, {1 / dt:g} Hz)\n",
              f"The largest disturbance each controller holds (stays up for {MARGIN_SETTINGS['t_end']:g} s), by "
              f"bisection to {MARGIN_SETTINGS['tolerance']:.0%} (bracket width over its upper end), "
              f"{MARGIN_SETTINGS['candidates']} runs per round from a geometric first bracket: a matched step "
              f"offset on both motors from {MARGIN_SETTINGS['start']:g} s; a 50 ms and a 100 ms offset pulse; a "
              f"{MARGIN_SETTINGS['push_duration']:g} s push on the chassis; the initial tilt and the initial "
              "speed from rest (the search: `pydoc twip_codegen.studies.margins`). Every run starts **from rest** "
              "(x = 0), where the planar model is symmetric, so forward and backward agree; from Table II's x0 "
              "(moving forward) a backward push or tilt can fail below the margin (`twip margins --x0 ...` measures "
              "from any state). Brackets in report.json.\n",
              *_margins_table(extra["margins"]), "",
              *fronts_md(front_data, extra["front_verdict"], extra["front_settings"],
                         sensor_level["sensors"]["name"]),
              "## Verdict (computed from this run)\n", *[f"- {line}" for line in extra["verdict"]], "",
              f"## Input offsets and a push (from rest, nonlinear plant, {SCENARIO_SETTINGS['t_end']:g} s)\n",
              "Scenarios: " + "; ".join(f"{k}: {v}" for k, v in SCENARIOS.items())
              + ". The matched offsets are added to both motor voltages after each controller and its "
              "saturation.\n",
              *_scenario_table(extra["scenarios"]), "",
              f"## Parameter box: {box['samples']} robots, each parameter within +-{box['spread']:.0%}, "
              f"seed {box['seed']}\n",
              f"Settled: stays up and position and angle settle within {box['settle_within']:g} s. "
              "Every controller is designed on the nominal robot. This box is the robust sliding mode's own "
              "design box, so the verdict's robustness family reads the fronts' wider test box instead.\n",
              *_box_table(box), "",
              "## Controller rate and sensor noise\n",
              f"From x0, {extra['rates']['t_end']:g} s; noise standard deviations "
              + "; ".join(f"{rate} Hz: " + ", ".join(f"{v:.3g}" for v in std)
                          for rate, std in extra["rates"]["noise_std"].items())
              + f" (SI units, state order: the quanta of sensors {extra['rates']['noise_sensors']} at each rate, "
              "`pydoc twip_codegen.studies.comparison.quanta_noise`); "
              f"cutoff {CHATTER_CUTOFF:g} Hz (a quarter of the rate when lower). Every controller is "
              "designed again for each rate (the robust surface, the discrete LQR and LQI). Noisy angle settling: "
              "the 2 % band, never narrower than the noise floor (the largest |theta_p| of the same noisy loop "
              "from rest after its first second).\n",
              *_rates_table(extra["rates"]), "",
              *_driving_md(driving, drive, limits, schedule is not None), "",
              *sensor_md, "",
              "## How this compares with the paper\n",
              "- The paper gives no robot parameters, so its numbers cannot be reproduced on its own robot; "
              "these are for the robot above.",
              "- The paper's 'uncontrolled' curves (speed oscillating forever, angle settling at once) "
              "describe a hanging pendulum, i.e. the printed A43 < 0 (see the errata).\n",
              "## Figures (nonlinear plant)\n", *[f"![{f}]({f})" for f in figures], "",
              "## Errata of the paper\n", "| where | class | printed | derived |", "|---|---|---|---|",
              *[f"| {r['where']} | {r['kind']} | `{r['printed'].replace('|', '/')}` | "
                f"`{r['derived'].replace('|', '/')}` |" for r in errata], ""]
        (tmp / "report.md").write_text("\n".join(md))
        (tmp / "report.json").write_text(json.dumps(json_safe(data), indent=2, allow_nan=False) + "\n")
    return data




def _front_part(robot: Robot, runs: dict, front_data: dict, sensor_level: dict, dt: float) -> dict:
    """report.json's fronts, their verdict and the gate of the rows (stable full-state closed loop
    by its eigenvalues and certified at the sensor level)."""
    from ..model.plant import Plant
    from .fronts import TEST_BOX_ROBOTS, closed_loop, horizon_for, settings
    from .fronts_verdict import front_verdict
    design = Plant(robot, "physics-linear")
    stability = {}
    for name, run in runs.items():
        if name == "uncontrolled":
            continue
        cl = closed_loop(design, run["controller"], dt)
        stability[name] = {**cl, "horizon_s": horizon_for(cl["slowest_pole"]) if cl["stable"] else None}
    certs = sensor_level.get("certificates", {})
    eligible = [n for n, c in stability.items() if c["stable"] and certs.get(n, {}).get("certified")]
    smc = runs.get("smc-robust")
    peak = None if smc is None or smc["metrics"]["fell"] else smc["metrics"]["max_voltage"]
    return {"fronts": front_data, "front_settings": settings(), "stability": stability, "eligible": eligible,
            "front_verdict": front_verdict(front_data, robot.voltage_limit, peak, TEST_BOX_ROBOTS)}
