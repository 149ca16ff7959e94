"""Benchmark of the robot layer: kinematic state, table proximities, play until contact
(against a primitive, a box, and a ~4k-face mesh, whose BVH distances the broad phase skips
for far bodies: target, play against the mesh at most 3x play against the box).

Writes benchmarks/out/bench_robot.json and prints it. Medians over repeats of a batch of calls,
in microseconds (state, proximities) and milliseconds (play). Targets are the design's budgets;
the benchmark reports them, it does not fail on them.

Run: .venv/bin/python benchmarks/bench_robot.py [--repeats 7] [--calls 1000] [--play-calls 20]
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

from uagrasp.robot import Kinematics, ProximityModel, Robot, Sphere, World, WorldObject, default_table, pose
from uagrasp.robot.world import Box, MeshShape

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests" / "robot"))
from robot_helpers import ik

TARGET = np.array([0.0, -0.8, 0.85])  # palm_center goal: the object, 16 cm above the table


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


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--calls", type=int, default=1000)
    parser.add_argument("--play-calls", type=int, default=20)
    parser.add_argument("--out", type=Path, default=HERE / "out" / "bench_robot.json")
    args = parser.parse_args()

    robot = Robot()
    kin = Kinematics(robot)
    # The IK-to-an-object set-up: 50 knots from home to palm_center at the object.
    q_goal = ik(kin, TARGET, robot.home)
    knots = np.linspace(robot.home, q_goal, 50)
    world = World(robot, WorldObject("object", Sphere(0.03), pose(TARGET)))
    table_model = ProximityModel(robot, [default_table()])
    states = [kin.state(q) for q in knots]

    cursor = {"k": 0}

    def next_knot() -> int:
        cursor["k"] = (cursor["k"] + 1) % len(knots)
        return cursor["k"]

    state_s, state_all = _median_per_call(lambda: kin.state(knots[next_knot()], check=False),
                                          args.repeats, args.calls)
    prox_s, prox_all = _median_per_call(lambda: table_model.compute(states[next_knot()]),
                                        args.repeats, args.calls)
    motion = world.play(knots)
    assert motion.touched, "benchmark set-up: play must reach the object"
    play_s, play_all = _median_per_call(lambda: world.play(knots), args.repeats, args.play_calls)

    # The same motion against a box and against a closed mesh of ~4k faces of the same size.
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
                     "knots": len(knots), "nq": robot.nq, "bodies": len(robot.bodies)},
        "results": {
            "kinematic_state_us": {
                "median": state_s * 1e6, "repeats": [t * 1e6 for t in state_all],
                "target": 20.0, "within_target": state_s * 1e6 <= 20.0,
                "what": "Kinematics.state(q, check=False): FK, 8 task frames + Jacobians, "
                        "joint twists",
            },
            "table_proximities_us": {
                "median": prox_s * 1e6, "repeats": [t * 1e6 for t in prox_all],
                "target": 150.0, "within_target": prox_s * 1e6 <= 150.0,
                "pairs": table_model.size,
                "what": "ProximityModel(robot, [table]).compute(state): distances, witnesses, "
                        "normals, dd/dq",
            },
            "play_50_knots_ms": {
                "median": play_s * 1e3, "repeats": [t * 1e3 for t in play_all],
                "target": 20.0, "within_target": play_s * 1e3 <= 20.0,
                "stop_time_knots": motion.time, "distance_evaluations": motion.steps,
                "contacts": [c.body for c in motion.contacts],
                "what": ("World.play of a 50-knot trajectory home -> object until first contact "
                         "(object, table and self pairs)"),
            },
            "play_box_ms": {
                "median": box_s * 1e3, "repeats": [t * 1e3 for t in box_all],
                "distance_evaluations": box_motion.steps,
                "what": "the same play() against a 6 cm box",
            },
            "play_mesh_4k_ms": {
                "median": mesh_s * 1e3, "repeats": [t * 1e3 for t in mesh_all],
                "faces": mesh_shape.collision_faces,
                "distance_evaluations": mesh_motion.steps,
                "ratio_to_box": mesh_s / box_s,
                "target_ratio": 3.0, "within_target": mesh_s / box_s <= 3.0,
                "what": ("the same play() against a closed 6 cm sphere mesh (BVH; the broad "
                         "phase skips far pairs with the mesh's convex hull)"),
            },
        },
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
