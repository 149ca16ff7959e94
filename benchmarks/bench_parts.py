"""Per-evaluation parts of the grasp problem's plan, before and after, in one run.

Three arms: ``base`` (another checkout, e.g. 1ab0c3b before issue 24, with its own venv) and
this checkout on both kernel paths (``UAGRASP_KERNELS`` = numpy, the reference, and compiled).
bench_planner's explore grasp problem (T = 20, a GPISP belief of N contacts on an 8 cm
cylinder, the table and self-collision models) is planned in each arm; at its final
trajectory every part of one Gauss-Newton iteration is timed on its own:

- kinematics: ``Kinematics.batch`` of the free knots;
- distances: ``compute_knots`` of the table and self-collision models at the TVs' activation;
- gp: ``read_surface`` of every belief TV's request (the two batched belief calls);
- tvs: the rest of ``TrajectoryProblem.evaluate`` (the TVs' rows and residuals);
- evaluate: the whole evaluation (kinematics + distances + gp + tvs);
- assembly: ``qp.assemble``; qp: ``QPSolver.solve`` of that QP.

Also the plans themselves (median ms, iterations, final cost). Every arm runs in a fresh
process of its checkout's interpreter, the arms alternating (the order flips every round), so
that load from elsewhere on the machine falls on all alike. Medians in microseconds, of wall
time and (``*_cpu``) of process CPU time.

    .venv/bin/python benchmarks/bench_parts.py [--base /tmp/base] [--contacts 30] [--rounds 3]

Without ``--base`` only the two paths of this checkout. Writes benchmarks/out/bench_parts.json
and prints it.
"""

from __future__ import annotations

import os

os.environ["OPENBLAS_NUM_THREADS"] = "1"
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from statistics import median
from typing import Any

HERE = Path(__file__).resolve().parent
OUT = HERE / "out" / "bench_parts.json"
PARTS = ("kinematics", "distances", "gp", "tvs", "evaluate", "assembly", "qp")


CPU: dict[str, float] = {}  # the last _timed call's median process CPU time (us)


def _timed(function, repeats: int) -> float:
    """Median wall microseconds of ``function()`` over ``repeats`` calls (the median of its
    process CPU time goes to ``CPU[""]``: less sensitive to other jobs on a shared machine)."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        function()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    CPU[""] = 1e6 * median(cpu)
    return 1e6 * median(wall)


def parts(problem, X, repeats: int) -> dict[str, float]:
    """Microseconds of each part of one iteration at the trajectory X (this process's path)."""
    from uagrasp.taskspace import QPSolver, assemble
    from uagrasp.taskspace.surface import read_surface
    from uagrasp.taskspace.tasks import CollisionAvoidance, KnotStates

    kin = problem.kinematics
    states = KnotStates.from_batch(kin.batch(X[1:]))
    collisions = [t.tv for t in problem.terms if isinstance(t.tv, CollisionAvoidance)]
    requests = [t.tv.request(states.take(t.knots - 1)) for t in problem.terms]
    ev = problem.evaluate(X)
    qp = assemble(problem, ev, 1e-3)
    solver = QPSolver("proxsuite-sparse")
    calls = {
        "kinematics": lambda: kin.batch(X[1:]),
        "distances": lambda: [tv.proximity.compute_knots(states, within=float(tv.margins.max()))
                              for tv in collisions],
        "gp": lambda: read_surface(problem.surface, requests),
        "evaluate": lambda: problem.evaluate(X),
        "assembly": lambda: assemble(problem, ev, 1e-3),
        "qp": lambda: solver.solve(qp),
    }
    out = {}
    for name, call in calls.items():
        out[name] = _timed(call, repeats)
        out[f"{name}_cpu"] = CPU[""]
    for suffix in ("", "_cpu"):
        out[f"tvs{suffix}"] = out[f"evaluate{suffix}"] - sum(
            out[f"{k}{suffix}"] for k in ("kinematics", "distances", "gp"))
    return out


def worker(contacts: int, repeats: int, plans: int) -> dict[str, Any]:
    """One arm in this process: warm-up, ``plans`` timed plans, then the parts."""
    sys.path.insert(0, str(HERE))
    from bench_planner import belief

    from uagrasp.experiments.loop import belief_surface_variance
    from uagrasp.robot import ProximityModel, Robot, default_table
    from uagrasp.taskspace import GaussNewton, GraspSettings, grasp_problem

    try:  # absent before issue 24
        from uagrasp import kernels
    except ImportError:
        kernels = None
    t0 = time.perf_counter()
    jit = kernels.warm_up() if kernels is not None else 0.0
    robot = Robot()
    gp = belief(contacts)
    obstacles = ProximityModel(robot, [default_table()])
    settings = GraspSettings(n_knots=20)
    v_star = max(belief_surface_variance(gp), settings.variance_floor)
    problem = grasp_problem(robot, gp, obstacles, settings, variance_target=[v_star] * 3)
    solver = GaussNewton(backend="proxsuite-sparse")
    result = solver.solve(problem)  # warm-up
    times, cpu = [], []
    for _ in range(plans):
        t, c = time.perf_counter(), time.process_time()
        result = solver.solve(problem)
        times.append(1e3 * (time.perf_counter() - t))
        cpu.append(1e3 * (time.process_time() - c))
    out: dict[str, Any] = parts(problem, result.trajectory, repeats)
    out.update(plan_ms=median(times), plan_ms_cpu=median(cpu), iterations=result.n_iterations,
               cost=result.cost,
               kernels=kernels.kernels() if kernels is not None else "none",
               jit_warm_up_s=jit, process_s=time.perf_counter() - t0)
    return out


def run_arm(checkout: Path, path: str | None, args: argparse.Namespace) -> dict[str, Any]:
    from bench_against import arm as arm_program

    python, env = arm_program(checkout, path)
    cmd = [python, str(Path(__file__).resolve()), "--worker", "--contacts",
           str(args.contacts), "--repeats", str(args.repeats), "--plans", str(args.plans)]
    out = subprocess.run(cmd, cwd=checkout, env=env, check=True, capture_output=True,
                         text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def summarise(runs: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """Medians over rounds per arm, ratios to numpy (and to base), plan agreement."""
    keys = tuple(k + suffix for k in (*PARTS, "plan_ms") for suffix in ("", "_cpu"))
    report: dict[str, Any] = {}
    for arm, rs in runs.items():
        report[arm] = {k: median(r[k] for r in rs) for k in keys}
        report[arm].update(iterations=rs[-1]["iterations"], cost=rs[-1]["cost"],
                           jit_warm_up_s=median(r["jit_warm_up_s"] for r in rs))
    for ref in ("numpy", "base"):
        if ref in runs:
            report[f"compiled_over_{ref}"] = {k: report["compiled"][k] / report[ref][k]
                                              for k in keys}
    if "base" in runs:
        report["numpy_over_base"] = {k: report["numpy"][k] / report["base"][k] for k in keys}
    c, n = report["compiled"], report["numpy"]
    report["compiled_vs_numpy_plan"] = {
        "cost_relative_difference": abs(c["cost"] - n["cost"]) / abs(n["cost"]),
        "iterations": [c["iterations"], n["iterations"]]}
    return report


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--base", type=Path, default=None, help="the 'before' checkout")
    parser.add_argument("--base-rev", default="", help="the base's commit (for the report)")
    parser.add_argument("--contacts", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=30, help="calls per part")
    parser.add_argument("--plans", type=int, default=3, help="timed plans per arm and round")
    parser.add_argument("--rounds", type=int, default=3, help="fresh processes per arm")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args.contacts, args.repeats, args.plans)))
        return {"worker": True}
    t0 = time.perf_counter()
    arms: dict[str, tuple[Path, str | None]] = {"numpy": (HERE.parent, "numpy"),
                                                "compiled": (HERE.parent, "compiled")}
    if args.base is not None:
        arms["base"] = (args.base.resolve(), None)
    runs: dict[str, list[dict[str, Any]]] = {arm: [] for arm in arms}
    for r in range(args.rounds):
        for arm in (list(arms) if r % 2 == 0 else list(arms)[::-1]):
            runs[arm].append(run_arm(*arms[arm], args))
    report: dict[str, Any] = {"benchmark": "bench_parts", "contacts": args.contacts,
                              "base": args.base_rev or (str(args.base) if args.base else None),
                              "units": "us per call (plan_ms: ms per plan)"}
    report.update(summarise(runs))
    report.update(load_average=list(os.getloadavg()), seconds=time.perf_counter() - t0,
                  runs=runs)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps({k: v for k, v in report.items() if k != "runs"}, indent=2))
    return report


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
