"""The iterative grasp loop (paper Algorithm 1) and its controllers (paper IV-C).

    GP: add initial random observation
    loop:  Q = plan(GP); (Q_p, contacts) = play(GP, real)
           if not contacts: (Q_p, contacts) = close()
           GP = update(contacts); backw(Q_p)

Controllers differ in the variance task variable (paper V-A) and, by default, in the repeat
bias of IV-C, which the paper gives to "repeating explore cases" (every controller gets it
after a grasp that stopped at a self-contact, see LoopSettings): "naive" has neither,
"explore" targets V_max at every fingertip (the paper's uncertainty-aware controller),
"exploit" targets 0, "mixed" lets the thumb explore while fingers 1 and 2 exploit.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uagrasp.experiments.scenes import Scene
from uagrasp.experiments.settings import Settings
from uagrasp.gpisp import GPISP
from uagrasp.gpisp.metrics import evaluate as shape_metrics
from uagrasp.robot.kinematics import Kinematics
from uagrasp.robot.model import Robot
from uagrasp.robot.proximity import ProximityModel
from uagrasp.robot.sim import Contact, ContactSensor, World
from uagrasp.taskspace.grasp import grasp_problem
from uagrasp.taskspace.solver import GaussNewton
from uagrasp.errors import InputError, SolverError

@dataclass(frozen=True)
class Controller:
    """A controller of paper IV-C: what the variance TV targets, and who takes the random bias.

    Attributes:
        name: as on the command line.
        variance: None (no variance TV: naive), "explore" (V* at every fingertip), "exploit"
            (0 at every fingertip) or "mixed" (thumb explores, fingers 1 and 2 exploit).
        repeat_bias: takes the random approach bias of IV-C when its plan repeats the last one.
    """

    name: str
    variance: str | None
    repeat_bias: bool

    @property
    def aware(self) -> bool:
        """Uncertainty aware: it has the variance TV (and chooses among candidates by V)."""
        return self.variance is not None

    def variance_targets(self, v_star: float, n_fingers: int) -> list[float] | None:
        """Per-fingertip targets of the variance TV (None: no variance TV)."""
        if self.variance is None:
            return None
        if self.variance == "explore":
            return [v_star] * n_fingers
        if self.variance == "exploit":
            return [0.0] * n_fingers
        return [0.0] * (n_fingers - 1) + [v_star]


_CONTROLLERS = {c.name: c for c in (
    Controller("naive", None, False),
    # The fair baseline: naive with exactly explore's random bias, from the same draws.
    Controller("naive-bias", None, True),
    Controller("explore", "explore", True),
    Controller("exploit", "exploit", True),
    Controller("mixed", "mixed", True),
)}
CONTROLLERS = tuple(_CONTROLLERS)


def controller(name: str, settings: Settings | None = None) -> Controller:
    """The named controller; ``loop.repeat_bias_naive = true`` makes "naive" take the bias
    (the older spelling of "naive-bias")."""
    c = _CONTROLLERS.get(name)
    if c is None:
        raise InputError(f"unknown controller {name!r}; controllers: {list(CONTROLLERS)}")
    if c.name == "naive" and settings is not None and settings.loop.repeat_bias_naive:
        c = Controller("naive", None, True)
    return c


# Home postures the loop can start every grasp from (loop.home). "urdf": q = 0 of the URDF,
# the hand level, pointing away from the robot, 7-19 cm above the object tops. "top_down": the
# hand pointing down above the middle of the object area (palm centre at (0, -0.66, 1.00) m),
# found by IK; joints 2 and 7 are about 6 % of their range from their limits.
HOMES = {
    "urdf": None,
    "top_down": (-0.086, -1.754, -0.137, -0.777, -1.554, -0.744, 1.760),
}


def home_posture(robot: Robot, name: str) -> np.ndarray:
    """The configuration (nq,) named by ``loop.home`` for this robot (hand joints at 0).

    The homes are the Schunk's: "urdf" is q = 0 clipped into the limits (``Robot.home``),
    "top_down" an arm posture found for it. Any other robot (a ``uagrasp.robots`` preset or
    robot file) has one home, its preset's posture (the Panda's and the Allegro's: the hand
    pointing down above the table), whatever ``loop.home`` names: the Schunk's joint values
    mean nothing on another arm."""
    if name not in HOMES:
        raise InputError(f"loop.home: unknown home {name!r}; homes: {list(HOMES)}")
    arm = HOMES[name]
    if arm is None or getattr(robot, "name", "schunk_sdh") != "schunk_sdh":
        return robot.home.copy()
    q = np.zeros(robot.nq)
    arm_dofs = [k for k in range(robot.nv) if k not in robot.hand_dofs]
    if len(arm_dofs) != len(arm):
        raise InputError(f"loop.home: {name!r} is for a 7-joint arm, this robot's arm has "
                         f"{len(arm_dofs)} joints")
    q[arm_dofs] = arm
    return np.clip(q, robot.lower, robot.upper)


def belief_surface_variance(gp: GPISP, resolution: int = 20, margin: float = 0.1) -> float:
    """The largest V on the belief's own zero-level surface near its contacts (psi^2).

    The robot cannot see the true object: the box is the contacts' bounding box grown by
    ``margin`` metres (one length scale by default). 0 when the belief has no surface there.
    """
    pts = np.asarray(gp.observations.points)
    if not len(pts):
        return 0.0
    from uagrasp.gpisp.meshing import zero_level_mesh

    mesh = zero_level_mesh(gp, pts.min(0) - margin, pts.max(0) + margin, resolution)
    if not len(mesh.vertices):
        return 0.0
    verts = np.asarray(mesh.vertices)
    return float(np.max(gp.query(verts[:: max(1, len(verts) // 400)]).variance))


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

    def row(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class GraspTrace:
    """The motion of one grasp, for recordings: configurations (M, nq) per phase, contacts."""

    approach: np.ndarray
    closing: np.ndarray
    back: np.ndarray
    contacts: list[Contact]
    belief_mesh: Any = None


@dataclass
class Episode:
    """One run: one controller on one scene."""

    scene: Scene
    controller: str
    records: list[GraspRecord] = field(default_factory=list)
    traces: list[GraspTrace] = field(default_factory=list)
    belief: GPISP | None = None
    stopped_early: bool = False


def make_belief(settings: Settings) -> GPISP:
    b = settings.belief
    return GPISP(length_scale=b.length_scale, signal_std=b.signal_std, prior_mean=b.prior_mean,
                 value_noise_std=b.value_noise_std, gradient_noise_std=b.gradient_noise_std)


def run_episode(settings: Settings, scene: Scene, controller_name: str, seed: int = 0,
                robot: Robot | None = None, keep_traces: bool = False,
                on_grasp: Callable[[GraspRecord], None] | None = None) -> Episode:
    """Run up to settings.loop.grasps grasps of one controller on one scene (Algorithm 1).

    The run's generator is seeded from (seed, scene.sample) only, so every controller of a
    pair sees the same sensor noise stream and bias draws: paired. Controllers that take the
    bias draw the same numbers in the same order (naive-bias and explore see the same biases).
    """
    ctrl = controller(controller_name, settings)
    loop = settings.loop
    if robot is None:
        from uagrasp.robot.presets import load_robot

        robot = load_robot(settings.robot.preset)
    home = home_posture(robot, loop.home)
    if not np.array_equal(home, robot.home):
        robot = Robot(robot.urdf_path, hand=robot.hand, home=home)
    rng = np.random.default_rng([seed, scene.sample, 0x6A5])
    world = World(robot, scene.true_object, scene.table, contact_tolerance=loop.contact_tolerance)
    env = ProximityModel(robot, [scene.table])
    self_model = ProximityModel(robot, (), self_pairs=robot.self_pairs)
    kin = Kinematics(robot)
    sensor = ContactSensor(loop.point_noise_std, loop.normal_noise_std)
    gp = make_belief(settings)
    gp.add(scene.initial_point[None], scene.initial_normal[None])
    truth = scene.true_object.mesh()
    bounds = scene.true_object.bounds()
    table_top = float(scene.table.bounds()[1, 2])
    lower = bounds[0] - settings.metrics.padding
    upper = bounds[1] + settings.metrics.padding
    # The table is known and solid: belief volume below its top is not counted as object.
    lower[2] = max(lower[2], table_top)
    spacing = float(np.max(upper - lower)) / settings.metrics.resolution
    # The same surface samples after every grasp, so omega's changes are the belief's alone.
    metric_rng_seed = [seed, scene.sample, 0x3E7]
    solver = GaussNewton(max_iterations=loop.max_iterations, backend=loop.backend)
    episode = Episode(scene, controller_name)
    previous = None
    robot_bodies = {b.name for b in robot.bodies}
    arm = [k for k in range(robot.nv) if k not in robot.hand_dofs]
    self_stopped = False  # the last approach stopped at a self-contact only
    omega_hat: list[float] = []
    planner = settings.planner

    def biased_start(plan: Any, problem: Any) -> np.ndarray:
        # Paper IV-C: against repeating the same grasp, a slight random bias of the approach.
        bias = np.zeros(robot.nv)
        bias[arm] = rng.normal(0.0, loop.repeat_bias, len(arm))
        ramp = np.linspace(0.0, 1.0, problem.T + 1)[:, None]
        return np.clip(plan.trajectory + ramp * bias, robot.lower, robot.upper)

    def tip_variance(plan: Any) -> float:
        # V at the planned fingertips' projections onto the belief, over the grasp knots.
        from uagrasp.taskspace.surface import project_to_surface

        tips = robot.hand.fingertips
        pts = []
        for q in plan.trajectory[-planner.grasp_knots:]:
            st = kin.state(q, check=False)
            pts.extend(st.positions[st.index(t)] for t in tips)
        pts = np.array(pts)
        mg = gp.query_mean_gradient(pts)
        return float(np.mean(gp.query(project_to_surface(pts, mg.mean, mg.gradient)).variance))

    for g in range(1, loop.grasps + 1):
        t0 = time.perf_counter()
        # plan(): V* relative to the belief (its largest V on its own surface, with a floor),
        # so that the explore target can be reached (the prior variance cannot be, on the belief).
        v_star = max(belief_surface_variance(gp), planner.variance_floor) if ctrl.aware \
            else float("nan")
        targets = ctrl.variance_targets(v_star, len(robot.hand.fingertips))
        problem = grasp_problem(robot, gp, env, planner, targets, self_proximity=self_model)
        plan = _plan(solver, problem, previous if loop.warm_start else None)
        n_candidates = 1
        if loop.candidates > 0 and ctrl.repeat_bias and previous is not None:
            # Beyond the paper: plans from `candidates` biased starts besides the plain one. An
            # aware controller keeps the one whose fingertips reach the most uncertain belief
            # surface; a controller without the variance TV keeps a random one, drawn from the
            # same stream (the fair baseline sees the same candidates).
            plans = [plan] + [_plan(solver, problem, biased_start(plan, problem))
                              for _ in range(loop.candidates)]
            pick = int(rng.integers(len(plans)))
            if ctrl.aware:
                pick = int(np.argmax([tip_variance(p) for p in plans]))
            plan = plans[pick]
            n_candidates = len(plans)
        biased = False
        # After a self-stopped grasp the belief is unchanged, so the plan would repeat and
        # fail the same way: every controller gets the bias then (a recovery, not exploration).
        if (ctrl.repeat_bias or self_stopped) and previous is not None and \
                np.max(np.abs(plan.trajectory[-1] - previous[-1])) < loop.repeat_tolerance:
            plan = _plan(solver, problem, biased_start(plan, problem))
            biased = True
        t_plan = time.perf_counter() - t0
        previous = plan.trajectory

        # play(): follow the plan until any robot body touches something.
        t0 = time.perf_counter()
        motion = world.play(plan.trajectory, sensor, rng)
        t_play = time.perf_counter() - t0
        contacts = list(motion.contacts)
        self_stopped = bool(contacts) and all(c.other in robot_bodies for c in contacts)
        closing = np.zeros((0, robot.nq))
        t_close = 0.0
        closed = False
        # close(): Algorithm 1 closes the fingers only when play() touched nothing; optionally
        # (beyond the paper) also after an object contact, for more contacts per grasp.
        if not contacts or (loop.close_after_contact and motion.touched):
            t0 = time.perf_counter()
            fingers = world.close(motion.q, sensor, rng)
            t_close = time.perf_counter() - t0
            known = [c.true_point for c in contacts]
            contacts += [c for c in fingers.contacts
                         if all(np.linalg.norm(c.true_point - p) > 2e-3 for p in known)]
            closing = fingers.path
            closed = True
        # backw(): open the fingers along the closing path, then play the approach backwards.
        back = np.vstack([closing[::-1], world.backw(motion)])

        # update(): each object contact is a surface point and normal.
        obs = [c for c in contacts if c.observation]
        diag = _diagnose(gp, obs, table_top)
        t0 = time.perf_counter()
        if obs:
            gp.add(np.array([c.point for c in obs]), np.array([c.normal for c in obs]))
        t_update = time.perf_counter() - t0

        t0 = time.perf_counter()
        m = shape_metrics(gp, truth, lower=lower, upper=upper, spacing=spacing,
                          n_samples=settings.metrics.surface_samples,
                          rng=np.random.default_rng(metric_rng_seed))
        t_metrics = time.perf_counter() - t0
        record = GraspRecord(
            grasp=g, eps=float(m.approximation_error), omega=float(m.surface_variance),
            iou=float(m.iou),
            chamfer=float(m.chamfer), n_contacts=len(contacts), n_observations=len(obs),
            bodies=";".join(sorted({c.body for c in contacts})),
            table_hit=any(c.other == scene.table.name for c in contacts), closed=closed,
            plan_status=plan.status, plan_iterations=plan.n_iterations, biased=biased,
            t_plan=t_plan, t_play=t_play, t_close=t_close, t_update=t_update, t_metrics=t_metrics,
            v_star=v_star, first_touch=float(motion.time) if motion.contacts else float("nan"),
            self_stop=self_stopped, candidates=n_candidates, **diag)
        episode.records.append(record)
        if keep_traces:
            episode.traces.append(GraspTrace(motion.path, closing, back, contacts,
                                             getattr(m, "mesh", None)))
        if on_grasp is not None:
            on_grasp(record)
        if loop.stop_on_flat_variance > 0:
            # The robot cannot see the true surface: it judges by the variance on its belief's
            # own zero-level surface (paper IV-C's stopping criterion).
            mesh = getattr(m, "mesh", None)
            verts = np.asarray(mesh.vertices) if mesh is not None else np.zeros((0, 3))
            omega_hat.append(float(np.mean(gp.query(verts[:: max(1, len(verts) // 500)]).variance))
                             if len(verts) else gp.max_variance)
            if len(omega_hat) > 3 and (omega_hat[-4] - omega_hat[-1]) < \
                    loop.stop_on_flat_variance * max(omega_hat[-4], 1e-300):
                episode.stopped_early = True
                break
    episode.belief = gp
    return episode


def _diagnose(gp: GPISP, obs: list[Contact], table_top: float) -> dict[str, Any]:
    """Where the new observations landed, read before they update the belief."""
    if not obs:
        return {}
    pts = np.array([c.point for c in obs])
    nz = np.array([c.normal[2] for c in obs])
    earlier = np.asarray(gp.observations.points)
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
