"""Benchmark of the MuJoCo lift test (robot/lift.py): one lift test of a hand-placed Schunk SDH
grasp on each of the paper's objects ("small", "long", "big"), the model build (the scene's
MJCF compiled; the robot's part is written once per Robot and cached) and the simulation
(squeeze, lift, hold: 2.4 s simulated at a 2 ms step) timed separately. Issue 30's target: a
median of at most 0.15 s per grasp, build and simulation together.

The grasps are the tests' (tests/robot/test_lift.py: IK over the object, then World.close);
finding them is not timed. Writes benchmarks/out/bench_lift.json and prints it. Medians over
repeats, milliseconds; the wall clock by default, or this process's CPU time (--clock cpu,
which on a loaded, shared machine excludes the time spent waiting for a core).

Run: .venv/bin/python benchmarks/bench_lift.py [--repeats 15] [--quick] [--clock cpu]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

from uagrasp.robot.lift import LiftScene
from uagrasp.robots import load_robot

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "tests" / "robot"))
from test_lift import SDH_GRASPS, sdh_grasp

OBJECTS = ("small", "long", "big")
TARGET_S = 0.15
CLOCK = {"wall": time.perf_counter, "cpu": time.process_time}


def bench_object(robot, name: str, repeats: int, clock) -> dict[str, object]:
    """Medians (ms) of the build, the simulation and their sum for one object's grasp."""
    spread, height, roll = SDH_GRASPS[name]
    obj, _, motion = sdh_grasp(robot, name, spread, height, roll)
    LiftScene(robot, obj).run(motion.q)  # warm up: the robot's MJCF, the shape's mesh data
    build, sim, lifted = [], [], []
    for _ in range(repeats):
        t0 = clock()
        scene = LiftScene(robot, obj)
        t1 = clock()
        result = scene.run(motion.q)
        t2 = clock()
        build.append(t1 - t0)
        sim.append(t2 - t1)
        lifted.append(result.lifted)
    total = np.add(build, sim)
    return {"build_ms": round(1e3 * float(np.median(build)), 2),
            "simulate_ms": round(1e3 * float(np.median(sim)), 2),
            "total_ms": round(1e3 * float(np.median(total)), 2),
            "total_max_ms": round(1e3 * float(np.max(total)), 2),
            "steps": round(scene.settings.duration / scene.settings.timestep),
            "lifted": all(lifted)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--quick", action="store_true", help="3 repeats (a smoke run)")
    ap.add_argument("--clock", choices=sorted(CLOCK), default="wall")
    args = ap.parse_args()
    repeats = 3 if args.quick else args.repeats
    clock = CLOCK[args.clock]
    load_at_start = round(os.getloadavg()[0], 2)
    robot = load_robot("schunk_sdh")
    results = {}
    for name in OBJECTS:
        results[name] = bench_object(robot, name, repeats, clock)
        print(f"{name}: {results[name]}", file=sys.stderr, flush=True)
    worst = max(r["total_ms"] for r in results.values())
    out = {
        "units": "milliseconds, median over repeats of one lift test (Schunk SDH)",
        "clock": args.clock,
        "load_average_1min_at_start": load_at_start,
        "machine": {"python": platform.python_version(), "numpy": np.__version__,
                    "mujoco": mujoco.__version__, "cpu_count": os.cpu_count()},
        "repeats": repeats,
        "lift": results,
        "target_s_per_grasp": TARGET_S,
        "targets_met": {f"{name} total <= {TARGET_S} s": r["total_ms"] <= 1e3 * TARGET_S
                        for name, r in results.items()},
        "worst_median_total_ms": worst,
    }
    out_dir = ROOT / "benchmarks" / "out"
    out_dir.mkdir(parents=True, exist_ok=True)
    text = json.dumps(out, indent=2)
    (out_dir / "bench_lift.json").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
