"""The ``twip`` command line's parser: every command, its options, their defaults and help.

Building it imports no numpy (``twip robots``, ``--help`` and ``--version`` start without it;
tests/test_startup.py); each command's function is in the module of its family.
"""

from __future__ import annotations

import argparse
import functools
import sys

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
from ..core.parse import real_option
from .design import cmd_design
from .export import cmd_export
from .identify import cmd_identify
from .model import cmd_errata, cmd_linearize, cmd_model, cmd_rhs, cmd_robots
from .simulate import cmd_simulate
from .studies import cmd_margins, cmd_report, cmd_robustness

__all__ = ["build_parser", "controller_names", "controller_help", "controller_choices"]

X0_TEXT = ",".join(f"{v:g}" for v in DEFAULT_X0)

V_REF_HELP = ("forward-speed command, m/s: a constant, or a schedule file (TOML arrays t, v, w or CSV rows "
              "t,v,w; linear between points, a step is two rows at one time) that also sets the yaw rate")
W_REF_HELP = "yaw-rate command, rad/s (> 0 turns left): a constant, or a schedule file (see --v-ref)"
OFFSET_HELP = ("VL,VR[,T[,D]]: volts added to the motor voltages after the controller and its "
               "saturation, from T s on (default 0) for D s (default: to the end): a matched disturbance")
SURFACE_HELP = (f"sliding surface of smc, ismc, sta: robust (designed now over +-{DEFAULT_SPREAD * 100:g} %% at the "
                "run's rate and voltage limit), designed (pole placement, the paper's reaching gain), "
                "paper, or a surface file")
PUSH_HELP = "horizontal force on the chassis: F [N], start [s], duration [s] (default none)"
WHEEL_FORCE_HELP = "horizontal force on both wheels (e.g. friction): F [N], start [s], duration [s]"
NOISE_HELP = "sensor noise: standard deviation of each measured state, 6 numbers, SI units (default 0)"
JSON_HELP = "print the result as JSON on stdout (the progress and 'wrote' lines go to stderr)"
RATE_HELP = (f"control rate, Hz (default {DEFAULT_RATE:g}, or 1/period of the sensor model with --sensors); "
             "1 Hz to 1 MHz")
VOLTAGE_HELP = "voltage limit, V (default: the robot's); every law is designed for it"


class _DeprecatedPeriod(argparse.Action):
    """``--dt`` (s), kept for one release as a hidden alias of ``--rate`` (Hz): a one-line notice,
    printed once the command has run (an error instead is the only line)."""

    def __call__(self, parser, namespace, values, option_string=None):
        namespace.dt_note = (f"{parser.prog}: note: --dt is deprecated and will be removed in the next release; "
                             f"use --rate {_rate_text(values)} (Hz)")
        namespace.dt_deprecated = values


def _rate_text(dt: float) -> str:
    return f"{1 / dt:.6g}" if dt > 0 else "HZ"


def _add_rate(p, default_dt: float | None = None) -> None:
    """``--rate`` (Hz) and the hidden ``--dt`` alias; the command's function reads ``args.dt`` (s)."""
    p.add_argument("--rate", type=real_option("Hz"), default=None,
                   help=RATE_HELP if default_dt is None else f"control rate, Hz (default {1 / default_dt:g}); "
                                                             "1 Hz to 1 MHz")
    p.add_argument("--dt", type=real_option("s"), action=_DeprecatedPeriod, dest="dt_deprecated", default=None,
                   help=argparse.SUPPRESS)
    p.set_defaults(dt_default=default_dt)


def _vocabulary(func):
    """The command's function after the option vocabulary is read: ``--rate`` (Hz) as ``args.dt``
    (s), and a comparison row's name (``--controller smc-robust``) as its controller and options."""
    @functools.wraps(func)
    def run(args):
        from ..core import checks
        from ..core.errors import InputError
        if hasattr(args, "dt_default"):
            rate, dt = args.rate, args.dt_deprecated
            if rate is not None and dt is not None:
                raise InputError(f"--rate {rate:g} and --dt {dt:g} both give the control rate; give --rate alone")
            if rate is not None:
                args.dt = 1.0 / checks.control_rate(rate, "--rate")
            elif dt is not None:
                args.dt = checks.control_period(dt, "--dt")
            else:
                args.dt = args.dt_default
        controller = getattr(args, "controller", None)
        if controller is not None and controller not in controller_names() and controller != "all":
            from ..control import comparison_rows
            name, overrides = comparison_rows()[controller]
            args.controller = name
            for key, value in overrides.items():
                setattr(args, key, value)
        status = func(args)
        if getattr(args, "dt_note", None):
            print(args.dt_note, file=sys.stderr)
        return status
    return run


class _Help(argparse.ArgumentDefaultsHelpFormatter):
    """``--help`` shows each option's default, except where there is none (None, False) or where
    the help text states it already."""

    def __init__(self, prog, indent_increment=2, max_help_position=24, width=None):
        # argparse's own default imports shutil (and bz2, lzma) for the terminal's width
        # on every parser built; the same width as shutil.get_terminal_size's, without them.
        super().__init__(prog, indent_increment, max_help_position, _columns() - 2 if width is None else width)

    def _get_help_string(self, action):
        if action.default is None or action.default is False or "default" in (action.help or ""):
            return action.help
        return super()._get_help_string(action)


def _columns() -> int:
    """``shutil.get_terminal_size().columns``: ``$COLUMNS``, else the terminal of stdout, else 80."""
    import os
    import sys
    try:
        columns = int(os.environ["COLUMNS"])
    except (KeyError, ValueError):
        columns = 0
    if columns <= 0:
        try:
            columns = os.get_terminal_size(sys.__stdout__.fileno()).columns
        except (AttributeError, ValueError, OSError):
            columns = 0
    return columns if columns > 0 else 80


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

    def parse_args(self, args=None, namespace=None):
        """As argparse's, but an option the command does not take is refused by the command's parser,
        so that the hint names its help (``twip design --help``), not the top level's."""
        found, extra = self.parse_known_args(args, namespace)
        if extra:
            sub = next((a for a in self._actions if isinstance(a, argparse._SubParsersAction)), None)
            command = getattr(found, "command", None)
            (sub.choices[command] if sub is not None and command in sub.choices else self).error(
                f"unrecognized arguments: {' '.join(extra)}")
        return found


def controller_names() -> tuple:
    from ..control import controller_names as names
    return names()


def controller_help() -> str:
    """``--controller``'s help: the names, short (each law's description is in the docs' Command
    line page and in ``twip_codegen.control.registered()``)."""
    from ..control import comparison_rows, registered
    rows = [f"{row} ({name}" + "".join(f" --{k} {v}" for k, v in extra.items()) + ")"
            for row, (name, extra) in comparison_rows().items() if row not in registered()]
    return (f"the law: {', '.join(registered())} (smc: sliding mode on --surface; lqr, lqi: discrete LQR; "
            f"nxtosek: nxtOSEK's balancer), or a row of the report: {', '.join(rows)}")


def controller_choices() -> tuple:
    """The names ``--controller`` takes: the registered controllers, then the report's row names."""
    from ..control import comparison_rows
    names = controller_names()
    return names + tuple(row for row in comparison_rows() if row not in names)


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
    p.add_argument("--model", default="physics", choices=PLANT_MODELS,
                   help="physics, physics-linear and physics-3d: the free-body model linearised about upright "
                        "(the same A and B); paper: the paper's linear form (with --omega)")
    p.add_argument("--omega", type=real_option(), default=1.0, help="paper form: x_L = omega x_R")
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.set_defaults(func=_vocabulary(cmd_linearize))

    p = sub.add_parser("rhs", help="evaluate the compiled nonlinear dynamics x_dot = f(x, u, d)")
    p.add_argument("--robot", default="nxtway-gs", help="preset name or TOML file")
    p.add_argument("--x", required=True, help="state, 6 comma-separated numbers (SI units)")
    p.add_argument("--u", required=True, help="voltages V_L,V_R in V")
    p.add_argument("--d", help="disturbance forces F_L,F_R,F_p in N (default 0)")
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.set_defaults(func=cmd_rhs)

    p = sub.add_parser("simulate", help="closed-loop simulation in the compiled code")
    p.add_argument("--robot", default="nxtway-gs", help="preset name or TOML file")
    p.add_argument("--model", default="physics", choices=PLANT_MODELS,
                   help="plant: physics (planar), physics-linear, paper, physics-3d (turning couples "
                        "into pitch); controllers are designed on physics-linear for the nonlinear ones")
    p.add_argument("--controller", default="smc", choices=controller_choices(), metavar="CONTROLLER",
                   help=controller_help())
    p.add_argument("--surface", default=DEFAULT_SURFACE, help=SURFACE_HELP)
    p.add_argument("--x0", default=X0_TEXT, help="initial state, 6 numbers (SI units)")
    p.add_argument("--t-end", type=real_option("s"), default=DEFAULT_T_END, help="duration, s")
    _add_rate(p)
    p.add_argument("--substeps", type=int, help="RK4 steps per control period (default: stable for "
                   "the plant's fastest eigenvalue, |lambda|max dt / substeps <= 2.5)")
    p.add_argument("--voltage-limit", type=real_option("V"), help=VOLTAGE_HELP)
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
    p.add_argument("--estimator", default="own", choices=("own", "toolkit", "nxtosek"),
                   help="with --sensors: the controller's own estimator, the toolkit's for every law "
                        "(nxtOSEK's gains too) or nxtOSEK's estimate under any law")
    p.add_argument("--tuning", default="loop", choices=("loop", "state"),
                   help="with --sensors: loop (the law re-tuned and certified for the loop that runs) or "
                        "state (the full-state design as it is)")
    p.add_argument("--v-ref", help=V_REF_HELP)
    p.add_argument("--yaw-rate-ref", help=W_REF_HELP)
    p.add_argument("--tracking-after", type=real_option("s"), default=TRACKING_AFTER,
                   help="s: the tracking errors of --json are measured from this time on")
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.add_argument("--no-series", action="store_true",
                   help="with --json: the summary alone, without the time series t, x, u, sigma")
    p.add_argument("--csv", help="write t, x, u, sigma as CSV to this file")
    p.add_argument("--mat", help="write the result, the design model (A, B, E) and the law to this MATLAB .mat file")
    p.add_argument("--plot", metavar="FILE.png",
                   help="write a PNG of the run (the state and the voltages against time, Result.plot(); "
                        "needs matplotlib, the [plot] extra)")
    p.add_argument("--log-out", help="with --sensors: write the balancer's log (one row per call: t, commands, gyro, "
                                     "encoders, battery, PWM) as CSV, the format twip identify reads")
    p.set_defaults(func=_vocabulary(cmd_simulate))

    p = sub.add_parser("report", help="the paper's Table II and figures for a robot")
    p.add_argument("--robot", default="nxtway-gs", help="preset name or TOML file")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--x0", default=X0_TEXT, help="initial state, 6 numbers, SI units (default: Xr_dot = 0.1 m/s)")
    p.add_argument("--t-end", type=real_option("s"), default=REPORT_T_END, help="duration of each run, s")
    _add_rate(p, DEFAULT_DT)
    p.add_argument("--input-offset", help=OFFSET_HELP)
    p.add_argument("--v-ref", help="driving scenario's speed command (default: the figure-eight); " + V_REF_HELP)
    p.add_argument("--yaw-rate-ref", help="driving scenario's yaw-rate command; " + W_REF_HELP)
    p.add_argument("--force", action="store_true",
                   help="write into a non-empty folder that is not an earlier report (replaces only "
                        "the report's own files)")
    p.add_argument("--surface", default=DEFAULT_SURFACE,
                   help="the surface of row smc-robust: robust (designed now) or a surface file")
    p.add_argument("--voltage-limit", type=real_option("V"), help=VOLTAGE_HELP)
    p.add_argument("--model", default="physics", choices=NONLINEAR_MODELS,
                   help="the nonlinear plant of Table II and the figures, physics or physics-3d (default: physics, "
                        "the paper's planar comparison); the laws are designed on physics-linear")
    p.set_defaults(func=_vocabulary(cmd_report))

    p = sub.add_parser("export", help="a firmware bundle for the QEMU mps2-an386 board (Cortex-M4F)")
    p.add_argument("--robot", default="nxtway-gs", help="preset name or TOML file")
    p.add_argument("--controller", default="smc", choices=controller_choices(), metavar="CONTROLLER",
                   help=controller_help())
    p.add_argument("--surface", default=DEFAULT_SURFACE, help=SURFACE_HELP)
    p.add_argument("--precision", default="float", choices=("float", "double"),
                   help="the C type of the exported law and plant (--api nxtosek: float)")
    p.add_argument("--rate", type=real_option("Hz"), default=None,
                   help=f"controller rate, Hz (default {DEFAULT_RATE:g}, a multiple of 100; --api nxtosek: "
                        "1/period of --sensors)")
    p.add_argument("--voltage-limit", type=real_option("V"),
                   help="voltage limit, V (default: the robot's); the law is designed for it (--api firmware)")
    p.add_argument("--api", default="firmware", choices=("firmware", "nxtosek"),
                   help="firmware: the QEMU bundle; nxtosek: balancer.h/.c with nxtOSEK's balance_control, "
                        "a drop-in library (no main)")
    p.add_argument("--sensors", help="--api nxtosek: nxt (default), ev3 (EV3RT: gyro in deg/s, offset 0), "
                                     "robot or a TOML file with [sensors]")
    p.add_argument("--x0", default=X0_TEXT, help="initial state of the built-in plant")
    p.add_argument("--t-end", type=real_option("s"), default=DEFAULT_T_END, help="duration of the built-in test, s")
    p.add_argument("--out", required=True, help="folder to write (new or empty)")
    p.add_argument("--model", default="physics", choices=NONLINEAR_MODELS,
                   help="the plant of the firmware's built-in closed loop (and of the host's reference run): "
                        "physics or physics-3d (the law is designed on physics-linear)")
    p.add_argument("--report", action="store_true",
                   help="measure code size, stack and instructions (needs the ARM toolchain and QEMU)")
    p.add_argument("--uncertified", action="store_true",
                   help="--api nxtosek: write the folder even when the law is not certified for the loop "
                        "that runs (twip design --sensors shows why)")
    p.set_defaults(func=_vocabulary(cmd_export))

    p = sub.add_parser("robustness", help="Monte Carlo over parameters, disturbances, limits, rate, noise")
    p.add_argument("--robot", default="nxtway-gs", help="preset name or TOML file")
    p.add_argument("--samples", type=int, default=1000, help="number of sampled robots")
    p.add_argument("--spread", type=real_option(), default=DEFAULT_SPREAD,
                   help="each parameter scaled by 1 +- spread (uniform); also the robust surface's box")
    p.add_argument("--distribution", help="TOML: [key] spread = s (uniform) or sigma = s (normal, relative)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sampled robots, disturbances and noise")
    p.add_argument("--workers", type=int, help="run on a local Dask cluster of this many workers")
    p.add_argument("--scheduler", help="address of an existing Dask scheduler")
    p.add_argument("--x0", default=X0_TEXT, help="initial state, SI units")
    p.add_argument("--t-end", type=real_option("s"), default=DEFAULT_T_END, help="duration, s")
    p.add_argument("--rate", type=real_option("Hz"), default=None,
                   help=f"controller rate, Hz (default {DEFAULT_RATE:g}, or 1/period of --sensors)")
    p.add_argument("--sensors", default="ideal",
                   help="ideal (the state, with --noise), nxt, robot or a TOML file with [sensors]: "
                        "each robot's gyro offset error, drift, noise and battery are sampled too")
    p.add_argument("--voltage-limit", type=real_option("V"), help=VOLTAGE_HELP)
    p.add_argument("--push", help=PUSH_HELP)
    p.add_argument("--wheel-force", help=WHEEL_FORCE_HELP)
    p.add_argument("--noise", help=NOISE_HELP)
    p.add_argument("--settle-within", type=real_option("s"), default=10.0,
                   help="s: a sample counts as settled when its angle settles within this time")
    p.add_argument("--input-offset", help=OFFSET_HELP)
    p.add_argument("--reaching-gain", type=real_option("sigma-units/s"), default=DEFAULT_REACHING_GAIN,
                   help="designed SMC reaching gain (the paper's rho), sigma-units/s")
    p.add_argument("--boundary-layer", type=real_option("sigma-units"), default=DEFAULT_BOUNDARY_LAYER,
                   help="designed SMC boundary layer (the paper's delta), sigma-units")
    p.add_argument("--surface", default=DEFAULT_SURFACE,
                   help="the surface of row smc-robust: robust (designed now over the study's box, rate "
                        "and voltage limit) or a surface file")
    p.add_argument("--model", default="physics", choices=NONLINEAR_MODELS,
                   help="the sampled robots' plant, physics or physics-3d (controllers are designed on "
                        "physics-linear)")
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.add_argument("--out", help="folder for robustness.md, robustness.json and histograms")
    p.add_argument("--force", action="store_true",
                   help="write into a non-empty --out folder that is not an earlier study")
    p.set_defaults(func=_vocabulary(cmd_robustness))

    p = sub.add_parser("design", help="robust sliding-mode design for sampled control over a parameter box; "
                                      "with --sensors, every law designed and certified for the loop that runs")
    p.add_argument("--robot", default="nxtway-gs", help="preset name or TOML file")
    p.add_argument("--sensors", help="design for the loop that runs with these sensors: nxt, robot (the robot "
                                     "file's [sensors]) or a TOML file with [sensors] (its timing envelope too)")
    p.add_argument("--sensor", action="append", default=[], metavar="KEY=VALUE",
                   help="with --sensors: override one [sensors] key (repeatable)")
    p.add_argument("--controller", default="all", choices=("all", *controller_choices()), metavar="CONTROLLER",
                   help="with --sensors: the law to design (default all): " + ", ".join(controller_choices()))
    p.add_argument("--surface", default="robust", help="with --sensors: " + SURFACE_HELP)
    p.add_argument("--estimator", default="own", choices=("own", "toolkit", "nxtosek"),
                   help="with --sensors: the controller's own estimator, the toolkit's for every law "
                        "(nxtOSEK's gains too) or nxtOSEK's estimate under any law")
    p.add_argument("--spread", type=real_option(), help=f"each parameter in 1 +- spread (default {DEFAULT_SPREAD:g})")
    p.add_argument("--distribution", help="TOML: [key] spread = s or sigma = s (box +-3 sigma)")
    p.add_argument("--rate", type=real_option("Hz"), default=None,
                   help=f"controller rate, Hz (default {DEFAULT_RATE:g}; with --sensors: 1/period of the sensors)")
    p.add_argument("--voltage-limit", type=real_option("V"), help=VOLTAGE_HELP)
    p.add_argument("--x0", default=X0_TEXT, help="initial state of the nominal response, SI units")
    p.add_argument("--equivalent-control", default="sampled", choices=("sampled", "continuous"),
                   help="sampled (exact through the zero-order hold) or the continuous eq. (19)")
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.add_argument("--out", help="write a surface file (TOML) that --surface FILE loads")
    p.set_defaults(func=_vocabulary(cmd_design))

    p = sub.add_parser("margins", help="the largest step and pulse offset, push, initial tilt and speed "
                                       "a controller holds (bisection)")
    p.add_argument("--robot", default="nxtway-gs", help="preset name or TOML file")
    p.add_argument("--controller", default="smc", choices=controller_choices(), metavar="CONTROLLER",
                   help=controller_help())
    p.add_argument("--surface", default=DEFAULT_SURFACE, help=SURFACE_HELP)
    _add_rate(p)
    p.add_argument("--voltage-limit", type=real_option("V"), help=VOLTAGE_HELP)
    p.add_argument("--sensors", default="ideal",
                   help="ideal (the full state), nxt (LEGO NXT: gyro counts, encoders, battery, PWM), "
                        "robot (the robot file's [sensors] table) or a TOML file with [sensors]")
    p.add_argument("--sensor", action="append", metavar="KEY=VALUE",
                   help="override one [sensors] key, e.g. gyro_offset_error=2 (repeatable)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sensors' noise and drift")
    p.add_argument("--x0", default=None, help="start every run from this state, 6 numbers, SI units (default: rest, "
                                              "where both directions agree)")     # issue 33
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.set_defaults(func=_vocabulary(cmd_margins))

    p = sub.add_parser("identify", help="a robot file from logs of its balancer (grey-box, multiple shooting, "
                                        "IPOPT): estimates, standard deviations, what the logs cannot separate")
    p.add_argument("--robot", default="nxtway-gs", help="base robot: preset name or TOML file")
    p.add_argument("--log", action="append", required=True, metavar="CSV",
                   help="a balancer log (t,cmd_forward,cmd_turn,gyro,gyro_offset,count_l,count_r,battery_mv,"
                        "pwm_l,pwm_r; repeatable): the fit's data")
    p.add_argument("--holdout", action="append", metavar="CSV",
                   help="a log kept out of the fit, for the closed-loop NRMSE per signal (repeatable)")
    p.add_argument("--sensors", default="nxt", help="nxt, ev3, robot (the robot file's [sensors]) or a TOML "
                                                    "file with [sensors]: the robot that logged")
    p.add_argument("--controller", default="nxtosek", choices=controller_names(),
                   help="the balancer that ran: nxtOSEK's published one, or a law of this toolkit exported "
                        "for the base robot")
    p.add_argument("--measured", action="append", metavar="KEY",
                   help="a parameter you measured (e.g. track_width, wheel_radius): kept at the base's value, "
                        "not estimated (repeatable)")
    p.add_argument("--out", required=True, help="the identified robot file (TOML); its uncertainty goes "
                                                "beside it as NAME.uncertainty.toml (a --distribution file)")
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.set_defaults(func=cmd_identify)

    p = sub.add_parser("errata", help="where the printed paper disagrees with the derivation")
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.add_argument("--full", action="store_true", help="print ERRATA.md: every erratum with its evidence")
    p.set_defaults(func=cmd_errata)

    p = sub.add_parser("model", help="print MODEL.md: the equations of every model, as derived")
    p.set_defaults(func=cmd_model)
    return parser
