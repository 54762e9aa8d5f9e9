"""The firmware export as a request (``twip export`` without argparse): :class:`ExportRequest`,
:func:`run_export` (design the controller and write the folder) and, for ``--report``,
:meth:`ExportOutcome.measure` (the budget on the Cortex-M4F).

The budget is a second call because the command line says what it wrote before it starts the
measurement (which needs the ARM toolchain and QEMU and can fail on its own).  Every refusal is
an :class:`InputError` naming the option it reads, in the order the command line checks them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ..core import checks, files
from ..core.defaults import DEFAULT_RATE, DEFAULT_SURFACE, DEFAULT_T_END, DEFAULT_X0
from ..core.errors import InputError
from ..core.jsonio import dumps
from ..core.parse import parse_vector, vector_text
from ..core.progress import NULL

if TYPE_CHECKING:
    from ..model.robot import Robot
    from ..sim.sensors import SensorModel

__all__ = ["ExportRequest", "ExportOutcome", "run_export"]


@dataclass
class ExportRequest:
    """A firmware bundle (``api="firmware"``: the QEMU mps2-an386 board, Cortex-M4F) or nxtOSEK's
    drop-in ``balancer.h``/``.c`` (``api="nxtosek"``).

    Attributes
    ----------
    out : str
        Folder to write (new or empty).
    robot : str or Robot
        Preset name or robot TOML file.
    controller : str
        A registered controller's name.
    surface : str
        The sliding surface of smc, ismc, sta.
    precision : str
        ``float`` or ``double`` (``nxtosek``: float only).
    rate : float or None
        Controller rate, Hz; None: 1000 Hz, or (``nxtosek``) 1/period of ``sensors``.
    voltage_limit : float or None
        Voltage limit the law is designed for, V (``firmware`` only); None: the robot's.
    api : str
        ``firmware`` or ``nxtosek``.
    sensors : str or None
        ``nxtosek`` only: ``nxt`` (None), ``robot`` or a TOML file with ``[sensors]``.
    x0 : str or sequence of float
        Initial state of the built-in plant, 6 numbers, SI units.
    t_end : float
        Duration of the built-in test, s.
    model : str
        The plant of the firmware's built-in closed loop and of the host's reference run.
    report : bool
        The budget is wanted too (code size, stack, instructions): :func:`run_export` writes the
        folder only, and the caller then calls :meth:`ExportOutcome.measure` (the command line
        does, after it has said what it wrote).
    uncertified : bool
        ``nxtosek``: write the folder even when the law's real-loop certificate
        (:func:`twip_codegen.control.realloop.tune`) fails; by default it is refused with the
        reasons.
    """

    out: str
    robot: str | Robot = "nxtway-gs"
    controller: str = "smc"
    surface: str = DEFAULT_SURFACE
    precision: str = "float"
    rate: float | None = None
    voltage_limit: float | None = None
    api: str = "firmware"
    sensors: str | None = None
    x0: str | Sequence[float] = DEFAULT_X0
    t_end: float = DEFAULT_T_END
    model: str = "physics"
    report: bool = False
    uncertified: bool = False


@dataclass
class ExportOutcome:
    """What :func:`run_export` wrote.

    Attributes
    ----------
    request : ExportRequest
        What was asked.
    controller : Controller
        The designed controller.
    data : dict
        The bundle's manifest (``firmware``) or what the drop-in folder holds (``nxtosek``).
    rate : float
        The controller rate used, Hz (``nxtosek``: 1/period of ``sensors``).
    sensors : SensorModel or None
        ``nxtosek``: the sensor model the folder is built for.
    warning : str or None
        The design dynamics are unstable (the robot stays up for the built-in test only).
    """

    request: ExportRequest
    controller: object
    data: dict
    rate: float
    certificate: object = None
    sensors: SensorModel | None = None
    warning: str | None = None

    def measure(self, progress=NULL) -> dict:
        """Code size, stack and instructions (needs the ARM toolchain and QEMU).

        ``firmware``: :func:`.export.budget` per part on the Cortex-M4F, also written into
        ``manifest.json``; ``nxtosek``: :func:`.nxtosek_budget.budget_nxtosek` of
        ``balance_control`` on the NXT's ARM7TDMI, the EV3's ARM926EJ-S and a Cortex-M4F.
        """
        out = Path(self.request.out)
        if self.request.api == "nxtosek":
            from .nxtosek_budget import budget_nxtosek
            progress.stage("building for the NXT, the EV3 and a Cortex-M4F, counting instructions under QEMU")
            s = self.sensors
            return budget_nxtosek(out, offset=s.gyro_offset, counts_per_deg=s.gyro_scale * 3.141592653589793 / 180)
        from .export import budget
        progress.stage("building for the Cortex-M4F and counting instructions under QEMU")
        figures = budget(out)
        self.data["budget"] = figures
        files.write_text(out / "manifest.json", dumps(self.data, indent=2) + "\n")
        return figures


def run_export(request: ExportRequest, progress=NULL) -> ExportOutcome:
    """Design ``request.controller`` and write ``request.out`` (checked before the work):
    :func:`.export.export`, or with ``api="nxtosek"`` :func:`.export_nxtosek.export_nxtosek`
    after the host's sensor-level closed loop is checked to stay up."""
    from ..model.plant import Plant
    req = request
    x0 = parse_vector(vector_text(req.x0), 6, "--x0")
    if req.rate is not None:                       # a number, finite, in the designs' range
        checks.control_rate(req.rate, "--rate")
    if req.voltage_limit is not None:
        checks.voltage_limit(req.voltage_limit, "--voltage-limit")
        if req.api == "nxtosek":
            raise InputError("--voltage-limit is for --api firmware: the nxtOSEK drop-in's limit is the PWM's "
                             "+-100 % at the battery's voltage; leave it out")
    files.output_folder(req.out, "--out")          # new or empty, checked before the work
    plant = Plant(req.robot, "physics-linear")
    if req.api == "nxtosek":
        return _export_nxtosek(req, plant, x0)
    if req.sensors is not None:
        raise InputError(f"--sensors {req.sensors} is for --api nxtosek (the firmware bundle runs the "
                         "full-state law); leave it out or add --api nxtosek")
    import numpy as np

    from ..control import DesignOptions, build
    from .export import export
    rate = DEFAULT_RATE if req.rate is None else req.rate
    if not (np.isfinite(rate) and rate > 0):
        raise InputError(f"--rate = {rate:g} Hz must be a multiple of 100 Hz between 100 and 100000")
    progress.stage(f"designing {req.controller} at {rate:g} Hz")
    ctrl = build(req.controller, plant, DesignOptions(surface=req.surface, dt=1.0 / rate,
                                                           u_max=req.voltage_limit))
    progress.stage("writing the bundle and the host's reference run")
    data = export(plant.robot, ctrl, Path(req.out), precision=req.precision, rate=rate,
                  x0=x0, t_end=req.t_end, surface=req.surface, model=req.model)
    warning = None
    if not getattr(ctrl, "stable", True):
        warning = (f"the controller's design dynamics are unstable "
                   f"(eigenvalues {', '.join(f'{z:.3g}' for z in ctrl.eigenvalues)}); the robot stays up "
                   f"for the {req.t_end:g} s of the built-in test only")
    return ExportOutcome(request=req, controller=ctrl, data=data, rate=rate, warning=warning)


def _export_nxtosek(req: ExportRequest, plant, x0) -> ExportOutcome:
    """``api="nxtosek"``: the drop-in folder for nxtOSEK's ``balance_control``."""
    from ..control import DesignOptions
    from ..model.plant import Plant
    from ..model.robot import load_robot
    from ..sim.sensors import load_sensors, simulate_sensors
    from .export_nxtosek import export_nxtosek
    if req.precision != "float":
        raise InputError("--api nxtosek is float only (nxtOSEK's interface is float); leave out --precision")
    name = req.sensors or "nxt"                     # the drop-in's default: the NXT's sensors
    model = load_sensors(name, load_robot(req.robot) if name == "robot" else None)
    if model is None:
        raise InputError("--api nxtosek needs a sensor model (--sensors nxt, robot or FILE), not ideal")
    from .export_nxtosek import check_inputs
    check_inputs(plant.robot, model)                # finite as C floats, before the design
    if req.rate is not None and abs(req.rate * model.period - 1) > 1e-9:
        raise InputError(f"--rate = {req.rate:g} Hz differs from the sensors' period {model.period:g} s; "
                         "leave out --rate or set period in [sensors]")
    surface = "robust" if req.surface is None else req.surface
    from ..control.realloop import tune
    ctrl, cert = tune(req.controller, plant, model, DesignOptions(surface=surface, dt=model.period))
    if not cert.certified and not req.uncertified:
        more = f" (and {len(cert.reasons) - 1} more)" if len(cert.reasons) > 1 else ""
        raise InputError(f"controller {req.controller} is not certified for the loop that runs on robot "
                         f"{plant.robot.name} with sensors {model.name}: {cert.reasons[0]}{more}; "
                         f"`twip design --sensors {name} --controller {req.controller}` shows its certificate, "
                         "--uncertified writes the folder anyway")
    from ..sim.simulate import integration_substeps
    physics = Plant(plant.robot, "physics")
    check = simulate_sensors(physics, ctrl, x0, model, t_end=req.t_end,      # simulate's substeps rule
                             substeps=integration_substeps(physics, model.period))
    if check.result.fell:
        raise InputError(f"the host's sensor-level closed loop falls at t = {check.result.fall_time:.3f} s "
                         f"with controller {req.controller} (surface {surface}) and sensors {model.name}; "
                         "the folder would not balance the robot")
    data = export_nxtosek(plant.robot, ctrl, Path(req.out), model, certificate=cert.summary())
    return ExportOutcome(request=req, controller=ctrl, data=data, rate=1.0 / model.period, sensors=model,
                         certificate=cert)
