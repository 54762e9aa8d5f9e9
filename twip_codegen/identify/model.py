"""The ``physics`` model as a CasADi expression with the robot parameters symbolic, for identification.

The expression is the derivation's own: ``make derive`` writes the SX function ``twip_cas_dynamics``
of ``derive/codegen/functions.py`` (eq. 12, ``x_dot = f(x) + g(x) u + h(x) d``, parameters an
input), the very function whose C is ``generated/c/twip_cas.c``, serialized with
``casadi.Function.save`` as ``generated/casadi/twip_dynamics.casadi`` (its provenance and sha256 in
``manifest.json``).  It is loaded here once (:func:`dynamics_function`), from the generated tree the
runtime uses (:func:`twip_codegen.model.generated.generated_dir`) and checked against its manifest
hash; nothing is transcribed.  CasADi differentiates it with respect to ``p`` as with respect to
``x`` (``casadi.external`` on the compiled C could not: no ``jac_`` functions are generated for it).
``tests/test_identify_model.py`` checks that the loaded function and the compiled generated C agree,
values and parameter Jacobian.

State ``x = [Xr (m), Xr_dot (m/s), theta_p (rad), theta_p_dot (rad/s), delta (rad), delta_dot
(rad/s)]`` (eq. 13), input ``u = [V_L, V_R]`` (V), parameters ``p`` in the order of the manifest
(``Robot.vector()``).
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca

from ..core.errors import BuildError
from ..model.generated import generated_dir, manifest, parameter_specs, regenerate_hint

__all__ = ["physics_rhs", "rk4_step", "encoder_angles", "parameter_index", "dynamics_function"]

_ROLE = "dynamics"            # the manifest's ``serialized`` entry (derive/__main__.py: SERIALIZED)


def parameter_index() -> dict:
    """Parameter key -> its index in ``p`` (the generated order)."""
    return {s["key"]: i for i, s in enumerate(parameter_specs())}


def _named(p) -> dict:
    idx = parameter_index()
    return {key: p[i] for key, i in idx.items()}


@lru_cache(maxsize=None)
def dynamics_function() -> ca.Function:
    """The generated ``twip_cas_dynamics(x (6), u (2), d (3), p (n_p)) -> xdot (6)``, an SX
    :class:`casadi.Function` loaded once from the generated tree.

    Raises
    ------
    BuildError
        If the manifest lists no serialized dynamics (a tree written before it was generated), the
        file is missing, differs from its manifest hash, cannot be loaded, or its inputs are not the
        manifest's sizes; the message says how to regenerate.
    """
    from ..model.build import _listed_bytes
    data = manifest()
    entry = data.get("serialized", {}).get(_ROLE) if isinstance(data.get("serialized"), dict) else None
    if not isinstance(entry, dict) or not isinstance(entry.get("file"), str):
        raise BuildError(f"{generated_dir() / 'manifest.json'} lists no serialized CasADi dynamics "
                         f"(written by `make derive` since the identification loads it): {regenerate_hint()}")
    name = entry["file"]
    digest = data["files"].get(name)
    if digest is None:
        raise BuildError(f"{generated_dir() / 'manifest.json'} has no hash of {name}: {regenerate_hint()}")
    _listed_bytes(name, digest)                 # present and as generated, or a BuildError that says so
    path = generated_dir() / name
    try:
        f = ca.Function.load(str(path))
    except RuntimeError as err:
        first = (str(err).strip().splitlines() or ["?"])[-1]
        raise BuildError(f"{path} cannot be loaded by CasADi {ca.__version__} ({first}): "
                         f"{regenerate_hint()}") from None
    want = [6, 2, 3, len(parameter_specs())]
    if f.n_in() != 4 or [f.numel_in(i) for i in range(4)] != want or f.n_out() != 1 or f.numel_out(0) != 6:
        raise BuildError(f"{path}: {f} is not x (6), u (2), d (3), p ({want[3]}) -> xdot (6): "
                         f"{regenerate_hint()}")
    return f


def physics_rhs(x, u, p):
    """``x_dot`` of the ``physics`` model (eq. 12 with ``d = 0``), a CasADi expression: the
    generated function (:func:`dynamics_function`) called on ``x``, ``u``, zero and ``p`` (inlined
    into SX arguments, a call node of MX ones).

    Parameters
    ----------
    x : casadi SX/MX (6,)
    u : casadi SX/MX (2,), motor voltages ``[V_L, V_R]``, V
    p : casadi SX/MX (n_parameters,), the robot's parameters in SI units

    Returns
    -------
    casadi expression (6,)
    """
    return dynamics_function()(x, u, ca.DM.zeros(3), p)


def rk4_step(x, u, p, h, substeps: int = 1):
    """The state after ``h`` s of constant ``u``: ``substeps`` classical RK4 steps (the scheme of
    the toolkit's simulations), a CasADi expression."""
    step = h / substeps
    for _ in range(substeps):
        k1 = physics_rhs(x, u, p)
        k2 = physics_rhs(x + step / 2 * k1, u, p)
        k3 = physics_rhs(x + step / 2 * k2, u, p)
        k4 = physics_rhs(x + step * k3, u, p)
        x = x + step / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def encoder_angles(x, p):
    """The motors' angles relative to the body, rad, ``[left, right]``: what the encoders count
    (``twip_rt_read_sensors``: ``(Xr -+ D/2 delta) / r - theta_p``)."""
    q = _named(p)
    r, D = q["wheel_radius"], q["track_width"]
    return ca.vertcat((x[0] - D / 2 * x[4]) / r - x[2], (x[0] + D / 2 * x[4]) / r - x[2])
