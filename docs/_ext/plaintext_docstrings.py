"""Sphinx extension: render the house's plain-text docstrings as they read in the source.

The docstrings are written for a reader of the source (docs/style.md): ``|x|`` is a norm,
an indented block after a blank line is a formula or a pseudo-code listing, a hanging indent
continues the line above, and a list may follow its paragraph without a blank line. reST
reads each of these as markup (a substitution, a block quote, a definition list, a paragraph)
and warns. :func:`normalise` rewrites a docstring's lines so that reST reads them as written;
Google-style sections (``Args:``, ``Returns:``, ...) are left to napoleon untouched.
"""

from __future__ import annotations

import re

_LITERAL = re.compile(r"(``.*?``|`[^`]*`_?)")
_SECTION = re.compile(
    r"^\s*(Args|Arguments|Parameters|Returns|Return|Yields|Raises|Attributes|Example|Examples|"
    r"Note|Notes|Warning|Warnings|See Also|References|Keyword Args|Other Parameters):\s*$")
_GLOB = re.compile(r"(?<=[/\s(])\*(?=\.)")
_ITEM = re.compile(r"^\s*([-*+]|\d+\.)\s")


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip())


def _escape(text: str) -> str:
    text = text.replace("|", r"\|")  # |x| is a norm, not a substitution reference
    return _GLOB.sub(r"\\*", text)  # runs/*.json is a file pattern, not emphasis


def _escape_bars(line: str) -> str:
    """The line with prose characters that reST reads as markup escaped, outside literals."""
    parts = _LITERAL.split(line)
    return "".join(p if p.startswith("`") else _escape(p) for p in parts)


def normalise(lines: list[str]) -> list[str]:
    """The docstring's lines, rewritten so that reST renders them as the source reads."""
    out: list[str] = []
    section: int | None = None  # the indent of an open Google-style section header
    item: int | None = None  # the text indent of an open list item
    literal: int | None = None  # the indent of an open verbatim block
    for raw in lines:
        if not raw.strip():
            out.append(raw)
            continue
        ind = _indent(raw)
        if literal is not None and ind >= literal:
            out.append(raw)
            continue
        literal = None
        line = _escape_bars(raw)
        prev = out[-1] if out else ""
        last = next((x for x in reversed(out) if x.strip()), None)
        if section is not None and ind <= section:
            section = None
            if prev.strip():
                out.append("")  # a section ends at the first line back at its header's indent
                prev = ""
        if section is not None:
            out.append(line)
            continue
        if last is not None and last.rstrip().endswith("::") and ind > _indent(last):
            literal = ind  # an explicit literal block
            out.append(raw)
            continue
        if _SECTION.match(line):
            section, item = ind, None
            if prev.strip():
                out.append("")
            out.append(line)
            continue
        match = _ITEM.match(line)
        if match and (item is None or ind <= item):
            if prev.strip() and (item is None or ind < item - 2) and not _ITEM.match(prev):
                out.append("")  # a list right after its paragraph
            item = ind + len(match.group(0).strip()) + 1
            out.append(line)
            continue
        if item is not None and ind >= item:
            out.append(line)  # a list item's continuation
            continue
        if item is not None:
            item = None
            if prev.strip():
                out.append("")  # the list ends
                prev = ""
        if prev.strip():
            base = _indent(prev)
            if ind > base:
                line = " " * base + line.lstrip()  # a hanging indent continues the line above
            elif ind < base:
                out.append("")  # back from an indented block
        elif last is not None and ind > _indent(last) and not last.lstrip().startswith(".."):
            # an indented block after a blank line: a formula or a listing, kept verbatim
            out.extend(["::", ""])
            literal = ind
            out.append(raw)
            continue
        out.append(line)
    return out


def _process(app, what, name, obj, options, lines: list[str]) -> None:
    lines[:] = normalise(lines)


def setup(app):  # the Sphinx extension entry point
    # before napoleon (priority 500), which reads the Google-style sections this keeps intact
    app.connect("autodoc-process-docstring", _process, priority=400)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
