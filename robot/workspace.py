"""The robot's surroundings as the robot knows them: a table, obstacles and the tolerances of
touch. World frame, metres.

A :class:`Workspace` is what a scene of the experiment and a user's real setup have in common:

- :meth:`Workspace.world` makes the true world (the workspace plus the hidden object) that
  play() and close() run in;
- :meth:`Workspace.known_world` the world the robot knows without touching anything (its own
  body, the table, the obstacles; never the object), in which a plan's continuous check runs;
- :meth:`Workspace.proximity` the table and obstacle proximities the planner keeps clear of.

The robot's base pose and home postures belong to the robot (``uagrasp.robots`` presets: their
``base_xyz``/``base_rpy`` and ``homes``), not to the workspace.

Frames (the defaults, those of our lab): the world origin is on the floor below the Schunk's
column, z up; the table's top is at z = :data:`~uagrasp.robot.world.TABLE_TOP` = 0.69 m, its
centre at (0, -0.8) m, 1.2 x 0.7 m; objects stand on it in front of the arm (negative y).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from uagrasp.errors import InputError
from uagrasp.robot.model import Robot
from uagrasp.robot.proximity import ProximityModel
from uagrasp.robot.sim import World
from uagrasp.robot.world import TABLE_TOP, Box, WorldObject, default_table, pose

CHECK_TOLERANCE_FACTOR = 2.5
"""The continuous check's contact tolerance over play()'s: conservative advancement keeps every
gap of a checked path above half the check's tolerance, 1.25x play()'s, between its samples,
so a path the check passes cannot stop at the robot or the table in play()."""

MAX_CHECK_TOLERANCE = 0.049
"""Largest tolerance (m) of the continuous check (World refuses 0.05 and more)."""


@dataclass(frozen=True)
class Workspace:
    """A table, static obstacles and the contact tolerance of touch, world frame, metres.

    Attributes:
        table: the table (a box :class:`WorldObject`), or None for none.
        obstacles: further static obstacles the robot knows (boxes, meshes, ...).
        contact_tolerance: contact is declared at this gap (m): play()'s and close()'s
            resolution.
    """

    table: WorldObject | None = field(default_factory=default_table)
    obstacles: tuple[WorldObject, ...] = ()
    contact_tolerance: float = 1e-3

    def __post_init__(self) -> None:
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
        for o in ((self.table,) if self.table is not None else ()) + self.obstacles:
            if not isinstance(o, WorldObject):
                raise InputError(f"workspace: the table and obstacles must be WorldObjects, "
                                 f"got {o!r}")
        names = [o.name for o in self.known_objects]
        if len(set(names)) != len(names):
            raise InputError(f"workspace: object names must be unique, got {names}")
        tol = self.contact_tolerance
        if not (np.isfinite(tol) and 0 < tol < 0.05):
            raise InputError(f"workspace.contact_tolerance must be in (0, 0.05) m, got {tol!r}")

    @classmethod
    def with_table(cls, top: float = TABLE_TOP, center: tuple[float, float] = (0.0, -0.8),
                   size: tuple[float, float] = (1.2, 0.7), yaw: float = 0.0,
                   thickness: float = 0.05, obstacles: Sequence[WorldObject] = (),
                   contact_tolerance: float = 1e-3) -> Workspace:
        """A workspace with a table whose top is at height ``top`` (m), centred at ``center``
        (x, y, m), ``size`` (x, y extents, m) turned by ``yaw`` (rad) about world z."""
        for name, v in (("top", top), ("yaw", yaw), ("thickness", thickness)):
            if not np.isfinite(v):
                raise InputError(f"workspace table {name} must be finite, got {v!r}")
        if yaw == 0.0:
            table = default_table(top=top, center=center, size=size, thickness=thickness)
        else:
            box = Box((size[0], size[1], thickness))
            table = WorldObject("table", box, pose((center[0], center[1], top - thickness / 2),
                                                   yaw))
        return cls(table, tuple(obstacles), contact_tolerance)

    @property
    def known_objects(self) -> list[WorldObject]:
        """The table (if any), then the obstacles: everything the robot knows is there."""
        return ([self.table] if self.table is not None else []) + list(self.obstacles)

    @property
    def table_top(self) -> float:
        """Height (m, world z) of the table's top (-inf without a table)."""
        return float(self.table.bounds()[1, 2]) if self.table is not None else -np.inf

    @property
    def check_tolerance(self) -> float:
        """The continuous check's contact tolerance (m): CHECK_TOLERANCE_FACTOR x play()'s."""
        return min(CHECK_TOLERANCE_FACTOR * self.contact_tolerance, MAX_CHECK_TOLERANCE)

    def world(self, robot: Robot, true_object: WorldObject | None) -> World:
        """The true world: this workspace with the hidden object (never shown to a planner)."""
        return World(robot, true_object, self.table, obstacles=self.obstacles,
                     contact_tolerance=self.contact_tolerance)

    def known_world(self, robot: Robot) -> World:
        """What the robot knows without touching anything: its own body, the table and the
        obstacles, at the continuous check's tolerance."""
        return World(robot, None, self.table, obstacles=self.obstacles,
                     contact_tolerance=self.check_tolerance)

    def proximity(self, robot: Robot) -> ProximityModel:
        """The robot's bodies against the table and obstacles: the planner's clearance pairs."""
        return ProximityModel(robot, self.known_objects)


__all__ = ["CHECK_TOLERANCE_FACTOR", "MAX_CHECK_TOLERANCE", "TABLE_TOP", "Workspace"]
