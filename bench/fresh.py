"""`make bench`, issue 38: the figures as users meet them, each as the first call in a fresh process
and warm (a later call in the same process), beside the same run of its anchor (the plain C loop
``bench/loop.c``, the SciPy loop, the one-trajectory-at-a-time path, the bare interpreter).

Every child is a new ``python`` with the checkout on its path and its bytecode already compiled
(a warm-up run first: an installed package has its ``.pyc``); the machine is shared, so each figure
is the best and the median over several fresh processes.  Nothing here is asserted.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
HERE = Path(__file__).resolve().parent

# Issue 38's goals: key -> (figure, goal, higher is better)
GOALS = {
    "batch_default": ("batch 1000 x 10 s, default options (float64 record), RK4 steps/s", 2e7, True),
    "batch_metrics": ("batch 1000 x 10 s, keep='metrics' (no record), RK4 steps/s", 2e7, True),
    "batch_float32": ("batch 1000 x 10 s, keep='float32', RK4 steps/s", 2e7, True),
    "sensor_lanes": ("sensor-level lanes, 200 x 10 s, 4 period schedules, 2 threads, closed-loop (RK4) steps/s",
                     1e7, True),
    "loop_10s": ("one 10 s closed loop at 1 kHz from Python, s", None, False),
    "simulate_json": ("`twip simulate --t-end 10 --json`, x a bare interpreter", 12.0, False),
    "robots": ("`twip robots`, x a bare interpreter", 4.0, False),
}

BATCH = r"""
import json, resource, sys, time
import numpy as np
t0 = time.perf_counter()
import twip_codegen as twip
keep = sys.argv[1]
plant = twip.Plant("nxtway-gs", "physics")
ctrl = twip.SlidingMode.design(twip.Plant("nxtway-gs", "physics-linear"))
rng = np.random.default_rng(0)
x0 = np.tile([0, 0.1, 0, 0, 0, 0], (1000, 1)) + rng.normal(0, 0.01, (1000, 6))
twip.simulate(plant, ctrl, x0[:16], 0.1, 1e-3)      # the library loaded, the design made
setup = time.perf_counter() - t0
out = {"setup_s": setup, "calls": []}
for _ in range(3):
    r0, w0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
    res = twip.simulate(plant, ctrl, x0, 10.0, 1e-3, keep=keep)
    wall = time.perf_counter() - w0
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    out["calls"].append({"wall_s": wall, "user_s": r1.ru_utime - r0.ru_utime, "system_s": r1.ru_stime - r0.ru_stime})
    del res
out["peak_rss_MB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps(out))
"""

SENSORS = r"""
import json, sys, time
import numpy as np
from twip_codegen.control import DesignOptions, build
from twip_codegen.model.plant import Plant
from twip_codegen.model.robot import load_robot
from twip_codegen.sim.sensors import SENSOR_PRESETS, simulate_sensors
from twip_codegen.sim.timing import schedule
lanes = sys.argv[1] == "lanes"
robot, model = load_robot("nxtway-gs"), SENSOR_PRESETS["nxt"]
ctrl = build("smc", Plant(robot, "physics-linear"), DesignOptions(dt=model.period, surface="robust"))
plant, n, t_end, substeps = Plant(robot, "physics"), 200, 10.0, 4
n_steps = round(t_end / model.period)
# four schedules in one batch: the period, 5 % late, an overrun of 2 periods every 10th call, both
base = np.full(n_steps, model.period)
over = base.copy(); over[9::10] = 2 * model.period
kinds = [base, 1.05 * base, over, 1.05 * over]
periods = np.array([kinds[i % 4] for i in range(n)])
x0 = np.tile([0, 0.1, 0, 0, 0, 0], (n, 1))
simulate_sensors(plant, ctrl, x0[:8], model, t_end=0.1, substeps=substeps)    # library loaded
out = {"calls": [], "periods": n * n_steps, "rk4_steps": n * n_steps * substeps}
out["cpu"] = []
for _ in range(3):
    t0, c0 = time.perf_counter(), time.process_time()
    r = simulate_sensors(plant, ctrl, x0, model, t_end=t_end, substeps=substeps, periods=periods, lanes=lanes,
                         threads=2, seed=list(range(n)))
    out["calls"].append(time.perf_counter() - t0)
    out["cpu"].append(time.process_time() - c0)
out["fell"] = int(r.result.fell.sum())
print(json.dumps(out))
"""

LOOP = r"""
import json, time
import numpy as np
import twip_codegen as twip
plant = twip.Plant("nxtway-gs", "physics")
ctrl = twip.SlidingMode.design(twip.Plant("nxtway-gs", "physics-linear"))
twip.simulate(plant, ctrl, np.zeros(6), 0.001, 1e-3)      # the library loaded
calls = []
for _ in range(5):
    t0 = time.perf_counter()
    twip.simulate(plant, ctrl, [0, 0.1, 0, 0, 0, 0], 10.0, 1e-3)
    calls.append(time.perf_counter() - t0)
print(json.dumps({"calls": calls}))
"""

# The SciPy loop of `make bench`'s single-trajectory table without SymPy: the same law in numpy,
# the plant's compiled rhs, one solve_ivp (RK45) per control period.
SCIPY = r"""
import json, sys, time
import numpy as np
import scipy.integrate
import twip_codegen as twip
plant = twip.Plant("nxtway-gs", "physics")
law = twip.SlidingMode.design(twip.Plant("nxtway-gs", "physics-linear")).law()
t_end = float(sys.argv[1])
def numpy_law(x):
    s = law.C @ x
    return np.clip(-law.K @ x - law.M @ (law.reaching_gain * s / (np.abs(s) + law.boundary_layer)),
                   -law.u_max, law.u_max)
def run():
    x = np.array([0, 0.1, 0, 0, 0, 0.0])
    for _ in range(round(t_end / 1e-3)):
        u = numpy_law(x)
        x = scipy.integrate.solve_ivp(lambda t, z: plant.rhs(z, u), (0, 1e-3), x).y[:, -1]
calls = []
for _ in range(2):
    t0 = time.perf_counter(); run(); calls.append(time.perf_counter() - t0)
print(json.dumps({"calls": calls, "t_end": t_end}))
"""


def _env(pycache: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["PYTHONPYCACHEPREFIX"] = pycache                 # compiled once by the warm-up, read after
    return env


def _child(code: str, args: list[str], env: dict) -> dict:
    proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=env,
                          cwd=tempfile.gettempdir())
    if proc.returncode != 0:
        raise RuntimeError(f"bench child failed: {proc.stderr.strip().splitlines()[-1:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _fresh_warm(values_first: list[float], values_warm: list[float], higher: bool) -> dict:
    """Best and median of the first calls (one per fresh process) and of the later calls."""
    best = max if higher else min
    return {"first_best": best(values_first), "first_median": float(np.median(values_first)),
            "warm_best": best(values_warm), "warm_median": float(np.median(values_warm)),
            "processes": len(values_first)}


def _c_loop(n: int, reps: int) -> dict:
    """bench/loop.c built with the runtime library's flags: ns per prepared closed-loop step,
    the first repetition of a fresh process and the median of ``reps``."""
    with tempfile.TemporaryDirectory() as tmp:
        exe, c_dir = Path(tmp) / "loop", ROOT / "generated" / "c"
        subprocess.run(["cc", "-O2", "-std=c99", "-I", str(c_dir), str(HERE / "loop.c"), str(c_dir / "twip.c"),
                        str(c_dir / "twip_cas.c"), "-lm", "-o", str(exe)], check=True)
        first = [json.loads(subprocess.run([str(exe), str(n), "1"], capture_output=True, text=True,
                                           check=True).stdout)["closed_loop_step_prepared_ns"][0] for _ in range(3)]
        warm = json.loads(subprocess.run([str(exe), str(n), str(reps)], capture_output=True, text=True,
                                         check=True).stdout)["closed_loop_step_prepared_ns"][0]
    return {"first_ns": min(first), "warm_ns": warm}


def _wall(argv: list[str], env: dict, n: int) -> tuple[list[float], list[float]]:
    """Wall times and CPU times (user + system, of the child) of ``n`` fresh runs, s."""
    import resource
    walls, cpus = [], []
    for _ in range(n):
        r0, t0 = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter()
        subprocess.run([sys.executable, *argv], capture_output=True, check=True, env=env, cwd=tempfile.gettempdir())
        walls.append(time.perf_counter() - t0)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime)
    return walls, cpus


def bench_issue38(quick: bool) -> dict:
    """Issue 38's figures (see the module); the part's table is its ``markdown``."""
    procs = 2 if quick else 5
    out: dict = {"load_average_at_start": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory() as pycache:
        env = _env(pycache)
        _child(LOOP, [], env)                                    # bytecode compiled, library cached
        steps = 1000 * 10000
        for keep in ("float64", "metrics", "float32"):
            runs = [_child(BATCH, [keep], env) for _ in range(procs)]
            first = [steps / r["calls"][0]["wall_s"] for r in runs]
            warm = [steps / c["wall_s"] for r in runs for c in r["calls"][1:]]
            key = {"float64": "batch_default", "metrics": "batch_metrics", "float32": "batch_float32"}[keep]
            cpu_first = [steps / (r["calls"][0]["user_s"] + r["calls"][0]["system_s"]) for r in runs]
            out[key] = {**_fresh_warm(first, warm, True), "first_per_cpu_s_best": max(cpu_first),
                        "first_call_system_s": float(np.median([r["calls"][0]["system_s"] for r in runs])),
                        "first_call_user_s": float(np.median([r["calls"][0]["user_s"] for r in runs])),
                        "peak_rss_MB": float(np.median([r["peak_rss_MB"] for r in runs]))}
        c = _c_loop(10000, 30)
        # the anchor of the batch: the plain C loop on each of the 2 cores, keeping no record
        out["batch_anchor"] = {"first_best": 2e9 / c["first_ns"], "warm_best": 2e9 / c["warm_ns"],
                               "note": "plain C loop (bench/loop.c), prepared step, x 2 cores, no record"}
        for mode in ("lanes", "scalar"):
            runs = [_child(SENSORS, [mode], env) for _ in range(max(2, procs - 2))]
            n_periods = runs[0]["periods"]
            out[f"sensor_{mode}"] = {**_fresh_warm([n_periods / r["calls"][0] for r in runs],
                                                   [n_periods / t for r in runs for t in r["calls"][1:]], True),
                                     "first_per_cpu_s_best": max(n_periods / r["cpu"][0] for r in runs),
                                     "rk4_per_period": runs[0]["rk4_steps"] / n_periods, "fell": runs[0]["fell"]}
        runs = [_child(LOOP, [], env) for _ in range(procs)]
        out["loop_10s"] = _fresh_warm([r["calls"][0] for r in runs], [t for r in runs for t in r["calls"][1:]], False)
        out["loop_anchor_c"] = {"first_best": c["first_ns"] * 1e4 * 1e-9, "warm_best": c["warm_ns"] * 1e4 * 1e-9}
        t_scipy = 1.0 if quick else 10.0
        runs = [_child(SCIPY, [str(t_scipy)], env) for _ in range(1 if quick else 2)]
        scale = 10.0 / t_scipy
        out["loop_anchor_scipy"] = _fresh_warm([r["calls"][0] * scale for r in runs],
                                               [r["calls"][1] * scale for r in runs], False)
        bare, bare_cpu = _wall(["-c", "pass"], env, 3 * procs)
        out["python_s"] = {"best": min(bare), "median": float(np.median(bare)), "cpu_best": min(bare_cpu)}
        for key, argv in (("simulate_json", ["-m", "twip_codegen", "simulate", "--t-end", "10", "--json"]),
                          ("robots", ["-m", "twip_codegen", "robots"])):
            times, cpu = _wall(argv, env, 3 * procs)
            out[key] = {"best_s": min(times), "median_s": float(np.median(times)),
                        "ratio_best": min(times) / min(bare), "ratio_median": float(np.median(times) / np.median(bare)),
                        "cpu_best_s": min(cpu), "cpu_ratio_best": min(cpu) / min(bare_cpu)}
    out["load_average_at_end"] = os.getloadavg()[0]
    out["markdown"] = table(out)
    return out


def _verdict(key: str, value: float) -> str:
    _, goal, higher = GOALS[key]
    if goal is None:
        return ""
    ok = value >= goal if higher else value <= goal
    return "met" if ok else "missed"


def table(r: dict) -> str:
    """The part's table: each figure's first call in a fresh process (best of the processes,
    their median) and warm, beside its anchor's."""
    g = lambda v: f"{v:.3g}"  # noqa: E731
    rows = ["| fresh process and warm (2 cores, shared machine: best of several fresh processes, median in "
            "brackets; CPU time: user + system of the process, all its threads) | goal | "
            "first call, fresh process | warm | anchor: first call / warm | |", "|---|---|---|---|---|---|"]
    anchor = r["batch_anchor"]
    for key in ("batch_default", "batch_metrics", "batch_float32"):
        b = r[key]
        rows.append(f"| {GOALS[key][0]}; first call's system time {b['first_call_system_s']:.2f} s, peak memory "
                    f"{b['peak_rss_MB']:.0f} MB | {g(GOALS[key][1])} | {g(b['first_best'])} ({g(b['first_median'])}; "
                    f"per CPU-second x 2: {g(2 * b['first_per_cpu_s_best'])}) | "
                    f"{g(b['warm_best'])} ({g(b['warm_median'])}) | plain C loop x 2 cores: {g(anchor['first_best'])} "
                    f"/ {g(anchor['warm_best'])} | {_verdict(key, b['first_best'])} |")
    s, sc = r["sensor_lanes"], r["sensor_scalar"]
    k = s["rk4_per_period"]
    rows.append(f"| {GOALS['sensor_lanes'][0]}: the plant's RK4 steps of 1 ms, {k:.0f} per control period "
                f"(control periods/s in brackets after the median) | 1e+07 | {g(k * s['first_best'])} "
                f"({g(k * s['first_median'])}; {g(s['first_best'])} periods/s; per CPU-second x 2: "
                f"{g(2 * k * s['first_per_cpu_s_best'])}) | {g(k * s['warm_best'])} "
                f"({g(k * s['warm_median'])}; {g(s['warm_best'])} periods/s) | the scalar path: "
                f"{g(k * sc['first_best'])} / {g(k * sc['warm_best'])} | "
                f"{_verdict('sensor_lanes', k * s['first_best'])} |")
    lp, c, sp = r["loop_10s"], r["loop_anchor_c"], r["loop_anchor_scipy"]
    rows.append(f"| {GOALS['loop_10s'][0]} | - | {g(lp['first_best'])} ({g(lp['first_median'])}) | "
                f"{g(lp['warm_best'])} ({g(lp['warm_median'])}) | plain C loop {g(c['first_best'])} / "
                f"{g(c['warm_best'])}; SciPy loop {g(sp['first_best'])} / {g(sp['warm_best'])} | |")
    for key in ("simulate_json", "robots"):
        v = r[key]
        rows.append(f"| {GOALS[key][0]} ({v['best_s'] * 1e3:.0f} ms) | {g(GOALS[key][1])} | {v['ratio_best']:.3g} "
                    f"({v['ratio_median']:.3g}; CPU time: {v['cpu_ratio_best']:.3g}) | - | `python -c pass`: "
                    f"{r['python_s']['best'] * 1e3:.1f} ms | "
                    f"{_verdict(key, v['ratio_best'])} |")
    rows.append("")
    rows.append(f"Load average {r['load_average_at_start']:.1f} at the start of this part, "
                f"{r['load_average_at_end']:.1f} at its end.")
    return "\n".join(rows)
