"""README.md is the front door: short, its commands and code run, its links resolve.

The tutorials' code lives in examples/ (tests/test_examples.py runs it); the README keeps the
top-level import and one run of Algorithm 1, which run here as written.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
MAX_LINES = 150


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.DOTALL)


def test_readme_is_short() -> None:
    lines = README.read_text().splitlines()
    assert len(lines) <= MAX_LINES, f"README.md has {len(lines)} lines, at most {MAX_LINES}"


def test_readme_starts_with_the_two_make_commands() -> None:
    text = README.read_text()
    first_block = text.split("```sh\n", 1)[1].split("```", 1)[0]
    assert first_block.splitlines()[0].startswith("make demo")
    assert first_block.splitlines()[1].startswith("make test")


def test_readme_links_and_pictures_exist() -> None:
    """Every relative link or picture in README.md points at a file in the repository."""
    targets = re.findall(r"\]\(([^)#\s]+)\)", README.read_text())
    local = [t for t in targets if "://" not in t]
    assert any(t.endswith(".png") for t in local), "README.md shows no picture"
    missing = [t for t in local if not (README.parent / t).exists()]
    assert not missing, missing


def test_readme_points_at_every_example() -> None:
    examples = sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "examples").glob("*.py"))
    linked = set(re.findall(r"\]\((examples/[^)]+\.py)\)", README.read_text()))
    assert examples and set(examples) == linked, set(examples) ^ linked


def _cells(row: str) -> list[str]:
    return [c.strip() for c in row.strip().strip("|").split("|")]


def test_readme_headline_is_one_table_between_its_markers() -> None:
    """The paper's headline: one row per figure, one column per settings profile, each headed
    by a link to the run that measured it, every cell filled (a profile's column is added
    when its run exists, never as a placeholder)."""
    text = README.read_text()
    assert text.count("<!-- headline -->") == 1 and text.count("<!-- /headline -->") == 1
    table = text.split("<!-- headline -->", 1)[1].split("<!-- /headline -->", 1)[0]
    rows = [line for line in table.strip().splitlines() if line.startswith("|")]
    assert len(rows) >= 3 and rows[1].replace("|", "").strip("-: ") == ""
    assert "explore - naive-bias" in table
    header, body = _cells(rows[0]), [_cells(r) for r in rows[2:]]
    profiles = header[1:]
    assert profiles and all(re.fullmatch(r"\[[\w-]+\]\([^)]+\)", h) for h in profiles), header
    assert "[paper](docs/paper/README.md)" in profiles
    assert all(len(r) == len(header) for r in body), "every row needs a cell per profile"
    placeholder = re.compile(r"^(|-|\?|n/a|tbd|todo|\.\.\.|…)$|tbd|todo|pending", re.IGNORECASE)
    assert not [c for r in body for c in r if placeholder.search(c)], body


def test_readme_top_level_api_imports() -> None:
    """The README's ``from uagrasp import ...`` line works, lazily (no subpackage on import)."""
    line = next(b for b in _python_blocks() if b.startswith("from uagrasp import Robot"))
    code = ("import sys, uagrasp; assert 'uagrasp.robot' not in sys.modules; "
            "assert 'pinocchio' not in sys.modules\n" + line +
            "print(Robot, GPISP, TrajectoryProblem, GaussNewton, grasp_problem, run_episode)")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_readme_quick_start_runs_algorithm_1() -> None:
    """The import line and the run below it, executed as written: three grasps whose metrics
    are those the README names."""
    blocks = [b for b in _python_blocks() if "from uagrasp" in b]
    assert len(blocks) == 2, "README.md should hold the import line and one run"
    namespace: dict[str, object] = {}
    for block in blocks:
        exec(compile(block, "README.md", "exec"), namespace)
    episode = namespace["episode"]
    records = episode.records  # type: ignore[attr-defined]
    assert [r.grasp for r in records] == [1, 2, 3]
    assert all(np.isfinite(r.eps) and r.omega > 0 for r in records)
