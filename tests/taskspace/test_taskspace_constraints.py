"""Constraints in the stacked QP (KOMO's eq / ineq), TVs over several knots, frozen joints.

The assembly is checked against the dense oracle (tests/taskspace/qp_reference.py), the
backends against each other on a QP whose rows bind, and the SQP on a reach problem with a
clearance constraint: it must end feasible where a penalty of the same rows does not.
"""

from __future__ import annotations

import numpy as np
import pytest
from qp_reference import dense_constraints, dense_reference

from uagrasp.errors import InputError
from uagrasp.robot import Box, Kinematics, ProximityModel, WorldObject, default_table, pose
from uagrasp.taskspace import (
    CollisionAvoidance,
    GaussNewton,
    JointAcceleration,
    JointLimits,
    Kind,
    PlanStatus,
    PositionTarget,
    Posture,
    QPSolver,
    TrajectoryProblem,
    assemble,
)
from uagrasp.taskspace.qp import linear_violation, relax

HAND_JOINTS = ("sdh_f1_knuckle", "sdh_f1_proximal", "sdh_f1_distal", "sdh_f2_proximal",
               "sdh_f2_distal", "sdh_thumb_proximal", "sdh_thumb_distal")
TARGET = (0.20, -0.70, 0.85)  # behind the box's corner: the clearance binds


@pytest.fixture(scope="module")
def obstacles(robot):
    """The table and a 10 x 12 x 12 cm box standing on it in front of the robot."""
    box = WorldObject("box", Box((0.10, 0.12, 0.12)), pose((0.25, -0.55, 0.75)))
    return ProximityModel(robot, [default_table(), box])


def reach_problem(robot, obstacles, T=6, constrained=True, frozen=HAND_JOINTS):
    start = robot.home.copy()
    start[7:] = 0.0
    prob = TrajectoryProblem(robot, start, T, frozen=frozen)
    if constrained:
        prob.add(CollisionAvoidance("clear", proximity=obstacles, margin=0.03), kind="ineq")
        prob.add(PositionTarget("reach", target=TARGET, points=("palm_center",)), [T], kind="eq")
    else:
        prob.add(CollisionAvoidance("clear", precision=1e4, proximity=obstacles, margin=0.03))
        prob.add(PositionTarget("reach", target=TARGET, precision=1e4, points=("palm_center",)),
                 [T])
    return prob


def lowered(robot, T, rng):
    X = np.tile(robot.home, (T + 1, 1))
    X[1:, 1], X[1:, 3] = 0.3, -0.9  # the arm down toward the table: collision rows live
    X[1:] += rng.uniform(-0.05, 0.05, X[1:].shape)
    return np.clip(X, robot.lower, robot.upper)


def test_assembly_with_constraints_and_an_order_two_cost_equals_the_dense_oracle(robot, obstacles):
    prob = TrajectoryProblem(robot, robot.home, 4, metric=np.linspace(1, 0.3, robot.nv),
                             frozen=("j7",))
    prob.add(JointAcceleration("smooth", precision=3.0))
    prob.add(Posture("posture", precision=0.1, reference=tuple(robot.home),
                     weights=tuple(np.ones(robot.nv))), [2, 4])
    prob.add(CollisionAvoidance("clear", proximity=obstacles, margin=0.05, activation=0.4),
             kind="ineq")
    prob.add(CollisionAvoidance("swept", proximity=obstacles, margin=0.05, swept=True,
                                swept_margin=0.02, activation=0.4), kind=Kind.INEQ)
    prob.add(PositionTarget("reach", target=TARGET, points=("palm_center",)), [4], kind="eq")
    ev = prob.evaluate(lowered(robot, 4, np.random.default_rng(1)))
    qp = assemble(prob, ev, 0.25)
    m = robot.nv - 1
    assert qp.n == 4 * m
    H, g = dense_reference(prob, ev, 0.25)
    np.testing.assert_allclose(qp.H.toarray(), H, rtol=0, atol=1e-12 * np.abs(H).max())
    np.testing.assert_allclose(qp.g, g, rtol=0, atol=1e-12 * np.abs(g).max())
    for kind, M, rhs in ((Kind.EQ, qp.A, qp.b), (Kind.INEQ, qp.C, qp.u)):
        D, d = dense_constraints(prob, ev, kind)
        keep = np.any(D != 0, axis=1)  # zero rows (pairs beyond activation) are left out
        assert M.shape[0] == keep.sum() > 0
        np.testing.assert_allclose(M.toarray(), D[keep], rtol=0, atol=1e-14)
        np.testing.assert_allclose(rhs, d[keep], rtol=0, atol=1e-14)
    # the order-2 cost couples knots two apart (joint differences: diagonal blocks), which
    # the fixed pattern stores in full (any TV of order 2 may couple all coordinates)
    assert np.count_nonzero(H[:m, 2 * m:3 * m]) == m
    assert qp.pattern.full_off and qp.pattern.band == 2


def test_relaxed_rows_fit_the_trust_region(robot, obstacles):
    prob = reach_problem(robot, obstacles)
    ev = prob.evaluate(prob.initial_trajectory())
    qp = assemble(prob, ev, 1e-6)
    r = relax(qp, 0.05)
    # the least-norm step of the relaxed equality rows is inside the region
    d = np.linalg.lstsq(r.A.toarray(), r.b, rcond=None)[0]
    assert np.abs(d).max() <= 0.05 + 1e-9
    assert np.abs(r.b).max() < np.abs(qp.b).max()  # the 0.5 m reach was scaled down
    assert linear_violation(qp, np.zeros(qp.n)) == pytest.approx(np.abs(qp.b).sum())


@pytest.mark.parametrize("backend", ["proxsuite-sparse", "proxsuite", "piqp", "osqp", "clarabel"])
def test_backends_agree_on_a_qp_whose_rows_bind(robot, obstacles, backend):
    prob = reach_problem(robot, obstacles, T=4)
    ev = prob.evaluate(lowered(robot, 4, np.random.default_rng(2)))
    qp = assemble(prob, ev, 1e-2)
    qp = relax(qp, 0.1)
    reference = QPSolver("clarabel", eps_abs=1e-10, unconstrained_first=False,
                         constrained_backend=None).solve(qp)
    sol = QPSolver(backend, unconstrained_first=False, constrained_backend=None).solve(qp)
    assert np.abs(qp.A @ sol.x - qp.b).max() < 1e-5
    assert np.max(qp.C @ sol.x - qp.u) < 1e-5
    np.testing.assert_allclose(sol.x, reference.x, rtol=0, atol=2e-3)
    binding = np.abs(qp.C @ reference.x - qp.u) < 1e-6
    assert binding.sum() >= 1, "no inequality row binds: the test would compare nothing"


def test_sqp_ends_feasible_where_the_penalty_does_not(robot, obstacles):
    """The same reach-with-clearance problem: the constrained plan reaches the target to
    1e-6 m with every knot 3 cm clear; the penalty plan (precision 1e4) trades both away."""
    kin = Kinematics(robot, ("palm_center",))
    out = {}
    for constrained in (True, False):
        prob = reach_problem(robot, obstacles, constrained=constrained)
        res = GaussNewton(max_iterations=150).solve(prob)
        X = res.trajectory
        palm = kin.state(X[-1]).positions[kin.frame_names.index("palm_center")]
        out[constrained] = (res, np.linalg.norm(palm - TARGET),
                            min(obstacles.distances(q).min() for q in X[1:]))
        np.testing.assert_array_equal(X[:, 7:], 0.0)  # the frozen hand never moved
    res, err, clear = out[True]
    assert res.status is PlanStatus.CONVERGED and res.meets_constraints
    assert err < 1e-6 and clear > 0.03 - 1e-6
    _, err_p, clear_p = out[False]
    assert err_p > 10 * err or clear_p < 0.03 - 1e-4


def test_problem_rejects_bad_kinds_frozen_joints_and_multiknot_belief_tvs(robot, analytic_sphere):
    prob = TrajectoryProblem(robot, robot.home, 3)
    with pytest.raises(InputError, match="kind must be one of"):
        prob.add(Posture("p", reference=tuple(robot.home), weights=tuple(np.ones(robot.nv))),
                 kind="soft")
    with pytest.raises(InputError, match="unknown joint.*'j8'"):
        TrajectoryProblem(robot, robot.home, 3, frozen=("j8",))
    with pytest.raises(InputError, match="every joint is frozen"):
        TrajectoryProblem(robot, robot.home, 3, frozen=robot.dof_names)
    with pytest.raises(InputError, match="activation must be"):
        CollisionAvoidance("c", proximity=ProximityModel(robot, [default_table()]), margin=0.05,
                           activation=0.01)
    prob.add(JointLimits("limits", lower=tuple(robot.lower), upper=tuple(robot.upper)),
             kind="ineq")
    assert prob.constrained and prob.terms[-1].kind is Kind.INEQ


def test_a_solve_cut_short_returns_its_best_feasible_point(robot, obstacles):
    """The l1 merit may accept a step that leaves a row slightly violated; when the iteration
    bound then ends the solve, the best feasible iterate (here: at worst the start, which is
    clear) is returned, never an infeasible one."""
    prob = TrajectoryProblem(robot, robot.home, 6)
    prob.add(Posture("low", precision=100.0, reference=tuple(lowered(robot, 1,
                                                                     np.random.default_rng(4))[1]),
                     weights=tuple(np.ones(robot.nv))), [6])
    prob.add(CollisionAvoidance("clear", proximity=obstacles, margin=0.05), kind="ineq")
    assert obstacles.distances(robot.home).min() > 0.05  # the start is feasible
    cut = 0
    for n in (1, 2, 3, 5, 8):
        res = GaussNewton(max_iterations=n).solve(prob)
        assert res.meets_constraints, (n, res.violations)
        assert min(obstacles.distances(q).min() for q in res.trajectory[1:]) > 0.05 - 1e-6
        cut += res.status is PlanStatus.MAX_ITERATIONS
    assert cut >= 3  # the bound really ended most of these solves
