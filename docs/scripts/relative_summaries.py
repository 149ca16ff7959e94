"""Rewrite the committed experiment summaries' title and directory lines as the report now
writes them (experiments.report: summary_title, DIRECTORY_LINE), without touching a number.

The summaries under docs/ were written by ``uagrasp report`` in the folder each run was made in,
which their third line named absolutely (``/work/runs/oracle0``), and their results.csv is not
committed, so they cannot be regenerated here. This script changes only those two lines of each
summary.md the report wrote, and checks that everything else is unchanged. Run from anywhere:

    python docs/scripts/relative_summaries.py          # rewrites, naming each file changed
    python docs/scripts/relative_summaries.py --check  # exit 1 if a summary still needs it
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

from uagrasp.experiments.report import DIRECTORY_LINE, summary_title

DOCS = Path(__file__).resolve().parents[1]
TITLE = re.compile(r"^# (Uncertainty aware grasping: experiment summary|Experiment summary)\b")
DIRECTORY = re.compile(r"^- Directory: `[^`]*`.*$")


def rewritten(path: Path) -> str | None:
    """The summary's text with its two lines as the report writes them now (None: not a
    summary of experiments.report)."""
    lines = path.read_text(encoding="utf-8").split("\n")
    if len(lines) < 3 or not TITLE.match(lines[0]) or not DIRECTORY.match(lines[2]):
        return None
    new = [summary_title(path.parent), *lines[1:2], DIRECTORY_LINE, *lines[3:]]
    assert new[3:] == lines[3:] and new[1] == lines[1]  # nothing but the two lines changes
    return "\n".join(new)


def main(argv: list[str]) -> int:
    stale = []
    for path in sorted(DOCS.rglob("summary.md")):
        text = rewritten(path)
        if text is None or text == path.read_text(encoding="utf-8"):
            continue
        stale.append(path)
        if "--check" not in argv:
            path.write_text(text, encoding="utf-8")
            print(f"rewrote {path.relative_to(DOCS.parent)}")
    if "--check" in argv and stale:
        print(f"{len(stale)} summaries name an absolute folder: "
              f"python {Path(__file__).relative_to(DOCS.parent)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
