"""The model's commands: ``robots`` (the presets, the robot file's keys, a template),
``linearize`` (A and B), ``rhs`` (x_dot = f(x, u, d)), ``errata`` and ``model`` (the derivation's
documents).  Each builds its request (:mod:`twip_codegen.model.requests`), runs it once, and
prints what it returns.  ``robots`` imports no numpy."""

from __future__ import annotations

import sys

from ..model.generated import INPUT_NAMES, STATE_NAMES
from ..model.requests import (
    XDOT_UNITS,
    ErrataRequest,
    LinearizeRequest,
    ModelRequest,
    RhsRequest,
    RobotsRequest,
    run_errata,
    run_linearize,
    run_model,
    run_rhs,
    run_robots,
)

__all__ = ["cmd_robots", "cmd_linearize", "cmd_rhs", "cmd_errata", "cmd_model", "robots_request",
           "linearize_request", "rhs_request", "errata_request"]


def _print_matrix(name: str, M, rows, cols) -> None:
    print(f"{name} =")
    print("  " + " ".join(f"{c:>13}" for c in [""] + list(cols)))
    for r, row in zip(rows, M):
        print("  " + f"{r:>13} " + " ".join(f"{v:13.6g}" for v in row))


def robots_request(args) -> RobotsRequest:
    """The request of a parsed ``twip robots`` command line."""
    return RobotsRequest(keys=args.keys, template=args.template)


def cmd_robots(args) -> int:
    out = run_robots(robots_request(args))
    if out.text is not None:
        print(out.text, end="")
        return 0
    width = max((len(name) for name, _, _ in out.presets), default=0)   # one column, however long the names
    for name, description, note in out.presets:
        print(f"{name:<{width}}  {description}")
        if note is not None:
            print(f"{'':<{width}}  {note}")
    return 0


def linearize_request(args) -> LinearizeRequest:
    """The request of a parsed ``twip linearize`` command line."""
    return LinearizeRequest(robot=args.robot, model=args.model, omega=args.omega)


def cmd_linearize(args) -> int:
    out = run_linearize(linearize_request(args))
    if args.json:
        print(out.to_json())
        return 0
    req = out.request
    print(f"robot {out.robot}, model {req.model}" + (f", omega {req.omega:g}" if req.model == "paper" else ""))
    print("x_dot = A x + B u, x = [Xr m, Xr_dot m/s, theta_p rad, theta_p_dot rad/s, delta rad, "
          "delta_dot rad/s], u = [V_L, V_R] V")
    _print_matrix("A", out.A, STATE_NAMES, STATE_NAMES)
    _print_matrix("B", out.B, STATE_NAMES, INPUT_NAMES)
    return 0


def rhs_request(args) -> RhsRequest:
    """The request of a parsed ``twip rhs`` command line."""
    return RhsRequest(x=args.x, u=args.u, d=args.d, robot=args.robot)


def cmd_rhs(args) -> int:
    out = run_rhs(rhs_request(args))
    if args.json:
        print(out.to_json())
        return 0
    if not out.finite:
        print("warning: x_dot is not finite at this state (the model overflows)", file=sys.stderr)
    for name, value, unit in zip(STATE_NAMES, out.xdot, XDOT_UNITS):
        print(f"d{name}/dt = {value:.12g} {unit}")
    return 0


def errata_request(args) -> ErrataRequest:
    """The request of a parsed ``twip errata`` command line."""
    return ErrataRequest(full=args.full)


def cmd_errata(args) -> int:
    out = run_errata(errata_request(args))
    if out.document is not None:
        print(out.document, end="")
        return 0
    if args.json:
        print(out.to_json())
        return 0
    rows = out.rows
    print(f"Errata: {len(rows)} places where the printed paper disagrees with the derivation "
          f"(full evidence: twip errata --full)")
    for r in rows:
        print(f"- {r['where']:<26} {r['kind']:<16} printed {r['printed']}")
        print(f"  {'':<26} {'':<16} derived {r['derived']}  ({r['cause']})")
    return 0


def cmd_model(args) -> int:
    print(run_model(ModelRequest()).document, end="")
    return 0
