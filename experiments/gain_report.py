"""How well the predicted information gain ranks a grasp's candidates (issue 31).

From results.csv of runs of the study controller ``explore-study`` (experiments.controllers.
GainStudy), whose ``gain_rank`` column is, per grasp, the Spearman rank correlation of the
candidates' predicted against their realised gain (the same variance reduction, with the
contacts the true world gave). Per grasp index: the mean over the runs and how many were
defined (a grasp whose candidates all predict, or all realise, the same gain has none); pooled:
the mean with its standard error, and the rank correlation of the chosen candidates' predicted
and realised gains over every grasp.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from uagrasp.experiments.diagnosis import _rows_with

COLUMNS = ("gain_rank", "predicted_gain", "realised_gain")
GRASPS = (1, 2, 3, 5, 10, 15, 20)
"""The grasp indices of the report's table (those the runs have)."""


def _float(v: str) -> float:
    try:
        return float(v)
    except ValueError:
        return float("nan")


def gain_rank_rows(path: str | Path) -> list[dict[str, Any]]:
    """One row per controller with a gain_rank column: the mean rank correlation at the
    report's grasps (``rank @g``, ``n @g``: the runs where it was defined), pooled (``rank``,
    ``se``, ``n``) and the chosen candidates' predicted-realised rank correlation
    (``chosen``). [] without such runs."""
    from scipy.stats import spearmanr

    rows = [r for r in _rows_with(path, COLUMNS) if r["gain_rank"] != ""]
    out = []
    for c in sorted({r["controller"] for r in rows}):
        mine = [r for r in rows if r["controller"] == c]
        rank = np.array([_float(r["gain_rank"]) for r in mine])
        grasp = np.array([int(r["grasp"]) for r in mine])
        row: dict[str, Any] = {"controller": c}
        for g in GRASPS:
            v = rank[(grasp == g) & np.isfinite(rank)]
            if (grasp == g).any():
                row[f"rank @{g}"] = float(np.mean(v)) if len(v) else float("nan")
                row[f"n @{g}"] = len(v)
        ok = rank[np.isfinite(rank)]
        row["rank"] = float(np.mean(ok)) if len(ok) else float("nan")
        row["se"] = float(np.std(ok, ddof=1) / np.sqrt(len(ok))) if len(ok) > 1 else float("nan")
        row["n"] = len(ok)
        pred = np.array([_float(r["predicted_gain"]) for r in mine])
        real = np.array([_float(r["realised_gain"]) for r in mine])
        both = np.isfinite(pred) & np.isfinite(real)
        defined = (both.sum() > 2 and np.ptp(pred[both]) > 0 and np.ptp(real[both]) > 0)
        row["chosen"] = (float(spearmanr(pred[both], real[both]).statistic) if defined
                         else float("nan"))
        out.append(row)
    return out


def gain_md(path: str | Path) -> list[str]:
    """summary.md's section on the prediction's ranking ([] without gain_rank runs)."""
    rows = gain_rank_rows(path)
    if not rows:
        return []
    grasps = [g for g in GRASPS if f"rank @{g}" in rows[0]]
    lines = ["## The predicted information gain", "",
             "Spearman rank correlation of the candidates' predicted against realised gain "
             "(the share of the belief's variance on its own surface that a grasp's contacts "
             "remove, imagined on the belief against played on the truth), per grasp: the "
             "mean over runs (runs where it is defined), pooled over every grasp (± its "
             "standard error), and over the chosen candidates of every grasp.", "",
             "| controller | " + " | ".join(f"@{g}" for g in grasps)
             + " | pooled | chosen |", "|---|" + "---|" * (len(grasps) + 2)]
    for r in rows:
        cells = [f"{r[f'rank @{g}']:.2f} ({r[f'n @{g}']})" for g in grasps]
        lines.append(f"| {r['controller']} | " + " | ".join(cells)
                     + f" | {r['rank']:.2f} ± {r['se']:.2f} ({r['n']}) | {r['chosen']:.2f} |")
    return lines + [""]


__all__ = ["COLUMNS", "GRASPS", "gain_md", "gain_rank_rows"]
