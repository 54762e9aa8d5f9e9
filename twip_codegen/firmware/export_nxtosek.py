"""``twip export --api nxtosek``: a folder that replaces nxtOSEK's balancer (``balancer.h``,
``balancer.c``) in an nxtOSEK or EV3 project, for any registered controller.

The folder holds ``balancer.h`` / ``balancer.c`` (``templates/nxtosek``: nxtOSEK's exact
``balance_init`` and ``balance_control`` signature and units, the controller and the sensor
configuration folded into const structs) and the generated float C they need
(``twip_f32*.c/h``: the laws, the estimator, the sensor-level step).  Nothing else: no ``main``,
no start-up code, no semihosting.  It builds as a host library (``cc -shared -fPIC DIR/*.c -lm``)
and for the Cortex-M4F; float only, no heap, no libm calls beyond ``sinf``/``cosf``/``sqrtf``
(:func:`budget_nxtosek` checks the undefined symbols of the ARM build).

Command mapping (stated, so that an owner knows what the numbers mean): ``cmd_forward = 100`` is
nxtOSEK's ``K_THETADOT`` (7.5 rad/s of the wheels) times the wheel radius, in m/s;
``cmd_turn = 100`` is a right turn at the yaw rate nxtOSEK's ``K_PHIDOT`` (25 % differential PWM
at the nominal battery) gives on this robot's planar linear model (``NxtOsek.turn_gain``).
"""

from __future__ import annotations

import json
import math
import re
import shutil
import tempfile
from importlib.resources import files
from pathlib import Path
from string import Template

from ..control.nxtosek import K_THETADOT, NxtOsek
from ..core.errors import InputError
from ..core.files import atomic_folder, output_folder
from ..model.generated import generated_dir
from ..model.plant import Plant
from ..sim.sensors import BalanceConfig, SensorModel, balance_config
from .export import ARM, _literal, _run, _tool, controller_initializer, stack_frames

__all__ = ["export_nxtosek", "budget_nxtosek", "BUNDLE_SOURCES", "ALLOWED_LIBM"]

TEMPLATES = Path(str(files(__package__) / "templates" / "nxtosek"))
BUNDLE_SOURCES = ("twip_f32.h", "twip_f32.c", "twip_f32_cas.h", "twip_f32_cas.c", "twip_f32_balance.h",
                  "twip_f32_balance.c", "twip_f32_est_cas.h", "twip_f32_est_cas.c")
#: the maths-library symbols the ARM build may call
ALLOWED_LIBM = {"sinf", "cosf", "sqrtf"}
#: symbols of the C library proper (not libm) the ARM build may call
ALLOWED_LIBC = {"memcpy", "memset"}


def _config_initializer(cfg: BalanceConfig) -> str:
    lines = []
    for name, kind in cfg._fields_:
        value = getattr(cfg, name)
        if kind is BalanceConfig._fields_[0][1]:              # int
            lines.append(f"    .{name} = {int(value)},")
        elif name == "ref_gain":
            v = list(value)
            lines.append("    .ref_gain = {" + ", ".join("{" + f"{_literal(v[2 * i], 'float')}, "
                                                          f"{_literal(v[2 * i + 1], 'float')}" + "}"
                                                          for i in range(3)) + "},")
        elif name == "nxt":
            lines.append("    .nxt = {" + ", ".join(_literal(x, "float") for x in value) + "},")
        else:
            lines.append(f"    .{name} = {_literal(value, 'float')},")
    return "\n".join(lines)


def export_nxtosek(robot, controller, out: Path, sensors: SensorModel, certificate: dict | None = None) -> dict:
    """Write the drop-in folder ``out`` (new or empty, atomically); returns what it holds.

    Parameters
    ----------
    robot : Robot
    controller : Controller
        Any registered controller, designed with ``dt = sensors.period``.
    sensors : SensorModel
        The robot's sensors (``nxt`` for an NXTway-GS): scales, ranges, battery model, period.
    certificate : dict, optional
        The law's real-loop certificate (:meth:`twip_codegen.control.realloop.Certificate.summary`),
        written as ``certificate.json``: what the design held it to, and the numbers.
    """
    out = output_folder(out, "out")
    dt = sensors.period
    law = controller.law()
    if law.state_size and abs(law.dt - dt) > 1e-12 * dt:
        raise InputError(f"the controller integrates with dt = {law.dt:g} s, the sensors' period is {dt:g} s")
    plant = Plant(robot, "physics-linear")
    cfg = balance_config(plant, controller, sensors, dt)
    r = robot.parameters["wheel_radius"]
    speed_gain = K_THETADOT * r
    turn_gain = NxtOsek(plant, dt).turn_gain
    name = getattr(controller, "name", law.kind)
    values = dict(robot=robot.name, controller=name, period_ms=f"{1000 * dt:g}",
                  speed_gain=f"{speed_gain:.4g}", turn_gain=f"{turn_gain:.4g}",
                  gyro_per_deg=f"{sensors.gyro_scale * math.pi / 180:.4g}",
                  speed_gain_literal=_literal(speed_gain, "float"), turn_gain_literal=_literal(turn_gain, "float"),
                  config_init=_config_initializer(cfg), controller_init=controller_initializer(law, "float"),
                  design_note=("nxtOSEK's own algorithm and published gains (TWIP_BAL_NXTOSEK)."
                               if cfg.algorithm == 1 else
                               f"Estimator: speed filter a = {cfg.speed_alpha:.4g}, offset tracker "
                               f"{cfg.offset_wn:.4g} rad/s (twip_codegen/sim/estimator.py rules)."))
    with atomic_folder(out) as tmp:
        c_dir = generated_dir() / "c"
        for src in BUNDLE_SOURCES:
            shutil.copyfile(c_dir / src, tmp / src)
        for src in ("balancer.h", "balancer.c"):
            (tmp / src).write_text(Template((TEMPLATES / src).read_text()).substitute(**values))
        if certificate is not None:
            from ..core.jsonio import dumps
            (tmp / "certificate.json").write_text(dumps(certificate) + "\n")
    extra = ["certificate.json"] if certificate is not None else []
    return {"folder": str(out), "files": sorted(["balancer.h", "balancer.c", *BUNDLE_SOURCES, *extra]),
            "controller": name, "kind": law.kind, "period": dt, "speed_gain": speed_gain,
            "turn_gain": turn_gain, "algorithm": "nxtosek" if cfg.algorithm == 1 else "estimator",
            "sensors": sensors.summary()}


def budget_nxtosek(folder: Path) -> dict:
    """Code size, stack upper bound and undefined symbols of ``balance_control`` for the
    Cortex-M4F (``-O2``, partial link with ``--gc-sections`` from ``balance_control``), and
    whether the undefined symbols stay within ``sinf``/``cosf``/``sqrtf`` and ``memcpy``/``memset``."""
    folder = Path(folder).resolve()
    gcc, ld, size, nm = (_tool(t) for t in ("arm-none-eabi-gcc", "arm-none-eabi-ld", "arm-none-eabi-size",
                                             "arm-none-eabi-nm"))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        objects = []
        for src in sorted(folder.glob("*.c")):
            obj = tmp / (src.stem + ".o")
            _run([gcc, *ARM, "-O2", "-std=c99", "-ffunction-sections", "-fdata-sections", "-fstack-usage",
                  "-Wall", "-Wextra", "-Werror", "-I", str(folder), "-c", str(src), "-o", str(obj)], tmp)
            objects.append(obj)
        frames = stack_frames(tmp)
        linked = tmp / "balance.o"
        entry = "balance_control"
        _run([ld, "-r", "--gc-sections", "-u", entry, "-u", "balance_init", "-e", entry,
              *map(str, objects), "-o", str(linked)], tmp)
        text, data, bss = (int(v) for v in _run([size, str(linked)], tmp).splitlines()[1].split()[:3])
        functions = [line.split()[-1] for line in _run([nm, "--defined-only", str(linked)], tmp).splitlines()
                     if re.search(r" [tT] ", line)]
        undefined = sorted(line.split()[-1] for line in _run([nm, "-u", str(linked)], tmp).splitlines()
                           if line.strip())
    return {"entry": entry, "text": text, "data": data, "bss": bss,
            "stack_upper_bound": sum(frames.get(f, 0) for f in functions), "functions": len(functions),
            "undefined_symbols": undefined,
            "only_allowed_calls": set(undefined) <= ALLOWED_LIBM | ALLOWED_LIBC}


def report_text(data: dict) -> str:
    return json.dumps(data, indent=2)
