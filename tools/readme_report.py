"""Writes the README's comparison figures from a report (``make demo`` runs it after ``twip report``).

``python tools/readme_report.py out/report.md README.md`` replaces the text between
``<!-- report:begin ... -->`` and ``<!-- report:end -->`` with these parts of ``report.md``, as the
report wrote them: Table II, its companion (how hard each controller works), the disturbance
margins, and the verdict computed from the run.  So the README's comparison figures are the last
``make demo``'s, as the benchmark section is the last ``make bench``'s (``bench/run.py``).
A README without the markers, or a report without one of the parts, is an error (exit 2) and
nothing is written.
"""

from __future__ import annotations

import sys
from pathlib import Path

BEGIN = "<!-- report:begin (make demo writes this section from out/report.md: tools/readme_report.py) -->"
END = "<!-- report:end -->"
COMPANION = "Table II's companion"


def _section(report: str, heading: str) -> tuple[str, str]:
    """The title and body of the ``## heading...`` section of report.md (up to the next ``## ``)."""
    for block in report.split("\n## ")[1:]:
        title, _, body = block.partition("\n")
        if title.startswith(heading):
            return title.strip(), body.strip()
    raise ValueError(f"report.md has no section '## {heading}...'")


def render(report: str) -> str:
    """The README block (markers included) of report.md's text ``report``."""
    _, table2 = _section(report, "Table II")
    if COMPANION not in table2:
        raise ValueError(f"report.md's Table II has no paragraph '{COMPANION}'")
    settling = table2[:table2.index("\n\n")] if table2.startswith("|") else ""
    if not settling:
        raise ValueError("report.md's Table II does not start with its table")
    companion = table2[table2.index(COMPANION):]
    margins = _section(report, "Disturbance margins")
    verdict = _section(report, "Verdict")
    return "\n\n".join([BEGIN, "**Table II** (settling times, s; the paper's values in its last columns):", settling,
                        companion, f"**{margins[0]}.** {margins[1]}", f"**{verdict[0]}:**", verdict[1],
                        END])


def update(report_md: Path, readme: Path) -> None:
    text = readme.read_text()
    if BEGIN not in text or END not in text:
        raise ValueError(f"{readme} has no '{BEGIN}' ... '{END}' markers")
    block = render(report_md.read_text())
    head, rest = text.split(BEGIN, 1)
    tail = rest.split(END, 1)[1]
    readme.write_text(head + block + tail)


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: python tools/readme_report.py REPORT.md README.md", file=sys.stderr)
        return 2
    try:
        update(Path(argv[0]), Path(argv[1]))
    except (OSError, ValueError) as err:
        print(f"readme_report: {err}", file=sys.stderr)
        return 2
    print(f"updated the comparison section of {argv[1]} from {argv[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
