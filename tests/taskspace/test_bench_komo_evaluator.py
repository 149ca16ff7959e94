"""The evaluator of benchmarks/bench_komo.py (the one that scores both planners' trajectories).

No KOMO here: the benchmark's module is loaded from its file, and only its evaluator is run.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from uagrasp.robot import Box, ProximityModel, Robot, WorldObject, pose

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_komo.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_komo", BENCH)
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("bench_komo", module)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot()


def palm(robot: Robot, q: np.ndarray) -> np.ndarray:
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return np.array(data.oMf[robot.frame_id("palm_center")].translation)


def swing(robot: Robot, angle: float) -> np.ndarray:
    q = robot.home.copy()
    q[robot.joint_dof("j1")] = angle
    return q


def test_static_trajectory_against_a_known_box(bench, robot):
    """Every knot at home: both clearances are home's distance to the box (computed here with
    coal directly), no motion, no limit violation, and the reach error is the palm's offset."""
    box = WorldObject("box", Box((0.1, 0.1, 0.1)), pose((0.3, -0.6, 0.75)))
    prox = ProximityModel(robot, [box])
    X = np.tile(robot.home, (6, 1))
    q = bench.evaluate_trajectory(robot, prox, X, target=(0.42, -0.62, 0.80))
    d_home = float(np.min(prox.distances(robot.home)))
    assert q.clearance_knots == pytest.approx(d_home, abs=1e-12)
    assert q.clearance_between == pytest.approx(d_home, abs=1e-12)
    assert q.clearance_bound == pytest.approx(d_home, abs=1e-12)  # no motion: the bound is exact
    assert q.sum_dq2 == 0.0 and q.limit_violation == 0.0
    assert q.reach_error == pytest.approx(np.linalg.norm(palm(robot, robot.home)
                                                         - np.array([0.42, -0.62, 0.80])))


def test_segment_sampling_catches_a_penetration_between_clear_knots(bench, robot):
    """j1 swings the hand from -0.5 to +0.5 rad past a box that stands where the palm is at
    j1 = 0: both knots are clear of it, the segment between them goes through it."""
    p0 = palm(robot, robot.home)
    box = WorldObject("box", Box((0.06, 0.06, 0.06)), pose(p0))
    prox = ProximityModel(robot, [box])
    X = np.array([swing(robot, -0.5), swing(robot, 0.5)])
    q = bench.evaluate_trajectory(robot, prox, X, substeps=50)
    assert q.clearance_knots > 0.05
    assert q.clearance_between < -0.02  # sampled at s = 0.5, where the palm is at the box's centre
    # The certified bound is below the true minimum along the segment (fine reference sampling).
    fine = min(float(np.min(prox.distances((1 - s) * X[0] + s * X[1])))
               for s in np.linspace(0, 1, 2001))
    assert q.clearance_bound <= fine + 1e-12
    assert q.clearance_between >= fine - 1e-12
    assert q.clearance_between == pytest.approx(fine, abs=5e-3)
    # Without interior samples the knots alone see nothing; the bound still does.
    coarse = bench.evaluate_trajectory(robot, prox, X, substeps=1)
    assert coarse.clearance_between > 0.05
    assert coarse.clearance_bound < 0.0


def test_bound_is_a_lower_bound_on_random_segments(bench, robot):
    rng = np.random.default_rng(3)
    box = WorldObject("box", Box((0.1, 0.12, 0.12)), pose((0.2, -0.65, 0.75)))
    prox = ProximityModel(robot, [box])
    for _ in range(3):
        a, b = robot.random_q(rng, 0.1), robot.random_q(rng, 0.1)
        q = bench.evaluate_trajectory(robot, prox, np.array([a, b]), substeps=10)
        fine = min(float(np.min(prox.distances((1 - s) * a + s * b)))
                   for s in np.linspace(0, 1, 401))
        assert q.clearance_bound <= fine + 1e-12
        assert fine <= q.clearance_between + 1e-12


def test_limits_and_sum_dq2(bench, robot):
    prox = ProximityModel(robot, [WorldObject("box", Box((0.1, 0.1, 0.1)), pose((2.0, 2.0, 0.0)))])
    X = np.tile(robot.home, (3, 1))
    k = robot.joint_dof("j3")  # upper limit 0.2 rad
    X[1, k] = 0.1
    X[2, k] = robot.upper[k] + 0.05
    q = bench.evaluate_trajectory(robot, prox, X)
    assert q.limit_violation == pytest.approx(0.05)
    assert q.sum_dq2 == pytest.approx(0.1 ** 2 + (robot.upper[k] + 0.05 - 0.1) ** 2)


def test_rejects_a_malformed_trajectory(bench, robot):
    from uagrasp.errors import InputError

    prox = ProximityModel(robot, [])
    with pytest.raises(InputError, match="trajectory"):
        bench.evaluate_trajectory(robot, prox, np.zeros((3, robot.nv - 1)))
    with pytest.raises(InputError, match="trajectory"):
        bench.evaluate_trajectory(robot, prox, np.full((3, robot.nv), np.nan))


def test_plan_ours_counts_evaluations_and_the_breakdown_reads_them(bench, robot):
    """plan_ours records how many evaluations a plan made (the problem's evaluate, wrapped),
    and breakdown() turns them, with KOMO's count, into the time split bench_komo prints."""
    from uagrasp.robot import default_table

    obstacles = ProximityModel(robot, [default_table()])
    run = bench.plan_ours(robot, 6, obstacles, "constrained")
    info = run["info"]
    assert info["evaluations"] >= info["iterations"] + 1  # the start, then one per trial
    per = {"T": 6, "planners": {
        "uagrasp constrained": {"plan_ms": 1e3 * run["solve_s"], "info": info},
        "KOMO": {"plan_ms": 100.0, "info": {"evals": 20}}}}
    lines = bench.breakdown(per)
    assert len(lines) == 2
    assert f"{info['evaluations']} evaluations" in lines[0] and "x KOMO's whole plan" in lines[0]
    assert info["solve_ms"] > 0
    assert lines[1].startswith("T=6 KOMO: 20 evaluations in 100 ms (5.00 ms per evaluation")
