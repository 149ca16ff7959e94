"""The iterative grasp loop (paper Algorithm 1) and its controllers (paper IV-C).

    GP: add initial random observation
    loop:  Q = plan(GP); (Q_p, contacts) = play(GP, real)
           if not contacts: (Q_p, contacts) = close()
           GP = update(contacts); backw(Q_p)

:func:`run_episode` is that loop, one named step a line (:class:`GraspLoop`: ``plan``,
``play``, ``close``, ``update``, ``backw``, then ``measure``, the metrics after the grasp).

The controllers and homes live in :mod:`uagrasp.experiments.controllers` (re-exported here).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from uagrasp.errors import SolverError
from uagrasp.experiments.controllers import (  # noqa: F401  (re-exported: the loop's API)
    CONTROLLERS,
    HOMES,
    Controller,
    Oracle,
    controller,
    controller_names,
    home_posture,
    register_controller,
)
from uagrasp.experiments.coverage import SurfaceProbe
from uagrasp.experiments.scenes import Scene
from uagrasp.experiments.settings import Settings
from uagrasp.gpisp import GPISP, Observations
from uagrasp.gpisp.metrics import evaluate as shape_metrics
from uagrasp.robot.kinematics import Kinematics
from uagrasp.robot.model import Robot
from uagrasp.robot.proximity import ProximityModel
from uagrasp.robot.sim import Contact, ContactSensor, Motion, World
from uagrasp.taskspace.grasp import grasp_problem
from uagrasp.taskspace.solver import GaussNewton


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
    pts = np.asarray(gp.observations.points)
    if not len(pts):
        return 0.0, None
    from uagrasp.gpisp.meshing import zero_level_mesh

    mesh = zero_level_mesh(gp, pts.min(0) - margin, pts.max(0) + margin, resolution)
    if not len(mesh.vertices):
        return 0.0, None
    verts = np.asarray(mesh.vertices)[:: max(1, len(mesh.vertices) // 400)]
    res = gp.query(verts)
    var = np.asarray(res.variance)
    g = np.asarray(res.gradient)
    nz = g[:, 2] / np.maximum(np.linalg.norm(g, axis=1), 1e-12)
    ok = (nz > -0.5) & (verts[:, 2] > above)
    point = verts[np.argmax(np.where(ok, var, -np.inf))].copy() if ok.any() else None
    return float(np.max(var)), point


@dataclass
class GraspRecord:
    """What happened in one grasp, and the belief's quality after it (paper V-A-1)."""

    grasp: int
    eps: float
    omega: float
    iou: float
    chamfer: float
    n_contacts: int
    n_observations: int
    bodies: str
    table_hit: bool
    closed: bool
    plan_status: str
    plan_iterations: int
    biased: bool
    t_plan: float
    t_play: float
    t_close: float
    t_update: float
    t_metrics: float
    # Diagnosis (docs/paper/diagnosis.md): where and how the grasp touched.
    v_star: float = float("nan")  # the explore target V* of this grasp's plan
    first_touch: float = float("nan")  # play()'s stop time in knots (nan: no touch)
    self_stop: bool = False  # the approach stopped at a self-contact
    top_contacts: int = 0  # observations with an upward normal (n_z > 0.7)
    side_contacts: int = 0  # |n_z| <= 0.7
    bottom_contacts: int = 0  # n_z < -0.7
    v_contact: float = float("nan")  # mean V at the new observations, before the update
    d_earlier: float = float("nan")  # the new observations' least distance to earlier ones, m
    min_height: float = float("nan")  # lowest new observation above the table top, m
    candidates: int = 1  # plans considered for this grasp
    # Coverage (experiments.coverage, reads the truth; never seen by a controller): the new
    # observations in the object's lower half and on its far side, each one's height fraction
    # and face, and the share of the exposed true surface within 3 cm of an observation after
    # the grasp.
    low_contacts: int = 0
    far_contacts: int = 0
    heights: str = ""
    faces: str = ""
    coverage: float = float("nan")
    # loop.check_plan: 0 the plan's dry run was clear (or no check); 2 it stopped at the robot
    # or the table and the plan was played only up to there (1, a constrained repair, was
    # removed with loop.repair_rounds: docs/paper/variants.md).
    replanned: int = 0

    def row(self) -> dict[str, Any]:
        return dict(self.__dict__)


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


@dataclass
class Episode:
    """One run: one controller on one scene."""

    scene: Scene
    controller: str
    records: list[GraspRecord] = field(default_factory=list)
    traces: list[GraspTrace] = field(default_factory=list)
    belief: GPISP | None = None
    stopped_early: bool = False


SUPPORT_FOOT = 0.01
"""Metres above the known table top of belief.table_support's wall-foot observations."""


def make_belief(settings: Settings) -> GPISP:
    b = settings.belief
    return GPISP(length_scale=b.length_scale, signal_std=b.signal_std, prior_mean=b.prior_mean,
                 value_noise_std=b.value_noise_std, gradient_noise_std=b.gradient_noise_std)


@dataclass(frozen=True)
class Planned:
    """What plan() chose: the plan (a taskspace Plan), the explore target V* (nan: not aware),
    whether its start was biased (IV-C), how many plans were considered, and seconds spent."""

    plan: Any
    v_star: float
    biased: bool
    candidates: int
    seconds: float
    replanned: int = 0  # see GraspRecord.replanned
    # What play() follows when it is not the plan's own trajectory (loop.check_plan: the plan
    # cut where its dry run stopped), (M, nq).
    play_trajectory: np.ndarray | None = None


@dataclass
class Touched:
    """What play() and close() did: play's motion, every contact (play's, then close's new
    ones), the closing path (M, nq; empty when the fingers did not close), and seconds."""

    motion: Motion
    contacts: list[Contact]
    closing: np.ndarray
    self_stop: bool
    t_play: float
    closed: bool = False
    t_close: float = 0.0


class GraspLoop:
    """The steps of Algorithm 1 on one scene, for one controller, with their shared state:
    the world (the hidden truth), the belief ``gp`` and the run's random stream ``rng``.

    Made by :func:`run_episode`; each method is one step of the paper's loop, in its order.
    """

    def __init__(self, settings: Settings, scene: Scene, ctrl: Controller, seed: int,
                 robot: Robot):
        loop = settings.loop
        self.settings, self.scene, self.ctrl, self.robot = settings, scene, ctrl, robot
        # Paired: seeded from (seed, sample) only, so every controller of a pair sees the same
        # sensor noise and bias draws.
        self.rng = np.random.default_rng([seed, scene.sample, 0x6A5])
        self.world = World(robot, scene.true_object, scene.table,
                           contact_tolerance=loop.contact_tolerance)
        self.env = ProximityModel(robot, [scene.table])
        self.self_model = ProximityModel(robot, (), self_pairs=robot.self_pairs)
        self.kin = Kinematics(robot)
        # What the robot knows of the world without touching it: its own body and the table.
        # The dry run's contact tolerance is 2.5x play's, so that a plan it passes cannot stop
        # at either in play() (conservative advancement keeps every gap above half the dry
        # run's tolerance, 1.25x play's, between its samples).
        self.known = (World(robot, None, scene.table,
                            contact_tolerance=min(2.5 * loop.contact_tolerance, 0.049))
                      if loop.check_plan else None)
        self.sensor = ContactSensor(loop.point_noise_std, loop.normal_noise_std)
        self.solver = GaussNewton(max_iterations=loop.max_iterations, backend=loop.backend)
        self.gp = make_belief(settings)
        self.support: list[np.ndarray] = []  # belief.table_support's points on the table
        # The robot's own touches (the initial observation, then every grasp's), without the
        # support observations: what the coverage and the repeat diagnosis count.
        self.touches = scene.initial_point[None].copy()
        self.gp.add(scene.initial_point[None], scene.initial_normal[None])
        self.truth = scene.true_object.mesh()
        self.lower, self.upper = scene.metric_box(settings.metrics.padding)
        self.spacing = float(np.max(self.upper - self.lower)) / settings.metrics.resolution
        # The same surface samples after every grasp, so omega's changes are the belief's alone.
        self.metric_seed = [seed, scene.sample, 0x3E7]
        self.table_top = float(scene.table.bounds()[1, 2])
        self._add_support(self.touches, scene.initial_normal[None])
        # Joint 1's placement is the arm's base: "near" and "far" faces are seen from there.
        base = np.asarray(robot.model.jointPlacements[1].translation)[:2]
        self.probe = SurfaceProbe.of(scene.true_object, base, seed=scene.sample)
        self.robot_bodies = {b.name for b in robot.bodies}
        self.arm = [k for k in range(robot.nv) if k not in robot.hand_dofs]
        self.previous: np.ndarray | None = None  # the last grasp's trajectory
        self.self_stopped = False  # the last approach stopped at a self-contact only
        self.omega_hat: list[float] = []

    # --- Q = plan(GP) -------------------------------------------------------------------
    def plan(self) -> Planned:
        """Plan the next grasp on the belief (never the truth), with the controller's variance
        targets, and the random approach bias of IV-C when the plan repeats the last one."""
        t0 = time.perf_counter()
        loop, planner, ctrl = self.settings.loop, self.settings.planner, self.ctrl
        # V* relative to the belief (its largest V on its own surface, with a floor), so that
        # the explore target can be reached (the prior variance cannot be, on the belief).
        v_star = float("nan")
        if ctrl.aware:
            v_star = max(belief_surface_variance(self.gp), planner.variance_floor)
        targets = ctrl.variance_targets(v_star, len(self.robot.hand.fingertips))
        if isinstance(ctrl, Oracle):
            return self._oracle(targets, v_star, t0)
        problem = self._problem(targets)
        plan = _plan(self.solver, problem, self.previous if loop.warm_start else None)
        biased = False
        # After a self-stopped grasp the belief is unchanged, so the plan would repeat and
        # fail the same way: every controller gets the bias then (a recovery, not exploration).
        if (ctrl.repeat_bias or self.self_stopped) and self._repeats(plan):
            plan = _plan(self.solver, problem, self._biased_start(plan, problem))
            biased = True
        plan, replanned, cut = self._checked(plan)
        self.previous = plan.trajectory
        return Planned(plan, v_star, biased, 1, time.perf_counter() - t0, replanned, cut)

    def _problem(self, targets: Any) -> Any:
        """The grasp problem of IV-D-3 on the belief, with the controller's variance targets."""
        return grasp_problem(self.robot, self.gp, self.env, self.settings.planner, targets,
                             self_proximity=self.self_model)

    def _oracle(self, targets: Any, v_star: float, t0: float) -> Planned:
        """The Oracle's choice (it reads the truth): the plain plan, then plans from biased
        starts of it (the random approach bias of IV-C), ``candidates`` plans in all, each
        checked, played and closed on the true world and added to a copy of the belief; the
        plan whose copy has the lowest eps is kept."""
        ctrl = self.ctrl
        assert isinstance(ctrl, Oracle)
        problem = self._problem(targets)
        first = _plan(self.solver, problem,
                      self.previous if self.settings.loop.warm_start else None)
        options = [(first, False)] + [(_plan(self.solver, problem,
                                             self._biased_start(first, problem)), True)
                                      for _ in range(ctrl.candidates - 1)]
        best: tuple[float, Planned] | None = None
        for p, biased in options:
            p, replanned, cut = self._checked(p)
            planned = Planned(p, v_star, biased, len(options), 0.0, replanned, cut)
            eps = self._eps_after(planned)
            if best is None or eps < best[0]:
                best = (eps, planned)
        assert best is not None
        chosen = best[1]
        self.previous = chosen.plan.trajectory
        return replace(chosen, seconds=time.perf_counter() - t0)

    def _eps_after(self, planned: Planned) -> float:
        """eps of the belief after ``planned`` were played, closed and its contacts added,
        on copies: the belief, the run's random stream and the loop's state are unchanged."""
        rng, stopped = self.rng, self.self_stopped
        self.rng = copy.deepcopy(rng)
        try:
            touched = self.close(self.play(planned))
        finally:
            self.rng, self.self_stopped = rng, stopped
        obs = [c for c in touched.contacts if c.observation]
        gp = self.gp
        if obs:
            gp = gp.copy()
            pts = np.array([c.point for c in obs])
            nrm = np.array([c.normal for c in obs])
            gp.add(pts, nrm)
            self._add_support(pts, nrm, gp)
        m = shape_metrics(gp, self.truth, lower=self.lower, upper=self.upper,
                          spacing=self.spacing, n_samples=16,
                          rng=np.random.default_rng(self.metric_seed))
        return float(m.approximation_error)

    def _dry_run(self, trajectory: np.ndarray) -> Motion | None:
        """The trajectory followed against the known world (the robot itself and the table;
        None without loop.check_plan)."""
        return None if self.known is None else self.known.play(trajectory)

    def _checked(self, plan: Any) -> tuple[Any, int, np.ndarray | None]:
        """loop.check_plan: (the plan, GraspRecord.replanned's code, what play() follows
        instead of the plan's trajectory, or None).

        A plan whose dry run stops is cut where it stopped: every configuration up to that
        stop keeps every gap above half the dry run's tolerance (conservative advancement),
        more than play()'s, so play() cannot stop at the robot or the table on the cut plan,
        and close() then runs from its end instead of the grasp being lost."""
        dry = self._dry_run(plan.trajectory)
        if dry is None or not dry.contacts:
            return plan, 0, None
        return plan, 2, _cut(plan.trajectory, dry)

    def _repeats(self, plan: Any) -> bool:
        """The plan ends within loop.repeat_tolerance (rad, max abs) of the last one."""
        return self.previous is not None and bool(
            np.max(np.abs(plan.trajectory[-1] - self.previous[-1]))
            < self.settings.loop.repeat_tolerance)

    def _biased_start(self, plan: Any, problem: Any) -> np.ndarray:
        """Paper IV-C, against repeating the same grasp: the plan with a slight random bias of
        the arm joints (std loop.repeat_bias, rad) growing along the knots, (T + 1, nq)."""
        robot = self.robot
        bias = np.zeros(robot.nv)
        bias[self.arm] = self.rng.normal(0.0, self.settings.loop.repeat_bias, len(self.arm))
        ramp = np.linspace(0.0, 1.0, problem.T + 1)[:, None]
        return np.clip(plan.trajectory + ramp * bias, robot.lower, robot.upper)

    # --- (Q_p, contacts) = play(GP, real) -----------------------------------------------
    def play(self, planned: Planned) -> Touched:
        """Follow the plan until any robot body touches something (the truth, the table or
        itself)."""
        t0 = time.perf_counter()
        path = (planned.plan.trajectory if planned.play_trajectory is None
                else planned.play_trajectory)
        motion = self.world.play(path, self.sensor, self.rng)
        t_play = time.perf_counter() - t0
        contacts = list(motion.contacts)
        self.self_stopped = bool(contacts) and all(c.other in self.robot_bodies
                                                   for c in contacts)
        return Touched(motion, contacts, np.zeros((0, self.robot.nq)), self.self_stopped, t_play)

    # --- if not contacts: (Q_p, contacts) = close() ---------------------------------------
    def close(self, touched: Touched) -> Touched:
        """Close the fingers from where play() stopped. Algorithm 1 closes them only when
        play() touched nothing; loop.close_after_contact (beyond the paper) also after an
        object contact, for more contacts per grasp. A closing contact within 2 mm of one of
        play's is the same contact and is not counted twice."""
        if touched.contacts and not (self.settings.loop.close_after_contact
                                     and touched.motion.touched):
            return touched
        t0 = time.perf_counter()
        fingers = self.world.close(touched.motion.q, self.sensor, self.rng)
        touched.t_close = time.perf_counter() - t0
        known = [c.true_point for c in touched.contacts]
        touched.contacts += [c for c in fingers.contacts
                             if all(np.linalg.norm(c.true_point - p) > 2e-3 for p in known)]
        touched.closing = fingers.path
        touched.closed = True
        return touched

    # --- GP = update(contacts) ------------------------------------------------------------
    def update(self, touched: Touched) -> tuple[list[Contact], dict[str, Any], float]:
        """Add each object contact to the belief as a surface point and normal.

        Returns (the observations added, the diagnosis read before adding them (see
        :func:`_diagnose`), seconds)."""
        obs = [c for c in touched.contacts if c.observation]
        diag = _diagnose(self.gp, self.touches, obs, self.table_top)
        t0 = time.perf_counter()
        pts = np.array([c.point for c in obs]).reshape(-1, 3)
        nrm = np.array([c.normal for c in obs]).reshape(-1, 3)
        if obs:
            self.gp.add(pts, nrm)
            self._add_support(pts, nrm)
        t_update = time.perf_counter() - t0
        self.touches = np.vstack([self.touches, pts])
        diag.update(self.probe.record(pts, nrm, self.touches))
        return obs, diag, t_update

    def _add_support(self, touches: np.ndarray, normals: np.ndarray,
                     gp: GPISP | None = None) -> None:
        """belief.table_support: below each touch on a wall (outward normal |n_z| <= 0.7)
        more than belief.support_spacing above the table, a support observation at the wall's
        foot, SUPPORT_FOOT above the known table top, with the touch's horizontal normal (the
        wall continues down to the table); none within support_spacing of another. Added to
        ``gp`` (default the belief; the belief's support points are then remembered)."""
        b = self.settings.belief
        if not b.table_support:
            return
        new: list[np.ndarray] = []
        normal: list[np.ndarray] = []
        for p, n in zip(touches, normals):
            h = np.array([n[0], n[1], 0.0])
            if abs(n[2]) > 0.7 or p[2] - self.table_top < b.support_spacing:
                continue
            foot = np.array([p[0], p[1], self.table_top + SUPPORT_FOOT])
            if any(np.linalg.norm(foot - o) < b.support_spacing for o in self.support + new):
                continue
            new.append(foot)
            normal.append(h / np.linalg.norm(h))
        if new:
            (self.gp if gp is None else gp).add(np.array(new), np.array(normal))
            if gp is None:
                self.support += new

    # --- backw(Q_p) -----------------------------------------------------------------------
    def backw(self, touched: Touched) -> np.ndarray:
        """The way home (M, nq): open the fingers along the closing path, then play the
        approach backwards."""
        return np.vstack([touched.closing[::-1], self.world.backw(touched.motion)])

    # --- the metrics after the grasp --------------------------------------------------------
    def measure(self) -> tuple[Any, float]:
        """eps, omega, IoU and Chamfer of the belief against the truth (gpisp.metrics), in
        the metric box, with the same surface samples after every grasp; and seconds."""
        t0 = time.perf_counter()
        metrics = self.settings.metrics
        m = shape_metrics(self.gp, self.truth, lower=self.lower, upper=self.upper,
                          spacing=self.spacing, n_samples=metrics.surface_samples,
                          rng=np.random.default_rng(self.metric_seed))
        return m, time.perf_counter() - t0

    def variance_flat(self, m: Any) -> bool:
        """Paper IV-C's stopping criterion (loop.stop_on_flat_variance > 0): omega-hat fell
        by less than that fraction over the last 3 grasps. The robot cannot see the true
        surface: omega-hat is the variance on its belief's own zero-level surface."""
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
        keep_traces: keep each grasp's :class:`GraspTrace` (motions, contacts, belief) in
            ``Episode.traces``, for recordings.
        on_grasp: called with each grasp's record as soon as it is made.

    The run's generator is seeded from (seed, scene.sample) only, so every controller of a
    pair sees the same sensor noise stream and bias draws: paired. Controllers that take the
    bias draw the same numbers in the same order (naive-bias and explore see the same biases).
    """
    ctrl = controller(controller_name, settings)
    run = GraspLoop(settings, scene, ctrl, seed, _robot_at_home(settings, robot))
    episode = Episode(scene, ctrl.name)
    for g in range(1, settings.loop.grasps + 1):
        planned = run.plan()                       # Q = plan(GP)
        touched = run.play(planned)                # (Q_p, contacts) = play(GP, real)
        touched = run.close(touched)               # if not contacts: (Q_p, contacts) = close()
        obs, diag, t_update = run.update(touched)  # GP = update(contacts)
        back = run.backw(touched)                  # backw(Q_p)
        m, t_metrics = run.measure()
        record = _record(g, planned, touched, obs, diag, m, t_update, t_metrics,
                         scene.table.name)
        episode.records.append(record)
        if keep_traces:
            episode.traces.append(GraspTrace(touched.motion.path, touched.closing, back,
                                             touched.contacts, getattr(m, "mesh", None),
                                             run.gp.observations))
        if on_grasp is not None:
            on_grasp(record)
        if run.variance_flat(m):
            episode.stopped_early = True
            break
    episode.belief = run.gp
    return episode


def _robot_at_home(settings: Settings, robot: Robot | None) -> Robot:
    """The robot (default: settings.robot.preset's) standing at loop.home."""
    if robot is None:
        from uagrasp.robot.presets import load_robot

        robot = load_robot(settings.robot.preset)
    home = home_posture(robot, settings.loop.home)
    if not np.array_equal(home, robot.home):
        robot = Robot(robot.urdf_path, hand=robot.hand, home=home)
    return robot


def _record(g: int, planned: Planned, touched: Touched, obs: list[Contact],
            diag: dict[str, Any], m: Any, t_update: float, t_metrics: float,
            table: str) -> GraspRecord:
    """The record of grasp ``g`` (1-based) from its steps' results."""
    plan, motion, contacts = planned.plan, touched.motion, touched.contacts
    return GraspRecord(
        grasp=g, eps=float(m.approximation_error), omega=float(m.surface_variance),
        iou=float(m.iou), chamfer=float(m.chamfer), n_contacts=len(contacts),
        n_observations=len(obs), bodies=";".join(sorted({c.body for c in contacts})),
        table_hit=any(c.other == table for c in contacts), closed=touched.closed,
        plan_status=plan.status, plan_iterations=plan.n_iterations, biased=planned.biased,
        t_plan=planned.seconds, t_play=touched.t_play, t_close=touched.t_close,
        t_update=t_update, t_metrics=t_metrics, v_star=planned.v_star,
        first_touch=float(motion.time) if motion.contacts else float("nan"),
        self_stop=touched.self_stop, candidates=planned.candidates,
        replanned=planned.replanned, **diag)


def _cut(trajectory: np.ndarray, dry: Motion) -> np.ndarray:
    """The knots of ``trajectory`` up to where its dry run ``dry`` stopped, then that stop
    configuration: (M, nq)."""
    knot = int(np.floor(dry.time))
    return np.vstack([trajectory[:knot + 1], dry.q[None]])


def _diagnose(gp: GPISP, earlier: np.ndarray, obs: list[Contact], table_top: float
              ) -> dict[str, Any]:
    """Where the new observations landed, read before they update the belief (``earlier``:
    the robot's touches so far, (N, 3))."""
    if not obs:
        return {}
    pts = np.array([c.point for c in obs])
    nz = np.array([c.normal[2] for c in obs])
    d = np.linalg.norm(pts[:, None] - earlier[None], axis=-1).min() if len(earlier) else np.nan
    return {"top_contacts": int(np.sum(nz > 0.7)), "side_contacts": int(np.sum(np.abs(nz) <= 0.7)),
            "bottom_contacts": int(np.sum(nz < -0.7)),
            "v_contact": float(np.mean(gp.query(pts).variance)), "d_earlier": float(d),
            "min_height": float(pts[:, 2].min() - table_top)}


def _plan(solver: GaussNewton, problem: Any, initial: np.ndarray | None) -> Any:
    """Plan; if the QP fails from a warm start, plan once more from the start configuration.

    A second failure propagates (the runner records the run as failed, with the QP status).
    """
    try:
        return solver.solve(problem, initial)
    except SolverError:
        if initial is None:
            raise
        return solver.solve(problem, None)
