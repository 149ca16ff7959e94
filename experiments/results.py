"""results.csv as arrays (:class:`Results`): per metric and controller, samples x grasps.

A run that stopped early (LoopSettings.stop_on_flat_variance) keeps its last belief, so its last
eps/omega are carried forward to the later grasps; a failed run has no rows and its sample is
left out of that controller's means and of the pairs it belongs to. The baseline is "naive"
when present (else the first controller in name order); every other controller is "aware".
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from uagrasp.errors import InputError
from uagrasp.experiments.controllers import BASELINES, ORACLE, controller_names
from uagrasp.experiments.record import extra_metrics, figure_metrics, phases
from uagrasp.types import FloatArray

# The Fig. 4 metrics (eps, omega), the others tabulated per object beside them when
# results.csv has them (eps counts a filled cavity as overestimation and can exceed 1, IoU and
# Chamfer do not), and the phases of the timings: experiments.record states them.
METRICS = figure_metrics()
EXTRA_METRICS = extra_metrics()
PHASES = phases()


# --- data ---------------------------------------------------------------------------------
@dataclass
class Results:
    """results.csv as arrays: values[metric][controller] has shape (n_samples, n_grasps).

    Rows are ``samples`` (sorted), columns grasps 1..n_grasps; NaN where a run is missing.
    """

    samples: list[int]
    controllers: list[str]
    n_grasps: int
    objects: dict[int, str]
    values: dict[str, dict[str, FloatArray]]
    timings: dict[str, dict[str, FloatArray]] = field(default_factory=dict)
    carried: int = 0

    @property
    def baseline(self) -> str:
        """The first baseline run (naive, else naive-bias, else the first controller)."""
        return self.baselines[0]

    @property
    def baselines(self) -> list[str]:
        """naive and naive-bias when run (the fair baseline: naive with explore's bias)."""
        found = [c for c in BASELINES if c in self.controllers]
        return found or self.controllers[:1]

    @property
    def aware(self) -> list[str]:
        """The controllers compared against the baselines: every other one but the oracle
        (it reads the truth; the report places the others between naive-bias and it)."""
        return [c for c in self.controllers if c not in self.baselines and c != ORACLE]

    @property
    def comparisons(self) -> list[tuple[str, str]]:
        """(aware, baseline) pairs: every aware controller against every baseline run, and
        naive-bias against naive (what the bias alone does)."""
        pairs = [(a, b) for a in self.aware for b in self.baselines]
        if len(self.baselines) > 1:
            pairs.append((self.baselines[1], self.baselines[0]))
        return pairs


def _controller_rank(name: str) -> tuple[int, str]:
    order = controller_names()  # the built-in controllers in their order, then registered ones
    return (order.index(name) if name in order else len(order), name)


def load_results(path: str | Path) -> Results:
    """Read a tidy results.csv (columns sample, object, controller, grasp, eps, omega, ...);
    the phase times come from its t_* columns or else from timings.csv beside it."""
    path = Path(path)
    columns, parsed = _read_rows(path)
    samples = sorted({s for s, _, _, _ in parsed})
    controllers = sorted({c for _, c, _, _ in parsed}, key=_controller_rank)
    n_grasps = max((g for _, _, g, _ in parsed), default=0)
    objects = {s: r.get("object", "") for s, _, _, r in parsed}
    if any(not g >= 1 for _, _, g, _ in parsed):
        bad = next(g for _, _, g, _ in parsed if g < 1)
        raise InputError(f"{path}: grasp numbers start at 1, got {bad}")
    grid = _Grid(samples, controllers, n_grasps)
    metrics = [*METRICS, *(m for m in EXTRA_METRICS if m in columns)]
    values = grid.fill(parsed, {m: m for m in metrics})
    phases = [p for p in PHASES if f"t_{p}" in columns]
    timings = grid.fill(parsed, {p: f"t_{p}" for p in phases})
    timing_file = path.parent / "timings.csv"
    if not phases and timing_file.is_file():  # the timings beside the results (store layout)
        timings = _read_timings(timing_file, grid)
    carried = _carry_forward(values, metrics)
    return Results(samples, controllers, n_grasps, objects, values, timings, carried)


Row = tuple[int, str, int, dict[str, str]]
"""(sample, controller, grasp, the row as read) of one results.csv line."""


def _read_rows(path: Path) -> tuple[list[str], list[Row]]:
    """The column names and the parsed rows of a results.csv; InputError naming the file
    for a missing file or column, or a sample or grasp that is not a whole number."""
    if not path.is_file():
        raise InputError(f"{path}: no such results file (is it an experiment directory?)")
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        columns = list(reader.fieldnames or [])
        missing = [c for c in ("sample", "controller", "grasp", *METRICS) if c not in columns]
        if missing:
            raise InputError(f"{path}: missing column(s) {missing}")
        rows = list(reader)
    try:
        return columns, [(int(r["sample"]), r["controller"], int(r["grasp"]), r) for r in rows]
    except ValueError as exc:
        raise InputError(f"{path}: bad sample or grasp number ({exc})") from None


@dataclass(frozen=True)
class _Grid:
    """The (sample, grasp) layout of one controller's values: rows ``samples``, columns
    grasps 1..n_grasps."""

    samples: list[int]
    controllers: list[str]
    n_grasps: int

    def empty(self, names: Sequence[str]) -> dict[str, dict[str, FloatArray]]:
        """{name: {controller: (n_samples, n_grasps) of NaN}}."""
        shape = (len(self.samples), self.n_grasps)
        return {n: {c: np.full(shape, np.nan) for c in self.controllers} for n in names}

    def fill(self, rows: Sequence[Row], columns: dict[str, str]
             ) -> dict[str, dict[str, FloatArray]]:
        """{name: {controller: array}} with each row's ``columns[name]`` at its place (an
        empty cell reads NaN); rows of samples, controllers or grasps outside the grid are
        skipped."""
        out = self.empty(list(columns))
        index = {s: i for i, s in enumerate(self.samples)}
        for s, c, g, r in rows:
            if s not in index or c not in self.controllers or not 1 <= g <= self.n_grasps:
                continue
            for name, column in columns.items():
                out[name][c][index[s], g - 1] = float(r[column] or "nan")
        return out


def _read_timings(path: Path, grid: _Grid) -> dict[str, dict[str, FloatArray]]:
    """The phase times of timings.csv (the store's layout) on the results' grid; rows that do
    not parse are skipped."""
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        phases = [p for p in PHASES if f"t_{p}" in (reader.fieldnames or [])]
        rows = []
        for r in reader:
            try:
                rows.append((int(r["sample"]), r["controller"], int(r["grasp"]), r))
            except (KeyError, ValueError):
                continue
    return grid.fill(rows, {p: f"t_{p}" for p in phases})


def _carry_forward(values: dict[str, dict[str, FloatArray]], metrics: Sequence[str]) -> int:
    """Carry a stopped run's last belief forward to the later grasps, in place; returns how
    many runs were carried."""
    carried = 0
    for c, eps in values["eps"].items():
        for i in range(eps.shape[0]):
            have = np.flatnonzero(~np.isnan(eps[i]))
            if len(have) and have[-1] < eps.shape[1] - 1:
                carried += 1
                for m in metrics:
                    values[m][c][i, have[-1] + 1:] = values[m][c][i, have[-1]]
    return carried
