"""Sphinx extension: math rendered as MathML when the site is built, with no script and nothing
loaded from the network (``html_math_renderer = "mathml"`` in conf.py).

The LaTeX of ``$...$``, ``$$...$$`` (myst's dollarmath) and the ``:math:`` role is converted by
docutils' own translator (docutils.utils.math.latex2mathml, pinned with docutils in the docs
extra); browsers draw MathML themselves (MathML Core). A formula the translator cannot read is a
build warning naming it, and ``make docs`` fails on warnings.
"""

from __future__ import annotations

import html
from typing import Any

from docutils import nodes
from docutils.utils.math import MathError, latex2mathml
from sphinx.util import logging

logger = logging.getLogger(__name__)


def to_mathml(latex: str, block: bool, node: nodes.Node | None = None) -> str:
    """The MathML of ``latex`` (``block``: a displayed formula); on a formula the translator
    cannot read, a warning and the LaTeX as code."""
    try:
        return str(latex2mathml.tex2mathml(latex, as_block=block))
    except MathError as exc:
        logger.warning("math %r cannot be rendered as MathML: %s", latex, exc, location=node)
        return f"<code>{html.escape(latex)}</code>"


def _visit_inline(self: Any, node: nodes.math) -> None:
    self.body.append(to_mathml(node.astext(), False, node))
    raise nodes.SkipNode


def _visit_block(self: Any, node: nodes.math_block) -> None:
    self.body.append(self.starttag(node, "div", CLASS="math-wrapper docutils container"))
    if node.get("number"):
        self.body.append(f'<span class="eqno">({node["number"]})</span>')
    self.body.append(to_mathml(node.astext(), True, node))
    self.body.append("</div>\n")
    raise nodes.SkipNode


def setup(app: Any) -> dict[str, Any]:  # the Sphinx extension entry point
    app.add_html_math_renderer("mathml", (_visit_inline, None), (_visit_block, None))
    return {"parallel_read_safe": True, "parallel_write_safe": True}
