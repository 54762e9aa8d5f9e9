"""The model's commands: ``robots`` (the presets, the robot file's keys, a template),
``linearize`` (A and B), ``rhs`` (x_dot = f(x, u, d)), ``errata`` and ``model`` (the derivation's
documents).  ``robots`` imports no numpy."""

from __future__ import annotations

import json
import sys
from typing import TYPE_CHECKING

from ..core.parse import parse_vector
from ..model.generated import INPUT_NAMES, STATE_NAMES, generated_dir
from .output import json_text

if TYPE_CHECKING:
    import numpy as np

__all__ = ["cmd_robots", "cmd_linearize", "cmd_rhs", "cmd_errata", "cmd_model"]


def _print_matrix(name: str, M: np.ndarray, rows, cols) -> None:
    print(f"{name} =")
    print("  " + " ".join(f"{c:>13}" for c in [""] + list(cols)))
    for r, row in zip(rows, M):
        print("  " + f"{r:>13} " + " ".join(f"{v:13.6g}" for v in row))


def cmd_robots(args) -> int:
    from ..model.robot import load_robot, presets
    if args.keys or args.template:
        from ..model.robot_keys import keys_text, template_text
        print(keys_text() if args.keys else template_text(), end="")
        return 0
    for name in presets():
        robot = load_robot(name)
        print(f"{name:12s} {robot.description}")
        if robot.from_rule:
            print(f"{'':12s} {robot.rule_note()}")
    return 0


def cmd_linearize(args) -> int:
    from ..model.plant import Plant
    plant = Plant(args.robot, model=args.model, omega=args.omega)
    A, B = plant.linearize()
    if args.json:
        print(json_text({"model": args.model, "state": list(STATE_NAMES), "input": list(INPUT_NAMES),
                      "A": A, "B": B}))
        return 0
    print(f"robot {plant.robot.name}, model {args.model}" + (f", omega {args.omega:g}"
                                                            if args.model == "paper" else ""))
    print("x_dot = A x + B u, x = [Xr m, Xr_dot m/s, theta_p rad, theta_p_dot rad/s, delta rad, "
          "delta_dot rad/s], u = [V_L, V_R] V")
    _print_matrix("A", A, STATE_NAMES, STATE_NAMES)
    _print_matrix("B", B, STATE_NAMES, INPUT_NAMES)
    return 0


def cmd_rhs(args) -> int:
    import numpy as np

    from ..model.plant import Plant
    x = parse_vector(args.x, 6, "--x")
    u = parse_vector(args.u, 2, "--u")
    d = parse_vector(args.d, 3, "--d") if args.d else np.zeros(3)
    xdot = Plant(args.robot, model="physics").rhs(x, u, d)
    finite = bool(np.all(np.isfinite(xdot)))
    if args.json:
        # Non-finite entries are null, and the status says so (strict JSON has no NaN or Infinity).
        print(json_text({"xdot": xdot, "status": "ok" if finite else "non-finite"}))
    else:
        if not finite:
            print("warning: x_dot is not finite at this state (the model overflows)", file=sys.stderr)
        units = ("m/s", "m/s^2", "rad/s", "rad/s^2", "rad/s", "rad/s^2")
        for name, value, unit in zip(STATE_NAMES, xdot, units):
            print(f"d{name}/dt = {value:.12g} {unit}")
    return 0


def cmd_errata(args) -> int:
    if args.full:
        print((generated_dir() / "ERRATA.md").read_text(), end="")
        return 0
    rows = json.loads((generated_dir() / "errata.json").read_text())
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"Errata: {len(rows)} places where the printed paper disagrees with the derivation "
          f"(full evidence: twip errata --full)")
    for r in rows:
        print(f"- {r['where']:<26} {r['kind']:<16} printed {r['printed']}")
        print(f"  {'':<26} {'':<16} derived {r['derived']}  ({r['cause']})")
    return 0


def cmd_model(args) -> int:
    print((generated_dir() / "MODEL.md").read_text(), end="")
    return 0
