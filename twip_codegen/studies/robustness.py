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
"""

from __future__ import annotations

import math
import os
import tomllib
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..control import ControlLaw, DesignOptions, build_row, comparison_rows
from ..control.smc import load_surface
from ..core import checks
from ..core.defaults import (
    DEFAULT_BOUNDARY_LAYER,
    DEFAULT_RATE,
    DEFAULT_REACHING_GAIN,
    DEFAULT_SPREAD,
    DEFAULT_SURFACE,
    DEFAULT_T_END,
    DEFAULT_X0,
)
from ..core.errors import InputError
from ..core.extras import require
from ..core.files import read_text
from ..model.plant import NONLINEAR, Plant
from ..model.robot import Robot, inertias_consistent, rule_keys, validate_parameters
from ..model.stability import outcome, rk4_substeps
from ..sim.metrics import study_metrics_batch
from ..sim.simulate import simulate

__all__ = ["Study", "run_study", "summarize", "CONTROLLERS", "load_distributions", "controller_rows",
           "study_memory", "ROBUSTNESS_FILES", "SCHEDULER_TIMEOUT"]

# The rows registered at import (kept for existing imports); the study itself asks the registry.
CONTROLLERS = tuple(comparison_rows())


def controller_rows() -> tuple[str, ...]:
    """The robustness rows: every comparison row of the registry, in registration order."""
    return tuple(comparison_rows())


# What `twip robustness --out` writes (a folder holding only these is an earlier study).
ROBUSTNESS_FILES = ("robustness.json", "robustness.md", "fractions.png", "settling_time.png", "peak_tilt.png")
# Seconds to wait for a Dask scheduler given by address before giving up with one line.
SCHEDULER_TIMEOUT = 10.0
# Samples simulated together: a multiple of the compiled loop's 8 lanes (TWIP_RT_LANES) and of
# its 2 threads on this machine, so that no lane runs empty but in the study's last batch.
BATCH_SIZE = 64
# Bytes kept per sample after its batch: the outcome dicts (factors and every controller's
# metrics, measured about 5 kB) and its share of the JSON text; a generous round figure.
BYTES_PER_SAMPLE = 16e3
MAX_RATE = 1e6   # Hz: beyond it the control period is below a microsecond
MAX_REDRAWS = 1000   # draws of a sample's 3-D inertias until they form a rigid body
# Not uncertain: a constant of nature, and a count.
FIXED = ("gravity", "gear_ratio")


@dataclass(frozen=True)
class Study:
    """What to simulate.

    Attributes
    ----------
    samples : int
        Number of sampled robots (> 0).
    spread : float
        Each uncertain parameter is scaled by a factor uniform in ``[1 - spread, 1 + spread]``
        (0 <= spread < 1), unless ``distributions`` says otherwise for it.
    distributions : dict
        key -> ``{"spread": s}`` (uniform) or ``{"sigma": s}`` (normal relative std, clipped to +-3 s).
    seed : int
    x0 : tuple of 6 floats
        Initial state, SI units.
    t_end : float
        Duration, s.
    rate : float
        Controller rate, Hz; the plant integrates RK4 at ``plant_dt`` or finer.
    plant_dt : float
        Largest plant step, s.
    voltage_limit : float
        Symmetric limit, V (inf for none).
    push : tuple (force N, start s, duration s)
        Horizontal force on the chassis; a step if duration is inf.
    wheel_force : tuple (force N, start s, duration s)
        Horizontal force on both wheels (e.g. friction).
    noise : tuple of 6 floats
        Standard deviation of the sensor noise on each measured state, SI units.
    settle_within : float
        A run "settles" if it stays up and position and angle settle within this time, s.
    smc_reaching_gain, smc_boundary_layer : float
        Reaching gain and boundary layer of the designed sliding-mode controllers (default: the
        magnitudes of the paper's; the printed surface always uses those).
    input_offset : tuple (V_L V, V_R V, start s)
        Volts added to the motor voltages after every controller and its saturation, from
        ``start`` on (a matched disturbance).
    surface : str
        The extra sliding-mode row: ``robust`` (row ``smc-robust``, designed by
        :meth:`SlidingMode.robust` over this study's box, rate, voltage limit and x0) or a surface file.
    model : {"physics", "physics-3d"}
        The sampled robots' plant; the controllers are designed on ``physics-linear`` of the
        nominal robot either way.  The 3-D model's inertias are sampled after the planar
        parameters, from a stream of their own, so a ``physics`` study draws what it always drew.
    """

    samples: int = 1000
    spread: float = DEFAULT_SPREAD
    distributions: dict = field(default_factory=dict)
    seed: int = 0
    x0: tuple = DEFAULT_X0
    t_end: float = DEFAULT_T_END
    rate: float = DEFAULT_RATE
    plant_dt: float = 1e-3
    voltage_limit: float = 8.0
    push: tuple = (0.0, 1.0, 0.1)
    wheel_force: tuple = (0.0, 0.0, math.inf)
    noise: tuple = (0.0,) * 6
    settle_within: float = 10.0
    smc_reaching_gain: float = DEFAULT_REACHING_GAIN
    smc_boundary_layer: float = DEFAULT_BOUNDARY_LAYER
    input_offset: tuple = (0.0, 0.0, 0.0)
    surface: str = DEFAULT_SURFACE
    model: str = "physics"
    sensors: str | None = None    # sensor level (twip_codegen.sim.sensors): nxt, a file; None: the state

    def validate(self, robot: Robot) -> None:
        if self.model not in NONLINEAR:
            raise InputError(f"model = {self.model!r}: the sampled robots' plant must be one of "
                             f"{', '.join(NONLINEAR)}")
        checks.whole(self.samples, "samples", 1, 10**9)
        checks.whole(self.seed, "seed", 0, 2**63 - 1)
        checks.real(self.rate, "rate", "Hz", 1e-3, MAX_RATE)
        checks.real(self.t_end, "t_end", "s")
        checks.control_steps(self.t_end, 1.0 / self.rate, "t_end", "1/rate")
        for name, value in (("voltage_limit", self.voltage_limit), ("settle_within", self.settle_within)):
            checks.real(value, name, finite=False)
        if not (checks.is_real(self.spread) and 0 <= self.spread < 1):
            raise InputError(f"spread = {self.spread} must be in [0, 1): a factor 1 +- spread scales each "
                             "parameter, and at 1 or more a mass or length could be zero or negative")
        unknown = sorted(set(self.distributions) - set(robot.parameters))
        if unknown:
            raise InputError(f"unknown parameter {unknown[0]!r} in the distributions; known: "
                             f"{', '.join(robot.parameters)}")
        checks.sampled_keys(self.distributions, robot.parameters, FIXED)   # not ignored without a word
        for key, dist in self.distributions.items():
            if set(dist) - {"spread", "sigma"} or len(dist) != 1:
                raise InputError(f"distribution of {key}: give exactly one of spread (uniform) or sigma (normal)")
            (kind, value), = dist.items()
            limit = 1 if kind == "spread" else 1 / 3
            if not (checks.is_real(value) and 0 <= value < limit):
                raise InputError(f"distribution of {key}: {kind} = {value} must be in [0, {limit:.3g})")
        for name, value in (("t_end", self.t_end), ("rate", self.rate), ("plant_dt", self.plant_dt),
                            ("reaching gain", self.smc_reaching_gain), ("boundary layer", self.smc_boundary_layer),
                            ("settle_within", self.settle_within), ("voltage_limit", self.voltage_limit)):
            if not (value > 0) or math.isnan(value):
                raise InputError(f"{name} = {value} must be positive")
        for name, value in (("x0", self.x0), ("noise", self.noise), ("push", self.push),
                            ("wheel_force", self.wheel_force), ("input_offset", self.input_offset)):
            checks.array(value, name)                     # numbers, not text or booleans
        if len(self.x0) != 6 or len(self.noise) != 6 or any(n < 0 for n in self.noise):
            raise InputError("x0 needs 6 numbers and noise 6 non-negative standard deviations")
        if len(self.input_offset) != 3 or not all(math.isfinite(v) for v in self.input_offset) \
                or self.input_offset[2] < 0:
            raise InputError(f"input_offset = {self.input_offset} must be finite (V_L V, V_R V, start s >= 0)")
        for name, (force, start, duration) in (("push", self.push), ("wheel force", self.wheel_force)):
            if not (math.isfinite(force) and start >= 0 and duration > 0):
                raise InputError(f"{name}: force must be finite, start >= 0 s and duration > 0 s")


def study_memory(study: Study, workers: int | None = None, batch_size: int = BATCH_SIZE) -> float:
    """Peak memory of :func:`run_study` in this process, bytes (an estimate, stated here).

    A batch of ``batch_size`` samples holds two simulation results at a time (the one being
    read and the next, ``(n + 1) x 10`` doubles per sample) and its noise twice (``n x 6``
    doubles per sample, as drawn and as one array); each local Dask worker holds one batch and
    is a process of its own (:data:`~twip_codegen.core.resources.WORKER_BYTES`); the outcomes of
    every sample are kept (``BYTES_PER_SAMPLE``).
    """
    from ..core.resources import WORKER_BYTES
    n = study.t_end * study.rate
    per_sample = (2 * (n + 1) * 10 + (2 * n * 6 if any(study.noise) else 0)) * 8
    batch = min(study.samples, batch_size) * per_sample + n * 3 * 8
    return (batch * max(1, workers or 1) + (workers or 0) * WORKER_BYTES
            + study.samples * BYTES_PER_SAMPLE)


def load_distributions(path: str | Path) -> dict:
    """A TOML file of tables ``[key] spread = s`` or ``[key] sigma = s``."""
    if not Path(path).exists():
        raise InputError(f"distribution file {path} does not exist")
    text = read_text(path, "distribution file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"distribution file {path}: not valid TOML: {err}") from None
    if not all(isinstance(v, dict) for v in data.values()):
        raise InputError(f"distribution file {path}: each parameter must be a table, e.g. [body_mass] spread = 0.2")
    return data


def _factors(study: Study, keys: list[str], rng: np.random.Generator) -> np.ndarray:
    out = np.ones(len(keys))
    draws = rng.uniform(-1.0, 1.0, len(keys))
    normals = rng.standard_normal(len(keys))
    for j, key in enumerate(keys):
        if key in FIXED:
            continue
        dist = study.distributions.get(key, {"spread": study.spread})
        if "spread" in dist:
            out[j] = 1 + dist["spread"] * draws[j]
        else:
            out[j] = 1 + dist["sigma"] * float(np.clip(normals[j], -3, 3))
    return out


def disturbance_forces(push: tuple, wheel_force: tuple, t: np.ndarray) -> np.ndarray:
    """Forces ``[F_L, F_R, F_p]`` (n, 3), N, per control period of ``t`` (n+1,): ``push`` on the
    chassis and ``wheel_force`` on both wheels, each ``(force N, start s, duration s)``."""
    d = np.zeros((len(t) - 1, 3))
    for (force, start, duration), columns in ((push, [2]), (wheel_force, [0, 1])):
        on = (t[:-1] >= start) & (t[:-1] < start + duration)
        d[np.ix_(on, columns)] = force
    return d


def _disturbance(study: Study, t: np.ndarray) -> np.ndarray:
    return disturbance_forces(study.push, study.wheel_force, t)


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


def _input_offset(study: Study, t: np.ndarray) -> np.ndarray | None:
    left, right, start = study.input_offset
    if left == 0 and right == 0:
        return None
    on = t[:-1] >= start
    return np.outer(on, [left, right]).astype(float)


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
    floor = math.ceil(dt / study.plant_dt - 1e-9)
    need = [max(floor, rk4_substeps(p, dt)) for p in plants]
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


def max_workers() -> int:
    """Local Dask workers allowed: 4 per CPU core (each is a single-threaded process; beyond
    that they only wait for a core, holding their memory)."""
    import os
    return 4 * max(1, os.cpu_count() or 1)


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
        distributed = require("dask.distributed", "--workers and --scheduler (Dask)")
        LocalCluster, as_completed = distributed.LocalCluster, distributed.as_completed
        cluster = client = None
        with _environment_kept():
            try:
                if scheduler is None:
                    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                           dashboard_address=None)
                client = _client(cluster if cluster is not None else scheduler)
                futures = [client.submit(run_batch, robot, study, laws, b, pure=False) for b in batches]
                by_first = {}
                for future in as_completed(futures):
                    part = future.result()
                    by_first[part[0]["sample"]] = part
                    done += len(part)
                    bar.count(done, study.samples, "robots")
                for b in batches:
                    results.extend(by_first[b[0]])
            finally:
                if client is not None:
                    client.close()
                if cluster is not None:
                    cluster.close()
    bar.done()
    designs = {name: {k: v for k, v in d.items() if k not in ("A", "B")} for name, d in designs.items()}
    extra = {}
    if study.sensors:
        from ..sim.sensors import SENSOR_ERROR_BOX, load_sensors
        extra = {"sensors": {"model": load_sensors(study.sensors, robot).summary(),
                             "sampled_uniform": {k: list(v) for k, v in SENSOR_ERROR_BOX.items()}}}
    return {"study": _study_dict(study), "robot": robot.name, "designs": designs, "samples": results,
            "summary": summarize(results, study), **extra}


@contextmanager
def _environment_kept():
    """This process's environment as it was before, once the block ends (also on an error).
    distributed's Nanny writes its ``distributed.nanny.pre-spawn-environ`` settings
    (``OMP_NUM_THREADS=1``, ``MALLOC_TRIM_THRESHOLD_``, ...) into the parent's ``os.environ``
    before it spawns each worker of a local cluster, and leaves them there: every later batch of
    this process would run on one thread (:func:`twip_codegen.sim.simulate.default_threads` reads
    ``OMP_NUM_THREADS``)."""
    saved = dict(os.environ)
    try:
        yield
    finally:
        for key in set(os.environ) - set(saved):
            del os.environ[key]
        os.environ.update(saved)


def _client(address):
    """A Dask client; an unreachable or malformed address is one :class:`InputError`."""
    Client = require("dask.distributed", "--scheduler (Dask)").Client
    if not isinstance(address, str):
        return Client(address)
    try:
        return Client(address, timeout=SCHEDULER_TIMEOUT)
    except (OSError, TimeoutError, ValueError, TypeError) as err:
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise InputError(f"--scheduler {address!r}: cannot reach a Dask scheduler there within "
                         f"{SCHEDULER_TIMEOUT:g} s ({reason}); give its address as tcp://host:port") from None


def _study_dict(study: Study) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(study).items()}


def summarize(results: list[dict], study: Study) -> dict:
    """Per controller: fractions up and settled, and the distributions' quantiles."""
    out = {}
    for name in _names(results):
        rows = [r[name] for r in results]
        up = [not r["fell"] for r in rows]
        settled = [r["angle_settling_time"] for r in rows if r["settled"]]
        tilt = [r["peak_tilt"] for r in rows]

        def q(values, p):
            return float(np.quantile(values, p)) if values else None

        out[name] = {
            "stay_up": float(np.mean(up)),
            "diverged": float(np.mean([r.get("diverged", False) for r in rows])),
            "settle_within": float(np.mean([r["settled"] for r in rows])),
            "angle_settling_time_median": q(settled, 0.5), "angle_settling_time_p90": q(settled, 0.9),
            "peak_tilt_median": q(tilt, 0.5), "peak_tilt_max": float(np.max(tilt)),
            "control_effort_median": q([r["control_effort"] for r in rows], 0.5),
            "chattering_sign_changes_per_s_median": q([r["chattering_sign_changes_per_s"] for r in rows], 0.5),
            "chattering_rms_above_cutoff_median": q([r["chattering_rms_above_cutoff"] for r in rows], 0.5),
        }
    return out


def _names(results: list[dict]) -> list[str]:
    """The controllers of a study's outcomes, in table order."""
    return [k for k in results[0] if k not in ("sample", "factors", "sensor_errors")] if results else list(CONTROLLERS)


def summary_table(data: dict) -> str:
    """The summary as a Markdown table."""
    s = data["study"]
    head = (f"{len(data['samples'])} robots around {data['robot']} (spread +-{s['spread']:.0%}), seed {s['seed']}, "
            f"designed SMC reaching gain {s['smc_reaching_gain']:g}, boundary layer {s['smc_boundary_layer']:g}, "
            f"{s['rate']:g} Hz control, {s['voltage_limit']:g} V limit, plant {s.get('model', 'physics')}, "
            f"push {s['push'][0]:g} N at {s['push'][1]:g} s "
            f"for {s['push'][2]:g} s, settle within {s['settle_within']:g} s\n")

    def f(v, fmt="{:.3g}"):
        return "-" if v is None else fmt.format(v)

    lines = [head, "| controller | stay up | diverged | settle | angle settling median (s) | p90 (s) "
             "| peak tilt median (rad) "
             "| max (rad) | effort median (V^2 s) | du reversals median (1/s) | u rms > 50 Hz median (V) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, m in data["summary"].items():
        lines.append(f"| {name} | {m['stay_up']:.1%} | {m.get('diverged', 0.0):.1%} | {m['settle_within']:.1%} "
                     f"| {f(m['angle_settling_time_median'])} "
                     f"| {f(m['angle_settling_time_p90'])} | {f(m['peak_tilt_median'])} | {f(m['peak_tilt_max'])} "
                     f"| {f(m['control_effort_median'])} | {f(m['chattering_sign_changes_per_s_median'])} "
                     f"| {f(m['chattering_rms_above_cutoff_median'])} |")
    return "\n".join(lines)


def histograms(data: dict, out: Path) -> list[str]:
    """PNG figures: stay-up and settled fractions per controller (``fractions.png``), and
    histograms of the angle settling time and of the peak tilt."""
    Figure = require("matplotlib.figure", "the robustness histograms").Figure
    names = list(data["summary"])
    fig = Figure(figsize=(7, 4), layout="constrained")
    ax = fig.subplots()
    xs = np.arange(len(names))
    ax.bar(xs - 0.27, [data["summary"][n]["stay_up"] for n in names], 0.27, label="stay up")
    ax.bar(xs, [data["summary"][n]["settle_within"] for n in names], 0.27, label="settled")
    ax.bar(xs + 0.27, [data["summary"][n].get("diverged", 0.0) for n in names], 0.27,
           label="diverged (numeric)")
    ax.set_xticks(xs, names, rotation=20, fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("fraction of robots")
    ax.set_title(f"{len(data['samples'])} robots around {data['robot']}")
    ax.legend(fontsize=8)
    fig.savefig(out / "fractions.png", dpi=110)
    files = ["fractions.png"]
    for key, label, name, what in (("angle_settling_time", "angle settling time (s)", "settling_time.png",
                                    "robots whose angle settles"),
                                   ("peak_tilt", "peak |theta_p| (rad)", "peak_tilt.png", "robots up")):
        fig = Figure(figsize=(7, 4), layout="constrained")
        ax = fig.subplots()
        for ctrl in data["summary"]:
            values = [r[ctrl][key] for r in data["samples"]
                      if math.isfinite(r[ctrl][key]) and not r[ctrl]["fell"]]
            if values:
                ax.hist(values, bins=30, alpha=0.5, label=f"{ctrl} ({len(values)} {what})")
        ax.set_xlabel(label)
        ax.set_ylabel("robots")
        ax.set_title(f"{label}, robots that stayed up")
        ax.legend(fontsize=8)
        fig.savefig(out / name, dpi=110)
        files.append(name)
    return files
