"""Benchmark of the robot layer per robot preset: kinematic state, table proximities, play until
contact, and one grasp plan (T = 20) whose time is compared with the Schunk's in the same run;
and, for the Schunk, play against a ~4k-face mesh against the same play against a box (the
broad phase skips the BVH distance for far bodies: target, at most 3x the box). Per preset also
the kinematic state and the single-state table proximities against the previous paths
(Pinocchio's per-frame calls; three coal reads per pair and point Jacobians, both kept in
tests/robot/robot_helpers.py), interleaved, by the wall clock and by CPU time. Per preset also
the planner's collision evaluation over 21 knots (T = 20), self pairs and table pairs: today's
per-knot coal ``compute(state, within=margin)`` against the batched ``compute_knots`` (capsule
kernels of robot/batched.py plus the bounding-volume broad phase), interleaved in the same run,
and the 21 knots' kinematic states one by one against ``Kinematics.states`` (batched).

Writes benchmarks/out/bench_robot.json and prints it. Medians over repeats of a batch of calls,
in microseconds (state, proximities) and milliseconds (play, plan). Targets are the design's
budgets (issue 16 for the Panda and the Allegro hand); the benchmark reports them, it does not
fail on them.

Run: .venv/bin/python benchmarks/bench_robot.py [--robots schunk_sdh,panda,panda_allegro]
     [--repeats 7] [--calls 1000] [--play-calls 20] [--plan-repeats 5] [--knot-calls 20]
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

import numpy as np
import pinocchio as pin
import trimesh

from uagrasp.experiments.loop import belief_surface_variance
from uagrasp.gpisp.model import GPISP
from uagrasp.robot import (
    Cylinder,
    Kinematics,
    ProximityModel,
    Sphere,
    World,
    WorldObject,
    default_table,
    pose,
)
from uagrasp.robot.world import Box, MeshShape
from uagrasp.robots import load_robot
from uagrasp.taskspace import GaussNewton, GraspSettings, grasp_problem

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests" / "robot"))
from robot_helpers import ik, reference_proximities, reference_state

TARGET = np.array([0.0, -0.8, 0.85])  # palm_center goal: the object, 16 cm above the table
# Per preset: the goal inside its workspace (the Panda stands at the table's near edge).
TARGETS = {"schunk_sdh": TARGET, "panda": np.array([0.0, -0.55, 0.85]),
           "panda_allegro": np.array([0.0, -0.55, 0.85])}
# Issue 16's budgets: (state us, table proximities us, plan ratio to the Schunk's)
BUDGETS = {"schunk_sdh": (20.0, 150.0, 1.0), "panda": (20.0, 150.0, 1.5),
           "panda_allegro": (None, None, 2.0)}


def _median_per_call(fn, repeats: int, calls: int) -> tuple[float, list[float]]:
    """Median over repeats of (batch time / calls), seconds; and every repeat's value."""
    fn()  # warm up
    per_call = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        per_call.append((time.perf_counter() - t0) / calls)
    return float(np.median(per_call)), per_call


MARGIN = 0.03  # the planner's collision margin (activation distance of the hinge), metres


def _interleaved_clocks(fns: dict, repeats: int, calls: int) -> dict:
    """Per-call seconds of each fn, timed in turns as ``_interleaved``, by the wall clock and by
    this thread's CPU time (which leaves out the time other processes hold the shared cores):
    {name: {"wall": (median, every repeat), "cpu": (median, every repeat)}}."""
    for fn in fns.values():
        fn()
    wall: dict = {k: [] for k in fns}
    cpu: dict = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t0, c0 = time.perf_counter(), time.thread_time()
            for _ in range(calls):
                fn()
            cpu[k].append((time.thread_time() - c0) / calls)
            wall[k].append((time.perf_counter() - t0) / calls)
    return {k: {"wall": (float(np.median(wall[k])), wall[k]),
                "cpu": (float(np.median(cpu[k])), cpu[k])} for k in fns}


def _old_vs_new(t: dict, target: float | None, what: str) -> dict:
    """The JSON record of an interleaved old/new pair (microseconds): the new path's medians
    (wall: "median", the figure compared with the target; CPU: "cpu_median"), the old path's,
    their ratios old / new, and the target's pass/fail by either clock."""
    new_w, new_c = t["new"]["wall"], t["new"]["cpu"]
    old_w, old_c = t["old"]["wall"], t["old"]["cpu"]
    return {
        "median": new_w[0] * 1e6, "repeats": [x * 1e6 for x in new_w[1]],
        "cpu_median": new_c[0] * 1e6,
        "old_median": old_w[0] * 1e6, "old_repeats": [x * 1e6 for x in old_w[1]],
        "old_cpu_median": old_c[0] * 1e6,
        "ratio_old_to_new": old_w[0] / new_w[0], "cpu_ratio_old_to_new": old_c[0] / new_c[0],
        "target": target,
        "within_target": None if target is None else new_w[0] * 1e6 <= target,
        "within_target_cpu": None if target is None else new_c[0] * 1e6 <= target,
        "what": what,
    }


def _interleaved(fns: dict, repeats: int, calls: int) -> dict:
    """Per-call seconds of each fn, timed in turns (fn A's batch, fn B's batch, ...) so that a
    change of the machine's load hits all alike: {name: (median, every repeat)}."""
    for fn in fns.values():
        fn()  # warm up (the batched plan is built at the first call)
    times: dict = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(calls):
                fn()
            times[k].append((time.perf_counter() - t0) / calls)
    return {k: (float(np.median(v)), v) for k, v in times.items()}


def knot_proximities(robot, kin: Kinematics, q_goal: np.ndarray, args: argparse.Namespace
                     ) -> dict:
    """Self and table pairs over the 21 knots home -> q_goal: coal per knot vs batched."""
    Q = np.linspace(robot.home, q_goal, 21)
    states = [kin.state(q) for q in Q]
    out = {}
    models = {"self": ProximityModel(robot, (), self_pairs=robot.self_pairs),
              "table": ProximityModel(robot, [default_table()])}
    for label, model in models.items():
        fns = {
            "coal_per_knot": lambda m=model: [m.compute(s, within=MARGIN) for s in states],
            "batched": lambda m=model: m.compute_knots(Q, within=MARGIN),
            "coal_per_knot_exact": lambda m=model: [m.compute(s) for s in states],
            "batched_exact": lambda m=model: m.compute_knots(Q),
        }
        t = _interleaved(fns, args.repeats, args.knot_calls)
        prox = model.compute_knots(Q, within=MARGIN)
        plan = model._plan
        batched_pairs = int(np.sum(plan.pair_kind != 3))
        out[label] = {
            "pairs": model.size, "knots": len(Q), "batched_pairs": batched_pairs,
            "coal_pairs": model.size - batched_pairs,
            "near_rows": int(prox.near.sum()),
            **{f"{k}_us": {"median": v[0] * 1e6, "repeats": [x * 1e6 for x in v[1]]}
               for k, v in t.items()},
            "ratio_coal_to_batched": t["coal_per_knot"][0] / t["batched"][0],
            "ratio_exact_coal_to_batched": t["coal_per_knot_exact"][0] / t["batched_exact"][0],
            "what": (f"{model.size} pairs x 21 knots: [compute(state, within={MARGIN}) for each "
                     f"knot] (coal, today's CollisionAvoidance path) vs compute_knots(Q, "
                     f"within={MARGIN}) (batched kernels + broad phase); *_exact: every pair "
                     f"exact with witnesses and gradients (within=None)"),
        }
    # Issue 16's single-state table figure, and the batched call's cost per knot.
    one = _interleaved({"compute": lambda: models["table"].compute(states[10]),
                        "compute_knots_1": lambda: models["table"].compute_knots(
                            Q[10:11], within=MARGIN)}, args.repeats, args.calls // 4)
    out["table_one_state_us"] = {
        "compute": one["compute"][0] * 1e6,
        "compute_knots_one_knot": one["compute_knots_1"][0] * 1e6,
        "compute_knots_per_knot_of_21": out["table"]["batched_us"]["median"] / len(Q),
        "what": "one state: compute(state) (all pairs exact) vs compute_knots of one knot "
                f"(within={MARGIN}), and the 21-knot batched call divided by 21",
    }
    return out


def _plan_times(robot, table_model: ProximityModel, repeats: int) -> tuple[list[float], object]:
    """Seconds of ``repeats`` explore grasp plans (T = 20) on a belief of 50 contacts on a
    cylinder in the workspace, after a warm-up; and the last plan's result."""
    solver, problem = _plan_setup(robot, table_model)
    solver.solve(problem)  # warm-up
    plans = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = solver.solve(problem)
        plans.append(time.perf_counter() - t0)
    return plans, res


def _plan_setup(robot, table_model: ProximityModel) -> tuple[GaussNewton, object]:
    """The solver and the explore grasp problem (T = 20) of ``_plan_times``."""
    obj = WorldObject("object", Cylinder(0.04, 0.1), pose((0.0, -0.65, 0.74)))
    points, normals = obj.sample_surface(50, np.random.default_rng(0))
    gp = GPISP()
    gp.add(points, normals)
    settings = GraspSettings(n_knots=20)
    v_star = max(belief_surface_variance(gp), settings.variance_floor)  # the loop's V*
    problem = grasp_problem(robot, gp, table_model, settings,
                            variance_target=[v_star] * len(robot.hand.fingertips))
    return GaussNewton(backend="proxsuite-sparse"), problem


def interleaved_plan_clocks(names: list[str], repeats: int) -> dict:
    """Plan seconds of every preset's explore problem (``_plan_setup``), timed in turns (one
    plan of each per round, after one warm-up each), so that the machine's load falls on all
    alike: ``_interleaved_clocks``' {name: {"wall": ..., "cpu": ...}}."""
    setups = {}
    for name in names:
        robot = load_robot(name)
        setups[name] = _plan_setup(robot, ProximityModel(robot, [default_table()]))
    return _interleaved_clocks({n: (lambda s=s: s[0].solve(s[1])) for n, s in setups.items()},
                               repeats, 1)


def interleaved_plans(names: list[str], repeats: int) -> dict[str, list[float]]:
    """Plan seconds (wall) of every preset, timed in turns: the plan-time ratios from one run."""
    return {n: t["wall"][1] for n, t in interleaved_plan_clocks(names, repeats).items()}


def bench_preset(name: str, args: argparse.Namespace) -> dict:
    robot = load_robot(name)
    kin = Kinematics(robot)
    target = TARGETS.get(name, TARGET)
    # The IK-to-an-object set-up: 50 knots from home to palm_center at the object.
    q_goal = ik(kin, target, robot.home, frame=robot.hand.palm_center)
    knots = np.linspace(robot.home, q_goal, 50)
    world = World(robot, WorldObject("object", Sphere(0.03), pose(target)))
    table_model = ProximityModel(robot, [default_table()])
    states = [kin.state(q) for q in knots]

    cursor = {"k": 0}

    def next_knot() -> int:
        cursor["k"] = (cursor["k"] + 1) % len(knots)
        return cursor["k"]

    # Today's paths against the previous ones (Pinocchio's per-frame calls; coal's three reads
    # per pair and point Jacobians), in turns over the same knots.
    state_t = _interleaved_clocks(
        {"new": lambda: kin.state(knots[next_knot()], check=False),
         "old": lambda: reference_state(kin, knots[next_knot()])}, args.repeats, args.calls)
    prox_t = _interleaved_clocks(
        {"new": lambda: table_model.compute(states[next_knot()]),
         "old": lambda: reference_proximities(table_model, states[next_knot()])},
        args.repeats, max(1, args.calls // 4))
    motion = world.play(knots)
    play_s, play_all = _median_per_call(lambda: world.play(knots), args.repeats, args.play_calls)

    plans, res = _plan_times(robot, table_model, args.plan_repeats)
    state_budget, prox_budget, _ = BUDGETS.get(name, (None, None, None))
    knot_prox = knot_proximities(robot, kin, q_goal, args)
    Q21 = np.linspace(robot.home, q_goal, 21)
    st = _interleaved({"state": lambda: [kin.state(q, check=False) for q in Q21],
                       "states": lambda: kin.states(Q21, check=False),
                       "batch": lambda: kin.batch(Q21)},
                      args.repeats, args.knot_calls)
    return {
        "knot_proximities": knot_prox,
        "kinematic_states_21_knots_us": {
            "state_per_knot": st["state"][0] * 1e6, "states_batched": st["states"][0] * 1e6,
            "batched_per_knot": st["states"][0] * 1e6 / 21,
            "ratio": st["state"][0] / st["states"][0],
            "batch": st["batch"][0] * 1e6, "batch_per_knot": st["batch"][0] * 1e6 / 21,
            "batch_per_knot_within_state_budget": (None if state_budget is None else
                                                   bool(st["batch"][0] * 1e6 / 21
                                                        <= state_budget)),
            "what": "[Kinematics.state(q) for 21 knots] vs Kinematics.states(Q) (batched "
                    "forward kinematics) vs Kinematics.batch(Q) (the same arrays stacked, "
                    "no per-knot objects: what TrajectoryProblem.evaluate calls), interleaved"},
        "nq": robot.nq, "bodies": len(robot.bodies), "self_pairs": len(robot.self_pairs),
        "task_frames": len(robot.task_frames),
        "kinematic_state_us": _old_vs_new(
            state_t, state_budget,
            f"Kinematics.state(q, check=False): FK, {len(robot.task_frames)} task frames + "
            f"Jacobians, joint twists; old: tests/robot/robot_helpers.reference_state "
            f"(Pinocchio's per-frame updateFramePlacement / getFrameJacobian), interleaved"),
        "table_proximities_us": _old_vs_new(
            prox_t, prox_budget,
            "ProximityModel(robot, [table]).compute(state): distances, witnesses, normals, "
            "dd/dq; old: tests/robot/robot_helpers.reference_proximities (three coal reads per "
            "pair, point Jacobians), interleaved") | {"pairs": table_model.size},
        "play_50_knots_ms": {
            "median": play_s * 1e3, "repeats": [t * 1e3 for t in play_all],
            "touched": motion.touched, "stop_time_knots": motion.time,
            "distance_evaluations": motion.steps, "contacts": [c.body for c in motion.contacts],
            "what": ("World.play of a 50-knot trajectory home -> object until first contact "
                     "(object, table and self pairs)"),
        },
        "plan_T20_ms": {
            "median": float(np.median(plans)) * 1e3, "repeats": [t * 1e3 for t in plans],
            "iterations": res.n_iterations, "status": res.status,
            "what": "GaussNewton(proxsuite-sparse).solve(grasp_problem(..., T = 20, explore)), "
                    "a GPISP of 50 contacts",
        },
    }


def mesh_vs_box(args: argparse.Namespace) -> dict:
    """The Schunk's 50-knot play against a 6 cm box and against a closed ~4k-face mesh."""
    robot = load_robot("schunk_sdh")
    kin = Kinematics(robot)
    knots = np.linspace(robot.home, ik(kin, TARGET, robot.home), 50)
    box_world = World(robot, WorldObject("object", Box((0.06, 0.06, 0.06)), pose(TARGET)))
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.03)  # 5,120 faces
    import fast_simplification

    v, f = fast_simplification.simplify(sphere.vertices, sphere.faces,
                                        target_reduction=1 - 3950 / len(sphere.faces))
    mesh_shape = MeshShape(trimesh.Trimesh(v, f), "sphere-4k")
    mesh_world = World(robot, WorldObject("object", mesh_shape, pose(TARGET)))
    box_motion, mesh_motion = box_world.play(knots), mesh_world.play(knots)
    assert box_motion.touched and mesh_motion.touched, "benchmark set-up: play must touch"
    box_s, box_all = _median_per_call(lambda: box_world.play(knots), args.repeats,
                                      args.play_calls)
    mesh_s, mesh_all = _median_per_call(lambda: mesh_world.play(knots), args.repeats,
                                        args.play_calls)
    return {
        "play_box_ms": {"median": box_s * 1e3, "repeats": [t * 1e3 for t in box_all],
                        "distance_evaluations": box_motion.steps,
                        "what": "play() of 50 knots against a 6 cm box"},
        "play_mesh_4k_ms": {
            "median": mesh_s * 1e3, "repeats": [t * 1e3 for t in mesh_all],
            "faces": mesh_shape.collision_faces, "distance_evaluations": mesh_motion.steps,
            "ratio_to_box": mesh_s / box_s, "target_ratio": 3.0,
            "within_target": mesh_s / box_s <= 3.0,
            "what": ("the same play() against a closed 6 cm sphere mesh (BVH; the broad phase "
                     "skips far pairs with the mesh's convex hull)")},
    }


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", default="schunk_sdh,panda,panda_allegro")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--calls", type=int, default=1000)
    parser.add_argument("--play-calls", type=int, default=20)
    parser.add_argument("--plan-repeats", type=int, default=5)
    parser.add_argument("--knot-calls", type=int, default=20)
    parser.add_argument("--out", type=Path, default=HERE / "out" / "bench_robot.json")
    args = parser.parse_args()

    names = [n.strip() for n in args.robots.split(",") if n.strip()]
    if "schunk_sdh" not in names:
        names.insert(0, "schunk_sdh")  # the reference of the plan-time ratios
    robots = {n: bench_preset(n, args) for n in names}
    ref = robots["schunk_sdh"]["plan_T20_ms"]["median"]
    # The ratios the targets are judged on: the presets' plans timed in turns (the per-preset
    # medians above are minutes apart, and the load of the moment moved them by 1.5-3x).
    turns = interleaved_plans(names, max(args.plan_repeats, 5))
    ref_turns = float(np.median(turns["schunk_sdh"]))
    for name, r in robots.items():
        budget = BUDGETS.get(name, (None, None, None))[2]
        ratio = float(np.median(turns[name])) / ref_turns
        r["plan_T20_ms"].update({
            "ratio_to_schunk_separate": r["plan_T20_ms"]["median"] / ref,
            "interleaved_median": float(np.median(turns[name])) * 1e3,
            "interleaved": [t * 1e3 for t in turns[name]],
            "ratio_to_schunk": ratio, "target_ratio": budget,
            "within_target": None if budget is None else ratio <= budget})
    result = {
        "benchmark": "robot",
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(),
            "python": platform.python_version(),
            "pin": pin.__version__,
            "numpy": np.__version__,
            "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"),
            # Other processes on the (shared) cores inflate every number below.
            "load_average_1min_at_end": os.getloadavg()[0],
        },
        "settings": {"repeats": args.repeats, "calls": args.calls, "play_calls": args.play_calls,
                     "plan_repeats": args.plan_repeats, "knots": 50},
        "robots": robots,
        "mesh_vs_box": mesh_vs_box(args),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({n: {k: (v["median"] if isinstance(v, dict) and "median" in v else v)
                          for k, v in r.items()
                          if k not in ("knot_proximities", "kinematic_states_21_knots_us")}
                      | {"plan_ratio": r["plan_T20_ms"]["ratio_to_schunk"]}
                      | {f"{k}_{x}": r[k][x] for k in ("kinematic_state_us", "table_proximities_us")
                         for x in ("cpu_median", "old_median", "old_cpu_median",
                                   "ratio_old_to_new", "cpu_ratio_old_to_new", "within_target",
                                   "within_target_cpu")}
                      | {f"{lab}_{k}": (v["median"] if isinstance(v, dict) else v)
                         for lab in ("self", "table")
                         for k, v in r["knot_proximities"][lab].items()
                         if k.endswith("_us") or k.startswith("ratio")}
                      | {"table_one_state_us": r["knot_proximities"]["table_one_state_us"]}
                      | {"kinematic_states_21_knots_us": r["kinematic_states_21_knots_us"]}
                      for n, r in robots.items()}, indent=2))
    return result


if __name__ == "__main__":
    main()
