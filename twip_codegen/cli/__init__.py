"""The ``twip`` command line.

Errors in what the user typed are one readable line on stderr and exit status 2, never a
traceback.  Vectors are comma-separated and may start with a minus sign (``--x0 -0.1,0,0,0,0,0``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import TYPE_CHECKING

from ..core import checks, files
from ..core.defaults import (
    DEFAULT_BOUNDARY_LAYER,
    DEFAULT_DT,
    DEFAULT_RATE,
    DEFAULT_REACHING_GAIN,
    DEFAULT_SPREAD,
    DEFAULT_SURFACE,
    DEFAULT_T_END,
    DEFAULT_X0,
    REPORT_T_END,
)
from ..core.errors import InputError, TwipError
from ..core.parse import parse_vector
from ..model.generated import INPUT_NAMES, STATE_NAMES, generated_dir

if TYPE_CHECKING:
    import numpy as np

__all__ = ["main"]

# numpy is imported in the functions that use it, not here: `twip robots` (and `--help`,
# `--version`) start without it (tests/test_startup.py).


X0_TEXT = ",".join(f"{v:g}" for v in DEFAULT_X0)
VECTOR_OPTIONS = ("--x0", "--x", "--u", "--d", "--push", "--wheel-force", "--noise", "--input-offset")


def _join_negative_vectors(argv: list[str]) -> list[str]:
    """``--x0 -0.1,0`` -> ``--x0=-0.1,0``, so argparse does not take the value for an option."""
    out, i = [], 0
    while i < len(argv):
        if argv[i] in VECTOR_OPTIONS and i + 1 < len(argv):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def _json(data, **kwargs) -> str:
    """Strict JSON: inf and NaN become null (each command says what a null means in a status)."""
    from ..core.jsonio import json_safe
    return json.dumps(json_safe(data), allow_nan=False, **kwargs)


def _outcome(res) -> dict:
    """How one run ended: ``up``, ``fell`` or ``diverged`` (a numeric blow-up:
    :func:`twip_codegen.model.stability.outcome`); the controller's status (``Result.status``; 1: it
    met a non-finite measurement and applied 0 V); the RK4 substeps per period used."""
    from ..model.stability import outcome
    return {"outcome": outcome(res.x, res.fell, res.integration_unstable),
            "controller_status": int(res.status), "substeps": int(res.substeps)}


def _wrote(args, text: str) -> None:
    """Say which file a command wrote: on stdout, or on stderr with --json (stdout is the JSON)."""
    print(f"wrote {text}", file=sys.stderr if getattr(args, "json", False) else sys.stdout)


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
        print(_json({"model": args.model, "state": list(STATE_NAMES), "input": list(INPUT_NAMES),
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
        print(_json({"xdot": xdot, "status": "ok" if finite else "non-finite"}))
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


def parse_input_offset(text: str | None):
    """``--input-offset VL,VR[,T[,D]]`` -> a function of t (V from T s on, for D s), or None."""
    import numpy as np
    if not text:
        return None
    parts = text.split(",")
    if len(parts) not in (2, 3, 4):
        raise InputError(f"--input-offset must be VL,VR, VL,VR,T or VL,VR,T,D (volts, volts, start s, "
                         f"duration s), got {text!r}")
    values = parse_vector(text, len(parts), "--input-offset")
    volts, start = values[:2].copy(), (float(values[2]) if len(values) >= 3 else 0.0)
    duration = float(values[3]) if len(values) == 4 else math.inf
    if start < 0:
        raise InputError(f"--input-offset start T = {start:g} s must be >= 0")
    if not duration > 0:
        raise InputError(f"--input-offset duration D = {duration:g} s must be > 0")
    zero = np.zeros(2)
    return lambda t: volts if start <= t < start + duration else zero


def parse_forces(push: str | None, wheel_force: str | None) -> tuple[tuple, tuple]:
    """``--push`` and ``--wheel-force`` (F N, start s, duration s each) -> two tuples; none: no force
    (the robustness study and ``simulate`` read them alike)."""
    return (tuple(parse_vector(push, 3, "--push")) if push else (0.0, 1.0, 0.1),
            tuple(parse_vector(wheel_force, 3, "--wheel-force")) if wheel_force else (0.0, 0.0, math.inf))


def parse_noise(text: str | None) -> tuple:
    """``--noise``: six non-negative standard deviations (SI units, state order); none: zeros."""
    import numpy as np
    if not text:
        return (0.0,) * 6
    noise = parse_vector(text, 6, "--noise")
    if np.any(noise < 0):
        raise InputError(f"--noise must be 6 non-negative standard deviations, got {text!r}")
    return tuple(noise)


V_REF_HELP = ("forward-speed command, m/s: a constant, or a schedule file (TOML arrays t, v, w or CSV rows "
              "t,v,w; linear between points, a step is two rows at one time) that also sets the yaw rate")
W_REF_HELP = "yaw-rate command, rad/s (> 0 turns left): a constant, or a schedule file (see --v-ref)"


def parse_commands(v_text: str | None, w_text: str | None):
    """``--v-ref`` and ``--yaw-rate-ref`` -> ``(v_ref, yaw_rate_ref, schedule path or None)``.

    Each is a constant (m/s, rad/s) or a schedule file (TOML or CSV of time s, v m/s, w rad/s;
    :func:`twip_codegen.sim.reference.load_schedule`).  A file given to one option sets both commands
    from its columns unless the other option is given too.  ``(None, None, None)`` if neither.
    """
    from ..sim.reference import load_schedule
    values, schedule = {}, None
    for key, text, option, unit in (("v", v_text, "--v-ref", "m/s"), ("w", w_text, "--yaw-rate-ref", "rad/s")):
        if text is None:
            continue
        try:
            number = float(text)
        except ValueError:
            number = None
        if number is not None:
            if not math.isfinite(number):
                raise InputError(f"{option} = {text} must be a finite number in {unit}, or a schedule file")
            values[key] = number
            continue
        loaded = load_schedule(text)
        values[key] = loaded.column(key)
        schedule = schedule or (text, loaded)
    if schedule is not None:
        for key in ("v", "w"):
            values.setdefault(key, schedule[1].column(key))
    return values.get("v"), values.get("w"), (schedule[0] if schedule else None)


def report_schedule(v_text: str | None, w_text: str | None, t_end: float):
    """The report's driving commands as a Schedule (None: the figure-eight); constants hold for t_end."""
    from ..sim.reference import combine_commands, load_schedule
    if v_text is None and w_text is None:
        return None
    v, w, path = parse_commands(v_text, w_text)
    if path is not None and v_text in (None, path) and w_text in (None, path):
        return load_schedule(path)
    def given(text):          # a number (checked by parse_commands), a schedule file or None
        if text is None:
            return None
        try:
            return float(text)
        except ValueError:
            return load_schedule(text)
    return combine_commands(given(v_text), given(w_text), t_end)      # the points of both files


def _build_controller(name: str, plant, surface: str, dt: float, u_max: float | None = None):
    from ..control import DesignOptions, build
    return build(name, plant, DesignOptions(surface=surface, dt=dt, u_max=u_max))


def cmd_design(args) -> int:
    from ..control import SlidingMode
    from ..control.surface_file import write_surface
    from ..core.jsonio import json_safe
    from ..model.plant import Plant
    from ..studies.robustness import load_distributions
    if args.spread is not None and args.distribution:
        raise InputError("give --spread (one box for every parameter) or --distribution FILE, not both")
    distributions = load_distributions(args.distribution) if args.distribution else None
    if args.out:
        files.output_file(args.out, "--out")      # before the design, not after it
    spread = DEFAULT_SPREAD if args.spread is None else args.spread
    x0 = parse_vector(args.x0, 6, "--x0")
    plant = Plant(args.robot, "physics-linear")
    args.progress.stage(f"robust design over the +-{spread:g} box at {args.rate:g} Hz" if not distributions
                        else f"robust design over the box of {args.distribution} at {args.rate:g} Hz")
    ctrl = SlidingMode.robust(plant, spread=spread, distributions=distributions, rate=args.rate,
                              voltage_limit=args.voltage_limit, x0=x0,
                              sampled=args.equivalent_control == "sampled")
    report = ctrl.design_report.summary()
    report["robot"] = plant.robot.name
    from ..control.smc_design import check_design
    args.progress.stage("checking the design on fresh robots")
    check = check_design(plant, ctrl.design_report, x0=x0)
    args.progress.done()
    report["check"] = check
    if args.out:
        lines = [f"Robust sliding-mode surface for robot {plant.robot.name}, written by twip design",
                 f"box: {'+-' + format(spread, 'g') if not distributions else args.distribution}, "
                 f"{args.rate:g} Hz, {report['equivalent_control']} equivalent control",
                 f"poles {_poles_text(ctrl.design_report.poles)}, yaw {report['yaw_pole']:.4g} 1/s; "
                 f"input gain G in [{report['gain_range'][0]:.3g}, {report['gain_range'][1]:.3g}]",
                 f"mismatch bound {report['mismatch_bound']:.4g} /s, margin {report['margin']:g}; "
                 f"voltage needed {report['voltage_needed']:.3g} V of {report['voltage_limit']:g} V"]
        write_surface(args.out, ctrl, "\n".join(lines))
    if args.json:
        print(json.dumps(json_safe(report)))
        if args.out:
            _wrote(args, f"{args.out}; use it with --surface {args.out}")
        return 0
    d = ctrl.design_report
    print(f"robust sliding-mode design for robot {plant.robot.name} at {args.rate:g} Hz "
          f"({report['equivalent_control']} equivalent control)")
    print(f"  box                  {', '.join(f'{k} +-{v:g}' for k, v in d.box.items())}")
    print(f"  robots evaluated     {d.robots} (nominal, corners, random)")
    print(f"  sliding poles        {_poles_text(d.poles)} 1/s, yaw {d.yaw_pole:.4g} 1/s")
    print(f"  sampled poles (s)    {_poles_text(d.sampled_poles_s)} 1/s")
    print(f"  input gain G range   [{d.gain_range[0]:.4g}, {d.gain_range[1]:.4g}]")
    print(f"  mismatch bound       {d.mismatch_bound:.4g} sigma-units/s (max |Delta|/G)")
    print(f"  reaching gain        {d.reaching_gain:.4g} (= {d.margin:g} x bound)")
    print(f"  boundary layer       {d.boundary_layer:.4g} (dt G_max k / phi = {d.rate_rule():.3g} < 2)")
    print(f"  voltage needed       {d.voltage_needed:.3g} V of {d.voltage_limit:g} V")
    print(f"checked: {check['rule']}")
    print(f"  stayed up            {check['stayed_up']} of {check['runs']} runs; angle settled in {check['settled']}")
    print(f"  reaching condition   held for {check['reaching_held']} of {check['robots']} fresh robots "
          f"(worst max |Delta|/G = {check['worst_ratio']:.3g} k)")
    if args.out:
        print(f"wrote {args.out}; use it with --surface {args.out}")
    return 0


def _poles_text(poles) -> str:
    import numpy as np
    return ", ".join(f"{z.real:.4g}{z.imag:+.4g}j" if abs(z.imag) > 1e-9 else f"{z.real:.4g}"
                     for z in np.asarray(poles, complex))


def _lean_and_path(res, model: str) -> dict:
    """``peak_lean`` (max |theta_p| over the run, rad, up to a fall) and, for ``physics-3d``,
    ``path``: the axle midpoint on the floor, ``x``/``y`` in m from (0, 0) by quadrature of
    ``Xr_dot`` along the heading ``delta`` (:func:`twip_codegen.sim.animation.planar_path`)."""
    import numpy as np

    from ..sim.animation import planar_path
    ok = np.all(np.isfinite(res.x), axis=1)
    out = {"peak_lean": float(np.max(np.abs(res.x[ok, 2]))) if ok.any() else None}
    if model == "physics-3d":
        px, py = planar_path(res.t[ok], res.x[ok])
        out["path"] = {"x": px, "y": py, "unit": "m"}
    return out


def _layer(ctrl) -> float | None:
    """The boundary layer of a law that has one (smc, ismc), else None."""
    law = ctrl.law()
    return float(law.boundary_layer) if "boundary_layer" in law.constants else None


def cmd_simulate(args) -> int:
    import numpy as np

    from ..model.plant import Plant
    from ..sim.driving import tracking_metrics
    from ..sim.metrics import outside_layer_fraction, response_metrics
    from ..sim.simulate import simulate
    from ..studies.sensor_run import resolve_sensors
    x0 = parse_vector(args.x0, 6, "--x0")
    sensors = resolve_sensors(args)                 # --sensors, --sensor; sets args.dt when not given
    n_steps = checks.control_steps(args.t_end, args.dt, "--t-end", "--dt")
    from ..core.resources import simulate_memory
    commands = args.v_ref is not None or args.yaw_rate_ref is not None
    checks.memory(simulate_memory(n_steps, args.json, commands, args.model),
                  f"twip simulate of {n_steps} steps" + (" with --json" if args.json else ""),
                  "shorten --t-end, lengthen --dt" + (", or write --csv instead of --json" if args.json else ""))
    v_ref, w_ref, schedule = parse_commands(args.v_ref, args.yaw_rate_ref)     # before the design
    after = checks.real(args.tracking_after, "--tracking-after", "s", minimum=0.0)
    for option, path in (("--csv", args.csv), ("--mat", args.mat)):
        if path:
            files.output_file(path, option)        # every output before the work, not after it
    plant = Plant(args.robot, model=args.model)
    design = Plant(plant.robot, "physics-linear" if not plant.linear else args.model)
    if not (np.isfinite(args.dt) and args.dt > 0):
        raise InputError(f"--dt = {args.dt} s must be a positive number")
    from ..studies.robustness import disturbance_forces
    push, wheel_force = parse_forces(args.push, args.wheel_force)
    noise_std = parse_noise(args.noise)
    u_max = None if args.voltage_limit is None else checks.real(args.voltage_limit, "--voltage-limit", "V",
                                                                 finite=False)
    if u_max is not None and not u_max > 0:
        raise InputError(f"--voltage-limit = {u_max:g} V must be > 0")
    ctrl = _build_controller(args.controller, design, args.surface, args.dt, u_max)
    t = np.arange(n_steps + 1) * args.dt
    forces = disturbance_forces(push, wheel_force, t)
    if sensors is not None:
        if forces.any() or any(noise_std) or args.substeps is not None:
            raise InputError("--push, --wheel-force, --noise and --substeps act on the full-state simulation; "
                             "with --sensors the sensors' own noise and drift apply: leave them out")
        from ..studies.sensor_run import run_sensors
        res, sensor_info = run_sensors(args, plant, ctrl, x0, sensors, parse_input_offset(args.input_offset),
                                       v_ref, w_ref)
    else:
        sensor_info = None
        noise = (np.random.default_rng(args.seed).standard_normal((1, n_steps, 6)) * np.asarray(noise_std)
                 if any(noise_std) else None)
        res = simulate(plant, ctrl, x0, t_end=args.t_end, dt=args.dt, substeps=args.substeps,
                       disturbance=forces if forces.any() else None, noise=noise,
                       input_offset=parse_input_offset(args.input_offset), v_ref=v_ref, yaw_rate_ref=w_ref)
    metrics = response_metrics(res)
    tracking = tracking_metrics(res, after) if res.reference is not None else None
    outcome = _outcome(res)
    if args.csv:
        header = "t," + ",".join(STATE_NAMES) + ",V_L,V_R,sigma_1,sigma_2"
        table = np.column_stack([res.t, res.x, res.u, res.sigma])
        with files.atomic_file(args.csv, "--csv") as tmp:
            np.savetxt(tmp, table, delimiter=",", header=header, comments="", fmt="%.10g")
    if args.mat:
        from ..sim.interop import save_mat
        save_mat(args.mat, results={"result": res}, plants={"design_model": design},
                 controllers={"controller": ctrl})
    for path, what in ((args.csv, "t, x, u, sigma (CSV)"), (args.mat, "the result, A/B/E and the law (MATLAB)")):
        if path:
            _wrote(args, f"{path}: {what}")
    if args.json:
        summary = ctrl.summary()
        controller = {"name": ctrl.name, "C": summary.get("C"),
                      "reaching_gain": summary.get("reaching_gain"),
                      "boundary_layer": summary.get("boundary_layer"), "K": summary.get("K"),
                      "A": summary.get("A"), "B": summary.get("B"),
                      "voltage_limit": summary.get("voltage_limit"), **summary}
        print(_json({
            "t": res.t, "x": res.x, "u": res.u, "sigma": res.sigma, "fell": res.fell,
            "fall_time": res.fall_time, "status": res.status, **outcome, "metrics": metrics,
            "final": {"Xr": res.x[-1, 0], "theta_p": res.x[-1, 2], "delta": res.x[-1, 4]},
            "model": args.model, **_lean_and_path(res, args.model),
            "controller": controller,
            **({"reference": {"v_ref": args.v_ref, "yaw_rate_ref": args.yaw_rate_ref, "schedule": schedule,
                              "x_ref": res.reference[:, :6], "u_ff": res.reference[:, 6:]},
                "tracking": tracking} if tracking is not None else {}),
            "sliding": {"eigenvalues": list(getattr(ctrl, "eigenvalues", [])),
                        "stable": bool(getattr(ctrl, "stable", False)),
                        "reaching": ctrl.reaching() if hasattr(ctrl, "reaching") else None,
                        "boundary_layer": _layer(ctrl),
                        "outside_layer_fraction": outside_layer_fraction(res.sigma, _layer(ctrl))},
            **({"sensors": sensor_info} if sensor_info is not None else {})}))
        return 0
    print(f"robot {plant.robot.name}, plant {args.model}, controller {ctrl.name}, "
          f"{args.t_end:g} s at dt = {args.dt:g} s")
    if outcome["outcome"] == "diverged":
        print(f"the simulation diverged at t = {res.fall_time:.3f} s: a numeric blow-up, not a fall "
              f"(the state became non-finite, or RK4 with {res.substeps} substeps is unstable for this "
              "robot: leave --substeps at its default)")
    elif res.fell:
        print(f"the robot fell at t = {res.fall_time:.3f} s")
    if outcome["controller_status"]:
        print(f"the controller met a non-finite measurement and applied 0 V "
              f"(status {outcome['controller_status']})")
    for key, value in metrics.items():
        print(f"  {key:24s} {value}")
    if sensor_info is not None:
        from ..studies.sensor_run import print_sensor_info
        print_sensor_info(sensor_info)
    extra = _lean_and_path(res, args.model)
    print(f"  {'peak_lean':24s} {extra['peak_lean']}")
    if "path" in extra:
        print(f"  {'floor position (m)':24s} x = {extra['path']['x'][-1]:.4g}, y = {extra['path']['y'][-1]:.4g}")
    if tracking is not None:
        print(f"tracking from {after:g} s on:")
        for key, value in tracking.items():
            print(f"  {key:24s} {value}")
    return 0


def cmd_report(args) -> int:
    from pathlib import Path

    from ..model.robot import load_robot
    from ..studies.report import report_files, report_memory, table_text, write_report
    x0 = parse_vector(args.x0, 6, "--x0")
    n_steps = checks.control_steps(args.t_end, args.dt, "--t-end", "--dt")
    checks.memory(report_memory(n_steps), f"twip report with {n_steps} steps per run",
                  "shorten --t-end or lengthen --dt")
    robot = load_robot(args.robot)
    schedule = report_schedule(args.v_ref, args.yaw_rate_ref, args.t_end)
    files.output_folder(args.out, "--out", owned=report_files(), force=args.force)
    data = write_report(robot, Path(args.out), tuple(x0), args.t_end, args.dt,
                        input_offset=parse_input_offset(args.input_offset), surface=args.surface,
                        model=args.model, schedule=schedule, progress=args.progress)
    args.progress.done()
    print(table_text(data))
    print(f"wrote {args.out}/report.md, report.json and figures")
    return 0


def cmd_export(args) -> int:
    from pathlib import Path

    import numpy as np

    from ..firmware.export import budget, export
    from ..model.plant import Plant
    x0 = parse_vector(args.x0, 6, "--x0")
    files.output_folder(args.out, "--out")          # new or empty, checked before the work
    plant = Plant(args.robot, "physics-linear")
    if args.api == "nxtosek":
        return export_nxtosek_cli(args, plant)
    if args.sensors is not None:
        raise InputError(f"--sensors {args.sensors} is for --api nxtosek (the firmware bundle runs the "
                         "full-state law); leave it out or add --api nxtosek")
    if args.rate is None:
        args.rate = DEFAULT_RATE
    if not (np.isfinite(args.rate) and args.rate > 0):
        raise InputError(f"--rate = {args.rate:g} Hz must be a multiple of 100 Hz between 100 and 100000")
    args.progress.stage(f"designing {args.controller} at {args.rate:g} Hz")
    ctrl = _build_controller(args.controller, plant, args.surface, 1.0 / args.rate)
    args.progress.stage("writing the bundle and the host's reference run")
    data = export(plant.robot, ctrl, Path(args.out), precision=args.precision, rate=args.rate,
                  x0=x0, t_end=args.t_end, surface=args.surface, model=args.model)
    if not getattr(ctrl, "stable", True):
        print(f"twip export: warning: the controller's design dynamics are unstable "
              f"(eigenvalues {', '.join(f'{z:.3g}' for z in ctrl.eigenvalues)}); the robot stays up "
              f"for the {args.t_end:g} s of the built-in test only", file=sys.stderr)
    print(f"wrote {args.out}/: {data['precision']} controller at {data['rate_hz']:g} Hz, "
          f"{data['n_steps']} steps; try: make -C {args.out} run check")
    if args.report:
        args.progress.stage("building for the Cortex-M4F and counting instructions under QEMU")
        figures = budget(Path(args.out))
        data["budget"] = figures
        files.write_text(Path(args.out) / "manifest.json", _json(data, indent=2) + "\n")
        for part, f in figures.items():
            print(f"{part:11s} .text {f['text']:6d} B  .data {f['data']:4d} B  .bss {f['bss']:4d} B  "
                  f"stack <= {f['stack_upper_bound']:4d} B  {f['instructions_per_call']:8.1f} instructions/call")
    args.progress.done()
    return 0


def export_nxtosek_cli(args, plant) -> int:
    """``twip export --api nxtosek``: the drop-in folder, and with ``--report`` its budget."""
    import json
    from pathlib import Path

    from ..core.errors import InputError
    from ..firmware.export_nxtosek import budget_nxtosek, export_nxtosek
    from ..model.plant import Plant
    from ..model.robot import load_robot
    from ..sim.sensors import load_sensors
    if args.precision != "float":
        raise InputError("--api nxtosek is float only (nxtOSEK's interface is float); leave out --precision")
    name = args.sensors or "nxt"                     # the drop-in's default: the NXT's sensors
    model = load_sensors(name, load_robot(args.robot) if name == "robot" else None)
    if model is None:
        raise InputError("--api nxtosek needs a sensor model (--sensors nxt, robot or FILE), not ideal")
    if args.rate is not None and abs(args.rate * model.period - 1) > 1e-9:
        raise InputError(f"--rate = {args.rate:g} Hz differs from the sensors' period {model.period:g} s; "
                         "leave out --rate or set period in [sensors]")
    from ..control import DesignOptions, build
    from ..sim.sensors import simulate_sensors
    surface = "robust" if args.surface is None else args.surface
    ctrl = build(args.controller, plant, DesignOptions(surface=surface, dt=model.period))
    x0 = parse_vector(args.x0, 6, "--x0")
    check = simulate_sensors(Plant(plant.robot, "physics"), ctrl, x0, model, t_end=args.t_end)
    if check.result.fell:
        raise InputError(f"the host's sensor-level closed loop falls at t = {check.result.fall_time:.3f} s "
                         f"with controller {args.controller} (surface {surface}) and sensors {model.name}; "
                         "the folder would not balance the robot")
    data = export_nxtosek(plant.robot, ctrl, Path(args.out), model)
    print(f"wrote {args.out}/: balancer.h, balancer.c and {len(data['files']) - 2} generated files for "
          f"controller {data['controller']} ({data['algorithm']}) at {1000 * model.period:g} ms; "
          f"cmd_forward 100 = {data['speed_gain']:.4g} m/s, cmd_turn 100 = {data['turn_gain']:.4g} rad/s right")
    if args.report:
        b = budget_nxtosek(Path(args.out))
        print(f"balance_control (Cortex-M4F, -O2): .text {b['text']} B  .data {b['data']} B  .bss {b['bss']} B  "
              f"stack <= {b['stack_upper_bound']} B; calls {', '.join(b['undefined_symbols']) or 'none'}")
        print(json.dumps(b))
    return 0


def cmd_margins(args) -> int:
    from ..studies.margins import margins, margins_text
    from ..studies.sensor_run import resolve_sensors
    given_dt = args.dt
    sensors = resolve_sensors(args)                 # --sensors, --sensor; sets args.dt when not given
    checks.control_steps(1.0, args.dt, "1 s", "--dt")
    if args.voltage_limit is not None and not (math.isfinite(args.voltage_limit) and args.voltage_limit > 0):
        raise InputError(f"--voltage-limit = {args.voltage_limit:g} V must be a positive number")
    data = margins(args.robot, args.controller, args.surface, given_dt if sensors is not None else args.dt,
                   args.voltage_limit, progress=args.progress.enabled, sensors=sensors,
                   seed=args.seed)
    print(_json(data) if args.json else margins_text(data))
    return 0


def _offset_tuple(text: str | None) -> tuple:
    """``--input-offset`` for the robustness study: (VL, VR, T)."""
    if not text:
        return (0.0, 0.0, 0.0)
    parse_input_offset(text)   # the checks and messages
    if len(text.split(",")) == 4:
        raise InputError(f"--input-offset of the robustness study is VL,VR[,T] (a step), got {text!r}")
    values = [float(v) for v in text.split(",")]
    return tuple(values + [0.0] * (3 - len(values)))


def cmd_robustness(args) -> int:
    from pathlib import Path

    from ..model.robot import load_robot
    from ..studies.robustness import ROBUSTNESS_FILES, Study, histograms, load_distributions, run_study, summary_table
    robot = load_robot(args.robot)
    from ..sim.sensors import load_sensors
    sensors = load_sensors(args.sensors, robot)
    if sensors is not None and any(parse_noise(args.noise)):
        raise InputError("--noise is noise on the state; at the sensor level (--sensors) the sensors' own "
                         "noise applies (gyro_noise in [sensors]): leave out --noise")
    if args.rate is None:
        args.rate = 1.0 / sensors.period if sensors is not None else DEFAULT_RATE
    if args.workers is not None and args.scheduler is not None:
        raise InputError("give --workers (a local Dask cluster) or --scheduler (an existing one), not both")
    if args.out:
        files.output_folder(args.out, "--out", owned=ROBUSTNESS_FILES, force=args.force)
    study = Study(
        samples=args.samples, spread=args.spread, seed=args.seed,
        distributions=load_distributions(args.distribution) if args.distribution else {},
        x0=tuple(parse_vector(args.x0, 6, "--x0")), t_end=args.t_end, rate=args.rate,
        voltage_limit=args.voltage_limit if args.voltage_limit is not None else robot.voltage_limit,
        push=parse_forces(args.push, args.wheel_force)[0], wheel_force=parse_forces(args.push, args.wheel_force)[1],
        noise=parse_noise(args.noise), settle_within=args.settle_within,
        input_offset=_offset_tuple(args.input_offset),
        smc_reaching_gain=args.reaching_gain, smc_boundary_layer=args.boundary_layer,
        surface=args.surface, model=args.model, sensors=None if sensors is None else args.sensors)
    data = run_study(robot, study, workers=args.workers, scheduler=args.scheduler, progress=args.progress)
    if args.out:
        from ..core.background import start
        with files.atomic_folder(Path(args.out)) as out:
            figures = start(histograms, data, out)     # in a forked child while the JSON is written
            try:
                (out / "robustness.json").write_text(_json(data, indent=1) + "\n")
                (out / "robustness.md").write_text(
                    "# Robustness study\n\n" + summary_table(data) + "\n\n"
                    "![stay-up and settled fractions](fractions.png)\n\n"
                    "![settling time](settling_time.png)\n\n![peak tilt](peak_tilt.png)\n")
            except BaseException:
                figures.cancel()
                raise
            figures.result()
    if args.json:
        print(_json(data))
    else:
        print(summary_table(data))
    if args.out:
        _wrote(args, f"{args.out}/robustness.md, robustness.json and histograms")
    return 0


class _Help(argparse.ArgumentDefaultsHelpFormatter):
    """``--help`` shows each option's default, except where there is none (None, False)."""

    def _get_help_string(self, action):
        if action.default is None or action.default is False:
            return action.help
        return super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (and exit status 2), like every other error."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _Help)
        super().__init__(*args, **kwargs)

    def add_argument(self, *args, **kwargs):
        if kwargs.get("help") is None and kwargs.get("default") not in (None, False):
            kwargs["help"] = "(default: %(default)s)"
        return super().add_argument(*args, **kwargs)

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


OFFSET_HELP = ("VL,VR[,T[,D]]: volts added to the motor voltages after the controller and its "
               "saturation, from T s on (default 0) for D s (default: to the end): a matched disturbance")
SURFACE_HELP = (f"sliding surface of smc, ismc, sta: robust (designed now over +-{DEFAULT_SPREAD * 100:g} %% at the "
                "run's rate and voltage limit), designed (pole placement, the paper's reaching gain), "
                "paper, or a surface file")
PUSH_HELP = "horizontal force on the chassis: F [N], start [s], duration [s] (default none)"
WHEEL_FORCE_HELP = "horizontal force on both wheels (e.g. friction): F [N], start [s], duration [s]"
NOISE_HELP = "sensor noise: standard deviation of each measured state, 6 numbers, SI units (default 0)"


def controller_names() -> tuple:
    from ..control import controller_names as names
    return names()


def controller_help() -> str:
    from ..control import registered
    return "; ".join(f"{name}: {entry.help}" for name, entry in registered().items())


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The command line's parser; ``command="robots"``: that command's alone (it needs neither
    numpy nor the other commands' choices, which load the controllers)."""
    from .. import __version__
    parser = _Parser(prog="twip", description="Two-wheeled inverted pendulum toolkit.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("robots", help="list the robot presets, the robot file's keys, or write a template")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--keys", action="store_true",
                       help="every robot file key: unit, allowed range, default or default rule")
    which.add_argument("--template", action="store_true",
                       help="print a commented robot file (the default robot): twip robots --template > my.toml")
    p.set_defaults(func=cmd_robots)
    if command == "robots":
        return parser
    from ..model.plant import MODELS as PLANT_MODELS
    from ..model.plant import NONLINEAR as NONLINEAR_MODELS
    from ..sim.driving import TRACKING_AFTER

    p = sub.add_parser("linearize", help="print A and B of the linear model")
    p.add_argument("--robot", default="nxtway-gs", help="preset name or TOML file")
    p.add_argument("--model", default="physics", choices=("physics", "paper"))
    p.add_argument("--omega", type=float, default=1.0, help="paper form: x_L = omega x_R")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_linearize)

    p = sub.add_parser("rhs", help="evaluate the compiled nonlinear dynamics x_dot = f(x, u, d)")
    p.add_argument("--robot", default="nxtway-gs", help="preset name or TOML file")
    p.add_argument("--x", required=True, help="state, 6 comma-separated numbers (SI units)")
    p.add_argument("--u", required=True, help="voltages V_L,V_R in V")
    p.add_argument("--d", help="disturbance forces F_L,F_R,F_p in N (default 0)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_rhs)

    p = sub.add_parser("simulate", help="closed-loop simulation in the compiled code")
    p.add_argument("--robot", default="nxtway-gs", help="preset name or TOML file")
    p.add_argument("--model", default="physics", choices=PLANT_MODELS,
                   help="plant: physics (planar), physics-linear, paper, physics-3d (turning couples "
                        "into pitch); controllers are designed on physics-linear for the nonlinear ones")
    p.add_argument("--controller", default="smc", choices=controller_names(),
                   help=controller_help())
    p.add_argument("--surface", default=DEFAULT_SURFACE, help=SURFACE_HELP)
    p.add_argument("--x0", default=X0_TEXT, help="initial state, 6 numbers (SI units)")
    p.add_argument("--t-end", type=float, default=DEFAULT_T_END, help="duration, s")
    p.add_argument("--dt", type=float, default=None,
                   help=f"control period, s (default {DEFAULT_DT:g}, or the sensor model's period with --sensors)")
    p.add_argument("--substeps", type=int, help="RK4 steps per control period (default: stable for "
                   "the plant's fastest eigenvalue, |lambda|max dt / substeps <= 2.5)")
    p.add_argument("--voltage-limit", type=float, help="V (default: the robot's); every law is designed for it")
    p.add_argument("--sensors", default="ideal",
                   help="ideal (the full state), nxt (LEGO NXT: gyro counts, encoders, battery, PWM), "
                        "robot (the robot file's [sensors] table) or a TOML file with [sensors]")
    p.add_argument("--sensor", action="append", metavar="KEY=VALUE",
                   help="override one [sensors] key, e.g. gyro_offset_error=2 (repeatable)")
    p.add_argument("--input-offset", help=OFFSET_HELP)
    p.add_argument("--push", help=PUSH_HELP)
    p.add_argument("--wheel-force", help=WHEEL_FORCE_HELP)
    p.add_argument("--noise", help=NOISE_HELP)
    p.add_argument("--seed", type=int, default=0, help="seed of --noise and of the sensors' noise and drift")
    p.add_argument("--v-ref", help=V_REF_HELP)
    p.add_argument("--yaw-rate-ref", help=W_REF_HELP)
    p.add_argument("--tracking-after", type=float, default=TRACKING_AFTER,
                   help="s: the tracking errors of --json are measured from this time on")
    p.add_argument("--json", action="store_true")
    p.add_argument("--csv", help="write t, x, u, sigma as CSV to this file")
    p.add_argument("--mat", help="write the result, the design model (A, B, E) and the law to this MATLAB .mat file")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("report", help="the paper's Table II and figures for a robot")
    p.add_argument("--robot", default="nxtway-gs", help="preset name or TOML file")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--x0", default=X0_TEXT, help="initial state (default Xr_dot = 0.1 m/s)")
    p.add_argument("--t-end", type=float, default=REPORT_T_END, help="duration, s")
    p.add_argument("--dt", type=float, default=DEFAULT_DT, help="control period, s")
    p.add_argument("--input-offset", help=OFFSET_HELP)
    p.add_argument("--v-ref", help="driving scenario's speed command (default: the figure-eight); " + V_REF_HELP)
    p.add_argument("--yaw-rate-ref", help="driving scenario's yaw-rate command; " + W_REF_HELP)
    p.add_argument("--force", action="store_true",
                   help="write into a non-empty folder that is not an earlier report (replaces only "
                        "the report's own files)")
    p.add_argument("--surface", default=DEFAULT_SURFACE,
                   help="the surface of row smc-robust: robust (designed now) or a surface file")
    p.add_argument("--model", default="physics", choices=NONLINEAR_MODELS,
                   help="the nonlinear plant of Table II and the figures (default: the paper's planar "
                        "comparison); the other plant is physics-linear")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("export", help="a firmware bundle for the QEMU mps2-an386 board (Cortex-M4F)")
    p.add_argument("--robot", default="nxtway-gs", help="preset name or TOML file")
    p.add_argument("--controller", default="smc", choices=controller_names(), help=controller_help())
    p.add_argument("--surface", default=DEFAULT_SURFACE, help=SURFACE_HELP)
    p.add_argument("--precision", default="float", choices=("float", "double"))
    p.add_argument("--rate", type=float, default=None,
                   help=f"controller rate, Hz (default {DEFAULT_RATE:g}, a multiple of 100; --api nxtosek: "
                        "1/period of --sensors)")
    p.add_argument("--api", default="firmware", choices=("firmware", "nxtosek"),
                   help="firmware: the QEMU bundle; nxtosek: balancer.h/.c with nxtOSEK's balance_control, "
                        "a drop-in library (no main)")
    p.add_argument("--sensors", help="--api nxtosek: nxt (default), robot or a TOML file with [sensors]")
    p.add_argument("--x0", default=X0_TEXT, help="initial state of the built-in plant")
    p.add_argument("--t-end", type=float, default=DEFAULT_T_END, help="duration of the built-in test, s")
    p.add_argument("--out", required=True, help="folder to write (new or empty)")
    p.add_argument("--model", default="physics", choices=NONLINEAR_MODELS,
                   help="the plant of the firmware's built-in closed loop (and of the host's reference run)")
    p.add_argument("--report", action="store_true",
                   help="measure code size, stack and instructions (needs the ARM toolchain and QEMU)")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("robustness", help="Monte Carlo over parameters, disturbances, limits, rate, noise")
    p.add_argument("--robot", default="nxtway-gs", help="preset name or TOML file")
    p.add_argument("--samples", type=int, default=1000, help="number of sampled robots")
    p.add_argument("--spread", type=float, default=DEFAULT_SPREAD,
                   help="each parameter scaled by 1 +- spread (uniform); also the robust surface's box")
    p.add_argument("--distribution", help="TOML: [key] spread = s (uniform) or sigma = s (normal, relative)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, help="run on a local Dask cluster of this many workers")
    p.add_argument("--scheduler", help="address of an existing Dask scheduler")
    p.add_argument("--x0", default=X0_TEXT, help="initial state, SI units")
    p.add_argument("--t-end", type=float, default=DEFAULT_T_END, help="duration, s")
    p.add_argument("--rate", type=float, default=None,
                   help=f"controller rate, Hz (default {DEFAULT_RATE:g}, or 1/period of --sensors)")
    p.add_argument("--sensors", default="ideal",
                   help="ideal (the state, with --noise), nxt, robot or a TOML file with [sensors]: "
                        "each robot's gyro offset error, drift, noise and battery are sampled too")
    p.add_argument("--voltage-limit", type=float, help="V (default: the robot's); every law is designed for it")
    p.add_argument("--push", help=PUSH_HELP)
    p.add_argument("--wheel-force", help=WHEEL_FORCE_HELP)
    p.add_argument("--noise", help=NOISE_HELP)
    p.add_argument("--settle-within", type=float, default=10.0, help="s")
    p.add_argument("--input-offset", help=OFFSET_HELP)
    p.add_argument("--reaching-gain", type=float, default=DEFAULT_REACHING_GAIN,
                   help="designed SMC reaching gain (the paper's rho), sigma-units/s")
    p.add_argument("--boundary-layer", type=float, default=DEFAULT_BOUNDARY_LAYER,
                   help="designed SMC boundary layer (the paper's delta), sigma-units")
    p.add_argument("--surface", default=DEFAULT_SURFACE,
                   help="the surface of row smc-robust: robust (designed now over the study's box, rate "
                        "and voltage limit) or a surface file")
    p.add_argument("--model", default="physics", choices=NONLINEAR_MODELS,
                   help="the sampled robots' plant (controllers are designed on physics-linear)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--out", help="folder for robustness.md, robustness.json and histograms")
    p.add_argument("--force", action="store_true",
                   help="write into a non-empty --out folder that is not an earlier study")
    p.set_defaults(func=cmd_robustness)

    p = sub.add_parser("design", help="robust sliding-mode design for sampled control over a parameter box")
    p.add_argument("--robot", default="nxtway-gs", help="preset name or TOML file")
    p.add_argument("--spread", type=float, help=f"each parameter in 1 +- spread (default {DEFAULT_SPREAD:g})")
    p.add_argument("--distribution", help="TOML: [key] spread = s or sigma = s (box +-3 sigma)")
    p.add_argument("--rate", type=float, default=DEFAULT_RATE, help="controller rate, Hz")
    p.add_argument("--voltage-limit", type=float, help="V (default: the robot's); every law is designed for it")
    p.add_argument("--x0", default=X0_TEXT, help="initial state of the nominal response, SI units")
    p.add_argument("--equivalent-control", default="sampled", choices=("sampled", "continuous"),
                   help="sampled (exact through the zero-order hold) or the continuous eq. (19)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--out", help="write a surface file (TOML) that --surface FILE loads")
    p.set_defaults(func=cmd_design)

    p = sub.add_parser("margins", help="the largest step and pulse offset, push, initial tilt and speed "
                                       "a controller holds (bisection)")
    p.add_argument("--robot", default="nxtway-gs", help="preset name or TOML file")
    p.add_argument("--controller", default="smc", choices=controller_names(), help=controller_help())
    p.add_argument("--surface", default=DEFAULT_SURFACE, help=SURFACE_HELP)
    p.add_argument("--dt", type=float, default=None,
                   help=f"control period, s (default {DEFAULT_DT:g}, or the sensor model's period with --sensors)")
    p.add_argument("--voltage-limit", type=float, help="V (default: the robot's); every law is designed for it")
    p.add_argument("--sensors", default="ideal",
                   help="ideal (the full state), nxt (LEGO NXT: gyro counts, encoders, battery, PWM), "
                        "robot (the robot file's [sensors] table) or a TOML file with [sensors]")
    p.add_argument("--sensor", action="append", metavar="KEY=VALUE",
                   help="override one [sensors] key, e.g. gyro_offset_error=2 (repeatable)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sensors' noise and drift")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_margins)

    p = sub.add_parser("errata", help="where the printed paper disagrees with the derivation")
    p.add_argument("--json", action="store_true")
    p.add_argument("--full", action="store_true", help="print ERRATA.md: every erratum with its evidence")
    p.set_defaults(func=cmd_errata)

    p = sub.add_parser("model", help="print MODEL.md: the equations of every model, as derived")
    p.set_defaults(func=cmd_model)
    return parser


def first_build_notice(progress) -> None:
    """Say so before the runtime library is compiled (first use: 7-11 s, more under load)."""
    if not progress.enabled:
        return
    from ..model.native import library_path
    try:
        missing = not library_path().exists()
    except Exception:                              # a broken tree: the command itself reports it
        return
    if missing:
        progress.stage("compiling the generated C once (first use; later runs load the cached library)")


def main(argv: list[str] | None = None) -> int:
    """Run one command; returns the exit status (0, 2 on bad input, 128 + the signal number when
    interrupted: 130 for Ctrl-C, 143 for SIGTERM)."""
    argv = _join_negative_vectors(list(sys.argv[1:] if argv is None else argv))
    parser = build_parser(argv[0] if argv[:1] == ["robots"] else None)
    args = parser.parse_args(argv)
    from ..core.progress import for_command
    args.progress = for_command(args)       # stderr, quiet with --json or when not a terminal
    with files.signals_as_exceptions():
        try:
            if args.command not in ("robots", "errata", "model"):
                first_build_notice(args.progress)
            return args.func(args)
        except TwipError as err:
            print(f"twip {args.command}: error: {err}", file=sys.stderr)
            return 2
        except BrokenPipeError:
            return 0
        except KeyboardInterrupt as err:
            return _interrupted(args.command, err)
        except Exception as err:
            # A signal during the import of a C extension surfaces as an ImportError caused by it.
            cause = err
            while cause is not None and not isinstance(cause, KeyboardInterrupt):
                cause = cause.__cause__ or cause.__context__
            if cause is not None:
                return _interrupted(args.command, cause)
            if isinstance(err, OSError):
                return _os_error(args.command, err)
            if isinstance(err, MemoryError):     # the estimates should refuse first
                print(f"twip {args.command}: error: out of memory; try a shorter --t-end, a longer "
                      "--dt or fewer --samples", file=sys.stderr)
                return 2
            raise


def _interrupted(command: str, err: KeyboardInterrupt) -> int:
    signum = getattr(err, "signum", 2)
    print(f"twip {command}: interrupted ({'Ctrl-C' if signum == 2 else err}); "
          "no partial output was left", file=sys.stderr)
    return 128 + signum


def _os_error(command: str, err: OSError) -> int:
    """A file error no check foresaw: still one line."""
    where = f": {err.filename}" if err.filename else ""
    print(f"twip {command}: error: {(err.strerror or str(err)).lower()}{where}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
