"""The budget of an nxtOSEK / EV3RT drop-in (``twip export --api nxtosek --report``) on the
processors owners have: the NXT's ARM7TDMI, the EV3's ARM926EJ-S, and a Cortex-M4F beside them.

Per target, the folder's C is compiled with the owners' flags and ``-fstack-usage
-fcallgraph-info=su``; then

- **code**: a full link (``-nostdlib``, libgcc, libm and libc; ``--gc-sections``) kept from
  ``balance_control`` and ``balance_init`` only, measured with ``arm-none-eabi-size``: what the
  drop-in adds to a firmware, soft-float helpers included;
- **stack**: the deepest chain of GCC's call graph (the ``.ci`` files) from ``balance_control``,
  each function's frame from its ``-fstack-usage`` figure; the one indirect call (the law
  ``balancer.c`` binds) resolved to that law; library functions (soft-float helpers, ``memcpy``)
  have no ``.ci`` node, so their frames are read off the linked image's disassembly (pushes and
  ``sub sp``), through the calls they make;
- **instructions per call**: ``templates/nxtosek_measure/measure.c`` under QEMU with
  ``-icount shift=0`` (the NXT's binary on ``versatilepb -cpu ti925t``, an ARMv4T like the
  ARM7TDMI; the EV3's on ``versatilepb``'s ARM926EJ-S; the M4F's on ``mps2-an386``), averaged over
  1000 calls, the loop's own cost subtracted.  The same program's PWM lines are returned too
  (``rows``), for a comparison with the host.
"""

from __future__ import annotations

import os
import re
import subprocess
import tempfile
from importlib.resources import files
from pathlib import Path

from ..core.errors import TwipError
from .export import ARM, _run, _tool
from .export import TEMPLATES as FIRMWARE_TEMPLATES

__all__ = ["TARGETS", "budget_nxtosek", "call_graph_stack", "measure_source", "ALLOWED_LIBM", "ALLOWED_LIBC"]

MEASURE = Path(str(files(__package__) / "templates" / "nxtosek_measure" / "measure.c"))
#: the maths-library symbols the drop-in may call
ALLOWED_LIBM = {"sinf", "cosf", "sqrtf", "fabsf"}   # fabsf: a call under -ffreestanding (nxtOSEK's flags)
#: symbols of the C library proper (not libm) the drop-in may call
ALLOWED_LIBC = {"memcpy", "memset"}
#: the owners' processors: compile flags (nxtOSEK's ecrobot.mak: ARM7TDMI Thumb -Os; EV3RT: ARM926EJ-S
#: -O2, no FPU), and how QEMU runs the measurement
TARGETS = {
    "nxt": {"title": "NXT ARM7TDMI (Thumb, -Os, soft float)",
            # nxtOSEK's ecrobot/tool_gcc.mak CFLAGS (its inlining parameter included), soft float
            "flags": ["-mcpu=arm7tdmi", "-mthumb", "-mthumb-interwork", "-mfloat-abi=soft", "-Os", "-ffreestanding",
                      "-fsigned-char", "--param", "max-inline-insns-single=1000"],
            "qemu": ["-M", "versatilepb", "-cpu", "ti925t"], "counter": "TWIP_SP804"},
    "ev3": {"title": "EV3 ARM926EJ-S (ARM, -O2, soft float)",
            "flags": ["-mcpu=arm926ej-s", "-marm", "-mfloat-abi=soft", "-O2"],
            "qemu": ["-M", "versatilepb"], "counter": "TWIP_SP804"},
    "m4f": {"title": "Cortex-M4F (Thumb-2, -O2, hard float)", "flags": [*ARM, "-O2"],
            "qemu": ["-M", "mps2-an386"], "counter": "TWIP_SYSTICK"},
}
ENTRY = "balance_control"
_NODE = re.compile(r'node: \{ title: "([^"]+)" label: "[^"]*?\\n[^"]*?\\n(\d+) bytes')
_EDGE = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')


def _graph(folder: Path) -> tuple[dict[str, int], dict[str, set[str]]]:
    frames: dict[str, int] = {}
    calls: dict[str, set[str]] = {}
    for ci in folder.glob("*.ci"):
        text = ci.read_text()
        for name, nbytes in _NODE.findall(text):
            frames[name] = int(nbytes)
        for src, dst in _EDGE.findall(text):
            calls.setdefault(src, set()).add(dst)
    return frames, calls


def _veneer(name: str) -> str:
    """``____aeabi_fmul_from_thumb`` (an interworking veneer) -> ``__aeabi_fmul``."""
    m = re.match(r"^__(.+)_from_(?:thumb|arm)$", name)
    return m.group(1) if m else name


def _library_frames(objdump: str, nm: str, elf: Path, cwd: Path) -> tuple[dict[str, int], dict[str, set[str]]]:
    """Frames and calls of every function of the linked image, from its disassembly: the
    registers pushed (``push``, ``stmdb sp!``/``stmfd sp!``, ``str rN, [sp, #-N]!``) and ``sub sp, #N``; calls are
    ``bl``/``blx`` to a named symbol (veneers mapped to their target).  A symbol sharing its
    address with another (``__aeabi_fadd`` and ``__addsf3``) gets that one's frame and calls."""
    frames: dict[str, int] = {}
    calls: dict[str, set[str]] = {}
    name = None
    for line in _run([objdump, "-d", "--no-show-raw-insn", str(elf)], cwd).splitlines():
        head = re.match(r"^([0-9a-f]+) <([^>]+)>:$", line)
        if head:
            name = head.group(2)
            frames.setdefault(name, 0)
            continue
        if name is None or ":" not in line:
            continue
        ins = line.split(":", 1)[1].strip()
        push = re.match(r"(?:push|stmdb\s+sp!,|stmfd\s+sp!,)\s*\{([^}]*)\}", ins)
        if push:
            frames[name] += 4 * len([r for r in push.group(1).split(",") if r.strip()])
        pre = re.match(r"str\s+\w+,\s*\[sp,\s*#-(\d+)\]!", ins)    # str lr, [sp, #-8]! (libgcc's fcmp)
        if pre:
            frames[name] += int(pre.group(1))
        sub = re.match(r"sub\s+sp,\s*(?:sp,\s*)?#(\d+)", ins)
        if sub:
            frames[name] += int(sub.group(1))
        call = re.match(r"blx?\s+[0-9a-f]+\s+<([^>+]+)>", ins)
        if call:
            calls.setdefault(name, set()).add(call.group(1))
    at: dict[str, list[str]] = {}
    for line in _run([nm, str(elf)], cwd).splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[1] in "tTwW":
            at.setdefault(parts[0], []).append(parts[2])
    for names in at.values():
        known = [n for n in names if n in frames]
        for n in names:
            if known and n not in frames:
                frames[n] = frames[known[0]]
                calls[n] = calls.get(known[0], set())
    for n in list(frames):                  # a veneer costs nothing and calls its target
        if _veneer(n) != n:
            calls[n] = calls.get(n, set()) | {_veneer(n)}
    return frames, calls


def call_graph_stack(frames: dict[str, int], calls: dict[str, set[str]], entry: str,
                     indirect: str | None = None) -> tuple[int, list[str]]:
    """The deepest chain from ``entry``: (bytes, the chain).  ``__indirect_call`` stands for
    ``indirect``; a function with no frame known counts 0 (listed by :func:`budget_nxtosek`);
    recursion is refused (no bound)."""
    memo: dict[str, tuple[int, list[str]]] = {}

    def walk(name: str, path: tuple[str, ...]) -> tuple[int, list[str]]:
        if name == "__indirect_call":
            if indirect is None:
                raise TwipError(f"{entry} makes an indirect call and no target was given")
            name = indirect
        if name in path:
            raise TwipError(f"recursion through {name}: the stack has no static bound")
        if name not in memo:
            best = (0, [])
            for callee in sorted(calls.get(name, ())):
                depth = walk(callee, path + (name,))
                if depth[0] > best[0]:
                    best = depth
            memo[name] = (frames.get(name, 0) + best[0], [name, *best[1]])
        return memo[name]

    return walk(entry, ())


def measure_source(folder: Path, offset: float, counts_per_deg: float) -> list[str]:
    """The flags that build ``measure.c`` against the drop-in ``folder``."""
    return [f"-DMEASURE_OFFSET={offset!r}F", f"-DMEASURE_COUNTS_PER_DEG={counts_per_deg!r}F",
            "-I", str(folder), str(MEASURE), *map(str, sorted(folder.glob("*.c")))]


def _qemu(target: dict, elf: Path, cwd: Path) -> str:
    cmd = [_tool("qemu-system-arm"), *target["qemu"], "-nographic", "-monitor", "none", "-serial", "none",
           "-semihosting-config", "enable=on,target=native", "-icount", "shift=0", "-kernel", str(elf)]
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "QEMU_AUDIO_DRV": "none"})
    if proc.returncode != 0:
        raise TwipError(f"{' '.join(cmd)} failed:\n{proc.stdout}{proc.stderr}")
    return proc.stdout


def budget_nxtosek(folder: Path, targets=("nxt", "ev3", "m4f"), offset: float = 600.0,
                   counts_per_deg: float = 1.0, instructions: bool = True) -> dict:
    """Code, stack and instructions per call of ``balance_control`` on each of ``targets``.

    Parameters
    ----------
    folder : Path
        A folder written by :func:`.export_nxtosek.export_nxtosek`.
    offset, counts_per_deg : float
        The gyro offset [count] and scale [count per deg/s] the measurement's readings use.
    instructions : bool
        Also run ``measure.c`` under QEMU (False: sizes and stack only, no QEMU needed).

    Returns
    -------
    dict
        Per target: ``code`` (``text``, ``data``, ``bss`` bytes of the linked drop-in),
        ``stack`` (bytes, the deepest chain), ``chain``, ``unknown_frames`` (functions on the
        graph with no frame found), ``undefined_symbols`` and ``only_allowed_calls`` (the
        library symbols the drop-in's own objects call, beyond the soft-float helpers),
        ``instructions_per_call`` and ``rows`` (the measurement's PWM lines).
    """
    folder = Path(folder).resolve()
    gcc = _tool("arm-none-eabi-gcc")
    size, nm, objdump = (_tool(t) for t in ("arm-none-eabi-size", "arm-none-eabi-nm", "arm-none-eabi-objdump"))
    bound = re.search(r"twip_f32_balancer_init_law\([^;]*?,\s*(\w+)\)", (folder / "balancer.c").read_text())
    law_fn = bound.group(1) if bound else None
    out = {}
    for key in targets:
        target = TARGETS[key]
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            objects = []
            for src in sorted(folder.glob("*.c")):
                obj = tmp / (src.stem + ".o")
                _run([gcc, *target["flags"], "-std=c99", "-ffunction-sections", "-fdata-sections", "-fstack-usage",
                      "-fcallgraph-info=su", "-Wall", "-Wextra", "-Werror", "-Wno-unused-parameter",
                      "-I", str(folder), "-c", str(src), "-o", str(obj)], tmp)
                objects.append(str(obj))
            elf = tmp / "dropin.elf"
            _run([gcc, *target["flags"], "-nostartfiles", "-nostdlib", "-Wl,--gc-sections", f"-Wl,-e,{ENTRY}",
                  "-Wl,-u,balance_init", *objects, "-lm", "-lgcc", "-lc", "-lgcc", "-o", str(elf)], tmp)
            text, data, bss = (int(v) for v in _run([size, str(elf)], tmp).splitlines()[1].split()[:3])
            frames, calls = _graph(tmp)
            lib_frames, lib_calls = _library_frames(objdump, nm, elf, tmp)
            own = set(frames)
            for name, nbytes in lib_frames.items():
                if name not in own:
                    frames[name] = nbytes
                    calls.setdefault(name, set()).update(lib_calls.get(name, ()))
            stack, chain = call_graph_stack(frames, calls, ENTRY, law_fn)
            linked = {line.split()[-1] for line in _run([nm, str(elf)], tmp).splitlines() if line.strip()}
            reached = _reached(calls, ENTRY, law_fn) | _reached(calls, "balance_init", law_fn)
            undefined = sorted(n for n in reached - own if not n.startswith("__aeabi") and not n.startswith("__")
                               and n != "__indirect_call" and n in linked)
            figures = {"title": target["title"], "flags": " ".join(target["flags"]),
                       "code": {"text": text, "data": data, "bss": bss}, "stack": stack, "chain": chain,
                       "unknown_frames": sorted(n for n in reached if n not in frames and n != "__indirect_call"),
                       "undefined_symbols": undefined,
                       "only_allowed_calls": set(undefined) <= ALLOWED_LIBM | ALLOWED_LIBC}
            if instructions:
                figures.update(_measure(target, folder, tmp, gcc, offset, counts_per_deg))
        out[key] = figures
    return out


def _reached(calls: dict[str, set[str]], entry: str, indirect: str | None) -> set[str]:
    seen, todo = set(), [entry]
    while todo:
        name = todo.pop()
        name = indirect if name == "__indirect_call" and indirect else name
        if name in seen:
            continue
        seen.add(name)
        todo.extend(calls.get(name, ()))
    return seen


def _measure(target: dict, folder: Path, tmp: Path, gcc: str, offset: float, counts_per_deg: float) -> dict:
    elf = tmp / "measure.elf"
    flags = [*target["flags"], "-std=c99", "-ffp-contract=off", f"-D{target['counter']}"]
    if target["counter"] == "TWIP_SYSTICK":
        link = [str(FIRMWARE_TEMPLATES / "startup.c"), "--specs=rdimon.specs", "-nostartfiles",
                "-T", str(FIRMWARE_TEMPLATES / "mps2-an386.ld")]
    else:
        link = ["--specs=rdimon.specs"]
    _run([gcc, *flags, *measure_source(folder, offset, counts_per_deg), *link, "-Wl,--gc-sections", "-lm",
          "-o", str(elf)], tmp)
    lines = _qemu(target, elf, tmp).splitlines()
    per_call = [float(line.split(",")[1]) for line in lines if line.startswith("instructions_per_call,")]
    if not per_call:
        raise TwipError(f"measure.elf printed no instruction count:\n{chr(10).join(lines)}")
    return {"instructions_per_call": per_call[0], "rows": [line for line in lines if line[:1].isdigit()]}
