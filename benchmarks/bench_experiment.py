"""Speed of the experiment: per-grasp time by phase, sweep throughput, and the full projection.

Runs a short paired sweep with the real runner (default: 4 samples x naive, explore x 5 grasps,
default settings otherwise, a process pool of 2 spawned workers, one BLAS thread each) and
reads its results.csv and run records. Reports

- per grasp: the median seconds of each phase (plan, play, close, update, metrics) and of their
  sum, per controller and overall;
- throughput: grasps per second of wall time with the pool (including worker start-up) and per
  busy worker-second;
- the projection for the paper's experiment (200 pairs x 20 grasps = 8000 grasps on 2 cores):
  the per-grasp cost may grow with the belief (more contacts), so the mean time of grasp g is
  fitted as a + b g on the short sweep and extrapolated to g = 1..20 (never below the measured
  mean: the projection is conservative). Wall times include whatever else
  runs on the machine (load averages are recorded); the projection from the workers' CPU
  seconds is what 2 idle cores would take.

Targets: full experiment <= 30 min on 2 cores, median grasp <= 0.4 s. Writes
benchmarks/out/bench_experiment.json and prints it. Run from the repository root:
    .venv/bin/python benchmarks/bench_experiment.py [--quick] [--samples 4 --grasps 5 --workers 2]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # before numpy is imported

import argparse
import csv
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from uagrasp.experiments.runner import machine_info, package_versions, run_sweep
from uagrasp.experiments.settings import load_settings
from uagrasp.experiments.store import ExperimentStore

PHASES = ("plan", "play", "close", "update", "metrics")
FULL_PAIRS, FULL_GRASPS, FULL_CORES = 200, 20, 2
TARGETS = {"full_experiment_min": 30.0, "median_grasp_s": 0.4}


def _median(x: list[float]) -> float:
    return float(np.median(x)) if x else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--grasps", type=int, default=5)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="2 samples x 3 grasps (a smoke run)")
    ap.add_argument("--set", action="append", default=[], dest="overrides",
                    help="extra settings, e.g. --set loop.backend=proxsuite-sparse")
    ap.add_argument("--keep", metavar="DIR", help="write the sweep here instead of a temp dir")
    args = ap.parse_args()
    if args.quick:
        args.samples, args.grasps = 2, 3
    settings = load_settings(None, [f"loop.grasps={args.grasps}", *args.overrides])
    controllers = ("naive", "explore")

    with tempfile.TemporaryDirectory(prefix="bench-experiment-") as tmp:
        out = Path(args.keep) if args.keep else Path(tmp)
        load_before = os.getloadavg()
        t0 = time.perf_counter()
        result = run_sweep(settings, out, samples=args.samples, controllers=controllers,
                           workers=args.workers, progress=False,
                           command=["bench_experiment.py", *sys.argv[1:]])
        wall = time.perf_counter() - t0
        if result.finished == 0:
            raise SystemExit(f"every benchmark run failed: {result.failed}")
        with open(out / "results.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        records = ExperimentStore(out).run_records()
        run_elapsed = [float(r["elapsed"]) for r in records]
        run_cpu = [float(r["cpu"]) for r in records]

    def phase_medians(sel: list[dict]) -> dict[str, float]:
        med = {p: _median([float(r[f"t_{p}"]) for r in sel]) for p in PHASES}
        med["total"] = _median([sum(float(r[f"t_{p}"]) for p in PHASES) for r in sel])
        return med

    totals = [sum(float(r[f"t_{p}"]) for p in PHASES) for r in rows]
    per_grasp = {
        "median_s": phase_medians(rows),
        "mean_total_s": float(np.mean(totals)),
        "p90_total_s": float(np.percentile(totals, 90)),
        "by_controller_median_s": {c: phase_medians([r for r in rows if r["controller"] == c])
                                   for c in controllers},
    }
    g = np.array([int(r["grasp"]) for r in rows])
    tot = np.array(totals)
    by_grasp = [float(tot[g == k].mean()) for k in range(1, args.grasps + 1)]
    if args.grasps >= 2:
        b, a = np.polyfit(np.arange(1, args.grasps + 1), by_grasp, 1)
    else:
        a, b = by_grasp[0], 0.0
    # A short sweep's trend is noisy: never project below the measured mean (conservative).
    mean_trend = float(a + b * np.mean(np.arange(1, FULL_GRASPS + 1)))
    mean_full = max(mean_trend, float(np.mean(by_grasp)))
    n_grasps = len(rows)
    # Time a run spends outside the five phases (scene, robot, GP set-up, record): a factor.
    overhead = float(sum(run_elapsed) / max(float(tot.sum()), 1e-12))
    startup = max(0.0, wall - sum(run_elapsed) / max(1, min(args.workers, len(run_elapsed))))
    full_grasps = FULL_PAIRS * 2 * FULL_GRASPS
    projected_s = full_grasps * max(mean_full, 0.0) * overhead / FULL_CORES + startup
    flat_s = full_grasps * float(np.mean(totals)) * overhead / FULL_CORES + startup
    # CPU seconds do not grow when other processes share the cores: the projection on 2 idle
    # cores (trend-corrected like the wall-time one).
    cpu_per_grasp = sum(run_cpu) / n_grasps
    cpu_full_s = full_grasps * cpu_per_grasp * (mean_full / max(float(np.mean(totals)), 1e-12)) \
        / FULL_CORES
    report = {
        "benchmark": "experiment",
        "sweep": {"samples": args.samples, "controllers": list(controllers),
                  "grasps": args.grasps, "workers": args.workers, "executor": result.executor,
                  "runs": result.total,
                  "failed_runs": [f"{k.name}: {m}" for k, m in result.failed],
                  "grasps_total": n_grasps, "wall_s": wall,
                  "grasps_per_s": n_grasps / wall,
                  "grasps_per_busy_worker_s": n_grasps / max(sum(run_elapsed), 1e-12),
                  "cpu_s_per_run_median": _median(run_cpu),
                  "wall_s_per_run_median": _median(run_elapsed),
                  "worker_startup_s_estimate": startup,
                  "run_overhead_factor": overhead,
                  "settings_overrides": args.overrides},
        "per_grasp": per_grasp,
        "mean_total_s_by_grasp": by_grasp,
        "projection_full_experiment": {
            "pairs": FULL_PAIRS, "grasps": FULL_GRASPS, "cores": FULL_CORES,
            "grasps_total": full_grasps,
            "trend_mean_grasp_s": {"a": float(a), "b_per_grasp": float(b),
                                   "mean_over_20": mean_trend},
            "projected_mean_grasp_s": mean_full,
            "minutes": projected_s / 60.0,
            "minutes_if_cost_stayed_flat": flat_s / 60.0,
            "cpu_s_per_grasp": cpu_per_grasp,
            "minutes_from_cpu_time_on_idle_cores": cpu_full_s / 60.0,
        },
        "targets": TARGETS,
        "meets_targets": {
            "median_grasp_s": per_grasp["median_s"]["total"] <= TARGETS["median_grasp_s"],
            "full_experiment_min": projected_s / 60.0 <= TARGETS["full_experiment_min"],
        },
        "load_average_before": list(load_before),
        "load_average_after": list(os.getloadavg()),
        "machine": machine_info(),
        "versions": {k: v for k, v in package_versions().items()
                     if k in ("numpy", "scipy", "pin", "coal", "proxsuite", "uagrasp")},
    }
    path = ROOT / "benchmarks" / "out" / "bench_experiment.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(report, indent=2)
    path.write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
