"""``twip design``: its options as a :class:`~twip_codegen.control.requests.DesignRequest`, the
robust design (:func:`twip_codegen.control.requests.run_design`), and its report as JSON or text."""

from __future__ import annotations

from .output import wrote

__all__ = ["cmd_design", "design_request"]


def design_request(args):
    """The request of a parsed ``twip design`` command line; the ``--distribution`` file is read by
    :func:`~twip_codegen.control.requests.run_design`."""
    from ..control.requests import DesignRequest
    from ..core import checks
    checks.control_rate(args.rate, "--rate")     # before the design's matrix functions (issue 34)
    return DesignRequest(robot=args.robot, spread=args.spread, distribution=args.distribution,
                         rate=args.rate, voltage_limit=args.voltage_limit, x0=args.x0,
                         equivalent_control=args.equivalent_control, out=args.out)


def cmd_design(args) -> int:
    from ..control.requests import poles_text, run_design
    out = run_design(design_request(args), args.progress)
    report, check, d = out.report, out.report["check"], out.controller.design_report
    if args.json:
        print(out.to_json())
    else:
        print(f"robust sliding-mode design for robot {report['robot']} at {args.rate:g} Hz "
              f"({report['equivalent_control']} equivalent control)")
        print(f"  box                  {', '.join(f'{k} +-{v:g}' for k, v in d.box.items())}")
        print(f"  robots evaluated     {d.robots} (nominal, corners, random)")
        print(f"  sliding poles        {poles_text(d.poles)} 1/s, yaw {d.yaw_pole:.4g} 1/s")
        print(f"  sampled poles (s)    {poles_text(d.sampled_poles_s)} 1/s")
        print(f"  input gain G range   [{d.gain_range[0]:.4g}, {d.gain_range[1]:.4g}]")
        print(f"  mismatch bound       {d.mismatch_bound:.4g} sigma-units/s (max |Delta|/G)")
        print(f"  reaching gain        {d.reaching_gain:.4g} (= {d.margin:g} x bound)")
        print(f"  boundary layer       {d.boundary_layer:.4g} (dt G_max k / phi = {d.rate_rule():.3g} < 2)")
        print(f"  voltage needed       {d.voltage_needed:.3g} V of {d.voltage_limit:g} V")
        print(f"checked: {check['rule']}")
        print(f"  stayed up            {check['stayed_up']} of {check['runs']} runs; "
              f"angle settled in {check['settled']}")
        print(f"  reaching condition   held for {check['reaching_held']} of {check['robots']} fresh robots "
              f"(worst max |Delta|/G = {check['worst_ratio']:.3g} k)")
    if args.out:
        wrote(args, f"{args.out}; use it with --surface {args.out}")
    return 0
