"""Sphinx extension: each committed experiment summary gets its own title on the site.

``uagrasp report`` names an experiment by its folder's name, and the runs committed under
docs/paper/ and docs/robots/ share folder names (``best/final-code`` beside ``final-code``), so
their pages would share one title in the sidebar and the search. When Sphinx reads a page
``NAME/summary`` (a summary.md the report wrote), its first heading becomes
``Experiment summary: NAME``, NAME its folder relative to docs/; the file is not changed.
"""

from __future__ import annotations

import re
from typing import Any

REPORT_TITLE = re.compile(r"\A# (Uncertainty aware grasping: experiment summary|"
                          r"Experiment summary|Does the grasp hold\? The exploit experiment)"
                          r"[^\n]*")
"""The first line of a summary written by experiments.report, old and new form, or by
experiments.grasp_report (the grasp design)."""


def page_title(docname: str) -> str:
    """The site's title of the summary page ``docname`` (e.g. ``paper/best/final-code``)."""
    return f"Experiment summary: {docname.rsplit('/', 1)[0]}"


def retitle(docname: str, text: str) -> str:
    """``text`` with its report title replaced by :func:`page_title` (other pages as they are)."""
    if not docname.endswith("/summary"):
        return text
    return REPORT_TITLE.sub(lambda _: f"# {page_title(docname)}", text, count=1)


def _source_read(app: Any, docname: str, source: list[str]) -> None:
    source[0] = retitle(docname, source[0])


def setup(app: Any) -> dict[str, Any]:  # the Sphinx extension entry point
    app.connect("source-read", _source_read)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
