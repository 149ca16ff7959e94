"""The iterative grasp loop (paper Algorithm 1).

    GP: add initial random observation
    loop:  Q = plan(GP); (Q_p, contacts) = play(GP, real)
           if not contacts: (Q_p, contacts) = close()
           GP = update(contacts); backw(Q_p)

:func:`run_episode` is that loop, one named step a line (:class:`GraspLoop`: ``plan``,
``play``, ``close``, ``update``, ``backw``, then ``measure``, the metrics after the grasp, and
``stop``, the stopping rule; with outcome.lift, ``test`` after close: does the grasp hold?).
Each concern has its own room; the loop only wires them:

- planning: :class:`~uagrasp.experiments.planner.Planner` (belief, robot and workspace; never the
  truth), asked by the controller (:mod:`uagrasp.experiments.controllers`, a strategy);
- acting: :class:`~uagrasp.experiments.rollout.Rollout` (play and close on the true world);
- the belief: :class:`~uagrasp.experiments.belief.Belief` (the GP and its support);
- the truth: :class:`~uagrasp.experiments.truth.Truth` (the metrics, the coverage) and
  :class:`~uagrasp.experiments.outcome.OutcomeTest` (the lift test and the grasp's quality);
- the record: :class:`~uagrasp.experiments.record.GraspRecord` (one line a column).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from uagrasp.experiments.belief import SUPPORT_FOOT, Belief, make_belief
from uagrasp.experiments.controllers import (  # noqa: F401  (re-exported: the loop's API)
    CONTROLLERS,
    Controller,
    GraspContext,
    Oracle,
    controller,
    controller_names,
    register_controller,
)
from uagrasp.experiments.outcome import GraspOutcome, OutcomeTest
from uagrasp.experiments.planner import (  # noqa: F401  (re-exported)
    Planned,
    Planner,
    belief_surface_peak,
    belief_surface_variance,
)
from uagrasp.experiments.record import GraspRecord
from uagrasp.experiments.rollout import Rollout, Touched
from uagrasp.experiments.scenes import Scene
from uagrasp.experiments.sensing import Observed, Sensing
from uagrasp.experiments.settings import Settings
from uagrasp.experiments.truth import Truth
from uagrasp.gpisp import GPISP, Observations
from uagrasp.robot.homes import home_posture, robot_at_home  # noqa: F401  (re-exported)
from uagrasp.robot.model import Robot
from uagrasp.robot.sim import Contact, ContactSensor


@dataclass
class GraspTrace:
    """What recordings need of one grasp: the robot's configurations (M, nq) per phase
    (approach, closing, back), its contacts (world frame), the belief mesh its metrics were
    computed from (``belief_mesh``, world frame, may be empty) and the belief's observations
    after it (``observations``, as ``GPISP.observations``: the initial one, then every grasp's
    object contacts in order), from which recordings mesh the belief after each grasp at any
    resolution without running anything again."""

    approach: np.ndarray
    closing: np.ndarray
    back: np.ndarray
    contacts: list[Contact]
    belief_mesh: Any = None
    observations: Observations | None = None
    outcome: GraspOutcome | None = None  # outcome.lift: the lift test (its recording) and quality


@dataclass
class Episode:
    """One run: one controller on one scene."""

    scene: Scene
    controller: str
    records: list[GraspRecord] = field(default_factory=list)
    traces: list[GraspTrace] = field(default_factory=list)
    belief: GPISP | None = None
    stopped_early: bool = False


class GraspLoop:
    """The steps of Algorithm 1 on one scene, for one controller, with their shared state:
    the belief, the run's random stream ``rng``, the last plan and whether it self-stopped.

    Made by :func:`run_episode`; each method is one step of the paper's loop, in its order.
    """

    def __init__(self, settings: Settings, scene: Scene, ctrl: Controller, seed: int,
                 robot: Robot):
        loop = settings.loop
        self.settings, self.scene, self.ctrl, self.robot = settings, scene, ctrl, robot
        # Paired: seeded from (seed, sample) only, so every controller of a pair sees the same
        # sensor noise and bias draws.
        self.rng = np.random.default_rng([seed, scene.sample, 0x6A5])
        workspace = replace(scene.workspace, contact_tolerance=loop.contact_tolerance)
        self.planner = Planner(robot, workspace, settings.planner,
                               max_iterations=loop.max_iterations, backend=loop.backend,
                               check=loop.check_plan)
        sensor = ContactSensor(loop.point_noise_std, loop.normal_noise_std)
        self.rollout = Rollout(workspace.world(robot, scene.true_object), sensor,
                               loop.close_after_contact)
        self.sensing = Sensing(settings, robot)  # where the robot senses (issue 33)
        self.truth = Truth(settings, scene, robot, seed, self.rollout, self.sensing)
        self.belief = Belief(settings, workspace.table_top, scene.initial_point,
                             scene.initial_normal)
        self.table_top = workspace.table_top
        self.tester = (OutcomeTest(settings.outcome, self.rollout, scene.true_object)
                       if settings.outcome.lift else None)
        self.previous: np.ndarray | None = None  # the last grasp's trajectory
        self.self_stopped = False  # the last approach stopped at a self-contact only
        self.lifted: bool | None = None  # the last grasp's lift held (None: not tested)
        self.memory: dict[str, Any] = {}  # the controller's own, kept across grasps
        self.omega_hat: list[float] = []

    @property
    def gp(self) -> GPISP:
        """The belief's GPISP."""
        return self.belief.gp

    # --- Q = plan(GP) -------------------------------------------------------------------
    def plan(self, grasp: int) -> Planned:
        """The controller's choice for grasp ``grasp`` (1-based), planned on the belief; the
        truth is handed only to a controller that reads it (the oracle)."""
        context = GraspContext(grasp, self.belief, self.planner, self.rng, self.previous,
                               self.self_stopped, self.settings.loop,
                               self.truth if self.ctrl.reads_truth else None, self.lifted,
                               self.memory, self.sensing)
        planned = self.ctrl.choose(context)
        self.previous = planned.plan.trajectory
        return planned

    # --- (Q_p, contacts) = play(GP, real) -----------------------------------------------
    def play(self, planned: Planned) -> Touched:
        """Follow the plan until any robot body touches something (the truth, the table or
        itself)."""
        touched = self.rollout.play(planned, self.rng)
        self.self_stopped = touched.self_stop
        return touched

    # --- if not contacts: (Q_p, contacts) = close() ---------------------------------------
    def close(self, touched: Touched) -> Touched:
        """Close the fingers from where play() stopped (Rollout.close)."""
        return self.rollout.close(touched, self.rng)

    # --- beyond the paper: does the grasp hold? -----------------------------------------------
    def test(self, touched: Touched) -> GraspOutcome | None:
        """outcome.lift: the lift test and the analytic quality of the grasp, on the truth
        (experiments.outcome); the run's state is unchanged but for ``lifted``, which the next
        grasp's controller may read (a real robot knows whether its lift held). None when off."""
        if self.tester is None:
            return None
        outcome = self.tester(touched, self.rng)
        self.lifted = outcome.lifted
        return outcome

    # --- GP = update(contacts) ------------------------------------------------------------
    def update(self, touched: Touched) -> tuple[Observed, dict[str, Any], float]:
        """Add what the grasp's object contacts teach (experiments.sensing: under "body" each
        is a surface point and normal, the paper's update) to the belief.

        Returns (the observations added, the diagnosis read before adding them (see
        :func:`_diagnose`) with the coverage after, seconds)."""
        t0 = time.perf_counter()
        seen = self.sensing.observe(touched, self.gp, self.rng)
        t_observe = time.perf_counter() - t0
        diag = _diagnose(self.gp, self.belief.touches, seen, self.table_top)
        t0 = time.perf_counter()
        self.belief.add(seen.points, seen.normals, seen.value_noise_std, seen.gradient_noise_std)
        self.belief.add_free(seen.free_points, seen.free_values, seen.free_noise_std)
        t_update = t_observe + time.perf_counter() - t0
        diag.update(self.truth.probe.record(seen.points, seen.normals, self.belief.touches))
        return seen, diag, t_update

    # --- backw(Q_p) -----------------------------------------------------------------------
    def backw(self, touched: Touched) -> np.ndarray:
        """The way home (M, nq): open the fingers, then the approach backwards."""
        return self.rollout.backw(touched)

    # --- the metrics after the grasp, and the stopping rule ---------------------------------
    def measure(self) -> tuple[Any, float]:
        """eps, omega, IoU and Chamfer of the belief against the truth, and seconds."""
        return self.truth.measure(self.gp)

    def stop(self, m: Any, outcome: GraspOutcome | None = None) -> bool:
        """Paper IV-C's stopping criterion (loop.stop_on_flat_variance > 0): omega-hat fell
        by less than that fraction over the last 3 grasps. The robot cannot see the true
        surface: omega-hat is the variance on its belief's own zero-level surface. Beyond the
        paper, outcome.stop_on_hold ends the run at its first grasp that held."""
        if self.settings.outcome.stop_on_hold and outcome is not None and outcome.lifted:
            return True
        fraction = self.settings.loop.stop_on_flat_variance
        if fraction <= 0:
            return False
        mesh = getattr(m, "mesh", None)
        verts = np.asarray(mesh.vertices) if mesh is not None else np.zeros((0, 3))
        self.omega_hat.append(
            float(np.mean(self.gp.query(verts[:: max(1, len(verts) // 500)]).variance))
            if len(verts) else self.gp.max_variance)
        w = self.omega_hat
        return len(w) > 3 and (w[-4] - w[-1]) < fraction * max(w[-4], 1e-300)


def run_episode(settings: Settings, scene: Scene, controller_name: str | Controller,
                seed: int = 0, robot: Robot | None = None, keep_traces: bool = False,
                on_grasp: Callable[[GraspRecord], None] | None = None) -> Episode:
    """Run up to settings.loop.grasps grasps of one controller on one scene (Algorithm 1).

    Args:
        controller_name: a name of :func:`controller_names`, or a :class:`Controller`.
        robot: the robot (default: settings.robot.preset's), placed at loop.home.
        keep_traces: keep each grasp's :class:`GraspTrace` (motions, contacts, belief) in
            ``Episode.traces``, for recordings.
        on_grasp: called with each grasp's record as soon as it is made.

    The run's generator is seeded from (seed, scene.sample) only, so every controller of a
    pair sees the same sensor noise stream and bias draws: paired. Controllers that take the
    bias draw the same numbers in the same order (naive-bias and explore see the same biases).
    """
    ctrl = controller(controller_name, settings)
    if robot is None:
        from uagrasp.robot.presets import load_robot

        robot = load_robot(settings.robot.preset)
    run = GraspLoop(settings, scene, ctrl, seed, robot_at_home(robot, settings.loop.home))
    episode = Episode(scene, ctrl.name)
    for g in range(1, settings.loop.grasps + 1):
        planned = run.plan(g)                      # Q = plan(GP)
        touched = run.play(planned)                # (Q_p, contacts) = play(GP, real)
        touched = run.close(touched)               # if not contacts: (Q_p, contacts) = close()
        outcome = run.test(touched)                # (beyond the paper: does it hold? lift)
        seen, diag, t_update = run.update(touched)  # GP = update(contacts)
        back = run.backw(touched)                   # backw(Q_p)
        m, t_metrics = run.measure()
        record = _record(g, planned, touched, seen, diag, m, t_update, t_metrics,
                         scene.table.name, run.sensing.columns(seen), outcome)
        episode.records.append(record)
        if keep_traces:
            episode.traces.append(GraspTrace(touched.motion.path, touched.closing, back,
                                             touched.contacts, getattr(m, "mesh", None),
                                             run.gp.observations, outcome))
        if on_grasp is not None:
            on_grasp(record)
        if run.stop(m, outcome):
            episode.stopped_early = True
            break
    episode.belief = run.gp
    return episode


def _record(g: int, planned: Planned, touched: Touched, seen: Observed,
            diag: dict[str, Any], m: Any, t_update: float, t_metrics: float,
            table: str, sensing: dict[str, Any], outcome: GraspOutcome | None = None
            ) -> GraspRecord:
    """The record of grasp ``g`` (1-based) from its steps' results."""
    plan, motion, contacts = planned.plan, touched.motion, touched.contacts
    return GraspRecord(
        grasp=g, eps=float(m.approximation_error), omega=float(m.surface_variance),
        iou=float(m.iou), chamfer=float(m.chamfer), n_contacts=len(contacts),
        n_observations=len(seen.points), bodies=";".join(sorted({c.body for c in contacts})),
        table_hit=any(c.other == table for c in contacts), closed=touched.closed,
        plan_status=plan.status, plan_iterations=plan.n_iterations, biased=planned.biased,
        t_plan=planned.seconds, t_play=touched.t_play, t_close=touched.t_close,
        t_update=t_update, t_metrics=t_metrics, v_star=planned.v_star,
        first_touch=float(motion.time) if motion.contacts else float("nan"),
        self_stop=touched.self_stop, candidates=planned.candidates,
        replanned=planned.replanned, t_test=outcome.seconds if outcome is not None else 0.0,
        **diag, **(outcome.columns() if outcome is not None else {}), **planned.columns,
        **sensing)


def _diagnose(gp: GPISP, earlier: np.ndarray, seen: Observed, table_top: float
              ) -> dict[str, Any]:
    """Where the new surface observations landed, read before they update the belief
    (``earlier``: the robot's touches so far, (N, 3))."""
    if not len(seen.points):
        return {}
    pts = seen.points
    nz = seen.normals[:, 2]
    d = np.linalg.norm(pts[:, None] - earlier[None], axis=-1).min() if len(earlier) else np.nan
    return {"top_contacts": int(np.sum(nz > 0.7)), "side_contacts": int(np.sum(np.abs(nz) <= 0.7)),
            "bottom_contacts": int(np.sum(nz < -0.7)),
            "v_contact": float(np.mean(gp.query(pts).variance)), "d_earlier": float(d),
            "min_height": float(pts[:, 2].min() - table_top)}


__all__ = ["SUPPORT_FOOT", "Episode", "GraspLoop", "GraspRecord", "GraspTrace", "Planned",
           "Touched", "make_belief", "run_episode"]
