"""numba kernels against the compiled libraries they replace, and the presets' plans (issue 24).

In one process, interleaved (one batch of calls of each in turn, so that the machine's load
falls on all alike), by the wall clock and by this thread's CPU time, per robot preset:

- **distances** of the planner's collision models (self pairs, table pairs) over 21 knots
  home -> an IK goal, at the planner's margin: coal (the well-kept compiled library, hpp-fcl's
  successor, called per knot through ``ProximityModel.compute(state, within)``) against the
  batched ``compute_knots`` on the numpy path and on the compiled (numba) path;
- **kinematics** of the 21 knots: Pinocchio (compiled C++, ``Kinematics.state`` per knot:
  forward kinematics, frame placements, joint Jacobians, frame Jacobians) against
  ``Kinematics.batch`` on the numpy path and on the compiled path;
- **plans**: the explore grasp problem (T = 20, 50 contacts) of every preset on the compiled
  path, in turns: the Panda + Allegro's plan time over the Schunk's (target <= 1.5).

Also the kernels' first use in this process (``kernels.warm_up``, and whether numba compiled
them or loaded its cache). Writes benchmarks/out/bench_kernels.json and prints it.

    .venv/bin/python benchmarks/bench_kernels.py [--robots schunk_sdh,panda,panda_allegro]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_robot import MARGIN, TARGETS, _interleaved_clocks, ik, interleaved_plan_clocks

from uagrasp import kernels
from uagrasp.robot import Kinematics, ProximityModel, default_table
from uagrasp.robots import load_robot
from uagrasp.taskspace.tasks import KnotStates

OUT = Path(__file__).resolve().parent / "out" / "bench_kernels.json"


def _on(path: str, fn):
    """fn on the given kernel path (switching costs a global assignment)."""
    def call():
        kernels.set_kernels(path)
        return fn()
    return call


def _summary(t: dict, reference: str) -> dict:
    """Medians (us) by both clocks and the ratios to ``reference``."""
    out = {k: {"wall_us": v["wall"][0] * 1e6, "cpu_us": v["cpu"][0] * 1e6} for k, v in t.items()}
    for k in t:
        out[k]["cpu_over_" + reference] = t[k]["cpu"][0] / t[reference]["cpu"][0]
    return out


def preset_parts(name: str, repeats: int, calls: int) -> dict:
    robot = load_robot(name)
    kin = Kinematics(robot)
    q_goal = ik(kin, TARGETS.get(name, TARGETS["schunk_sdh"]), robot.home,
                frame=robot.hand.palm_center)
    Q = np.linspace(robot.home, q_goal, 21)
    states = [kin.state(q) for q in Q]
    batch = KnotStates.from_batch(kin.batch(Q))  # the planner's call reuses its placements
    out: dict = {"nv": robot.nv}
    for label, model in {"self": ProximityModel(robot, (), self_pairs=robot.self_pairs),
                         "table": ProximityModel(robot, [default_table()])}.items():
        t = _interleaved_clocks({
            "coal_per_knot": lambda m=model: [m.compute(s, within=MARGIN) for s in states],
            "numpy": _on("numpy", lambda m=model: m.compute_knots(batch, within=MARGIN)),
            "compiled": _on("compiled", lambda m=model: m.compute_knots(batch, within=MARGIN)),
        }, repeats, calls)
        out[f"distances_{label}"] = {"pairs": model.size, **_summary(t, "compiled")}
    t = _interleaved_clocks({
        "pinocchio_per_knot": lambda: [kin.state(q, check=False) for q in Q],
        "numpy": _on("numpy", lambda: kin.batch(Q)),
        "compiled": _on("compiled", lambda: kin.batch(Q)),
    }, repeats, calls)
    out["kinematics"] = _summary(t, "compiled")
    return out


def preset_plans(names: list[str], repeats: int) -> dict:
    """Compiled-path plan times of every preset in turns; ratios to the first's (the Schunk)."""
    kernels.set_kernels("compiled")
    t = interleaved_plan_clocks(names, repeats)
    ms = {n: {clock: 1e3 * t[n][clock][0] for clock in ("wall", "cpu")} for n in names}
    ref = names[0]
    return {n: {"plan_ms": ms[n]["wall"], "plan_ms_cpu": ms[n]["cpu"],
                f"cpu_over_{ref}": ms[n]["cpu"] / ms[ref]["cpu"],
                f"wall_over_{ref}": ms[n]["wall"] / ms[ref]["wall"]} for n in names}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--robots", default="schunk_sdh,panda,panda_allegro")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--calls", type=int, default=20)
    parser.add_argument("--plan-repeats", type=int, default=5)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    names = args.robots.split(",")
    t0 = time.perf_counter()
    warm = kernels.warm_up()
    report: dict = {"benchmark": "bench_kernels", "jit_first_use_s": warm,
                    "jit_cache": kernels.cache_report(), "units": "us per call of 21 knots"}
    report["presets"] = {n: preset_parts(n, args.repeats, args.calls) for n in names}
    report["plans"] = preset_plans(names, args.plan_repeats)
    report.update(load_average=list(os.getloadavg()), seconds=time.perf_counter() - t0)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
