"""Writes the generated blocks of the README and the docs pages from the commands that compute
them (``make readme``).

``python tools/readme_blocks.py [--root DIR] [--cheap] [--only NAME ...]`` runs each block's
``twip`` command lines, renders the block from their output (JSON, or the files they write) and
replaces the text between ``<!-- gen:NAME:begin (...) -->`` and ``<!-- gen:NAME:end -->`` in the
page that holds it (``Block.page``: ``README.md`` or ``docs/<topic>.md``); the begin marker names
the command lines. Every sentence of a block that states a result (which
controller has the smallest offset, which rows keep every robot up) is computed from the numbers,
not typed. All blocks are rendered before anything is written, and each page is replaced in one
rename (``twip_codegen.core.files.write_text``): a command that fails leaves every page as it was
(exit 2).

Blocks are ``cheap`` (a few seconds: ``tests/test_readme.py`` renders them again and compares
them with the pages) or ``expensive`` (minutes: the 1000-sample study, the Caltech report, the
timed runs), which only ``make readme`` runs; ``--cheap`` rewrites the cheap ones alone. A block
that states a time measures it: wall and CPU time (user + system of the command's processes,
``resource.getrusage``) of the command run as a child process, with the machine's cores, CPU model
and load average, which the block states.

``make demo`` writes the report blocks (``tools/readme_report.py``) and ``make bench`` the
benchmark section of ``docs/benchmarks.md`` (``bench/run.py``); ``HAND_WRITTEN`` lists, page by
page, the sections that still hold figures outside any generated block, each with the reason (the
test keeps the list complete). ``PAGES`` are the files whose code blocks ``tests/test_readme.py``
runs and whose figures it checks.
"""

from __future__ import annotations

import re
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

import readme_front as front  # noqa: E402
import readme_render as r  # noqa: E402
import readme_report  # noqa: E402,F401  (tools/ is not a package; make demo's blocks)
from readme_run import Block  # noqa: E402

BLOCKS = {b.name: b for b in [
    Block("worked-example", ["twip simulate --t-end 10"], "cheap", front.make_worked_example),
    Block("recommend", ["twip design --sensors nxt --json"], "cheap", front.make_recommend),
    Block("design", ["twip design --robot nxtway-gs --spread 0.2 --rate 1000 --json"], "cheap", r.make_design,
          page="docs/results.md"),
    Block("offsets", ["twip simulate --controller C --x0=0,0.1,0,0,0,0 --input-offset=1,1,1 --t-end 20 --json"],
          "cheap", r.make_offsets, over=r.OFFSET_ROWS, page="docs/results.md"),
    Block("sta-offset", ["twip simulate --controller sta --input-offset=0.5,0.5,1 --t-end 20 --json",
                         "twip simulate --controller sta --input-offset=0.5,0.5,1 --t-end 20 --rate 2000 --json"],
          "cheap", r.make_sta_offset, page="docs/saturation.md"),
    Block("ismc-rate", ["twip simulate --controller ismc --t-end 0.1 --json",
                        "twip simulate --controller ismc --voltage-limit 4 --t-end 0.1 --json"],
          "cheap", r.make_ismc_rate, page="docs/saturation.md"),
    Block("saturation", list(r.SAT_MARGINS + r.SAT_RUNS), "cheap", r.make_saturation, page="docs/saturation.md"),
    Block("sensor-runs", ["twip simulate --sensors nxt --controller C --t-end 20 --json"]
          + [f"twip simulate --sensors nxt --controller {c} {r.HARD} --t-end 20 --json" for c in r.SENSOR_HARD_ROWS],
          "cheap", r.make_sensor_runs, over=r.SENSOR_ROWS, page="docs/sensors.md"),
    Block("tracking", list(r.TRACKING), "cheap", r.make_tracking, page="docs/driving.md"),
    Block("estimator", ["twip simulate --sensors nxt --controller smc --t-end 0.004 --json"], "cheap",
          r.make_estimator, page="docs/sensors.md"),
    Block("realloop", [r.REALLOOP], "cheap", r.make_realloop, page="docs/realloop.md"),
    Block("substeps", ["twip robots --template > stiff.toml", "twip linearize --robot nxtway-gs --json",
                       "twip linearize --robot stiff.toml --json",
                       "twip simulate --robot stiff.toml --controller lqr --t-end 2 --json",
                       "twip simulate --robot stiff.toml --controller lqr --t-end 2 --substeps 1 --json"],
          "cheap", r.make_substeps, page="docs/cli.md"),
    Block("feedforward", ["twip simulate --controller lqr --v-ref 1 --t-end 0.002 --json",
                          "twip simulate --controller lqr --yaw-rate-ref 1 --t-end 0.002 --json"],
          "cheap", r.make_feedforward, page="docs/driving.md"),
    Block("memory", ["twip report --t-end 1000 --rate 10000 --out big", "twip simulate --json --t-end 3000"],
          "cheap", r.make_memory, page="docs/cli.md"),
    Block("sensor-margins", list(r.SENSOR_MARGINS), "cheap", r.make_sensor_margins, page="docs/sensors.md"),
    Block("sensor-lanes", ["python bench/run.py --part sensors"], "expensive", r.make_sensor_lanes,
          page="docs/realloop.md"),
    Block("firmware", list(r.FIRMWARE + r.FIRMWARE_3D + (r.DROP_IN,)), "expensive", r.make_firmware,
          page="docs/firmware.md"),
    Block("casadi", ["python tools/casadi_counts.py"], "expensive", r.make_casadi, page="docs/generated-c.md"),
    Block("robustness", ["twip robustness --samples 1000 --spread 0.2 --seed 11 --json"], "expensive", r.make_study,
          page="docs/robustness.md"),
    Block("sensor-robustness", ["twip robustness --sensors nxt --samples 200 --spread 0.2 --seed 11 --json"],
          "expensive", r.make_study, page="docs/sensors.md"),
    Block("caltech", ["twip report --robot caltech-segway --out r", "twip linearize --robot caltech-segway --json"],
          "expensive", r.make_caltech, page="docs/caltech.md"),
    Block("cost", ["twip robustness --samples 1000 --spread 0.2 --seed 11 --out rob",
                   "twip report --robot nxtway-gs --out out"], "expensive", r.make_cost, page="docs/robustness.md"),
]}

# Pages (the files whose code blocks and figures tests/test_readme.py checks) and, page by page, the
# sections (their heading) that hold figures outside any generated block, and why. The test fails
# when a section with such figures is missing here or an entry is stale.
PAGES = (
    "README.md",
    "docs/install.md",
    "docs/layout.md",
    "docs/model.md",
    "docs/cli.md",
    "docs/python.md",
    "docs/results.md",
    "docs/robustness.md",
    "docs/saturation.md",
    "docs/driving.md",
    "docs/sensors.md",
    "docs/realloop.md",
    "docs/caltech.md",
    "docs/firmware.md",
    "docs/generated-c.md",
    "docs/startup.md",
    "docs/benchmarks.md",
    "docs/development.md",
)
SPEC = "settings, rules and limits the code states (inputs, not results)"
HAND_WRITTEN: dict[str, dict[str, str]] = {
    "README.md": {
        "Installing": "the wheels' Python versions (pyproject.toml's [tool.cibuildwheel]): " + SPEC,
        "A worked example": "the example's initial speed (the default x0, twip_codegen/core/defaults.py): " + SPEC,
        "Which controller to use, and why": "the robust design's default box (DEFAULT_SPREAD): " + SPEC,
        "The commands": "the exit status of bad input: " + SPEC,
    },
    "docs/install.md": {
        'Quick start (fresh Debian/Ubuntu machine)':
            "make test's time and test count: the lead's `.ci/run` from a fresh clone on a quiet machine (the"
            ' whole suite, minutes of both cores: not run by make readme)',
        'Installing':
            "the wheel configuration's Python versions and platforms (pyproject.toml), the CMake and "
            "auditwheel versions required, tests/test_install.py's tolerance and the numbered reasons: " + SPEC,
    },
    "docs/layout.md": {
        'What is where':
            'the defaults (twip_codegen/core/defaults.py) and the numbered steps of adding a controller: ' + SPEC,
    },
    "docs/model.md": {
        'The model':
            "robot-key ranges and default rules (derive/symbols.py), the preset's inertias (its file), the "
            'tolerances tests/test_model3d_runtime.py asserts: ' + SPEC,
    },
    "docs/cli.md": {
        'Bad input, outputs and interruptions':
            'exit statuses, permissions, size limits, the memory limit: ' + SPEC,
        'Integration: substeps and `diverged`':
            "the substep rule's constants (tests/test_reliability.py checks the half-disk): " + SPEC,
        'The compiled code on disk':
            "the self-test's status and volts, the scheduler time-out: " + SPEC,
    },
    "docs/python.md": {
        'Python':
            "arguments of the example code and examples/python_control_interop.py's tolerance: " + SPEC,
    },
    "docs/results.md": {
        "The paper's comparison on the NXTway-GS (`make demo`)":
            "the settling convention, the run's settings and tests/test_lqr_dare.py's tolerance: " + SPEC,
        'Disturbance margins (`twip margins`)':
            "the search's settings (twip_codegen/studies/margins.py) and tests: " + SPEC,
        'The robust sliding-mode design (`twip design`, `SlidingMode.robust`)':
            "the design rule's constants and the check's initial states (twip_codegen/control/smc_design.py):"
            ' ' + SPEC,
    },
    "docs/robustness.md": {
        "Robustness: what the paper's title promises":
            "the study's settings, the STA's gain rule and the samples tests/test_sta_box.py runs: " + SPEC,
        'What a study and the report cost':
            "the tolerances of tests/test_metrics_batch.py and tests/test_metrics_design.py, the filter's "
            'order and import cost: ' + SPEC,
    },
    "docs/saturation.md": {
        'Saturation: anti-windup, the implicit super-twisting, the ISMC surface rate':
            "the rules' constants, a citation's year and the tests' sample counts: " + SPEC,
    },
    "docs/driving.md": {
        'Driving: forward speed and turn rate':
            "the reference rules, the figure-eight's schedule and the turn-rate search "
            "(twip_codegen/sim/driving.py), tests/test_contact.py's tolerance: " + SPEC,
    },
    "docs/sensors.md": {
        'Sensor-level control: gyro, encoders and battery in, PWM out':
            "the nxt sensor model's constants (twip_codegen/sim/sensors.py), status bits, nxtOSEK's gains, "
            "the study's draws and the tests' bounds: " + SPEC,
    },
    "docs/realloop.md": {
        'The loop that runs: every law designed and certified for the robot':
            "the rules' constants (twip_codegen/control/realloop.py, sim/sensor_model.py's envelope rule, the"
            " bench's runs in tests/test_realloop_dropin.py), not results: the results are the realloop block",
        'The sensor-level loop on lanes':
            'lane count, delays and the seed rule: ' + SPEC,
    },
    "docs/caltech.md": {
        'A second robot: the Caltech AMBER Segway (`--robot caltech-segway`)':
            "the preset's values and their published sources (tests/test_caltech.py checks the file against "
            'them)',
    },
    "docs/firmware.md": {
        'Firmware on an emulated Cortex-M4F':
            "the check's tolerances (twip_codegen/firmware/export.py TOLERANCE): " + SPEC,
    },
    "docs/generated-c.md": {
        'Generated C for firmware':
            'a status value (0 V): ' + SPEC,
        'The prepared split, the solved mass matrix, lanes':
            "the parameter and prepared-constant counts (generated/c/twip.h), the tests' robot counts and "
            'tolerances, vector widths: ' + SPEC,
        'The 3-D plant prepared and in the lanes':
            "the prepared-constant count, the mass matrix's zeros and the tests' tolerances: " + SPEC,
        'One numerical path':
            "the sine's construction (33-bit parts, 60 lines), the bounds and argument sets "
            "tests/test_sincos.py asserts, the lane tests' sizes: " + SPEC,
    },
    "docs/development.md": {
        'Tests':
            'the tolerances tests/test_independent_physics.py asserts: settings, rules and limits the code '
            "states (inputs, not results); make mutation's result (89 of 89, 583 s): the lead's run on main "
            '(about 10 minutes; mutation.json is not committed)',
    },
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
    """Block ``name`` (markers included) from its commands' output now."""
    block = BLOCKS[name]
    with tempfile.TemporaryDirectory(prefix="readme-") as tmp:
        body = block.render(block, Path(tmp))
    return f"{block.begin()}\n\n{body}\n\n{block.end()}"


def blocks_in(text: str, names=None) -> dict[str, str]:
    """The generated blocks of a page's ``text`` by name, markers included (of ``names``, or all)."""
    found = {}
    for name, block in BLOCKS.items():
        if names is not None and name not in names:
            continue
        head = f"\n<!-- gen:{name}:begin "
        if head in text:
            start = text.index(head) + 1
            stop = text.index(block.end(), start) + len(block.end())
            found[name] = text[start:stop]
    return found


def update(root: Path, names: list[str]) -> list[str]:
    """Render ``names`` and write each into its page under ``root``; nothing is written unless every
    page has its markers and every block renders."""
    by_page: dict[str, list[str]] = {}
    for name in names:
        by_page.setdefault(BLOCKS[name].page, []).append(name)
    texts = {}
    for page, wanted in by_page.items():
        path = root / page
        text = path.read_text() if path.is_file() else ""
        missing = [n for n in wanted if n not in blocks_in(text, wanted)]
        if missing:
            raise ValueError(f"{path} has no markers for {', '.join(missing)} "
                             f"('<!-- gen:NAME:begin ...' ... '<!-- gen:NAME:end -->')")
        texts[page] = text
    fresh = {}
    for name in names:
        print(f"readme_blocks: {name} ...", file=sys.stderr, flush=True)
        fresh[name] = render(name)
    from twip_codegen.core import files
    for page, wanted in by_page.items():
        text = texts[page]
        present = blocks_in(text, wanted)
        for name in wanted:
            text = text.replace(present[name], fresh[name])
        files.write_text(root / page, text, page)
    return names


def main(argv: list[str]) -> int:
    import argparse
    parser = argparse.ArgumentParser(prog="python tools/readme_blocks.py", description=__doc__.split("\n")[0])
    parser.add_argument("--root", type=Path, default=ROOT, help="the folder the pages are in (default: this checkout)")
    parser.add_argument("--cheap", action="store_true", help="only the cheap blocks")
    parser.add_argument("--only", nargs="+", choices=sorted(BLOCKS), help="only these blocks")
    args = parser.parse_args(argv)
    names = args.only or [n for n, b in BLOCKS.items() if not args.cheap or b.cost == "cheap"]
    try:
        update(args.root, names)
    except (OSError, ValueError, RuntimeError) as err:
        print(f"readme_blocks: {err}; no page was changed", file=sys.stderr)
        return 2
    print(f"updated the blocks ({', '.join(names)}) of {', '.join(sorted({BLOCKS[n].page for n in names}))}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
