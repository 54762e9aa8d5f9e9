"""Plant models over the compiled generated functions.

State ``x = [Xr (m), Xr_dot (m/s), theta_p (rad), theta_p_dot (rad/s), delta (rad),
delta_dot (rad/s)]`` (eq. 13), input ``u = [V_L, V_R]`` (V), disturbance ``d = [F_L, F_R, F_p]``
(N: left wheel, right wheel, chassis).
"""

from __future__ import annotations

import numpy as np

from ..core import checks
from ..core.errors import InputError
from .generated import INPUT_NAMES, STATE_NAMES
from .native import PLANT_KINDS, PlantBlock, as_double_ptr, library
from .robot import Robot, load_robot

__all__ = ["Plant", "MODELS", "NONLINEAR", "as_vector"]

MODELS = ("physics", "physics-linear", "paper", "physics-3d")
NONLINEAR = ("physics", "physics-3d")


def as_vector(value, length: int, name: str, unit: str = "") -> np.ndarray:
    """A finite float vector of the given length, or :class:`InputError` naming ``name``."""
    arr = checks.array(value, name, unit).reshape(-1)        # booleans and text are not numbers
    if arr.size != length:
        raise InputError(f"{name} must have {length} entries{f' ({unit})' if unit else ''}, "
                         f"got {arr.size}: {value!r}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def _batch(value, width: int, name: str) -> np.ndarray:
    arr = np.ascontiguousarray(np.atleast_2d(checks.array(value, name)))
    if arr.ndim != 2 or arr.shape[1] != width:
        raise InputError(f"{name} must have shape ({width},) or (N, {width}), got {np.shape(value)}")
    return arr


class Plant:
    """A robot with a model.

    Parameters
    ----------
    robot : Robot or str
        A :class:`~twip_codegen.model.robot.Robot`, a preset name or a TOML path.
    model : {"physics", "physics-linear", "paper", "physics-3d"}
        ``physics``: the nonlinear free-body model; ``physics-linear``: its exact linearisation
        about upright; ``paper``: the paper's linear form (14) with (1a)-(14a) repaired;
        ``physics-3d``: the chassis and wheels in 3-D (turning couples into pitch; uses the
        robot's ``body_roll_inertia`` and ``wheel_diametral_inertia``), same state and input.
    omega : float
        The paper form's wheel-coupling factor ``x_L = omega x_R`` (only for ``paper``).
    """

    def __init__(self, robot: Robot | str, model: str = "physics", omega: float = 1.0):
        if model not in MODELS:
            raise InputError(f"model must be one of {', '.join(MODELS)}, got {model!r}")
        omega = checks.real(omega, "omega")
        self.robot = robot if isinstance(robot, Robot) else load_robot(robot)
        self.model = model
        self.omega = float(omega)
        self._p = np.ascontiguousarray(self.robot.vector())
        self._A, self._B, self._E = self._linear()
        if not all(np.all(np.isfinite(M)) for M in (self._A, self._B, self._E)):
            raise InputError(f"robot {self.robot.name}: the {model} model's linearisation is not "
                             "finite; check the parameters' magnitudes and units")
        # One-state calls of the nonlinear models: the prepared constants in place, buffers
        # preallocated.
        self._block = PlantBlock(self._p, self.model) if self.model in NONLINEAR else None

    def __repr__(self) -> str:
        return f"Plant({self.robot.name!r}, model={self.model!r})"

    @property
    def linear(self) -> bool:
        """True for the linear models."""
        return self.model not in NONLINEAR

    @property
    def plant_kind(self) -> str:
        """The plant the compiled simulation integrates: a key of ``native.PLANT_KINDS``."""
        return "linear" if self.linear else self.model

    @property
    def parameter_vector(self) -> np.ndarray:
        """The robot's parameters as the generated vector ``p``."""
        return self._p.copy()

    def _linear(self):
        A, B, E = np.zeros((6, 6)), np.zeros((6, 2)), np.zeros((6, 3))
        if self.model == "physics-3d":
            # The generated Jacobian of the 3-D model about upright at rest (zero input).
            zero = np.zeros(6)
            library().twip_rt_jacobian(PLANT_KINDS[self.model], 1, as_double_ptr(self._p), as_double_ptr(zero),
                                       as_double_ptr(np.zeros(2)), as_double_ptr(np.zeros(3)),
                                       as_double_ptr(A), as_double_ptr(B), as_double_ptr(E))
            return A, B, E
        library().twip_rt_linear(int(self.model == "paper"), as_double_ptr(self._p), self.omega,
                                 as_double_ptr(A), as_double_ptr(B), as_double_ptr(E))
        return A, B, E

    def linearize(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A, B)`` about upright, shapes (6, 6) and (6, 2) (the design model of controllers)."""
        return self._A.copy(), self._B.copy()

    @property
    def disturbance_matrix(self) -> np.ndarray:
        """``E`` (6, 3) of the linear model, inputs ``[F_L, F_R, F_p]`` in N."""
        return self._E.copy()

    def to_statespace(self):
        """The linear model as a python-control ``StateSpace`` with inputs ``[V_L, V_R]``."""
        import control
        return control.ss(self._A, self._B, np.eye(6), np.zeros((6, 2)),
                          inputs=list(INPUT_NAMES), outputs=list(STATE_NAMES),
                          states=list(STATE_NAMES), name=f"{self.robot.name}-{self.model}")

    def to_nlsys(self, name: str | None = None, disturbance: bool = False):
        """The model as a python-control ``NonlinearIOSystem`` (continuous time).

        States and outputs ``Xr`` (m), ``Xr_dot`` (m/s), ``theta_p`` (rad, positive leaning
        forward), ``theta_p_dot`` (rad/s), ``delta`` (rad, positive counter-clockwise seen from
        above), ``delta_dot`` (rad/s), eq. (13); inputs ``V_L``, ``V_R`` (V), motor voltages, and
        with ``disturbance=True`` also ``F_L``, ``F_R``, ``F_p`` (N: horizontal forces on the left
        wheel, the right wheel and the chassis).  The update function is the compiled dynamics (12)
        (the linear model for ``physics-linear`` and ``paper``).  Use it with
        ``control.input_output_response``, ``control.linearize`` or ``control.interconnect``.
        """
        import control
        inputs = list(INPUT_NAMES) + (["F_L", "F_R", "F_p"] if disturbance else [])
        if disturbance:
            def update(t, x, u, params):
                u = np.asarray(u, dtype=float)
                return self.rhs(np.asarray(x, dtype=float), u[:2], u[2:])
        else:
            update = self
        return control.nlsys(update, None, inputs=inputs, outputs=list(STATE_NAMES),
                             states=list(STATE_NAMES), name=name or f"{self.robot.name}-{self.model}")

    def rhs(self, x, u, d=None) -> np.ndarray:
        """``x_dot`` for one state (6,) or a batch (N, 6); u (2,) or (N, 2); d (3,) or (N, 3).

        One state of a nonlinear model given as float arrays (x (6,), u (2,), d None or (3,))
        takes the fast path: one call of the compiled prepared dynamics on preallocated buffers, a
        few microseconds (``make bench``); anything else is checked and broadcast first.
        """
        block = self._block
        if (block is not None and type(x) is np.ndarray and type(u) is np.ndarray
                and x.shape == (6,) and u.shape == (2,)
                and (d is None or (type(d) is np.ndarray and d.shape == (3,)))):
            out = block.rhs(x, u, d)
            if out is not None:
                return out
        xs, us = _batch(x, 6, "x"), _batch(u, 2, "u")
        ds = _batch(np.zeros(3) if d is None else d, 3, "d")
        n = max(len(xs), len(us), len(ds))
        xs, us, ds = (np.ascontiguousarray(np.broadcast_to(a, (n, a.shape[1]))) for a in (xs, us, ds))
        if self.linear:
            out = xs @ self._A.T + us @ self._B.T + ds @ self._E.T
        else:
            out = np.zeros((n, 6))
            p = np.ascontiguousarray(np.broadcast_to(self._p, (n, self._p.size)))
            library().twip_rt_dynamics(PLANT_KINDS[self.model], n, as_double_ptr(p), as_double_ptr(xs),
                                       as_double_ptr(us), as_double_ptr(ds), as_double_ptr(out))
        return out[0] if np.ndim(x) == 1 and np.ndim(u) == 1 else out

    def jacobian(self, x, u, d=None) -> tuple[np.ndarray, np.ndarray]:
        """``(df/dx (6, 6), df/du (6, 2))`` at one point (from the generated Jacobian)."""
        if self.linear:
            return self._A.copy(), self._B.copy()
        block = self._block
        if not (type(x) is np.ndarray and type(u) is np.ndarray and x.shape == (6,) and u.shape == (2,)
                and (d is None or (type(d) is np.ndarray and d.shape == (3,)))):
            x, u = as_vector(x, 6, "x"), as_vector(u, 2, "u")
            d = None if d is None else as_vector(d, 3, "d")
        out = block.jacobian(x, u, d)
        if out is None:       # e.g. a strided view: copies are contiguous
            out = block.jacobian(as_vector(x, 6, "x"), as_vector(u, 2, "u"),
                                 None if d is None else as_vector(d, 3, "d"))
        return out

    def energy(self, x) -> np.ndarray | float:
        """Total mechanical energy in J (kinetic + ``Mp g l cos theta_p``) of the nonlinear models.

        Parameters
        ----------
        x : array_like, shape (6,) or (N, 6)
            States ``[Xr, Xr_dot, theta_p, theta_p_dot, delta, delta_dot]`` (eq. 13).

        Returns
        -------
        float or ndarray (N,)
            From the generated ``twip_energy`` (``physics``) or ``twip_energy_3d``
            (``physics-3d``); a passive robot (no motor constants, friction, input or
            disturbance) keeps it.
        """
        if self.linear:
            raise InputError(f"energy is defined for the models {', '.join(NONLINEAR)}, not {self.model}")
        xs = _batch(x, 6, "x")
        n = len(xs)
        out = np.zeros(n)
        p = np.ascontiguousarray(np.broadcast_to(self._p, (n, self._p.size)))
        library().twip_rt_energy(PLANT_KINDS[self.model], n, as_double_ptr(p), as_double_ptr(xs),
                                 as_double_ptr(out))
        return float(out[0]) if np.ndim(x) == 1 else out

    def __call__(self, t, x, u, params=None):
        """``f(t, x, u, params)``, the callback shape of ``control.nlsys``."""
        return self.rhs(np.asarray(x, dtype=float), np.asarray(u, dtype=float))

    def ode(self, u=None, d=None):
        """``f(t, x) -> x_dot``, the callback shape of ``scipy.integrate.solve_ivp``.

        Parameters
        ----------
        u : array (2,), or callable ``u(t, x) -> (2,)``, optional
            Motor voltages ``[V_L, V_R]`` in V: held constant (checked once, here), or a function
            of time (s) and state (e.g. a continuous state feedback).  Default 0 V.
        d : array (3,), optional
            Disturbance ``[F_L, F_R, F_p]`` in N, held.  Default none.

        Returns
        -------
        callable
            ``f(t, x)`` with ``x`` (6,) in the order of eq. (13); each call is :meth:`rhs` on the
            fast path (one compiled call, no re-validation).
        """
        rhs = self.rhs
        d = None if d is None else as_vector(d, 3, "d", "N")
        if callable(u):
            def f(t, x):
                return rhs(x, np.asarray(u(t, x), dtype=float), d)
        else:
            u = np.zeros(2) if u is None else as_vector(u, 2, "u", "V")

            def f(t, x):
                return rhs(x, u, d)
        return f
