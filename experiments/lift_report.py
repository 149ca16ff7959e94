"""Attempts to the first held lift (issue 30): the paper's "human reaching into a bag".

From results.csv of runs with outcome.lift: for each run, the index of its first grasp whose lift
held, or, when none did within the run's grasps G, G + 1 (censored: "more than G"). Per
controller the median and the mean (censored runs counted at G + 1) and the share that held
within G; against each other controller, paired on the same scenes, a Wilcoxon signed-rank test
of the attempts (scipy; the censored value ranks above every finished one, which is its
meaning).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from uagrasp.experiments.diagnosis import _rows_with
from uagrasp.experiments.results import _controller_rank

COLUMNS = ("lifted",)


def attempts(path: str | Path, grasps: int | None = None) -> dict[str, dict[int, int]]:
    """{controller: {sample: attempts to the first held lift}} from results.csv (``grasps``:
    the runs' G, default the largest grasp index there); {} without a ``lifted`` column."""
    rows = _rows_with(path, COLUMNS)
    if not rows:
        return {}
    g_max = grasps or max(int(r["grasp"]) for r in rows)
    out: dict[str, dict[int, int]] = {}
    for r in sorted(rows, key=lambda r: int(r["grasp"])):
        run = out.setdefault(r["controller"], {})
        sample = int(r["sample"])
        run.setdefault(sample, g_max + 1)
        if r["lifted"] in ("1", "true") and run[sample] > int(r["grasp"]):
            run[sample] = int(r["grasp"])
    return out


def attempts_rows(path: str | Path, grasps: int | None = None) -> list[dict[str, Any]]:
    """One row per controller: runs, held within G (share), median and mean attempts."""
    table = attempts(path, grasps)
    out = []
    for c in sorted(table, key=_controller_rank):
        v = np.array(list(table[c].values()), dtype=float)
        g = grasps or int(v.max())
        out.append({"controller": c, "runs": len(v), "held": float(np.mean(v <= g)),
                    "median": float(np.median(v)), "mean": float(np.mean(v))})
    return out


def paired_attempts(path: str | Path, first: str, grasps: int | None = None
                    ) -> list[dict[str, Any]]:
    """``first`` against every other controller: pairs, mean difference of attempts and the
    paired Wilcoxon signed-rank p (nan when every pair ties)."""
    from scipy.stats import wilcoxon

    table = attempts(path, grasps)
    if first not in table:
        return []
    out = []
    for c in sorted(table, key=_controller_rank):
        if c == first:
            continue
        both = sorted(set(table[first]) & set(table[c]))
        a = np.array([table[first][s] for s in both], float)
        b = np.array([table[c][s] for s in both], float)
        p = float(wilcoxon(a, b).pvalue) if len(both) and np.any(a != b) else float("nan")
        out.append({"controller": first, "against": c, "pairs": len(both),
                    "mean_diff": float(np.mean(a - b)) if len(both) else float("nan"),
                    "p_wilcoxon": p})
    return out


def attempts_md(path: str | Path, grasps: int | None = None) -> list[str]:
    """summary.md's section (empty without outcome.lift)."""
    rows = attempts_rows(path, grasps)
    if not rows:
        return []
    lines = ["## Attempts to the first held lift", "",
             "Each run's first grasp whose lift held (outcome.lift), censored: a run in which "
             "none held counts as G + 1.", "",
             "| controller | runs | held within G | median | mean |", "|---|---|---|---|---|"]
    lines += [f"| {r['controller']} | {r['runs']} | {r['held']:.2f} | {r['median']:.1f} | "
              f"{r['mean']:.2f} |" for r in rows]
    lines.append("")
    for first in ("adaptive",):
        tests = paired_attempts(path, first, grasps)
        if tests:
            lines += [f"Paired on the same scenes ({first} - other, attempts):", "",
                      "| against | pairs | mean difference | Wilcoxon p |", "|---|---|---|---|"]
            lines += [f"| {t['against']} | {t['pairs']} | {t['mean_diff']:+.2f} | "
                      f"{t['p_wilcoxon']:.3g} |" for t in tests]
            lines.append("")
    return lines


__all__ = ["attempts", "attempts_md", "attempts_rows", "paired_attempts"]
