"""The generated blocks of the docs pages, one renderer each (tools/readme_blocks.py lists them; the
README's own are in tools/readme_front.py): each runs its block's command lines and writes the block
from their output; every sentence that states a result is computed from the numbers
(``render_*`` take the outputs, so tests/test_readme.py can swap them)."""

from __future__ import annotations

import contextlib
import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import readme_report
from readme_run import (
    Block,
    Timed,
    and_list,
    g,
    machine,
    pct,
    pole_text,
    table,
    timed,
    timing_text,
    twip_json,
    twip_refusal,
    twip_stdout,
)

ROOT = Path(__file__).resolve().parent.parent


OFFSET_ROWS = ("ismc", "lqi", "sta", "lqr", "smc", "smc --surface designed", "smc --surface paper", "none")


def make_offsets(block: Block, tmp: Path) -> str:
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


def make_design(block: Block, tmp: Path) -> str:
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


def render_study(d: dict, t: Timed | None) -> str:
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


def make_study(block: Block, tmp: Path) -> str:
    t = timed(block.commands[0], tmp)
    return render_study(json.loads(t.stdout), t)


def make_caltech(block: Block, tmp: Path) -> str:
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


def make_cost(block: Block, tmp: Path) -> str:
    rows = []
    for c in block.commands:
        t = timed(c, tmp)
        rows.append([f"`{c}`", f"{t.wall:.1f}", f"{t.cpu:.1f}", f"{t.load[0]:.1f} / {t.load[1]:.1f}"])
    return "\n".join([table(["command (from an empty folder, warm cache)", "wall (s)", "CPU (s)",
                             "load average before / after"], rows), "",
                      f"Measured by `make readme` on {machine()}, one command after the other; CPU time is "
                      "user + system of the command and its children. The figures against the goals, on a "
                      "quiet machine, are `make bench`'s (`bench/run.py --part defaults`)."])


def make_saturation(block: Block, tmp: Path) -> str:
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


def make_sta_offset(block: Block, tmp: Path) -> str:
    runs = [twip_json(c) for c in block.commands]
    parts = []
    for c, d in zip(block.commands, runs):
        rate = float(c.split("--rate ")[1].split()[0]) if "--rate" in c else 1000.0
        parts.append(f"`Xr` = {1000 * d['final']['Xr']:.2g} mm at {g(rate / 1000, 2)} kHz "
                     f"(`theta_p` {g(d['final']['theta_p'], 2)} rad)")
    return "0.5 V on both motors from 1 s leaves, at 20 s, " + "; ".join(parts) + "."


def make_ismc_rate(block: Block, tmp: Path) -> str:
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


def make_sensor_runs(block: Block, tmp: Path) -> str:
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


def make_tracking(block: Block, tmp: Path) -> str:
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


def make_sensor_lanes(block: Block, tmp: Path) -> str:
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


def make_firmware(block: Block, tmp: Path) -> str:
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
    commands = re.search(r"cmd_forward 100 = [^;\n]*;[^;\n]*", out[DROP_IN])
    targets = "; ".join(f"{b['title']}: code {b['code']['text']} B, stack <= {b['stack']} B, "
                        f"{b['instructions_per_call']:.0f} instructions/call" for b in drop.values())
    calls = sorted({s for b in drop.values() for s in b["undefined_symbols"]})
    text.append(f"\n`{DROP_IN}`: `balance_control` with only its law linked (code with the soft-float helpers, "
                f"worst-case stack by GCC's call graph, instructions under QEMU) on the {targets}; calls "
                f"{', '.join(f'`{s}`' for s in calls)} only" + (f"; it prints {commands.group(0).strip()}." if commands
                                                                  else "."))
    return "\n".join(text)


SENSOR_MARGINS = ("twip margins --controller smc --rate 250 --json",
                  "twip margins --controller smc --sensors nxt --json",
                  "twip margins --controller smc --surface designed --rate 250 --json",
                  "twip margins --controller smc --surface paper --rate 250 --json")


def make_sensor_margins(block: Block, tmp: Path) -> str:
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


def make_memory(block: Block, tmp: Path) -> str:
    lines = []
    for c in block.commands:
        message = twip_refusal(c)
        lines.append(f"- `{c}`: exit 2, \"{message}\"")
    return "\n".join(lines)


def make_casadi(block: Block, tmp: Path) -> str:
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


def make_feedforward(block: Block, tmp: Path) -> str:
    speed, turn = (twip_json(c)["reference"] for c in block.commands)
    theta = speed["x_ref"][0][2]
    u_v, u_w = speed["u_ff"][0], turn["u_ff"][0]
    level = "zero to rounding" if abs(theta) < 1e-12 else "not zero"
    per_speed = (u_v[0] + u_v[1]) / 2
    return (f"For the NXTway-GS: `theta_ss` = {g(theta, 2)} rad at 1 m/s ({level}), `u_ff` = {g(per_speed, 4)} "
            "V per m/s on both "
            f"motors and -+{g(abs(u_w[1] - u_w[0]) / 2, 2)} V per rad/s between them.")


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


def make_substeps(block: Block, tmp: Path) -> str:
    import numpy as np

    from twip_codegen.model.stability import RK4_BOUND
    with contextlib.chdir(tmp):
        (tmp / "stiff.toml").write_text(stiff_robot(twip_stdout(block.commands[0].split(" >")[0])))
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


def make_estimator(block: Block, tmp: Path) -> str:
    d = twip_json(block.commands[0])
    e, period = d["sensors"]["estimator"], d["sensors"]["model"]["period"]
    return (f"The estimator of the NXTway-GS at {g(period * 1000)} ms (nxt sensors): `p_u` = "
            f"{g(e['unstable_pole'])} 1/s, `w_c` = {g(e['bandwidth'])} rad/s, `tau_v` = {g(e['speed_tau'] * 1000)} ms, "
            f"`a` = {g(e['speed_alpha'])}, `w_b` = {g(e['offset_wn'])} rad/s, `k_a` = {g(e['accel_gain'])}"
            + ("" if d["sensors"]["model"]["accelerometer"] else " (no accelerometer)") + ".")


REALLOOP = "twip design --sensors nxt --json"


def make_realloop(block: Block, tmp: Path) -> str:
    return render_realloop(twip_json(block.commands[0]))


def _knob(knob: dict) -> str:
    names = {"speed": "speed", "speed_filter_phase": "speed filter", "layer": "layer", "integral": "integral",
             "correction": "correction"}
    units = {"speed_filter_phase": " deg"}
    return ", ".join(f"{names[k]} {g(v)}{units.get(k, '')}" for k, v in knob.items()) or "its own gains"


def render_realloop(d: dict) -> str:
    env = d["sensors"]["envelope"]
    laws = d["laws"]
    rows = []
    for name, c in laws.items():
        held = sum(1 for h in c["held"].values() if h["up"])
        rows.append([f"`{name}`", "yes" if c["certified"] else "**no**", _knob(c["knob"]),
                     f"{c['spectral_radius']['worst']:.4f}", f"{c['box']['nominal_period']:.4f}",
                     f"{c['box']['worst']:.3f}", g(c["rest"]["pwm_rms_percent"], 2), g(c["rest"]["tilt_rms_deg"], 2),
                     f"{held} of {len(c['held'])}"])
    yes = [f"`{n}`" for n, c in laws.items() if c["certified"]]
    robust = [f"`{n}`" for n, c in laws.items() if c["box"]["certified"]]
    no = [(n, c) for n, c in laws.items() if not c["certified"]]
    first = next(iter(laws.values()))
    text = [f"The NXTway-GS with the `nxt` sensors, designed for a {g(1000 * env['period'])} ms task held over "
            f"{g(1000 * env['period_min'])}-{g(1000 * env['period_max'])} ms with a period of "
            f"{g(1000 * env['overrun_period'])} ms every {env['overrun_every']}th call, and commands of "
            f"+-{g(first['command_range']['speed_m_s'])} m/s and +-{g(first['command_range']['turn_rad_s'])} rad/s "
            f"(+-100 %):", "",
            table(["law", "certified", "knob chosen", "spectral radius", "box, at 4 ms", "box, envelope",
                   "PWM rms at rest (%)", "tilt rms at rest (deg)", "runs held"], rows), "",
            f"Certified: {and_list(yes) or 'none'}. Holding every robot of the box at {g(1000 * env['period'])} ms "
            f"too: {and_list(robust) or 'none'}."]
    for name, c in no:
        text.append(f"`{name}` is not: {c['reasons'][0]}.")
    worst = max(laws.items(), key=lambda kv: kv[1]["box"]["worst"])
    spread = max(first["box"]["spread"].values())
    slow = env["period_max"] / env["period"] - 1
    text.append(f"Over the box *and* the envelope together the radius exceeds 1 for every law (worst: "
                f"`{worst[0]}`, {worst[1]['box']['worst']:.3f}): a robot up to {pct(spread)} off in every "
                f"parameter and a clock {pct(slow)} slow at once is outside what any of them holds; the table "
                "reports it, the rule does not require it." if all(c["box"]["worst"] >= 1 for c in laws.values()) else
                f"Over the box and the envelope together the worst radius is {worst[1]['box']['worst']:.3f} "
                f"(`{worst[0]}`).")
    return "\n".join(text)
