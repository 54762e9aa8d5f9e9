"""The documentation site builds with warnings as errors (``make docs``): the Markdown pages, the
API reference of ``twip_codegen``'s public names (numpydoc docstrings) and the example gallery,
whose scripts run during the build (sphinx-gallery), so a page that links nowhere, a docstring
Sphinx cannot read or an example that fails breaks the test."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"


def test_the_site_builds_without_warnings_and_runs_the_gallery(tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT)}
    out = tmp_path / "site"
    done = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-b", "html", "-q",
                           "-d", str(tmp_path / "doctrees"), str(DOCS), str(out)],
                          cwd=ROOT, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-3000:]
    # every page of docs/ is in the site (the index's glob takes pages other people add)
    for page in DOCS.glob("*.md"):
        assert (out / f"{page.stem}.html").is_file(), page.name
    # the API reference documents the public names, and the gallery ran: its figures are images
    api = (out / "api.html").read_text()
    assert "twip_codegen.simulate" in api and "twip_codegen.SlidingMode" in api
    gallery = out / "auto_examples"
    for name in ("simulate_and_plot", "compare_controllers", "python_control_interop"):
        html = (gallery / f"{name}.html").read_text()
        assert re.search(rf'src="[^"]*sphx_glr_{name}_00\d\.png"', html), name
    assert (gallery / "export_firmware.html").is_file()
    # the generated stubs stay out of the source folder
    assert not (ROOT / "examples" / "example-output").exists()


def test_every_page_of_docs_is_in_the_toctree():
    index = (DOCS / "index.md").read_text()
    assert ":glob:" in index and "\n*\n" in index        # pages added later appear without an edit here


def test_the_command_line_page_lists_every_law_the_cli_takes():
    from twip_codegen.cli.parser import controller_help
    from twip_codegen.control import registered
    page = (DOCS / "cli.md").read_text()
    table = re.findall(r"^\| `([a-z-]+)` \| ", page, flags=re.M)
    assert sorted(table) == sorted(registered()), table
    assert all(name in controller_help() for name in registered())
