"""The README and the docs pages stay true: the command lines of their code blocks run (the cheap
ones, in one process, page after page in one folder) or parse with the command line's own parser
(the expensive ones, which other tests run: ``twip report`` in tests/test_report.py, ``twip export``
under QEMU in tests/test_export.py), their make targets and pip extras exist, and every file they
name is in the repository, is written by the code (its name is in the source that writes it) or is
made by one of their own command lines. The pages are ``tools/readme_blocks.PAGES``."""

from __future__ import annotations

import contextlib
import fnmatch
import io
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from twip_codegen import cli

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
import readme_blocks  # noqa: E402  (tools/ is not a package)
import readme_front  # noqa: E402
import readme_render  # noqa: E402

PAGES = {page: (ROOT / page).read_text() for page in readme_blocks.PAGES}
README = "\n".join(PAGES.values())          # every page's text, for the checks of all of them
# Commands whose run is another test's job (minutes of CPU here): only parsed.
PARSED_ONLY = {"report": "tests/test_report.py", "export": "tests/test_export.py"}


def code_blocks(language: str) -> list[str]:
    return re.findall(rf"^```{language}\n(.*?)^```", README, re.S | re.M)


def command_lines() -> list[str]:
    """Every line of the ``sh`` blocks, comments removed, split at ``;`` and ``&&``."""
    commands = []
    for block in code_blocks("sh"):
        for line in block.splitlines():
            lexer = shlex.shlex(line, posix=True, punctuation_chars=";&|>")
            lexer.whitespace_split = True
            words, current = [], []
            for token in lexer:
                if token in (";", "&&"):
                    words.append(current)
                    current = []
                else:
                    current.append(token)
            words.append(current)
            commands += [w for w in words if w]
    return commands


def _twip_commands() -> list[list[str]]:
    """The arguments of every ``twip`` line, up to a ``>`` redirection."""
    return [words[1:words.index(">")] if ">" in words else words[1:] for words in command_lines()
            if words[0] == "twip"]


def test_the_readme_has_the_command_lines_this_file_checks():
    kinds = {words[0] for words in command_lines()}
    assert {"twip", "make", "pip"} <= kinds, kinds
    assert not kinds - {"twip", "make", "pip", "printf"}, f"a kind of command line no test checks: {kinds}"
    assert len(_twip_commands()) >= 20          # over the README and the pages


@pytest.mark.parametrize("argv", [a for a in _twip_commands() if a[0] in PARSED_ONLY],
                         ids=lambda argv: " ".join(argv)[:60])
def test_the_expensive_command_lines_parse(argv):
    # The flags and choices exist and the values convert (what argparse checks); the run is the
    # job of the test named in PARSED_ONLY.
    parsed = cli.build_parser().parse_args(cli._join_negative_vectors(argv))
    assert parsed.command == argv[0] and parsed.func.__name__ == f"cmd_{argv[0]}"


def _run_in_process(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = cli.main(argv)
        except SystemExit as done:          # --version and --help
            status = done.code or 0
    return status, out.getvalue(), err.getvalue()


def test_the_cheap_command_lines_run_in_order(tmp_path, monkeypatch):
    # In order, in one folder: a later line reads what an earlier one wrote (my.toml, robust.toml,
    # drive.csv). `twip --version; twip simulate --help` etc. run in this process (cli.main).
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    ran = []
    for words in command_lines():
        if words[0] == "printf":
            assert subprocess.run(shlex.join(words[:words.index(">")]) + f" > {shlex.quote(words[-1])}",
                                  shell=True, cwd=tmp_path).returncode == 0
        elif words[0] == "twip" and words[1] not in PARSED_ONLY:
            argv, target = words[1:], None
            if ">" in argv:
                argv, target = argv[:argv.index(">")], argv[argv.index(">") + 1]
            status, stdout, stderr = _run_in_process(argv)
            assert status == 0, f"twip {shlex.join(argv)}: exit {status}: {stderr[-1000:]}"
            if target:
                (tmp_path / target).write_text(stdout)
            ran.append(argv[0])
    assert {"simulate", "design", "margins", "robots", "errata", "model"} <= set(ran), ran
    assert (tmp_path / "robust.toml").is_file() and (tmp_path / "lqr.mat").stat().st_size > 1000


def _make_targets(makefile: Path) -> set[str]:
    return set(re.findall(r"^([\w.-]+):", makefile.read_text(), re.M))


def test_make_targets_and_pip_extras_exist():
    checked = 0
    for words in command_lines():
        if words[0] == "make":
            folder = words[words.index("-C") + 1] if "-C" in words else None
            targets = [w for w in words[1:] if not w.startswith("-") and w != folder]
            # `make -C fw ...` is the firmware bundle's Makefile, written by `twip export`.
            makefile = ROOT / ("twip_codegen/firmware/templates/firmware/Makefile" if folder else "Makefile")
            assert set(targets) <= _make_targets(makefile), (words, makefile)
            checked += 1
        elif words[0] == "pip" and words[1] == "install":
            extras = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"])
            for spec in words[2:]:
                found = re.search(r"\[([\w,]+)\]", spec)
                if found:
                    assert set(found.group(1).split(",")) <= extras, spec
                    checked += 1
    assert checked >= 3


# Named in the README but not files of this repository: sources elsewhere, a hypothetical file.
NOT_HERE = {"k_sin.c": "FreeBSD msun's source, cited for its polynomials",
            "k_cos.c": "FreeBSD msun's source, cited for its polynomials",
            "dynamics.hpp": "the Caltech simulator's source", "main.launch": "the Caltech simulator's source",
            "c/math.h": "the example of a file a user's tree might hold, which never takes part"}
FILE = re.compile(r"[\w.-]+(/[\w.*-]+)*/?")
EXTENSIONS = (".py", ".c", ".h", ".toml", ".md", ".json", ".j2", ".txt", ".ld", ".csv", ".mat", ".gif",
              ".png", ".so", ".elf", ".hpp", ".launch", ".yml", ".cfg", ".sh")


def named_files() -> set[str]:
    """Code spans of the README that are file names: with a known extension, or a path whose first
    part is a folder of the repository (``derive/``, ``twip_codegen/model/csrc``)."""
    tops = {p.name for p in ROOT.iterdir()}
    names = set()
    for span in re.findall(r"`([^`\n]+)`", README):
        if not FILE.fullmatch(span) or span.startswith("."):
            continue
        if span.endswith(EXTENSIONS) or span.endswith("/") or span.split("/")[0] in tops:
            names.add(span)
    return names


def test_every_file_the_readme_names_exists_or_is_written_by_the_code():
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True).stdout.split()
    assert tracked, "not a git checkout"
    # What writes files: the package (its templates too), the benchmark, the mutation runner, the build.
    writers = [ROOT / "Makefile", ROOT / "CMakeLists.txt", ROOT / "bench" / "run.py",
               ROOT / "tests" / "mutation" / "run.py", *sorted((ROOT / "tools").glob("*.py"))]
    writers += [p for p in (ROOT / "twip_codegen").rglob("*") if p.is_file() and p.suffix in (".py", ".c", ".h", "")]
    writers = "\n".join(p.read_text(errors="replace") for p in writers if "__pycache__" not in p.parts)
    made = {w for words in command_lines() for w in words if "." in w and not w.startswith("-")}

    def in_repo(name: str) -> bool:
        name = name.rstrip("/")
        return any(t == name or fnmatch.fnmatch(t, name) or fnmatch.fnmatch(t, "*/" + name)
                   or ("/" + name + "/") in ("/" + t) for t in tracked)

    missing = []
    for name in sorted(named_files()):
        base = name.rstrip("/").split("/")[-1]
        written = re.search(rf"(?<![\w.-]){re.escape(base)}(?![\w-])", writers)
        if name in NOT_HERE or in_repo(name) or name in made or written:
            continue
        missing.append(name)
    assert not missing, f"the README names files that are neither here nor written by the code: {missing}"


# Generated blocks (tools/readme_blocks.py, `make readme`): every figure of the pages is in a
# block a command writes, or in a section listed as hand-written with the reason.
CHEAP = [name for name, block in readme_blocks.BLOCKS.items() if block.cost == "cheap"]


def test_every_generated_block_is_known_and_its_marker_names_its_commands():
    begins = re.findall(r"^<!-- gen:([\w-]+):begin", README, re.M)
    assert sorted(begins) == sorted(readme_blocks.BLOCKS), "a block in the pages that no writer knows, or one missing"
    for name, block in readme_blocks.BLOCKS.items():
        page = PAGES[block.page]                                       # in the page the writer names
        assert page.count("\n" + block.begin()) == 1 and page.count("\n" + block.end()) == 1, name
        assert page.index(block.begin()) < page.index(block.end()), name
        assert all(c.split()[0] in ("twip", "python") for c in block.commands), block.commands
    # and the other writers' blocks: make demo's (tools/readme_report.py) and make bench's
    for name in readme_report_blocks():
        assert PAGES[readme_render.readme_report.PAGES[name]].count(f"<!-- report:{name}:begin") == 1, name
    assert PAGES["docs/benchmarks.md"].count("<!-- bench:begin (bench/run.py writes this section) -->") == 1


def readme_report_blocks() -> list[str]:
    return list(readme_render.readme_report.BLOCKS)


@pytest.mark.parametrize("page", readme_blocks.PAGES)
def test_every_section_with_figures_outside_a_generated_block_is_listed_as_hand_written(page):
    found = readme_blocks.figures_by_section(PAGES[page])
    listed = readme_blocks.HAND_WRITTEN.get(page, {})
    unlisted = {h: f[:8] for h, f in found.items() if h not in listed}
    stale = set(listed) - set(found)
    assert not unlisted, f"{page}: figures no command writes, in sections not listed in HAND_WRITTEN: {unlisted}"
    assert not stale, f"{page}: HAND_WRITTEN lists sections with no figures left (or renamed): {stale}"
    assert all(len(reason) > 20 for reason in listed.values())
    assert set(readme_blocks.HAND_WRITTEN) <= set(readme_blocks.PAGES)


def test_no_user_facing_page_refers_to_the_tracker():
    # "issue 24" means nothing to a user: no issue or item numbers in the README, the docs pages and
    # the changelog (the bench tables' titles come from bench/run.py, which writes them).
    tracker = re.compile(r"\b(issues?|items?) #?\d+", re.I)
    texts = {**PAGES, "CHANGELOG.md": (ROOT / "CHANGELOG.md").read_text()}
    for page, text in texts.items():
        for pattern in readme_blocks.GENERATED[1:]:                     # bench/run.py's section
            text = pattern.sub("", text)
        assert not tracker.findall(text), (page, tracker.findall(text)[:5])


def test_the_readme_is_short_and_starts_with_the_two_commands():
    lines = PAGES["README.md"].splitlines()
    assert len(lines) <= 250, len(lines)
    first = "\n".join(lines[:60])
    assert "make demo" in first and "make test" in first


def test_the_figure_finder_finds_figures_and_skips_names_and_code():
    text = ("## A\n\nIt took 3.5 s (issue 23, eq. (13)); `--t-end 10` and twip_f32 at c3b868a.\n\n"
            "<!-- gen:x:begin (y) -->\n\n42 V\n\n<!-- gen:x:end -->\n\n```sh\ntwip simulate --t-end 20\n```\n"
            "## B\n\nNo figure here, x86-64 only.\n")
    assert readme_blocks.figures_by_section(text) == {"A": ["3.5"]}


@pytest.mark.parametrize("name", CHEAP)
def test_a_cheap_block_is_what_its_commands_print_now(name, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    page = readme_blocks.BLOCKS[name].page
    assert readme_blocks.blocks_in(PAGES[page])[name] == readme_blocks.render(name), (
        f"{page}'s block {name} is stale: run `python tools/readme_blocks.py --only {name}`")


def _up(xr):
    return {"outcome": "up", "fall_time": None, "final": {"Xr": xr, "theta_p": 0.0}}


def test_result_sentences_follow_the_numbers():
    # Swap the numbers and the sentence names the other controller: nothing is typed.
    fell = {"outcome": "fell", "fall_time": 1.2, "final": {"Xr": None, "theta_p": None}}
    one = readme_render.render_offsets({"a": _up(1e-3), "b": _up(-1e-6), "c": fell})
    two = readme_render.render_offsets({"a": _up(1e-6), "b": _up(-1e-3), "c": fell})
    assert "Smallest position offset left: `b`" in one and "Smallest position offset left: `a`" in two
    assert "`c` falls." in one

    def row(up, settled, median):
        return {"stay_up": up, "settle_within": settled, "angle_settling_time_median": median,
                "angle_settling_time_p90": median}
    study = {"study": {"samples": 10, "settle_within": 10.0},
             "summary": {"p": row(1.0, 1.0, 2.0), "q": row(1.0, 1.0, 1.0), "r": row(0.5, 0.1, 3.0)}}
    text = readme_render.render_study(study, None)
    assert "2 of 3 rows keep all 10 robots up (p, q)" in text and "q has the shortest median" in text
    study["summary"]["p"]["angle_settling_time_median"] = 0.5
    assert "p has the shortest median" in readme_render.render_study(study, None)

    def tracking(speed, yaw):
        return {"outcome": "up", "peak_lean": 0.1,
                "tracking": {"speed_error_max": speed, "speed_error_max_relative": speed,
                             "yaw_rate_error_max": yaw, "yaw_rate_error_max_relative": yaw}}
    runs = {readme_render.TRACKING[0]: tracking(1e-3, 1e-9), readme_render.TRACKING[1]: tracking(1e-2, 1e-2)}
    best = "closest tracking (largest relative error of the two): designed surface"
    assert best in readme_render.render_tracking(runs)


def test_the_pages_are_left_as_they_were_when_a_block_cannot_be_made(tmp_path, monkeypatch):
    block = readme_blocks.BLOCKS["design"]
    page = tmp_path / block.page
    page.parent.mkdir(parents=True)
    page.write_text(f"# x\n\n{block.begin()}\n\nold\n\n{block.end()}\n")
    before = page.read_bytes()

    def fail(block, tmp):
        raise RuntimeError("twip design: exit 2: refused")
    monkeypatch.setattr(block, "render", fail)
    assert readme_blocks.main(["--root", str(tmp_path), "--only", "design"]) == 2
    assert page.read_bytes() == before and sorted(p.name for p in page.parent.iterdir()) == [page.name]
    assert readme_blocks.main(["--root", str(tmp_path), "--only", "offsets"]) == 2     # no markers: nothing written
    assert page.read_bytes() == before


def test_the_recommendation_follows_the_design():
    # The README's recommendation is computed: swap which laws hold the box and the sentence follows.
    def law(certified, box):
        return {"certified": certified, "box": {"certified": box, "nominal_period": 0.99 if box else 1.4}}
    d = {"robot": "r", "sensors": {"period": 0.004}, "laws": {"smc": law(True, True), "lqr": law(True, False)}}
    text = readme_front.render_recommend(d)
    assert "smc also holds" in text and "lqr does not" in text and "So `smc` is the default" in text
    assert "`smc-robust`" in text and "this loop (4 ms" in text and "hold the box too" not in text
    d["laws"] = {"smc": law(True, False), "lqr": law(True, True)}
    text = readme_front.render_recommend(d)
    assert "lqr also holds" in text and "smc does not" in text and "So `smc`" not in text
