"""Interoperability: python-control I/O systems and time responses, plain dicts, MATLAB files.

- :func:`controller_iosys`: any controller of this package (anything with ``law()`` returning a
  :class:`~twip_codegen.control.ControlLaw`) as a sampled python-control
  ``NonlinearIOSystem`` whose functions call the compiled law, the same C that
  :func:`~twip_codegen.sim.simulate` and the firmware run.
- :func:`result_to_timeresponse`: a :class:`~twip_codegen.sim.simulate.Result` as
  ``control.TimeResponseData`` (which brings ``plot`` and ``to_pandas``).
- :func:`result_to_dict`: the same as a pandas-free dict of named arrays, with units.
- :func:`save_mat`: results, linear models and control laws as a MATLAB ``.mat`` file
  (:func:`scipy.io.savemat`) for Simulink users.

State order ``[Xr, Xr_dot, theta_p, theta_p_dot, delta, delta_dot]`` (m, m/s, rad, rad/s, rad,
rad/s), input ``[V_L, V_R]`` (V), disturbance ``[F_L, F_R, F_p]`` (N).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.files import atomic_file
from ..model.generated import INPUT_NAMES, STATE_NAMES
from ..model.native import control_step, controller_types

__all__ = ["UNITS", "SIGMA_NAMES", "DISTURBANCE_NAMES", "controller_iosys", "result_to_timeresponse",
           "result_to_dict", "save_mat"]

SIGMA_NAMES = ("sigma_1", "sigma_2")
DISTURBANCE_NAMES = ("F_L", "F_R", "F_p")
# Unit of every named signal; sigma is C x, in the units of the surface's rows.
UNITS = {"t": "s", "Xr": "m", "Xr_dot": "m/s", "theta_p": "rad", "theta_p_dot": "rad/s", "delta": "rad",
         "delta_dot": "rad/s", "V_L": "V", "V_R": "V", "sigma_1": "C x", "sigma_2": "C x",
         "F_L": "N", "F_R": "N", "F_p": "N"}


def controller_iosys(controller, dt: float, name: str | None = None, reference: bool = False):
    """A controller as a sampled python-control I/O system ``u[k] = law(x[k], z[k])``.

    Parameters
    ----------
    controller : Controller or ControlLaw
        Anything whose ``law()`` gives a :class:`~twip_codegen.control.ControlLaw` (every
        registered controller: none, smc, ismc, sta, lqr, lqi).
    dt : float
        Sampling period, s (> 0); the system is discrete-time with this ``dt`` (a law with
        integrators also integrates with its own ``law().dt``, which should be the same).
    name : str, optional
        System name (default: the controller's ``name``).
    reference : bool
        Also take the reference (``twip_control_ref``): 8 more inputs ``<state>_ref`` (x_ref, eq.
        13's order) and ``V_L_ff``, ``V_R_ff`` (u_ff, V), see :mod:`twip_codegen.sim.reference`.

    Returns
    -------
    control.NonlinearIOSystem
        Inputs the measured state ``Xr, ..., delta_dot`` (6), outputs ``V_L, V_R`` (2, V).  Its
        states are the law's internal state ``z_0 ...`` (integrators) and ``started`` (0 until the
        first call after a reset), none for a static law; every call is the compiled
        ``twip_control``, the same C that :func:`~twip_codegen.sim.simulate` and the firmware run.
        Connect it to a discrete plant with the same ``dt`` (e.g. ``control.c2d`` of
        :meth:`~twip_codegen.model.plant.Plant.to_statespace`) by ``control.interconnect``: signals are
        matched by name.
    """
    import control
    if not (isinstance(dt, (int, float)) and np.isfinite(dt) and dt > 0):
        raise InputError(f"dt = {dt} s must be a positive sampling period")
    law = controller.law()
    n = law.state_size
    state_type = controller_types()[1]

    def step(z, x):
        state = (state_type * 1)()
        for i in range(n):
            state[0].z[i] = z[i]
        state[0].started = int(round(z[n])) if n else 0
        x = np.asarray(x, dtype=float).reshape(-1)
        u, _, _, state = control_step(law, x[:6], state, reference=x[6:] if reference else None)
        return u, np.array([*state[0].z[:n], float(state[0].started)])

    def output(t, z, x, params):
        return step(z, x)[0]

    def update(t, z, x, params):
        return step(z, x)[1]

    inputs = list(STATE_NAMES)
    if reference:
        inputs += [f"{s}_ref" for s in STATE_NAMES] + [f"{u}_ff" for u in INPUT_NAMES]
    kwargs = dict(inputs=inputs, outputs=list(INPUT_NAMES), dt=float(dt),
                  name=name or getattr(controller, "name", "controller"))
    if n == 0:
        return control.nlsys(None, output, **kwargs)
    return control.nlsys(update, output, states=[f"z_{i}" for i in range(n)] + ["started"], **kwargs)


def _traces(result) -> tuple[np.ndarray, np.ndarray, bool]:
    """``(x, u)`` as (N, n+1, 6) and (N, n+1, 2), and whether the result was a batch."""
    x, u = np.asarray(result.x), np.asarray(result.u)
    batch = x.ndim == 3
    return (x, u, True) if batch else (x[None], u[None], False)


def result_to_timeresponse(result, title: str | None = None, sysname: str | None = None):
    """A simulation result as ``control.TimeResponseData``.

    Parameters
    ----------
    result : Result
        One trajectory (x of shape (n+1, 6)) or a batch (N, n+1, 6): a batch becomes N traces.
    title, sysname : str, optional

    Returns
    -------
    control.TimeResponseData
        ``time`` (n+1,) in s; ``outputs`` and ``states`` the state (6, n+1) or (6, N, n+1) labelled
        ``Xr ... delta_dot``; ``inputs`` the voltages (2, ...) labelled ``V_L, V_R``.  Samples after
        a fall are NaN.
    """
    import control
    x, u, batch = _traces(result)
    states = np.transpose(x, (2, 0, 1))     # (6, N, n+1)
    inputs = np.transpose(u, (2, 0, 1))
    if not batch:
        states, inputs = states[:, 0], inputs[:, 0]
    return control.TimeResponseData(
        np.asarray(result.t), states, states=states, inputs=inputs, output_labels=list(STATE_NAMES),
        state_labels=list(STATE_NAMES), input_labels=list(INPUT_NAMES), multi_trace=batch,
        title=title or "twip-codegen closed-loop simulation", sysname=sysname, plot_inputs=True)


def result_to_dict(result) -> dict:
    """A simulation result as plain arrays by name, with their units.

    Returns
    -------
    dict
        ``{"signals": {name: ndarray}, "units": {name: str}, "fell": ..., "fall_time": ...}`` with
        names ``t`` (n+1,), ``Xr ... delta_dot``, ``V_L, V_R``, ``sigma_1, sigma_2`` (each (n+1,), or
        (N, n+1) for a batch); ``fell`` bool or (N,), ``fall_time`` s (None if it did not fall; a
        batch: NaN where it did not; the .mat file has NaN).
    """
    x, u = np.asarray(result.x), np.asarray(result.u)
    sigma = np.asarray(result.sigma)
    signals = {"t": np.asarray(result.t).copy()}
    for names, values in ((STATE_NAMES, x), (INPUT_NAMES, u), (SIGMA_NAMES, sigma)):
        for k, name in enumerate(names):
            signals[name] = values[..., k].copy()
    return {"signals": signals, "units": {name: UNITS[name] for name in signals},
            "fell": result.fell, "fall_time": result.fall_time}


def _mat_name(name: str) -> str:
    """A valid MATLAB identifier (``smc-designed`` -> ``smc_designed``)."""
    clean = re.sub(r"\W", "_", str(name))
    return clean if re.match(r"[A-Za-z]", clean) else "x_" + clean


def _cell(names) -> np.ndarray:
    """Strings as a MATLAB cell array (a list would become a padded char matrix)."""
    out = np.empty(len(names := list(names)), dtype=object)
    out[:] = names
    return out


def _plant_struct(plant) -> dict:
    A, B = plant.linearize()
    return {"A": A, "B": B, "E": plant.disturbance_matrix, "C": np.eye(6), "D": np.zeros((6, 2)),
            "state_names": _cell(STATE_NAMES), "input_names": _cell(INPUT_NAMES),
            "disturbance_names": _cell(DISTURBANCE_NAMES),
            "state_units": _cell(UNITS[n] for n in STATE_NAMES), "robot": plant.robot.name,
            "model": plant.model, "linearised_about": "upright, x = 0, u = 0"}


def _law_struct(controller) -> dict:
    law = controller.law()
    return {"kind": law.kind, "u_max": law.u_max, "dt": law.dt,
            **{_mat_name(k): np.asarray(v, dtype=float) for k, v in law.constants.items()}}


def save_mat(path, results: dict | None = None, plants: dict | None = None,
             controllers: dict | None = None) -> Path:
    """Write results, linear models and control laws to a MATLAB ``.mat`` file (v5).

    Parameters
    ----------
    path : str or Path
        The file (written to a temporary name beside it, then renamed).
    results : dict of name -> Result, optional
        Each becomes a struct with ``t`` and one field per signal (see :func:`result_to_dict`),
        ``fell``, ``fall_time`` and ``units``.
    plants : dict of name -> Plant, optional
        Each becomes a struct of its linear model ``A`` (6, 6), ``B`` (6, 2), ``E`` (6, 3),
        ``C = I``, ``D = 0`` (``ss(A, B, C, D)`` in MATLAB) with state and input names.
    controllers : dict of name -> controller, optional
        Each becomes a struct of its law: ``kind``, ``u_max``, ``dt`` and the law's constants
        (e.g. ``C``, ``K``, ``M``, ``reaching_gain``, ``boundary_layer`` for ``smc``).

    Names are made valid MATLAB identifiers (``smc-designed`` -> ``smc_designed``).
    """
    from scipy.io import savemat
    contents = {}
    for name, result in (results or {}).items():
        data = result_to_dict(result)
        struct = dict(data["signals"])
        struct.update(fell=np.asarray(data["fell"]), fall_time=np.asarray(data["fall_time"], float),
                      units={_mat_name(k): v for k, v in data["units"].items()})
        contents[_mat_name(name)] = struct
    for name, plant in (plants or {}).items():
        contents[_mat_name(name)] = _plant_struct(plant)
    for name, controller in (controllers or {}).items():
        contents[_mat_name(name)] = _law_struct(controller)
    if not contents:
        raise InputError("save_mat: nothing to write (give results, plants or controllers)")
    path = Path(path)
    with atomic_file(path, "mat file") as tmp, open(tmp, "wb") as fh:
        savemat(fh, contents, do_compression=True, oned_as="column")
    return path
