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
    from ..core.defaults import DEFAULT_RATE
    rate = DEFAULT_RATE if args.rate is None else args.rate
    checks.control_rate(rate, "--rate")     # before the design's matrix functions (issue 34)
    return DesignRequest(robot=args.robot, spread=args.spread, distribution=args.distribution,
                         rate=rate, voltage_limit=args.voltage_limit, x0=args.x0,
                         equivalent_control=args.equivalent_control, out=args.out)


def cmd_design(args) -> int:
    if args.sensors:
        return _loop(args)
    from ..control.requests import poles_text, run_design
    out = run_design(design_request(args), args.progress)
    report, check, d = out.report, out.report["check"], out.controller.design_report
    if args.json:
        print(out.to_json())
    else:
        print(f"robust sliding-mode design for robot {report['robot']} at {out.request.rate:g} Hz "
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


def _loop(args) -> int:
    """``twip design --sensors``: the real-loop designs as a table (or JSON)."""
    from ..control.loop_requests import LoopDesignRequest, run_loop_design
    from ..core.errors import InputError
    for option, value in (("--out", args.out), ("--spread", args.spread), ("--distribution", args.distribution)):
        if value is not None:
            raise InputError(f"{option} is for the robust surface's design; with --sensors leave it out")
    out = run_loop_design(LoopDesignRequest(sensors=args.sensors, robot=args.robot, controller=args.controller,
                                            sensor=tuple(args.sensor), surface=args.surface,
                                            voltage_limit=args.voltage_limit, estimator=args.estimator,
                                            rate=args.rate),
                          args.progress)
    if args.json:
        print(out.to_json())
        return 0
    env = out.sensors.envelope
    first = next(iter(out.rows.values()))[1]
    print(f"designed for the loop that runs: robot {out.robot}, sensors {out.sensors.name}, period "
          f"{1000 * env['period']:g} ms held over {1000 * env['period_min']:g}-{1000 * env['period_max']:g} ms with "
          f"{1000 * env['overrun_period']:g} ms every {env['overrun_every']}th call; commands +-100 % = "
          f"{first.command_range['speed_m_s']:.3g} m/s, {first.command_range['turn_rad_s']:.3g} rad/s")
    print(f"{'law':11s} {'certified':9s} {'radius':>7s} {'box':>7s} {'box + timing':>13s} {'rest PWM':>9s} "
          f"{'rest tilt':>10s} {'held':>5s}  knob")
    for name, (_, c) in out.rows.items():
        knob = ", ".join(f"{k} {v:.3g}" for k, v in c.knob.items()) or "its own gains"
        held = sum(1 for h in c.held.values() if h["up"])
        print(f"{name:11s} {'yes' if c.certified else 'no':9s} {c.spectral_radius['worst']:7.4f} "
              f"{c.box['nominal_period']:7.4f} {c.box.get('worst', float('nan')):13.4f} "
              f"{c.rest.get('pwm_rms_percent', float('nan')):7.1f} % "
              f"{c.rest.get('tilt_rms_deg', float('nan')):6.2f} deg "
              f"{held:2d}/{len(c.held):<2d}  {knob}")
    if "smc" in out.rows:                 # the row name simulate and report print for it
        row = f"smc-{args.surface}" if args.surface in ("robust", "designed", "paper") else None
        also = " and ".join(n for n in ("ismc", "sta") if n in out.rows)
        print(f"smc: sliding mode on the surface {args.surface}"
              + (f", the row {row} of simulate and report" if row else "") + (f" ({also} on it too)" if also else ""))
    robust = [name for name, (_, c) in out.rows.items() if c.box["certified"]]
    print("holding every robot of the box at the period too: " + (", ".join(robust) or "none"))
    for name, (_, c) in out.rows.items():
        if not c.certified:
            print(f"  {name} not certified: {'; '.join(c.reasons[:3])}" + (" ..." if len(c.reasons) > 3 else ""))
    print(f"radius: spectral radius per call of the sampled closed loop on the nominal robot, worst over the "
          f"timing envelope; box: worst of {first.box['robots']} robots of the design's parameter box at the "
          "nominal period "
          "(< 1: the law holds them too, reported), box + timing: the same over the timing envelope (reported); "
          "rest: 1 count of gyro noise, "
          "PWM rms <= 6 % and tilt <= 0.3 deg; held: timing cases at rest and +-100 % commands")
    return 0
