"""The report, on a synthetic results.csv whose answers are known by construction.

The Fig. 4 numbers are recomputed here directly from results.csv with numpy (forward-filling the
run that stopped early, leaving out the missing run) and must equal the report's CSVs.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from uagrasp.errors import InputError
from uagrasp.experiments.report import load_results, make_report, mean_se, paired
from uagrasp.experiments.store import RECORD_FIELDS, TIMING_FIELDS

G = 20
N = 8
OBJECTS = ("small", "long", "big")
PHASES = ("plan", "play", "close", "update", "metrics")


def _curves(s: int, g: np.ndarray, rng: np.random.Generator) -> dict[str, dict[str, np.ndarray]]:
    offset = 0.02 * rng.standard_normal()  # shared by both controllers of a sample: paired
    naive = 0.4 + 0.55 * np.exp(-(g - 1) / 2.5) + offset
    # Identical but for +-0.003 for 4 grasps, then the aware controller keeps improving.
    explore = np.where(g <= 4, naive + 0.003 * (-1) ** s, naive - 0.02 * (g - 4))
    scale = 1.0 + 0.1 * rng.standard_normal()
    return {"naive": {"eps": naive, "omega": scale * (0.02 + 0.1 * np.exp(-(g - 1) / 4))},
            "explore": {"eps": explore, "omega": scale * (0.01 + 0.1 * np.exp(-(g - 1) / 2.2))}}


def write_synthetic(path: Path, swap: bool = False) -> None:
    """8 samples x 2 controllers x 20 grasps; explore of sample 7 failed (no rows); naive of
    sample 6 stopped after 15 grasps. ``swap`` exchanges the controllers' names."""
    rng = np.random.default_rng(7)
    g = np.arange(1, G + 1)
    columns = ["sample", "object", "controller", *RECORD_FIELDS, *TIMING_FIELDS]
    rows = []
    for s in range(N):
        curves = _curves(s, g, rng)
        for c in ("naive", "explore"):
            name = {"naive": "explore", "explore": "naive"}[c] if swap else c
            if (s, c) == (7, "explore"):
                continue
            last = 15 if (s, c) == (6, "naive") else G
            for k in range(last):
                row = {f: 0 for f in RECORD_FIELDS}
                row.update(sample=s, object=OBJECTS[s % 3], controller=name, grasp=k + 1,
                           eps=curves[c]["eps"][k], omega=curves[c]["omega"][k],
                           bodies="sdh_palm", plan_status="converged")
                for p in PHASES:
                    row[f"t_{p}"] = float(rng.uniform(0.01, 0.3))
                rows.append(row)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        w.writerows(rows)


def direct(path: Path) -> dict[str, dict[str, np.ndarray]]:
    """{metric: {controller: (N, G)}} from the CSV with numpy, NaN for a missing run, a stopped
    run's last value carried forward."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    out = {m: {c: np.full((N, G), np.nan) for c in ("naive", "explore")} for m in ("eps", "omega")}
    for r in rows:
        for m in out:
            out[m][r["controller"]][int(r["sample"]), int(r["grasp"]) - 1] = float(r[m])
    for per_controller in out.values():
        for x in per_controller.values():
            for i in range(N):
                ok = np.flatnonzero(~np.isnan(x[i]))
                if len(ok):
                    x[i, ok[-1] + 1:] = x[i, ok[-1]]
    return out


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("report")
    write_synthetic(d / "results.csv")
    make_report(d)
    return d


@pytest.mark.parametrize("metric,panel", [("eps", "a"), ("omega", "b")])
def test_curves_equal_numpy(report_dir: Path, metric: str, panel: str) -> None:
    x = direct(report_dir / "results.csv")[metric]
    rows = read_csv(report_dir / "figures" / f"fig4{panel}_{metric}.csv")
    assert len(rows) == 2 * G
    for r in rows:
        col = x[r["controller"]][:, int(r["grasp"]) - 1]
        col = col[~np.isnan(col)]
        assert int(r["n"]) == len(col) == (7 if r["controller"] == "explore" else 8)
        assert float(r["mean"]) == pytest.approx(np.mean(col), rel=1e-12, abs=1e-15)
        assert float(r["se"]) == pytest.approx(np.std(col, ddof=1) / np.sqrt(len(col)),
                                               rel=1e-12)


@pytest.mark.filterwarnings("ignore:Precision loss:RuntimeWarning")  # constant differences
@pytest.mark.parametrize("metric,panel", [("eps", "c"), ("omega", "d")])
def test_paired_differences_equal_numpy(report_dir: Path, metric: str, panel: str) -> None:
    x = direct(report_dir / "results.csv")[metric]
    rows = read_csv(report_dir / "figures" / f"fig4{panel}_{metric}_diff.csv")
    tests = {(r["metric"], int(r["grasp"])): r for r in read_csv(report_dir / "paired_tests.csv")}
    assert len(rows) == G
    for r in rows:
        k = int(r["grasp"]) - 1
        a, b = x["explore"][:, k], x["naive"][:, k]
        ok = ~np.isnan(a) & ~np.isnan(b)
        d = a[ok] - b[ok]
        assert r["controller"] == "explore" and r["baseline"] == "naive"
        assert int(r["n_pairs"]) == len(d) == 7
        assert float(r["mean_diff"]) == pytest.approx(np.mean(d), rel=1e-9, abs=1e-15)
        assert float(r["se_diff"]) == pytest.approx(np.std(d, ddof=1) / np.sqrt(len(d)),
                                                    rel=1e-9)
        t = tests[(metric, k + 1)]
        assert float(t["p_ttest"]) == pytest.approx(stats.ttest_rel(a[ok], b[ok]).pvalue,
                                                    rel=1e-9)
        assert float(t["p_wilcoxon"]) == pytest.approx(stats.wilcoxon(a[ok], b[ok]).pvalue,
                                                       rel=1e-9)


def test_figure_files(report_dir: Path) -> None:
    figs = report_dir / "figures"
    for stem in ("fig4", "fig4a_eps", "fig4b_omega", "fig4c_eps_diff", "fig4d_omega_diff"):
        assert (figs / f"{stem}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        svg = (figs / f"{stem}.svg").read_text()
        assert "<svg" in svg and "</svg>" in svg
    # The SVG is reproducible (fixed hash salt, no date).
    before = (figs / "fig4.svg").read_bytes()
    make_report(report_dir)
    assert (figs / "fig4.svg").read_bytes() == before


def test_summary_states_the_headline_checks(report_dir: Path) -> None:
    text = (report_dir / "summary.md").read_text()
    x = direct(report_dir / "results.csv")
    eps_aware_10 = np.nanmean(x["eps"]["explore"][:, 9])
    eps_naive_20 = np.nanmean(x["eps"]["naive"][:, 19])
    assert eps_aware_10 < eps_naive_20  # by construction
    assert ("Does explore after 10 grasps beat naive after 20 grasps (eps) (the paper: 10 vs "
            "20)? **yes**") in text
    assert f"mean eps {eps_aware_10:.3f} vs {eps_naive_20:.3f}" in text
    omega_naive_20 = np.nanmean(x["omega"]["naive"][:, 19])
    reach = next(g + 1 for g in range(G)
                 if np.nanmean(x["omega"]["explore"][:, g]) <= omega_naive_20)
    assert reach == 6  # by construction
    assert f"naive's at grasp 20 ({omega_naive_20:.4f})? after **{reach} grasps**" in text
    assert "nearly identical for the first 4 grasps (no paired t-test with p < 0.05)? **yes**" \
        in text
    for m in ("eps", "omega"):
        a, b = x[m]["explore"][:7, 19], x[m]["naive"][:7, 19]
        p = stats.ttest_rel(a, b).pvalue
        line = next(ln for ln in text.splitlines() if ln.startswith(f"- Paired {m} at grasp 20"))
        assert (f"{p:.2e}" if p < 1e-3 else f"{p:.3f}") in line and "Wilcoxon p" in line
    assert "| object | controller | grasp 1 | grasp 5 | grasp 10 | grasp 20 |" in text
    for obj in OBJECTS:
        assert f"| {obj} | naive |" in text and f"| {obj} | explore |" in text
    assert "Runs that stopped early (last values carried forward): 1" in text
    assert "## Timing" in text and "| controller | plan | play | close | update | metrics |" in text
    t_plan = [float(r["t_plan"]) for r in read_csv(report_dir / "results.csv")
              if r["controller"] == "naive"]
    assert f"| naive | {np.median(t_plan):.3f} |" in text


def test_headline_checks_can_fail(tmp_path: Path) -> None:
    write_synthetic(tmp_path / "results.csv", swap=True)
    make_report(tmp_path)
    text = (tmp_path / "summary.md").read_text()
    assert "beat naive after 20 grasps (eps) (the paper: 10 vs 20)? **no**" in text
    assert "? **not within 20 grasps**" in text


def test_per_object_table_numbers(report_dir: Path) -> None:
    x = direct(report_dir / "results.csv")
    text = (report_dir / "summary.md").read_text()
    big = np.array([OBJECTS[s % 3] == "big" for s in range(N)])
    col = x["eps"]["explore"][big, 4]
    col = col[~np.isnan(col)]
    line = next(ln for ln in text.splitlines() if ln.startswith("| big | explore |"))
    assert f"{np.mean(col):.4f} ({len(col)})" in line


def test_paired_statistics_edge_cases() -> None:
    same = np.array([0.3, 0.5, 0.7])
    p = paired(same, same.copy())
    assert p["n_pairs"] == 3 and p["mean_diff"] == 0.0 and p["p_ttest"] == 1.0
    assert p["p_wilcoxon"] == 1.0
    one = paired(np.array([1.0, np.nan]), np.array([0.5, 0.2]))
    assert one["n_pairs"] == 1 and one["mean_diff"] == 0.5 and math.isnan(one["p_ttest"])
    some_zero = paired(np.array([1.0, 2.0, 3.0, 4.0, 5.0]), np.array([1.0, 1.5, 2.0, 2.5, 3.5]))
    assert 0.0 < some_zero["p_wilcoxon"] <= 1.0 and 0.0 < some_zero["p_ttest"] < 1.0
    assert mean_se(np.array([2.0]))[:2] == (1, 2.0) and math.isnan(mean_se(np.array([2.0]))[2])


def test_bad_results_files(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="not an experiment directory"):
        make_report(tmp_path)
    (tmp_path / "results.csv").write_text("sample,controller,grasp\n0,naive,1\n")
    with pytest.raises(InputError, match=r"missing column\(s\) \['eps', 'omega'\]"):
        load_results(tmp_path / "results.csv")


def test_the_fair_baseline_is_reported_beside_naive(tmp_path: Path) -> None:
    """With naive-bias in the run, every aware controller is compared with naive and with
    naive-bias, and naive-bias with naive; the diagnosis section reads the contact columns."""
    src = tmp_path / "src.csv"
    write_synthetic(src)
    with open(src, newline="") as f:
        rows = list(csv.DictReader(f))
    fields = list(rows[0])
    extra = []
    for r in rows:
        if r["controller"] == "naive":
            b = dict(r, controller="naive-bias", eps=str(float(r["eps"]) - 0.01),
                     side_contacts="1", n_observations="1", first_touch="12.5")
            extra.append(b)
    (tmp_path / "exp").mkdir()
    with open(tmp_path / "exp" / "results.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows + extra)
    res = load_results(tmp_path / "exp" / "results.csv")
    assert res.baselines == ["naive", "naive-bias"] and res.aware == ["explore"]
    assert res.comparisons == [("explore", "naive"), ("explore", "naive-bias"),
                               ("naive-bias", "naive")]
    make_report(tmp_path / "exp")
    text = (tmp_path / "exp" / "summary.md").read_text()
    for head in ("### explore vs naive\n", "### explore vs naive-bias", "### naive-bias vs naive"):
        assert head in text, head
    assert "## Where the contacts land (diagnosis)" in text
    diag = text.split("## Where the contacts land (diagnosis)")[1]
    row = next(line for line in diag.splitlines() if line.startswith("| top / side / bottom"))
    # naive-bias: every grasp one side contact; the synthetic naive and explore have none
    assert "0 % / 100 % / 0 %" in row
    with open(tmp_path / "exp" / "paired_tests.csv", newline="") as f:
        pairs = {(r["controller"], r["baseline"]) for r in csv.DictReader(f)}
    assert pairs == set(res.comparisons)
