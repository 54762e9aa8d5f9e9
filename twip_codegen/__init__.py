"""twip-codegen: a two-wheeled inverted pendulum robot from its Newtonian equations to firmware.

Run time: numpy and the compiled generated C (no SymPy).  State order everywhere:
``x = [Xr, Xr_dot, theta_p, theta_p_dot, delta, delta_dot]``; input ``u = [V_L, V_R]`` in V.

The public names load on first use (PEP 562 ``__getattr__``), so that ``import twip_codegen``
and the commands that need little (``twip robots``) do not pay for numpy, the controllers or the
compiled library; ``from twip_codegen import Plant`` works as usual.

Each command of ``twip`` is also a request and a function, public here: ``run_design(DesignRequest(...))``
computes what ``twip design`` prints, and so on for every command; their modules are
``twip_codegen.<room>.requests``.
"""

from importlib import import_module

from .core.errors import BuildError, InputError, MissingExtraError, RobotError, TwipError

# name -> the submodule that defines it
_LAZY = {
    **dict.fromkeys(("LQI", "LQR", "ControlLaw", "Controller", "IntegralSlidingMode", "SlidingMode",
                     "SuperTwisting", "Uncontrolled", "register"), "control"),
    "Plant": "model.plant",
    "CompiledLaw": "model.native",
    **dict.fromkeys(("Robot", "load_robot", "presets"), "model.robot"),
    **dict.fromkeys(("Result", "simulate"), "sim.simulate"),
    **dict.fromkeys(("estimate_record", "RecordSize", "BatchMetrics"), "sim.record"),
    # the commands as requests (the Python API of `twip`): a request and its run_*
    **dict.fromkeys(("RobotsRequest", "run_robots", "LinearizeRequest", "run_linearize", "RhsRequest",
                     "run_rhs", "ErrataRequest", "run_errata", "ModelRequest", "run_model"), "model.requests"),
    "SimulateRequest": "sim.requests",
    **dict.fromkeys(("run_simulate", "DesignRequest", "run_design"), "control.requests"),
    **dict.fromkeys(("ReportRequest", "run_report", "MarginsRequest", "run_margins", "RobustnessRequest",
                     "run_robustness"), "studies.requests"),
    **dict.fromkeys(("ExportRequest", "run_export"), "firmware.requests"),
}

__all__ = ["Plant", "Robot", "load_robot", "presets", "Controller", "ControlLaw", "CompiledLaw", "register",
           "SlidingMode",
           "IntegralSlidingMode", "SuperTwisting", "LQR", "LQI", "Uncontrolled",
           "simulate", "Result", "estimate_record", "RecordSize", "BatchMetrics",
           "TwipError", "RobotError", "InputError", "BuildError",
           "MissingExtraError", "__version__",
           "RobotsRequest", "run_robots", "LinearizeRequest", "run_linearize", "RhsRequest", "run_rhs",
           "ErrataRequest", "run_errata", "ModelRequest", "run_model",
           "SimulateRequest", "run_simulate", "DesignRequest", "run_design", "ReportRequest", "run_report",
           "MarginsRequest", "run_margins", "RobustnessRequest", "run_robustness", "ExportRequest", "run_export"]
__version__ = "0.1.0"


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))

