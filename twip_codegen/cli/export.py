"""``twip export``: its options as a :class:`~twip_codegen.firmware.requests.ExportRequest`, the
folder (:func:`twip_codegen.firmware.requests.run_export`), what it wrote, and with ``--report``
its budget (the Cortex-M4F; ``--api nxtosek``: the NXT, the EV3 and a Cortex-M4F)."""

from __future__ import annotations

import sys

__all__ = ["cmd_export", "export_request", "certificate_line"]


def certificate_line(cert) -> str:
    """One line of a law's real-loop certificate (:class:`~twip_codegen.control.realloop.Certificate`)."""
    env = cert.envelope
    knob = ", ".join(f"{k} {v:.3g}" for k, v in cert.knob.items()) or "its own gains"
    held = sum(1 for h in cert.held.values() if h["up"])
    head = "certified" if cert.certified else "NOT certified"
    rest = (f"at rest PWM rms {cert.rest['pwm_rms_percent']:.1f} %, tilt rms {cert.rest['tilt_rms_deg']:.2f} deg; "
            f"held {held} of {len(cert.held)} runs (timing cases, +-100 % commands)" if cert.rest else
            "the runs at rest and under commands not made")
    return (f"{head} for the loop that runs ({knob}): spectral radius <= {cert.spectral_radius['worst']:.4f} "
            f"over {1000 * env['period_min']:g}-{1000 * env['period_max']:g} ms and a period of "
            f"{1000 * env['overrun_period']:g} ms every {env['overrun_every']}th call; {rest}"
            + ("" if cert.certified else f"; {'; '.join(cert.reasons[:2])}"))


def export_request(args):
    """The request of a parsed ``twip export`` command line."""
    from dataclasses import fields

    from ..firmware.requests import ExportRequest
    return ExportRequest(**{f.name: getattr(args, f.name) for f in fields(ExportRequest)})


def cmd_export(args) -> int:
    from ..firmware.requests import run_export
    out = run_export(export_request(args), args.progress)
    if args.api == "nxtosek":
        return _nxtosek(args, out)
    if out.warning:
        print(f"twip export: warning: {out.warning}", file=sys.stderr)
    data = out.data
    print(f"wrote {args.out}/: {data['precision']} controller at {data['rate_hz']:g} Hz, "
          f"{data['n_steps']} steps; try: make -C {args.out} run check")
    if out.request.report:
        figures = out.measure(args.progress)
        for part, f in figures.items():
            print(f"{part:11s} .text {f['text']:6d} B  .data {f['data']:4d} B  .bss {f['bss']:4d} B  "
                  f"stack <= {f['stack_upper_bound']:4d} B  {f['instructions_per_call']:8.1f} instructions/call")
    args.progress.done()
    return 0


def _nxtosek(args, out) -> int:
    """``twip export --api nxtosek``: what the drop-in folder holds, and with ``--report`` its
    budget per target (one line each, then the JSON)."""
    from ..core.jsonio import dumps
    data, period = out.data, out.sensors.period
    generated = len([f for f in data['files'] if f.startswith('twip_')])
    print(f"wrote {args.out}/: balancer.h, balancer.c, balancer_param.c and {generated} generated files "
          f"for controller {data['controller']} ({data['algorithm']}) at {1000 * period:g} ms, sensors "
          f"{out.sensors.name}; cmd_forward 100 = {data['speed_gain']:.4g} m/s, cmd_turn 100 = "
          f"{data['turn_gain']:.4g} rad/s right; tunables in balancer_param.c")
    if out.certificate is not None:
        print(certificate_line(out.certificate))
    if out.request.report:
        budget = out.measure(args.progress)
        for b in budget.values():
            print(f"balance_control on the {b['title']}: code {b['code']['text']} B (soft-float helpers included)  "
                  f".data {b['code']['data']} B  .bss {b['code']['bss']} B  stack <= {b['stack']} B  "
                  f"{b['instructions_per_call']:.0f} instructions/call; calls "
                  f"{', '.join(b['undefined_symbols']) or 'none'}")
        print(dumps({k: {x: v for x, v in b.items() if x != "rows"} for k, b in budget.items()}))
    args.progress.done()
    return 0
