"""Time per grasp of the profiles, measured in the same run (issues 23 and 31).

The same samples, controllers and grasps under each profile, interleaved run by run in one
process (so that the machine's load falls on all alike): the median seconds per grasp of each
phase and of their sum, per profile and controller, and the ratios of the medians:

- "best-k1": profile best with one plan per grasp (loop.candidate_plans = 1), the best profile
  before issue 31; "best": profile best, whose explore chooses among K = 4 candidates by
  predicted information gain and whose naive-bias takes one of its K at random.
- Target (issue 31): the median time per grasp of "best" <= 2x "best-k1"'s, per controller
  and over both. (Issue 23's target, "best-k1" <= 1.5x "paper", is reported beside it.)

Writes benchmarks/out/bench_profiles.json and prints it. Run from the repository root:
    .venv/bin/python benchmarks/bench_profiles.py [--quick] [--samples 4 --grasps 10]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # before numpy is imported

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from uagrasp.experiments.loop import run_episode
from uagrasp.experiments.runner import machine_info, package_versions
from uagrasp.experiments.scenes import sample_scene
from uagrasp.experiments.settings import load_settings, profile_settings
from uagrasp.experiments.worker import home_robot, worker_robot

PHASES = ("plan", "play", "close", "update", "metrics")
PROFILES = {"paper": ("paper", []), "best-k1": ("best", ["loop.candidate_plans=1"]),
            "best": ("best", [])}
"""name -> (bundled profile, --set overrides on it)."""
TARGET_RATIO = 2.0  # best / best-k1 (issue 31)
TARGET_RATIO_K1 = 1.5  # best-k1 / paper (issue 23)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--grasps", type=int, default=10)
    ap.add_argument("--controllers", default="naive-bias,explore")
    ap.add_argument("--quick", action="store_true", help="2 samples x 3 grasps")
    a = ap.parse_args()
    samples, grasps = (2, 3) if a.quick else (a.samples, a.grasps)
    controllers = a.controllers.split(",")
    settings = {name: load_settings(None, [f"loop.grasps={grasps}", *extra],
                                    profile_settings(profile))
                for name, (profile, extra) in PROFILES.items()}
    robot = worker_robot(settings["paper"].robot.preset)
    times: dict[str, dict[str, dict[str, list[float]]]] = {
        p: {c: {k: [] for k in (*PHASES, "grasp")} for c in controllers} for p in PROFILES}
    for sample in range(samples):
        for c in controllers:
            for p in PROFILES:
                s = settings[p]
                scene = sample_scene(s.scene, sample, 0,
                                     robot=home_robot(s.robot.preset, s.loop.home),
                                     clearance=s.loop.contact_tolerance)
                for r in run_episode(s, scene, c, seed=0, robot=robot).records:
                    phase = {k: float(getattr(r, f"t_{k}")) for k in PHASES}
                    for k, v in phase.items():
                        times[p][c][k].append(v)
                    times[p][c]["grasp"].append(sum(phase.values()))
    med = {p: {c: {k: float(np.median(v)) for k, v in times[p][c].items()} for c in controllers}
           for p in PROFILES}
    overall = {p: float(np.median([t for c in controllers for t in times[p][c]["grasp"]]))
               for p in PROFILES}
    ratio = overall["best"] / overall["best-k1"]
    per_controller = {c: med["best"][c]["grasp"] / med["best-k1"][c]["grasp"]
                      for c in controllers}
    ratio_k1 = overall["best-k1"] / overall["paper"]
    out = {"samples": samples, "grasps": grasps, "controllers": controllers,
           "median_s": med, "median_grasp_s": overall,
           "ratio_best_best_k1": ratio, "ratio_best_best_k1_per_controller": per_controller,
           "target_ratio": TARGET_RATIO,
           "meets_target": bool(ratio <= TARGET_RATIO
                                and all(r <= TARGET_RATIO for r in per_controller.values())),
           "ratio_best_k1_paper": ratio_k1, "target_ratio_k1": TARGET_RATIO_K1,
           "meets_target_k1": bool(ratio_k1 <= TARGET_RATIO_K1),
           "machine": machine_info(), "versions": package_versions()}
    path = ROOT / "benchmarks" / "out" / "bench_profiles.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps({k: out[k] for k in ("median_grasp_s", "ratio_best_best_k1",
                                          "ratio_best_best_k1_per_controller", "meets_target",
                                          "ratio_best_k1_paper")}, indent=2))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
