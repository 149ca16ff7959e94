"""Helpers of the experiment tests (a unique module name: pytest puts this folder on sys.path).

The tiny setting uses the ProxSuite *sparse* backend: the dense backend (the default) returns
results that differ at round-off level (~1e-16) for identical inputs from one process to the
next, which would make an exact comparison of two sweeps flaky (reported to the lead).
"""

from __future__ import annotations

import csv
from pathlib import Path

from uagrasp.experiments.settings import Settings, load_settings

TINY = [
    "planner.n_knots=8",
    "loop.max_iterations=5",
    "metrics.resolution=16",
    "metrics.surface_samples=100",
    "loop.backend=proxsuite-sparse",
]
"""--set overrides of a run that takes a fraction of a second per grasp."""

GRASPS = 2
SAMPLES = 2
CONTROLLERS = ("naive", "explore")


def tiny_settings(grasps: int = GRASPS) -> Settings:
    return load_settings(None, [*TINY, f"loop.grasps={grasps}"])


def tiny_cli(grasps: int = GRASPS) -> list[str]:
    """The same setting as command-line arguments."""
    args = ["--grasps", str(grasps)]
    for item in TINY:
        args += ["--set", item]
    return args


def measurements(path: str | Path) -> list[dict[str, str]]:
    """results.csv rows without the wall-clock columns (t_*), as read from the file."""
    with open(path, newline="") as f:
        return [{k: v for k, v in row.items() if not k.startswith("t_")}
                for row in csv.DictReader(f)]
