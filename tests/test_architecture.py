"""The house rules over the whole package, read from the source (nothing is imported):
rooms of a readable size (no module over 600 lines, no function over 80) and dependencies that
point one way (robot and gpisp know nothing of each other or of the rest; taskspace reads robot,
never gpisp or experiments; experiments composes all).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# repository folder -> import name (setup.py maps the folders into uagrasp.*)
FOLDERS = {"uagrasp": "uagrasp", "robot": "uagrasp.robot", "gpisp": "uagrasp.gpisp",
           "taskspace": "uagrasp.taskspace", "experiments": "uagrasp.experiments"}
SUBPACKAGES = ("robot", "gpisp", "taskspace", "experiments")
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80

# Modules allowed over the limit for now, each with who splits it. An entry whose module is back
# under the limit fails the test (delete the entry); an entry whose file is gone is unused.
OVERSIZE: dict[str, str] = {}
# Forbidden imports: (importing subpackage, imported subpackage).
FORBIDDEN = {("robot", "gpisp"), ("robot", "taskspace"), ("robot", "experiments"),
             ("gpisp", "robot"), ("gpisp", "taskspace"), ("gpisp", "experiments"),
             ("taskspace", "gpisp"), ("taskspace", "experiments")}


def _sources() -> dict[str, Path]:
    """Dotted module name -> source file, for every module of the package."""
    found = {}
    for folder, package in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = list(path.relative_to(ROOT / folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join([package, *parts])] = path
    return found


SOURCES = _sources()


def _rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def test_the_scan_sees_the_package() -> None:
    assert {"uagrasp.robot.model", "uagrasp.gpisp.model", "uagrasp.taskspace.problem",
            "uagrasp.experiments.loop"} <= set(SOURCES)


def test_no_module_over_600_lines() -> None:
    sizes = {_rel(p): len(p.read_text().splitlines()) for p in SOURCES.values()}
    over = {f: n for f, n in sizes.items() if n > MAX_MODULE_LINES and f not in OVERSIZE}
    assert not over, f"modules over {MAX_MODULE_LINES} lines (split them by concept): {over}"
    stale = [f for f in OVERSIZE if f in sizes and sizes[f] <= MAX_MODULE_LINES]
    assert not stale, f"back under {MAX_MODULE_LINES} lines, remove from OVERSIZE: {stale}"


def test_no_function_over_80_lines() -> None:
    """Counted from the ``def`` line to the last line of the body, docstring included."""
    long = []
    for path in SOURCES.values():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = (node.end_lineno or node.lineno) - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long.append(f"{_rel(path)}:{node.lineno} {node.name} ({n} lines)")
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines: {long}"


def _imports(module: str, path: Path) -> set[str]:
    """The uagrasp modules ``module`` imports anywhere in its file (lazy imports count)."""
    names = set()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            names.add(base)
            # ``from uagrasp import kernels``: the name may be a module itself
            names.update(f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in SOURCES)
    return {n for n in names if n == "uagrasp" or n.startswith("uagrasp.")}


def _subpackage(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in SUBPACKAGES else None


@pytest.mark.parametrize("importer", ["robot", "gpisp", "taskspace"])
def test_dependencies_point_one_way(importer: str) -> None:
    """Through the shared root modules too (uagrasp.errors, types, ...): a root module that a
    subpackage reads must not carry it into a subpackage it may not know."""
    graph = {m: _imports(m, p) for m, p in SOURCES.items()}
    bad = []
    for module in (m for m in SOURCES if _subpackage(m) == importer):
        seen, todo = set(), [module]
        while todo:  # follow the root modules (not subpackages: each is checked on its own)
            current = todo.pop()
            for target in graph.get(current, ()):
                if target in seen:
                    continue
                seen.add(target)
                sub = _subpackage(target)
                if (importer, sub) in FORBIDDEN:
                    bad.append(f"{module} -> {target} (via {current})")
                elif sub is None and target != "uagrasp":
                    todo.append(target)
    assert not bad, bad
