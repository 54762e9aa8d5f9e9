"""The record of a batch, chosen knowingly: its size before it runs, and records that hold less.

A closed-loop batch keeps ``x`` (6), ``u`` (2) and ``sigma`` (2) of every sample: 80 bytes a
sample, 800 MB for 1000 trajectories x 10 s at 1 kHz, whose first touch (the kernel's page
faults, 0.03 to 1.8 s of system time on the 2-core machine of ``make bench``) can cost more than
the simulation itself (0.4 to 0.6 s of CPU).  :func:`estimate` states that size before a batch
runs; :func:`simulate` (``twip_codegen.sim.simulate.simulate(..., keep=...)``) offers, one option
away:

- ``keep="float32"``: the same record in single precision (40 bytes a sample), each element the
  double rounded to the nearest float32: a relative error of at most 2**-24 (6.0e-8; below
  1.2e-38 in magnitude an absolute error of at most 2**-150), NaN after a fall kept
  (``tests/test_record.py`` checks the bound against the double record);
- ``keep="metrics"``: no record at all: the batch runs in chunks of trajectories through one
  reused double record (:data:`CHUNK_BYTES`) and each chunk's metrics are kept
  (:func:`twip_codegen.sim.metrics.study_metrics_batch`), with the final state, the falls and
  the statuses (:class:`BatchMetrics`);
- ``record=k`` (already there): every k-th sample.

Every option computes the same trajectories bit for bit as the full double record (the compiled
loop does not depend on the batch's split: ``twip_codegen.sim.simulate.simulate``'s ``lanes``).
"""

from __future__ import annotations

import mmap
from dataclasses import dataclass

import numpy as np

from ..core import checks
from ..core.errors import InputError

__all__ = ["RecordSize", "estimate", "estimate_record", "BatchMetrics", "simulate", "empty", "KEEP", "CHUNK_BYTES",
           "NOTICE_BYTES", "LARGE_RECORD"]

#: what a batch keeps: the double record, the float32 record, or the metrics only
KEEP = ("float64", "float32", "metrics")
#: doubles of x, u and sigma per sample
VALUES_PER_SAMPLE = 10
#: the reused double record of a chunked batch (keep="float32" or "metrics"), bytes at most
CHUNK_BYTES = 32e6
#: a record larger than this is announced before it runs (``twip simulate``'s one-line notice)
NOTICE_BYTES = 100e6


#: arrays of at least this many bytes are fresh anonymous memory mappings (see :func:`empty`)
LARGE_RECORD = 64e6


def empty(shape: tuple, dtype=np.float64) -> np.ndarray:
    """``np.empty(shape, dtype)``; from :data:`LARGE_RECORD` bytes on, in an anonymous memory map
    of its own (freed with the array) instead of numpy's allocation.

    numpy asks the kernel for transparent huge pages on every large array
    (``madvise(MADV_HUGEPAGE)``); where the kernel then compacts memory on the first touch (THP
    ``defrag = madvise``, as on the machine of ``make bench``) the record's first touch costs
    several times the system time of plain pages: a 1000 x 10 s record (800 MB) measured 1.2 to
    1.6 s of system time with numpy's arrays against 0.35 to 0.43 s in a plain mapping (the first
    call in a fresh process, the rest of the run the same).  The compiled loop writes every
    element, so the mapping's zeros are never read."""
    dtype = np.dtype(dtype)
    n = int(np.prod(shape)) * dtype.itemsize
    if n < LARGE_RECORD or not hasattr(mmap, "MAP_ANONYMOUS"):
        return np.empty(shape, dtype)
    return np.frombuffer(mmap.mmap(-1, n, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS), dtype).reshape(shape)


@dataclass(frozen=True)
class RecordSize:
    """How much a batch's record holds: ``trajectories`` x ``samples`` of x, u, sigma at
    ``itemsize`` bytes a number (``bytes`` in all; 0 with ``keep="metrics"``, whose reused chunk
    is ``chunk_bytes``)."""

    trajectories: int
    samples: int
    keep: str
    bytes: int
    chunk_bytes: int

    @property
    def megabytes(self) -> float:
        return self.bytes / 1e6

    def __str__(self) -> str:
        runs = f"{self.trajectories} trajector{'y' if self.trajectories == 1 else 'ies'} x {self.samples} samples"
        if self.keep == "metrics":
            return f"{runs}, metrics only: no record (one reused chunk of {self.chunk_bytes / 1e6:.0f} MB)"
        return f"{runs} of x, u, sigma ({self.keep}): {_size(self.bytes)}"


def _size(n: float) -> str:
    return f"{n / 1e9:.3g} GB" if n >= 1e9 else f"{n / 1e6:.3g} MB"


def estimate(n_traj: int, t_end: float, dt: float = 1e-3, record: int = 1, keep: str = "float64") -> RecordSize:
    """The record of ``n_traj`` trajectories of ``t_end`` s at ``dt`` s keeping every ``record``-th
    sample as ``keep`` (:data:`KEEP`), before it runs.

    >>> str(estimate(1000, 10.0))
    '1000 trajectories x 10001 samples of x, u, sigma (float64): 800 MB'
    """
    n_traj = checks.whole(n_traj, "n_traj", 1, 10**9)
    n_steps = checks.control_steps(t_end, dt)
    record = checks.whole(record, "record", 1, checks.MAX_STEPS)
    if keep not in KEEP:
        raise InputError(f"keep = {keep!r} is not a record: use one of {', '.join(KEEP)}")
    rows = n_steps // record + 1
    item = {"float64": 8, "float32": 4, "metrics": 0}[keep]
    chunk = 0 if keep == "float64" else _chunk(n_traj, rows) * rows * VALUES_PER_SAMPLE * 8
    return RecordSize(n_traj, rows, keep, n_traj * rows * VALUES_PER_SAMPLE * item, chunk)


estimate_record = estimate      # its name at the package's top: twip_codegen.estimate_record(1000, 10.0)


def _chunk(n_traj: int, rows: int) -> int:
    """Trajectories per chunk: a whole number of lane groups (16: 8 lanes on each of 2 threads)
    whose double record fits :data:`CHUNK_BYTES`, at least 16."""
    fit = int(CHUNK_BYTES // (rows * VALUES_PER_SAMPLE * 8))
    return max(16, fit // 16 * 16) if n_traj > 16 else n_traj


@dataclass
class BatchMetrics:
    """A batch run with ``keep="metrics"``: per trajectory, shape (N,) (``final`` (N, 6)).

    Attributes
    ----------
    t_end : float
        Duration, s.
    fell, fall_time, status : arrays (N,)
        As :class:`~twip_codegen.sim.simulate.Result`'s (fall_time NaN where it stayed up, s).
    final : array (N, 6)
        The last sample's state (NaN after a fall).
    metrics : dict of arrays (N,)
        :func:`twip_codegen.sim.metrics.study_metrics_batch`: ``position_settling_time`` and
        ``angle_settling_time`` (s), ``peak_tilt`` (rad), ``control_effort`` (V^2 s),
        ``sign_changes_per_s`` (1/s), ``rms_above_cutoff`` (V), ``ends`` (samples).
    """

    t_end: float
    fell: np.ndarray
    fall_time: np.ndarray
    status: np.ndarray
    final: np.ndarray
    metrics: dict


def _per_trajectory(value, n_traj: int, ndim: int):
    """True if ``value`` is given per trajectory: a list or tuple of ``n_traj`` (plants,
    controllers, seeds) or an array whose per-trajectory form has ``ndim`` dimensions."""
    if isinstance(value, (list, tuple)):
        return len(value) == n_traj and n_traj > 1
    return isinstance(value, np.ndarray) and value.ndim == ndim and len(value) == n_traj


# options of simulate() given per trajectory, and the ndim of that form
_SPLIT = {"disturbance": 3, "noise": 3, "input_offset": 3, "reference": 3}


def simulate(run, plant, controller, x0, t_end: float, dt: float, keep: str, options: dict):
    """``run`` (:func:`twip_codegen.sim.simulate.simulate`) of the batch in chunks of
    trajectories through one reused double record, keeping ``keep`` (``float32`` or
    ``metrics``); see the module.  ``options`` are ``run``'s other keywords."""
    from .metrics import study_metrics_batch
    if keep not in KEEP[1:]:
        raise InputError(f"keep = {keep!r} is not a record: use one of {', '.join(KEEP)}")
    x0 = np.atleast_2d(checks.array(x0, "x0", "SI units"))
    n_traj = len(x0)
    record = options.get("record", 1)
    rows = estimate(n_traj, t_end, dt, record, keep).samples
    chunk = _chunk(n_traj, rows)
    buffers = tuple(np.empty((chunk, rows, k)) for k in (6, 2, 2))
    kept = tuple(empty((n_traj, rows, k), np.float32) for k in (6, 2, 2)) if keep == "float32" else None
    runs, metrics, final = [], [], []
    for start in range(0, n_traj, chunk):
        stop = min(start + chunk, n_traj)
        pick = slice(start, stop)
        kw = {k: (v[pick] if k in _SPLIT and _per_trajectory(v, n_traj, _SPLIT[k]) else v) for k, v in options.items()}
        res = run(_slice(plant, n_traj, pick), _slice(controller, n_traj, pick), x0[pick], t_end, dt,
                  out=buffers if stop - start == chunk else None, **kw)
        if kept is not None:
            for target, values in zip(kept, (res.x, res.u, res.sigma)):
                target[pick] = values                  # rounded to the nearest float32
        else:
            metrics.append(study_metrics_batch(res.t, res.x, res.u))
            final.append(res.x[:, -1].copy())
        runs.append(res)
    last = runs[-1]
    cat = lambda name: np.concatenate([getattr(r, name) for r in runs])  # noqa: E731
    fell, fall_time, status = cat("fell"), cat("fall_time"), cat("status")
    if kept is None:
        joined = {k: np.concatenate([m[k] for m in metrics]) for k in metrics[0]}
        return BatchMetrics(float(t_end), fell, fall_time, status, np.concatenate(final), joined)
    reference = last.reference
    if reference is not None and reference.strides[0] != 0:      # one per trajectory (else shared: a view)
        reference = np.concatenate([r.reference for r in runs])
    elif reference is not None:
        reference = np.broadcast_to(reference[0], (n_traj, *reference.shape[1:]))
    return type(last)(last.t, *kept, fell, fall_time, status, reference, cat("integration_unstable"), last.substeps)


def _slice(value, n_traj: int, pick: slice):
    return list(value[pick]) if isinstance(value, (list, tuple)) and len(value) == n_traj and n_traj > 1 else value
