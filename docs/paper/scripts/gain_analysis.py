"""The figures of docs/paper/information-gain.md from the runs' results.csv (issue 31).

    python docs/paper/scripts/gain_analysis.py RUN_DIR [RUN_DIR ...] [--pool]

Per run folder: mean eps at grasps 5, 10 and 20 per controller; explore - naive-bias at grasp
20 and explore at grasp 10 - naive-bias at grasp 20, paired on the same samples (mean ± 1 s.e.,
two-sided t-test and Wilcoxon p); per object the mean eps at grasp 20; the share of grasps
that stopped at the table without touching the object, or at the robot itself; with an oracle,
the share of the naive-bias -> oracle gap each controller closes. ``--pool`` adds the same
paired tests over every folder's pairs together (seeds pooled). Only numpy and scipy.
"""

from __future__ import annotations

import csv
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy.stats import ttest_rel, wilcoxon


def load(folder: Path) -> dict[str, dict[int, dict[int, dict[str, str]]]]:
    """{controller: {sample: {grasp: row}}} of folder/results.csv."""
    out: dict[str, dict[int, dict[int, dict[str, str]]]] = defaultdict(lambda: defaultdict(dict))
    with open(folder / "results.csv", newline="") as f:
        for r in csv.DictReader(f):
            out[r["controller"]][int(r["sample"])][int(r["grasp"])] = r
    return out


def eps(runs: dict[int, dict[int, dict[str, str]]], samples: list[int], g: int,
        metric: str = "eps") -> np.ndarray:
    return np.array([float(runs[s][min(g, max(runs[s]))][metric]) for s in samples])


def paired(a: np.ndarray, b: np.ndarray) -> str:
    d = a - b
    t = ttest_rel(a, b).pvalue if np.ptp(d) > 0 else float("nan")
    w = wilcoxon(a, b).pvalue if np.any(d != 0) else float("nan")
    return (f"{d.mean():+.4g} ± {d.std(ddof=1) / np.sqrt(len(d)):.2g} (n {len(d)}, "
            f"t p {t:.2g}, Wilcoxon p {w:.2g})")


def report(folder: Path, pool: dict[str, list[np.ndarray]]) -> None:
    data = load(folder)
    print(f"## {folder.name}")
    for c, runs in sorted(data.items()):
        samples = sorted(runs)
        grasps = [r for s in samples for r in runs[s].values()]
        # A table stop: the grasp touched the table and nothing of the object (as
        # experiments.diagnosis counts it).
        table = np.mean([r["table_hit"] in ("True", "1", "true") and r["n_observations"] == "0"
                         for r in grasps])
        self_stop = np.mean([r["self_stop"] in ("True", "1", "true") for r in grasps])
        means = " / ".join(f"{eps(runs, samples, g).mean():.3f}" for g in (5, 10, 20))
        objects: dict[str, list[float]] = defaultdict(list)
        for s in samples:
            objects[Path(runs[s][1]["object"]).stem].append(float(runs[s][max(runs[s])]["eps"]))
        per = ", ".join(f"{k} {np.mean(v):.3f} ({len(v)})" for k, v in sorted(objects.items()))
        print(f"- {c}: eps @5/10/20 {means}; table stops {100 * table:.1f} %, self stops "
              f"{100 * self_stop:.1f} %; @20 per object: {per}")
    if "explore" in data and "naive-bias" in data:
        samples = sorted(set(data["explore"]) & set(data["naive-bias"]))
        ex20, ex10 = eps(data["explore"], samples, 20), eps(data["explore"], samples, 10)
        nb20 = eps(data["naive-bias"], samples, 20)
        print(f"- explore - naive-bias @20: {paired(ex20, nb20)}")
        print(f"- explore @10 - naive-bias @20: {paired(ex10, nb20)}")
        om_ex = eps(data["explore"], samples, 20, "omega")
        om_nb = eps(data["naive-bias"], samples, 20, "omega")
        print(f"- omega, explore - naive-bias @20: {paired(om_ex, om_nb)}")
        pool["om_ex"].append(om_ex)
        pool["om_nb"].append(om_nb)
        for key, v in (("ex20", ex20), ("ex10", ex10), ("nb20", nb20)):
            pool[key].append(v)
        objects = {s: Path(data["explore"][s][1]["object"]).stem for s in samples}
        for obj in sorted(set(objects.values())):
            mine = [i for i, s in enumerate(samples) if objects[s] == obj]
            if len(mine) > 2:
                print(f"  - {obj}: explore - naive-bias @20 {paired(ex20[mine], nb20[mine])}")
    if "oracle" in data and "naive-bias" in data:
        oracle_gap(data)
    print()


def oracle_gap(data: dict[str, dict[int, dict[int, dict[str, str]]]]) -> None:
    """The share of the naive-bias -> oracle gap each controller closes at grasps 5, 10, 20,
    on the samples every controller finished, with a bootstrap 95 % interval (2000 resamples
    of the samples, seed 0)."""
    samples = sorted(set.intersection(*(set(r) for r in data.values())))
    rng = np.random.default_rng(0)
    boot = rng.integers(0, len(samples), (2000, len(samples)))
    for c in sorted(data):
        cells = []
        for g in (5, 10, 20):
            e = {k: eps(data[k], samples, g) for k in (c, "naive-bias", "oracle")}
            gap = e["naive-bias"] - e["oracle"]
            share = float(np.mean(e["naive-bias"] - e[c]) / np.mean(gap))
            b = np.mean((e["naive-bias"] - e[c])[boot], 1) / np.mean(gap[boot], 1)
            lo, hi = np.percentile(b, [2.5, 97.5])
            cells.append(f"@{g} eps {e[c].mean():.3f}, {100 * share:.0f} % [{100 * lo:.0f}, "
                         f"{100 * hi:.0f}]")
        print(f"- gap closed, {c} (n {len(samples)}): " + "; ".join(cells))


def main(argv: list[str]) -> None:
    pool: dict[str, list[np.ndarray]] = defaultdict(list)
    folders = [Path(a) for a in argv if not a.startswith("--")]
    for folder in folders:
        report(folder, pool)
    if "--pool" in argv and pool["ex20"]:
        ex20, ex10, nb20 = (np.concatenate(pool[k]) for k in ("ex20", "ex10", "nb20"))
        print("## pooled")
        print(f"- explore - naive-bias @20: {paired(ex20, nb20)}")
        print(f"- explore @10 - naive-bias @20: {paired(ex10, nb20)}")
        print(f"- explore @20 {ex20.mean():.3f}, naive-bias @20 {nb20.mean():.3f}")
        om_ex, om_nb = np.concatenate(pool["om_ex"]), np.concatenate(pool["om_nb"])
        print(f"- omega, explore - naive-bias @20: {paired(om_ex, om_nb)}")


if __name__ == "__main__":
    main(sys.argv[1:])
