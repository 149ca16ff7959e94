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
from uagrasp.robot.model import Robot
from uagrasp.robot.proximity import ProximityModel
from uagrasp.robot.sim import Contact, ContactSensor, World
from uagrasp.taskspace.grasp import grasp_problem
from uagrasp.taskspace.solver import GaussNewton
from uagrasp.errors import InputError, SolverError

CONTROLLERS = ("naive", "explore", "exploit", "mixed")


def variance_targets(controller: str, max_variance: float, n_fingers: int) -> list[float] | None:
    """Per-fingertip variance targets of a controller (None: no variance TV)."""
    if controller == "naive":
        return None
    if controller == "explore":
        return [max_variance] * n_fingers
    if controller == "exploit":
        return [0.0] * n_fingers
    if controller == "mixed":
        return [0.0] * (n_fingers - 1) + [max_variance]
    raise InputError(f"unknown controller {controller!r}; controllers: {list(CONTROLLERS)}")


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


def run_episode(settings: Settings, scene: Scene, controller: str, seed: int = 0,
                robot: Robot | None = None, keep_traces: bool = False,
                on_grasp: Callable[[GraspRecord], None] | None = None) -> Episode:
    """Run up to settings.loop.grasps grasps of one controller on one scene.

    The run's generator is seeded from (seed, scene.sample) only, so both controllers of a
    pair see the same sensor noise stream and bias draws: paired.
    """
    variance_targets(controller, 1.0, 3)  # validate the name early
    loop = settings.loop
    robot = robot or Robot()
    rng = np.random.default_rng([seed, scene.sample, 0x6A5])
    world = World(robot, scene.true_object, scene.table, contact_tolerance=loop.contact_tolerance)
    env = ProximityModel(robot, [scene.table])
    self_model = ProximityModel(robot, (), self_pairs=robot.self_pairs)
    sensor = ContactSensor(loop.point_noise_std, loop.normal_noise_std)
    gp = make_belief(settings)
    gp.add(scene.initial_point[None], scene.initial_normal[None])
    truth = scene.true_object.mesh()
    bounds = scene.true_object.bounds()
    lower = bounds[0] - settings.metrics.padding
    upper = bounds[1] + settings.metrics.padding
    # The table is known and solid: belief volume below its top is not counted as object.
    lower[2] = max(lower[2], float(scene.table.bounds()[1, 2]))
    spacing = float(np.max(upper - lower)) / settings.metrics.resolution
    # The same surface samples after every grasp, so omega's changes are the belief's alone.
    metric_rng_seed = [seed, scene.sample, 0x3E7]
    solver = GaussNewton(max_iterations=loop.max_iterations, backend=loop.backend)
    episode = Episode(scene, controller)
    previous = None
    robot_bodies = {b.name for b in robot.bodies}
    self_stopped = False  # the last approach stopped at a self-contact only
    omega_hat: list[float] = []
    for g in range(1, loop.grasps + 1):
        t0 = time.perf_counter()
        targets = variance_targets(controller, gp.max_variance, len(robot.hand.fingertips))
        problem = grasp_problem(robot, gp, env, settings.planner, targets,
                                self_proximity=self_model)
        plan = _plan(solver, problem, previous if loop.warm_start else None)
        biased = False
        # After a self-stopped grasp the belief is unchanged, so the plan would repeat and
        # fail the same way: every controller gets the bias then (a recovery, not exploration).
        may_bias = controller != "naive" or loop.repeat_bias_naive or self_stopped
        if may_bias and previous is not None and \
                np.max(np.abs(plan.trajectory[-1] - previous[-1])) < loop.repeat_tolerance:
            # Paper IV-C: against repeating the same grasp, a slight random bias of the approach.
            bias = np.zeros(robot.nv)
            arm = [k for k in range(robot.nv) if k not in robot.hand_dofs]
            bias[arm] = rng.normal(0.0, loop.repeat_bias, len(arm))
            ramp = np.linspace(0.0, 1.0, problem.T + 1)[:, None]
            start = np.clip(plan.trajectory + ramp * bias, robot.lower, robot.upper)
            plan = _plan(solver, problem, start)
            biased = True
        t_plan = time.perf_counter() - t0
        previous = plan.trajectory

        t0 = time.perf_counter()
        motion = world.play(plan.trajectory, sensor, rng)
        t_play = time.perf_counter() - t0
        contacts = list(motion.contacts)
        self_stopped = bool(contacts) and all(c.other in robot_bodies for c in contacts)
        closing = np.zeros((0, robot.nq))
        t_close = 0.0
        closed = False
        # Algorithm 1 closes the fingers only when play() touched nothing; optionally (beyond the
        # paper) also after an object contact, so the fingers gather more contacts per grasp.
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

        t0 = time.perf_counter()
        obs = [c for c in contacts if c.observation]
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
            t_plan=t_plan, t_play=t_play, t_close=t_close, t_update=t_update, t_metrics=t_metrics)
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
