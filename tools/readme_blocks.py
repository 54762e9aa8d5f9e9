"""Writes the README's generated blocks from the commands that compute them (``make readme``).

``python tools/readme_blocks.py README.md [--cheap] [--only NAME ...]`` runs each block's
``twip`` command lines, renders the block from their output (JSON, or the files they write) and
replaces the text between ``<!-- gen:NAME:begin (...) -->`` and ``<!-- gen:NAME:end -->``; the
begin marker names the command lines. Every sentence of a block that states a result (which
controller has the smallest offset, which rows keep every robot up) is computed from the numbers,
not typed. All blocks are rendered before anything is written, and the README is replaced in one
rename (``twip_codegen.files.write_text``): a command that fails leaves it as it was (exit 2).

Blocks are ``cheap`` (a few seconds: ``tests/test_readme.py`` renders them again and compares
them with the README) or ``expensive`` (minutes: the 1000-sample study, the Caltech report, the
timed runs), which only ``make readme`` runs; ``--cheap`` rewrites the cheap ones alone. A block
that states a time measures it: wall and CPU time (user + system of the command's processes,
``resource.getrusage``) of the command run as a child process, with the machine's cores, CPU model
and load average, which the block states.

``make demo`` writes the report blocks (``tools/readme_report.py``) and ``make bench`` the
benchmark section (``bench/run.py``); ``HAND_WRITTEN`` lists the README's sections that still hold
figures outside any generated block, each with the reason (the test keeps the list complete).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import platform
import re
import resource
import shlex
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

import readme_report  # noqa: E402  (tools/ is not a package)

# ---------------------------------------------------------------------------------------------
# Running commands


def twip_json(command: str) -> dict:
    """``twip ARGS --json`` run in this process (``twip_codegen.cli.main``): its JSON output."""
    from twip_codegen import cli
    argv = shlex.split(command)
    assert argv[0] == "twip", command
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = cli.main(argv[1:])
    if status != 0:
        raise RuntimeError(f"{command}: exit {status}: {err.getvalue().strip()[-500:]}")
    return json.loads(out.getvalue())


def twip_refusal(command: str) -> str:
    """The one-line error of ``twip ARGS`` that must exit 2 (checked before any work)."""
    from twip_codegen import cli
    argv = shlex.split(command)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = cli.main(argv[1:])
    if status != 2:
        raise RuntimeError(f"{command}: exit {status}, not the refusal (2)")
    return err.getvalue().strip()


def machine() -> str:
    """The machine a timing was measured on: cores and CPU model."""
    model = platform.processor() or "unknown CPU"
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    return f"{os.cpu_count()} cores, {model}"


@dataclass
class Timed:
    wall: float        # s
    cpu: float         # s, user + system of the child processes
    load: tuple        # load average (1 min) before and after
    stdout: str


def timed(command: str, cwd: Path) -> Timed:
    """Run ``twip ARGS`` as a child process (this interpreter's ``twip_codegen``), measured."""
    argv = shlex.split(command)
    assert argv[0] == "twip", command
    before_load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "twip_codegen", *argv[1:]], cwd=cwd,
                          capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise RuntimeError(f"{command}: exit {done.returncode}: {done.stderr.strip()[-500:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return Timed(wall, cpu, (before_load, os.getloadavg()[0]), done.stdout)


def timing_text(t: Timed) -> str:
    return (f"{t.wall:.1f} s wall, {t.cpu:.1f} s CPU (user + system), measured by `make readme` on "
            f"{machine()}, load average {t.load[0]:.1f} before and {t.load[1]:.1f} after")


# ---------------------------------------------------------------------------------------------
# Formatting


def g(x, digits: int = 3) -> str:
    """A number as the README prints it: ``digits`` significant digits, no trailing zeros."""
    if x is None:
        return "-"
    return f"{x:.{digits}g}"


def pct(x: float) -> str:
    return f"{100 * x:.1f} %".replace(".0 %", " %")


def and_list(names: list[str]) -> str:
    names = list(names)
    if len(names) <= 1:
        return "".join(names)
    return ", ".join(names[:-1]) + " and " + names[-1]


def table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def pole_text(z: complex) -> str:
    if abs(z.imag) < 1e-9 * max(1.0, abs(z)):
        return g(z.real)
    return f"{g(z.real)} +- {g(abs(z.imag))}j"


# ---------------------------------------------------------------------------------------------
# The blocks


@dataclass
class Block:
    name: str
    commands: list[str]            # the twip command lines (C stands for each of `over`)
    cost: str                      # "cheap" (the test renders it again) or "expensive"
    render: Callable[["Block", Path], str]
    over: tuple = ()               # values of C in the command lines
    note: str = ""                 # what the marker says besides the commands

    def lines(self) -> list[str]:
        """Every command line run, C replaced by each value of ``over``."""
        out = []
        for c in self.commands:
            out += [c.replace(" C ", f" {v} ") for v in self.over] if " C " in c else [c]
        return out

    def begin(self) -> str:
        shown = "; ".join(f"`{c}`" for c in self.commands)
        if self.over:
            shown += f", C in {' '.join(self.over)}"
        return f"<!-- gen:{self.name}:begin (make readme writes this block from {shown}: tools/readme_blocks.py) -->"

    def end(self) -> str:
        return f"<!-- gen:{self.name}:end -->"


OFFSET_ROWS = ("ismc", "lqi", "sta", "lqr", "smc", "smc --surface designed", "smc --surface paper", "none")


def _offsets(block: Block, tmp: Path) -> str:
    results = {}
    for c in block.over:
        d = twip_json(block.commands[0].replace(" C ", f" {c} "))
        results[c] = d
    return render_offsets(results)


def render_offsets(results: dict) -> str:
    """The offsets block from ``twip simulate --json`` outputs by controller option."""
    rows, up = [], {}
    for c, d in results.items():
        if d["outcome"] == "up":
            up[c] = d["final"]
            rows.append([f"`{c}`", "up", g(d["final"]["Xr"], 2), g(d["final"]["theta_p"], 2)])
        else:
            rows.append([f"`{c}`", f"{d['outcome']} at {g(d['fall_time'])} s", "-", "-"])
    ranked = sorted(up, key=lambda c: abs(up[c]["Xr"]))
    text = [table(["controller", "outcome", "Xr at 20 s (m)", "theta_p at 20 s (rad)"], rows), ""]
    if ranked:
        text.append(f"Smallest position offset left: `{ranked[0]}` ({g(abs(up[ranked[0]]['Xr']), 2)} m), "
                    + "then " + ", ".join(f"`{c}` ({g(abs(up[c]['Xr']), 2)} m)" for c in ranked[1:])
                    + ".")
    fell = [f"`{c}`" for c, d in results.items() if d["outcome"] != "up"]
    if fell:
        text.append(f"{and_list(fell)} {'falls' if len(fell) == 1 else 'fall'}.")
    return "\n".join(text).strip()


def _design(block: Block, tmp: Path) -> str:
    return render_design(twip_json(block.commands[0]))


def render_design(d: dict) -> str:
    poles = [complex(*p) for p in d["poles"]]
    shown = [p for p in poles if p.imag >= 0]
    check = d["check"]
    lo, hi = d["gain_range"]
    return (f"For the NXTway-GS at +-{pct(d['box']['body_mass'])}, {g(d['rate_hz'] / 1000)} kHz: "
            f"{d['robots_evaluated']:,} robots evaluated, sliding poles {', '.join(pole_text(p) for p in shown)}, "
            f"G in [{g(lo, 2)}, {g(hi, 3)}], bound {g(d['mismatch_bound'])} 1/s, reaching gain "
            f"{g(d['reaching_gain'])}, boundary layer {d['boundary_layer']:.2f}, "
            f"{d['voltage_needed']:.2f} V needed of {g(d['voltage_limit'])} V. The check on fresh robots: "
            f"{check['robots']} robots x {len(check['initial_states'])} initial states, {check['t_end']:g} s: "
            f"{check['stayed_up']} of {check['runs']} runs stay up and {check['settled']} settle the angle; "
            f"the reaching condition holds for {check['reaching_held']} of {check['robots']} robots "
            f"(worst {check['worst_ratio']:.2f} k).")


LABELS = {"smc-robust": "smc-robust", "smc-linear": "smc-linear (its inner linear law)",
          "ismc": "ismc (robust surface)", "sta": "sta (robust surface)", "lqr": "lqr (discrete)",
          "lqi": "lqi (discrete)", "nxtosek": "nxtosek (published gains)",
          "smc-designed": "smc-designed (designed surface, paper's rho)", "smc-paper": "smc-paper (paper's surface)",
          "uncontrolled": "uncontrolled"}


def render_study(d: dict, t: Timed | None, sensors: bool = False) -> str:
    """A robustness study's summary from its ``--json`` output; the sentences from its numbers."""
    s = d["summary"]
    rows = []
    for name, r in sorted(s.items(), key=lambda kv: (-kv[1]["stay_up"], -kv[1]["settle_within"],
                                                      kv[1]["angle_settling_time_median"] or 1e9)):
        med, p90 = r["angle_settling_time_median"], r["angle_settling_time_p90"]
        rows.append([LABELS.get(name, name), pct(r["stay_up"]), pct(r["settle_within"]),
                     "-" if med is None else f"{g(med)} / {g(p90)}"])
    study = d["study"]
    text = [table(["controller", "stay up", f"settle within {g(study['settle_within'])} s",
                   "angle settling median / 90 % (s)"], rows), ""]
    all_up = [n for n, r in s.items() if r["stay_up"] == 1.0]
    settled = {n: r["angle_settling_time_median"] for n, r in s.items()
               if r["settle_within"] == 1.0 and r["angle_settling_time_median"] is not None}
    sentence = f"{len(all_up)} of {len(s)} rows keep all {study['samples']} robots up ({', '.join(all_up)})"
    if settled:
        best = min(settled, key=settled.get)
        sentence += (f"; of the rows that settle every robot, {best} has the shortest median angle "
                     f"settling time ({g(settled[best])} s)")
    text.append(sentence + ".")
    if t is not None:
        text.append(f"The study took {timing_text(t)}.")
    return "\n".join(text)


def _study(block: Block, tmp: Path) -> str:
    t = timed(block.commands[0], tmp)
    return render_study(json.loads(t.stdout), t, sensors="--sensors" in block.commands[0])


def _caltech(block: Block, tmp: Path) -> str:
    t = timed(block.commands[0], tmp)
    report = (tmp / "r" / "report.md").read_text()
    _, table2 = readme_report._section(report, "Table II")
    settling = table2[:table2.index("\n\n")]
    verdict = readme_report._section(report, "Verdict")
    driving_title, driving = readme_report._section(report, "Driving")
    turn = driving[driving.index("\n|"):].strip()
    lin = twip_json(block.commands[1])
    import numpy as np
    eig = sorted(np.linalg.eigvals(np.array(lin["A"])), key=lambda z: (z.real, z.imag))
    return "\n\n".join([
        f"Open-loop poles of the planar linearisation (`{block.commands[1]}`): "
        f"{', '.join(pole_text(complex(z)) for z in eig)} 1/s.",
        f"`{block.commands[0]}` took {timing_text(t)}. Its Table II (settling times, s):", settling,
        f"**{verdict[0]}:**", verdict[1], f"**{driving_title}.** Tracking and the highest turn rate tracked:",
        turn])


def _cost(block: Block, tmp: Path) -> str:
    rows = []
    for c in block.commands:
        t = timed(c, tmp)
        rows.append([f"`{c}`", f"{t.wall:.1f}", f"{t.cpu:.1f}", f"{t.load[0]:.1f} / {t.load[1]:.1f}"])
    return "\n".join([table(["command (from an empty folder, warm cache)", "wall (s)", "CPU (s)",
                             "load average before / after"], rows), "",
                      f"Measured by `make readme` on {machine()}, one command after the other; CPU time is "
                      "user + system of the command and its children. The figures against the goals, on a "
                      "quiet machine, are `make bench`'s (`bench/run.py --part issue24`)."])


def _saturation(block: Block, tmp: Path) -> str:
    out = {c: twip_json(c) for c in block.lines()}
    return render_saturation(out)


SAT_MARGINS = ("twip margins --controller ismc --json", "twip margins --controller sta --json",
               "twip margins --controller ismc --surface designed --json",
               "twip margins --controller sta --surface designed --json")
SAT_RUNS = ("twip simulate --controller ismc --input-offset=-7,-7,1,0.2 --t-end 10 --json",
            "twip simulate --controller sta --input-offset=-7,-7,1,0.05 --t-end 10 --json",
            "twip simulate --controller sta --t-end 5 --json",
            "twip simulate --controller sta --surface designed --t-end 5 --json",
            "twip simulate --controller sta --surface designed --wheel-force 2,1,2 --t-end 10 --json",
            "twip simulate --controller lqi --wheel-force 2,1,2 --t-end 10 --json",
            "twip simulate --controller lqr --wheel-force 2,1,2 --t-end 10 --json")


def render_saturation(out: dict) -> str:
    rows = []
    for c in SAT_MARGINS:
        m = out[c]["margins"] if "margins" in out[c] else out[c]
        rows.append([f"`{c.removesuffix(' --json')}`: largest pulse held, 50 ms / 100 ms",
                     f"{g(m['pulse_50ms_V'])} V / {g(m['pulse_100ms_V'])} V"])
    for c in SAT_RUNS:
        d = out[c]
        shown = c.removesuffix(" --json")
        if "--wheel-force" in c or "--input-offset" in c:
            rows.append([f"`{shown}`", "up" if d["outcome"] == "up" else f"{d['outcome']} at {g(d['fall_time'])} s"])
        else:
            rows.append([f"`{shown}`: voltage reversals per second",
                         g(d["metrics"]["chattering_sign_changes_per_s"], 2)])
    forced = {c.split("--controller ")[1].split(" --wheel-force")[0]: out[c]["outcome"] == "up"
              for c in SAT_RUNS if "--wheel-force" in c}
    up = [f"`{c}`" for c, ok in forced.items() if ok]
    fell = [f"`{c}`" for c, ok in forced.items() if not ok]
    said = []
    if up:
        said.append(f"{and_list(up)} {'stays' if len(up) == 1 else 'stay'} up")
    if fell:
        said.append(f"{and_list(fell)} {'falls' if len(fell) == 1 else 'fall'}")
    return table(["run", "result"], rows) + f"\n\nUnder the wheel force (2 N from 1 s for 2 s) {'; '.join(said)}."


def _sta_offset(block: Block, tmp: Path) -> str:
    runs = [twip_json(c) for c in block.commands]
    parts = []
    for c, d in zip(block.commands, runs):
        rate = 1 / float(c.split("--dt ")[1].split()[0]) if "--dt" in c else 1000.0
        parts.append(f"`Xr` = {1000 * d['final']['Xr']:.2g} mm at {g(rate / 1000, 2)} kHz "
                     f"(`theta_p` {g(d['final']['theta_p'], 2)} rad)")
    return "0.5 V on both motors from 1 s leaves, at 20 s, " + "; ".join(parts) + "."


def _ismc_rate(block: Block, tmp: Path) -> str:
    parts = []
    for c in block.commands:
        ctrl = twip_json(c)["controller"]
        m_inf = max(sum(abs(v) for v in row) for row in ctrl["design"]["M"])
        k, phi, u_max = ctrl["reaching_gain"], ctrl["boundary_layer"], ctrl["voltage_limit"]
        box = u_max / (m_inf * phi) - k / phi
        lam, eta = ctrl["integral_rate"], ctrl["surface_rate"]
        which = "lambda" if eta == lam else ("the box bound" if eta == box else "0.05/dt")
        parts.append(f"at {g(u_max)} V the box bound is {g(box, 2)} 1/s and lambda {g(lam, 3)} 1/s, "
                     f"so `eta` = {g(eta, 3)} 1/s ({which})")
    return "On the NXTway-GS's robust surface at 1 kHz: " + "; ".join(parts) + "."


SENSOR_ROWS = ("none", "smc", "lqr", "lqi", "smc-linear", "ismc", "sta", "nxtosek")
HARD = "--sensor gyro_offset_error=2 --sensor gyro_drift=0.2 --sensor gyro_noise=1"
SENSOR_HARD_ROWS = ("smc", "nxtosek")


def _sensor_runs(block: Block, tmp: Path) -> str:
    runs = {}
    for c in block.lines():
        d = twip_json(c)
        for key in ("t", "x", "u", "sigma"):
            d.pop(key, None)
        d["sensors"].pop("x_hat", None)
        runs[c] = d
    return render_sensor_runs(runs)


def render_sensor_runs(runs: dict) -> str:
    rows, pwm, speed = [], {}, {}
    for c, d in runs.items():
        name = c.split("--controller ")[1].split()[0]
        kind = "hard" if "gyro_offset_error" in c else "nxt"
        e, p = d["sensors"]["estimator_error"], d["sensors"]["pwm"]
        label = f"{name} ({kind})"
        if d["outcome"] != "up":
            rows.append([name, kind, f"{d['outcome']} ({g(d['fall_time'], 2)} s)", "-", "-", g(p["peak"]),
                         g(p["reversals_per_s"])])
            continue
        pwm[label], speed[label] = p["rms"], e["wheel_speed"]["rms"]
        rows.append([name, kind, "up", f"{g(e['pitch']['bias'], 2)} / {g(e['pitch']['rms'], 2)}",
                     f"{g(e['wheel_speed']['bias'], 2)} / {g(e['wheel_speed']['rms'], 2)}",
                     f"{g(p['peak'])} / {g(p['rms'], 2)}", g(p["reversals_per_s"])])
    text = table(["controller", "sensors", "outcome", "pitch estimate bias / rms (rad)",
                  "wheel-speed estimate bias / rms (m/s)", "PWM peak / rms (%)", "PWM reversals/s"], rows)
    if pwm:
        by_pwm = sorted(pwm, key=pwm.get, reverse=True)
        by_speed = sorted(speed, key=speed.get, reverse=True)
        text += (f"\n\nHighest PWM rms: {by_pwm[0]} ({g(pwm[by_pwm[0]], 2)} %), {by_pwm[1]} "
                 f"({g(pwm[by_pwm[1]], 2)} %); lowest: {by_pwm[-1]} ({g(pwm[by_pwm[-1]], 2)} %). Largest "
                 f"wheel-speed estimate error rms: {by_speed[0]} ({g(speed[by_speed[0]], 2)} m/s), {by_speed[1]} "
                 f"({g(speed[by_speed[1]], 2)} m/s); smallest: {by_speed[-1]} ({g(speed[by_speed[-1]], 2)} m/s).")
    return text


TRACKING = ("twip simulate --controller smc --surface designed --v-ref 0.3 --yaw-rate-ref 1.0 --t-end 10 --json",
            "twip simulate --controller smc --v-ref 0.3 --yaw-rate-ref 1.0 --t-end 10 --json",
            "twip simulate --controller smc --model physics-3d --v-ref 0.3 --yaw-rate-ref 1.0 --t-end 10 --json")


def _tracking(block: Block, tmp: Path) -> str:
    return render_tracking({c: twip_json(c) for c in block.commands})


def render_tracking(runs: dict) -> str:
    rows, worst = [], {}
    for c, d in runs.items():
        surface = "designed" if "--surface designed" in c else "robust"
        model = "physics-3d" if "physics-3d" in c else "physics"
        tr = d["tracking"]
        label = f"{surface} surface, `{model}`"
        if d["outcome"] != "up":
            rows.append([label, d["outcome"], "-", "-", "-"])
            continue
        worst[label] = max(tr["speed_error_max_relative"], tr["yaw_rate_error_max_relative"])
        rows.append([label, "up", f"{g(tr['speed_error_max'], 2)} ({g(tr['speed_error_max_relative'], 2)})",
                     f"{g(tr['yaw_rate_error_max'], 2)} ({g(tr['yaw_rate_error_max_relative'], 2)})",
                     g(d["peak_lean"], 3)])
    text = table(["`smc`", "outcome", "speed error max after 3 s, m/s (relative)",
                  "yaw-rate error max after 3 s, rad/s (relative)", "peak lean (rad)"], rows)
    if worst:
        best = min(worst, key=worst.get)
        text += f"\n\nThe closest tracking (largest relative error of the two): {best} ({g(worst[best], 2)})."
    return text


def _sensor_lanes(block: Block, tmp: Path) -> str:
    argv = shlex.split(block.commands[0])
    before = os.getloadavg()[0]
    done = subprocess.run([sys.executable, *argv[1:]], cwd=ROOT, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{block.commands[0]}: exit {done.returncode}: {done.stderr.strip()[-500:]}")
    return render_sensor_lanes(json.loads(done.stdout), (before, os.getloadavg()[0]))


def render_sensor_lanes(r: dict, load: tuple) -> str:
    def cell(key):
        s = r[key]
        return f"{s['median']:.3g} [{s['min']:.3g}, {s['max']:.3g}]"
    rows = [[path, str(n), cell(f"{path}_{n}_threads_rk4_steps_per_s"), cell(f"{path}_{n}_threads_rk4_steps_per_cpu_s")]
            for path in ("scalar", "lanes") for n in (1, 2)]
    ratio = r["lanes_1_threads_rk4_steps_per_cpu_s"]["median"] / r["scalar_1_threads_rk4_steps_per_cpu_s"]["median"]
    return (table(["path", "threads", "RK4 steps/s (wall)", "RK4 steps per CPU-second"], rows)
            + f"\n\nOne thread, the lanes do {ratio:.2g}x the scalar loop's work per CPU-second. Measured by "
            f"`make readme` on {machine()}, {r['trajectories']} trajectories, load average {load[0]:.1f} before "
            f"and {load[1]:.1f} after (wall times grow with the load; CPU time is the figure to compare).")


FIRMWARE_ROWS = ("smc", "ismc", "sta", "lqr", "lqi", "nxtosek")
FIRMWARE = tuple(f"twip export --controller {c} --precision {p} --out fw --report"
                 for c in FIRMWARE_ROWS for p in ("float", "double"))
FIRMWARE_3D = tuple(f"twip export --controller smc --model physics-3d --precision {p} --out fw --report"
                    for p in ("float", "double"))
DROP_IN = "twip export --api nxtosek --controller smc --out bal --report"
BUDGET = re.compile(r"^(controller|plant_step)\s+\.text\s+(\d+) B.*stack <=\s+(\d+) B\s+([\d.]+) instructions/call",
                    re.M)


def _firmware(block: Block, tmp: Path) -> str:
    out = {}
    for i, c in enumerate(block.commands):
        folder = tmp / str(i)
        folder.mkdir()
        out[c] = timed(c, folder).stdout
    return render_firmware(out)


def render_firmware(out: dict) -> str:
    """The firmware block from the ``--report`` lines of ``twip export`` (code, stack, instructions)."""
    def budget(c):
        return {m.group(1): (int(m.group(2)), int(m.group(3)), float(m.group(4))) for m in BUDGET.finditer(out[c])}
    rows = []
    for name in FIRMWARE_ROWS:
        cells = [name]
        for p in ("float", "double"):
            b = budget(f"twip export --controller {name} --precision {p} --out fw --report")["controller"]
            cells.append(f"{b[0]} B, {b[1]} B, {b[2]:.0f}")
        rows.append(cells)
    text = [table(["controller (its entry point)", "float: code, stack, instructions/call",
                   "double: code, stack, instructions/call"], rows), ""]
    steps = []
    for label, commands in (("`physics`", FIRMWARE[:2]), ("`physics-3d`", FIRMWARE_3D)):
        parts = []
        for c in commands:
            b = budget(c)["plant_step"]
            parts.append(f"{'float' if 'float' in c else 'double'} {b[0]} B, {b[2]:.0f} instructions")
        steps.append(f"{label} {', '.join(parts)}")
    text.append("The RK4 plant step of the exported closed loop (the prepared step): " + "; ".join(steps) + ".")
    drop = json.loads(out[DROP_IN].strip().splitlines()[-1])
    commands = re.search(r"cmd_forward 100 = .*", out[DROP_IN])
    text.append(f"\n`{DROP_IN}`: `{drop['entry']}` (Cortex-M4F, -O2, `--gc-sections`) .text {drop['text']} B, "
                f".data {drop['data']} B, .bss {drop['bss']} B, stack <= {drop['stack_upper_bound']} B, calls "
                f"{', '.join(f'`{s}`' for s in drop['undefined_symbols'])} only"
                + (f"; it prints {commands.group(0).strip()}." if commands else "."))
    return "\n".join(text)


SENSOR_MARGINS = ("twip margins --controller smc --dt 0.004 --json",
                  "twip margins --controller smc --sensors nxt --json",
                  "twip margins --controller smc --surface designed --dt 0.004 --json",
                  "twip margins --controller smc --surface paper --dt 0.004 --json")


def _sensor_margins(block: Block, tmp: Path) -> str:
    return render_sensor_margins({c: twip_json(c)["margins"] for c in block.commands})


def render_sensor_margins(m: dict) -> str:
    full, sensed = m[SENSOR_MARGINS[0]], m[SENSOR_MARGINS[1]]
    kept = {k: sensed[k] / full[k] for k in full if full[k] > 0}
    lo, hi = min(kept, key=kept.get), max(kept, key=kept.get)
    rows = [[k, g(full[k]), g(sensed[k]), pct(kept[k]) if k in kept else "-"] for k in full]
    return (table(["`smc` (robust) margin", "full state, 4 ms", "sensor level (nxt)", "kept"], rows)
            + f"\n\nThe robust SMC keeps {pct(kept[lo])} ({lo}) to {pct(kept[hi])} ({hi}) of its full-state "
            f"margins at the sensor level. On the full state at 4 ms the designed and printed surfaces hold "
            f"{g(m[SENSOR_MARGINS[2]]['tilt0_rad'], 2)} and {g(m[SENSOR_MARGINS[3]]['tilt0_rad'], 2)} rad of "
            "initial tilt.")


def _memory(block: Block, tmp: Path) -> str:
    lines = []
    for c in block.commands:
        message = twip_refusal(c)
        lines.append(f"- `{c}`: exit 2, \"{message}\"")
    return "\n".join(lines)


def _casadi(block: Block, tmp: Path) -> str:
    argv = shlex.split(block.commands[0])
    done = subprocess.run([sys.executable, *argv[1:]], cwd=ROOT, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{block.commands[0]}: exit {done.returncode}: {done.stderr.strip()[-500:]}")
    return render_casadi(json.loads(done.stdout))


def render_casadi(n: dict) -> str:
    rows = []
    for name in ("dynamics", "dynamics_jacobian", "rk4_step"):
        rows.append([name, f"{n[name]} ({n[name + '_prepared']} prepared)",
                     f"{n[name + '_3d']} ({n[name + '_3d_prepared']} prepared)"])
    rows.append(["prepare (once per robot)", str(n["prepare"]), str(n["prepare_3d"])])
    return table(["CasADi operations", "`physics`", "`physics-3d`"], rows)


def _feedforward(block: Block, tmp: Path) -> str:
    speed, turn = (twip_json(c)["reference"] for c in block.commands)
    theta = speed["x_ref"][0][2]
    u_v, u_w = speed["u_ff"][0], turn["u_ff"][0]
    level = "zero to rounding" if abs(theta) < 1e-12 else "not zero"
    per_speed = (u_v[0] + u_v[1]) / 2
    return (f"For the NXTway-GS: `theta_ss` = {g(theta, 2)} rad at 1 m/s ({level}), `u_ff` = {g(per_speed, 4)} "
            "V per m/s on both "
            f"motors and -+{g(abs(u_w[1] - u_w[0]) / 2, 2)} V per rad/s between them.")


def _twip_stdout(command: str) -> str:
    from twip_codegen import cli
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = cli.main(shlex.split(command)[1:])
    if status != 0:
        raise RuntimeError(f"{command}: exit {status}: {err.getvalue().strip()[-500:]}")
    return out.getvalue()


STIFF = {"floor_friction": "1", "motor_friction": "0.3"}


def stiff_robot(template: str) -> str:
    """``twip robots --template`` with the stiff robot's two keys (``STIFF``) changed."""
    lines = []
    for line in template.splitlines():
        key = line.split("=")[0].strip()
        if key in STIFF and not line.lstrip().startswith("#"):
            line = f"{key} = {STIFF[key]}" + (f"   #{line.split('#', 1)[1]}" if "#" in line else "")
        lines.append(line)
    return "\n".join(lines) + "\n"


def _substeps(block: Block, tmp: Path) -> str:
    import numpy as np

    from twip_codegen.stability import RK4_BOUND
    with contextlib.chdir(tmp):
        (tmp / "stiff.toml").write_text(stiff_robot(_twip_stdout(block.commands[0].split(" >")[0])))
        lam = {}
        for c in block.commands[1:3]:
            lam[c] = float(np.max(np.abs(np.linalg.eigvals(np.array(twip_json(c)["A"])))))
        runs = [twip_json(c) for c in block.commands[3:]]
    nominal, stiff = lam.values()
    text = (f"The nominal NXTway-GS (`|lambda|max` = {nominal:.0f} /s) keeps 1 substep up to dt = "
            f"{1000 * RK4_BOUND / nominal:.1f} ms; a stiff robot within the allowed ranges (`stiff.toml`: the "
            f"template with {', '.join(f'`{k} = {v}`' for k, v in STIFF.items())}; {stiff:.0f} /s) gets "
            f"{runs[0]['substeps']} at 1 kHz: `outcome` `{runs[0]['outcome']}`; with `--substeps 1` it is "
            f"`{runs[1]['outcome']}`" + (f" at {g(runs[1]['fall_time'])} s." if runs[1]["fall_time"] else "."))
    return text


def _estimator(block: Block, tmp: Path) -> str:
    d = twip_json(block.commands[0])
    e, period = d["sensors"]["estimator"], d["sensors"]["model"]["period"]
    return (f"The estimator of the NXTway-GS at {g(period * 1000)} ms (nxt sensors): `p_u` = "
            f"{g(e['unstable_pole'])} 1/s, `w_c` = {g(e['bandwidth'])} rad/s, `tau_v` = {g(e['speed_tau'] * 1000)} ms, "
            f"`a` = {g(e['speed_alpha'])}, `w_b` = {g(e['offset_wn'])} rad/s, `k_a` = {g(e['accel_gain'])}"
            + ("" if d["sensors"]["model"]["accelerometer"] else " (no accelerometer)") + ".")


BLOCKS = {b.name: b for b in [
    Block("design", ["twip design --robot nxtway-gs --spread 0.2 --rate 1000 --json"], "cheap", _design),
    Block("offsets", ["twip simulate --controller C --x0=0,0.1,0,0,0,0 --input-offset=1,1,1 --t-end 20 --json"],
          "cheap", _offsets, over=OFFSET_ROWS),
    Block("sta-offset", ["twip simulate --controller sta --input-offset=0.5,0.5,1 --t-end 20 --json",
                         "twip simulate --controller sta --input-offset=0.5,0.5,1 --t-end 20 --dt 0.0005 --json"],
          "cheap", _sta_offset),
    Block("ismc-rate", ["twip simulate --controller ismc --t-end 0.1 --json",
                        "twip simulate --controller ismc --voltage-limit 4 --t-end 0.1 --json"], "cheap", _ismc_rate),
    Block("saturation", list(SAT_MARGINS + SAT_RUNS), "cheap", _saturation),
    Block("sensor-runs", ["twip simulate --sensors nxt --controller C --t-end 20 --json"]
          + [f"twip simulate --sensors nxt --controller {c} {HARD} --t-end 20 --json" for c in SENSOR_HARD_ROWS],
          "cheap", _sensor_runs, over=SENSOR_ROWS),
    Block("tracking", list(TRACKING), "cheap", _tracking),
    Block("estimator", ["twip simulate --sensors nxt --controller smc --t-end 0.004 --json"], "cheap", _estimator),
    Block("substeps", ["twip robots --template > stiff.toml", "twip linearize --robot nxtway-gs --json",
                       "twip linearize --robot stiff.toml --json",
                       "twip simulate --robot stiff.toml --controller lqr --t-end 2 --json",
                       "twip simulate --robot stiff.toml --controller lqr --t-end 2 --substeps 1 --json"],
          "cheap", _substeps),
    Block("feedforward", ["twip simulate --controller lqr --v-ref 1 --t-end 0.002 --json",
                          "twip simulate --controller lqr --yaw-rate-ref 1 --t-end 0.002 --json"],
          "cheap", _feedforward),
    Block("memory", ["twip report --t-end 1000 --dt 1e-4 --out big", "twip simulate --json --t-end 3000"],
          "cheap", _memory),
    Block("sensor-margins", list(SENSOR_MARGINS), "cheap", _sensor_margins),
    Block("sensor-lanes", ["python bench/run.py --part sensors"], "expensive", _sensor_lanes),
    Block("firmware", list(FIRMWARE + FIRMWARE_3D + (DROP_IN,)), "expensive", _firmware),
    Block("casadi", ["python tools/casadi_counts.py"], "expensive", _casadi),
    Block("robustness", ["twip robustness --samples 1000 --spread 0.2 --seed 11 --json"], "expensive", _study),
    Block("sensor-robustness", ["twip robustness --sensors nxt --samples 200 --spread 0.2 --seed 11 --json"],
          "expensive", _study),
    Block("caltech", ["twip report --robot caltech-segway --out r", "twip linearize --robot caltech-segway --json"],
          "expensive", _caltech),
    Block("cost", ["twip robustness --samples 1000 --spread 0.2 --seed 11 --out rob",
                   "twip report --robot nxtway-gs --out out"], "expensive", _cost),
]}

# Sections of the README (their heading) that hold figures outside any generated block, and why.
# tests/test_readme.py fails when a section with such figures is missing here or an entry is stale.
SPEC = "settings, rules and limits the code states (inputs, not results)"
HAND_WRITTEN: dict[str, str] = {
    "Quick start (fresh Debian/Ubuntu machine)":
        "make test's time and test count: the lead's `.ci/run` from a fresh clone on a quiet machine (the "
        "whole suite, minutes of both cores: not run by make readme); the 4-minute goal is issue 23's",
    "Installing": "the wheel configuration's Python versions and platforms (pyproject.toml), the CMake and "
                  "auditwheel versions required, tests/test_install.py's tolerance and the numbered reasons: " + SPEC,
    "What is where": "the defaults (twip_codegen/defaults.py) and the numbered steps of adding a controller: " + SPEC,
    "The model": "robot-key ranges and default rules (derive/symbols.py), the preset's inertias (its file), the "
                 "tolerances tests/test_model3d_runtime.py asserts: " + SPEC,
    "Bad input, outputs and interruptions": "exit statuses, permissions, size limits, the memory limit: " + SPEC,
    "Integration: substeps and `diverged`":
        "the substep rule's constants (tests/test_reliability.py checks the half-disk): " + SPEC,
    "The compiled code on disk": "the self-test's status and volts, the scheduler time-out: " + SPEC,
    "Python": "arguments of the example code and examples/python_control_interop.py's tolerance: " + SPEC,
    "The paper's comparison on the NXTway-GS (`make demo`)":
        "the settling convention, the run's settings and tests/test_lqr_dare.py's tolerance: " + SPEC,
    "Disturbance margins (`twip margins`)": "the search's settings (twip_codegen/margins.py) and tests: " + SPEC,
    "The robust sliding-mode design (`twip design`, `SlidingMode.robust`)":
        "the design rule's constants and the check's initial states (twip_codegen/smc_design.py): " + SPEC,
    "Firmware on an emulated Cortex-M4F": "the check's tolerances (twip_codegen/export.py TOLERANCE): " + SPEC,
    "Saturation: anti-windup, the implicit super-twisting, the ISMC surface rate (issue 20)":
        "the rules' constants, a citation's year and the tests' sample counts: " + SPEC,
    "Driving: forward speed and turn rate (issue 15)":
        "the reference rules, the figure-eight's schedule and the turn-rate search (twip_codegen/driving.py), "
        "tests/test_contact.py's tolerance: " + SPEC,
    "A second robot: the Caltech AMBER Segway (`--robot caltech-segway`, issue 20)":
        "the preset's values and their published sources (tests/test_caltech.py checks the file against them)",
    "Sensor-level control: gyro, encoders and battery in, PWM out (issue 21)":
        "the nxt sensor model's constants (twip_codegen/sensors.py), status bits, nxtOSEK's gains, the study's "
        "draws and the tests' bounds: " + SPEC,
    "The sensor-level loop on lanes (issue 24)": "lane count, delays and the seed rule: " + SPEC,
    "Generated C for firmware": "a status value (0 V): " + SPEC,
    "The prepared split, the solved mass matrix, lanes":
        "the parameter and prepared-constant counts (generated/c/twip.h), the tests' robot counts and "
        "tolerances, vector widths: " + SPEC,
    "The 3-D plant prepared and in the lanes (issue 24)":
        "the prepared-constant count, the mass matrix's zeros and the tests' tolerances: " + SPEC,
    "One numerical path (issue 24)":
        "the sine's construction (33-bit parts, 60 lines), the bounds and argument sets tests/test_sincos.py "
        "asserts, the lane tests' sizes: " + SPEC,
    "Robustness: what the paper's title promises":
        "the study's settings, the STA's gain rule and the samples tests/test_sta_box.py runs: " + SPEC,
    "What a study and the report cost (issue 24)":
        "the tolerances of tests/test_metrics_batch.py and tests/test_metrics_design.py, the filter's order "
        "and import cost: " + SPEC,
    "Benchmarks (`make bench`, this 2-core machine)": "the bench's running time, typed; the rest is bench/run.py's",
    "Tests": "the tolerances tests/test_independent_physics.py asserts: " + SPEC + "; make mutation's result "
             "(89 of 89, 583 s): the lead's run on main (about 10 minutes; mutation.json is not committed)",
}


# ---------------------------------------------------------------------------------------------
# Finding figures outside the generated blocks

# A block's markers start their lines (a marker quoted in prose, in a code span, is not one).
GENERATED = [re.compile(r"^<!-- (gen|report):([\w-]+):begin.*?^<!-- \1:\2:end -->", re.S | re.M),
             re.compile(r"^<!-- bench:begin.*?^<!-- bench:end -->", re.S | re.M)]
# A number in prose: not part of a name (twip_f32, c3b868a, x86-64, 2^14 stays a figure), not a
# reference to an issue, item or equation.
FIGURE = re.compile(r"(?<![\w.^/-])[-+]?\d[\d,]*(\.\d+)?(e[-+]?\d+)?(?![\w.-]*[a-zA-Z_/])")
REFERENCE = re.compile(r"\((issues?|items?|eqs?\.) [\d, and-]+\)|issues? \d+( and \d+)?,?|items? [\d-]+( and \d+)?"
                       r"|eqs?\. \(?[\d)(-]+", re.I)


def figures_by_section(text: str) -> dict[str, list[str]]:
    """The figures of each section (its heading) outside generated blocks, code blocks and code spans."""
    for pattern in GENERATED:
        text = pattern.sub("", text)
    text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    parts = re.split(r"^(#+ .*)$", text, flags=re.M)
    found = {}
    for heading, body in zip(parts[1::2], parts[2::2]):
        body = REFERENCE.sub("", re.sub(r"`[^`\n]*`", "", body))
        figures = [m.group(0) for m in FIGURE.finditer(body)]
        if figures:
            found[heading.lstrip("# ").strip()] = figures
    return found


# ---------------------------------------------------------------------------------------------
# Writing


def render(name: str) -> str:
    """Block ``name`` of the README, markers included, from its commands' output now."""
    block = BLOCKS[name]
    with tempfile.TemporaryDirectory(prefix="readme-") as tmp:
        body = block.render(block, Path(tmp))
    return f"{block.begin()}\n\n{body}\n\n{block.end()}"


def blocks_in(text: str) -> dict[str, str]:
    """The README's generated blocks by name, markers included."""
    found = {}
    for name, block in BLOCKS.items():
        head = f"\n<!-- gen:{name}:begin "
        if head in text:
            start = text.index(head) + 1
            stop = text.index(block.end(), start) + len(block.end())
            found[name] = text[start:stop]
    return found


def update(readme: Path, names: list[str]) -> list[str]:
    text = readme.read_text()
    present = blocks_in(text)
    missing = [n for n in names if n not in present]
    if missing:
        raise ValueError(f"{readme} has no markers for {', '.join(missing)} "
                         f"('<!-- gen:NAME:begin ...' ... '<!-- gen:NAME:end -->')")
    fresh = {}
    for name in names:
        print(f"readme_blocks: {name} ...", file=sys.stderr, flush=True)
        fresh[name] = render(name)
    for name in names:
        text = text.replace(present[name], fresh[name])
    from twip_codegen import files
    files.write_text(readme, text, "README")
    return names


def main(argv: list[str]) -> int:
    import argparse
    parser = argparse.ArgumentParser(prog="python tools/readme_blocks.py", description=__doc__.split("\n")[0])
    parser.add_argument("readme", type=Path)
    parser.add_argument("--cheap", action="store_true", help="only the cheap blocks")
    parser.add_argument("--only", nargs="+", choices=sorted(BLOCKS), help="only these blocks")
    args = parser.parse_args(argv)
    names = args.only or [n for n, b in BLOCKS.items() if not args.cheap or b.cost == "cheap"]
    try:
        update(args.readme, names)
    except (OSError, ValueError, RuntimeError) as err:
        print(f"readme_blocks: {err}; {args.readme} is unchanged", file=sys.stderr)
        return 2
    print(f"updated the blocks ({', '.join(names)}) of {args.readme}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
