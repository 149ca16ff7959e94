"""Planning a grasp for a real setup: a robot, its base, a table, obstacles and observed contacts.

:class:`GraspPlanner` is the loop's planning (:class:`~uagrasp.experiments.planner.Planner`: V*,
the start posture, the solve and its retry, the continuous check; a controller's choice,
:class:`~uagrasp.experiments.controllers.Controller`) on what a user knows of a setup, with
every default where the loop has it: the solver's from ``LoopSettings``, the belief's from
``BeliefSettings``, the grasp problem's from ``GraspSettings`` under the robot preset's own
(``RobotPreset.planner``: the settings that make its plans safe, e.g. the Panda's constraint
form). A plan reads what it is (:class:`GraspPlan`: converged, meets its constraint rows, safe);
:meth:`GraspPlanner.timed` makes the trajectory a controller can take (``robot.timing``).

Frames: world frame, metres, z up. For the default lab the world origin is on the floor below
the Schunk's column and the table top at ``robot.world.TABLE_TOP`` = 0.69 m, centred at
(0, -0.8) m; a robot's ``base`` is the world pose of its URDF's root (xyz, then fixed-axis
roll-pitch-yaw, rad; the Schunk's URDF places its own column, base None).

Example::

    planner = GraspPlanner("panda", table=Table(top=0.72), controller="explore")
    belief = planner.belief(points, normals)          # contacts (n, 3), outward normals (n, 3)
    plan = planner.plan(belief)                       # from the robot's home ("top_down")
    if plan.safe:
        planner.timed(plan).write("plan.json")        # a ROS JointTrajectory's fields
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np

from uagrasp.errors import InputError
from uagrasp.experiments.belief import Belief
from uagrasp.experiments.controllers import Controller, GraspContext, controller
from uagrasp.experiments.planner import Planned, Planner
from uagrasp.experiments.settings import BeliefSettings, LoopSettings, Settings
from uagrasp.robot.homes import home_posture, robot_at_home
from uagrasp.robot.model import Robot
from uagrasp.robot.presets import RobotPreset, build_robot, get_preset
from uagrasp.robot.timing import DEFAULT_DT, TimedTrajectory, time_parametrize
from uagrasp.robot.workspace import Workspace
from uagrasp.robot.world import TABLE_TOP, WorldObject
from uagrasp.taskspace.grasp import GraspSettings
from uagrasp.types import FloatArray

Vec3 = tuple[float, float, float]

INSIDE_TABLE = 1e-3
"""A contact more than this (m) below the table's top, over the table, is inside it (or
under it, where no hand reaches)."""


@dataclass(frozen=True)
class Table:
    """The table: its top's height ``top`` (m, world z), its centre (x, y) and ``size``
    (x, y extents before ``yaw``, m), turned by ``yaw`` (rad) about world z, ``thickness``
    (m) below its top. The default is the lab's (``Workspace``'s)."""

    top: float = TABLE_TOP
    center: tuple[float, float] = (0.0, -0.8)
    size: tuple[float, float] = (1.2, 0.7)
    yaw: float = 0.0
    thickness: float = 0.05


@dataclass(frozen=True)
class GraspPlan:
    """A planned grasp and its honest status.

    Attributes:
        planned: the planner's :class:`~uagrasp.experiments.planner.Planned`.
        start: the posture it starts from (nq,), rad (its knot 0).
        controller: the controller that chose it.
    """

    planned: Planned
    start: FloatArray
    controller: str

    @property
    def converged(self) -> bool:
        """The solver converged (never for a plan stopped at max_iterations)."""
        return self.planned.converged

    @property
    def meets_constraints(self) -> bool | None:
        """Its constraint rows hold; None when the problem had none."""
        return self.planned.meets_constraints

    @property
    def safe(self) -> bool:
        """The continuous check passed: followed straight between its knots, the robot
        touches neither itself, the table nor an obstacle."""
        return self.planned.safe is True

    @property
    def knots(self) -> FloatArray:
        """The plan's knots (T + 1, nq), rad, knot 0 the start."""
        return self.planned.plan.trajectory

    @property
    def trajectory(self) -> FloatArray:
        """What may be played (M, nq): the plan when safe, else the plan cut before where its
        check stopped."""
        return self.planned.trajectory

    @property
    def status(self) -> str:
        """One line: converged, meets its constraints, safe."""
        plan = self.planned.plan
        rows = {None: "no rows", True: "yes", False: "no"}[self.meets_constraints]
        return (f"converged {'yes' if self.converged else 'no'} ({plan.status}, "
                f"{len(plan.iterations)} iterations), meets its constraints {rows}, "
                f"safe {'yes' if self.safe else 'no'}")


@dataclass(frozen=True)
class CheckResult:
    """The continuous check of a trajectory (:meth:`GraspPlanner.check`).

    Attributes:
        safe: no contact of the robot with itself, the table or an obstacle.
        stop: where it stopped, in knots (k + s between knots k and k + 1); None when safe.
        touching: "body|other" of each contact at the stop.
    """

    safe: bool
    stop: float | None
    touching: tuple[str, ...]


class GraspPlanner:
    """Grasps planned for one robot in one setup, from beliefs of observed contacts.

    Args:
        robot: a preset's name (``uagrasp.robots.PRESETS``), a robot TOML file or a
            :class:`~uagrasp.robot.presets.RobotPreset`.
        base: the world pose of the robot's URDF root, (xyz m, rpy rad); None: the preset's.
        table: the table; "preset": the lab's at the preset's ``table_top``; None: no table.
        obstacles: further static obstacles (``WorldObject``: boxes, meshes, ...), world frame.
        controller: "naive", "explore", "exploit", "mixed" or a Controller of your own.
        planner: GraspSettings fields over the preset's ``planner`` defaults (a mapping), or
            GraspSettings used as they are.
        loop: the solver's iterations and backend, the home posture and the contact tolerance
            (default LoopSettings(), the experiment's).
        belief: the GP's hyperparameters and table support (default BeliefSettings()).

    Raises:
        InputError, ConfigError: naming a bad robot, pose, setting or obstacle.
    """

    def __init__(self, robot: str | Path | RobotPreset = "schunk_sdh", *,
                 base: tuple[Sequence[float], Sequence[float]] | None = None,
                 table: Table | Literal["preset"] | None = "preset",
                 obstacles: Sequence[WorldObject] = (),
                 controller: str | Controller = "explore",
                 planner: Mapping[str, float] | GraspSettings | None = None,
                 loop: LoopSettings | None = None, belief: BeliefSettings | None = None):
        if isinstance(robot, RobotPreset):
            preset, base_dir = robot, None
        else:
            preset, base_dir = get_preset(str(robot))
        if base is not None:
            preset = replace(preset, base_xyz=_vec3(base[0], "base xyz"),
                             base_rpy=_vec3(base[1], "base rpy"))
        self.preset = preset
        self.settings = Settings(loop=loop or LoopSettings(), belief=belief or BeliefSettings(),
                                 planner=planner_settings(preset, planner))
        self.table = Table(top=preset.table_top) if table == "preset" else table
        self.workspace = Workspace(_table_object(self.table), tuple(obstacles),
                                   self.settings.loop.contact_tolerance)
        self.robot: Robot = robot_at_home(build_robot(preset, base_dir), self.settings.loop.home)
        loop_settings = self.settings.loop
        self.planner = Planner(self.robot, self.workspace, self.settings.planner,
                               max_iterations=loop_settings.max_iterations,
                               backend=loop_settings.backend, check=True)
        self.controller = _controller(controller)

    def belief(self, points: object, normals: object, noise: object = None,
               labels: Sequence[str] | None = None) -> Belief:
        """The belief of observed contacts: ``points`` (n, 3) on the object's surface and
        their outward ``normals`` (n, 3), world frame, m; ``noise``: each point's position
        noise std (n,), m (None: the belief's default). ``labels`` name the rows in messages
        (default "contact i").

        Raises:
            InputError: one line naming the first bad row: not finite, a zero normal, a
                contact inside (or under) the table, a noise not > 0, or the wrong shape.
        """
        p, n, s = _observations(points, normals, noise)
        names = list(labels) if labels is not None else [f"contact {i}" for i in range(len(p))]
        for i in range(len(p)):
            if np.linalg.norm(n[i]) < 1e-9:
                raise InputError(f"{names[i]}: the normal ({_xyz(n[i])}) is zero")
            if s is not None and not s[i] > 0:
                raise InputError(f"{names[i]}: noise must be > 0 m, got {s[i]!r}")
            self._outside_table(p[i], names[i])
        return Belief.from_observations(self.settings, self.workspace.table_top, p, n, s)

    def _outside_table(self, point: FloatArray, name: str) -> None:
        """InputError when ``point`` lies inside the table's box (beyond INSIDE_TABLE)."""
        table = self.workspace.table
        if table is None:
            return
        local = np.linalg.solve(table.pose, np.append(point, 1.0))[:3]
        half = np.asarray(table.shape.half_extents)
        if np.all(np.abs(local[:2]) <= half[:2]) and local[2] < half[2] - INSIDE_TABLE:
            raise InputError(f"{name}: ({_xyz(point)}) m is inside the table or below its "
                             f"top (z = {self.workspace.table_top:.3f} m)")

    def start_posture(self, start: str | object | None = None) -> FloatArray:
        """The posture (nq,) a plan starts from: a home's name of the robot, a posture
        (nq,), rad, or None: the loop's home (``LoopSettings.home``)."""
        if start is None:
            return self.planner.start.copy()
        if isinstance(start, str):
            return home_posture(self.robot, start)
        return self.robot.check_q(start, "start")

    def plan(self, belief: Belief, start: str | object | None = None, *,
             previous: GraspPlan | None = None, grasp: int = 1, seed: int = 0) -> GraspPlan:
        """The controller's grasp on ``belief`` from the posture ``start`` (see
        :meth:`start_posture`), planned and checked. ``previous``: the last grasp's plan (its
        warm start and IV-C's repeat bias, as in the loop); ``grasp``: its 1-based index;
        ``seed``: the bias's random stream."""
        q0 = self.start_posture(start)
        planner = self.planner if np.array_equal(q0, self.planner.start) else self.planner.at(q0)
        context = GraspContext(grasp, belief, planner, np.random.default_rng(seed),
                               None if previous is None else previous.knots, False,
                               self.settings.loop)
        planned = self.controller.choose(context)
        return GraspPlan(planned, q0, self.controller.name)

    def check(self, trajectory: object) -> CheckResult:
        """The continuous check of ``trajectory`` (M, nq), rad, followed straight between its
        knots, against the robot's own body, the table and the obstacles."""
        q = np.asarray(trajectory, dtype=float)
        motion = self.planner.check(q)
        safe = not motion.contacts
        return CheckResult(safe, None if safe else float(motion.time),
                           tuple(f"{c.body}|{c.other}" for c in motion.contacts))

    def timed(self, plan: GraspPlan | object, dt: float = DEFAULT_DT) -> TimedTrajectory:
        """The trajectory a controller can take: ``plan.trajectory`` (or knots (M, nq)) timed
        within the joint velocity and acceleration limits, every actuated joint
        (``robot.timing.time_parametrize``), sampled every ``dt`` seconds."""
        knots = plan.trajectory if isinstance(plan, GraspPlan) else plan
        return time_parametrize(self.robot, knots, dt)


def planner_settings(preset: RobotPreset,
                     planner: Mapping[str, float] | GraspSettings | None = None) -> GraspSettings:
    """The grasp problem's settings: GraspSettings() under the preset's ``planner`` defaults
    under ``planner`` (a mapping of fields; GraspSettings are taken as they are)."""
    if isinstance(planner, GraspSettings):
        return planner
    base = dict(preset.planner)
    GraspSettings.from_mapping(base, f"robot {preset.name}: [planner]")
    return GraspSettings.from_mapping({**base, **dict(planner or {})}, "planner")


def _controller(spec: str | Controller) -> Controller:
    c = controller(spec)
    if c.reads_truth:
        raise InputError(f"controller {c.name!r} reads the truth: a real setup has none")
    return c


def _table_object(table: Table | None) -> WorldObject | None:
    if table is None:
        return None
    return Workspace.with_table(top=table.top, center=table.center, size=table.size,
                                yaw=table.yaw, thickness=table.thickness).table


def _observations(points: object, normals: object, noise: object
                  ) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    """(points (n, 3), normals (n, 3), noise (n,) or None), finite (InputError otherwise)."""
    from uagrasp.checks import as_finite_array

    p = as_finite_array(points, "contact points", (None, 3))
    n = as_finite_array(normals, "contact normals", (len(p), 3))
    s = None if noise is None else as_finite_array(noise, "contact noise", (len(p),))
    if len(p) == 0:
        raise InputError("contacts: need at least one observed contact")
    return p, n, s


def _vec3(value: Sequence[float], what: str) -> Vec3:
    v = tuple(float(x) for x in value)
    if len(v) != 3 or not all(np.isfinite(v)):
        raise InputError(f"{what}: expected 3 finite numbers, got {value!r}")
    return v[0], v[1], v[2]


def _xyz(v: FloatArray) -> str:
    return ", ".join(f"{float(x):.4g}" for x in v)


__all__ = ["INSIDE_TABLE", "CheckResult", "GraspPlan", "GraspPlanner", "Table",
           "planner_settings"]
