"""Running ``twip`` command lines for the generated blocks of the README and the docs pages, and
formatting their figures (tools/readme_blocks.py, ``make readme``): in this process (``twip_codegen.cli.main``) for the
output, or as a child process, measured (wall and CPU time, the machine and its load), for a
block that states a time."""

from __future__ import annotations

import contextlib
import io
import json
import os
import platform
import resource
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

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


def twip_stdout(command: str) -> str:
    """``twip ARGS`` run in this process: its standard output."""
    from twip_codegen import cli
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = cli.main(shlex.split(command)[1:])
    if status != 0:
        raise RuntimeError(f"{command}: exit {status}: {err.getvalue().strip()[-500:]}")
    return out.getvalue()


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


@dataclass
class Block:
    """A generated block of a page (the README or a docs page): the command lines its marker names,
    its cost, its renderer (``render(block, folder)`` runs the command lines in a temporary folder
    and returns the text) and the page that holds it (relative to the repository)."""

    name: str
    commands: list[str]            # the twip command lines (C stands for each of `over`)
    cost: str                      # "cheap" (the test renders it again) or "expensive"
    render: Callable[["Block", Path], str]
    over: tuple = ()               # values of C in the command lines
    page: str = "README.md"        # the file that holds the block, relative to the repository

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
