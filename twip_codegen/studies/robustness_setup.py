"""What a robustness study simulates (:mod:`twip_codegen.studies.robustness` runs it): the
:class:`Study` and its checks, its memory estimate, the parameter distributions and each
sample's draw of its factors from them, and the disturbances and input offsets on the study's
time grid.

Each sample ``i`` draws its parameter factors from ``numpy.random.default_rng([seed, i])`` (its
3-D inertias from ``[seed, i, 3]``), with :func:`_factors`; the draws themselves are made where
the samples are simulated (:func:`twip_codegen.studies.robustness.run_batch`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from ..control import comparison_rows
from ..control.distributions import load_distributions
from ..core import checks
from ..core.defaults import (
    DEFAULT_BOUNDARY_LAYER,
    DEFAULT_RATE,
    DEFAULT_REACHING_GAIN,
    DEFAULT_SPREAD,
    DEFAULT_SURFACE,
    DEFAULT_T_END,
    DEFAULT_X0,
    PLANT_DT,
)
from ..core.errors import InputError
from ..model.plant import NONLINEAR
from ..model.robot import Robot
from ..sim.disturbance import disturbance_forces

__all__ = ["Study", "CONTROLLERS", "controller_rows", "study_memory", "load_distributions",
           "disturbance_forces", "FIXED", "BATCH_SIZE", "MAX_REDRAWS"]

# The rows registered at import (kept for existing imports); the study itself asks the registry.
CONTROLLERS = tuple(comparison_rows())


def controller_rows() -> tuple[str, ...]:
    """The robustness rows: every comparison row of the registry, in registration order."""
    return tuple(comparison_rows())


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
    plant_dt: float = PLANT_DT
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


def _disturbance(study: Study, t: np.ndarray) -> np.ndarray:
    return disturbance_forces(study.push, study.wheel_force, t)


def _input_offset(study: Study, t: np.ndarray) -> np.ndarray | None:
    left, right, start = study.input_offset
    if left == 0 and right == 0:
        return None
    on = t[:-1] >= start
    return np.outer(on, [left, right]).astype(float)


def _study_dict(study: Study) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(study).items()}
