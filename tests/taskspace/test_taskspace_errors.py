"""Bad input raises the project's exceptions with a message naming the input; results are data;
a failing QP raises SolverError carrying its status."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from uagrasp.errors import ConfigError, InputError, SolverError, UagraspError
from uagrasp.robot import HandSpec, Kinematics
from uagrasp.taskspace import (
    FingertipVariance,
    GaussNewton,
    GraspSettings,
    IterationLog,
    JointLimits,
    PlanResult,
    Posture,
    QPSolver,
    SurfaceAlignment,
    SurfacePotential,
    TrajectoryProblem,
    assemble,
)

HAND = HandSpec()


def posture(robot, name="posture", **kw):
    return Posture(name, reference=tuple(robot.home), weights=tuple(np.ones(robot.nv)), **kw)


@pytest.fixture
def problem(robot, analytic_sphere):
    return TrajectoryProblem(robot, robot.home, n_knots=4, surface=analytic_sphere)


# --- task variables ------------------------------------------------------------------------------

@pytest.mark.parametrize("target", [np.nan, (0.0, np.inf, 0.0), "abc"])
def test_bad_targets_raise(target):
    with pytest.raises(InputError, match="target"):
        SurfacePotential("tips", target=target, points=HAND.fingertips)


@pytest.mark.parametrize("precision", [-1.0, np.nan, np.inf])
def test_bad_precision_raises(precision):
    with pytest.raises(InputError, match="precision"):
        SurfaceAlignment("align", precision=precision, points=HAND.fingertips)


def test_bad_task_variable_parameters_raise(robot):
    with pytest.raises(InputError, match="frame"):
        SurfacePotential("tips", points=())
    with pytest.raises(InputError, match="target"):
        FingertipVariance("var", target=(1.0, 1.0), points=HAND.fingertips)  # 2 targets, 3 tips
    with pytest.raises(InputError, match="target"):
        FingertipVariance("var", target=-1.0, points=HAND.fingertips)
    with pytest.raises(InputError, match="margin"):
        JointLimits("limits", lower=tuple(robot.lower), upper=tuple(robot.upper), margin=0.7)
    with pytest.raises(InputError, match="weights"):
        Posture("posture", reference=tuple(robot.home), weights=(1.0,) * (robot.nv - 1))


# --- problems ------------------------------------------------------------------------------------

def test_unknown_frame_raises_when_added(problem):
    tv = SurfacePotential("tips", points=(*HAND.fingertips, "pinky_tip"))
    with pytest.raises(InputError, match="pinky_tip"):
        problem.add(tv)
    assert problem.terms == []


@pytest.mark.parametrize("knots", [[0], [5], [1, 2, 2], [], [1.5], ["a"], slice(None)])
def test_knots_out_of_range_raise(robot, problem, knots):
    with pytest.raises(InputError, match="knots"):
        problem.add(posture(robot), knots=knots)


def test_bad_scale_raises(robot, problem):
    for scale in ([1.0, 2.0], [1.0, -1.0, 1.0, 1.0], [np.nan] * 4):
        with pytest.raises(InputError, match="scale"):
            problem.add(posture(robot), scale=scale)


def test_target_size_must_match_the_dimension(robot, problem):
    with pytest.raises(InputError, match="target has 2 values"):
        problem.add(SurfacePotential("tips", target=(0.0, 0.0), points=HAND.fingertips))
    with pytest.raises(InputError, match="nv = 14"):
        problem.add(Posture("posture", reference=(0.0,) * 3, weights=(1.0,) * 3))


def test_duplicate_term_names_raise(robot, problem):
    problem.add(posture(robot))
    with pytest.raises(InputError, match="already"):
        problem.add(posture(robot))


def test_belief_term_without_a_surface_raises(robot):
    prob = TrajectoryProblem(robot, robot.home, n_knots=3)
    prob.add(posture(robot))  # a configuration-space term is fine
    for tv in (SurfacePotential("tips", points=HAND.fingertips),
               SurfaceAlignment("align", points=HAND.fingertips),
               FingertipVariance("var", points=HAND.fingertips)):
        with pytest.raises(InputError, match="no surface"):
            prob.add(tv)


def test_bad_problem_arguments_raise(robot):
    with pytest.raises(InputError, match="n_knots"):
        TrajectoryProblem(robot, robot.home, n_knots=0)
    with pytest.raises(InputError, match="n_knots"):
        TrajectoryProblem(robot, robot.home, n_knots=2.5)
    with pytest.raises(InputError, match="start"):
        TrajectoryProblem(robot, robot.upper + 0.1, n_knots=3)
    with pytest.raises(InputError, match="metric"):
        TrajectoryProblem(robot, robot.home, n_knots=3, metric=np.ones(3))
    with pytest.raises(InputError, match="metric"):
        TrajectoryProblem(robot, robot.home, n_knots=3, metric=np.zeros(robot.nv))
    with pytest.raises(InputError, match="c_w"):
        TrajectoryProblem(robot, robot.home, n_knots=3, c_w=-1.0)


def test_wrong_trajectory_shapes_raise(robot, problem):
    problem.add(posture(robot))
    T, nv = problem.T, robot.nv
    for shape in ((T, nv), (T + 1, nv - 1), (nv,)):
        with pytest.raises(InputError, match="trajectory"):
            problem.evaluate(np.zeros(shape))
        with pytest.raises(InputError, match="initial trajectory"):
            GaussNewton().solve(problem, np.zeros(shape))
    X = problem.initial_trajectory()
    X[2, 3] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        problem.evaluate(X)
    with pytest.raises(InputError, match="non-finite"):
        GaussNewton().solve(problem, X)


def test_unknown_qp_backend_raises(robot, problem):
    with pytest.raises(InputError, match="no_such_solver"):
        QPSolver("no_such_solver")
    problem.add(posture(robot))
    with pytest.raises(InputError, match="no_such_solver"):
        GaussNewton(backend="no_such_solver").solve(problem)
    with pytest.raises(InputError):
        GaussNewton(max_iterations=0)


def test_grasp_settings_from_mapping():
    s = GraspSettings.from_mapping({"n_knots": 12, "tips_precision": "2e3"})
    assert s.n_knots == 12 and s.tips_precision == 2e3
    assert GraspSettings.from_mapping(dataclasses.asdict(s)) == s
    with pytest.raises(ConfigError, match="tip_precision"):
        GraspSettings.from_mapping({"tip_precision": 1.0})  # a typo is not ignored
    for bad in ({"n_knots": "many"}, {"n_knots": 10.5}, {"n_knots": True}, {"c_w": -1.0},
                {"c_w": float("nan")}, {"n_knots": 1}, {"grasp_knots": 30},
                {"finger_table_relief": 0.05}, {"finger_table_relief": -0.01}):
        with pytest.raises(ConfigError):
            GraspSettings.from_mapping(bad)
    assert issubclass(ConfigError, InputError) and issubclass(InputError, UagraspError)


# --- results and solver failures -----------------------------------------------------------------

def test_plan_result_is_data(robot, kinematics, analytic_sphere):
    prob = TrajectoryProblem(robot, robot.home, n_knots=5, surface=analytic_sphere)
    knots, ramp = prob.ramp(2)
    prob.add(SurfacePotential("tips", precision=1e3, points=HAND.fingertips), knots, ramp)
    prob.add(posture(robot, precision=1e-2))
    res = GaussNewton(max_iterations=10).solve(prob)
    assert isinstance(res, PlanResult) and res.status in ("converged", "max_iterations", "stalled")
    assert res.n_iterations == len(res.iterations) >= 1
    assert res.trajectory.shape == (prob.T + 1, robot.nv) and res.seconds > 0
    # per-term residuals at the term's knots, equal to a fresh evaluation of the trajectory
    ev = prob.evaluate(res.trajectory)
    assert set(res.residuals) == {"tips", "posture"}
    np.testing.assert_array_equal(res.term_knots["tips"], knots)
    np.testing.assert_array_equal(res.term_knots["posture"], np.arange(1, prob.T + 1))
    assert res.residuals["tips"].shape == (2, 3) and res.residuals["posture"].shape == (5, robot.nv)
    for name in res.residuals:
        np.testing.assert_allclose(res.residuals[name], ev.residuals[name], rtol=0, atol=1e-12)
    assert res.cost == pytest.approx(sum(res.cost_terms.values()))
    assert set(res.cost_terms) == {"tips", "posture", "transition"}
    # the log: costs chain (an accepted trial becomes the next iteration's cost)
    cost = res.iterations[0].cost
    for log in res.iterations:
        assert isinstance(log, IterationLog)
        assert log.cost == pytest.approx(cost)
        assert log.step >= 0 and log.qp_time >= 0 and log.eval_time >= 0 and log.damping > 0
        assert isinstance(log.qp_status, str) and log.qp_status
        assert set(log.cost_terms) == {"tips", "posture", "transition"}
        if log.accepted:
            assert log.trial_cost < log.cost
            cost = log.trial_cost
    assert res.cost == pytest.approx(cost)


@pytest.mark.parametrize("backend", ["proxsuite", "proxsuite-sparse", "piqp"])
def test_failing_qp_raises_solver_error_with_status(robot, analytic_sphere, backend):
    prob = TrajectoryProblem(robot, robot.home, n_knots=3, surface=analytic_sphere)
    prob.add(SurfacePotential("tips", precision=1e3, points=HAND.fingertips))
    qp = assemble(prob, prob.evaluate(prob.initial_trajectory()), 1e-2)
    g = qp.g.copy()
    g[5] = np.nan
    bad = dataclasses.replace(qp, g=g)
    solver = QPSolver(backend, max_iter=10, unconstrained_first=False)
    with pytest.raises(SolverError) as info:
        solver.solve(bad)
    assert info.value.status is not None and str(info.value.status)
    assert backend in str(info.value)
    # the same solver still solves a good QP afterwards
    assert np.all(np.isfinite(QPSolver(backend, unconstrained_first=False).solve(qp).x))


def test_gauss_newton_fails_fast_on_non_finite_linearisations(robot, analytic_sphere):
    """A belief that returns NaN gradients: GaussNewton raises SolverError naming the term
    before the NaN reaches the QP (where ProxSuite would spin to max_iter)."""
    class NaNGradient:
        max_variance = 1.0
        observations = None

        def query(self, points):
            r = analytic_sphere.query(points)
            return dataclasses.replace(r, gradient=np.full_like(r.gradient, np.nan))

        query_mean_gradient = query

    prob = TrajectoryProblem(robot, robot.home, n_knots=3, surface=NaNGradient())
    prob.add(posture(robot))
    prob.add(SurfacePotential("tips", precision=1e3, points=HAND.fingertips), knots=[2, 3])
    with pytest.raises(SolverError, match="tips") as info:
        GaussNewton(unconstrained_first=False, max_iterations=3).solve(prob)
    assert info.value.status == "non-finite" and info.value.details["knots"] == [2, 3]


def test_gauss_newton_names_the_term_when_a_nan_appears_after_a_step(robot, analytic_sphere):
    """The linearisation is finite at the start and NaN once the plan has moved: the QP of the
    accepted step is checked before it is solved, and the error names the term and knots."""
    start_tips = Kinematics(robot, HAND.fingertips).state(robot.home).positions

    class NaNAway:
        max_variance = 1.0
        observations = None

        def query(self, points):
            r = analytic_sphere.query(points)
            moved = np.linalg.norm(points - start_tips[:1], axis=-1).max() > 1e-6 \
                if points.shape[0] else False
            if moved:
                return dataclasses.replace(r, gradient=np.full_like(r.gradient, np.nan))
            return r

        query_mean_gradient = query

    prob = TrajectoryProblem(robot, robot.home, n_knots=3, surface=NaNAway())
    prob.add(posture(robot))
    prob.add(SurfacePotential("tips", precision=1e3, points=HAND.fingertips[:1]), knots=[3])
    with pytest.raises(SolverError, match="tips") as info:
        GaussNewton(max_iterations=5).solve(prob)
    assert info.value.status == "non-finite" and info.value.details["knots"] == [3]
