"""Firmware export: a self-contained bundle for the QEMU mps2-an386 board (Cortex-M4F).

The bundle holds the generated C of one precision, the robot and controller folded into const
structs (``twip_config.h``), an example ``main.c`` running the controller in closed loop against
the plant model, start-up code, a linker script, a Makefile (``all run check size measure``), the
host's expected values (``expected.csv``, from :func:`twip_codegen.sim.simulate` in double) with
``check.py``, and ``manifest.json``.  Templates are files under ``templates/firmware``.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import shutil
import subprocess
import tempfile
from importlib.resources import files
from pathlib import Path
from string import Template

import numpy as np

from ..core import checks
from ..core.defaults import DEFAULT_SURFACE, DEFAULT_T_END, DEFAULT_X0
from ..core.errors import InputError, TwipError
from ..core.files import atomic_folder, output_folder
from ..model.generated import STATE_NAMES, generated_dir, manifest
from ..model.plant import Plant
from ..model.robot import Robot
from ..sim.simulate import simulate
from .c_text import c_comment, c_float

__all__ = ["export", "TOLERANCE", "budget"]

TEMPLATES = Path(str(files(__package__) / "templates" / "firmware"))
# Host (double, x86-64) against target: double is the same IEEE arithmetic with another libm
# (newlib's sin/cos may differ from glibc's by an ulp), so 1e-9 of each signal's scale; float
# carries a unit round-off of 6e-8 through a stable closed loop for thousands of steps, which
# measured here stays near 1e-5 of the scale: 1e-3 leaves a margin of about 100.
TOLERANCE = {"double": 1e-9, "float": 1e-3}
API = {"double": ("twip", "twip_cas"), "float": ("twip_f32", "twip_f32_cas")}
# The firmware's plant for each model it can run (suffixes of the API's prefix): the prepared split,
# its derived constants' type and the function computing them once, and the RK4 step taking them.
PLANT_STEP = {"physics": "_rk4_step_prepared", "physics-3d": "_rk4_step_3d_prepared"}
PLANT_PREPARE = {"physics": ("_prepared", "_prepare"), "physics-3d": ("_prepared_3d", "_prepare_3d")}
ARM = ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"]


def _literal(value: float, precision: str, name: str = "value", unit: str = "1") -> str:
    return c_float(value, precision, name, unit)


def _array(values, precision: str, name: str = "value", unit: str = "1") -> str:
    return ", ".join(_literal(v, precision, name, unit) for v in np.asarray(values, float).reshape(-1))


def _matrix(M, precision: str, name: str = "value", unit: str = "1") -> str:
    return "{" + ", ".join("{" + _array(row, precision, name, unit) + "}" for row in np.asarray(M, float)) + "}"


comment_text = c_comment       # the one escaping function (c_text.py), under its old name here


def _render(name: str, **values) -> str:
    return Template((TEMPLATES / name).read_text()).substitute(**values)


def controller_initializer(law, precision: str) -> str:
    """C99 designated initializer of a generated ``twip_controller`` holding ``law``."""
    lines = [f"    .kind = TWIP_CTRL_{law.kind.upper()},",
             f"    .u_max = {_literal(law.u_max, precision, 'the voltage limit', 'V')},",
             f"    .dt = {_literal(law.dt, precision, 'the control period', 's')},"]
    if law.constants:
        fields = []
        for name, value in law.constants.items():
            arr = np.asarray(value, float)
            what = f"the {law.kind} law's {name}"
            text = _matrix(arr, precision, what) if arr.ndim == 2 else (
                "{" + _array(arr, precision, what) + "}" if arr.ndim == 1 else _literal(float(arr), precision, what))
            fields.append(f"        .{name} = {text}")
        lines.append(f"    .law.{law.kind} = {{\n" + ",\n".join(fields) + "\n    }")
    return "\n".join(lines)


def export(robot: Robot, controller, out: Path, precision: str = "float", rate: float = 1000.0,
           x0=DEFAULT_X0, t_end: float = DEFAULT_T_END, surface: str = DEFAULT_SURFACE,
           model: str = "physics") -> dict:
    """Write a firmware bundle into ``out``; returns its manifest.

    Parameters
    ----------
    robot : Robot
    controller : Controller
        Any registered controller (its ``law()``), designed on the robot's linear model; a law
        with state must be designed with ``dt = 1 / rate``.
    out : Path
        Folder to create (must not exist or be empty); written atomically: a temporary folder
        beside it is renamed at the end.
    precision : {"float", "double"}
    rate : float
        Controller rate in Hz, a multiple of 100 (one CSV row every 10 ms), 100 to 100000.
    x0 : sequence of 6 floats
        Initial state of the built-in plant.
    t_end : float
        Duration, s.
    model : {"physics", "physics-3d"}
        The plant the firmware's built-in closed loop integrates (``*_rk4_step_prepared`` or
        ``*_rk4_step_3d_prepared``, after ``*_prepare`` or ``*_prepare_3d`` once), and the host
        simulation it is checked against.
    """
    if model not in PLANT_STEP:
        raise InputError(f"--model must be one of {', '.join(PLANT_STEP)} for export, got {model!r}")
    if precision not in API:
        raise InputError(f"--precision must be float or double, got {precision!r}")
    if not (math.isfinite(rate) and 100 <= rate <= 100000 and abs(rate / 100 - round(rate / 100)) < 1e-9):
        raise InputError(f"--rate = {rate:g} Hz must be a multiple of 100 Hz between 100 and 100000 "
                         "(one CSV row every 10 ms)")
    if not (math.isfinite(t_end) and 0 < t_end <= 600):
        raise InputError(f"--t-end = {t_end:g} s must be in (0, 600]")
    x0 = np.asarray(x0, float)
    out = output_folder(out, "out")           # new (in an existing folder) or empty
    dt = 1.0 / rate
    n_steps = checks.control_steps(t_end, dt, "--t-end", "1/--rate")
    every = int(round(rate / 100))
    api, cas = API[precision]
    plant = Plant(robot, model)
    law = controller.law()

    res = simulate(plant, controller, x0, t_end=n_steps * dt, dt=dt)
    if res.fell:
        raise InputError(f"the host simulation falls at t = {res.fall_time:.3f} s with this surface "
                         "and initial state; the bundle would only demonstrate a fall")
    rows = np.column_stack([res.t, res.x, res.u])[::every]

    fmt = ",".join(["%.17g" if precision == "double" else "%.9g"] * 9)
    robot_init = ",\n".join(f"    {_literal(v, precision, s['key'], s['unit'])}   /* {s['key']} [{s['unit']}] */"
                            for v, s in zip(robot.vector(), manifest()["parameters"]))
    controller_init = controller_initializer(law, precision)
    values = dict(robot=comment_text(robot.name), surface=comment_text(surface), precision=precision,
                  rate=f"{rate:g}", kind=law.kind, controller=comment_text(getattr(controller, "name", law.kind)),
                  dt=f"{dt:g}", dt_literal=_literal(dt, precision, "1/--rate", "s"), n_steps=n_steps,
                  t_end=f"{t_end:g}",
                  print_every=every, api=api, cas=cas, real=precision, robot_init=robot_init,
                  controller_init=controller_init, x0_init=_array(x0, precision, "--x0", "SI"), row_format=fmt,
                  plant_step=api + PLANT_STEP[model], plant_prepared=api + PLANT_PREPARE[model][0],
                  plant_prepare=api + PLANT_PREPARE[model][1])

    with atomic_folder(out) as tmp:      # built beside out, renamed into place at the end
        c_dir = generated_dir() / "c"
        # the double C calls twip_sin/twip_cos (twip_sincos.h); the float C calls sinf/cosf
        sincos = ("twip_sincos.h",) if cas == "twip_cas" else ()
        for name in (f"{api}.h", f"{api}.c", f"{cas}.h", f"{cas}.c", *sincos):
            shutil.copyfile(c_dir / name, tmp / name)
        for name in ("startup.c", "mps2-an386.ld", "check.py"):
            shutil.copyfile(TEMPLATES / name, tmp / name)
        for name in ("twip_config.h", "main.c", "Makefile"):
            (tmp / name).write_text(_render(name, **values))
        header = "t," + ",".join(STATE_NAMES) + ",V_L,V_R"
        np.savetxt(tmp / "expected.csv", rows, delimiter=",", header=header, comments="", fmt="%.17g")
        digest = hashlib.sha256()
        for name in sorted(p.name for p in tmp.iterdir()):
            digest.update(name.encode() + b"\0" + (tmp / name).read_bytes())
        data = {
            "input_hash": digest.hexdigest(), "generated_input_hash": manifest()["input_hash"],
            "versions": manifest()["versions"], "robot": robot.name, "robot_parameters": robot.parameters,
            "controller": {"name": getattr(controller, "name", law.kind), "kind": law.kind,
                           "surface": surface, "dt": law.dt, "voltage_limit": law.u_max,
                           **{k: np.asarray(v).tolist() for k, v in law.constants.items()},
                           "eigenvalues": [[complex(z).real, complex(z).imag]
                                           for z in getattr(controller, "eigenvalues", [])]},
            "model": model, "plant_step": api + PLANT_STEP[model],
            "precision": precision, "rate_hz": rate, "dt": dt, "n_steps": n_steps, "t_end": t_end,
            "x0": x0.tolist(),
            "state": [dict(s) for s in manifest()["state"]], "input": [dict(s) for s in manifest()["input"]],
            "csv_columns": header.split(","), "tolerance": TOLERANCE[precision],
            "tolerance_meaning": "per column: max |target - host| / max |host|",
            "board": "QEMU mps2-an386 (Cortex-M4F)",
        }
        from ..core.jsonio import json_safe  # strict JSON: an infinite voltage limit is null
        (tmp / "manifest.json").write_text(json.dumps(json_safe(data), indent=2, allow_nan=False) + "\n")
    return data


def _tool(name: str) -> str:
    path = shutil.which(name)
    if not path:
        raise TwipError(f"{name} is not installed: `make tools` (or apt-get install gcc-arm-none-eabi "
                        "libnewlib-arm-none-eabi qemu-system-arm) installs it")
    return path


def _run(cmd, cwd) -> str:
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise TwipError(f"{' '.join(map(str, cmd))} failed:\n{proc.stdout}{proc.stderr}")
    return proc.stdout


def stack_frames(folder: Path, stems: tuple[str, ...] | None = None) -> dict[str, int]:
    """Function name -> stack frame, bytes, from the ``*.su`` files GCC's ``-fstack-usage`` wrote
    into ``folder`` (those of the sources ``stems`` only, if given)."""
    frames = {}
    for su in (folder.glob("*.su") if stems is None else (folder / f"{stem}.su" for stem in stems)):
        for line in su.read_text().splitlines():
            where, nbytes, _kind = line.split("\t")
            frames[where.rsplit(":", 1)[-1]] = int(nbytes)
    return frames


def budget(bundle: Path) -> dict:
    """Code size, stack and instruction counts of the controller call and of the plant RK4 step.

    Sizes: the bundle's objects of the generated C (its Makefile's, compiled once for ``app.elf``
    and ``measure.elf``) are partially linked with ``--gc-sections`` keeping only what one entry
    point (the bundle's ``*_<kind>_control`` or its plant step) reaches, then measured with ``arm-none-eabi-size``.
    Stack: the sum of ``-fstack-usage`` frames of every function so kept, an upper bound of the
    deepest call chain.  Instructions: ``make measure`` in QEMU with ``-icount shift=0``
    (averaged over 1000 calls, loop overhead subtracted).
    """
    bundle = Path(bundle).resolve()   # the linker runs in a temporary folder: no relative paths
    meta = json.loads((bundle / "manifest.json").read_text())
    api, cas = API[meta["precision"]]
    _tool("arm-none-eabi-gcc")
    ld, size, nm = _tool("arm-none-eabi-ld"), _tool("arm-none-eabi-size"), _tool("arm-none-eabi-nm")
    _run(["make", "-s", f"{api}.o", f"{cas}.o"], bundle)          # with their -fstack-usage files
    objects = [bundle / f"{api}.o", bundle / f"{cas}.o"]
    frames = stack_frames(bundle, (api, cas))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        out = {}
        kind = meta["controller"]["kind"]
        plant_entry = meta.get("plant_step", f"{api}_rk4_step")
        for part, entry in (("controller", f"{api}_{kind}_control"), ("plant_step", plant_entry)):
            linked = tmp / f"{part}.o"
            _run([ld, "-r", "--gc-sections", "-u", entry, "-e", entry, *map(str, objects), "-o", str(linked)], tmp)
            text, data, bss = (int(v) for v in _run([size, str(linked)], tmp).splitlines()[1].split()[:3])
            functions = [line.split()[-1] for line in _run([nm, "--defined-only", str(linked)], tmp).splitlines()
                         if re.search(r" [tT] ", line)]
            undefined = sorted(line.split()[-1] for line in _run([nm, "-u", str(linked)], tmp).splitlines()
                               if line.strip())
            out[part] = {"entry": entry, "text": text, "data": data, "bss": bss,
                         "stack_upper_bound": sum(frames.get(f, 0) for f in functions),
                         "functions": sorted(functions), "undefined_symbols": undefined}
    measured = _run(["make", "-s", "measure"], bundle)
    counts = dict(line.split(",") for line in measured.splitlines() if "," in line)
    out["controller"]["instructions_per_call"] = float(counts["instructions_per_controller_call"])
    out["plant_step"]["instructions_per_call"] = float(counts["instructions_per_rk4_step"])
    return out
