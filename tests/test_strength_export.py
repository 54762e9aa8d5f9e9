"""The exported firmware bundle's C, built and run on the host, against the Python design run by
the host runtime, for every law and every option the export takes.

The bundle's ``main.c`` runs the controller in closed loop with the plant's RK4 step and prints a
row every 10 ms.  Here it is compiled with the host's C compiler (a stub for the semihosting
call), run, and its rows compared with :func:`twip_codegen.simulate` of the same controller
object on the same robot, model, rate, initial state and duration, to ``TOLERANCE[precision]``
of each signal's scale: every registered law (none, smc, lqr, lqi, smc-linear, ismc, sta,
nxtosek), both precisions, both plants (``physics``, ``physics-3d``), the designed and robust
surfaces (the paper's falls from this state: the export refuses it), three rates and another
robot.  The generated C of each precision is compiled once (it is the same in every bundle:
checked by hash) and linked with each bundle's ``main.c``.
"""

from __future__ import annotations

import hashlib
import subprocess

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.control import DesignOptions, build, controller_names
from twip_codegen.firmware.export import API, TOLERANCE, export

from .conftest import require_tool

X0 = (-0.05, 0.1, 0.02, 0.0, 0.1, -0.2)
T_END = 1.5
STUB = "void initialise_monitor_handles(void) {}\n"

CASES = [(name, "double", "physics", "designed", 1000.0, "nxtway-gs") for name in controller_names()]
CASES += [
    ("smc", "float", "physics", "designed", 1000.0, "nxtway-gs"),
    ("lqi", "float", "physics", "designed", 500.0, "nxtway-gs"),
    ("sta", "double", "physics-3d", "designed", 1000.0, "nxtway-gs"),
    ("ismc", "float", "physics-3d", "robust", 1000.0, "nxtway-gs"),
    ("smc", "double", "physics", "robust", 1000.0, "nxtway-gs"),
    ("lqr", "double", "physics", "designed", 200.0, "nxtway-gs"),
    ("ismc", "double", "physics", "designed", 1000.0, "ev3way-et"),
]


@pytest.fixture(scope="module")
def objects(tmp_path_factory):
    """``{precision: (folder, hash of the generated sources, [object files])}``, filled on first use."""
    require_tool("gcc")
    return {"root": tmp_path_factory.mktemp("host-objects")}


def _sources(out, precision):
    return [out / f"{name}.c" for name in API[precision]]


def _host_binary(objects, out, precision):
    sources = _sources(out, precision)
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in sources)
                            + b"".join(p.read_bytes() for p in sorted(out.glob("*.h")) if p.name != "twip_config.h")
                            ).hexdigest()
    if objects.get(precision, (None, None))[0] != digest:
        build_dir = objects["root"] / f"{precision}-{digest[:8]}"
        build_dir.mkdir(exist_ok=True)
        objs = []
        for src in sources:
            obj = build_dir / (src.stem + ".o")
            subprocess.run(["gcc", "-O1", "-std=c99", "-I", str(out), "-c", str(src), "-o", str(obj)], check=True)
            objs.append(obj)
        objects[precision] = (digest, objs)
    (out / "stub.c").write_text(STUB)
    exe = out / "host.elf"
    subprocess.run(["gcc", "-O1", "-std=c99", "-I", str(out), str(out / "main.c"), str(out / "stub.c"),
                    *map(str, objects[precision][1]), "-lm", "-o", str(exe)], check=True)
    return exe


@pytest.mark.parametrize("name, precision, model, surface, rate, robot", CASES,
                         ids=[f"{c[0]}-{c[1]}-{c[2]}-{c[3]}-{int(c[4])}Hz-{c[5]}" for c in CASES])
def test_exported_c_on_the_host_runs_the_python_design(objects, tmp_path, name, precision, model, surface, rate,
                                                       robot):
    design = twip.Plant(robot, "physics-linear")
    ctrl = build(name, design, DesignOptions(dt=1 / rate, surface=surface))
    out = tmp_path / "fw"
    t_end = 0.3 if name == "none" else T_END          # uncontrolled, the robot falls at 0.42 s
    export(design.robot, ctrl, out, precision=precision, rate=rate, x0=X0, t_end=t_end, surface=surface,
           model=model)
    proc = subprocess.run([str(_host_binary(objects, out, precision))], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-500:] + proc.stderr
    lines = [ln for ln in proc.stdout.strip().splitlines() if not ln.startswith("#")]
    assert lines[0] == "t,Xr,Xr_dot,theta_p,theta_p_dot,delta,delta_dot,V_L,V_R"
    rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    res = twip.simulate(twip.Plant(design.robot, model), ctrl, np.array(X0), t_end=t_end, dt=1 / rate, substeps=1)
    every = int(round(rate / 100))
    host = np.column_stack([res.t, res.x, res.u])[::every]
    assert rows.shape == host.shape
    scale = np.maximum(np.abs(host).max(axis=0), 1e-12)
    worst = (np.abs(rows - host).max(axis=0) / scale).max()
    assert worst <= TOLERANCE[precision], f"worst exported-host error {worst:.2e} of the signal scale"
    if name != "none":
        assert np.abs(host[:, 7:]).max() > 1e-3        # the law acted
    else:
        assert abs(host[-1, 3]) > 10 * abs(X0[2])        # and without one the robot falls
