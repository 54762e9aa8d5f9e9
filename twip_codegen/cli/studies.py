"""The studies' commands: ``report`` (Table II and figures), ``margins`` (the largest
disturbances a controller holds) and ``robustness`` (Monte Carlo).  Each builds its request
(:mod:`twip_codegen.studies.requests`), runs it once, and prints what it returns."""

from __future__ import annotations

from .output import wrote

__all__ = ["cmd_report", "cmd_margins", "cmd_robustness", "report_request", "margins_request",
           "robustness_request"]


def report_request(args):
    """The request of a parsed ``twip report`` command line."""
    from ..studies.requests import ReportRequest
    return ReportRequest(out=args.out, robot=args.robot, x0=args.x0, t_end=args.t_end, dt=args.dt,
                         input_offset=args.input_offset, v_ref=args.v_ref, yaw_rate_ref=args.yaw_rate_ref,
                         force=args.force, surface=args.surface, model=args.model, voltage_limit=args.voltage_limit)


def cmd_report(args) -> int:
    from ..studies.report import table_text
    from ..studies.requests import run_report
    out = run_report(report_request(args), args.progress)
    print(table_text(out.data))
    wrote(args, f"{args.out}/report.md, report.json and figures")
    return 0


def margins_request(args):
    """The request of a parsed ``twip margins`` command line."""
    from ..studies.requests import MarginsRequest
    return MarginsRequest(robot=args.robot, controller=args.controller, surface=args.surface, dt=args.dt,
                          voltage_limit=args.voltage_limit, sensors=args.sensors, sensor=args.sensor,
                          seed=args.seed, x0=getattr(args, "x0", None))


def cmd_margins(args) -> int:
    from ..studies.margins import margins_text
    from ..studies.requests import run_margins
    out = run_margins(margins_request(args), args.progress)
    print(out.to_json() if args.json else margins_text(out.data))
    return 0


def robustness_request(args):
    """The request of a parsed ``twip robustness`` command line."""
    from dataclasses import fields

    from ..studies.requests import RobustnessRequest
    return RobustnessRequest(**{f.name: getattr(args, f.name) for f in fields(RobustnessRequest)})


def cmd_robustness(args) -> int:
    from ..studies.requests import run_robustness
    from ..studies.robustness import summary_table
    out = run_robustness(robustness_request(args), args.progress)
    print(out.to_json() if args.json else summary_table(out.data))
    if args.out:
        wrote(args, f"{args.out}/robustness.md, robustness.json and histograms")
    return 0
