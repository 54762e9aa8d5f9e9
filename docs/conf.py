"""Sphinx configuration of the twip-codegen documentation (``make docs``: ``docs/_site/index.html``).

The pages are Markdown (MyST); the API reference is autodoc/autosummary of the public names of
``twip_codegen`` with numpydoc docstrings; the example gallery (sphinx-gallery) runs the scripts of
``examples/`` when the site is built, so its figures and printed tables are the current code's.
``tests/test_docs.py`` builds the site with warnings as errors.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("MPLBACKEND", "Agg")

import tempfile  # noqa: E402

from gallery_scraper import figure_scraper  # noqa: E402

import twip_codegen  # noqa: E402

project = "twip-codegen"
author = "the twip-codegen authors"
copyright = "the twip-codegen authors (MIT licence)"
release = version = twip_codegen.__version__

extensions = [
    "myst_parser",
    "numpydoc",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx_gallery.gen_gallery",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_site", "_build", "Thumbs.db", ".DS_Store", "auto_examples/*.ipynb",
                    "auto_examples/*.py", "auto_examples/*.zip", "auto_examples/*.json"]
myst_heading_anchors = 3
# Markdown pages quote file names of the repository (`generated/MODEL.md`) as code, not as links;
# the few links between pages are relative .md links, which MyST resolves.
suppress_warnings = ["myst.header", "config.cache"]

autosummary_generate = True
autodoc_default_options = {"members": True, "inherited-members": False}
autodoc_typehints = "none"           # the numpydoc sections state the types, shapes and units
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_validation_checks: set[str] = set()

# Executed when the site is built (TWIP_DOCS_FAST=1, which the test sets, runs them with shorter
# runs); export_firmware.py needs the ARM toolchain and QEMU, so it is shown, not run.
sphinx_gallery_conf = {
    "examples_dirs": str(ROOT / "examples"),
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/(simulate_and_plot|compare_controllers|python_control_interop)\.py$",
    "image_scrapers": (figure_scraper,),
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "plot_gallery": "True",
    "show_memory": False,
    "write_computation_times": False,    # no timing page written into docs/ at each build
    "abort_on_example_error": True,
    "reset_modules": (),
    # python examples/NAME.py OUT: the scripts' files go to a temporary folder, not into examples/
    "reset_argv": lambda gallery_conf, script_vars: [tempfile.mkdtemp(prefix="twip-gallery-")],
}

html_theme = "furo"
html_title = f"twip-codegen {release}"
html_static_path: list[str] = []
