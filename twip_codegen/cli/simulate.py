"""``twip simulate``: its options as a :class:`~twip_codegen.sim.requests.SimulateRequest`, one
run (:func:`twip_codegen.control.requests.run_simulate`), and the outcome as JSON or text."""

from __future__ import annotations

from .output import quantity, value_lines, wrote

__all__ = ["cmd_simulate", "simulate_request", "print_sensor_info", "write_balancer_log", "series_notice",
           "record_notice", "check_plot_file", "write_plot"]

#: options of ``simulate`` whose request field has another name
_RENAMED = {"json_output": "json"}


def simulate_request(args):
    """The request of a parsed ``twip simulate`` command line (option texts as given)."""
    from dataclasses import fields

    from ..sim.requests import SimulateRequest
    return SimulateRequest(**{f.name: getattr(args, _RENAMED.get(f.name, f.name)) for f in fields(SimulateRequest)})


def cmd_simulate(args) -> int:
    from ..control.requests import run_simulate
    log_out = getattr(args, "log_out", None)
    if log_out:
        from ..core import files
        from ..core.errors import InputError
        if args.sensors in (None, "ideal"):
            raise InputError("--log-out writes the balancer's readings: add --sensors nxt, robot or FILE")
        files.output_file(log_out, "--log-out")            # before the work, not after it
    plot = getattr(args, "plot", None)
    if plot:
        check_plot_file(plot)
    request = simulate_request(args)
    record_notice(request)
    out = run_simulate(request)
    if plot:
        write_plot(out, plot)
        out.written.append((plot, "the run's figure (Result.plot())"))
    if log_out:
        write_balancer_log(out, log_out)
        out.written.append((log_out, "the balancer's log (twip identify --log)"))
    for path, what in out.written:
        wrote(args, f"{path}: {what}")
    if args.json:
        series = not getattr(args, "no_series", False)
        if series:
            series_notice(out)
        print(out.to_json(series))
        return 0
    print_simulation(out)
    return 0


def check_plot_file(path: str) -> None:
    """Refuse ``--plot FILE`` before the run: not a ``.png`` name, matplotlib missing, or a place
    that cannot be written (one line each, exit status 2)."""
    from pathlib import Path

    from ..core import files
    from ..core.errors import InputError
    from ..core.extras import require
    if Path(path).suffix.lower() != ".png":
        raise InputError(f"--plot {path}: the figure is a PNG; give a file name ending in .png")
    require("matplotlib.figure", "--plot")
    files.output_file(path, "--plot")


def write_plot(out, path: str) -> None:
    """The run's :meth:`~twip_codegen.sim.simulate.Result.plot` (with the voltage limit) as a PNG,
    written atomically (nothing is left half-written)."""
    from ..core import files
    res = out.result
    fig = res.plot(u_max=out.controller.u_max,
                   title=f"{out.plant.robot.name}, plant {out.request.model}, controller {out.controller.name}")
    with files.atomic_file(path, "--plot", suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")


def write_balancer_log(out, path: str) -> None:
    """The sensor-level run of ``out`` as a balancer log (:func:`twip_codegen.identify.log.log_from_run`)."""
    from ..identify.log import log_from_run, write_log
    from ..sim.reference import command_samples
    from ..sim.requests import parse_commands
    req = out.request
    v_ref, w_ref, _ = parse_commands(*(None if v is None else str(v) for v in (req.v_ref, req.yaw_rate_ref)))
    t = out.sensor_run.result.t
    data = log_from_run(out.sensor_run, out.plant, out.design, req.seed, command_samples(v_ref, t, "v_ref", "m/s"),
                        command_samples(w_ref, t, "yaw_rate_ref", "rad/s"))
    write_log(path, data, "--log-out")


def record_notice(request) -> None:
    """One line on stderr (a terminal) before a run whose record is large
    (:data:`twip_codegen.sim.record.NOTICE_BYTES`): its size (:func:`twip_codegen.sim.record.estimate`)
    and how to hold less."""
    import sys

    if not sys.stderr.isatty():        # a terminal's notice: a script or a log gets the outcome alone
        return
    from ..core.checks import MEMORY_BUDGET
    from ..core.defaults import DEFAULT_DT
    from ..core.errors import InputError
    from ..core.resources import simulate_memory
    from ..sim.record import NOTICE_BYTES, estimate
    try:
        size = estimate(1, request.t_end, request.dt or DEFAULT_DT)
    except InputError:                 # the run itself refuses it, with the reason
        return
    if simulate_memory(size.samples - 1, request.json_output) > MEMORY_BUDGET:
        return                         # refused by the run's memory estimate: that line alone
    if size.bytes > NOTICE_BYTES:
        print(f"twip simulate: the record holds {size}; a lower --rate holds less", file=sys.stderr, flush=True)


#: a --json time series of more than this many bytes is announced on stderr before it is written
SERIES_NOTICE_BYTES = 10e6


def series_notice(out) -> None:
    """One line on stderr (a terminal) before a large ``--json`` series is written: its size and
    how to leave it out (``--no-series``) or write it as a file (``--csv``)."""
    import sys
    size = out.series_bytes()
    if size > SERIES_NOTICE_BYTES and sys.stderr.isatty():
        print(f"twip simulate: the --json time series is about {size / 1e6:.2g} MB ({len(out.result.t)} "
              "samples), after the summary; --no-series prints the summary alone, --csv FILE writes "
              "the series to a file", file=sys.stderr, flush=True)


def print_simulation(out) -> None:
    """The outcome of a simulation as text: what happened, the metrics, the sensors, the tracking."""
    res, outcome, req = out.result, out.outcome, out.request
    print(f"robot {out.plant.robot.name}, plant {req.model}, controller {out.controller.name}, "
          f"{req.t_end:g} s at {1 / out.dt:.6g} Hz")
    if outcome["outcome"] == "diverged":
        print(f"the simulation diverged at t = {res.fall_time:.3f} s: a numeric blow-up, not a fall "
              f"(the state became non-finite, or RK4 with {res.substeps} substeps is unstable for this "
              "robot: leave --substeps at its default)")
    elif res.fell:
        print(f"the robot fell at t = {res.fall_time:.3f} s")
    if outcome["controller_status"]:
        print(f"the controller met a non-finite measurement and applied 0 V "
              f"(status {outcome['controller_status']})")
    extra = out.lean_and_path()
    metrics = {k: v for k, v in out.metrics.items() if k not in ("fell", "outcome")}
    metrics["peak_lean"] = extra["peak_lean"]
    if "path" in extra:
        metrics["floor position"] = (f"x = {quantity(extra['path']['x'][-1], 'm')}, "
                                     f"y = {quantity(extra['path']['y'][-1], 'm')}")
    print(f"outcome: {out.metrics.get('outcome', outcome['outcome'])}")
    print("\n".join(value_lines(metrics)))
    if out.sensors is not None:
        print_sensor_info(out.sensors)
    if out.tracking is not None:
        print(f"tracking from {out.after:g} s on:")
        print("\n".join(value_lines(out.tracking)))


def print_sensor_info(info: dict) -> None:
    """A sensor-level run's summary (:func:`twip_codegen.sim.sensor_summary.sensor_summary`) as text."""
    m, e, p = info["model"], info["estimator_error"], info["pwm"]
    print(f"sensors {m['name']}: gyro {m['gyro_scale']:.4g} counts per rad/s (offset error "
          f"{m['gyro_offset_error']:g}, drift {m['gyro_drift']:g}/s, noise {m['gyro_noise']:g}), encoders "
          f"{m['encoder_counts']:g}/rev, battery {m['battery_voltage']:g} V, delay {m['delay']} periods")
    for key in ("pitch", "pitch_rate", "wheel_speed"):
        print(f"  estimator {key:12s} bias {e[key]['bias']:.3g}, rms {e[key]['rms']:.3g} {e[key]['unit']}"
              if e[key]["rms"] is not None else f"  estimator {key:12s} -")
    print(f"  PWM peak {p['peak']} %, rms {p['rms']:.3g} %, {p['reversals_per_s']:.3g} reversals/s")
    if info["status"]:
        print(f"  balancer status: {', '.join(info['status'])} (0 PWM in those periods)")
    cert = info.get("certificate")
    if cert is not None:
        from ..control.realloop import Certificate
        from .export import certificate_line
        print("  " + certificate_line(Certificate(**cert)))
