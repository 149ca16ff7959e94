"""The report of an experiment: Fig. 4, paired tests and summary.md, from results.csv alone.

Fig. 4 (paper V-A): (a) eps and (b) omega per grasp, mean ± 1 standard error of the mean over
samples, one curve per controller; (c), (d) the mean paired difference (aware - baseline, per
sample) ± 1 standard error of the differences. Each panel is written as PNG, SVG and the CSV
of the plotted numbers; ``fig4.{png,svg}`` has all four panels.

Conventions: standard error = sample standard deviation (ddof=1) / sqrt(n) (NaN for n < 2).
A run that stopped early (LoopSettings.stop_on_flat_variance) keeps its last belief, so its last
eps/omega are carried forward to the later grasps; a failed run has no rows and its sample is
left out of that controller's means and of the pairs it belongs to. The baseline is "naive"
when present (else the first controller in name order); every other controller is "aware".
"""

from __future__ import annotations

import csv
import io
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uagrasp.errors import InputError
from uagrasp.experiments.diagnosis import (
    DIAGNOSIS_COLUMNS,
    _coverage_md,
    _diagnosis_md,
    _knots,
    coverage_rows,
    diagnosis_rows,
)
from uagrasp.experiments.gain_report import gain_md
from uagrasp.experiments.lift_report import attempts_md
from uagrasp.experiments.record import METRIC_LABELS
from uagrasp.experiments.results import (
    BASELINES,
    EXTRA_METRICS,
    METRICS,
    PHASES,
    Results,
    load_results,
)
from uagrasp.experiments.sensing_report import sensing_md
from uagrasp.experiments.store import ExperimentStore, atomic_write_bytes, atomic_write_text
from uagrasp.types import FloatArray

PANELS = {"eps": ("a", "c"), "omega": ("b", "d")}
TABLE_GRASPS = (1, 5, 10, 20)
SIGNIFICANCE = 0.05


# --- statistics ---------------------------------------------------------------------------
def mean_se(x: FloatArray) -> tuple[int, float, float]:
    """(n, mean, standard error) of the finite entries of x (se NaN for n < 2)."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    n = len(x)
    if n == 0:
        return 0, math.nan, math.nan
    se = float(np.std(x, ddof=1) / math.sqrt(n)) if n > 1 else math.nan
    return n, float(np.mean(x)), se


def paired(a: FloatArray, b: FloatArray) -> dict[str, float]:
    """Paired comparison of a and b (same samples): mean and se of a - b, t-test, Wilcoxon.

    Pairs with a missing side are dropped. All-zero differences give p = 1 (no evidence of a
    difference) instead of scipy's NaN; fewer than 2 pairs give NaN.
    """
    from scipy import stats

    a, b = np.asarray(a, float), np.asarray(b, float)
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = a[ok], b[ok]
    d = a - b
    n, mean, se = mean_se(d)
    out = {"n_pairs": n, "mean_diff": mean, "se_diff": se, "t": math.nan, "p_ttest": math.nan,
           "w": math.nan, "p_wilcoxon": math.nan}
    if n < 2:
        return out
    if np.all(d == 0):
        out.update(t=0.0, p_ttest=1.0, w=0.0, p_wilcoxon=1.0)
        return out
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t = stats.ttest_rel(a, b)
        out.update(t=float(t.statistic), p_ttest=float(t.pvalue))
        try:
            w = stats.wilcoxon(a, b)  # zero differences dropped ("wilcox")
            out.update(w=float(w.statistic), p_wilcoxon=float(w.pvalue))
        except ValueError:
            pass
    return out


def curve_rows(res: Results, metric: str) -> list[dict[str, Any]]:
    """Panel (a)/(b): per grasp and controller n, mean, se."""
    rows = []
    for c in res.controllers:
        x = res.values[metric][c]
        for g in range(1, res.n_grasps + 1):
            n, mean, se = mean_se(x[:, g - 1])
            rows.append({"grasp": g, "controller": c, "n": n, "mean": mean, "se": se})
    return rows


def difference_rows(res: Results, metric: str) -> list[dict[str, Any]]:
    """Panel (c)/(d) and the paired tests: per grasp, aware controller - baseline."""
    rows = []
    for c, b in res.comparisons:
        x, base = res.values[metric][c], res.values[metric][b]
        for g in range(1, res.n_grasps + 1):
            rows.append({"metric": metric, "grasp": g, "controller": c, "baseline": b,
                         **paired(x[:, g - 1], base[:, g - 1])})
    return rows


# --- output helpers -----------------------------------------------------------------------
def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)
    return str(v)


def _write_csv(path: Path, rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> Path:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_fmt(r[c]) for c in columns])
    return atomic_write_text(path, buf.getvalue())


def _num(v: float, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    return f"{v:.{digits}g}" if abs(v) < 1e-3 and v != 0 else f"{v:.{digits}f}"


def _p(v: float) -> str:
    if math.isnan(v):
        return "n/a"
    return f"{v:.2e}" if v < 1e-3 else f"{v:.3f}"


def _save_figure(fig: Any, stem: Path) -> list[Path]:
    import matplotlib

    out = []
    with matplotlib.rc_context({"svg.hashsalt": "uagrasp"}):  # reproducible SVG ids
        for ext, meta in (("png", {"Software": None}), ("svg", {"Date": None})):
            buf = io.BytesIO()
            fig.savefig(buf, format=ext, dpi=120, metadata=meta)
            out.append(atomic_write_bytes(stem.with_suffix(f".{ext}"), buf.getvalue()))
    return out


def _plot_curves(ax: Any, rows: list[dict], key_mean: str, key_se: str, label_of: Any) -> None:
    by: dict[Any, list[dict]] = {}
    for r in rows:
        key = (r["controller"], r["baseline"]) if "baseline" in r else r["controller"]
        by.setdefault(key, []).append(r)
    for i, (c, rs) in enumerate(by.items()):
        g = np.array([r["grasp"] for r in rs])
        m = np.array([r[key_mean] for r in rs], float)
        se = np.nan_to_num(np.array([r[key_se] for r in rs], float))
        ax.errorbar(g + 0.08 * (i - (len(by) - 1) / 2), m, yerr=se, marker="o", ms=3,
                    capsize=2, lw=1.2, label=label_of(c))
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("grasp")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)


def figures(res: Results, out_dir: Path) -> dict[str, list[Path]]:
    """Fig. 4 panels (PNG, SVG, CSV each) and the combined fig4; returns paths by panel.

    Panels only for what was run: with one controller there is nothing to pair, so the
    difference panels (c), (d) are left out (fig4 is then one row), and no stale files of an
    earlier report stay behind.
    """
    from matplotlib.figure import Figure

    out_dir.mkdir(parents=True, exist_ok=True)
    label = {c: c + (" (aware)" if c in res.aware and c == "explore" else "")
             for c in res.controllers}
    paired_panels = bool(res.comparisons)
    paths: dict[str, list[Path]] = {}
    combined = Figure(figsize=(10, 7.5 if paired_panels else 3.9), layout="constrained")
    axes = np.asarray(combined.subplots(2 if paired_panels else 1, 2)).reshape(-1, 2)
    for col, metric in enumerate(METRICS):
        a, d = PANELS[metric]
        curves = curve_rows(res, metric)
        stem_a = out_dir / f"fig4{a}_{metric}"
        stem_d = out_dir / f"fig4{d}_{metric}_diff"
        paths[a] = [_write_csv(stem_a.with_suffix(".csv"), curves,
                               ("grasp", "controller", "n", "mean", "se"))]
        diffs = difference_rows(res, metric) if paired_panels else []
        if paired_panels:
            paths[d] = [_write_csv(stem_d.with_suffix(".csv"), diffs,
                                   ("grasp", "controller", "baseline", "n_pairs", "mean_diff",
                                    "se_diff"))]
        else:
            for ext in (".csv", ".png", ".svg"):
                stem_d.with_suffix(ext).unlink(missing_ok=True)
        for target in ("single", "combined"):
            if target == "single":
                fa = Figure(figsize=(5, 3.6), layout="constrained")
                ax_a = fa.subplots()
                if paired_panels:
                    fd = Figure(figsize=(5, 3.6), layout="constrained")
                    ax_d = fd.subplots()
            else:
                ax_a = axes[0, col]
                if paired_panels:
                    ax_d = axes[1, col]
            _plot_curves(ax_a, curves, "mean", "se", lambda c: label[c])
            ax_a.set_ylabel(f"{metric} (mean \u00b1 1 s.e.)")
            ax_a.set_title(f"({a}) {METRIC_LABELS[metric]}", fontsize=10)
            if paired_panels:
                _plot_curves(ax_d, diffs, "mean_diff", "se_diff",
                             lambda c: f"{c[0]} - {c[1]}")
                ax_d.axhline(0.0, color="k", lw=0.8)
                ax_d.set_ylabel(f"paired difference of {metric} (\u00b1 1 s.e.)")
                ax_d.set_title(f"({d}) paired difference in {metric}", fontsize=10)
            if target == "single":
                paths[a] += _save_figure(fa, stem_a)
                if paired_panels:
                    paths[d] += _save_figure(fd, stem_d)
    paths["fig4"] = _save_figure(combined, out_dir / "fig4")
    return paths


# --- the paper's headline checks -------------------------------------------------------
@dataclass
class Headline:
    """The paper's findings (V-A) checked on one aware controller against the baseline."""

    aware: str
    baseline: str
    n_grasps: int
    g_end: int
    g_half: int
    eps_half_aware: float
    eps_end_base: float
    eps_beats: bool
    eps_beats_test: dict[str, float]
    omega_end_base: float
    omega_reach: int | None
    early: list[dict[str, float]]
    early_identical: bool | None
    first_significant: int | None
    end: dict[str, dict[str, float]]
    eps_floor: dict[str, float]


def headline(res: Results, aware: str, baseline: str | None = None) -> Headline:
    """Checks of "after g_half grasps the aware controller beats the baseline after g_end"
    (eps; the paper: 10 vs 20), "its omega reaches the baseline's at g_end after k grasps"
    (paper: 6-7), "eps nearly identical for the first 4 grasps" (no paired t-test with
    p < 0.05), and the paired tests at g_end. g_end = min(20, grasps), g_half = g_end // 2.
    """
    g_end = min(20, res.n_grasps)
    g_half = max(1, g_end // 2)
    baseline = baseline or res.baseline
    A, B = res.values["eps"][aware], res.values["eps"][baseline]
    oA, oB = res.values["omega"][aware], res.values["omega"][baseline]
    _, eps_half_aware, _ = mean_se(A[:, g_half - 1])
    _, eps_end_base, _ = mean_se(B[:, g_end - 1])
    _, omega_end_base, _ = mean_se(oB[:, g_end - 1])
    omega_reach = None
    for g in range(1, res.n_grasps + 1):
        if mean_se(oA[:, g - 1])[1] <= omega_end_base:
            omega_reach = g
            break
    early = [{"grasp": g, **paired(A[:, g - 1], B[:, g - 1])} for g in range(1, min(4, g_end) + 1)]
    early_identical: bool | None = all(not (e["p_ttest"] < SIGNIFICANCE) for e in early)
    if any(math.isnan(e["p_ttest"]) for e in early):
        early_identical = None  # fewer than 2 pairs (or no differences to test): no verdict
    first_significant = None
    for g in range(1, res.n_grasps + 1):
        p = paired(A[:, g - 1], B[:, g - 1])
        if p["p_ttest"] < SIGNIFICANCE and p["mean_diff"] < 0:
            first_significant = g
            break
    floor = {c: float(np.nanmin([mean_se(res.values["eps"][c][:, g])[1]
                                 for g in range(res.n_grasps)]))
             for c in (baseline, aware)}
    return Headline(
        aware=aware, baseline=baseline, n_grasps=res.n_grasps, g_end=g_end, g_half=g_half,
        eps_half_aware=eps_half_aware, eps_end_base=eps_end_base,
        eps_beats=bool(eps_half_aware < eps_end_base),
        eps_beats_test=paired(A[:, g_half - 1], B[:, g_end - 1]),
        omega_end_base=omega_end_base, omega_reach=omega_reach, early=early,
        early_identical=early_identical, first_significant=first_significant,
        end={m: paired(res.values[m][aware][:, g_end - 1],
                       res.values[m][baseline][:, g_end - 1]) for m in METRICS},
        eps_floor=floor)


def oracle_gap_rows(res: Results, grasps: tuple[int, ...] = (5, 10, 20)
                    ) -> list[dict[str, Any]]:
    """Where each controller lies between naive-bias (0) and the oracle (1): the share of the
    mean-eps gap it closes, (eps_naive-bias - eps_c) / (eps_naive-bias - eps_oracle), at the
    given grasps, on the samples every controller finished. [] without both controllers."""
    from uagrasp.experiments.controllers import ORACLE

    if ORACLE not in res.controllers or "naive-bias" not in res.controllers:
        return []
    eps = res.values["eps"]
    ok = np.all([np.isfinite(eps[c]).all(axis=1) for c in res.controllers], axis=0)
    out = []
    for c in res.controllers:
        row: dict[str, Any] = {"controller": c, "n": int(ok.sum())}
        for g in grasps:
            if g > res.n_grasps:
                continue
            mean = {k: float(np.mean(eps[k][ok, g - 1])) for k in (c, "naive-bias", ORACLE)}
            gap = mean["naive-bias"] - mean[ORACLE]
            row[f"eps @{g}"] = mean[c]
            row[f"gap closed @{g}"] = ((mean["naive-bias"] - mean[c]) / gap
                                       if abs(gap) > 1e-12 else float("nan"))
        out.append(row)
    return out


def _oracle_md(rows: list[dict[str, Any]]) -> list[str]:
    if not rows:
        return []
    keys = [k for k in rows[0] if k not in ("controller", "n")]
    lines = ["## Between naive-bias and the oracle", "",
             f"The oracle reads the truth (experiments.controllers.Oracle): of its candidate "
             f"plans it keeps the one whose update gives the lowest eps. Share of the mean-eps "
             f"gap naive-bias -> oracle each controller closes (0: naive-bias, 1: the oracle), "
             f"on the {rows[0]['n']} samples every controller finished.", "",
             "| controller | " + " | ".join(keys) + " |", "|---|" + "---|" * len(keys)]
    for r in rows:
        cells = [(f"{100 * r[k]:.0f} %" if k.startswith("gap") else f"{r[k]:.3f}") for k in keys]
        lines.append(f"| {r['controller']} | " + " | ".join(cells) + " |")
    return lines + [""]


def _grasps(n: int) -> str:
    return f"{n} grasp" + ("" if n == 1 else "s")


def _yes(flag: bool | None) -> str:
    if flag is None:
        return "**n/a** (fewer than 2 pairs)"
    return "**yes**" if flag else "**no**"


def _headline_md(h: Headline) -> list[str]:
    A, B = h.aware, h.baseline
    t = h.eps_beats_test
    lines = [f"### {A} vs {B}", ""]
    paper = " (the paper: 10 vs 20)" if (h.g_half, h.g_end) == (10, 20) else \
        f" (the paper compares 10 vs 20; this experiment has {h.g_end} grasps)"
    lines.append(
        f"- Does {A} after {_grasps(h.g_half)} beat {B} after {_grasps(h.g_end)} (eps){paper}? "
        f"{_yes(h.eps_beats)}: mean eps {_num(h.eps_half_aware)} vs {_num(h.eps_end_base)} "
        f"(paired difference {_num(t['mean_diff'])} ± {_num(t['se_diff'])}, "
        f"n = {t['n_pairs']}, t-test p = {_p(t['p_ttest'])}, Wilcoxon p = {_p(t['p_wilcoxon'])}).")
    reach = (f"after **{_grasps(h.omega_reach)}**"
             if h.omega_reach is not None else f"**not within {h.n_grasps} grasps**")
    lines.append(f"- After how many grasps does {A}'s omega reach {B}'s at grasp {h.g_end} "
                 f"({_num(h.omega_end_base, 4)})? {reach} (the paper: 6-7).")
    early = "; ".join(f"grasp {e['grasp']}: {_num(e['mean_diff'])} ± {_num(e['se_diff'])}, "
                      f"p = {_p(e['p_ttest'])}" for e in h.early)
    first = (f"the first grasp where {A} is significantly better (p < {SIGNIFICANCE}) is "
             f"{h.first_significant}" if h.first_significant is not None else
             f"{A} is never significantly better (p < {SIGNIFICANCE})")
    lines.append(f"- Is eps nearly identical for the first {len(h.early)} grasps (no paired "
                 f"t-test with p < {SIGNIFICANCE})? {_yes(h.early_identical)}: {early}; "
                 f"{first} (the paper: they separate after 4-5 grasps).")
    for m in METRICS:
        e = h.end[m]
        lines.append(f"- Paired {m} at grasp {h.g_end} ({A} - {B}): {_num(e['mean_diff'], 4)} "
                     f"± {_num(e['se_diff'], 4)} (n = {e['n_pairs']}), t-test p = "
                     f"{_p(e['p_ttest'])}, Wilcoxon p = {_p(e['p_wilcoxon'])}.")
    floor = ", ".join(f"{c} {_num(v)}" for c, v in h.eps_floor.items())
    lines.append(f"- Lowest mean eps over the grasps: {floor} (the paper: it stays above about "
                 f"0.2, the table keeps the hand from below).")
    return lines + [""]


def _object_tables(res: Results) -> list[str]:
    grasps = [g for g in TABLE_GRASPS if g <= res.n_grasps]
    if res.n_grasps not in grasps:
        grasps.append(res.n_grasps)
    objects = sorted(set(res.objects.values()))
    lines = []
    flags = []
    for obj in objects:
        hull = _convexity(obj)
        if hull is not None and hull < 0.95:
            flags.append(f"- **{obj} is non-convex** (volume {100 * hull:.0f} % of its convex "
                         "hull): "
                         "the smooth belief fills its concavities, which eps counts as "
                         "overestimation (eps can exceed 1); read IoU and Chamfer for it.")
    if flags:
        lines += flags + [""]
    for m in [m for m in (*METRICS, *EXTRA_METRICS) if m in res.values]:
        lines += [f"Mean {m} (n runs) at grasps {', '.join(map(str, grasps))}:", "",
                  "| object | controller | " + " | ".join(f"grasp {g}" for g in grasps) + " |",
                  "|---|---|" + "---|" * len(grasps)]
        for obj in objects:
            rows = np.array([res.objects[s] == obj for s in res.samples])
            for c in res.controllers:
                cells = []
                for g in grasps:
                    n, mean, _ = mean_se(res.values[m][c][rows, g - 1])
                    cells.append(f"{_num(mean, 4)} ({n})")
                lines.append(f"| {obj} | {c} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def _convexity(name: str) -> float | None:
    """Volume / convex-hull volume of a built-in object or a mesh file; None if unreadable."""
    from uagrasp.experiments.scenes import convexity, object_shape

    try:
        return convexity(object_shape(name))
    except (InputError, OSError, ValueError):
        return None


def _timing_table(res: Results) -> list[str]:
    if not res.timings:
        return ["No timing columns in results.csv.", ""]
    phases = list(res.timings)
    lines = ["Median seconds per grasp, by phase (total = the sum of the phases of a grasp):", "",
             "| controller | " + " | ".join(phases) + " | total | grasps |",
             "|---|" + "---|" * (len(phases) + 2)]
    for c in res.controllers:
        cols = [res.timings[p][c].ravel() for p in phases]
        total = np.sum(cols, axis=0)
        n = int(np.sum(np.isfinite(total)))
        cells = [_num(float(np.nanmedian(x)), 3) if np.any(np.isfinite(x)) else "n/a"
                 for x in cols + [total]]
        lines.append(f"| {c} | " + " | ".join(cells) + f" | {n} |")
    return lines + [""]


DIRECTORY_LINE = "- Directory: `.` (this summary's folder; the paths below are relative to it)"
"""summary.md's line naming the experiment's folder: relative, as the summary moves with it."""


def summary_title(directory: Path) -> str:
    """summary.md's first line: the experiment named by its folder (never an absolute path,
    so that a summary reads the same wherever its folder is moved)."""
    return f"# Experiment summary: {Path(directory).resolve().name}"


def summary_markdown(res: Results, directory: Path, paths: dict[str, list[Path]],
                     errors: Sequence[dict[str, Any]] = (), manifest: dict | None = None) -> str:
    manifest = manifest or {}
    complete = {c: int(np.sum(~np.isnan(res.values["eps"][c][:, 0]))) for c in res.controllers}
    lines = [summary_title(directory), ""]
    lines += [DIRECTORY_LINE,
              f"- Samples with results: {len(res.samples)}; runs per controller: "
              + ", ".join(f"{c} {n}" for c, n in complete.items()),
              f"- Grasps per run: {res.n_grasps}; baselines: {', '.join(res.baselines)}; aware: "
              + (", ".join(res.aware) or "none"),
              f"- Failed runs: {len(errors)}" + (" (" + ", ".join(
                  f"{e.get('sample')}_{e.get('controller')}: {e.get('error')}" for e in errors[:10])
                  + (", ..." if len(errors) > 10 else "") + ")" if errors else ""),
              f"- Runs that stopped early (last values carried forward): {res.carried}"]
    if manifest:
        lines.append(f"- Seed: {manifest.get('seed')}; executor: {manifest.get('executor')}; "
                     f"started {manifest.get('started')}, finished {manifest.get('finished')}; "
                     f"git {(manifest.get('git') or {}).get('revision', 'n/a')}")
    lines.append("")
    lines += ["## Headline checks (paper V-A)", ""]
    if not res.comparisons:
        lines += ["Only one controller: nothing to compare.", ""]
    for c, b in res.comparisons:
        lines += _headline_md(headline(res, c, b))
    lines += ["## Figures", "",
              ("Fig. 4: (a) eps and (b) omega per grasp, mean ± 1 standard error; (c), (d) mean "
               "paired difference (aware - baseline, per sample) ± 1 standard error."), ""]
    for key in ("fig4", "a", "b", "c", "d"):
        for p in paths.get(key, []):
            lines.append(f"- `{p.relative_to(directory)}`")
    lines += ["- `paired_tests.csv`: paired t-test and Wilcoxon signed-rank test per grasp", ""]
    lines += _oracle_md(oracle_gap_rows(res))
    lines += ["## Per object", ""] + _object_tables(res)
    lines += _diagnosis_md(diagnosis_rows(directory / "results.csv", *_knots(directory)))
    lines += _coverage_md(coverage_rows(directory / "results.csv"))
    lines += attempts_md(directory / "results.csv", manifest.get("grasps"))  # outcome.lift
    lines += gain_md(directory / "results.csv")  # explore-study: the prediction's ranking
    lines += sensing_md(directory / "results.csv")  # sensing.model: where the pads touched
    lines += ["## Timing", ""] + _timing_table(res)
    if manifest.get("elapsed") and manifest.get("runs", {}).get("finished"):
        runs = manifest["runs"]["finished"]
        lines += [(f"Last session: {runs} runs in {manifest['elapsed']:.1f} s "
                   f"({runs * res.n_grasps / manifest['elapsed']:.2f} grasps/s)."), ""]
    return "\n".join(lines)


@dataclass
class Report:
    summary: Path
    paired_tests: Path
    figures: dict[str, list[Path]]


def make_report(directory: str | Path, rebuild: bool = True) -> Report:
    """Write figures/, paired_tests.csv and summary.md of an experiment directory.

    With ``rebuild`` and a runs/ directory, results.csv is first rebuilt from the run records.

    Raises:
        InputError: no results.csv (and no runs/), or a malformed one.
    """
    directory = Path(directory)
    store = ExperimentStore(directory)
    manifest = store.read_manifest()
    if rebuild and store.runs_dir.is_dir():
        store.write_results(manifest.get("config_digest"))
    if manifest.get("design") == "grasp":  # the exploit experiment: Fig. 5 and McNemar
        from uagrasp.experiments.grasp_report import make_grasp_report

        g_summary, g_tests, g_fig = make_grasp_report(directory)
        return Report(g_summary, g_tests, {"fig5": g_fig})
    if not store.results_path.is_file():
        raise InputError(f"{directory}: no results.csv and no runs/ (not an experiment directory)")
    res = load_results(store.results_path)
    errors = store.error_records()
    if not res.samples:
        text = (f"{summary_title(directory)}\n\nNo finished runs"
                f" ({len(errors)} failed; see runs/*.error.json).\n")
        return Report(atomic_write_text(directory / "summary.md", text),
                      _write_csv(directory / "paired_tests.csv", [], _TEST_COLUMNS), {})
    paths = figures(res, directory / "figures")
    tests = [r for m in METRICS for r in difference_rows(res, m)]
    tests_path = _write_csv(directory / "paired_tests.csv", tests, _TEST_COLUMNS)
    summary = atomic_write_text(directory / "summary.md",
                                summary_markdown(res, directory, paths, errors, manifest))
    return Report(summary, tests_path, paths)


_TEST_COLUMNS = ("metric", "grasp", "controller", "baseline", "n_pairs", "mean_diff", "se_diff",
                 "t", "p_ttest", "w", "p_wilcoxon")

__all__ = [
    "BASELINES",
    "DIAGNOSIS_COLUMNS",
    "EXTRA_METRICS",
    "METRICS",
    "PHASES",
    "Report",
    "Results",
    "coverage_rows",
    "curve_rows",
    "diagnosis_rows",
    "difference_rows",
    "figures",
    "headline",
    "load_results",
    "make_report",
    "mean_se",
    "oracle_gap_rows",
    "paired",
    "summary_markdown",
]
