"""Sphinx configuration of the lieflow documentation site.

Build with ``make docs`` (or ``sphinx-build -W --keep-going -b html docs docs/_build/html``).
The front page includes the README; the gallery scripts in ``gallery/`` run at build time.
"""

import os
import re
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
# the checkout's sources win over an installed lieflow, so the pages describe this tree
if (ROOT / "src" / "lieflow").is_dir():
    sys.path.insert(0, str(ROOT / "src"))
os.environ.setdefault("MPLBACKEND", "Agg")

import lieflow  # noqa: E402

project = "lieflow"
author = "the lieflow developers"
copyright = "the lieflow developers"
release = version = lieflow.__version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
highlight_language = "text"   # unlabelled blocks are formulas, not Python
exclude_patterns = ["_build", "gallery/GALLERY_HEADER.rst", "**.ipynb_checkpoints"]

# --- MyST (the README, the errata, references and design pages) ----------------------
myst_heading_anchors = 3
myst_enable_extensions = ["colon_fence"]

# --- API reference ------------------------------------------------------------------
autodoc_member_order = "bysource"
autodoc_typehints = "none"          # the numpydoc sections state the types
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

# --- gallery ------------------------------------------------------------------------
sphinx_gallery_conf = {
    "examples_dirs": "gallery",
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "download_all_examples": False,
    "remove_config_comments": True,
    "matplotlib_animations": False,
    "image_scrapers": ("matplotlib",),
    "within_subsection_order": "FileNameSortKey",
    "write_computation_times": False,
}

# --- HTML ---------------------------------------------------------------------------
html_theme = "furo"
html_title = f"lieflow {release}"
html_static_path = []


# The README and ARCHITECTURE.md live at the repository root and link to each other and
# to docs/ by their paths in the repository. On the site those pages are docs/index.md
# (which includes the README) and docs/architecture.md: rewrite the links as the text is
# read, so that one set of files reads right both on a code host and here.
_LINKS = [
    (re.compile(r"\]\((?:\.\./)?ARCHITECTURE\.md\)"), "](architecture.md)"),
    (re.compile(r"\]\(docs/([\w-]+\.md)\)"), r"](\1)"),
    (re.compile(r"\]\(docs/([\w.-]+\.png)\)"), r"](\1)"),
]


def _rewrite_links(text: str) -> str:
    for pattern, replacement in _LINKS:
        text = pattern.sub(replacement, text)
    return text


def _on_source_read(app, docname, source):
    source[0] = _rewrite_links(source[0])


def _on_include_read(app, relative_path, parent_docname, content):
    content[0] = _rewrite_links(content[0])


def setup(app):
    app.connect("source-read", _on_source_read)
    app.connect("include-read", _on_include_read)
