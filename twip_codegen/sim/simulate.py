"""Closed-loop simulation inside the compiled code, batched.

The controller is sampled every ``dt`` (zero-order hold); the plant takes ``substeps`` RK4 steps
per period.  The whole loop over trajectories and steps runs in C (``csrc/runtime.c``).
"""

from __future__ import annotations

import ctypes
import math
import os
import sys
import threading
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..core import checks
from ..core.defaults import DEFAULT_DT, DEFAULT_T_END
from ..core.errors import InputError
from ..model.native import PLANT_KINDS, controller_types, library, simulation
from ..model.plant import Plant
from ..model.stability import rk4_substeps, unstable_flags
from .record import empty

__all__ = ["Result", "simulate", "default_threads", "integration_substeps"]

MAX_SAMPLES = 2e8   # doubles of output held in memory at once
MAX_THREADS = 256   # the C loop's limit


def default_threads() -> int:
    """Threads a batch runs on by default: ``$OMP_NUM_THREADS`` if set (the convention numerical
    libraries share; Dask sets it to 1 in its worker processes, so a study spread over Dask does
    not oversubscribe the cores), else the cores this process may run on
    (``os.sched_getaffinity``, or ``os.cpu_count`` where that does not exist)."""
    env = os.environ.get("OMP_NUM_THREADS", "").strip()
    if env:
        try:
            return min(max(int(env.split(",")[0]), 1), MAX_THREADS)
        except ValueError:
            raise InputError(f"OMP_NUM_THREADS={env!r} is not a whole number of threads; set it to "
                             "one (e.g. OMP_NUM_THREADS=2) or unset it") from None
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:              # not on Linux
        n = os.cpu_count() or 1
    return min(max(n, 1), MAX_THREADS)


@dataclass
class Result:
    """Trajectories of a closed-loop simulation.

    Attributes
    ----------
    t : ndarray (n+1,)
        Sample times, s.
    x : ndarray (n+1, 6) or (N, n+1, 6)
        States ``[Xr, Xr_dot, theta_p, theta_p_dot, delta, delta_dot]``; NaN after a fall.
    u : ndarray (n+1, 2) or (N, n+1, 2)
        The controller's voltages ``[V_L, V_R]`` from each sample to the next (the last is what
        the final state would get); the plant receives ``u`` plus the input offset.
    sigma : ndarray like u
        Sliding variable ``C x`` (zero for controllers without a surface).
    fell : bool or ndarray (N,)
        The robot reached ``|theta_p| >= pi/2``; its simulation stopped there.
    fall_time : float, None or ndarray (N,)
        When it fell, s: None if it stayed up (a batch: NaN where it stayed up).
    status : int or ndarray (N,)
        OR of the controller's statuses (1: a non-finite state or law value was met and 0 V
        applied).
    reference : ndarray (n+1, 8) or (N, n+1, 8), or None
        The controller's reference per sample, ``[x_ref (6), u_ff (2)]``
        (:mod:`twip_codegen.sim.reference`); None when it regulated to zero.
    integration_unstable : bool or ndarray (N,)
        The RK4 step was outside the stability region for a stable mode of the plant
        (:func:`twip_codegen.model.stability.rk4_unstable`; only with a ``substeps`` below the rule's):
        a fall is then a numeric divergence (:func:`twip_codegen.model.stability.outcome`).
    substeps : int
        RK4 steps per control period used.

    Properties ``time`` (= ``t``) and ``outputs`` (= ``x``: the plant's output is its state) are
    python-control's names; python-control's arrays are the transpose (signal, time), see
    :meth:`to_timeresponse`.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    sigma: np.ndarray
    fell: np.ndarray
    fall_time: np.ndarray | float | None
    status: np.ndarray
    reference: np.ndarray | None = None
    integration_unstable: np.ndarray | bool = False
    substeps: int = 1

    @property
    def time(self) -> np.ndarray:
        """Sample times (n+1,), s: ``t``."""
        return self.t

    @property
    def outputs(self) -> np.ndarray:
        """States (n+1, 6) or (N, n+1, 6), ``x``: the plant's output is its full state."""
        return self.x

    def __repr__(self) -> str:
        batch = np.ndim(self.fell) > 0
        n_runs = int(np.size(self.fell))
        span = f"{len(self.t)} samples to t = {self.t[-1]:g} s" if len(self.t) else "no samples"
        if batch:
            fate = f"{int(np.sum(self.fell))} of {n_runs} fell"
        else:
            fate = f"fell at {self.fall_time:.4g} s" if self.fell else "stayed up"
        ref = ", with a reference" if self.reference is not None else ""
        return (f"Result({n_runs} trajector{'ies' if batch else 'y'}, {span}, {fate}{ref}; "
                f"arrays t, x, u, sigma)")

    def to_dict(self) -> dict:
        """Named arrays with units (pandas-free): see :func:`twip_codegen.sim.interop.result_to_dict`."""
        from .interop import result_to_dict
        return result_to_dict(self)

    def to_timeresponse(self, **kwargs):
        """As ``control.TimeResponseData``: see :func:`twip_codegen.sim.interop.result_to_timeresponse`."""
        from .interop import result_to_timeresponse
        return result_to_timeresponse(self, **kwargs)

    def plot(self, **kwargs):
        """A :class:`matplotlib.figure.Figure` of the result: see :func:`twip_codegen.sim.plotting.plot_result`."""
        from .plotting import plot_result
        return plot_result(self, **kwargs)


def _disturbance(disturbance, t, n_traj):
    """Sampled disturbance, shape (n_steps, 3) shared, or (N, n_steps, 3)."""
    n = len(t) - 1
    if disturbance is None:
        return np.zeros((n, 3)), 0
    if callable(disturbance):
        values = np.array([_sample(disturbance(tk), 3, "disturbance", "N") for tk in t[:-1]])
        return np.ascontiguousarray(values), 0
    arr = checks.array(disturbance, "disturbance", "N")
    stride = _sample_stride(arr, n, n_traj, 3)
    if stride is None:
        raise InputError(f"disturbance must be a function of t returning [F_L, F_R, F_p] in N, or an "
                         f"array of shape ({n}, 3) or ({n_traj}, {n}, 3); got shape {arr.shape}")
    return np.ascontiguousarray(arr), stride


def _sample(value, width: int, name: str, unit: str) -> np.ndarray:
    """One sample a function of t returned: ``width`` real numbers (not text, booleans or complex)."""
    arr = checks.array(value, f"{name}(t)", unit)
    if arr.size != width:
        raise InputError(f"{name}(t) must return {width} numbers in {unit}, got shape {arr.shape}")
    return arr.reshape(width)


def _sample_stride(arr: np.ndarray, n: int, n_traj: int, width: int) -> int | None:
    """0 for an array of shape (n, width) shared by every trajectory, 1 for (n_traj, n, width)
    (one per trajectory), None for any other shape."""
    if arr.shape == (n, width):
        return 0
    if arr.shape == (n_traj, n, width):
        return 1
    return None


def _input_offset(offset, t, n_traj):
    """Sampled input offset, shape (n_steps, 2) shared, or (N, n_steps, 2); None for none."""
    n = len(t) - 1
    if offset is None:
        return None, 0
    if callable(offset):
        values = np.array([_sample(offset(tk), 2, "input_offset", "V") for tk in t[:-1]])
        arr, stride = values, 0
    else:
        arr = checks.array(offset, "input_offset", "V")     # no text, booleans, complex or ragged rows
        if arr.shape == (2,):
            arr = np.tile(arr, (n, 1))
        stride = _sample_stride(arr, n, n_traj, 2)
        if stride is None:
            raise InputError(f"input_offset must be [V_L, V_R] in V, a function of t returning it, or an "
                             f"array of shape ({n}, 2) or ({n_traj}, {n}, 2); got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError("input_offset must be finite volts")
    return np.ascontiguousarray(arr), stride


def _reference(reference, v_ref, yaw_rate_ref, plants, t, dt, n_traj):
    """Sampled reference (n+1, 8) shared or (N, n+1, 8), and its stride; (None, 0) for none."""
    if reference is None and v_ref is None and yaw_rate_ref is None:
        return None, 0
    from . import reference as ref
    n = len(t)
    if reference is not None:
        if v_ref is not None or yaw_rate_ref is not None:
            raise InputError("give either reference (x_ref, u_ff per sample) or v_ref/yaw_rate_ref, not both")
        arr = checks.array(reference, "reference", "SI units")
        stride = _sample_stride(arr, n, n_traj, 8)
        if stride is None:
            raise InputError(f"reference must have shape ({n}, 8) or ({n_traj}, {n}, 8) "
                             f"([x_ref (6), u_ff (2)] per sample); got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise InputError("reference must be finite")
        return np.ascontiguousarray(arr), stride
    if v_ref is None and yaw_rate_ref is None:
        return None, 0
    for name, unit, value in (("v_ref", "m/s", v_ref), ("yaw_rate_ref", "rad/s", yaw_rate_ref)):
        if isinstance(value, (list, tuple, np.ndarray, np.number, int, float, complex)) \
                and not isinstance(value, bool):
            checks.array(value, name, unit, finite=True)    # numbers: not booleans or complex
    v = ref.command_samples(v_ref, t, "v_ref", "m/s")
    w = ref.command_samples(yaw_rate_ref, t, "yaw_rate_ref", "rad/s")
    # The feed-forward of each robot's planar linear model (the design model of the controllers).
    gains = [ref.reference_gain(*Plant(p.robot, "physics-linear").linearize()) for p in plants]
    rows = [ref.reference_arrays(g, v, w, dt) for g in gains]
    if len(rows) == 1:
        return np.ascontiguousarray(rows[0]), 0
    return np.ascontiguousarray(rows), 1


CACHED_TIMES = 2**17       # sample times of runs up to this many periods are kept (1 MB each)


def _times(n_steps: int, dt: float) -> np.ndarray:
    """The sample times ``k dt``, k = 0 .. n_steps, read-only (:func:`simulate` returns a copy:
    a copy costs less than computing them again); kept for the last few short runs."""
    return _cached_times(n_steps, dt) if n_steps <= CACHED_TIMES else _sample_times(n_steps, dt)


def _sample_times(n_steps: int, dt: float) -> np.ndarray:
    t = np.arange(n_steps + 1) * dt
    t.flags.writeable = False
    return t


_cached_times = lru_cache(maxsize=8)(_sample_times)


def _alone() -> int:
    """What ``sys.getrefcount`` says of an array held by a list only (as :func:`_spare_record`
    asks it)."""
    arrays = [np.empty(0)]
    return sys.getrefcount(arrays[0])


_ALONE = _alone()
SPARE_RECORD = 2**20      # doubles of the largest record kept for reuse (8 MB)
SPARE_RECORDS = 2         # records kept: `res = simulate(...)` in a loop holds one while the next runs
_spare: list = []         # the last records, each a list [x, u, sigma, t], the newest first
_spare_lock = threading.Lock()


def _spare_record(shapes: tuple) -> tuple | None:
    """A record of a previous call, ``(x, u, sigma, t)``, of these shapes that nothing refers to any
    more (no result, view or buffer of its arrays is alive: each is held by the spare list only), or
    None.  Reusing it saves the allocation and, above all, the page faults of fresh memory (the C
    allocator gives the pages of a freed record back to the kernel: a fault for each 4 KB page of
    the next, about 3 us each on this machine).  The compiled loop writes every element."""
    with _spare_lock:                  # two threads never get the same record
        for k, arrays in enumerate(_spare):
            if all(arrays[i].shape == shapes[i] and sys.getrefcount(arrays[i]) == _ALONE
                   for i in range(len(shapes))):
                del _spare[k]
                return tuple(arrays)
    return None


def _outputs(out, n_traj: int, rows: int) -> tuple:
    """The record's arrays ``(x, u, sigma, t)``: fresh (or the previous call's if no longer
    referenced, see :func:`_spare_record`), or ``out`` checked (see :func:`simulate`) and a fresh
    ``t``."""
    shapes = ((n_traj, rows, 6), (n_traj, rows, 2), (n_traj, rows, 2), (rows,))
    if out is None:
        arrays = _spare_record(shapes) or tuple(empty(shape) for shape in shapes)   # large: a plain mapping
        if n_traj * rows * 10 <= SPARE_RECORD:
            with _spare_lock:
                _spare[:] = [list(arrays), *_spare][:SPARE_RECORDS]
        return arrays
    if not (isinstance(out, (tuple, list)) and len(out) == 3 and all(
            isinstance(a, np.ndarray) and a.shape == shape and a.dtype == np.float64 and a.flags.c_contiguous
            and a.flags.writeable for a, shape in zip(out, shapes))):
        raise InputError(f"out must be (x, u, sigma): writable C-contiguous float64 arrays of shapes "
                         f"{shapes[0]}, {shapes[1]}, {shapes[2]}")
    return (*out, np.empty(rows))


def integration_substeps(plants, dt: float, plant_dt: float | None = None) -> int:
    """The RK4 steps per control period ``dt`` (s) of every closed loop of the toolkit: stable for
    the plants' fastest eigenvalue (:func:`~twip_codegen.model.stability.rk4_substeps`, what
    :func:`simulate` takes by default) and, with ``plant_dt`` (s; the studies pass
    :data:`~twip_codegen.core.defaults.PLANT_DT`), steps of at most ``plant_dt``."""
    need = rk4_substeps(plants, dt)
    if plant_dt is not None:
        need = max(need, math.ceil(float(dt) / plant_dt - 1e-9))
    return int(min(need, checks.MAX_SUBSTEPS))


def simulate(plant, controller, x0, t_end: float = DEFAULT_T_END, dt: float = DEFAULT_DT, substeps: int | None = None,
             disturbance=None, noise=None, input_offset=None, threads: int | None = None,
             lanes: bool | None = None, v_ref=None, yaw_rate_ref=None, reference=None, record: int = 1,
             out=None, keep: str = "float64"):
    """Simulate the closed loop.

    Parameters
    ----------
    plant : Plant or sequence of Plant
        One plant, or one per trajectory (same model), e.g. sampled robots.
    controller : Controller or sequence of Controller
        Anything with ``law()`` (see :mod:`twip_codegen.control`), or one per trajectory.
        Each trajectory's controller state is reset at its start.
    x0 : array (6,) or (N, 6)
        Initial states.
    t_end : float
        Duration, s (> 0).
    dt : float
        Control period, s (> 0); the plant integrates with ``dt / substeps``.
    substeps : int, optional
        RK4 steps per control period; default: the stable number for the plants' fastest
        eigenvalue (:func:`twip_codegen.model.stability.rk4_substeps`).
    disturbance : callable, array (n, 3) or (N, n, 3), optional
        ``[F_L, F_R, F_p]`` in N, held over each control period.
    noise : array (N, n, 6), optional
        Added to the state the controller measures.
    input_offset : array (2,), (n, 2) or (N, n, 2), or callable, optional
        ``[V_L, V_R]`` in V added to the controller's (saturated) voltages before the plant: a
        matched disturbance (parameter error, battery sag).  A callable gets ``t`` in s.
    threads : int, optional
        Threads the trajectories of a batch run on, in the compiled loop with the GIL released
        (default: :func:`default_threads`).  Each trajectory is computed by one thread alone, so
        the result is the same bit for bit for any number of threads.
    lanes : bool, optional
        Integrate the physics or physics-3d plant 8 trajectories at a time with the vectorised
        lane kernel (``twip_rk4_step_lanes``, ``twip_rk4_step_3d_lanes``: SIMD registers), about
        3x the RK4 steps per second of the one-at-a-time path (``make bench``).  Default (None):
        the lanes for any batch of more than one trajectory, one at a time for one.  Both paths
        compute the same numbers bit for bit (one sine and cosine for both,
        ``generated/c/twip_sincos.h``, and the same IEEE operations; ``tests/test_simulate.py``),
        so a trajectory's result depends neither on this choice nor on its place in the batch,
        the batch's size or the threads.
    v_ref, yaw_rate_ref : float, callable, or array (n+1,) or (n,), optional
        Forward-speed [m/s] and yaw-rate [rad/s] commands (a constant, a function of ``t`` in s,
        or a value per sample or per period): the controller acts on ``x - x_ref`` and adds the
        feed-forward ``u_ff`` (:mod:`twip_codegen.sim.reference`, from each robot's planar linear
        model).  None (both): regulate to zero.
    reference : array (n+1, 8) or (N, n+1, 8), optional
        The reference rows ``[x_ref (6), u_ff (2)]`` per sample directly (instead of the commands).
    record : int
        Keep every ``record``-th sample (``t``, ``x``, ``u``, ``sigma``, ``reference``: samples 0,
        record, 2 record, ... up to ``n``), equal to the full record sliced ``[::record]``; every
        period is still computed and checked for a fall (``fell``, ``fall_time`` and ``status``
        are the full run's).  Both paths store only these samples.  Default 1: every sample.
    out : tuple of 3 arrays, optional
        ``(x, u, sigma)`` to write the record into, C-contiguous float64 of shapes
        ``(N, rows, 6)``, ``(N, rows, 2)``, ``(N, rows, 2)`` (``rows = n // record + 1``; N is 1
        for a single ``x0``), returned as the result's ``x``, ``u``, ``sigma``.  The compiled loop
        writes every element (NaN after a fall), so the result does not depend on what they held:
        a study reuses one set for many batches instead of fresh pages each time.  Without
        ``out`` the arrays are new, or those of an earlier call's record that nothing refers to
        any more (no result, array or view of it alive; the last two records of at most
        :data:`SPARE_RECORD` doubles are kept for that): the same numbers, without the page
        faults of fresh memory.
    keep : str
        What the record holds (:mod:`twip_codegen.sim.record`; its size before a run:
        :func:`twip_codegen.sim.record.estimate`): ``float64`` (default: this Result),
        ``float32`` (a Result whose x, u, sigma are float32, relative error <= 2**-24, half the
        memory) or ``metrics`` (no record: a :class:`twip_codegen.sim.record.BatchMetrics` of each
        trajectory's metrics, final state and fall; a reused chunk of at most 32 MB).  The last two
        run the batch in chunks through one reused double record, with the same trajectories bit
        for bit.
    """
    if keep != "float64":
        from . import record as chunked
        if out is not None:
            raise InputError(f"out is the float64 record: it cannot be given with keep = {keep!r}")
        return chunked.simulate(simulate, plant, controller, x0, t_end, dt, keep, dict(
            substeps=substeps, disturbance=disturbance, noise=noise, input_offset=input_offset, threads=threads,
            lanes=lanes, v_ref=v_ref, yaw_rate_ref=yaw_rate_ref, reference=reference, record=record))
    n_steps = checks.control_steps(t_end, dt)          # t_end a whole number of periods dt
    t_end, dt = float(t_end), float(dt)
    if substeps is not None:
        substeps = checks.whole(substeps, "substeps", 1, checks.MAX_SUBSTEPS)
    if threads is not None:
        threads = checks.whole(threads, "threads", 1, MAX_THREADS)
    if lanes is not None and not isinstance(lanes, (bool, np.bool_)):
        raise InputError(f"lanes = {lanes!r} must be True, False or None (the lanes for a batch)")
    x0 = checks.array(x0, "x0", "SI units")          # a copy, C-contiguous
    single = x0.ndim == 1
    x0 = x0.reshape(1, -1) if single else np.ascontiguousarray(np.atleast_2d(x0))
    if x0.ndim != 2 or x0.shape[1] != 6:
        raise InputError(f"x0 must have 6 entries [Xr, Xr_dot, theta_p, theta_p_dot, delta, delta_dot] "
                         f"or shape (N, 6); got shape {x0.shape}")
    if not checks.all_finite(x0):
        raise InputError("x0 must be finite")
    n_traj = len(x0)
    if threads is None:                            # one trajectory runs on one thread
        threads = default_threads() if n_traj > 1 else 1
    lanes = n_traj > 1 if lanes is None else bool(lanes)
    if n_steps < 1:
        raise InputError(f"t_end = {t_end} s is shorter than one control period dt = {dt} s")
    record = checks.whole(record, "record", 1, checks.MAX_STEPS)
    rows = n_steps // record + 1
    if n_traj * rows * 10 > MAX_SAMPLES:
        raise InputError(f"{n_traj} trajectories of {rows} samples would hold "
                         f"{n_traj * rows * 80 / 1e9:.1f} GB; simulate in smaller batches"
                         + ("" if record > 1 else " or keep every k-th sample (record=k)"))
    times = _times(n_steps, dt)                 # read-only: the result gets a copy (below)

    plants = list(plant) if isinstance(plant, (list, tuple)) else [plant]
    if len(plants) not in (1, n_traj) or not all(isinstance(p, Plant) for p in plants):
        raise InputError(f"plant must be a Plant or {n_traj} of them, got {len(plants)}")
    if len({p.model for p in plants}) != 1:
        raise InputError("all plants of one simulation must use the same model")
    linear = plants[0].linear
    if substeps is None:
        substeps = integration_substeps(plants, dt)      # stable RK4 for the fastest eigenvalue
    p_stride = int(len(plants) > 1)
    params = plants[0].parameter_vector if len(plants) == 1 else np.ascontiguousarray(
        [p.parameter_vector for p in plants])
    if linear:
        models = [(*p.linearize(), p.disturbance_matrix) for p in plants]
        A, B, E = (np.ascontiguousarray([m[i] for m in models]) for i in range(3))
    else:
        A = B = E = None

    controllers = list(controller) if isinstance(controller, (list, tuple)) else [controller]
    if len(controllers) not in (1, n_traj):
        raise InputError(f"controller must be one or {n_traj}, got {len(controllers)}")
    if not all(callable(getattr(c, "law", None)) for c in controllers):
        raise InputError("controller must be a controller (anything with a law() method, see "
                         f"twip_codegen.control) or a list of them, got {controllers[0]!r}")
    laws = [c.law() for c in controllers]
    for law in laws:
        if law.state_size and abs(law.dt - dt) > 1e-12 * dt:
            raise InputError(f"the {law.kind} controller integrates with dt = {law.dt:g} s but the "
                             f"simulation's control period is dt = {dt:g} s; design it with the same dt")
    c_stride = int(len(laws) > 1)
    ctrl_array = (controller_types()[0] * len(laws))()
    for law, c in zip(laws, ctrl_array):          # filled in place (the elements share its memory)
        law.to_struct(c)

    # none: NULL, the C loop's zero rows (no array of zeros to allocate and read)
    dist, d_stride = (None, 0) if disturbance is None else _disturbance(disturbance, times, n_traj)
    offset, o_stride = _input_offset(input_offset, times, n_traj)
    ref_rows, r_stride = _reference(reference, v_ref, yaw_rate_ref, plants, times, dt, n_traj)
    if noise is not None:
        noise = np.ascontiguousarray(checks.array(noise, "noise", "SI units"))
        if noise.shape != (n_traj, n_steps, 6):
            raise InputError(f"noise must have shape ({n_traj}, {n_steps}, 6), got {noise.shape}")

    x, u, sigma, t = _outputs(out, n_traj, rows)
    np.copyto(t, times[::record])
    status = np.zeros(n_traj, dtype=np.int32)
    fell_step = np.zeros(n_traj, dtype=np.int32)
    sim = simulation(
        dict(p=params, A=A, B=B, E=E, x0=x0, disturbance=dist, input_offset=offset, reference=ref_rows,
             noise=noise, x_out=x, u_out=u, sigma_out=sigma, status_out=status, fell_step=fell_step),
        ctrl_array, n_traj=n_traj, n_steps=n_steps, substeps=substeps,
        plant=PLANT_KINDS[plants[0].plant_kind], n_threads=threads, lanes=int(lanes), dt=dt,
        p_stride=p_stride, lin_stride=p_stride, controller_stride=c_stride, disturbance_stride=d_stride,
        input_offset_stride=o_stride, reference_stride=r_stride, record=record)
    library().twip_rt_simulate(ctypes.byref(sim))
    if record > 1:
        if ref_rows is not None:
            ref_rows = np.ascontiguousarray(ref_rows[..., ::record, :])
    if single:                                    # plain Python numbers (the same values)
        step = int(fell_step[0])
        return Result(t, x[0], u[0], sigma[0], step >= 0, step * dt if step >= 0 else None, int(status[0]),
                      None if ref_rows is None else (ref_rows if r_stride == 0 else ref_rows[0]),
                      step >= 0 and bool(unstable_flags(plants, dt / substeps, [True])[0]), substeps)
    fell = fell_step >= 0
    fall_time = np.where(fell, fell_step * dt, np.nan)
    unstable = unstable_flags(plants, dt / substeps, fell)
    if ref_rows is not None and r_stride == 0:
        ref_rows = np.broadcast_to(ref_rows, (n_traj, *ref_rows.shape))
    return Result(t, x, u, sigma, fell, fall_time, status, ref_rows, unstable, substeps)
