"""Sphinx configuration of the uagrasp documentation site (``make docs``)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).parent / "_ext"))  # the extensions of docs/_ext

import uagrasp  # noqa: E402

project = "uagrasp"
author = "uagrasp developers"
copyright = "2026, uagrasp developers"
release = version = uagrasp.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
    "myst_parser",
    "sphinx_gallery.gen_gallery",
    "plaintext_docstrings",
    "mathml",
    "summary_titles",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]
# Prose keeps what was typed: "--quick" stays two hyphens that paste into a shell (smartquotes
# would make it an en dash), and quotes stay straight.
smartquotes = False
# Math: MathML written at build time (docs/_ext/mathml.py): no script, nothing from the network.
html_math_renderer = "mathml"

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
# viewcode: the source pages of the modules as documented. Following a re-exported name (loop's
# Planner, defined in planner) into its defining module linked that module's every name back
# under the re-exporter's (loop.cut_at, ...: anchors that do not exist), and a namedtuple's
# fields into pages never written (builtins.html).
viewcode_follow_imported_members = False

html_theme = "furo"
html_title = f"uagrasp {release}"


# The gallery: every script of examples/ runs in its quick mode at build time (about 30 s), and
# its page shows the code, what it printed and the pictures it wrote (docs/_ext/gallery_outputs).
# Generated into docs/gallery/ (not in git). An example that fails fails the build.
# The sweep example's local Dask cluster logs every worker's start and stop at INFO.
os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "warning")
sphinx_gallery_conf = {
    "examples_dirs": str(ROOT / "examples"),
    "gallery_dirs": "gallery",
    "filename_pattern": r"/[a-z_]+\.py$",
    "ignore_pattern": r"__init__\.py",
    "reset_argv": "gallery_outputs.reset_argv",
    "image_scrapers": ("gallery_outputs.png_scraper",),
    "reset_modules": (),
    "within_subsection_order": "FileNameSortKey",
    "abort_on_example_error": True,
    "only_warn_on_example_error": False,
    "download_all_examples": False,
    "show_memory": False,
    "show_signature": False,
    "capture_repr": (),
    "min_reported_time": 3600,  # no "Total running time" lines: they change every build
    "backreferences_dir": None,
    "doc_module": (),
    "inspect_global_variables": False,
    "remove_config_comments": True,
    "write_computation_times": False,
}
