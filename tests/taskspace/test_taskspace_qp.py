"""The stacked QP: assembly equals the naive dense build; the backends agree on a QP whose box
binds; the banded unconstrained shortcut is the exact unconstrained minimiser; the sparse
backend sees every new H even when the values' zero pattern changes between iterations."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp
from qp_reference import dense_reference

from uagrasp.robot import HandSpec, ProximityModel
from uagrasp.taskspace import (
    CollisionAvoidance,
    FingertipVariance,
    JointLimits,
    Posture,
    QPSolver,
    SurfaceAlignment,
    SurfacePotential,
    TrajectoryProblem,
    assemble,
)
from uagrasp.taskspace.qp import QP, banded_solve, box_banded_solve, redamp
from uagrasp.taskspace.surface import read_surface
from uagrasp.taskspace.tasks.base import KnotStates

HAND = HandSpec()
BACKENDS = ["proxsuite", "proxsuite-sparse", "piqp", "osqp"]


def small_problem(robot, gp, prox, T: int = 3, tangential: bool = True,
                  on_surface: bool = True) -> TrajectoryProblem:
    """Every kind of term: hinges (table, limits), posture, belief terms on a ramp."""
    metric = np.linspace(1.0, 0.2, robot.nv)
    prob = TrajectoryProblem(robot, robot.home, T, metric=metric, c_w=2.0, surface=gp)
    prob.add(CollisionAvoidance("table", precision=1e2, proximity=prox, margin=0.2))
    prob.add(JointLimits("limits", precision=1e1, lower=tuple(robot.lower),
                         upper=tuple(robot.upper), margin=0.2))
    prob.add(Posture("posture", precision=1e-1, reference=tuple(robot.home),
                     weights=tuple(np.ones(robot.nv))), knots=[1, T])
    knots, ramp = prob.ramp(2)
    prob.add(SurfacePotential("tips", precision=1e2, points=HAND.fingertips), knots, ramp)
    prob.add(SurfaceAlignment("align", precision=1e1, points=HAND.fingertips), knots, ramp)
    prob.add(FingertipVariance("var", target=1.0, precision=1e1, points=HAND.fingertips,
                               tangential=tangential, on_surface=on_surface), knots, ramp)
    return prob


def trajectory(robot, rng, T, spread=0.3):
    X = np.tile(robot.home, (T + 1, 1))
    span = robot.upper - robot.lower
    for t in range(1, T + 1):
        X[t] = np.clip(robot.home + rng.uniform(-spread, spread, robot.nv) * t / T,
                       robot.lower + 0.01 * span, robot.upper - 0.01 * span)
    X[1:, 1], X[1:, 3] = 0.3, -0.9  # arm lowered toward the table: collision rows active
    return X


@pytest.fixture(scope="module")
def qp_case(robot, sphere_gp, table_proximity):
    rng = np.random.default_rng(3)
    prob = small_problem(robot, sphere_gp, table_proximity)
    ev = prob.evaluate(trajectory(robot, rng, prob.T))
    return prob, ev


def test_assembly_equals_dense_reference(qp_case):
    prob, ev = qp_case
    # the case is not trivial: hinge rows active, the ramped terms present
    assert np.any(ev.residuals["table"] != 0) and np.any(ev.residuals["limits"] != 0)
    for damping in (0.0, 0.37):
        qp = assemble(prob, ev, damping)
        H, g = dense_reference(prob, ev, damping)
        n = prob.T * prob.robot.nv
        Hq = qp.H.toarray()
        assert Hq.shape == (n, n) and qp.g.shape == (n,)
        scale = np.abs(H).max()
        np.testing.assert_allclose(Hq, H, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(qp.g, g, rtol=0, atol=1e-12 * np.abs(g).max())
        np.testing.assert_array_equal(Hq, Hq.T)
    # the box keeps every knot in limits and always contains dq = 0
    X = ev.trajectory[1:].ravel()
    assert np.all(qp.lb <= 0) and np.all(qp.ub >= 0)
    np.testing.assert_allclose(X + qp.lb, np.maximum(np.tile(prob.robot.lower, prob.T), X + qp.lb))
    assert np.all(X + qp.ub <= np.tile(prob.robot.upper, prob.T) + 1e-12)


def test_gradient_is_half_the_cost_slope(robot, sphere_gp, table_proximity):
    """g = J^T r is half the gradient of the total cost: FD of Evaluation.cost along random
    directions, with every row exact (the on-surface variance TV, the default, or the plain
    row at the tip). With the paper's tangential row at the tip the model's slope differs, by
    design."""
    rng = np.random.default_rng(5)
    X = trajectory(robot, np.random.default_rng(3), 3)
    for tangential, on_surface, exact in ((False, False, True), (True, False, False),
                                          (True, True, True)):
        prob = small_problem(robot, sphere_gp, table_proximity, tangential=tangential,
                             on_surface=on_surface)
        ev = prob.evaluate(X)
        qp = assemble(prob, ev, 0.0)
        for _ in range(3):
            d = rng.normal(size=qp.g.shape)
            d /= np.linalg.norm(d)
            eps = 1e-6
            Xp, Xm = X.copy(), X.copy()
            Xp[1:] += eps * d.reshape(prob.T, -1)
            Xm[1:] -= eps * d.reshape(prob.T, -1)
            slope = (prob.evaluate(Xp).cost - prob.evaluate(Xm).cost) / (2 * eps)
            if exact:
                np.testing.assert_allclose(qp.g @ d, 0.5 * slope, rtol=1e-5, atol=1e-8)
            else:
                assert abs(qp.g @ d - 0.5 * slope) > 1e-4 * abs(slope)


def _kkt_violation(qp: QP, x: np.ndarray) -> float:
    """Largest violation of the box-QP optimality conditions (projected gradient)."""
    grad = qp.H.toarray() @ x + qp.g
    at_lb = x - qp.lb <= 1e-6
    at_ub = qp.ub - x <= 1e-6
    free = ~at_lb & ~at_ub
    viol = np.zeros_like(x)
    viol[free] = np.abs(grad[free])
    viol[at_lb] = np.maximum(0.0, -grad[at_lb])
    viol[at_ub] = np.maximum(0.0, grad[at_ub])
    return float(np.max(viol) / np.abs(qp.g).max())


@pytest.fixture(scope="module")
def boxed_qp(qp_case):
    """The real assembled QP with its box shrunk to half the unconstrained step."""
    prob, ev = qp_case
    qp = assemble(prob, ev, 1e-2)
    x_free = np.linalg.solve(qp.H.toarray(), -qp.g)
    half = 0.5 * np.abs(x_free) + 1e-3
    qp = dataclasses.replace(qp, lb=np.maximum(qp.lb, -half), ub=np.minimum(qp.ub, half))
    return qp, x_free


@pytest.mark.parametrize("backend", BACKENDS)
def test_backends_agree_when_the_box_binds(boxed_qp, backend):
    qp, x_free = boxed_qp
    reference = QPSolver("proxsuite", eps_abs=1e-11, unconstrained_first=False).solve(qp).x
    sol = QPSolver(backend, unconstrained_first=False).solve(qp)
    binding = (np.abs(reference - qp.lb) < 1e-6) | (np.abs(reference - qp.ub) < 1e-6)
    assert binding.sum() >= 5, "the box does not bind: the test would not compare anything"
    assert np.all(sol.x >= qp.lb) and np.all(sol.x <= qp.ub)
    np.testing.assert_allclose(sol.x, reference, rtol=0, atol=1e-4)
    assert _kkt_violation(qp, sol.x) < 1e-4
    assert sol.status != "unconstrained"
    # the shortcut sees the box binds (and solves the box QP by the banded active set)
    assert not np.all((x_free >= qp.lb) & (x_free <= qp.ub))
    shortcut = QPSolver(backend, unconstrained_first=True).solve(qp)
    assert shortcut.status != "unconstrained"
    np.testing.assert_allclose(shortcut.x, reference, rtol=0, atol=1e-4)


def test_box_active_set_is_the_box_qp_solution(boxed_qp):
    """The banded active set returns the box QP's unique minimiser: the tight ProxSuite
    reference to its tolerance, and the KKT conditions to 1e-9, on the real grasp-problem QP
    with a shrunk box and on many random boxes of it (some binding only at upper bounds, some
    only at lower ones, some not at all)."""
    qp, x_free = boxed_qp
    reference = QPSolver("proxsuite", eps_abs=1e-11, unconstrained_first=False).solve(qp).x
    x, rounds = box_banded_solve(qp)
    assert rounds >= 2  # the box binds: at least one active-set round after the free solve
    np.testing.assert_allclose(x, reference, rtol=0, atol=1e-6)
    assert _kkt_violation(qp, x) < 1e-9
    sol = QPSolver("proxsuite-sparse").solve(qp)  # the default path takes it
    assert sol.status == "box active set"
    np.testing.assert_allclose(sol.x, x, rtol=0, atol=0)
    rng = np.random.default_rng(11)
    for _ in range(20):
        lo = -np.abs(x_free) * rng.uniform(0.0, 1.5, qp.n) - rng.uniform(0, 1e-3, qp.n)
        hi = np.abs(x_free) * rng.uniform(0.0, 1.5, qp.n) + rng.uniform(0, 1e-3, qp.n)
        box = dataclasses.replace(qp, lb=lo, ub=hi)
        got = box_banded_solve(box)
        assert got is not None
        assert np.all(got[0] >= lo) and np.all(got[0] <= hi)
        assert _kkt_violation(box, got[0]) < 1e-9
    # rows present: not its problem
    assert box_banded_solve(dataclasses.replace(qp, C=sp.identity(qp.n, format="csc"),
                                                u=np.ones(qp.n))) is None


def test_unconstrained_shortcut_equals_dense_solve(qp_case):
    prob, ev = qp_case
    qp = assemble(prob, ev, 1e-2)
    x_ref = np.linalg.solve(qp.H.toarray(), -qp.g)
    wide = dataclasses.replace(qp, lb=np.full_like(qp.lb, -1e3), ub=np.full_like(qp.ub, 1e3))
    x = banded_solve(wide)
    np.testing.assert_allclose(x, x_ref, rtol=1e-9, atol=1e-12 * np.abs(x_ref).max())
    sol = QPSolver("proxsuite").solve(wide)
    assert sol.status == "unconstrained" and sol.iterations == 0
    np.testing.assert_allclose(sol.x, x_ref, rtol=1e-9, atol=1e-12 * np.abs(x_ref).max())
    # and the iterative backend on the same QP lands on the same point
    it = QPSolver("proxsuite", unconstrained_first=False).solve(wide)
    np.testing.assert_allclose(it.x, x_ref, rtol=0, atol=1e-5)


def test_banded_solve_rejects_an_indefinite_hessian(qp_case):
    prob, ev = qp_case
    qp = assemble(prob, ev, 0.0)
    values = qp.values.copy()
    values[qp.pattern.diagonal_index] -= 2 * np.abs(values).max()
    bad = dataclasses.replace(qp, values=values)
    assert banded_solve(bad) is None


@pytest.mark.parametrize("backend", ["proxsuite", "proxsuite-sparse"])
def test_reused_solver_sees_every_new_hessian(robot, sphere_gp, table_proximity, backend):
    """One QPSolver across Gauss-Newton iterations (warm-started, set up once): the second QP's
    Hessian has non-zeros where the first had exact zeros (hinge rows switched on), and the
    reused solver must still solve the second QP, not a stale one."""
    rng = np.random.default_rng(9)
    prob = small_problem(robot, sphere_gp, table_proximity)
    X1 = np.tile(robot.home, (prob.T + 1, 1))  # nothing near the table: hinge rows zero
    qp1 = assemble(prob, prob.evaluate(X1), 1e-2)
    qp2 = assemble(prob, prob.evaluate(trajectory(robot, rng, prob.T)), 1e-2)
    assert np.any((qp1.H.toarray() == 0) & (qp2.H.toarray() != 0)), \
        "the zero patterns do not differ"
    solver = QPSolver(backend, unconstrained_first=False)
    for qp in (qp1, qp2, qp1):
        x = solver.solve(qp).x
        fresh = QPSolver(backend, unconstrained_first=False).solve(qp).x
        # solver tolerance (eps_abs 1e-7, warm start) allows ~1e-5; a stale H is off by ~1
        np.testing.assert_allclose(x, fresh, rtol=0, atol=1e-4)
        assert _kkt_violation(qp, x) < 1e-5


def test_redamped_qp_equals_the_assembly_at_the_new_damping(qp_case):
    """A rejected step is solved again with only lambda changed: the re-damped QP is the
    assembly at the new lambda, entry for entry."""
    prob, ev = qp_case
    again = redamp(assemble(prob, ev, 0.01), 0.36)
    fresh = assemble(prob, ev, 0.37)
    np.testing.assert_allclose(again.values, fresh.values, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(again.g, fresh.g)
    assert not np.array_equal(again.values, assemble(prob, ev, 0.01).values)


def test_evaluation_equals_the_per_knot_states(robot, sphere_gp, table_proximity):
    """evaluate reads all knots from one batched FK (and the collision TVs its placements):
    every residual and Jacobian equals those from Pinocchio's per-knot states and the
    proximities computed from q alone."""
    prob = small_problem(robot, sphere_gp, table_proximity, T=4)
    X = trajectory(robot, np.random.default_rng(5), prob.T)
    ev = prob.evaluate(X)
    assert np.any(ev.residuals["table"] != 0)  # rows active: the reused placements matter
    states = KnotStates.stack([prob.kinematics.state(X[t]) for t in range(1, prob.T + 1)])
    assert states.placements is None  # stacked states carry none: compute_knots uses q
    for term in prob.terms:
        sub = states.take(term.knots - 1)
        request = term.tv.request(sub)
        reading = None if request is None else read_surface(sphere_gp, [request])[0]
        r, J = term.tv.residual(sub, reading, term.scale)
        np.testing.assert_allclose(ev.residuals[term.name], r, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(ev.jacobians[term.name], J, rtol=1e-9, atol=1e-9)
    # the self pairs too, gradients included (the twists are reused with the placements)
    self_model = ProximityModel(robot, (), self_pairs=robot.self_pairs)
    batch = KnotStates.from_batch(prob.kinematics.batch(X[1:]))
    assert batch.placements is not None and batch.robot is robot
    reused = self_model.compute_knots(batch, within=0.05)
    plain = self_model.compute_knots(batch.q, within=0.05)
    assert reused.near.any()
    np.testing.assert_array_equal(reused.near, plain.near)
    np.testing.assert_allclose(reused.distance, plain.distance, rtol=0, atol=1e-12)
    np.testing.assert_allclose(reused.gradient, plain.gradient, rtol=0, atol=1e-12)
