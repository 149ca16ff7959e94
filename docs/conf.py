"""Sphinx configuration of the uagrasp documentation site (``make docs``)."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).parent / "_ext"))  # plaintext_docstrings

import uagrasp  # noqa: E402

project = "uagrasp"
author = "uagrasp developers"
copyright = "2026, uagrasp developers"
release = version = uagrasp.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "myst_parser",
    "plaintext_docstrings",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]

# myst: the design notes in docs/*.md are plain Markdown (GitHub's dialect)
myst_enable_extensions = ["dollarmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

# autodoc: members from each module's __all__ (or its own public names), in source order
autodoc_default_options = {"members": True, "undoc-members": True, "member-order": "bysource",
                           "show-inheritance": True}
autodoc_typehints = "description"
autodoc_typehints_format = "short"
autodoc_class_signature = "separated"
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_ivar = True
napoleon_attr_annotations = True

# A short name used by several classes (``seconds``, ``nv``) in a docstring resolves to one of
# them; Sphinx's warning that it had a choice is the only one silenced.
suppress_warnings = ["ref.python"]

html_theme = "furo"
html_title = f"uagrasp {release}"

