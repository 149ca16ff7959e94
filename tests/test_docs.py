"""The documentation site: every public module is in the API reference, every public name is
documented, the house's plain-text docstrings render as they read, every picture is drawn by the
code, and the gallery shows every example.

The inventory checks read the built site (``make docs`` writes build/docs/objects.inv); without
a build they are skipped, except under CI=true, where .ci/run builds the site first and a
missing build is a failure.
"""

from __future__ import annotations

import fnmatch
import importlib
import os
import re
import sys
import zlib
from html.parser import HTMLParser
from pathlib import Path
from types import ModuleType
from typing import Any
from urllib.parse import unquote, urlsplit

import pytest

ROOT = Path(__file__).resolve().parents[1]
API = ROOT / "docs" / "api"
INVENTORY = ROOT / "build" / "docs" / "objects.inv"
# repository folder -> import name (setup.py maps the folders into uagrasp.*)
FOLDERS = {"uagrasp": "uagrasp", "robot": "uagrasp.robot", "gpisp": "uagrasp.gpisp",
           "taskspace": "uagrasp.taskspace", "experiments": "uagrasp.experiments"}

sys.path.insert(0, str(ROOT / "docs" / "_ext"))
from plaintext_docstrings import normalise


def public_modules() -> list[str]:
    """Every module of the package whose dotted name has no part starting with '_'."""
    names = []
    for folder, package in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = list(path.relative_to(ROOT / folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            if any(p.startswith("_") for p in parts):
                continue
            names.append(".".join([package, *parts]))
    return names


def packages_with_all() -> list[ModuleType]:
    """The package and every subpackage that declares ``__all__``: its public names."""
    found = []
    for name in public_modules():
        module = importlib.import_module(name)
        if hasattr(module, "__path__") and hasattr(module, "__all__"):
            found.append(module)
    return found


def documented_modules() -> set[str]:
    text = "\n".join(p.read_text() for p in API.glob("*.rst"))
    return set(re.findall(r"^\.\. automodule:: (\S+)$", text, flags=re.MULTILINE))


def read_inventory(path: Path) -> set[str]:
    """The object names of a Sphinx objects.inv (four header lines, then zlib'd lines)."""
    header_end = 0
    data = path.read_bytes()
    for _ in range(4):
        header_end = data.index(b"\n", header_end) + 1
    body = zlib.decompress(data[header_end:]).decode()
    return {line.split(" ", 1)[0] for line in body.splitlines() if line.strip()}


def _documented_as(package: ModuleType, name: str, inventory: set[str]) -> bool:
    obj: Any = getattr(package, name)
    if isinstance(obj, (type, type(public_modules))) or callable(obj):
        return f"{obj.__module__}.{obj.__qualname__}" in inventory
    # a constant: documented in the module of the package that defines it
    prefix = package.__name__ + "."
    return any(entry.startswith(prefix) and entry.endswith("." + name) for entry in inventory) \
        or f"{package.__name__}.{name}" in inventory


def test_every_public_module_is_in_the_api_reference() -> None:
    missing = sorted(set(public_modules()) - documented_modules())
    assert not missing, f"add these to docs/api/*.rst: {missing}"
    assert not documented_modules() - set(public_modules()), "docs/api names a missing module"


@pytest.fixture(scope="module")
def inventory() -> set[str]:
    if not INVENTORY.is_file():
        if os.environ.get("CI") == "true":
            pytest.fail(f"{INVENTORY} missing: .ci/run builds the site (make docs) first")
        pytest.skip("the site is not built (make docs)")
    return read_inventory(INVENTORY)


def test_every_public_name_is_documented(inventory: set[str]) -> None:
    """Each name of ``__all__`` of the package and its subpackages is an object of the built
    reference, where it is defined."""
    assert len(packages_with_all()) >= 5
    missing = [f"{p.__name__}.{n}" for p in packages_with_all() for n in p.__all__
               if not _documented_as(p, n, inventory)]
    assert not missing, missing


def test_the_main_api_is_in_the_reference(inventory: set[str]) -> None:
    for name in ("uagrasp.taskspace.solver.GaussNewton",
                 "uagrasp.taskspace.problem.TrajectoryProblem",
                 "uagrasp.gpisp.model.GPISP", "uagrasp.robot.model.Robot",
                 "uagrasp.experiments.loop.run_episode"):
        assert name in inventory, name


# --- the pictures: every one is drawn by the code, none placed by hand ------------------------
# Where a committed picture comes from (fnmatch patterns: * spans folders). The gallery's
# pictures (docs/gallery/, not in git) are drawn by examples/ at build time.
PRODUCERS = {
    "docs/*/fig4*.png": "experiments/report.py",  # make_report / `uagrasp report` of a run
    "docs/grasping/*/figures/fig5.png": "experiments/grasp_report.py",  # a grasp design's
    "docs/paper/diagnosis/*.png": "docs/paper/scripts/diagnosis_pictures.py",
    "docs/robots/still_*.png": "docs/scripts/robot_stills.py",
}


def _pictures() -> list[Path]:
    """Every local picture README.md and the site's pages show (not the generated gallery)."""
    pages = [ROOT / "README.md", *(p for p in (ROOT / "docs").rglob("*.md")
                                   if "gallery" not in p.relative_to(ROOT / "docs").parts)]
    found = []
    for page in pages:
        for target in re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", page.read_text()):
            if "://" not in target:
                found.append((page.parent / target).resolve())
    return found


def test_every_picture_is_drawn_by_the_code() -> None:
    pictures = _pictures()
    assert len(pictures) >= 5
    missing = [p for p in pictures if not p.is_file()]
    assert not missing, missing
    for producer in PRODUCERS.values():
        assert (ROOT / producer).is_file(), producer
    orphans = [p.relative_to(ROOT).as_posix() for p in pictures
               if not any(fnmatch.fnmatchcase(p.relative_to(ROOT).as_posix(), g)
                          for g in PRODUCERS)]
    assert not orphans, f"pictures with no producer in PRODUCERS: {orphans}"


def test_the_stills_script_draws_the_stills_it_is_named_for() -> None:
    script = (ROOT / "docs/scripts/robot_stills.py").read_text()
    robots = re.search(r"ROBOTS = \(([^)]*)\)", script)
    assert robots is not None
    names = {n.strip().strip('"') for n in robots.group(1).split(",") if n.strip()}
    shown = {p.stem.removeprefix("still_") for p in _pictures() if p.name.startswith("still_")}
    assert shown and shown <= names, shown - names


def test_the_gallery_shows_every_example_with_its_pictures(inventory: set[str]) -> None:
    """The built site has a page per script of examples/, run at build time; the recording
    example's page shows the two pictures it wrote, the sweep's its Fig. 4."""
    site = INVENTORY.parent / "gallery"
    for example in sorted((ROOT / "examples").glob("*.py")):
        assert (site / f"{example.stem}.html").is_file(), example.name
    for name, n_images in (("recording", 2), ("dask_sweep", 1)):
        page = (site / f"{name}.html").read_text()
        images = re.findall(r'<img [^>]*src="../_images/(sphx_glr_[^"]+)"', page)
        assert len(set(images)) >= n_images, (name, images)
        assert all((INVENTORY.parent / "_images" / i).is_file() for i in images)


# --- the docstring normaliser (docs/_ext/plaintext_docstrings.py) -----------------------------
def test_an_indented_listing_after_a_blank_line_stays_verbatim() -> None:
    lines = ["Algorithm 1:", "", "    loop:  Q = plan(GP)", "           GP = update(c)", "",
             "Then."]
    out = normalise(lines)
    assert out[:3] == ["Algorithm 1:", "", "::"]
    assert "           GP = update(c)" in out  # its own indentation kept
    assert out[-1] == "Then."


def test_bars_are_prose_outside_literals() -> None:
    assert normalise(["the step |dq| and ``a|b``"]) == [r"the step \|dq\| and ``a|b``"]
    assert normalise(["in runs/*.json, *emphasis* kept"]) == [r"in runs/\*.json, *emphasis* kept"]


def test_a_list_after_its_paragraph_gets_its_blank_line() -> None:
    out = normalise(["Objects:", "- small: a cylinder;", "  of radius 3 cm", "- big: a box.",
                     "After."])
    assert out == ["Objects:", "", "- small: a cylinder;", "  of radius 3 cm", "- big: a box.", "",
                   "After."]


def test_a_hanging_indent_continues_its_line() -> None:
    out = normalise(["grasps: grasps per run, counted", "    from one; see loop.", "home: where."])
    assert out == ["grasps: grasps per run, counted", "from one; see loop.", "home: where."]


def test_google_sections_are_left_to_napoleon() -> None:
    lines = ["Plan it.", "Args:", "    q: start (nv,),", "        radians.", "    T: knots.",
             "Returns:", "    the plan."]
    out = normalise(lines)
    assert out == ["Plan it.", "", "Args:", "    q: start (nv,),", "        radians.",
                   "    T: knots.", "", "Returns:", "    the plan."]


# --- the built site's links, scripts, math and titles -----------------------------------------
SITE = INVENTORY.parent


class _Refs(HTMLParser):
    """The href/src of every tag of a page, the ids it defines, and its title."""

    def __init__(self) -> None:
        super().__init__()
        self.refs: list[tuple[str, str]] = []
        self.ids: set[str] = set()
        self.title = ""
        self._in_title = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        for key, value in attrs:
            if key in ("href", "src") and value:
                self.refs.append((tag, value))
            elif key in ("id", "name") and value:
                self.ids.add(value)
        # the page's own title, in its head (furo's inline SVG icons have titles too)
        self._in_title = tag == "title" and not self.title

    def handle_endtag(self, tag: str) -> None:
        self._in_title = False

    def handle_data(self, data: str) -> None:
        if self._in_title:
            self.title += data


@pytest.fixture(scope="module")
def site_pages(inventory: set[str]) -> dict[Path, _Refs]:
    """Every HTML page of the built site, parsed (skipped when the site is not built)."""
    pages = {}
    for page in sorted(SITE.rglob("*.html")):
        parsed = _Refs()
        parsed.feed(page.read_text(encoding="utf-8"))
        pages[page.resolve()] = parsed
    assert len(pages) > 30
    return pages


def test_every_local_link_of_the_site_resolves(site_pages: dict[Path, _Refs]) -> None:
    """Each local href/src of every page names a file of the site, and a #fragment of a page
    names an id on it (the viewcode back-links of re-exported names did not)."""
    broken = []
    for page, parsed in site_pages.items():
        for _, ref in parsed.refs:
            url = urlsplit(ref)
            if url.scheme or ref.startswith("//"):
                continue
            target = (page.parent / unquote(url.path)).resolve() if url.path else page
            missing_id = (url.fragment and target in site_pages
                          and unquote(url.fragment) not in site_pages[target].ids)
            if not target.exists() or missing_id:
                broken.append(f"{page.relative_to(SITE.resolve())} -> {ref}")
    assert not broken, f"{len(broken)} broken links, e.g. {broken[:10]}"


def test_the_site_loads_nothing_from_the_network(site_pages: dict[Path, _Refs]) -> None:
    """No script, stylesheet or picture of any page comes from an http(s) address: the site
    reads offline, math included."""
    remote = [f"{page.name}: <{tag}> {ref}" for page, parsed in site_pages.items()
              for tag, ref in parsed.refs
              if tag in ("script", "link", "img", "iframe", "source")
              and (urlsplit(ref).scheme in ("http", "https") or ref.startswith("//"))]
    assert not remote, remote


def test_math_is_rendered_as_mathml() -> None:
    page = SITE / "gpisp.html"
    if not page.is_file():
        pytest.skip("the site is not built (make docs)")
    text = page.read_text(encoding="utf-8")
    assert '<math xmlns="http://www.w3.org/1998/Math/MathML" display="block">' in text
    assert "<msubsup>" in text and "$$" not in text


def test_every_page_has_its_own_title(site_pages: dict[Path, _Refs]) -> None:
    """The sidebar and the search name pages by their titles: no two pages share one (the
    committed experiment summaries did)."""
    by_title: dict[str, list[str]] = {}
    for page, parsed in site_pages.items():
        rel = page.relative_to(SITE.resolve()).as_posix()
        if rel.startswith("_modules/") or rel in ("genindex.html", "search.html",
                                                  "py-modindex.html"):
            continue
        by_title.setdefault(parsed.title.strip(), []).append(rel)
    shared = {t: p for t, p in by_title.items() if len(p) > 1}
    assert not shared, shared
    assert any("Experiment summary: paper/best/final-code" in t for t in by_title)


def test_the_index_shows_code_and_commands_paste_as_typed(inventory: set[str]) -> None:
    index = (SITE / "index.html").read_text(encoding="utf-8")
    assert 'class="highlight-python' in index and "run_episode" in index
    dashed = [p.name for p in SITE.rglob("*.html") if "\u2013quick" in p.read_text("utf-8")]
    assert not dashed, f"an en dash where --quick was typed: {dashed}"


def test_the_summary_titles_name_their_folder() -> None:
    from summary_titles import page_title, retitle

    text = "# Uncertainty aware grasping: experiment summary\n\n- Directory: `.`\n"
    assert retitle("paper/best/final-code/summary", text).splitlines()[0] \
        == "# Experiment summary: paper/best/final-code"
    assert retitle("paper/oracle/summary", "# Experiment summary: oracle0\n") \
        == f"# {page_title('paper/oracle/summary')}\n"
    assert retitle("paper/shapes/summary", "# Speed runs\n") == "# Speed runs\n"
    assert retitle("getting-started", text) == text


SETTINGS_CLASSES = (("uagrasp.taskspace.grasp", "GraspSettings"),
                    ("uagrasp.experiments.settings", "LoopSettings"),
                    ("uagrasp.taskspace.solver", "GaussNewton"))


@pytest.mark.parametrize(("module", "name"), SETTINGS_CLASSES)
def test_every_settings_field_says_what_it_means(module: str, name: str) -> None:
    """Each field of the settings classes has its own ``#:`` doc (the API reference shows it
    under the field), and a field measured in a unit names it."""
    import dataclasses

    from sphinx.pycode import ModuleAnalyzer

    cls = getattr(importlib.import_module(module), name)
    docs = ModuleAnalyzer.for_module(module).find_attr_docs()
    fields = [f.name for f in dataclasses.fields(cls)]
    undocumented = [f for f in fields if not " ".join(docs.get((name, f), [])).strip()]
    assert not undocumented, f"{name}: no #: doc for {undocumented}"
    for f in fields:
        text = " ".join(docs[(name, f)])
        if f.endswith(("margin", "_std", "tolerance", "radius", "relief")) \
                and "fraction" not in text:
            assert re.search(r"\((m|rad|psi units|dimensionless)\b|\bm\)|rad\)", text), (f, text)


def test_no_committed_summary_names_an_absolute_folder() -> None:
    """A summary names its folder relative to itself (experiments.report.DIRECTORY_LINE);
    docs/scripts/relative_summaries.py rewrote the committed ones' line without a number."""
    from uagrasp.experiments.report import DIRECTORY_LINE

    summaries = sorted((ROOT / "docs").rglob("summary.md"))
    assert len(summaries) >= 14
    for path in summaries:
        lines = path.read_text(encoding="utf-8").splitlines()
        directory = [line for line in lines if line.startswith("- Directory:")]
        assert directory in ([], [DIRECTORY_LINE]), (path, directory)
        assert not any("`/work/" in line or "`/tmp/" in line for line in lines[:8]), path
