"""Planner speed against another checkout, in the same run: the ratios issue 14 asks for.

bench_planner's default grasp problem (explore, N = 200 contacts, T = 20, proxsuite-sparse) is
planned in this checkout and in ``--base`` (e.g. a worktree of an older commit with its own
``make`` venv), alternating between the two, each plan in a fresh process of that checkout's
own interpreter, so that load from elsewhere on the machine falls on both alike. This
checkout plans on both kernel paths (``UAGRASP_KERNELS`` = compiled, numpy: issue 24), so one
run gives three arms. Reports the medians of plan time and time per Gauss-Newton iteration,
their ratios to the base, and whether the plans are the same (final cost relative
difference, iteration counts): compiled vs numpy (the same code but for the kernels) and
this vs base (which may differ where the problem itself changed, e.g. the analytic Hessian
of psi in place of the stencils).

    git worktree add /tmp/base <commit> && make -C /tmp/base .venv/.installed-run
    .venv/bin/python benchmarks/bench_against.py --base /tmp/base [--repeats 5] [--contacts 30]

Writes benchmarks/out/bench_against.json and prints it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from statistics import median
from typing import Any

HERE = Path(__file__).resolve().parent
OUT = HERE / "out" / "bench_against.json"

# Runs inside the checkout under test (its own package and bench_planner's belief).
SNIPPET = r"""
import json, sys, time
sys.path.insert(0, "benchmarks")
from bench_planner import belief
from uagrasp.robot import ProximityModel, Robot, default_table
from uagrasp.taskspace import GaussNewton, GraspSettings, grasp_problem
from uagrasp.experiments.loop import belief_surface_variance
robot = Robot()
gp = belief(int(sys.argv[1]))
obstacles = ProximityModel(robot, [default_table()])
settings = GraspSettings(n_knots=20)
v_star = max(belief_surface_variance(gp), settings.variance_floor)
problem = grasp_problem(robot, gp, obstacles, settings, variance_target=[v_star] * 3)
solver = GaussNewton(backend="proxsuite-sparse")
solver.solve(problem)  # warm-up
t0 = time.perf_counter()
res = solver.solve(problem)
seconds = time.perf_counter() - t0
print(json.dumps({"plan_ms": 1e3 * seconds, "iterations": res.n_iterations,
                  "iteration_ms": 1e3 * seconds / res.n_iterations, "cost": res.cost,
                  "status": str(res.status)}))
"""


def arm(checkout: Path, kernels: str | None, program: str = "python"
        ) -> tuple[str, dict[str, str]]:
    """One arm's program in the checkout's venv and its environment: one BLAS thread, and
    ``UAGRASP_KERNELS`` = kernels (None: unset, for a base that predates the switch)."""
    exe = checkout / ".venv" / "bin" / program
    if not exe.exists():
        raise SystemExit(f"error: {checkout} has no .venv with {program} "
                         "(run make .venv/.installed-run there)")
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    env.pop("UAGRASP_KERNELS", None)
    if kernels is not None:
        env["UAGRASP_KERNELS"] = kernels
    return str(exe), env


def plan_in(checkout: Path, contacts: int = 200, kernels: str | None = None
            ) -> dict[str, Any]:
    python, env = arm(checkout, kernels)
    out = subprocess.run([python, "-c", SNIPPET, str(contacts)], cwd=checkout, env=env,
                         check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def revision(checkout: Path, given: str | None) -> str:
    """The checkout's short commit (or ``given``: a copy made by git archive has no .git)."""
    if given:
        return given
    return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=checkout,
                          capture_output=True, text=True, check=False).stdout.strip()


def same_plan(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """Final cost relative difference and iteration counts of two arms' plans."""
    return {"cost_relative_difference": abs(a["cost"] - b["cost"]) / abs(b["cost"]),
            "iterations": [a["iterations"], b["iterations"]],
            "same_iterations": a["iterations"] == b["iterations"]}


ARMS = {"compiled": "compiled", "numpy": "numpy", "base": None}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--base", type=Path, required=True, help="the other checkout")
    parser.add_argument("--base-rev", default=None, help="the base's commit, if it has no .git")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--contacts", type=int, default=200,
                        help="contacts in the belief (200: bench_planner's; 20-40: the paper "
                             "run's beliefs)")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    here = HERE.parent
    runs: dict[str, list[dict[str, Any]]] = {arm: [] for arm in ARMS}
    for r in range(max(args.repeats, 3)):
        for arm in (list(ARMS) if r % 2 == 0 else list(ARMS)[::-1]):  # the order flips
            checkout = args.base.resolve() if arm == "base" else here
            runs[arm].append(plan_in(checkout, args.contacts, ARMS[arm]))
    summary = {k: {"plan_ms": median(r["plan_ms"] for r in v),
                   "iteration_ms": median(r["iteration_ms"] for r in v),
                   "iterations": v[-1]["iterations"], "cost": v[-1]["cost"],
                   "status": v[-1]["status"]} for k, v in runs.items()}
    base = summary["base"]
    report = {"benchmark": "bench_against", "this": revision(here, None),
              "base": revision(args.base, args.base_rev), "contacts": args.contacts,
              "summary": summary,
              "plan_ratio": {arm: summary[arm]["plan_ms"] / base["plan_ms"]
                             for arm in ("compiled", "numpy")},
              "iteration_ratio": {arm: summary[arm]["iteration_ms"] / base["iteration_ms"]
                                  for arm in ("compiled", "numpy")},
              "compiled_over_numpy": summary["compiled"]["plan_ms"] / summary["numpy"]["plan_ms"],
              "same_plan": {"compiled_vs_numpy": same_plan(summary["compiled"], summary["numpy"]),
                            "compiled_vs_base": same_plan(summary["compiled"], base)},
              "target": {"plan_ratio": 0.3, "cost_relative_difference": 1e-8},
              "load_average": list(os.getloadavg()), "runs": runs}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps({k: report[k] for k in ("this", "base", "contacts", "summary",
                                             "plan_ratio", "iteration_ratio",
                                             "compiled_over_numpy", "same_plan")}, indent=2))
    return report


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
