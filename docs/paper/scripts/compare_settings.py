"""Two experiments on the same samples and seed, compared pair by pair (docs/paper/variants.md).

    python docs/paper/scripts/compare_settings.py A_DIR B_DIR [--grasp 20]

For every controller: mean eps and omega at the grasp, B - A paired over the samples both
finished (t-test and Wilcoxon), self-stopped and table-stopped grasps, plans that ran out of
iterations, and the median planning time per grasp. Then, within each experiment, explore -
naive-bias and explore - naive, paired. Prints Markdown.
"""

from __future__ import annotations

import argparse
import csv
import statistics as st
from collections import defaultdict
from pathlib import Path

from scipy import stats


def load(directory: Path) -> tuple[dict, dict]:
    """results.csv as {(controller, sample, grasp): row}, timings.csv as {controller: [t_plan]}."""
    with open(directory / "results.csv") as f:
        rows = {(r["controller"], int(r["sample"]), int(r["grasp"])): r
                for r in csv.DictReader(f)}
    times: dict[str, list[float]] = defaultdict(list)
    timing = directory / "timings.csv"
    if timing.exists():
        with open(timing) as f:
            for r in csv.DictReader(f):
                times[r["controller"]].append(float(r["t_plan"]))
    return rows, times


def paired(a: list[float], b: list[float]) -> str:
    d = [y - x for x, y in zip(a, b)]
    if len(d) < 3:
        return "n/a"
    sem = st.stdev(d) / len(d) ** 0.5
    t_p = stats.ttest_rel(b, a).pvalue
    w_p = stats.wilcoxon(d).pvalue if any(d) else 1.0
    return f"{st.mean(d):+.3f} ± {sem:.3f} (t p = {t_p:.2g}, Wilcoxon p = {w_p:.2g})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--grasp", type=int, default=20)
    args = ap.parse_args()
    (ra, ta), (rb, tb) = load(args.a), load(args.b)
    g = args.grasp
    controllers = sorted({k[0] for k in ra} & {k[0] for k in rb})
    samples = sorted({k[1] for k in ra if k[2] == g} & {k[1] for k in rb if k[2] == g})
    complete = [s for s in samples
                if all((c, s, g) in ra and (c, s, g) in rb for c in controllers)]
    print(f"{len(complete)} samples finished in both, grasp {g}; A = {args.a}, B = {args.b}\n")
    print("| controller | eps A | eps B | eps B - A | omega B - A | self stops A / B | "
          "table stops A / B | max_iterations A / B | median plan s A / B |")
    print("|---|---|---|---|---|---|---|---|---|")
    for c in controllers:
        ea = [float(ra[(c, s, g)]["eps"]) for s in complete]
        eb = [float(rb[(c, s, g)]["eps"]) for s in complete]
        oa = [float(ra[(c, s, g)]["omega"]) for s in complete]
        ob = [float(rb[(c, s, g)]["omega"]) for s in complete]

        def count(rows: dict, key: str, value: str, c: str = c) -> int:
            return sum(1 for s in complete for k in range(1, g + 1)
                       if (c, s, k) in rows and rows[(c, s, k)][key] == value)

        print(f"| {c} | {st.mean(ea):.3f} | {st.mean(eb):.3f} | {paired(ea, eb)} | "
              f"{paired(oa, ob)} | {count(ra, 'self_stop', 'true')} / "
              f"{count(rb, 'self_stop', 'true')} | {count(ra, 'table_hit', 'true')} / "
              f"{count(rb, 'table_hit', 'true')} | "
              f"{count(ra, 'plan_status', 'max_iterations')} / "
              f"{count(rb, 'plan_status', 'max_iterations')} | "
              f"{st.median(ta[c]) if ta[c] else float('nan'):.2f} / "
              f"{st.median(tb[c]) if tb[c] else float('nan'):.2f} |")
    print()
    for label, rows in (("A", ra), ("B", rb)):
        for base in ("naive-bias", "naive"):
            if "explore" in controllers and base in controllers:
                e = [float(rows[("explore", s, g)]["eps"]) for s in complete]
                b = [float(rows[(base, s, g)]["eps"]) for s in complete]
                eo = [float(rows[("explore", s, g)]["omega"]) for s in complete]
                bo = [float(rows[(base, s, g)]["omega"]) for s in complete]
                print(f"- {label}: explore - {base}: eps {paired(b, e)}; omega {paired(bo, eo)}")


if __name__ == "__main__":
    main()
