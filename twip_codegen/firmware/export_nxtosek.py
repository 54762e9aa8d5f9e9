"""``twip export --api nxtosek``: a folder that replaces nxtOSEK's balancer (``balancer.h``,
``balancer.c``, ``balancer_param.c``) in an nxtOSEK or EV3RT project, for any registered controller.

The folder holds ``balancer.h`` / ``balancer.c`` (``templates/nxtosek``: nxtOSEK's exact
``balance_init`` and ``balance_control`` signature and units, ``CMD_MAX``, ``DEG2RAD``,
``EXEC_PERIOD``, ``extern "C"`` for C++ callers, the sensor configuration folded into a const
struct, the faults handled as the top of ``balancer.c`` states), ``balancer_param.c`` (the
owner's tunables, initialised from the designed numbers: ``K_THETADOT``, ``K_PHIDOT``,
``BATTERY_GAIN``, ``BATTERY_OFFSET`` and the law's constants, or nxtOSEK's ``K_F``, ``K_I``,
``A_D``, ``A_R``) and the generated float C they need (``twip_f32*.c/h``).  ``balancer.c`` binds
only the controller's law (``twip_f32_<kind>_control_ref``) and, for the estimator, does not
call nxtOSEK's algorithm, so a build with ``--gc-sections`` links only those.  Nothing else: no
``main``, no start-up code, no semihosting.  Its budget on the NXT's, the EV3's and a
Cortex-M4F's processor is :func:`.nxtosek_budget.budget_nxtosek`.

The export packages the design it is given (``controller.law()``, ``balance_config``); it
designs nothing.  Command mapping: ``cmd_forward = CMD_MAX`` is ``K_THETADOT`` rad/s of the
wheels (nxtOSEK's 7.5) times the wheel radius, in m/s; ``cmd_turn = CMD_MAX`` is a right turn at
the yaw rate ``K_PHIDOT`` per cent of differential PWM (nxtOSEK's 25) gives on this robot's
planar linear model at the nominal battery (``NxtOsek.turn_gain``).
"""

from __future__ import annotations

import math
import shutil
from importlib.resources import files
from pathlib import Path
from string import Template

import numpy as np

from ..control.nxtosek import A_D, A_R, K_F, K_I, K_PHIDOT, K_THETADOT, NxtOsek
from ..core.errors import InputError
from ..core.files import atomic_folder, output_folder
from ..model.generated import generated_dir, manifest
from ..model.plant import Plant
from ..sim.sensors import BalanceConfig, SensorModel, balance_config
from .c_text import c_comment, c_float

__all__ = ["export_nxtosek", "check_inputs", "BUNDLE_SOURCES", "OWNER_FILES", "LOG_FILES", "law_globals"]

TEMPLATES = Path(str(files(__package__) / "templates" / "nxtosek"))
BUNDLE_SOURCES = ("twip_f32.h", "twip_f32.c", "twip_f32_cas.h", "twip_f32_cas.c", "twip_f32_balance.h",
                  "twip_f32_balance.c", "twip_f32_est_cas.h", "twip_f32_est_cas.c")
#: the files written from templates (the owner's part of the folder)
OWNER_FILES = ("balancer.h", "balancer.c", "balancer_param.c")
#: the logging hook, copied as they are (``templates/nxtosek_log``): a ring buffer of the rows
#: ``twip identify --log`` reads, filled after each ``balance_control`` call (docs/identify.md)
LOG_FILES = ("balancer_log.h", "balancer_log.c")
LOG_TEMPLATES = Path(str(files(__package__) / "templates" / "nxtosek_log"))
#: the sensor model's numbers that reach the C, with their units (for the float-range refusal)
SENSOR_UNITS = {"period": "s", "gyro_scale": "count/(rad/s)", "gyro_offset": "count", "gyro_offset_error": "count",
                "gyro_min": "count", "gyro_max": "count", "encoder_counts": "count per revolution",
                "battery_gain": "V/mV", "battery_offset": "V", "pwm_max": "%"}
#: the config fields the wrapper checks itself: the generated check sees them infinite
WRAPPER_CHECKED = {"gyro_min": -math.inf, "gyro_max": math.inf, "encoder_jump": math.inf}
#: nxtOSEK's own tunables (balancer_param.c), for the nxtosek controller: name, C type, value, unit
NXTOSEK_GLOBALS = (("K_F", "[4]", K_F, "V/rad, V/rad, V s/rad, V s/rad: theta, psi, theta_dot, psi_dot"),
                   ("K_I", "", K_I, "V/(rad s): the integral of the wheel-angle error"),
                   ("A_D", "", A_D, "1: low-pass factor of the wheel angle (its speed)"),
                   ("A_R", "", A_R, "1: low-pass factor of the speed command"))


def _f(value, name: str, unit: str) -> str:
    return c_float(value, "float", name, unit)


def _config_initializer(cfg: BalanceConfig) -> str:
    lines = []
    for name, kind in cfg._fields_:
        value = getattr(cfg, name)
        if kind is BalanceConfig._fields_[0][1]:              # int
            lines.append(f"    .{name} = {int(value)},")
        elif name == "ref_gain":
            v = list(value)
            lines.append("    .ref_gain = {" + ", ".join(
                "{" + f"{_f(v[2 * i], 'ref_gain', '1')}, {_f(v[2 * i + 1], 'ref_gain', '1')}" + "}"
                for i in range(3)) + "},")
        elif name == "nxt":
            lines.append("    .nxt = {" + ", ".join(_f(x, "nxt", "1") for x in value) + "},")
        else:
            lines.append(f"    .{name} = {_f(WRAPPER_CHECKED.get(name, value), name, 'config')},")
    return "\n".join(lines)


def _c_value(value, name: str, unit: str) -> tuple[str, str]:
    """The C declarator suffix and initializer of ``value`` (scalar, vector or matrix)."""
    arr = np.asarray(value, float)
    if arr.ndim == 0:
        return "", _f(float(arr), name, unit)
    if arr.ndim == 1:
        return f"[{arr.size}]", "{" + ", ".join(_f(v, name, unit) for v in arr) + "}"
    return (f"[{arr.shape[0]}][{arr.shape[1]}]",
            "{" + ", ".join("{" + ", ".join(_f(v, name, unit) for v in row) + "}" for row in arr) + "}")


def law_globals(law) -> list[dict]:
    """The law's constants as balancer_param.c's globals: ``<KIND>_<NAME>``, with unit and doc
    from the generated manifest (one source with the C struct's comments)."""
    layout = {c["name"]: c for c in manifest()["controllers"]}[law.kind]
    docs = {p["name"]: p for p in layout["parameters"]}
    out = []
    for name, value in law.constants.items():
        gname = f"{law.kind.upper()}_{name.upper()}"
        unit, doc = docs[name]["unit"], docs[name]["doc"]
        dims, init = _c_value(value, gname, unit)
        out.append({"global": gname, "member": name, "dims": dims, "init": init, "unit": unit, "doc": doc})
    return out


def check_inputs(robot, sensors: SensorModel) -> None:
    """The numbers the C is written from must be finite floats: one line naming the first that is not."""
    units = {p["key"]: p["unit"] for p in manifest()["parameters"]}
    for key in ("wheel_radius", "track_width"):
        c_float(robot.parameters[key], "float", key, units.get(key, "m"))
    for key, unit in SENSOR_UNITS.items():
        c_float(getattr(sensors, key), "float", f"[sensors] {key}", unit)


def export_nxtosek(robot, controller, out: Path, sensors: SensorModel, certificate: dict | None = None) -> dict:
    """Write the drop-in folder ``out`` (new or empty, atomically); returns what it holds.

    Parameters
    ----------
    robot : Robot
    controller : Controller
        Any registered controller, designed with ``dt = sensors.period`` (the export packages
        it: ``controller.law()`` and the estimator's ``balance_config``).
    out : Path
    sensors : SensorModel
        The robot's sensors (``nxt`` for an NXTway-GS, ``ev3`` for an EV3 robot): scales, ranges,
        battery model, period.
    certificate : dict, optional
        The law's real-loop certificate (:meth:`twip_codegen.control.realloop.Certificate.summary`),
        written as ``certificate.json``: what the design held it to, and the numbers.
    """
    out = output_folder(out, "out")
    dt = sensors.period
    law = controller.law()
    if law.state_size and abs(law.dt - dt) > 1e-12 * dt:
        raise InputError(f"the controller integrates with dt = {law.dt:g} s, the sensors' period is {dt:g} s")
    check_inputs(robot, sensors)
    plant = Plant(robot, "physics-linear")
    cfg = balance_config(plant, controller, sensors, dt)
    if cfg.algorithm == 2:
        raise InputError("a law on nxtOSEK's estimator (--estimator nxtosek) is a study, not a drop-in: "
                         "export the law with its own estimator, or the nxtosek controller")
    nxtosek = cfg.algorithm == 1
    r = robot.parameters["wheel_radius"]
    speed_gain = K_THETADOT * r
    turn_gain = NxtOsek(plant, dt).turn_gain
    name = getattr(controller, "name", law.kind)
    values = _template_values(robot, name, law, cfg, sensors, nxtosek, speed_gain, turn_gain)
    with atomic_folder(out) as tmp:
        c_dir = generated_dir() / "c"
        for src in BUNDLE_SOURCES:
            shutil.copyfile(c_dir / src, tmp / src)
        for src in OWNER_FILES:
            (tmp / src).write_text(Template((TEMPLATES / src).read_text()).substitute(**values))
        for src in LOG_FILES:
            shutil.copyfile(LOG_TEMPLATES / src, tmp / src)
        if certificate is not None:
            from ..core.jsonio import dumps
            (tmp / "certificate.json").write_text(dumps(certificate) + "\n")
    extra = ["certificate.json"] if certificate is not None else []
    return {"folder": str(out), "files": sorted([*OWNER_FILES, *LOG_FILES, *BUNDLE_SOURCES, *extra]),
            "controller": name, "kind": law.kind, "period": dt, "speed_gain": speed_gain,
            "turn_gain": turn_gain, "algorithm": "nxtosek" if nxtosek else "estimator",
            "law_entry": values["law_fn"], "tunables": values["tunables"], "sensors": sensors.summary()}


def _template_values(robot, name, law, cfg, sensors, nxtosek, speed_gain, turn_gain) -> dict:
    """What the three templates are filled with (every string through c_comment, every number
    through c_float)."""
    if nxtosek:
        tunables = [{"global": g, "dims": dims, "init": _c_value(v, g, unit)[1], "unit": unit, "doc": ""}
                    for g, dims, v, unit in NXTOSEK_GLOBALS]
        init_config = "\n".join([*(f"    balancer.config.nxt[{i}] = K_F[{i}];" for i in range(4)),
                                 "    balancer.config.nxt[4] = K_I;", "    balancer.config.nxt[5] = A_D;",
                                 "    balancer.config.nxt[6] = A_R;"])
        init_law = "    /* nxtOSEK's gains go into the config below; the law struct is not used */"
        law_fn = "twip_f32_none_control_ref"      # nxtOSEK's algorithm calls no law of twip_f32
        parts = "nxtOSEK's algorithm (twip_f32_balancer_nxtosek)"
        own = ("its numbers are used as they are, so it can replace this file (it must define "
               "K_THETADOT, K_PHIDOT, BATTERY_GAIN and BATTERY_OFFSET too, as nxtOSEK's does).")
        offset_rule = "PWM 0 on that call (nxtOSEK's algorithm subtracts the offset on every call)"
        note = "nxtOSEK's own algorithm, its published gains in balancer_param.c (TWIP_BAL_NXTOSEK)."
    else:
        tunables = law_globals(law)
        init_law = "\n".join(f"    memcpy(&law.law.{law.kind}.{t['member']}, &{t['global']}, sizeof {t['global']});"
                             for t in tunables)
        init_config = ""
        law_fn = f"twip_f32_{law.kind}_control_ref"
        parts = "the estimator and the step (twip_f32_balancer_estimate, _reference, _output)"
        first = tunables[0]["global"] if tunables else "K_THETADOT"
        own = (f"this law does not use them; linking that file instead of this one fails with an "
               f"undefined reference to {first}, it is not silently ignored.")
        offset_rule = ("PWM 0 until the first valid one (the estimator's offset tracker starts from it); "
                       "after that a notice only (the tracker follows the offset itself)")
        note = (f"Estimator: speed filter a = {cfg.speed_alpha:.4g}, offset tracker {cfg.offset_wn:.4g} rad/s "
                "(twip_codegen/sim/estimator.py rules).")
    decls = "\n".join(f"extern float {t['global']}{t['dims']};" for t in tunables)
    defs = "\n".join(f"/* [{c_comment(t['unit'])}] {c_comment(t['doc'])} */\n"
                     f"float {t['global']}{t['dims']} = {t['init']};" for t in tunables)
    per_percent = turn_gain / K_PHIDOT
    ctrl_init = "\n".join([f"    .kind = TWIP_CTRL_{law.kind.upper()},",
                           f"    .u_max = {_f(law.u_max, 'the voltage limit', 'V')},",
                           f"    .dt = {_f(law.dt, 'the control period', 's')},"])
    r = robot.parameters["wheel_radius"]
    law_text = "no law of twip_f32 (nxtOSEK's algorithm)" if nxtosek else f"only the {law.kind} law"
    return dict(
        robot=c_comment(robot.name), controller=c_comment(name), sensors=c_comment(sensors.name), kind=law.kind,
        period_ms=f"{1000 * sensors.period:g}", period_literal=_f(sensors.period, "period", "s"),
        speed_gain=f"{speed_gain:.4g}", turn_gain=f"{turn_gain:.4g}", wheel_radius=f"{r:g}",
        gyro_per_deg=f"{sensors.gyro_scale * math.pi / 180:.4g}",
        gyro_min=f"{sensors.gyro_min:g}", gyro_max=f"{sensors.gyro_max:g}",
        gyro_min_literal=_f(sensors.gyro_min, "[sensors] gyro_min", "count"),
        gyro_max_literal=_f(sensors.gyro_max, "[sensors] gyro_max", "count"),
        encoder_jump=f"{cfg.encoder_jump:.4g}", encoder_jump_literal=_f(cfg.encoder_jump, "encoder_jump", "count"),
        wheel_radius_literal=_f(r, "wheel_radius", "m"),
        turn_per_percent_literal=_f(per_percent, "turn rate per per cent", "rad/s"),
        uses_nxtosek=int(nxtosek), config_init=_config_initializer(cfg), controller_init=ctrl_init,
        init_law=init_law, init_config=init_config, law_fn=law_fn, algorithm_parts=parts, law_text=law_text,
        design_note=note, offset_rule=offset_rule, param_decls=decls, param_defs=defs, own_param_note=own,
        k_thetadot_literal=_f(K_THETADOT, "K_THETADOT", "rad/s"), k_phidot_literal=_f(K_PHIDOT, "K_PHIDOT", "%"),
        battery_gain_literal=_f(sensors.battery_gain, "[sensors] battery_gain", "V/mV"),
        battery_offset_literal=_f(sensors.battery_offset, "[sensors] battery_offset", "V"),
        tunables=[t["global"] for t in tunables])
