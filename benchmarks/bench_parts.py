"""Per-evaluation parts of the grasp problem's plan, numpy path and compiled path in one run.

bench_planner's explore grasp problem (T = 20, a GPISP belief of N contacts on an 8 cm
cylinder, the table and self-collision models) is planned once per path (uagrasp.kernels);
at its final trajectory every part of one Gauss-Newton iteration is timed on its own, the
two paths alternating within every repeat:

- kinematics: ``Kinematics.batch`` of the free knots;
- distances: ``compute_knots`` of the table and self-collision models at the TVs' activation;
- gp: ``read_surface`` of every belief TV's request (the two batched belief calls);
- tvs: the rest of ``TrajectoryProblem.evaluate`` (the TVs' rows and residuals);
- evaluate: the whole evaluation (kinematics + distances + gp + tvs);
- assembly: ``qp.assemble``; qp: ``QPSolver.solve`` of that QP.

Also the plans themselves (median ms, iterations, final cost) per path. Medians in microseconds.

    .venv/bin/python benchmarks/bench_parts.py [--contacts 30] [--repeats 30]

Writes benchmarks/out/bench_parts.json and prints it.
"""

from __future__ import annotations

import os

os.environ["OPENBLAS_NUM_THREADS"] = "1"
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import sys
import time
from pathlib import Path
from statistics import median
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_planner import belief

from uagrasp import kernels
from uagrasp.experiments.loop import belief_surface_variance
from uagrasp.robot import ProximityModel, Robot, default_table
from uagrasp.taskspace import GaussNewton, GraspSettings, QPSolver, assemble, grasp_problem
from uagrasp.taskspace.surface import read_surface
from uagrasp.taskspace.tasks import CollisionAvoidance, KnotStates

OUT = Path(__file__).resolve().parent / "out" / "bench_parts.json"
PATHS = ("numpy", "compiled")


def _timed(function, repeats: int) -> float:
    """Median microseconds of ``function()`` over ``repeats`` calls."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        function()
        times.append(time.perf_counter() - t0)
    return 1e6 * median(times)


def parts(problem, X, repeats: int) -> dict[str, float]:
    """Microseconds of each part of one iteration at the trajectory X (the selected path)."""
    kin = problem.kinematics
    states = KnotStates.from_batch(kin.batch(X[1:]))
    collisions = [t.tv for t in problem.terms if isinstance(t.tv, CollisionAvoidance)]
    requests = [t.tv.request(states.take(t.knots - 1)) for t in problem.terms]
    ev = problem.evaluate(X)
    qp = assemble(problem, ev, 1e-3)
    solver = QPSolver("proxsuite-sparse")
    out = {
        "kinematics": _timed(lambda: kin.batch(X[1:]), repeats),
        "distances": _timed(lambda: [tv.proximity.compute_knots(
            states, within=float(tv.margins.max())) for tv in collisions], repeats),
        "gp": _timed(lambda: read_surface(problem.surface, requests), repeats),
        "evaluate": _timed(lambda: problem.evaluate(X), repeats),
        "assembly": _timed(lambda: assemble(problem, ev, 1e-3), repeats),
        "qp": _timed(lambda: solver.solve(qp), repeats),
    }
    out["tvs"] = out["evaluate"] - out["kinematics"] - out["distances"] - out["gp"]
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--contacts", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=30, help="calls per part and path")
    parser.add_argument("--plans", type=int, default=5, help="plans per path")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    jit_seconds = kernels.warm_up()
    robot = Robot()
    gp = belief(args.contacts)
    obstacles = ProximityModel(robot, [default_table()])
    settings = GraspSettings(n_knots=20)
    v_star = max(belief_surface_variance(gp), settings.variance_floor)
    problem = grasp_problem(robot, gp, obstacles, settings, variance_target=[v_star] * 3)
    solver = GaussNewton(backend="proxsuite-sparse")
    plans: dict[str, list[Any]] = {p: [] for p in PATHS}
    results = {}
    for p in PATHS:  # warm-up plans
        kernels.set_kernels(p)
        results[p] = solver.solve(problem)
    for r in range(args.plans):
        for p in (PATHS if r % 2 == 0 else PATHS[::-1]):
            kernels.set_kernels(p)
            t = time.perf_counter()
            results[p] = solver.solve(problem)
            plans[p].append(1e3 * (time.perf_counter() - t))
    X = results["numpy"].trajectory
    timings: dict[str, list[dict[str, float]]] = {p: [] for p in PATHS}
    for r in range(3):
        for p in (PATHS if r % 2 == 0 else PATHS[::-1]):
            kernels.set_kernels(p)
            timings[p].append(parts(problem, X, args.repeats))
    report: dict[str, Any] = {"benchmark": "bench_parts", "contacts": args.contacts,
                              "jit_warm_up_s": jit_seconds, "units": "us per call"}
    for p in PATHS:
        report[p] = {k: median(t[k] for t in timings[p]) for k in timings[p][0]}
        report[p]["plan_ms"] = median(plans[p])
        report[p]["iterations"] = results[p].n_iterations
        report[p]["cost"] = results[p].cost
    report["ratio"] = {k: report["compiled"][k] / report["numpy"][k]
                       for k in report["numpy"] if k not in ("iterations", "cost")}
    report["cost_relative_difference"] = abs(results["compiled"].cost - results["numpy"].cost) \
        / abs(results["numpy"].cost)
    report["load_average"] = list(os.getloadavg())
    report["seconds"] = time.perf_counter() - t0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
