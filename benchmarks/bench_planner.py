"""Planner benchmark: time per Gauss-Newton iteration and per full plan of the paper's grasp
problem.

The problem is ``grasp_problem`` (explore setting, variance target V_max at the three fingertips)
on the real Schunk arm + SDH with the table proximities, over a GPISP belief of N contacts
sampled on an 8 cm cylinder standing on the table in front of the robot. For N in {50, 200},
T in {20, 50} and each QP backend ("proxsuite" dense with box constraints, and
"proxsuite-sparse", "piqp", "osqp" through qpsolvers), each both with the default banded
unconstrained-first shortcut and with ``unconstrained_first=False`` (every QP goes to the
backend: the honest comparison of the solvers), we record medians over repeats of the plan
time, the time per Gauss-Newton iteration (plan time / iterations) and its QP and evaluation
parts, and the final cost, so that speed is compared at equal quality. A separate breakdown
times one iteration's pieces (evaluate, assemble, QP) at the first linearisation.

Writes benchmarks/out/bench_planner.json and prints it. Run from the repository root:

    .venv/bin/python benchmarks/bench_planner.py [--repeats 5] [--quick]
"""

from __future__ import annotations

import os

# Single-threaded BLAS before numpy is imported: the machine has 2 shared cores, and threaded
# BLAS on these small products only adds noise.
os.environ["OPENBLAS_NUM_THREADS"] = "1"
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import contextlib
import json
import platform
import subprocess
import sys
import time
import warnings
from collections.abc import Iterator
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from statistics import median
from typing import Any

import numpy as np

from uagrasp.errors import SolverError
from uagrasp.experiments.loop import belief_surface_variance
from uagrasp.gpisp.model import GPISP
from uagrasp.robot import Cylinder, ProximityModel, Robot, WorldObject, default_table, pose
from uagrasp.taskspace import GaussNewton, GraspSettings, QPSolver, assemble, grasp_problem

BACKENDS = ("proxsuite", "proxsuite-sparse", "piqp", "osqp")
# default setting: T = 20, N = 200, proxsuite-sparse (the default)
TARGETS = {"plan_ms": 200.0, "iteration_ms": 20.0}
DEFAULT = {"n_contacts": 200, "n_knots": 20, "backend": "proxsuite-sparse",
           "unconstrained_first": True}
OUT = Path(__file__).resolve().parent / "out" / "bench_planner.json"


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence C-level prints (OSQP 1.x prints "Polishing not needed ..." even when not verbose)
    so that stdout carries only the JSON."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def belief(n_contacts: int, seed: int = 0) -> GPISP:
    """GPISP() with N contacts sampled on an 8 cm x 10 cm cylinder on the table (top z = 0.69)."""
    obj = WorldObject("object", Cylinder(0.04, 0.1), pose((0.0, -0.65, 0.74)))
    points, normals = obj.sample_surface(n_contacts, np.random.default_rng(seed))
    gp = GPISP()
    gp.add(points, normals)
    return gp


def plan_once(problem: Any, backend: str, unconstrained_first: bool) -> dict[str, Any]:
    solver = GaussNewton(backend=backend, unconstrained_first=unconstrained_first)
    t0 = time.perf_counter()
    try:
        with quiet_stdout(), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = solver.solve(problem)
    except SolverError as exc:
        return {"failed": True, "status": str(exc.status), "message": str(exc),
                "seconds": time.perf_counter() - t0}
    seconds = time.perf_counter() - t0
    logs = res.iterations
    return {
        "failed": False, "seconds": seconds, "iterations": res.n_iterations,
        "status": str(res.status), "cost": res.cost, "violation": res.violation,
        "qp_seconds": sum(lg.qp_time for lg in logs),
        "eval_seconds": sum(lg.eval_time for lg in logs),
        "unconstrained": sum(lg.qp_status == "unconstrained" for lg in logs),
        "rejected": sum(not lg.accepted for lg in logs),
        "qp_iterations": sum(lg.qp_iterations for lg in logs),
    }


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in runs if not r["failed"]]
    if not ok:
        return {"failed": True, "status": runs[0]["status"], "message": runs[0]["message"],
                "repeats": len(runs)}
    plan = [1e3 * r["seconds"] for r in ok]
    it = [1e3 * r["seconds"] / r["iterations"] for r in ok]
    qp = [1e3 * r["qp_seconds"] / r["iterations"] for r in ok]
    ev = [1e3 * r["eval_seconds"] / r["iterations"] for r in ok]
    last = ok[-1]
    return {
        "failed": len(ok) < len(runs), "repeats": len(ok),
        "plan_ms": median(plan), "plan_ms_min": min(plan), "plan_ms_max": max(plan),
        "iteration_ms": median(it), "qp_ms_per_iteration": median(qp),
        "eval_ms_per_iteration": median(ev),
        "iterations": last["iterations"], "status": last["status"], "final_cost": last["cost"],
        "final_violation": last["violation"],
        "unconstrained_steps": last["unconstrained"], "rejected_steps": last["rejected"],
        "qp_iterations": last["qp_iterations"],
    }


def iteration_breakdown(problem: Any, repeats: int) -> dict[str, Any]:
    """One iteration's pieces at the first linearisation (every knot at home, default damping)."""
    X = problem.initial_trajectory()
    t_eval, t_asm = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        ev = problem.evaluate(X)
        t1 = time.perf_counter()
        qp = assemble(problem, ev, GaussNewton().damping)
        t2 = time.perf_counter()
        t_eval.append(1e3 * (t1 - t0))
        t_asm.append(1e3 * (t2 - t1))
    qp_ms: dict[str, Any] = {}
    for backend in BACKENDS:
        for first in (True, False):
            key = f"{backend}{'' if first else ' (no shortcut)'}"
            times, status = [], ""
            try:
                for _ in range(repeats):
                    solver = QPSolver(backend, unconstrained_first=first)  # cold: first iteration
                    t0 = time.perf_counter()
                    with quiet_stdout(), warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        sol = solver.solve(qp)
                    times.append(1e3 * (time.perf_counter() - t0))
                    status = sol.status
                qp_ms[key] = {"ms": median(times), "status": status}
            except SolverError as exc:
                qp_ms[key] = {"failed": True, "status": str(exc.status)}
    x_free = np.linalg.solve(qp.H.toarray(), -qp.g)
    box_binds = not bool(np.all((x_free >= qp.lb) & (x_free <= qp.ub)))
    return {"evaluate_ms": median(t_eval), "assemble_ms": median(t_asm), "qp": qp_ms,
            "qp_size": int(qp.n), "box_binds_at_first_step": box_binds}


def constrained_collisions(robot: Robot, obstacles: ProximityModel, gp: GPISP, repeats: int
                           ) -> dict[str, Any]:
    """The default grasp problem with its table and self clearances as inequality rows (self
    with swept segments, planner.collision_constraints = 1) against the penalties, round
    robin: plan time, iterations, QP and evaluation parts, and the violation left."""
    out: dict[str, Any] = {}
    runs: dict[int, list[dict[str, Any]]] = {0: [], 1: []}
    problems = {}
    for hard in (0, 1):
        settings = GraspSettings(collision_constraints=hard)
        v_star = max(belief_surface_variance(gp), settings.variance_floor)
        problems[hard] = grasp_problem(robot, gp, obstacles, settings, variance_target=[v_star] * 3)
        plan_once(problems[hard], DEFAULT["backend"], True)  # warm-up
    for _ in range(repeats):
        for hard in (0, 1):
            runs[hard].append(plan_once(problems[hard], DEFAULT["backend"], True))
    for hard in (0, 1):
        out["constraints" if hard else "penalties"] = summarise(runs[hard])
    a, b = out["constraints"], out["penalties"]
    if not a.get("failed") and not b.get("failed"):
        out["plan_ratio_constraints_over_penalties"] = a["plan_ms"] / b["plan_ms"]
    return out


def ratios(results: dict[str, Any]) -> dict[str, Any]:
    """Plan-time and QP-time ratios backend / proxsuite at the same (N, T, shortcut), and
    no-shortcut / shortcut per backend."""
    out: dict[str, Any] = {}
    for case, per in results.items():
        r: dict[str, Any] = {}
        for mode in ("unconstrained_first", "no_shortcut"):
            ref = per["proxsuite"][mode]
            for backend in BACKENDS:
                cur = per[backend][mode]
                if backend == "proxsuite" or ref.get("failed") or cur.get("failed"):
                    continue
                r[f"{backend}/proxsuite plan ({mode})"] = cur["plan_ms"] / ref["plan_ms"]
                r[f"{backend}/proxsuite qp ({mode})"] = (cur["qp_ms_per_iteration"]
                                                        / max(ref["qp_ms_per_iteration"], 1e-12))
        for backend in BACKENDS:
            a, b = per[backend]["no_shortcut"], per[backend]["unconstrained_first"]
            if not a.get("failed") and not b.get("failed"):
                r[f"{backend} no_shortcut/shortcut plan"] = a["plan_ms"] / b["plan_ms"]
        out[case] = r
    return out


def provenance() -> dict[str, Any]:
    versions = {}
    for pkg in ("numpy", "scipy", "pin", "coal", "proxsuite", "qpsolvers", "piqp", "osqp"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, cwd=Path(__file__).parent, check=False).stdout.strip()
    except OSError:
        commit = ""
    return {"date": datetime.now(timezone.utc).isoformat(timespec="seconds"), "commit": commit,
            "python": platform.python_version(), "machine": platform.machine(),
            "cpus": os.cpu_count(), "load_average": list(os.getloadavg()),
            "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"), "versions": versions}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])  # first paragraph
    parser.add_argument("--repeats", type=int, default=5, help="timed plans per setting (>= 5)")
    parser.add_argument("--quick", action="store_true", help="N = 50, T = 20, 2 repeats (smoke)")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    contacts, knots = ((50,), (20,)) if args.quick else ((50, 200), (20, 50))
    repeats = 2 if args.quick else max(args.repeats, 5)

    t_start = time.perf_counter()
    robot = Robot()
    obstacles = ProximityModel(robot, [default_table()])
    results: dict[str, Any] = {}
    breakdown: dict[str, Any] = {}
    beliefs: dict[int, str] = {}
    for n in contacts:
        gp = belief(n)
        beliefs[n] = repr(gp)
        for T in knots:
            settings = GraspSettings(n_knots=T)
            # The explore target as the loop sets it: V* = max V on the belief's surface,
            # floored (experiments.loop.belief_surface_variance).
            v_star = max(belief_surface_variance(gp), settings.variance_floor)
            problem = grasp_problem(robot, gp, obstacles, settings,
                                    variance_target=[v_star] * 3)
            case = f"N={n} T={T}"
            combos = [(b, first) for b in BACKENDS for first in (True, False)]
            runs: dict[tuple[str, bool], list[dict[str, Any]]] = {c: [] for c in combos}
            for c in combos:
                plan_once(problem, *c)  # warm-up (imports, first allocations)
            # Round-robin over the settings, so that load from elsewhere on the machine falls
            # on every backend alike and the ratios stay fair.
            for _ in range(repeats):
                for c in combos:
                    runs[c].append(plan_once(problem, *c))
            results[case] = {b: {("unconstrained_first" if first else "no_shortcut"):
                                 summarise(runs[(b, first)]) for first in (True, False)}
                             for b in BACKENDS}
            breakdown[case] = iteration_breakdown(problem, repeats)
            print(f"[bench_planner] {case} done at {time.perf_counter() - t_start:.0f} s",
                  file=sys.stderr, flush=True)

    n_default = DEFAULT["n_contacts"] if DEFAULT["n_contacts"] in contacts else contacts[-1]
    collisions = constrained_collisions(robot, obstacles, belief(n_default), repeats)
    default = None
    key = f"N={DEFAULT['n_contacts']} T={DEFAULT['n_knots']}"
    if key in results:
        d = results[key][DEFAULT["backend"]]["unconstrained_first"]
        if not d.get("failed"):
            default = {"setting": DEFAULT, "plan_ms": d["plan_ms"],
                       "iteration_ms": d["iteration_ms"],
                       "targets": TARGETS,
                       "plan_target_met": d["plan_ms"] <= TARGETS["plan_ms"],
                       "iteration_target_met": d["iteration_ms"] <= TARGETS["iteration_ms"]}
    report = {
        "benchmark": "bench_planner",
        "problem": "grasp_problem(robot, GPISP(), ProximityModel(robot, [default_table()]), "
                   "GraspSettings(n_knots=T), variance_target=[V_max] * 3); start = home; "
                   "object: Cylinder(r=0.04, h=0.1) at (0, -0.65, 0.74)",
        "notes": [("plan_ms / iteration_ms are medians over repeats after one warm-up plan; the "
                   "settings are run round-robin; plan_ms_min is the least load-sensitive figure"),
                  "iteration_ms = plan time / Gauss-Newton iterations (rejected steps included)",
                  "qp_ms_per_iteration, eval_ms_per_iteration: the QP and evaluation parts",
                  "no_shortcut = unconstrained_first=False: every QP goes to the backend",
                  "eps_abs = 1e-7 (GaussNewton default) for every backend, eps_rel = 0"],
        "repeats": repeats, "beliefs": beliefs, "default": default, "results": results,
        "ratios": ratios(results), "iteration_breakdown": breakdown,
        "collision_constraints": collisions,
        "total_seconds": time.perf_counter() - t_start, "provenance": provenance(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(report, indent=2, default=float)
    args.out.write_text(text + "\n")
    print(text)
    return report


if __name__ == "__main__":
    main()
