"""``twip identify``: a robot file from logs of its balancer (:func:`twip_codegen.identify.pipeline.identify`)."""

from __future__ import annotations

from .output import wrote

__all__ = ["cmd_identify", "distribution_path"]


def distribution_path(out: str) -> str:
    """Where the uncertainty goes beside ``--out robot.toml``: ``robot.uncertainty.toml``."""
    from pathlib import Path
    path = Path(out)
    return str(path.with_name(path.stem + ".uncertainty.toml"))


def cmd_identify(args) -> int:
    from pathlib import Path

    from ..core import files
    from ..core.jsonio import dumps
    from ..identify import identify, read_log
    from ..identify.robot_file import distribution_text, robot_text
    from ..model.robot import load_robot
    from ..sim.sensor_model import load_sensors
    base = load_robot(args.robot)
    sensors = load_sensors(args.sensors, base)
    if sensors is None:
        from ..core.errors import InputError
        raise InputError("--sensors ideal has no readings to identify from: give nxt, robot or a [sensors] file")
    out = files.output_file(args.out, "--out")              # every output before the work
    uncertainty = distribution_path(args.out)
    files.output_file(uncertainty, "--out (its .uncertainty.toml)")
    logs = [read_log(path, sensors.pwm_max) for path in args.log]
    holdout = [read_log(path, sensors.pwm_max) for path in (args.holdout or [])]
    result = identify(base, logs, sensors, controller=args.controller, holdout=holdout,
                      measured=tuple(args.measured or ()))
    name = Path(args.out).stem
    with files.atomic_file(uncertainty, "--out") as tmp:
        Path(tmp).write_text(distribution_text(result), encoding="utf-8")
    with files.atomic_file(out, "--out") as tmp:
        Path(tmp).write_text(robot_text(result, name, uncertainty), encoding="utf-8")
    wrote(args, f"{out}: the identified robot (twip design --robot {out})")
    wrote(args, f"{uncertainty}: its uncertainty (twip design --distribution {uncertainty})")
    summary = result.summary()
    if args.json:
        print(dumps(summary))
        return 0
    print_identification(summary)
    return 0


def print_identification(s: dict) -> None:
    """An identification's summary as text."""
    pole = s["unstable_pole"]
    print(f"base {s['base']}, {len(s['logs'])} log(s); IPOPT {s['solver']['status']} in "
          f"{s['solver']['iterations']} iterations")
    for i, match in enumerate(s["replay_match"]):
        note = "" if match > 0.9 else "  (the log's PWM is not this balancer's: check --controller and --sensors)"
        print(f"  log {s['logs'][i]}: the balancer fed its readings gives its PWM in {match:.1%} of the rows{note}")
    print("estimates (relative std from the Fisher information):")
    for key, e in s["estimates"].items():
        print(f"  {key:22s} {e['value']:.5g}  ({e['factor']:.4g} x base, std {e['relative_std']:.2%})")
    print(f"kept at the base's values (the logs cannot separate them): {', '.join(s['fixed_at_base'])}")
    for pair in s["trade_offs"]:
        print(f"  trade off: {pair['pair'][0]} and {pair['pair'][1]} (correlation {pair['correlation']:+.3f})")
    print(f"unstable pole {pole['identified']:.4g} 1/s (base {pole['base']:.4g} 1/s); gyro offset "
          + ", ".join(f"{b:.2f}" for b in s["gyro_offsets"]) + " counts; residual rms gyro "
          f"{s['residual_rms']['gyro']:.3g}, encoders {s['residual_rms']['count']:.3g} counts")
    for h in s["holdout"]:
        idf, base = h["nrmse"]["identified"], h["nrmse"]["base"]
        cells = ", ".join(f"{k} {idf[k]:.3g} (base {base[k]:.3g})" for k in idf if idf[k] is not None)
        print(f"held-out {h['log']}: NRMSE {cells}")
