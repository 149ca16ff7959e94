"""The grasp design's report (experiments.grasp_design): Fig. 5, exact McNemar tests, summary.md.

- **Fig. 5**: the share of grasps that held the lifted object against k (explore grasps before
  the belief was frozen), one line per controller, with Wilson 95 % intervals; the upper bound
  (``truth``: the grasp planned on the true surface) dashed.
- **Paired tests** (grasp_tests.csv): at every k, each controller against every other on the
  same scenes, an exact McNemar test: the discordant pairs (b: the first held and the second
  did not; c: the reverse) against Binomial(b + c, 1/2), two-sided (scipy.stats.binomtest).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uagrasp.errors import InputError
from uagrasp.experiments.grasp_design import TRUTH
from uagrasp.experiments.store import GRASP_RESULTS, atomic_write_bytes, atomic_write_text

WILSON_Z = 1.959963984540054
"""The normal quantile of a two-sided 95 % interval."""

TEST_COLUMNS = ("k", "controller", "baseline", "n_pairs", "rate", "baseline_rate", "b", "c",
                "p_mcnemar")


def wilson(successes: int, n: int, z: float = WILSON_Z) -> tuple[float, float]:
    """Wilson's score interval (lower, upper) of a binomial proportion; (0, 1) for n = 0."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def mcnemar(first: Sequence[int], second: Sequence[int]) -> tuple[int, int, float]:
    """(b, c, exact two-sided p) of paired binary outcomes: b = first 1 and second 0, c = the
    reverse; p = 1 without discordant pairs."""
    from scipy.stats import binomtest

    a, s = np.asarray(first, dtype=int), np.asarray(second, dtype=int)
    b, c = int(np.sum((a == 1) & (s == 0))), int(np.sum((a == 0) & (s == 1)))
    return b, c, (float(binomtest(b, b + c, 0.5).pvalue) if b + c else 1.0)


def load_grasp_results(path: Path) -> list[dict[str, Any]]:
    """grasp_results.csv's rows with typed k, sample, lifted, force_closure, ferrari_canny."""
    if not path.is_file():
        raise InputError(f"{path}: no such file (is it a grasp-design experiment?)")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    need = {"sample", "object", "k", "controller", "lifted"}
    if rows and need - set(rows[0]):
        raise InputError(f"{path}: missing column(s) {sorted(need - set(rows[0]))}")
    for r in rows:
        r["sample"], r["k"], r["lifted"] = int(r["sample"]), int(r["k"]), int(r["lifted"])
        r["force_closure"] = int(r.get("force_closure") or 0)
        r["ferrari_canny"] = float(r.get("ferrari_canny") or 0.0)
    return rows


def _outcomes(rows: list[dict[str, Any]], key: str = "lifted"
              ) -> dict[tuple[str, int], dict[int, int]]:
    """{(controller, k): {sample: outcome}}."""
    out: dict[tuple[str, int], dict[int, int]] = {}
    for r in rows:
        out.setdefault((r["controller"], r["k"]), {})[r["sample"]] = int(r[key])
    return out


def _order(rows: list[dict[str, Any]]) -> tuple[list[str], list[int]]:
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    controllers = [c for c in controllers if c != TRUTH] + ([TRUTH] if TRUTH in controllers
                                                             else [])
    return controllers, sorted({r["k"] for r in rows})


def mcnemar_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The exact McNemar test of every ordered pair of compared controllers at every k
    (the truth's upper bound included as a controller)."""
    outcomes = _outcomes(rows)
    controllers, ks = _order(rows)
    out = []
    for k in ks:
        for i, a in enumerate(controllers):
            for bname in controllers[i + 1:]:
                first, second = outcomes.get((a, k), {}), outcomes.get((bname, k), {})
                both = sorted(set(first) & set(second))
                if not both:
                    continue
                x, y = [first[s] for s in both], [second[s] for s in both]
                b, c, p = mcnemar(x, y)
                out.append({"k": k, "controller": a, "baseline": bname, "n_pairs": len(both),
                            "rate": float(np.mean(x)), "baseline_rate": float(np.mean(y)),
                            "b": b, "c": c, "p_mcnemar": p})
    return out


def fig5(rows: list[dict[str, Any]], stem: Path, title: str = "") -> list[Path]:
    """Fig. 5: lift success against k per controller (Wilson 95 % intervals)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    outcomes = _outcomes(rows)
    controllers, ks = _order(rows)
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for j, c in enumerate(controllers):
        rate, lo, hi = [], [], []
        for k in ks:
            v = list(outcomes.get((c, k), {}).values())
            n, s = len(v), int(sum(v))
            w = wilson(s, n)
            rate.append(s / n if n else np.nan)
            lo.append(rate[-1] - w[0] if n else 0.0)
            hi.append(w[1] - rate[-1] if n else 0.0)
        shift = (j - (len(controllers) - 1) / 2) * 0.08  # the intervals side by side
        ax.errorbar(np.array(ks, float) + shift, rate, yerr=[lo, hi], capsize=3, marker="o",
                    ls="--" if c == TRUTH else "-", label=c)
    ax.set_xlabel("explore grasps k before the belief was frozen")
    ax.set_ylabel("lifted and held (share, Wilson 95 %)")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xticks(ks)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title or "Fig. 5: does the grasp hold?", fontsize=10)
    fig.tight_layout()
    out = []
    for ext in ("png", "svg"):
        buf = io.BytesIO()
        fig.savefig(buf, format=ext, dpi=120,
                    metadata={"Software": None} if ext == "png" else {"Date": None})
        out.append(atomic_write_bytes(stem.with_suffix(f".{ext}"), buf.getvalue()))
    plt.close(fig)
    return out


def _rate_table(rows: list[dict[str, Any]], key: str, objects: Sequence[str] | None = None
                ) -> list[str]:
    controllers, ks = _order(rows)
    lines = ["| controller | " + " | ".join(f"k = {k}" for k in ks) + " |",
             "|---|" + "---|" * len(ks)]
    for c in controllers:
        cells = []
        for k in ks:
            v = [int(r[key]) for r in rows if r["controller"] == c and r["k"] == k
                 and (objects is None or r["object"] in objects)]
            if not v:
                cells.append("-")
                continue
            lo, hi = wilson(sum(v), len(v))
            cells.append(f"{np.mean(v):.2f} [{lo:.2f}, {hi:.2f}] ({len(v)})")
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return lines + [""]


def summary(rows: list[dict[str, Any]], tests: list[dict[str, Any]], fig: str,
            name: str = "") -> str:
    """summary.md of the grasp design (``name``: the experiment's, its folder's)."""
    objects = sorted({r["object"] for r in rows})
    title = "# Does the grasp hold? The exploit experiment" + (f": {name}" if name else "")
    lines = [title, "",
             f"{len({r['sample'] for r in rows})} scenes; from the belief after k explore grasps "
             "each controller plans one grasp, closed and lift-tested in MuJoCo "
             "(experiments.grasp_design). `truth`: the exploit grasp planned on the true "
             "surface, the hand's upper bound.", "", f"![Fig. 5]({fig})", "",
             "## Lift success (share, Wilson 95 %, n)", ""] + _rate_table(rows, "lifted")
    lines += ["## Force closure of the contacts (share, Wilson 95 %, n)", ""]
    lines += _rate_table(rows, "force_closure")
    lines += ["## Exact McNemar tests (paired, same scenes)", "",
              "b: the first held and the second did not; c: the reverse.", "",
              "| k | controller | against | pairs | rate | against's | b | c | p |",
              "|---|---|---|---|---|---|---|---|---|"]
    for t in tests:
        if TRUTH in (t["controller"], t["baseline"]):
            continue
        lines.append(f"| {t['k']} | {t['controller']} | {t['baseline']} | {t['n_pairs']} | "
                     f"{t['rate']:.3f} | {t['baseline_rate']:.3f} | {t['b']} | {t['c']} | "
                     f"{t['p_mcnemar']:.3g} |")
    lines += ["", "## Per object (lift success)", ""]
    for obj in objects:
        lines += [f"### {obj}", ""] + _rate_table(rows, "lifted", [obj])
    return "\n".join(lines)


def make_grasp_report(directory: Path) -> tuple[Path, Path, list[Path]]:
    """summary.md, grasp_tests.csv and figures/fig5.{png,svg} of a grasp-design directory."""
    rows = load_grasp_results(directory / GRASP_RESULTS)
    if not rows:
        text = "# Does the grasp hold? The exploit experiment\n\nNo finished runs.\n"
        return atomic_write_text(directory / "summary.md", text), directory / GRASP_RESULTS, []
    tests = mcnemar_rows(rows)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=TEST_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(tests)
    tests_path = atomic_write_text(directory / "grasp_tests.csv", buf.getvalue())
    paths = fig5(rows, directory / "figures" / "fig5")
    text = summary(rows, tests, "figures/fig5.png", Path(directory).resolve().name)
    return atomic_write_text(directory / "summary.md", text), tests_path, paths


__all__ = [
    "TEST_COLUMNS",
    "fig5",
    "load_grasp_results",
    "make_grasp_report",
    "mcnemar",
    "mcnemar_rows",
    "summary",
    "wilson",
]
