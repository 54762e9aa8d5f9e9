"""`make bench`: the toolkit against what its users would otherwise write, on this machine.

Writes bench/results.json and bench/results.md.  Figures are medians over repeats with min and
max; ratios are between figures measured in this one run.  Nothing here is asserted.  The first
table is issue 14's: its goals, the figures before the work (the issue's text, measured at
commit 243e2bb with this script) and this run's.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from importlib import import_module
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
OUT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))            # derive/ (development time) is not installed
sys.path.insert(0, str(OUT))             # bench/fresh.py (the fresh-process part)
T_END, DT = 10.0, 1e-3
N_STEPS = int(T_END / DT)
X0 = np.array([0, 0.1, 0, 0, 0, 0])

# Issue 14: (figure, goal, before).  "Before" is the issue's text (make bench at 243e2bb; make
# derive 12.5 s on a quiet machine, 27.2 s in that bench run under load).
ISSUE14 = {
    "loop_ms": ("one 10 s closed loop at 1 kHz from Python (physics plant, SMC), ms", 1.3, 5.293),
    "loop_vs_c": ("the same loop: Python / plain C loop of the same generated code", 1.2, 5.293 / 4.89),
    "batch": ("batch, 10,000 trajectories x 10 s, all cores, RK4 steps/s", 2e7, 3.58e6),
    "rhs_us": ("`Plant.rhs` one state from Python, us", 5.0, 81.22),
    "derive_s": ("`make derive`, s", 6.0, 12.5),
    "smc_f32": ("float SMC law on the Cortex-M4F, instructions per call (QEMU icount)", 300, 369),
    "rk4_ops": ("RK4 step of the physics model, CasADi operations", None, 1782),
    "rk4_ns": ("RK4 step, plain C, ns", None, 449),
}


# Issue 23: start-up figures, (figure, goal s, command after the interpreter).  Wall time of a
# fresh process (interpreter start included), after one untimed warm-up run (compiled library
# cached); "python -c pass" is the interpreter alone, for reference.
STARTUP = {
    "import": ("`import twip_codegen`, s", 0.2, ["-c", "import twip_codegen"]),
    "robots": ("`twip robots`, s", 0.15, ["-m", "twip_codegen", "robots"]),
    "simulate": ("`twip simulate` (10 s, warm cache), s", 0.5, ["-m", "twip_codegen", "simulate", "--t-end", "10"]),
    "python": ("`python -c pass` (the interpreter alone), s", None, ["-c", "pass"]),
}


def bench_startup(repeats: int) -> dict:
    """Wall time (s) of each :data:`STARTUP` command in a fresh process, median over ``repeats``."""
    out = {}
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    for key, (_, _, argv) in STARTUP.items():
        cmd = [sys.executable, *argv]
        subprocess.run(cmd, check=True, capture_output=True, env=env, cwd=tempfile.gettempdir())  # warm
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True, env=env, cwd=tempfile.gettempdir())
            times.append(time.perf_counter() - t0)
        out[key] = stats(times)
    return out


def startup_table(st: dict) -> str:
    out = ["| start-up | goal | now: median [min, max] | |", "|---|---|---|---|"]
    for key, (name, goal, _) in STARTUP.items():
        value = st[key]["median"]
        out.append(f"| {name} | {_fmt(goal)} | {_span(st[key])} | {met(key, goal, value)} |")
    return "\n".join(out)


# Issue 24: (figure, goal, before, higher is better).  "Before" is the issue's text (this machine,
# quiet); the planar firmware step's "before" is the issue's 745 (the goal: unchanged or better).
ISSUE24 = {
    "batch_1000": ("batch, 1000 x 10 s, both cores, default options, RK4 steps/s (closed loop, SMC)",
                   2e7, 6.0e6, True),
    "robustness_s": ("`twip robustness --samples 1000 --spread 0.2 --seed 11` end to end, s", 6.0, 31.5, False),
    "demo_s": ("`make demo` end to end (warm cache), s", 8.0, None, False),
    "loop_ms": ("10 s closed loop at 1 kHz from Python, ms", 1.3, 2.15, False),
    "m4f_3d": ("3-D plant step on the Cortex-M4F (float RK4 step of the exported closed loop, QEMU "
               "icount), instructions", 800, 1354, False),
    "m4f_planar": ("planar plant step on the Cortex-M4F (float RK4 step; goal: unchanged or better), "
                   "instructions", 745, 745, False),
    "derive_s": ("`make derive`, s", 6.0, 13.8, False),
}


def stats(samples) -> dict:
    s = np.asarray(samples, float)
    return {"median": float(np.median(s)), "min": float(s.min()), "max": float(s.max()), "n": len(s)}


def repeat(fn, n) -> dict:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return stats(times)


DERIVE_PARTS = r"""
import json, sys, tempfile, time
from pathlib import Path
t0 = time.perf_counter()
from derive.eliminate import nonlinear_state_space
from derive.linearize import closed_form, linear_model
for m in ("physics", "paper", "paper-independent"):
    nonlinear_state_space(m)
linear_model("physics"); linear_model("paper"); closed_form()
t1 = time.perf_counter()
from derive.codegen.c_code import generate_c
from derive.codegen.functions import build_functions
fs = {c: build_functions(c + "_") for c in ("twip_cas", "twip_f32_cas")}
t2 = time.perf_counter()
with tempfile.TemporaryDirectory() as tmp:
    generate_c(fs["twip_cas"], Path(tmp), "twip_cas", "double", "")
    generate_c(fs["twip_f32_cas"], Path(tmp), "twip_f32_cas", "float", "")
t3 = time.perf_counter()
print(json.dumps({"sympy_derivation": t1 - t0, "casadi_translation": t2 - t1, "c_generation": t3 - t2}))
"""


def bench_derive(repeats: int) -> dict:
    parts, total = [], []
    for i in range(repeats):
        if i == 0:                       # the split once (it follows derive/'s internals: optional)
            out = subprocess.run([sys.executable, "-c", DERIVE_PARTS], cwd=ROOT, capture_output=True, text=True)
            if out.returncode == 0:
                parts.append(json.loads(out.stdout.strip().splitlines()[-1]))
        with tempfile.TemporaryDirectory() as tmp:
            code = ("import sys; from pathlib import Path; from derive.__main__ import generate; "
                    "generate(Path(sys.argv[1]), log=lambda *a: None)")
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", code, tmp], cwd=ROOT, check=True)
            total.append(time.perf_counter() - t0)
    from twip_codegen.model import native
    compile_times, extension_times = [], []
    include = native._python_include()
    for _ in range(min(repeats, 2)):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            native._build(Path(tmp) / "lib.so")
            compile_times.append(time.perf_counter() - t0)
            if include is not None:
                t0 = time.perf_counter()
                native._build(Path(tmp) / "ext.so", native._fast_sources(), ["-I", str(include)])
                extension_times.append(time.perf_counter() - t0)
    return {"make_derive_end_to_end_s": stats(total),
            **({f"{k}_s": stats([p[k] for p in parts]) for k in parts[0]} if parts else {}),
            "c_compile_runtime_library_s": stats(compile_times),
            **({"c_compile_extension_s": stats(extension_times)} if extension_times else {})}


def setup():
    import twip_codegen as twip
    plant = twip.Plant("nxtway-gs", "physics")
    ctrl = twip.SlidingMode.design(twip.Plant("nxtway-gs", "physics-linear"))
    return twip, plant, ctrl


def bench_single(quick: bool) -> dict:
    import control
    import scipy.integrate
    import sympy as sp
    twip, plant, ctrl = setup()
    law = ctrl.law()
    out = {}
    out["toolkit_simulate_s"] = repeat(lambda: twip.simulate(plant, ctrl, X0, T_END, DT), 30)
    out["toolkit_overhead_one_period_s"] = repeat(lambda: twip.simulate(plant, ctrl, X0, DT, DT), 200)

    def numpy_law(x):
        s = law.C @ x
        switching = law.reaching_gain * s / (np.abs(s) + law.boundary_layer)
        return np.clip(-law.K @ x - law.M @ switching, -law.u_max, law.u_max)

    # (a) SymPy lambdify + SciPy solve_ivp, one call per control period.
    from derive.eliminate import DIST, U, X, nonlinear_state_space
    from derive.symbols import PARAMETERS
    rhs = sp.lambdify(list(X) + list(U) + list(DIST) + [p.symbol for p in PARAMETERS],
                      list(nonlinear_state_space("physics").rhs), "math")
    p = plant.parameter_vector

    def lambdify_solve_ivp():
        x = X0.copy()
        for _ in range(N_STEPS):
            u = numpy_law(x)
            x = scipy.integrate.solve_ivp(lambda t, z, u=u: rhs(*z, *u, 0, 0, 0, *p), (0, DT), x).y[:, -1]
    out["sympy_lambdify_solve_ivp_s"] = repeat(lambdify_solve_ivp, 1 if quick else 3)

    # (b) python-control: the closed loop as one nlsys (continuous SMC), input_output_response.
    def closed(t, x, u, params):
        return plant.rhs(x, numpy_law(x))
    sys_cl = control.nlsys(closed, None, states=6, inputs=0, outputs=6)
    t = np.arange(N_STEPS + 1) * DT
    out["python_control_nlsys_s"] = repeat(lambda: control.input_output_response(sys_cl, t, 0, X0), 1 if quick else 3)

    # (c) CasADi's own Functions: per step from Python, and mapaccum.
    import casadi as ca

    from derive.codegen.functions import build_functions
    fs = {f.function.name(): f.function for f in build_functions("bench_")}
    out["casadi_operations"] = {name[len("bench_"):]: f.n_instructions() for name, f in fs.items()}
    smc_law, rk4 = fs["bench_smc_law"], fs["bench_rk4_step"]
    args = [law.C.reshape(-1), law.K.reshape(-1), law.M.reshape(-1), law.reaching_gain, law.boundary_layer]

    def casadi_per_step():
        x = ca.DM(X0)
        for _ in range(N_STEPS):
            u, _s = smc_law(x, *args)
            u = ca.fmin(ca.fmax(u, -law.u_max), law.u_max)
            x = rk4(x, u, ca.DM.zeros(3), p, DT)
    out["casadi_function_per_step_s"] = repeat(casadi_per_step, 1 if quick else 3)
    xs = ca.SX.sym("x", 6)
    u_s, _ = smc_law(xs, *[ca.DM(a) for a in args])
    u_s = ca.fmin(ca.fmax(u_s, -law.u_max), law.u_max)
    step = ca.Function("step", [xs], [rk4(xs, u_s, ca.DM.zeros(3), ca.DM(p), DT)])
    accum = step.mapaccum("accum", N_STEPS)
    out["casadi_mapaccum_s"] = repeat(lambda: accum(ca.DM(X0)), 3 if quick else 10)

    # (d) the generated C in a plain C loop, with the runtime library's flags (-O2).
    with tempfile.TemporaryDirectory() as tmp:
        exe = Path(tmp) / "loop"
        c_dir = ROOT / "generated" / "c"
        subprocess.run(["cc", "-O2", "-std=c99", "-g", "-I", str(c_dir), str(OUT / "loop.c"), str(c_dir / "twip.c"),
                        str(c_dir / "twip_cas.c"), "-lm", "-o", str(exe)], check=True)
        loop = json.loads(subprocess.run([str(exe), str(N_STEPS), "30"], capture_output=True, text=True,
                                         check=True).stdout)
        out["profile"] = profile(exe)
    # the same generated code as the toolkit's loop: the prepared closed-loop step
    out["plain_c_loop_s"] = {k: v * N_STEPS * 1e-9 for k, v in
                             zip(("median", "min", "max"), loop["closed_loop_step_prepared_ns"])}
    out["plain_c_loop_full_parameters_s"] = {k: v * N_STEPS * 1e-9 for k, v in
                                             zip(("median", "min", "max"), loop["closed_loop_step_ns"])}
    out["plain_c_ns_per_call"] = {k: dict(zip(("median", "min", "max"), v)) for k, v in loop.items()
                                  if k != "sink"}
    return out


def profile(exe: Path) -> dict:
    """callgrind's instruction counts per prepared closed-loop step, by function (what limits the
    loop: the generated arithmetic, the maths library, the control law)."""
    import shutil
    if not (shutil.which("valgrind") and shutil.which("callgrind_annotate")):
        return {"skipped": "valgrind missing"}
    n = 10000
    with tempfile.TemporaryDirectory() as tmp:
        cg = Path(tmp) / "cg.out"
        subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={cg}", str(exe), str(n), "0"],
                       capture_output=True, check=True)
        text = subprocess.run(["callgrind_annotate", "--inclusive=no", str(cg)], capture_output=True, text=True,
                              check=True).stdout
    per_function, total, section = {}, None, 0
    for line in text.splitlines():           # the summary: totals, then one line per file:function
        if line.startswith("Ir") and "file:function" in line:
            section = 1
            continue
        parts = line.split()
        if not parts or not parts[0].replace(",", "").isdigit():
            if section == 2:
                break                        # the end of the function list
            continue
        count = int(parts[0].replace(",", ""))
        if "PROGRAM" in line and "TOTALS" in line:
            total = count
        elif section:
            section = 2
            where = next(p for p in parts[1:] if ":" in p and not p.startswith("("))
            name = where.rsplit(":", 1)[-1]
            per_function[name] = per_function.get(name, 0) + count
    top = dict(sorted(per_function.items(), key=lambda kv: -kv[1])[:6])
    return {"steps": n, "instructions_per_step": (total or 0) / n,
            "by_function_per_step": {k: v / n for k, v in top.items()}}


def bench_batch(n_traj: int, chunk: int) -> dict:
    """In process, every core: simulate() runs each chunk on default_threads() C threads, through
    the lane kernel (lanes=True)."""
    from twip_codegen.sim.simulate import default_threads
    twip, plant, ctrl = setup()
    rng = np.random.default_rng(0)
    x0 = np.tile(X0, (n_traj, 1)) + rng.normal(0, 0.01, (n_traj, 6))
    threads = default_threads()
    times, fell = [], 0
    t0 = time.perf_counter()
    for start in range(0, n_traj, chunk):
        t1 = time.perf_counter()
        res = twip.simulate(plant, ctrl, x0[start:start + chunk], T_END, DT, threads=threads, lanes=True)
        times.append(time.perf_counter() - t1)
        fell += int(res.fell.sum())
        del res
    wall = time.perf_counter() - t0
    # a tenth of the batch on one thread, and on every thread without the lane kernel
    t1 = time.perf_counter()
    twip.simulate(plant, ctrl, x0[:n_traj // 10], T_END, DT, threads=1, lanes=True)
    one = time.perf_counter() - t1
    t1 = time.perf_counter()
    twip.simulate(plant, ctrl, x0[:n_traj // 10], T_END, DT, threads=threads, lanes=False)   # the lanes are the default
    scalar = time.perf_counter() - t1
    steps = n_traj * N_STEPS
    return {"trajectories": n_traj, "steps_per_trajectory": N_STEPS, "threads": threads, "chunk": chunk,
            "wall_s": wall, "rk4_steps_per_s": steps / wall,
            "rk4_steps_per_s_by_chunk": stats([chunk * N_STEPS / t for t in times]),
            "one_thread_rk4_steps_per_s": (n_traj // 10) * N_STEPS / one,
            "scalar_path_rk4_steps_per_s": (n_traj // 10) * N_STEPS / scalar, "fell": fell,
            "peak_memory_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def bench_dask(samples: int) -> dict:
    """The robustness study in process (C threads) and on a local Dask cluster of 2 processes
    (one C thread each: Dask sets OMP_NUM_THREADS=1 in its workers), same study."""
    from twip_codegen.model.robot import load_robot
    from twip_codegen.studies.robustness import Study, run_study
    robot = load_robot("nxtway-gs")
    study = Study(samples=samples, spread=0.2, seed=7, t_end=5.0)
    out = {"samples": samples, "t_end_s": study.t_end}
    for name, workers in (("in_process_s", None), ("dask_2_workers_s", 2)):
        t0 = time.perf_counter()
        run_study(robot, study, workers=workers)
        out[name] = time.perf_counter() - t0
    return out


def bench_issue24() -> dict:
    """Issue 24's own cases: the 1000 x 10 s batch with default options (lanes, threads),
    `twip robustness --samples 1000 --spread 0.2 --seed 11` and `make demo` end to end (each
    in a child process; its exit status is kept: a failing command is reported, not timed as a
    success), and the float exports' plant step (planar and 3-D) on the Cortex-M4F."""
    import shutil
    twip, plant, ctrl = setup()
    rng = np.random.default_rng(0)
    x0 = np.tile(X0, (1000, 1)) + rng.normal(0, 0.01, (1000, 6))
    twip.simulate(plant, ctrl, x0[:16], 0.1, DT)           # the library built and loaded
    times, cpu = [], []
    for _ in range(3):
        r0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
        twip.simulate(plant, ctrl, x0, T_END, DT)
        times.append(time.perf_counter() - t0)
        r1 = resource.getrusage(resource.RUSAGE_SELF)
        # user: the loop's arithmetic; system: mostly the first touch of the 800 MB of output pages
        cpu.append({"user_s": r1.ru_utime - r0.ru_utime, "system_s": r1.ru_stime - r0.ru_stime})
    out = {"batch_1000_rk4_steps_per_s": stats([1000 * N_STEPS / t for t in times]),
           "batch_1000_first_call_rk4_steps_per_s": 1000 * N_STEPS / times[0], "batch_1000_cpu_per_call": cpu}
    twip_cli = str(Path(sys.executable).parent / "twip")
    for key, cmd in (("robustness", [twip_cli, "robustness", "--samples", "1000", "--spread", "0.2",
                                     "--seed", "11"]),
                     ("demo", ["make", "-s", "demo"])):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, cwd=ROOT if key == "demo" else tmp, capture_output=True, text=True)
            out[f"{key}_s"] = time.perf_counter() - t0
            out[f"{key}_exit"] = proc.returncode
            if proc.returncode != 0:
                out[f"{key}_error"] = (proc.stderr.strip().splitlines() or ["no message"])[-1]
    if shutil.which("arm-none-eabi-gcc") and shutil.which("qemu-system-arm"):
        from twip_codegen.firmware.export import budget, export
        for model in ("physics", "physics-3d"):
            with tempfile.TemporaryDirectory() as tmp:
                export(plant.robot, ctrl, Path(tmp) / "fw", precision="float", rate=1000.0, model=model)
                b = budget(Path(tmp) / "fw")
            out[f"m4f_{model}_step_instructions"] = b["plant_step"]["instructions_per_call"]
    return out


def bench_sensors(quick: bool) -> dict:
    """The sensor-level loop (nxt sensors, robust SMC at 4 ms, 4 RK4 steps of 1 ms per period, as
    `twip robustness --sensors nxt`): 200 x 10 s (quick: 40), the scalar loop and the lanes, one
    thread and default_threads(); RK4 steps per second of wall and of CPU time (all threads)."""
    from twip_codegen.control import DesignOptions, build
    from twip_codegen.model.plant import Plant
    from twip_codegen.model.robot import load_robot
    from twip_codegen.sim.sensors import SENSOR_PRESETS, simulate_sensors
    from twip_codegen.sim.simulate import default_threads
    robot, model = load_robot("nxtway-gs"), SENSOR_PRESETS["nxt"]
    ctrl = build("smc", Plant(robot, "physics-linear"), DesignOptions(dt=model.period, surface="robust"))
    plant, n, substeps = Plant(robot, "physics"), 40 if quick else 200, 4
    x0 = np.tile(X0, (n, 1))
    steps = n * round(T_END / model.period) * substeps
    out = {"trajectories": n, "t_end_s": T_END, "substeps": substeps, "load_average_at_start": os.getloadavg()[0]}
    for lanes in (False, True):
        for threads in sorted({1, default_threads()}):
            walls, cpus = [], []
            for _ in range(1 if quick else 3):
                w, c = time.perf_counter(), time.process_time()
                simulate_sensors(plant, ctrl, x0, model, t_end=T_END, substeps=substeps, lanes=lanes, threads=threads)
                walls.append(time.perf_counter() - w)
                cpus.append(time.process_time() - c)
            key = f"{'lanes' if lanes else 'scalar'}_{threads}_threads"
            out[key + "_rk4_steps_per_s"] = stats([steps / t for t in walls])
            out[key + "_rk4_steps_per_cpu_s"] = stats([steps / t for t in cpus])
    return out


def bench_realloop(quick: bool) -> dict:
    """The real-loop design (`twip design --sensors nxt`): per law, the search from scratch (the
    design cache bypassed) and a later command's rebuild and certificate from the cache, s; and
    one certificate's parts: the linear spectral radius over the envelope and the box, the 14
    sensor-level runs."""
    from twip_codegen.control import DesignOptions, design_cache, realloop
    from twip_codegen.control.loop_requests import LOOP_LAWS
    from twip_codegen.model.plant import Plant
    from twip_codegen.model.robot import load_robot
    from twip_codegen.sim.sensors import SENSOR_PRESETS
    plant, model = Plant(load_robot("nxtway-gs"), "physics-linear"), SENSOR_PRESETS["nxt"]
    out = {"laws": {}}
    load = design_cache.load
    for name in LOOP_LAWS:
        row = {}
        for mode in ("search", "cached"):
            realloop._TUNED.clear()
            if mode == "search":
                design_cache.load = lambda inputs, cls: None
            try:
                t = time.perf_counter()
                _, cert = realloop.tune(name, plant, model, DesignOptions(dt=model.period))
                row[mode + "_s"] = time.perf_counter() - t
            finally:
                design_cache.load = load
        row["candidates"], row["certified"] = cert.candidates, cert.certified
        out["laws"][name] = row
    return out


def sensors_table(r: dict) -> str:
    out = [f"| sensor-level loop, {r['trajectories']} x {r['t_end_s']:g} s, {r['substeps']} RK4 steps per period "
           "| RK4 steps/s (wall), median [min, max] | per CPU s |", "|---|---|---|"]
    for key in [k[:-len("_rk4_steps_per_s")] for k in r if k.endswith("_rk4_steps_per_s")]:
        w, c = r[key + "_rk4_steps_per_s"], r[key + "_rk4_steps_per_cpu_s"]
        out.append(f"| {key.replace('_', ' ')} | {w['median']:.3g} [{w['min']:.3g}, {w['max']:.3g}] | "
                   f"{c['median']:.3g} |")
    return "\n".join(out)


def realloop_table(r: dict) -> str:
    out = ["| `twip design --sensors nxt`, per law | candidates | certified | search (s) | from the design cache (s) |",
           "|---|---|---|---|---|"]
    for name, row in r["laws"].items():
        out.append(f"| {name} | {row['candidates']} | {'yes' if row['certified'] else 'no'} | {row['search_s']:.2f} | "
                   f"{row['cached_s']:.2f} |")
    return "\n".join(out)


def issue24(r: dict) -> dict:
    """Issue 24's figures of this run: {key: (text, value)}; value None: not measured."""
    g, s, d = r.get("defaults", r.get("issue24", {})), r["single_trajectory"], r["derive"]
    loop = s["toolkit_simulate_s"]
    out = {"loop_ms": (_span(loop, 1e3), loop["median"] * 1e3),
           "derive_s": (_span(d["make_derive_end_to_end_s"]), d["make_derive_end_to_end_s"]["median"])}
    if "batch_1000_rk4_steps_per_s" in g:
        b = g["batch_1000_rk4_steps_per_s"]
        out["batch_1000"] = (_span(b), b["median"])
    for key in ("robustness", "demo"):
        if f"{key}_s" in g:
            ok = g[f"{key}_exit"] == 0
            out[f"{key}_s"] = (f"{g[f'{key}_s']:.3g}" + ("" if ok else f" (failed: {g[f'{key}_error']})"),
                               g[f"{key}_s"] if ok else None)
    for key, model in (("m4f_3d", "physics-3d"), ("m4f_planar", "physics")):
        n = g.get(f"m4f_{model}_step_instructions")
        out[key] = (f"{n:.0f}" if n is not None else "-", n)
    return out


def table24(r: dict) -> str:
    now = issue24(r)
    out = ["| the defaults end to end | goal | before | now | |", "|---|---|---|---|---|"]
    for key, (name, goal, before, higher) in ISSUE24.items():
        text, value = now.get(key, ("not measured", None))
        if value is None:
            verdict = "missed (not measured)" if text == "not measured" else "missed"
        else:
            verdict = "met" if (value >= goal if higher else value <= goal) else "missed"
        out.append(f"| {name} | {_fmt(goal)} | {_fmt(before)} | {text} | {verdict} |")
    return "\n".join(out)


def bench_firmware() -> dict:
    """Instructions per call of the float SMC law and of the RK4 step on the Cortex-M4F (QEMU
    -icount shift=0), as `twip export --report` measures them."""
    import shutil
    if not (shutil.which("arm-none-eabi-gcc") and shutil.which("qemu-system-arm")):
        return {"skipped": "arm-none-eabi-gcc or qemu-system-arm missing (make tools)"}
    from twip_codegen.firmware.export import budget, export
    twip, plant, ctrl = setup()
    out = {}
    for precision in ("float", "double"):
        with tempfile.TemporaryDirectory() as tmp:
            export(plant.robot, ctrl, Path(tmp) / "fw", precision=precision, rate=1000.0)
            b = budget(Path(tmp) / "fw")
        out[precision] = {"smc_instructions_per_call": b["controller"]["instructions_per_call"],
                          "rk4_instructions_per_call": b["plant_step"]["instructions_per_call"],
                          "smc_text_bytes": b["controller"]["text"], "rk4_text_bytes": b["plant_step"]["text"]}
    return out


def bench_overhead() -> dict:
    import timeit

    from twip_codegen.model import native
    twip, plant, ctrl = setup()
    lib = native.library()
    x, u, d, xd, p = (np.zeros(6), np.zeros(2), np.zeros(3), np.zeros(6), plant.parameter_vector)
    x[1] = 0.1
    ptrs = [native.as_double_ptr(a) for a in (p, x, u, d, xd)]

    def per_call(fn, number=20000):
        return stats([t / number * 1e6 for t in timeit.repeat(fn, number=number, repeat=7)])
    out = {"ctypes_call_us": per_call(lambda: lib.twip_rt_dynamics(native.PLANT_KINDS["physics"], 1, *ptrs)),
           "plant_rhs_python_us": per_call(lambda: plant.rhs(x, u)),
           "plant_jacobian_python_us": per_call(lambda: plant.jacobian(x, u)),
           "extension": native.fast_extension() is not None}
    law = native.CompiledLaw(ctrl.law())
    out["compiled_law_step_us"] = per_call(lambda: law.step(x))
    out["control_step_us"] = per_call(lambda: native.control_step(ctrl.law(), x), 2000)
    real = native.fast_extension
    native.fast_extension = lambda: None              # the ctypes fallback (no Python.h)
    try:
        slow = twip.Plant("nxtway-gs", "physics")
        out["plant_rhs_ctypes_fallback_us"] = per_call(lambda: slow.rhs(x, u))
    finally:
        native.fast_extension = real
    import scipy.integrate
    t0 = time.perf_counter()
    sol = scipy.integrate.solve_ivp(plant.ode(), (0, 0.2), [0, 0, 0.01, 0, 0, 0], rtol=1e-8, atol=1e-10)
    out["solve_ivp_plant_ode"] = {"wall_s": time.perf_counter() - t0, "rhs_calls": int(sol.nfev)}
    return out


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.3g}"


def _span(st: dict, scale: float = 1.0) -> str:
    return f"{st['median'] * scale:.3g} [{st['min'] * scale:.3g}, {st['max'] * scale:.3g}]"


def issue14(r: dict) -> dict:
    """Issue 14's figures of this run: {key: (now as 'median [min, max]' text, median)}."""
    s, o, b, d, fw = r["single_trajectory"], r["overhead"], r["batch"], r["derive"], r["firmware"]
    loop, c_loop = s["toolkit_simulate_s"], s["plain_c_loop_s"]
    rk4 = s["plain_c_ns_per_call"]["rk4_step_prepared_ns"]
    out = {"loop_ms": (_span(loop, 1e3), loop["median"] * 1e3),
           "loop_vs_c": (f"{loop['median'] / c_loop['median']:.3g} ({_span(c_loop, 1e3)} ms in C)",
                         loop["median"] / c_loop["median"]),
           "batch": (f"{_span(b['rk4_steps_per_s_by_chunk'])} by chunk; {b['rk4_steps_per_s']:.3g} overall "
                     f"({b['threads']} threads)", b["rk4_steps_per_s"]),
           "rhs_us": (_span(o["plant_rhs_python_us"]), o["plant_rhs_python_us"]["median"]),
           "derive_s": (_span(d["make_derive_end_to_end_s"]), d["make_derive_end_to_end_s"]["median"]),
           "rk4_ops": (f"{s['casadi_operations']['rk4_step_prepared']} prepared "
                       f"({s['casadi_operations']['rk4_step']} full)", s["casadi_operations"]["rk4_step_prepared"]),
           "rk4_ns": (_span(rk4) + " prepared", rk4["median"])}
    if "float" in fw:
        n = fw["float"]["smc_instructions_per_call"]
        out["smc_f32"] = (f"{n:.0f}", n)
    else:
        out["smc_f32"] = (fw.get("skipped", "-"), None)
    return out


def met(key: str, goal, now) -> str:
    if goal is None or now is None:
        return ""
    better_high = key == "batch"
    ok = now >= goal if better_high else now <= goal
    return "met" if ok else f"not met ({now / goal:.2g}x the goal)" if not better_high else \
        f"not met ({goal / now:.2g}x short)"


def table(r: dict) -> str:
    s = r["single_trajectory"]
    now = issue14(r)
    out = ["| speed against what users would write | goal | before | now: median [min, max] | |",
           "|---|---|---|---|---|"]
    for key, (name, goal, before) in ISSUE14.items():
        text, value = now[key]
        out.append(f"| {name} | {_fmt(goal)} | {_fmt(before)} | {text} | {met(key, goal, value)} |")
    tk = s["toolkit_simulate_s"]["median"]
    rows = [("toolkit `simulate` (compiled loop)", s["toolkit_simulate_s"]),
            ("(a) SymPy lambdify + SciPy solve_ivp per period", s["sympy_lambdify_solve_ivp_s"]),
            ("(b) python-control nlsys + input_output_response", s["python_control_nlsys_s"]),
            ("(c) CasADi Function per step from Python", s["casadi_function_per_step_s"]),
            ("(c) CasADi mapaccum", s["casadi_mapaccum_s"]),
            ("(d) generated C in a plain C loop (prepared)", s["plain_c_loop_s"]),
            ("(d) the same with the full-parameter functions", s["plain_c_loop_full_parameters_s"])]
    out += ["", "| one closed loop, 10 s at 1 kHz (physics plant, SMC) | median (s) | min | max | vs toolkit |",
            "|---|---|---|---|---|"]
    for name, st in rows:
        out.append(f"| {name} | {st['median']:.4g} | {st['min']:.4g} | {st['max']:.4g} | "
                   f"{st['median'] / tk:.3g}x |")
    b, d, o = r["batch"], r["derive"], r["overhead"]
    c = s["plain_c_ns_per_call"]
    out += ["", "| other | median [min, max] |", "|---|---|",
            f"| `simulate` of one control period (the Python side of a call) | "
            f"{_span(s['toolkit_overhead_one_period_s'], 1e6)} us |",
            f"| batch: {b['trajectories']} x {b['steps_per_trajectory']} steps in process, {b['threads']} threads | "
            f"{b['wall_s']:.1f} s; one thread: {b['one_thread_rk4_steps_per_s']:.3g} RK4 steps/s "
            f"({b['rk4_steps_per_s'] / b['one_thread_rk4_steps_per_s']:.2f}x with {b['threads']}); "
            f"scalar path (lanes=False): {b['scalar_path_rk4_steps_per_s']:.3g} |",
            f"| batch peak memory (process) | {b['peak_memory_MB']:.0f} MB |",
            f"| ctypes call of one compiled function (5 pointers) | {_span(o['ctypes_call_us'])} us |",
            f"| `Plant.rhs` / `Plant.jacobian` from Python (extension: {o['extension']}) | "
            f"{_span(o['plant_rhs_python_us'])} / {_span(o['plant_jacobian_python_us'])} us |",
            "| `Plant.rhs` through the ctypes fallback (no Python.h) | "
            f"{_span(o['plant_rhs_ctypes_fallback_us'])} us |",
            f"| `CompiledLaw.step` (one SMC call) / `control_step` | {_span(o['compiled_law_step_us'])} / "
            f"{_span(o['control_step_us'])} us |",
            "| `solve_ivp(plant.ode(), (0, 0.2))`, RK45 rtol 1e-8 | "
            f"{o['solve_ivp_plant_ode']['wall_s'] * 1e3:.1f} ms, "
            f"{o['solve_ivp_plant_ode']['rhs_calls']} rhs calls |",
            "| plain C, prepared: closed-loop step / RK4 step / dynamics; SMC call | "
            + " / ".join(f"{c[k]['median']:.0f} ns" for k in
                         ("closed_loop_step_prepared_ns", "rk4_step_prepared_ns", "dynamics_prepared_ns"))
            + f"; {c['smc_control_ns']['median']:.0f} ns |",
            "| plain C, full parameters: closed-loop step / RK4 step / dynamics | "
            + " / ".join(f"{c[k]['median']:.0f} ns" for k in ("closed_loop_step_ns", "rk4_step_ns", "dynamics_ns"))
            + " |",
            "| CasADi operations: dynamics / prepared / RK4 step / prepared / Jacobian / prepared | "
            + " / ".join(str(s["casadi_operations"][k]) for k in
                         ("dynamics", "dynamics_prepared", "rk4_step", "rk4_step_prepared", "dynamics_jacobian",
                          "dynamics_jacobian_prepared")) + " |",
            f"| `make derive` end to end | {_span(d['make_derive_end_to_end_s'])} s"
            + (f" (SymPy {d['sympy_derivation_s']['median']:.1f} s, CasADi translation "
               f"{d['casadi_translation_s']['median']:.1f} s, C generation {d['c_generation_s']['median']:.2f} s)"
               if "sympy_derivation_s" in d else "") + " |",
            f"| C compile at first use: runtime library (with 3 lane-kernel builds) / extension | "
            f"{d['c_compile_runtime_library_s']['median']:.1f} s / "
            f"{d.get('c_compile_extension_s', {}).get('median', float('nan')):.1f} s |"]
    if "dask" in r:
        k = r["dask"]
        out.append(f"| robustness study, {k['samples']} samples x {k['t_end_s']:g} s: in process (C threads) / "
                   f"Dask, 2 worker processes | {k['in_process_s']:.1f} s / {k['dask_2_workers_s']:.1f} s |")
    fw = r["firmware"]
    if "float" in fw:
        f32, f64 = fw["float"], fw["double"]
        out.append("| Cortex-M4F (QEMU icount), float / double: SMC call, RK4 step (instructions) | "
                   f"{f32['smc_instructions_per_call']:.0f}, {f32['rk4_instructions_per_call']:.0f} / "
                   f"{f64['smc_instructions_per_call']:.0f}, {f64['rk4_instructions_per_call']:.0f} |")
    return "\n".join(out)


README = ROOT / "docs" / "benchmarks.md"   # the page with the benchmark section
BEGIN, END = "<!-- bench:begin (bench/run.py writes this section) -->", "<!-- bench:end -->"


def _loop_goal(loop_ns: float, c_ns: float) -> str:
    """Issue 14's 1.3 ms goal for the 10 s loop against this run's medians (ns per period)."""
    goal_ns = 1.3e-3 / N_STEPS * 1e9
    if loop_ns <= goal_ns:
        return (f"The 1.3 ms goal ({goal_ns:.0f} ns per period) is met, with {goal_ns - loop_ns:.0f} ns per "
                "period to spare.")
    if c_ns < goal_ns:
        return (f"The 1.3 ms goal needs {goal_ns:.0f} ns per period; the plain C loop takes {c_ns:.0f} ns, so "
                f"the runtime's loop and the Python call would have to cost less than {goal_ns - c_ns:.0f} ns per "
                "period together.")
    return (f"The 1.3 ms goal needs {goal_ns:.0f} ns per period, {c_ns / goal_ns:.2f}x less than the plain C "
            "loop itself takes (median): what limits it is the generated arithmetic.")


def prose(r: dict) -> str:
    """What the figures say, computed from this run."""
    s, o, b = r["single_trajectory"], r["overhead"], r["batch"]
    c = s["plain_c_ns_per_call"]
    loop_ns = s["toolkit_simulate_s"]["median"] / N_STEPS * 1e9
    c_ns = c["closed_loop_step_prepared_ns"]["median"]
    py_us = s["toolkit_overhead_one_period_s"]["median"] * 1e6
    loop_min = s["toolkit_simulate_s"]["min"] / N_STEPS * 1e9
    c_min = c["closed_loop_step_prepared_ns"]["min"]
    lines = [f"One 10 s loop from Python costs {loop_ns:.0f} ns per control period (median; fastest run "
             f"{loop_min:.0f} ns) against {c_ns:.0f} ns ({c_min:.0f} ns) in the plain C loop of the same generated "
             f"code: {loop_ns / c_ns:.2f}x ({loop_min / c_min:.2f}x for the fastest runs). The Python side of a "
             f"`simulate` call is {py_us:.0f} us ({py_us * 1e3 / (loop_ns * N_STEPS) * 100:.1f} % of the loop); "
             "the rest is the runtime's C loop, which calls the law and the RK4 step separately, writes x, u and "
             "sigma of every period into the record and checks for a fall, and the load of the shared machine on "
             "the medians. " + _loop_goal(loop_ns, c_ns)]
    prof = s.get("profile", {})
    if "by_function_per_step" in prof:
        f = prof["by_function_per_step"]
        total = prof["instructions_per_step"]
        parts = ", ".join(f"`{k}` {v:.0f} ({v / total * 100:.0f} %)" for k, v in list(f.items())[:5])
        lines.append(f"callgrind (`valgrind --tool=callgrind bench/loop` of {prof['steps']} prepared closed-loop "
                     f"steps): {total:.0f} instructions per step; {parts}. The RK4 step is "
                     f"{s['casadi_operations']['rk4_step_prepared']} CasADi operations (prepared; "
                     f"{s['casadi_operations']['rk4_step']} with the parameters as inputs, 1782 before the "
                     "structured solve), with the sine and cosine of `generated/c/twip_sincos.h` inlined.")
    scaling = b["rk4_steps_per_s"] / b["one_thread_rk4_steps_per_s"]
    lines.append(f"The batch runs in process on {b['threads']} C threads with the GIL released, through the "
                 f"lane kernel (`lanes=True`; the scalar path: {b['scalar_path_rk4_steps_per_s']:.3g} RK4 steps/s): "
                 f"{b['rk4_steps_per_s']:.3g} RK4 steps/s, {scaling:.2f}x "
                 f"one thread ({b['one_thread_rk4_steps_per_s']:.3g}); the 2e7 goal needs "
                 f"{b['threads'] / 2e7 * 1e9:.0f} ns per closed-loop step per core, the loop takes about "
                 f"{b['threads'] / b['rk4_steps_per_s'] * 1e9:.0f} ns (it also writes x, u and sigma of every "
                 "period: 80 bytes per step).")
    lines.append(f"`Plant.rhs` of one state costs {o['plant_rhs_python_us']['median']:.2f} us through the "
                 f"extension `csrc/fastcall.c` (arrays by the buffer protocol, no copies), "
                 f"{o['plant_rhs_ctypes_fallback_us']['median']:.2f} us through the ctypes fallback used "
                 f"without Python.h, against {o['ctypes_call_us']['median']:.2f} us for one bare ctypes call "
                 "with five pointer arguments.")
    if "dask" in r:
        k = r["dask"]
        lines.append(f"A robustness study of {k['samples']} samples ({k['t_end_s']:g} s each, every controller "
                     f"row) takes {k['in_process_s']:.1f} s in process and {k['dask_2_workers_s']:.1f} s on a "
                     "local Dask cluster of 2 worker processes (cluster start included; Dask's workers get "
                     "OMP_NUM_THREADS=1, so each runs one C thread): Dask is for many machines.")
    return "\n\n".join(lines)


def readme_section(r: dict, md: str) -> str:
    return (f"{BEGIN}\n{md.split(chr(10), 2)[2].strip()}\n\n{prose(r)}\n{END}")


def update_readme(r: dict, md: str) -> bool:
    """Replace the README's benchmark section (between the markers) with this run's."""
    text = README.read_text()
    if BEGIN not in text or END not in text:
        return False
    head, rest = text.split(BEGIN, 1)
    tail = rest.split(END, 1)[1]
    README.write_text(head + readme_section(r, md) + tail)
    return True


def bench_identify(quick: bool) -> dict:
    """`twip identify` end to end: a 16 s log and a 10 s held-out log of a random robot
    that is not the preset (tests/test_identify_fit.py's robot 11), the CLI's wall and CPU time
    (the compiled model already cached: a first run adds its one compilation, compile_s), the
    unstable pole's error and the held-out tilt NRMSE against the preset's; goal <= 30 s."""
    from tests.test_identify_fit import MIN_POLE_CHANGE, _log
    from twip_codegen.identify.compiled import step_functions
    from twip_codegen.identify.sampler import perturbed_robot, unstable_pole
    robot = perturbed_robot("nxtway-gs", 11, min_pole_change=MIN_POLE_CHANGE, name="owner11")
    t = time.perf_counter()
    step_functions(len(robot.vector()), 2, True)
    out = {"compile_s": time.perf_counter() - t, "load_average_at_start": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory() as tmp:
        log = _log(robot, Path(tmp) / "run.csv", 11, 16.0, 1.0)
        hold = _log(robot, Path(tmp) / "holdout.csv", 1011, 10.0, 1.5)
        walls, cpus = [], []
        for _ in range(1 if quick else 3):
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            w = time.perf_counter()
            proc = subprocess.run([sys.executable, "-m", "twip_codegen", "identify", "--log", str(log), "--holdout",
                                   str(hold), "--out", str(Path(tmp) / "mine.toml"), "--json"], cwd=ROOT,
                                  capture_output=True, text=True, check=True)
            walls.append(time.perf_counter() - w)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
    summary = json.loads(proc.stdout)
    true_pole = unstable_pole(robot)
    fit = summary["holdout"][0]["nrmse"]
    out.update({"wall_s": stats(walls), "cpu_s": stats(cpus), "goal_s": 30.0,
                "pole_error": summary["unstable_pole"]["identified"] / true_pole - 1,
                "preset_pole_error": summary["unstable_pole"]["base"] / true_pole - 1,
                "tilt_nrmse": fit["identified"]["tilt"], "preset_tilt_nrmse": fit["base"]["tilt"],
                "estimated": list(summary["estimates"]), "kept_at_base": summary["fixed_at_base"],
                "iterations": summary["solver"]["iterations"]})
    return out


# --- `twip report` with the fronts (goal: <= 20 s on 2 cores), best of 3 (the designs cached) ---
def bench_report(quick: bool) -> dict:
    """`twip report --robot nxtway-gs` into a fresh folder, a child process each run; the first run
    fills the design cache (not counted when there are 3)."""
    times, status = [], 0
    for _ in range(2 if quick else 4):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            proc = subprocess.run([sys.executable, "-m", "twip_codegen", "report", "--robot", "nxtway-gs", "--out",
                                   str(Path(tmp) / "r")], cwd=ROOT, capture_output=True, text=True)
            times.append(time.perf_counter() - t0)
            status = status or proc.returncode
    warm = times[1:]
    return {"report_s": stats(warm), "report_best_s": min(warm), "report_first_s": times[0], "exit": status,
            "goal_s": 20.0, "load_average": os.getloadavg()}


# The parts of the bench, in order: name -> function of ``quick`` returning a JSON-ready dict.  A
# part is one function and one line here; a part whose dict has a ``markdown`` entry gets that
# table in results.md (bench/fresh.py's part does).  --part NAME runs one alone.
PARTS = {"derive": lambda q: bench_derive(1 if q else 3), "single": bench_single,
         "overhead": lambda q: bench_overhead(), "batch": lambda q: bench_batch(1000 if q else 10000, 500),
         "dask": lambda q: bench_dask(50 if q else 100), "firmware": lambda q: bench_firmware(),
         "startup": lambda q: bench_startup(3 if q else 10), "defaults": lambda q: bench_issue24(),
         "sensors": bench_sensors, "realloop": bench_realloop, "identify": bench_identify, "report": bench_report,
         "fresh": lambda q: import_module("fresh").bench_issue38(q)}
RESULT_KEYS = {"single": "single_trajectory"}      # a part's key in results.json, if not its name
OPTIONAL = {"dask"}                                 # extras: a failure is reported, the bench goes on


def compose(results: dict) -> str:
    """results.md: the tables of the parts, then each part's own ``markdown`` table."""
    extra = [r["markdown"] for r in results.values() if isinstance(r, dict) and "markdown" in r]
    return ("# Benchmarks (`make bench`)\n\n" + table(results) + "\n\n" + table24(results) + "\n\n"
            + startup_table(results["startup"]) + "\n\n"
            + (sensors_table(results["sensors"]) + "\n\n" if "sensors" in results else "")
            + (realloop_table(results["realloop"]) + "\n\n" if "realloop" in results else "")
            + "".join(m + "\n\n" for m in extra)
            + f"{results['machine']['affinity']} cores; load average "
            f"{results['machine']['load_average_at_start'][0]:.1f} "
            f"at the start, {results['machine']['load_average_at_end'][0]:.1f} at the end; "
            f"the bench took {results['bench_wall_s']:.0f} s.\n")


def main() -> int:
    parser = argparse.ArgumentParser(description="make bench: the speed figures against their goals; "
                                     "writes bench/results.json, bench/results.md and the README's section "
                                     "(all parts only; one --part is printed, nothing written)")
    parser.add_argument("--quick", action="store_true", help="fewer repeats and smaller batches")
    parser.add_argument("--startup", action="store_true", help="the start-up part alone (= --part startup)")
    parser.add_argument("--part", choices=sorted(PARTS), help="run this part alone and print its JSON")
    parser.add_argument("--merge", action="store_true",
                        help="with --part: also put the part's figures into bench/results.json and results.md, "
                             "the other parts' kept from the last full run")
    args = parser.parse_args()
    quick = args.quick
    if args.startup:                      # this part alone: printed, nothing written
        print(startup_table(bench_startup(3 if quick else 10)))
        return 0
    if args.part:
        out = PARTS[args.part](quick)
        print(json.dumps({k: v for k, v in out.items() if k != "markdown"}, indent=2))
        if "markdown" in out:
            print(out["markdown"])
        if args.merge:
            results = json.loads((OUT / "results.json").read_text())
            results[RESULT_KEYS.get(args.part, args.part)] = out
            (OUT / "results.json").write_text(json.dumps(results, indent=2) + "\n")
            (OUT / "results.md").write_text(compose(results))
        return 0
    t_start = time.perf_counter()
    results = {"machine": {"cpus": os.cpu_count(), "affinity": len(os.sched_getaffinity(0)),
                           "python": platform.python_version(),
                           "processor": platform.processor() or platform.machine(),
                           "load_average_at_start": os.getloadavg()}}
    for name, part in PARTS.items():
        print(f"{name} ...", flush=True)
        try:
            results[RESULT_KEYS.get(name, name)] = part(quick)
        except Exception as err:
            if name not in OPTIONAL:
                raise
            results[f"{name}_error"] = f"{type(err).__name__}: {err}"
    results["machine"]["load_average_at_end"] = os.getloadavg()
    results["bench_wall_s"] = time.perf_counter() - t_start
    (OUT / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    md = compose(results)
    (OUT / "results.md").write_text(md)
    print(md)
    if not quick and update_readme(results, md):
        print(f"updated the benchmark section of {README}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
