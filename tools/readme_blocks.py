"""Writes the README's generated blocks from the commands that compute them (``make readme``).

``python tools/readme_blocks.py README.md [--cheap] [--only NAME ...]`` runs each block's
``twip`` command lines, renders the block from their output (JSON, or the files they write) and
replaces the text between ``<!-- gen:NAME:begin (...) -->`` and ``<!-- gen:NAME:end -->``; the
begin marker names the command lines. Every sentence of a block that states a result (which
controller has the smallest offset, which rows keep every robot up) is computed from the numbers,
not typed. All blocks are rendered before anything is written, and the README is replaced in one
rename (``twip_codegen.core.files.write_text``): a command that fails leaves it as it was (exit 2).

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

import re
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

import readme_render as r  # noqa: E402
import readme_report  # noqa: E402,F401  (tools/ is not a package; make demo's blocks)
from readme_run import Block  # noqa: E402

BLOCKS = {b.name: b for b in [
    Block("design", ["twip design --robot nxtway-gs --spread 0.2 --rate 1000 --json"], "cheap", r.make_design),
    Block("offsets", ["twip simulate --controller C --x0=0,0.1,0,0,0,0 --input-offset=1,1,1 --t-end 20 --json"],
          "cheap", r.make_offsets, over=r.OFFSET_ROWS),
    Block("sta-offset", ["twip simulate --controller sta --input-offset=0.5,0.5,1 --t-end 20 --json",
                         "twip simulate --controller sta --input-offset=0.5,0.5,1 --t-end 20 --dt 0.0005 --json"],
          "cheap", r.make_sta_offset),
    Block("ismc-rate", ["twip simulate --controller ismc --t-end 0.1 --json",
                        "twip simulate --controller ismc --voltage-limit 4 --t-end 0.1 --json"],
          "cheap", r.make_ismc_rate),
    Block("saturation", list(r.SAT_MARGINS + r.SAT_RUNS), "cheap", r.make_saturation),
    Block("sensor-runs", ["twip simulate --sensors nxt --controller C --t-end 20 --json"]
          + [f"twip simulate --sensors nxt --controller {c} {r.HARD} --t-end 20 --json" for c in r.SENSOR_HARD_ROWS],
          "cheap", r.make_sensor_runs, over=r.SENSOR_ROWS),
    Block("tracking", list(r.TRACKING), "cheap", r.make_tracking),
    Block("estimator", ["twip simulate --sensors nxt --controller smc --t-end 0.004 --json"], "cheap",
          r.make_estimator),
    Block("realloop", [r.REALLOOP], "cheap", r.make_realloop),
    Block("substeps", ["twip robots --template > stiff.toml", "twip linearize --robot nxtway-gs --json",
                       "twip linearize --robot stiff.toml --json",
                       "twip simulate --robot stiff.toml --controller lqr --t-end 2 --json",
                       "twip simulate --robot stiff.toml --controller lqr --t-end 2 --substeps 1 --json"],
          "cheap", r.make_substeps),
    Block("feedforward", ["twip simulate --controller lqr --v-ref 1 --t-end 0.002 --json",
                          "twip simulate --controller lqr --yaw-rate-ref 1 --t-end 0.002 --json"],
          "cheap", r.make_feedforward),
    Block("memory", ["twip report --t-end 1000 --dt 1e-4 --out big", "twip simulate --json --t-end 3000"],
          "cheap", r.make_memory),
    Block("sensor-margins", list(r.SENSOR_MARGINS), "cheap", r.make_sensor_margins),
    Block("sensor-lanes", ["python bench/run.py --part sensors"], "expensive", r.make_sensor_lanes),
    Block("firmware", list(r.FIRMWARE + r.FIRMWARE_3D + (r.DROP_IN,)), "expensive", r.make_firmware),
    Block("casadi", ["python tools/casadi_counts.py"], "expensive", r.make_casadi),
    Block("robustness", ["twip robustness --samples 1000 --spread 0.2 --seed 11 --json"], "expensive", r.make_study),
    Block("sensor-robustness", ["twip robustness --sensors nxt --samples 200 --spread 0.2 --seed 11 --json"],
          "expensive", r.make_study),
    Block("caltech", ["twip report --robot caltech-segway --out r", "twip linearize --robot caltech-segway --json"],
          "expensive", r.make_caltech),
    Block("cost", ["twip robustness --samples 1000 --spread 0.2 --seed 11 --out rob",
                   "twip report --robot nxtway-gs --out out"], "expensive", r.make_cost),
]}

# Sections of the README (their heading) that hold figures outside any generated block, and why.
# tests/test_readme.py fails when a section with such figures is missing here or an entry is stale.
SPEC = "settings, rules and limits the code states (inputs, not results)"
HAND_WRITTEN: dict[str, str] = {
    "The loop that runs: every law designed and certified for the robot":
        "the rules' constants (twip_codegen/control/realloop.py, sim/sensor_model.py's envelope rule, the "
        "bench's runs in tests/test_realloop_dropin.py), not results: the results are the realloop block",
    "Quick start (fresh Debian/Ubuntu machine)":
        "make test's time and test count: the lead's `.ci/run` from a fresh clone on a quiet machine (the "
        "whole suite, minutes of both cores: not run by make readme); the 4-minute goal is issue 23's",
    "Installing": "the wheel configuration's Python versions and platforms (pyproject.toml), the CMake and "
                  "auditwheel versions required, tests/test_install.py's tolerance and the numbered reasons: " + SPEC,
    "What is where": "the defaults (twip_codegen/core/defaults.py) and the numbered steps of adding a controller: "
                     + SPEC,
    "The model": "robot-key ranges and default rules (derive/symbols.py), the preset's inertias (its file), the "
                 "tolerances tests/test_model3d_runtime.py asserts: " + SPEC,
    "Bad input, outputs and interruptions": "exit statuses, permissions, size limits, the memory limit: " + SPEC,
    "Integration: substeps and `diverged`":
        "the substep rule's constants (tests/test_reliability.py checks the half-disk): " + SPEC,
    "The compiled code on disk": "the self-test's status and volts, the scheduler time-out: " + SPEC,
    "Python": "arguments of the example code and examples/python_control_interop.py's tolerance: " + SPEC,
    "The paper's comparison on the NXTway-GS (`make demo`)":
        "the settling convention, the run's settings and tests/test_lqr_dare.py's tolerance: " + SPEC,
    "Disturbance margins (`twip margins`)":
        "the search's settings (twip_codegen/studies/margins.py) and tests: " + SPEC,
    "The robust sliding-mode design (`twip design`, `SlidingMode.robust`)":
        "the design rule's constants and the check's initial states (twip_codegen/control/smc_design.py): " + SPEC,
    "Firmware on an emulated Cortex-M4F": "the check's tolerances (twip_codegen/firmware/export.py TOLERANCE): " + SPEC,
    "Saturation: anti-windup, the implicit super-twisting, the ISMC surface rate (issue 20)":
        "the rules' constants, a citation's year and the tests' sample counts: " + SPEC,
    "Driving: forward speed and turn rate (issue 15)":
        "the reference rules, the figure-eight's schedule and the turn-rate search (twip_codegen/sim/driving.py), "
        "tests/test_contact.py's tolerance: " + SPEC,
    "A second robot: the Caltech AMBER Segway (`--robot caltech-segway`, issue 20)":
        "the preset's values and their published sources (tests/test_caltech.py checks the file against them)",
    "Sensor-level control: gyro, encoders and battery in, PWM out (issue 21)":
        "the nxt sensor model's constants (twip_codegen/sim/sensors.py), status bits, nxtOSEK's gains, the study's "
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
    from twip_codegen.core import files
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
