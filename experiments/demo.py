"""``uagrasp demo``: what the package is for, in about a minute.

A few paired samples (experiments.cli: DEMO_SAMPLES, 4: samples 0..3), naive against explore,
with the ``best`` profile (DEMO_PROFILE: the settings that measurably beat the paper's,
docs/paper/variants.md) and 6 grasps each. The first sample runs in this process and is
recorded (meshcat HTML and a Fig. 3 picture per controller); the others run on a small process
pool. Then the demo's Fig. 4, drawn beside the committed Fig. 4 of the full run (400 pairs, 20
grasps, docs/paper/best/final-code/fig4.png) when the code runs from a checkout, and one line
per controller: the mean eps and omega at the last grasp.

Four pairs are a glimpse, not a test: a single sample can go either way (on sample 0 explore
ends worse than naive); the full run's paired tests are in docs/paper/README.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

FULL_RUN = Path("docs") / "paper" / "best" / "final-code" / "fig4.png"
"""The committed Fig. 4 of the full run of the best profile, relative to the checkout."""


def full_run_figure() -> Path | None:
    """The committed Fig. 4 of the full run, or None for an installed package (no docs/)."""
    from uagrasp.experiments.runner import source_checkout

    root = source_checkout()
    path = None if root is None else root / FULL_RUN
    return path if path is not None and path.is_file() else None


def side_by_side(demo: Path, full: Path, out: Path, title: str) -> Path:
    """``demo`` (titled ``title``) and ``full`` (two PNGs) side by side into ``out`` (PNG)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.image import imread

    fig = Figure(figsize=(16, 6.5))
    FigureCanvasAgg(fig)
    titles = (title, "the full run: 400 pairs, 20 grasps (docs/paper/best/final-code)")
    for i, (path, title) in enumerate(zip((demo, full), titles, strict=True)):
        ax = fig.add_subplot(1, 2, i + 1)
        ax.imshow(imread(path))
        ax.set_title(title)
        ax.set_axis_off()
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    return out


def last_grasp_lines(results_csv: Path) -> list[str]:
    """One line per controller: mean eps and omega at the last grasp, over the demo's pairs."""
    from uagrasp.experiments.results import load_results

    res = load_results(results_csv)
    lines = []
    for c in res.controllers:
        eps, omega = (res.values[m][c][:, -1] for m in ("eps", "omega"))
        n = int(np.sum(np.isfinite(eps)))
        lines.append(f"  {c:10s} eps {np.nanmean(eps):.3f}, omega {np.nanmean(omega):.4f} at "
                     f"grasp {res.n_grasps} (mean of {n} samples)")
    return lines


def run_demo(args: argparse.Namespace, settings: Any, controllers: tuple[str, ...],
             recording: Any) -> int:
    """The demo of the parsed command line (experiments.cli's ``demo``); its exit status."""
    from uagrasp.experiments.report import make_report
    from uagrasp.experiments.runner import run_sweep

    out = Path(args.out)
    pictures: list[Path] = []

    def picture(key: Any, episode: Any) -> None:
        if recording is not None:
            path = out / "figures" / f"fig3_{key.name}.png"
            path.parent.mkdir(parents=True, exist_ok=True)
            pictures.append(Path(recording.fig3_picture(episode, path)))

    command = ["uagrasp", *sys.argv[1:]] if args.argv is None else args.argv
    common: dict[str, Any] = {"controllers": controllers, "seed": args.seed,
                              "progress": not args.no_progress, "command": command}
    first = run_sweep(settings, out, samples=1, first_sample=args.sample, workers=0,
                  record=recording is not None, on_episode=picture, overwrite=args.overwrite,
                  **common)
    failed = list(first.failed)
    if args.samples > 1:
        rest = run_sweep(settings, out, samples=args.samples - 1, first_sample=args.sample + 1,
                     workers=args.workers, **common)
        failed += rest.failed
    report = make_report(out)
    for key, message in failed:
        print(f"failed {key.name}: {message}")
    last = args.sample + args.samples - 1
    print(f"demo: samples {args.sample}..{last} ({args.samples} pairs), {settings.loop.grasps} "
          f"grasps, controllers {', '.join(controllers)}, profile {args.profile} -> {out}")
    if (out / "results.csv").is_file():
        print("\n".join(last_grasp_lines(out / "results.csv")))
    _print_outputs(out, args.sample, controllers, pictures, recording is not None,
                   f"this demo: {args.samples} pairs, {settings.loop.grasps} grasps")
    print(f"summary: {report.summary}")
    return 1 if failed else 0


def _print_outputs(out: Path, sample: int, controllers: tuple[str, ...], pictures: list[Path],
                   recorded: bool, title: str) -> None:
    fig4 = out / "figures" / "fig4.png"
    print(f"figure: {fig4}")
    full = full_run_figure()
    if full is not None and fig4.is_file():
        both = side_by_side(fig4, full, out / "figures" / "demo_and_full_run.png", title)
        print(f"figure: {both} (beside the full run's {FULL_RUN})")
    for p in pictures:
        print(f"picture: {p}")
    if recorded:
        for c in controllers:
            path = out / "recordings" / f"{sample}_{c}.html"
            if path.is_file():
                print(f"recording: {path}")


__all__ = ["FULL_RUN", "full_run_figure",
           "last_grasp_lines", "run_demo", "side_by_side"]
