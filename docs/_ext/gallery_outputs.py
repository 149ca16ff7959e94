"""How the gallery (sphinx-gallery, ``make docs``) runs examples/: each script in its quick mode,
writing into build/gallery-output/NAME, and the pictures it writes there shown on its page.

The examples draw with matplotlib's Agg canvas into files (no pyplot figures), so the gallery's
own matplotlib scraper sees none of them; :func:`png_scraper` shows the PNGs a script wrote
instead. Named in conf.py as ``"gallery_outputs.reset_argv"`` and
``"gallery_outputs.png_scraper"`` (strings, so Sphinx can cache the configuration).
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
OUTPUT = ROOT / "build" / "gallery-output"
# The examples that write files take --out; the others print only.
WRITES_FILES = {"recording", "robot_toml", "dask_sweep", "on_your_robot"}
# A report's single panels repeat its combined Fig. 4: the page shows the combined one.
PANEL = re.compile(r"fig4[a-d]_")


def output_dir(src_file: str | Path) -> Path:
    """Where the example ``src_file`` writes when the gallery runs it."""
    return OUTPUT / Path(src_file).stem


def reset_argv(gallery_conf: dict[str, Any], script_vars: dict[str, Any]) -> list[str]:
    """The command line of each example in the gallery: ``--quick`` (the tests' short run), and
    a fresh ``--out`` folder for the scripts that write files."""
    name = Path(script_vars["src_file"]).stem
    if name not in WRITES_FILES:
        return ["--quick"]
    out = output_dir(script_vars["src_file"])
    shutil.rmtree(out, ignore_errors=True)
    # relative to the script's folder, where the gallery runs it: the page prints short paths
    return ["--quick", "--out", os.path.relpath(out, Path(script_vars["src_file"]).parent)]


def png_scraper(block: Any, block_vars: dict[str, Any], gallery_conf: dict[str, Any],
                **kwargs: Any) -> str:
    """The PNGs the example wrote into its output folder (sorted by path), copied where the
    gallery keeps its images, as reST."""
    from sphinx_gallery.scrapers import figure_rst

    out = output_dir(block_vars["src_file"])
    shown: set[Path] = block_vars.setdefault("uagrasp_shown", set())
    images = []
    for png in sorted(out.rglob("*.png")) if out.is_dir() else []:
        if png in shown or PANEL.match(png.name):
            continue
        shown.add(png)
        target = Path(next(block_vars["image_path_iterator"]))
        shutil.copyfile(png, target)
        images.append(target)
    return figure_rst(images, gallery_conf["src_dir"])
