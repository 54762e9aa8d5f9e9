"""Robustness study: sliding mode (designed surface, printed surface, and the robust design for the
study's box), LQR and no control under disturbances, parameter error, a voltage limit, a
sampling rate and sensor noise.

Every sample ``i`` draws its parameter factors and its sensor noise from
``numpy.random.default_rng([seed, i])`` (its 3-D inertias from ``[seed, i, 3]``; at the sensor
level its sensors' errors from ``[seed, i, 7]`` and the gyro's and accelerometer's noise from
``[seed, i, 11]``) and is integrated at its own RK4 substeps, so a study is reproducible from its
seed and identical, bit for bit, however its samples are split into batches or spread over Dask
workers.
Controllers are designed on the nominal robot; each sample's plant is the sampled robot.

Here: the controllers' design (:func:`_laws`), the batches of samples and their metrics
(:func:`run_batch`) and the study (:func:`run_study`).  The :class:`Study`, its distributions and
disturbances are :mod:`~twip_codegen.studies.robustness_setup`'s, the summary, its table and
figures :mod:`~twip_codegen.studies.robustness_summary`'s and the Dask branch
:mod:`~twip_codegen.studies.dask_runner`'s; their public names are importable from here too.
"""

from __future__ import annotations

import math

import numpy as np

from ..control import ControlLaw, DesignOptions, build_row
from ..control.smc import load_surface
from ..core import checks
from ..core.errors import InputError
from ..model.plant import Plant
from ..model.robot import Robot, inertias_consistent, rule_keys, validate_parameters
from ..model.stability import outcome
from ..sim.metrics import study_metrics_batch
from ..sim.simulate import integration_substeps, simulate
from .dask_runner import SCHEDULER_TIMEOUT, max_workers, run_on_dask
from .robustness_setup import (
    BATCH_SIZE,
    CONTROLLERS,
    FIXED,  # noqa: F401 -- kept importable from here
    MAX_REDRAWS,
    Study,
    _disturbance,
    _factors,
    _input_offset,
    _study_dict,
    controller_rows,
    disturbance_forces,  # noqa: F401 -- kept importable from here
    load_distributions,
    study_memory,
)
from .robustness_summary import ROBUSTNESS_FILES, histograms, summarize, summary_table  # noqa: F401 -- kept importable here

__all__ = ["Study", "run_study", "summarize", "CONTROLLERS", "load_distributions", "controller_rows",
           "study_memory", "ROBUSTNESS_FILES", "SCHEDULER_TIMEOUT"]


def _laws(robot: Robot, study: Study) -> tuple[dict[str, ControlLaw], dict]:
    """Every comparison row designed on the nominal robot for this study's rate and voltage limit;
    the robust surface (rows smc-robust, ismc, sta, smc-linear) over this study's own box and x0,
    or, for row smc-robust only, the surface file ``study.surface``."""
    design = Plant(robot, "physics-linear")
    options = DesignOptions(u_max=study.voltage_limit, dt=1.0 / study.rate,
                            reaching_gain=study.smc_reaching_gain, boundary_layer=study.smc_boundary_layer,
                            spread=study.spread, distributions=study.distributions or None,
                            x0=tuple(study.x0))
    laws, designs = {}, {}
    for row in controller_rows():
        if row == "smc-robust" and study.surface != "robust":
            ctrl = load_surface(study.surface, design, rate=study.rate, u_max=study.voltage_limit)
        else:
            ctrl = build_row(row, design, options)
        name = ctrl.name if row == "smc-robust" else row
        laws[name] = ctrl.law()
        if study.sensors:       # keep a controller's own sensor-level algorithm (nxtosek)
            from ..sim.sensors import SensorLaw
            laws[name] = SensorLaw(ctrl.law(), getattr(ctrl, "balance", None))
        if row == "smc-robust":
            designs[name] = ctrl.summary()
    return laws, designs


def run_batch(robot: Robot, study: Study, laws: dict, indices: list[int]) -> list[dict]:
    """Simulate samples ``indices`` under every controller; one outcome dict per sample."""
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(max_workers=1) as pool:
        outcomes, pending = _start_batch(robot, study, laws, indices, pool)
        if pending is not None:
            pending.result()
    return outcomes


class _Buffers:
    """Result arrays ``(x, u, sigma)`` reused by the simulations of a study run in-process, two
    sets per batch size (the one whose metrics may still be computing, and the next): the compiled
    loop writes every element (NaN after a fall), so a reused set gives a fresh set's numbers bit
    for bit (``tests/test_robustness.py``) without fresh pages to fault in and zero (51 MB a
    controller for a batch of 64 samples of 10 s at 1 kHz).  A new batch size drops the sets of
    the previous one, so at most two results are held, as :func:`study_memory` counts."""

    def __init__(self):
        self.sets: dict[tuple[int, int], list[tuple]] = {}

    def take(self, n: int, rows: int, pending=None) -> tuple:
        """A set for ``n`` trajectories of ``rows`` samples that ``pending`` (the future of the
        metrics not yet waited for, with its ``buffers``) does not read."""
        key = (n, rows)
        if key not in self.sets:
            self.sets = {key: []}
        busy = getattr(pending, "buffers", None) if pending is not None and not pending.done() else None
        free = [b for b in self.sets[key] if b is not busy]
        if free:
            return free[0]
        fresh = (np.empty((n, rows, 6)), np.empty((n, rows, 2)), np.empty((n, rows, 2)))
        self.sets[key].append(fresh)
        return fresh


def _start_batch(robot: Robot, study: Study, laws: dict, indices: list[int], pool, pending=None,
                 buffers: _Buffers | None = None):
    """:func:`run_batch` with the metrics in ``pool`` (one thread), which may still be computing
    the last controller's when this returns: ``(outcomes, future)``, the outcome dicts complete
    once ``future`` (None: nothing pending) is done.  ``pending``: the previous batch's future,
    waited for before this batch's first metrics are submitted (so that at most one simulation
    result waits for its metrics, while the next one is computed), and its metrics overlap this
    batch's sampling and first simulation.  ``buffers``: the study's :class:`_Buffers` (None: fresh
    arrays for each simulation)."""
    keys = list(robot.parameters)
    dt = 1.0 / study.rate
    n_steps = int(round(study.t_end / dt))
    t = np.arange(n_steps + 1) * dt
    plants, noise, factors = [], [], []
    three_d = [k for k in keys if k in rule_keys()]
    planar = [k for k in keys if k not in three_d]
    keys = planar + three_d
    consistent = inertias_consistent(robot.parameters)
    for i in indices:
        rng = np.random.default_rng([study.seed, i])
        f_planar, rng3 = _factors(study, planar, rng), np.random.default_rng([study.seed, i, 3])
        # On the 3-D plant, the 3-D inertias are drawn again (from the sample's own stream) until
        # the sample is a rigid body (the triangle inequality of its moments), if the nominal robot
        # is one.  The planar models never read them: their draw is kept as it comes (a planar key
        # such as wheel_inertia near its box's edge can leave no consistent 3-D draw at all).
        for _ in range(MAX_REDRAWS):
            f = np.concatenate([f_planar, _factors(study, three_d, rng3)])
            if (not consistent or study.model != "physics-3d"
                    or inertias_consistent({k: robot.parameters[k] * fk for k, fk in zip(keys, f)})):
                break
        else:
            raise InputError(f"sample {i}: no draw of the 3-D inertias in {MAX_REDRAWS} gives a rigid "
                             "body (moments obeying the triangle inequality); narrow their distributions")
        factors.append(f)
        params = validate_parameters({k: robot.parameters[k] * fk for k, fk in zip(keys, f)}, f"sample {i}")
        plants.append(Plant(Robot(f"{robot.name}#{i}", params, robot.voltage_limit),
                            study.model))
        if any(study.noise):    # the sample's last draw: skipping it without noise changes nothing
            noise.append(rng.standard_normal((n_steps, 6)) * np.asarray(study.noise))
    noise = np.ascontiguousarray(noise) if any(study.noise) else None
    # Each sample's RK4 substeps: at most plant_dt per step and stable for its own fastest
    # eigenvalue (stability.rk4_substeps), not its batch's, so that its figures do not depend on
    # the other samples of its batch; the samples of one substep count are simulated together.
    need = [integration_substeps(p, dt, study.plant_dt) for p in plants]
    groups = [(value, [j for j, v in enumerate(need) if v == value]) for value in sorted(set(need))]
    x0 = np.asarray(study.x0, float)
    dist = _disturbance(study, t)
    offset = _input_offset(study, t)
    outcomes = [{"sample": i, "factors": dict(zip(keys, f.tolist()))} for i, f in zip(indices, factors)]
    if study.sensors:
        from ..sim.sensors import load_sensors, sample_sensor_errors
        base = load_sensors(study.sensors, robot)
        drawn = [sample_sensor_errors(base, np.random.default_rng([study.seed, i, 7])) for i in indices]
        for out, (_, draw) in zip(outcomes, drawn):
            out["sensor_errors"] = draw
    # The metrics of one controller's batch are computed in a thread while the next controller
    # simulates (the compiled loop releases the GIL); at most one result waits, so two are held.
    for name, law in laws.items():
        for substeps, rows in groups:
            whole = len(rows) == len(plants)
            group = plants if whole else [plants[j] for j in rows]
            starts = np.tile(x0, (len(rows), 1))
            bufs = None
            if study.sensors:
                from ..sim.sensors import simulate_sensors
                res = simulate_sensors(group, law, starts, [drawn[j][0] for j in rows], t_end=n_steps * dt,
                                       dt=dt, substeps=substeps, disturbance=dist, input_offset=offset,
                                       seed=[[study.seed, indices[j], 11] for j in rows]).result
            else:
                bufs = None if buffers is None else buffers.take(len(rows), n_steps + 1, pending)
                res = simulate(group, law, starts, t_end=n_steps * dt, dt=dt, substeps=substeps,
                               disturbance=dist, noise=noise if noise is None or whole else noise[rows],
                               input_offset=offset, out=bufs)
            if pending is not None:
                pending.result()
            pending = pool.submit(_record, outcomes if whole else [outcomes[j] for j in rows], name, res, t,
                                  study.settle_within)
            pending.buffers = bufs
            del res
    return outcomes, pending


def _record(outcomes: list[dict], name: str, res, t: np.ndarray, settle_within: float) -> None:
    """Add controller ``name``'s metrics of the batch ``res`` (x (N, n+1, 6), u (N, n+1, 2)) to
    each sample's outcome dict; the metrics computed over the batch at once, in one compiled pass
    per record (:func:`~twip_codegen.sim.metrics.study_metrics_batch`, equal to the numpy ``*_batch``
    functions bit for bit)."""
    fell = np.asarray(res.fell, bool)
    m = study_metrics_batch(t, res.x, res.u)
    pos = np.where(fell, math.inf, m["position_settling_time"])
    ang = np.where(fell, math.inf, m["angle_settling_time"])
    settled = ~fell & (np.maximum(pos, ang) <= settle_within)
    tilt, effort = m["peak_tilt"], m["control_effort"]
    reversals, rms = m["sign_changes_per_s"].tolist(), m["rms_above_cutoff"].tolist()
    pos, ang, settled, tilt, effort = pos.tolist(), ang.tolist(), settled.tolist(), tilt.tolist(), effort.tolist()
    for j, out in enumerate(outcomes):
        f = bool(fell[j])
        # a fall's outcome from the record up to its fall (the first state past pi/2 is there)
        end = int(round(res.fall_time[j] / (t[1] - t[0]))) + 1 if f else 0
        out[name] = {"fell": f,
                     "diverged": f and outcome(res.x[j, :end], f, bool(res.integration_unstable[j])) == "diverged",
                     "position_settling_time": pos[j], "angle_settling_time": ang[j],
                     "settled": settled[j], "peak_tilt": tilt[j], "control_effort": effort[j],
                     "chattering_sign_changes_per_s": reversals[j], "chattering_rms_above_cutoff": rms[j]}


def _batches(n: int, size: int) -> list[list[int]]:
    return [list(range(s, min(n, s + size))) for s in range(0, n, size)]


def run_study(robot: Robot, study: Study, workers: int | None = None, scheduler: str | None = None,
              batch_size: int = BATCH_SIZE, progress=False) -> dict:
    """Run a study in-process, on a local Dask cluster (``workers``) or on a scheduler.

    A study whose :func:`study_memory` exceeds :data:`~twip_codegen.core.checks.MEMORY_BUDGET` is
    refused before it starts; a scheduler that cannot be reached within
    :data:`SCHEDULER_TIMEOUT` seconds is an :class:`InputError`.  ``progress``: True (robots done
    on stderr), False, or a :class:`~twip_codegen.core.progress.Progress`.

    Returns ``{"study": ..., "samples": [outcome, ...] (in sample order), "summary": ...}``.
    """
    study.validate(robot)
    if workers is not None:
        checks.whole(workers, "workers", 1, max_workers())
    checks.memory(study_memory(study, workers, batch_size), f"a study of {study.samples} samples of "
                  f"{study.t_end:g} s at {study.rate:g} Hz", "use fewer samples, a shorter "
                  "t_end or a lower rate, or split the study by seed")
    laws, designs = _laws(robot, study)
    batches = _batches(study.samples, batch_size)
    from ..core.progress import Progress
    bar = progress if isinstance(progress, Progress) else Progress("robustness", enabled=bool(progress))
    bar.stage(f"{study.samples} robots of {study.t_end:g} s at {study.rate:g} Hz")
    done = 0
    results: list[dict] = []
    if workers is None and scheduler is None:
        # one metrics thread for the whole study: a batch's last metrics overlap the next batch
        from concurrent.futures import ThreadPoolExecutor
        with ThreadPoolExecutor(max_workers=1) as pool:
            pending, buffers = None, _Buffers()
            for batch in batches:
                part, pending = _start_batch(robot, study, laws, batch, pool, pending, buffers)
                results.extend(part)
                done += len(batch)
                bar.count(done, study.samples, "robots")
            if pending is not None:
                pending.result()
    else:
        results = run_on_dask(run_batch, (robot, study, laws), batches, workers, scheduler,
                              lambda n: bar.count(n, study.samples, "robots"), SCHEDULER_TIMEOUT)
    bar.done()
    designs = {name: {k: v for k, v in d.items() if k not in ("A", "B")} for name, d in designs.items()}
    extra = {}
    if study.sensors:
        from ..sim.sensors import SENSOR_ERROR_BOX, load_sensors
        extra = {"sensors": {"model": load_sensors(study.sensors, robot).summary(),
                             "sampled_uniform": {k: list(v) for k, v in SENSOR_ERROR_BOX.items()}}}
    return {"study": _study_dict(study), "robot": robot.name, "designs": designs, "samples": results,
            "summary": summarize(results, study), **extra}
