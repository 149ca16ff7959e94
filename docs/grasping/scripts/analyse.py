"""The tables of docs/grasping/README.md from the committed runs beside it.

    python docs/grasping/scripts/analyse.py docs/grasping/best docs/grasping/best-seed1

Per run folder (a grasp design's grasp_results.csv): exploit against every other controller at
every k (exact McNemar, from grasp_tests.csv's method), exploit after 10 explore grasps against
the truth's upper bound, and how well the analytic quality predicts the lift (force closure as a
predictor: its confusion table; the Ferrari-Canny epsilon: the area under its ROC curve, the
probability that a held grasp has the larger epsilon, ties counted half).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from uagrasp.experiments.grasp_design import TRUTH
from uagrasp.experiments.grasp_report import load_grasp_results, mcnemar


def auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """P(score of a positive > score of a negative), ties half (the Mann-Whitney AUC)."""
    pos, neg = scores[labels == 1], scores[labels == 0]
    if not len(pos) or not len(neg):
        return float("nan")
    greater = (pos[:, None] > neg[None]).sum() + 0.5 * (pos[:, None] == neg[None]).sum()
    return float(greater / (len(pos) * len(neg)))


def tables(folder: Path) -> list[str]:
    rows = load_grasp_results(folder / "grasp_results.csv")
    ks = sorted({r["k"] for r in rows})
    out = [f"### {folder.name}", "",
           "| k | exploit | naive | naive-bias | explore | truth | "
           "exploit vs naive: b / c, p | vs naive-bias: b / c, p |",
           "|---|---|---|---|---|---|---|---|"]
    by = {(r["controller"], r["k"], r["sample"]): r for r in rows}
    samples = sorted({r["sample"] for r in rows})
    for k in ks:
        rate = {c: np.mean([by[(c, k, s)]["lifted"] for s in samples if (c, k, s) in by])
                for c in ("exploit", "naive", "naive-bias", "explore", TRUTH)}
        cells = []
        for other in ("naive", "naive-bias"):
            both = [s for s in samples if ("exploit", k, s) in by and (other, k, s) in by]
            b, c, p = mcnemar([by[("exploit", k, s)]["lifted"] for s in both],
                              [by[(other, k, s)]["lifted"] for s in both])
            cells.append(f"{b} / {c}, {p:.2g}")
        out.append(f"| {k} | " + " | ".join(f"{rate[c]:.3f}" for c in rate) + " | "
                   + " | ".join(cells) + " |")
    out += ["", "Per object, lift success at k = 10 (exploit / truth):", ""]
    for obj in sorted({r["object"] for r in rows}):
        sel = [r for r in rows if r["object"] == obj and r["k"] == max(ks)]
        e = [r["lifted"] for r in sel if r["controller"] == "exploit"]
        t = [r["lifted"] for r in sel if r["controller"] == TRUTH]
        out.append(f"- {obj}: {np.mean(e):.3f} / {np.mean(t):.3f} (n = {len(e)})")
    lifted = np.array([r["lifted"] for r in rows])
    fc = np.array([r["force_closure"] for r in rows])
    eps = np.array([r["ferrari_canny"] for r in rows])
    out += ["", "Force closure against the lift, every grasp of the design "
            f"({len(rows)} grasps):", "", "| | held | not held |", "|---|---|---|",
            f"| force closure | {int(np.sum((fc == 1) & (lifted == 1)))} | "
            f"{int(np.sum((fc == 1) & (lifted == 0)))} |",
            f"| not force closure | {int(np.sum((fc == 0) & (lifted == 1)))} | "
            f"{int(np.sum((fc == 0) & (lifted == 0)))} |", "",
            f"Ferrari-Canny epsilon as a predictor of the lift: AUC {auc(eps, lifted):.3f}; "
            f"force closure: AUC {auc(fc.astype(float), lifted):.3f}.", ""]
    return out


if __name__ == "__main__":
    for arg in sys.argv[1:]:
        print("\n".join(tables(Path(arg))))
