"""The grasp planner: the next grasp from a belief, a robot and a workspace, never the truth.

:class:`Planner` is the one place where the loop's planning knowledge lives:

- the explore target V* (:meth:`Planner.explore_target`: the largest variance on the belief's
  own surface, with the floor ``GraspSettings.variance_floor``);
- the start posture (``Planner.start``: the robot's home, the loop's q_1);
- the grasp problem of IV-D-3 (:meth:`Planner.problem`) and its solve, retried once from the
  start when the QP fails from a warm start (:meth:`Planner.solve`);
- the random approach bias of IV-C (:meth:`Planner.biased_start`);
- the plan's continuous check between knots against the table, the obstacles and the robot's
  own body (:meth:`Planner.check`) and the honest status of the result (:class:`Planned`).

The experiment's loop, its controllers (the oracle's candidates included) and a user's own
script call it alike; what it is given is all it knows.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uagrasp.errors import SolverError
from uagrasp.gpisp import GPISP
from uagrasp.robot.model import Robot
from uagrasp.robot.proximity import ProximityModel
from uagrasp.robot.sim import Motion, World
from uagrasp.robot.workspace import Workspace
from uagrasp.taskspace.grasp import GraspSettings, grasp_problem
from uagrasp.taskspace.problem import TrajectoryProblem
from uagrasp.taskspace.solver import GaussNewton, PlanResult


def belief_surface_variance(gp: GPISP, resolution: int = 20, margin: float = 0.1) -> float:
    """The largest V on the belief's own zero-level surface near its contacts (psi^2).

    The robot cannot see the true object: the box is the contacts' bounding box grown by
    ``margin`` metres (one length scale by default). 0 when the belief has no surface there.
    """
    return belief_surface_peak(gp, resolution, margin)[0]


def belief_surface_peak(gp: GPISP, resolution: int = 20, margin: float = 0.1,
                        above: float = -np.inf) -> tuple[float, np.ndarray | None]:
    """(largest V on the belief's zero-level surface, the world point (3,) where it is).

    As :func:`belief_surface_variance`, from the same surface sample; the point is chosen among
    the surface points a hand can reach: above the height ``above`` (m, world z) and with the
    belief's outward normal not pointing down (n_z > -0.5). (0, None) when the belief has no
    surface; (V max, None) when no point qualifies.
    """
    surface = _belief_surface(gp, resolution, margin)
    if surface is None:
        return 0.0, None
    verts, res = surface
    var = np.asarray(res.variance)
    g = np.asarray(res.gradient)
    nz = g[:, 2] / np.maximum(np.linalg.norm(g, axis=1), 1e-12)
    ok = (nz > -0.5) & (verts[:, 2] > above)
    point = verts[np.argmax(np.where(ok, var, -np.inf))].copy() if ok.any() else None
    return float(np.max(var)), point


def belief_surface_mean_variance(gp: GPISP, resolution: int = 20, margin: float = 0.1
                                 ) -> float:
    """The mean V on the belief's own zero-level surface near its contacts (psi^2; the box of
    :func:`belief_surface_variance`): the paper's omega-hat, what the robot can know of its
    belief's uncertainty. The prior variance when the belief has no surface there."""
    surface = _belief_surface(gp, resolution, margin)
    return gp.max_variance if surface is None else float(np.mean(surface[1].variance))


def _belief_surface(gp: GPISP, resolution: int, margin: float) -> tuple[np.ndarray, Any] | None:
    """(up to ~400 vertices (V, 3) of the belief's zero-level mesh in the contacts' box grown
    by ``margin`` m, the GP's query there), or None when it has none."""
    pts = np.asarray(gp.observations.surface_points)
    if not len(pts):
        return None
    from uagrasp.gpisp.meshing import zero_level_mesh

    mesh = zero_level_mesh(gp, pts.min(0) - margin, pts.max(0) + margin, resolution)
    if not len(mesh.vertices):
        return None
    verts = np.asarray(mesh.vertices)[:: max(1, len(mesh.vertices) // 400)]
    return verts, gp.query(verts)


@dataclass(frozen=True)
class Planned:
    """A planned grasp and its honest status.

    Attributes:
        plan: the solver's result (``plan.trajectory``: (T + 1, nq), rad, knot 0 the start).
        v_star: the explore target V* of the plan (psi^2; nan for a plan without the variance
            TV).
        biased: its start was the random approach bias of IV-C.
        candidates: how many plans were considered to choose it.
        seconds: wall time of planning (all candidates).
        replanned: 0 the continuous check passed or did not run, 2 it stopped at the robot or
            the table and the plan is played only up to there (results.csv's ``replanned``).
        play_trajectory: what play() follows when it is not the plan's own trajectory (the
            plan cut where its check stopped), (M, nq); None: the plan's trajectory.
        checked: the continuous check ran.
        columns: results.csv's optional columns the controller filled for this grasp (e.g.
            ``predicted_gain``: the record's optional fields of that name).
    """

    plan: PlanResult
    v_star: float
    biased: bool
    candidates: int
    seconds: float
    replanned: int = 0
    play_trajectory: np.ndarray | None = None
    checked: bool = False
    columns: dict[str, Any] = field(default_factory=dict)

    @property
    def trajectory(self) -> np.ndarray:
        """What is to be played (M, nq): the plan, or the plan cut where its check stopped."""
        return self.plan.trajectory if self.play_trajectory is None else self.play_trajectory

    @property
    def converged(self) -> bool:
        """The solver converged (a plan stopped at max_iterations never reads converged)."""
        return self.plan.converged

    @property
    def meets_constraints(self) -> bool | None:
        """Its constraint rows hold; None when the problem had none (PlanResult)."""
        return self.plan.meets_constraints

    @property
    def safe(self) -> bool | None:
        """The continuous check passed: the robot following the whole plan touches neither
        itself, the table nor an obstacle. None when it was not checked; False when it
        stopped (``trajectory`` is then cut before the stop, and safe to play)."""
        return None if not self.checked else self.replanned == 0


class Planner:
    """Plans grasps on a belief for one robot in one workspace.

    Args:
        robot: the robot, standing at its start posture (``robot.home``).
        workspace: the table and obstacles it knows (never the object).
        settings: the grasp problem's weights (default GraspSettings()).
        max_iterations, backend: the Gauss-Newton solver's (see GaussNewton); ``solver``
            replaces it whole.
        check: run the continuous check on every plan (:meth:`check`) and cut a plan where
            it stops (else plans are played as planned and ``Planned.safe`` is None).
    """

    def __init__(self, robot: Robot, workspace: Workspace | None = None,
                 settings: GraspSettings | None = None, *, max_iterations: int = 30,
                 backend: str = "proxsuite-sparse", check: bool = True,
                 solver: GaussNewton | None = None):
        self.robot = robot
        self.workspace = Workspace() if workspace is None else workspace
        self.settings = GraspSettings() if settings is None else settings
        self.env = self.workspace.proximity(robot)
        self.self_model = ProximityModel(robot, (), self_pairs=robot.self_pairs)
        self.solver = (GaussNewton(max_iterations=max_iterations, backend=backend)
                       if solver is None else solver)
        self.check_plans = bool(check)
        self._known: World | None = None
        self._start: np.ndarray | None = None
        self.arm = [k for k in range(robot.nv) if k not in robot.hand_dofs]

    @property
    def start(self) -> np.ndarray:
        """The start posture of every plan (nq,): the robot's home q_1, unless :meth:`at`
        states another."""
        return self.robot.home if self._start is None else self._start

    def at(self, start: np.ndarray) -> Planner:
        """This planner (its solver, proximities and known world shared) planning from the
        posture ``start`` (nq,), rad, inside the joint limits (InputError otherwise)."""
        other = copy.copy(self)
        other._start = self.robot.check_q(start, "start")
        other._known = self.known_world  # built once, shared
        return other

    @property
    def known_world(self) -> World:
        """The world of the continuous check (built at first use)."""
        if self._known is None:
            self._known = self.workspace.known_world(self.robot)
        return self._known

    # --- the problem ------------------------------------------------------------------------
    def explore_target(self, belief: GPISP) -> float:
        """V* (psi^2): the largest V on the belief's own surface, at least
        ``variance_floor``. Relative to the belief, so that the explore target can be reached:
        the prior variance sigma_p^2 cannot be, near the belief."""
        return max(belief_surface_variance(belief), self.settings.variance_floor)

    def problem(self, belief: GPISP, variance_targets: Sequence[float] | None = None
                ) -> TrajectoryProblem:
        """The grasp problem of IV-D-3 on ``belief`` with per-fingertip variance targets
        (psi^2, in ``HandSpec.fingertips`` order; None: no variance TV)."""
        return grasp_problem(self.robot, belief, self.env, self.settings, variance_targets,
                             start=self.start, self_proximity=self.self_model)

    def solve(self, problem: TrajectoryProblem, initial: np.ndarray | None = None,
              max_iterations: int | None = None) -> PlanResult:
        """Solve; if the QP fails from ``initial`` (a warm start, (T + 1, nq)), solve once
        more from the start posture. A second failure propagates (SolverError).
        ``max_iterations``: this solve's bound (None: the solver's; a candidate that may lose
        needs fewer)."""
        solver = self.solver
        if max_iterations is not None and max_iterations != solver.max_iterations:
            solver = dataclasses.replace(solver, max_iterations=int(max_iterations))
        try:
            return solver.solve(problem, initial)
        except SolverError:
            if initial is None:
                raise
            return solver.solve(problem, None)

    def biased_start(self, plan: PlanResult, rng: np.random.Generator, std: float
                     ) -> np.ndarray:
        """Paper IV-C, against repeating the same grasp: ``plan`` with a slight random bias of
        the arm joints (normal, ``std`` rad, from ``rng``) growing along the knots,
        (T + 1, nq), inside the joint limits."""
        robot = self.robot
        bias = np.zeros(robot.nv)
        bias[self.arm] = rng.normal(0.0, std, len(self.arm))
        ramp = np.linspace(0.0, 1.0, len(plan.trajectory))[:, None]
        return np.clip(plan.trajectory + ramp * bias, robot.lower, robot.upper)

    # --- the check ----------------------------------------------------------------------------
    def check(self, trajectory: np.ndarray) -> Motion:
        """The continuous check: ``trajectory`` (M, nq) followed, straight in joint space
        between its knots, against the robot's own body, the table and the obstacles (never
        the object) at the check's tolerance (Workspace.check_tolerance). The motion's
        ``contacts`` are empty when it passed; else it stopped at ``motion.time`` (knots)."""
        return self.known_world.play(trajectory)

    def finish(self, plan: PlanResult, v_star: float = float("nan"), biased: bool = False,
               candidates: int = 1, t0: float | None = None) -> Planned:
        """The :class:`Planned` of ``plan``: checked (when the planner checks), cut where its
        check stopped; ``t0``: perf_counter() when planning began (None: seconds 0)."""
        replanned, cut = 0, None
        if self.check_plans:
            dry = self.check(plan.trajectory)
            if dry.contacts:
                # Every configuration up to the stop keeps every gap above half the check's
                # tolerance (conservative advancement), more than play()'s: play() cannot stop
                # at the robot or the table on the cut plan, and close() runs from its end
                # instead of the grasp being lost.
                replanned, cut = 2, cut_at(plan.trajectory, dry)
        seconds = 0.0 if t0 is None else time.perf_counter() - t0
        return Planned(plan, v_star, biased, candidates, seconds, replanned, cut,
                       checked=self.check_plans)

    def plan(self, belief: GPISP, variance_targets: Sequence[float] | None = None,
             initial: np.ndarray | None = None) -> Planned:
        """One grasp on ``belief``: the problem, its solve (from ``initial``, else the start),
        the check. V* is the largest target given (nan without targets)."""
        t0 = time.perf_counter()
        plan = self.solve(self.problem(belief, variance_targets), initial)
        v_star = (max(float(v) for v in variance_targets) if variance_targets
                  else float("nan"))
        return self.finish(plan, v_star, t0=t0)


def cut_at(trajectory: np.ndarray, motion: Motion) -> np.ndarray:
    """The knots of ``trajectory`` up to where ``motion`` (its check) stopped, then that stop
    configuration: (M, nq)."""
    knot = int(np.floor(motion.time))
    return np.vstack([trajectory[:knot + 1], motion.q[None]])


def repeats(plan: PlanResult, previous: np.ndarray | None, tolerance: float) -> bool:
    """``plan`` ends within ``tolerance`` (rad, max abs) of ``previous`` (a trajectory)."""
    return previous is not None and bool(
        np.max(np.abs(plan.trajectory[-1] - previous[-1])) < tolerance)


__all__ = ["Planned", "Planner", "belief_surface_mean_variance", "belief_surface_peak",
           "belief_surface_variance", "cut_at", "repeats"]
