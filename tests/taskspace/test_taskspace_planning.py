"""Behaviour of the planner: Gauss-Newton reaches targets, drives fingertips onto a known
surface, explores toward variance, and produces plans the robot can play."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace

import numpy as np
import pytest

from tests.robot.robot_helpers import overlapping_hand_configuration
from uagrasp.gpisp.model import GPISP
from uagrasp.robot import (
    HandSpec,
    Kinematics,
    ProximityModel,
    Sphere,
    World,
    WorldObject,
    default_table,
    pose,
)
from uagrasp.taskspace import (
    CollisionAvoidance,
    GaussNewton,
    GraspSettings,
    JointLimits,
    KnotStates,
    PositionTarget,
    Posture,
    SurfacePotential,
    TaskVariable,
    TrajectoryProblem,
    grasp_problem,
)
from uagrasp.taskspace.surface import SurfaceReading

HAND = HandSpec()


@dataclass(frozen=True, repr=False)
class FramePosition(TaskVariable):
    """A user-defined TV: phi = origin of a task frame (world, metres), dimension 3,
    J = the frame's linear Jacobian. Shows that subclassing TaskVariable is all it takes."""

    frame: str = HAND.palm_center

    @property
    def frames(self) -> tuple[str, ...]:
        return (self.frame,)

    def dim(self, nv: int) -> int:
        return 3

    def value(self, knots: KnotStates, reading: SurfaceReading | None):
        i = knots.frame([self.frame])[0]
        return knots.positions[:, i], knots.jacobians[:, i, :3, :]


def _within_limits(robot, X, tol=1e-9):
    return bool(np.all(robot.lower - tol <= X) and np.all(robot.upper + tol >= X))


@pytest.mark.parametrize("frame", [HAND.wrist, HAND.palm_center])
def test_gauss_newton_reaches_a_reachable_frame_target(robot, kinematics, frame):
    rng = np.random.default_rng(21)
    span = robot.upper - robot.lower
    q_goal = np.clip(robot.home + rng.uniform(-0.5, 0.5, robot.nv),
                     robot.lower + 0.1 * span, robot.upper - 0.1 * span)
    goal = kinematics.state(q_goal).positions[kinematics.state(q_goal).index(frame)]
    start = kinematics.state(robot.home).positions[kinematics.state(robot.home).index(frame)]
    assert np.linalg.norm(goal - start) > 0.05  # a real move
    prob = TrajectoryProblem(robot, robot.home, n_knots=8)
    prob.add(FramePosition("reach", target=tuple(goal), precision=1e5, frame=frame), knots=[8])
    prob.add(JointLimits("limits", precision=1e2, lower=tuple(robot.lower),
                         upper=tuple(robot.upper), margin=0.02))
    res = GaussNewton(max_iterations=50).solve(prob)
    final = kinematics.state(res.trajectory[-1])  # validates limits too
    err = np.linalg.norm(final.positions[final.index(frame)] - goal)
    assert err < 5e-3, f"{frame}: final error {err * 1000:.1f} mm ({res.status})"
    assert _within_limits(robot, res.trajectory)
    np.testing.assert_array_equal(res.trajectory[0], robot.home)
    # accepted steps never increase the cost
    accepted = [log.trial_cost for log in res.iterations if log.accepted]
    assert all(b <= a for a, b in itertools.pairwise(accepted))


def test_fingertips_reach_an_analytic_sphere(robot, kinematics, analytic_sphere):
    prob = TrajectoryProblem(robot, robot.home, n_knots=6, surface=analytic_sphere)
    knots, ramp = prob.ramp(3)
    prob.add(SurfacePotential("tips", precision=1e4, points=HAND.fingertips), knots, ramp)
    prob.add(JointLimits("limits", precision=1e2, lower=tuple(robot.lower),
                         upper=tuple(robot.upper), margin=0.02))
    before = analytic_sphere.query(kinematics.state(robot.home).positions[:3]).mean
    assert np.all(np.abs(before) > 0.01)  # the tips start away from the surface
    res = GaussNewton(max_iterations=40).solve(prob)
    tips = kinematics.state(res.trajectory[-1]).positions[:3]
    psi = analytic_sphere.query(tips).mean  # exact signed distance, metres
    assert np.all(np.abs(psi) < 3e-3), f"tip distances to the sphere (mm): {psi * 1000}"
    assert _within_limits(robot, res.trajectory)
    # the result reports the same residuals the problem evaluates at the final trajectory
    np.testing.assert_allclose(res.residuals["tips"][-1], np.sqrt(1e4) * psi, rtol=1e-9, atol=1e-12)


# --- the grasp problem on GPISP beliefs of spheres on the table ---------------------------------

# A 6 cm sphere with a one-sided GPISP belief (explore vs naive), and a 3 cm sphere resting on
# the table (top z = 0.69) with the analytic belief: its grasp brings the hand down to the table,
# so the table term has work to do.
SPHERES = {"large": (np.array([0.0, -0.65, 0.75]), 0.06),
           "small": (np.array([0.0, -0.6, 0.72]), 0.03)}


def one_sided_belief(center, radius) -> GPISP:
    """Eight contacts on the +x side of the sphere: the far side is unknown (high variance)."""
    rng = np.random.default_rng(1)
    dirs = np.array([1.0, 0.0, 0.3]) + 0.5 * rng.normal(size=(8, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    gp = GPISP()
    gp.add(center + radius * dirs, dirs)
    return gp


@pytest.fixture(scope="module")
def grasp_plans(robot, make_analytic_sphere):
    """(sphere, belief, problem, result) per plan name."""
    prox = ProximityModel(robot, [default_table()])
    center, radius = SPHERES["small"]
    side = np.array([1.0, 0.0, 0.3]) / np.linalg.norm([1.0, 0.0, 0.3])
    beliefs = {"large": one_sided_belief(*SPHERES["large"]),
               "small": make_analytic_sphere(center, radius, anchor=center + radius * side,
                                             scale=0.04)}
    # A reachable explore target, as the loop sets it (V* = max V on the belief's surface,
    # floored at GraspSettings.variance_floor): the floor, since V on these beliefs is lower.
    vmax = [GraspSettings().variance_floor] * 3
    # Ten knots (half the default) with the alignment over their last half, as by default.
    ten = GraspSettings(n_knots=10, align_knots=5)
    spec = {"naive": ("large", None, ten),
            "explore": ("large", vmax, ten),
            "explore_small": ("small", vmax, ten),
            # A strong variance pull (100 per (V/V* - 1)^2), so that without the table term
            # the tips are drawn into the table toward the unseen lower half.
            "explore_small_no_table": ("small", vmax, replace(ten, table_precision=0.0,
                                                               variance_precision=100.0))}
    plans = {}
    for name, (sphere, target, settings) in spec.items():
        belief = beliefs[sphere]
        assert belief.max_variance == 1.0
        prob = grasp_problem(robot, belief, prox, settings, variance_target=target)
        plans[name] = (sphere, belief, prob, GaussNewton().solve(prob))
    return prox, plans


def test_explore_plan_reaches_higher_variance_than_naive(robot, kinematics, grasp_plans):
    _, plans = grasp_plans
    (_, gp, _, naive), (_, gp2, _, explore) = plans["naive"], plans["explore"]
    assert gp is gp2  # the same belief
    assert "variance" in explore.residuals and "variance" not in naive.residuals
    v_naive = gp.query(kinematics.state(naive.trajectory[-1]).positions[:3]).variance
    v_explore = gp.query(kinematics.state(explore.trajectory[-1]).positions[:3]).variance
    assert v_explore.mean() > 1.2 * v_naive.mean(), (v_naive, v_explore)


@pytest.mark.parametrize("name", ["naive", "explore", "explore_small"])
def test_grasp_plan_is_playable(robot, kinematics, grasp_plans, name):
    """Within limits, clear of the table at every knot and between knots, and World.play runs."""
    prox, plans = grasp_plans
    sphere, gp, prob, res = plans[name]
    X = res.trajectory
    assert X.shape == (prob.T + 1, robot.nv) and np.all(np.isfinite(X))
    assert _within_limits(robot, X)
    # the table margin keeps every knot clear of the table
    assert min(prox.distances(q).min() for q in X) > 0
    # the fingertips end near their target level of the belief (psi = tips_target, a
    # pre-grasp 2 cm outside by default)
    tips = kinematics.state(X[-1]).positions[:3]
    # naive: on it; explore trades some contact for variance; on the small sphere the unseen
    # (high-variance) side is its lower half, whose equator is at the table margin (3 cm): the
    # variance term pulls the tips toward it and the table term stops them several cm short.
    psi = np.abs(gp.query(tips).mean - GraspSettings().tips_target)
    assert np.all(psi < {"naive": 0.005, "explore": 0.015, "explore_small": 0.1}[name]), psi
    center, radius = SPHERES[sphere]
    world = World(robot, WorldObject("object", Sphere(radius), pose(center)))
    motion = world.play(X)
    assert _within_limits(robot, motion.path, tol=1e-6)
    # play checks the motion between knots too: it stops at the object, never at the table
    assert all(c.other != "table" for c in motion.contacts), [c.other for c in motion.contacts]


def test_without_the_table_term_the_plan_hits_the_table(grasp_plans):
    """The table check above can fail: the small-sphere explore plan, with a strong variance
    pull and table precision 0, goes through the table."""
    prox, plans = grasp_plans
    res = plans["explore_small_no_table"][3]
    assert min(prox.distances(q).min() for q in res.trajectory) < 0


# --- the approach terms of the grasp problem --------------------------------------------------

def test_grasp_problem_reach_and_approach_terms(robot, grasp_plans):
    """The reach term pulls the palm toward the contacts' centroid at the grasp knots; the
    fingers' belief-collision term acts on the approach knots only; both can be switched off."""
    prox, plans = grasp_plans
    _, gp, prob, _ = plans["explore"]
    terms = {t.tv.name: t for t in prob.terms}
    s = GraspSettings(n_knots=10, align_knots=5)
    grasp = set(range(prob.T - s.grasp_knots + 1, prob.T + 1))
    assert set(terms["reach"].knots.tolist()) == grasp
    np.testing.assert_allclose(terms["reach"].tv.target, gp.observations.points.mean(axis=0))
    assert set(terms["finger_belief_collision"].knots.tolist()) == set(range(1, prob.T + 1)) - grasp
    assert len(terms["palm_alignment"].knots) == min(s.align_knots, prob.T)
    off = grasp_problem(robot, gp, prox, replace(s, reach_precision=0.0, finger_belief_margin=0.0))
    names = {t.tv.name for t in off.terms}
    assert "reach" not in names and "finger_belief_collision" not in names


def test_finger_table_relief_lowers_the_fingers_margin_only(robot, grasp_plans):
    """finger_table_relief: the finger bodies' table pairs get table_margin - relief, every
    other body's keeps table_margin; the default is one margin for all."""
    prox, plans = grasp_plans
    _, gp, _, _ = plans["naive"]
    s = GraspSettings(n_knots=10, align_knots=5)
    table = {t.tv.name: t.tv for t in grasp_problem(robot, gp, prox, s).terms}["table"]
    assert table.margin == s.table_margin
    relieved = grasp_problem(robot, gp, prox, replace(s, finger_table_relief=0.02))
    table = {t.tv.name: t.tv for t in relieved.terms}["table"]
    finger = np.array([robot.bodies[b].finger >= 0 for b in prox.body])
    assert finger.any() and (~finger).any()
    np.testing.assert_allclose(table.margins[finger], s.table_margin - 0.02)
    np.testing.assert_allclose(table.margins[~finger], s.table_margin)
    assert table.reach == pytest.approx(s.table_margin + s.collision_activation)


def test_fingers_stay_out_of_the_belief_on_the_approach(robot, kinematics, grasp_plans):
    """Where the finger term acts, psi at the fingertips and pads stays near or above its
    margin; without the term the same plan puts fingers deeper into the belief."""
    prox, plans = grasp_plans
    _, gp, prob, res = plans["naive"]
    term = next(t for t in prob.terms if t.tv.name == "finger_belief_collision")
    frames = list(term.tv.point_frames)

    def worst(X):
        psi = []
        for k in term.knots:
            state = kinematics.state(X[k])
            psi.append(gp.query_mean(state.positions[[state.index(f) for f in frames]]))
        return float(np.min(psi))

    with_term = worst(res.trajectory)
    margin = term.tv.margins[0]
    assert with_term > margin - 0.01, with_term
    free = grasp_problem(robot, gp, prox,
                         GraspSettings(n_knots=10, align_knots=5, finger_belief_margin=0.0))
    without = worst(GaussNewton().solve(free).trajectory)
    assert with_term >= without - 1e-9, (with_term, without)


# --- the self-collision term -----------------------------------------------------------------

def test_self_collision_term_keeps_the_fingers_apart(robot):
    """A pull toward a pre-shape where two fingers overlap: with the robot's self pairs as a
    CollisionAvoidance term the plan stops them near the margin; without it they overlap."""
    self_model = ProximityModel(robot, (), self_pairs=robot.self_pairs)
    q_bad = overlapping_hand_configuration(robot, self_model, seed=5)  # fingers > 1 cm deep
    s = GraspSettings()

    def plan(with_term: bool) -> float:
        prob = TrajectoryProblem(robot, robot.home, n_knots=6)
        # 1e3 x the grasp problem's posture pull, over a whole radian
        prob.add(Posture("pre_shape", precision=10.0, reference=tuple(q_bad),
                         weights=tuple(np.ones(robot.nv))), knots=[6])
        prob.add(JointLimits("limits", precision=1e2, lower=tuple(robot.lower),
                             upper=tuple(robot.upper), margin=0.0))
        if with_term:
            prob.add(CollisionAvoidance("self_collision", precision=s.self_precision,
                                        proximity=self_model, margin=s.self_margin))
        X = GaussNewton(max_iterations=60).solve(prob).trajectory
        return float(min(self_model.distances(q).min() for q in X))  # over the knots

    without, with_term = plan(False), plan(True)
    assert without < -0.005, without
    assert with_term > 0.5 * s.self_margin, with_term  # a soft hinge: near the margin


def test_swept_self_constraint_keeps_the_segments_clear(robot):
    """The same pull toward overlapping fingers with the self pairs as a swept inequality:
    every knot keeps the margin exactly, and no point of the straight segments between knots
    comes nearer than the swept margin (sampled at 41 points per segment)."""
    self_model = ProximityModel(robot, (), self_pairs=robot.self_pairs)
    q_bad = overlapping_hand_configuration(robot, self_model, seed=5)
    prob = TrajectoryProblem(robot, robot.home, n_knots=6)
    prob.add(Posture("pre_shape", precision=10.0, reference=tuple(q_bad),
                     weights=tuple(np.ones(robot.nv))), knots=[6])
    prob.add(CollisionAvoidance("self_collision", proximity=self_model, margin=0.01,
                                swept=True, swept_margin=0.002), kind="ineq")
    res = GaussNewton(max_iterations=80).solve(prob)
    X = res.trajectory
    assert res.meets_constraints, res.violations
    assert min(self_model.distances(q).min() for q in X[1:]) > 0.01 - 1e-6
    along = min(self_model.distances(X[t] + s * (X[t + 1] - X[t])).min()
                for t in range(prob.T) for s in np.linspace(0, 1, 41))
    assert along > 0.002 - 1e-6
    # and the pull was real: the hand moved toward the pre-shape
    assert np.linalg.norm(X[-1] - q_bad) < 0.8 * np.linalg.norm(robot.home - q_bad)


def test_grasp_problem_with_collision_constraints_plans_feasibly(robot, grasp_plans):
    """planner.collision_constraints = 1: the table and self clearances are inequality rows
    (self with swept segments); the plan ends with both holding."""
    prox, plans = grasp_plans
    _, gp, _, _ = plans["naive"]
    s = GraspSettings(n_knots=10, align_knots=5, collision_constraints=1)
    prob = grasp_problem(robot, gp, prox, s)
    kinds = {t.name: t.kind.value for t in prob.terms}
    assert kinds["table"] == "ineq" and kinds["self_collision"] == "ineq"
    assert prob.terms[[t.name for t in prob.terms].index("self_collision")].tv.swept
    res = GaussNewton().solve(prob)
    assert res.violation < 1e-5, res.violations
    assert min(prox.distances(q).min() for q in res.trajectory[1:]) > s.table_margin - 1e-5


def test_grasp_problem_has_the_self_collision_term_unless_disabled(robot, grasp_plans):
    prox, plans = grasp_plans
    _, gp, prob, _ = plans["naive"]
    terms = {t.tv.name: t for t in prob.terms}
    term = terms["self_collision"]
    assert set(term.knots.tolist()) == set(range(1, prob.T + 1))
    assert term.tv.margin == GraspSettings().self_margin
    assert term.tv.proximity.size == len(robot.self_pairs)
    off = grasp_problem(robot, gp, prox, GraspSettings(n_knots=10, self_margin=0.0))
    assert "self_collision" not in {t.tv.name for t in off.terms}


# --- convergence is not fooled by an unreachable target -------------------------------------

@dataclass(frozen=True, repr=False)
class _Unreachable(TaskVariable):
    """phi = 0 everywhere (J = 0): a target of 1 can never be reached or approached, as the
    prior variance V_max = 1 could not be on the belief surface."""

    @property
    def frames(self):
        return ()

    def dim(self, nv):
        return 3

    def value(self, knots, reading):
        K = knots.positions.shape[0]
        return np.zeros((K, 3)), np.zeros((K, 3, knots.jacobians.shape[-1]))


def test_an_unreachable_constant_does_not_stop_the_solver_early(robot, kinematics):
    """The relative-decrease test alone stops as soon as a step gains little against the
    inflated cost; with the absolute part the plan converges as it would without the constant."""

    def problem(with_constant: bool):
        p = TrajectoryProblem(robot, robot.home, n_knots=10)
        knots, ramp = p.ramp(3)
        p.add(PositionTarget("reach", target=(0.05, -0.6, 0.8), precision=1e3,
                             points=("palm_center",)), knots, ramp)
        if with_constant:
            p.add(_Unreachable("constant", target=1.0, precision=1e6), knots, ramp)
        return p

    alone = GaussNewton().solve(problem(False))
    relative_only = GaussNewton(atol=np.inf).solve(problem(True))
    default = GaussNewton().solve(problem(True))
    assert alone.cost_terms["reach"] < 1e-3
    # relative only: the first step that gains less than 1e-3 of the constant stops the plan
    assert relative_only.n_iterations <= 2
    assert relative_only.cost_terms["reach"] > 10 * default.cost_terms["reach"]
    assert default.cost_terms["reach"] < 1e-4  # a 0.3 mm palm error at precision 1e3
    assert default.cost_terms["constant"] == pytest.approx(relative_only.cost_terms["constant"])


@dataclass(frozen=True, repr=False)
class _OwnResidual(FramePosition):
    """A user TV that overrides residual() with the signature of the base before
    ``root_weights`` existed: r = 2 sqrt(rho s) (phi - y*), so its rows are told apart."""

    def residual(self, knots, reading, scale=None):
        r, J = super().residual(knots, reading, scale)
        return 2.0 * r, 2.0 * J


def test_a_tv_with_its_own_residual_is_called_as_before_and_weights_come_once(robot):
    """evaluate() hands the precomputed sqrt weights only to TVs with the base residual; a TV
    that overrides residual() gets (knots, reading, scale) and its rows are its own."""
    target = (0.05, -0.6, 0.8)
    knots, scale = [2, 3], [0.25, 1.0]
    rows = {}
    for cls in (FramePosition, _OwnResidual):
        p = TrajectoryProblem(robot, robot.home, n_knots=3)
        p.add(cls("reach", target=target, precision=4.0), knots, scale)
        rows[cls.__name__] = p.evaluate(p.initial_trajectory()).residuals["reach"]
        np.testing.assert_allclose(p.terms[0].root_weights, np.sqrt(4.0 * np.array(scale)))
    np.testing.assert_allclose(rows["_OwnResidual"], 2.0 * rows["FramePosition"], rtol=1e-12)
    kin = Kinematics(robot, (HAND.palm_center,))
    phi = kin.state(robot.home).positions[kin.frame_names.index(HAND.palm_center)]
    want = np.sqrt(4.0 * np.array(scale))[:, None] * (phi - np.array(target))[None, :]
    np.testing.assert_allclose(rows["FramePosition"], want, rtol=1e-12, atol=1e-15)
