"""Writes the docs pages' report figures from a report (``make demo`` runs it after ``twip report``).

``python tools/readme_report.py out/report.md .`` replaces the text between each pair of markers
``<!-- report:NAME:begin ... -->`` and ``<!-- report:NAME:end -->`` of the page that holds it
(``PAGES``, under the checkout given) with parts of ``report.md``, as the report wrote them; with a
file instead of a folder, that one file holds every pair:

- ``comparison``: Table II, its companion (how hard each controller works), the disturbance
  margins and the verdict computed from the run;
- ``driving``: the speed and turn-rate commands on the 3-D plant (tracking errors, the highest
  turn rate tracked);
- ``sensors``: the sensor-level table and margins (gyro counts, encoders, battery, PWM).

So the pages' report figures are the last ``make demo``'s, as the benchmark section is the last
``make bench``'s (``bench/run.py``).  A page without its pair of markers, or a report without one
of the parts, is an error (exit 2) and nothing is written.
"""

from __future__ import annotations

import sys
from pathlib import Path

COMPANION = "Table II's companion"


def begin(name: str) -> str:
    return f"<!-- report:{name}:begin (make demo writes this block from out/report.md: tools/readme_report.py) -->"


def end(name: str) -> str:
    return f"<!-- report:{name}:end -->"


def _section(report: str, heading: str) -> tuple[str, str]:
    """The title and body of the ``## heading...`` section of report.md (up to the next ``## ``)."""
    for block in report.split("\n## ")[1:]:
        title, _, body = block.partition("\n")
        if title.startswith(heading):
            return title.strip(), body.strip()
    raise ValueError(f"report.md has no section '## {heading}...'")


def _comparison(report: str) -> str:
    _, table2 = _section(report, "Table II")
    if not table2.startswith("|") or COMPANION not in table2:
        raise ValueError(f"report.md's Table II does not start with its table and have '{COMPANION}'")
    settling = table2[:table2.index("\n\n")]
    companion = table2[table2.index(COMPANION):]
    margins = _section(report, "Disturbance margins")
    verdict = _section(report, "Verdict")
    return "\n\n".join(["**Table II** (settling times, s; the paper's values in its last columns):", settling,
                        companion, f"**{margins[0]}.** {margins[1]}", f"**{verdict[0]}:**", verdict[1]])


def _whole(heading: str):
    def render(report: str) -> str:
        title, body = _section(report, heading)
        return f"**{title}.** {body}"
    return render


BLOCKS = {"comparison": _comparison, "driving": _whole("Driving"), "sensors": _whole("Sensor level")}
# the page (relative to the checkout) that holds each block
PAGES = {"comparison": "docs/results.md", "driving": "docs/driving.md", "sensors": "docs/sensors.md"}


def render(report: str, name: str = "comparison") -> str:
    """Block ``name`` (markers included) from report.md's text ``report``."""
    return f"{begin(name)}\n\n{BLOCKS[name](report)}\n\n{end(name)}"


def update(report_md: Path, target: Path) -> list[Path]:
    """Write every block into its page under the folder ``target`` (or all into the file ``target``);
    all pages are checked and rendered before any is written."""
    report = report_md.read_text()
    pages = {name: target / PAGES[name] if target.is_dir() else target for name in BLOCKS}
    texts = {path: path.read_text() for path in set(pages.values())}
    for name, path in pages.items():
        if begin(name) not in texts[path] or end(name) not in texts[path]:
            raise ValueError(f"{path} has no '{begin(name)}' ... '{end(name)}' markers")
    for name, path in pages.items():
        head, rest = texts[path].split(begin(name), 1)
        texts[path] = head + render(report, name) + rest.split(end(name), 1)[1]
    for path, text in texts.items():
        path.write_text(text)
    return sorted(texts)


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: python tools/readme_report.py REPORT.md CHECKOUT_OR_PAGE", file=sys.stderr)
        return 2
    try:
        written = update(Path(argv[0]), Path(argv[1]))
    except (OSError, ValueError) as err:
        print(f"readme_report: {err}", file=sys.stderr)
        return 2
    print(f"updated the report blocks ({', '.join(BLOCKS)}) of {', '.join(map(str, written))} from {argv[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
