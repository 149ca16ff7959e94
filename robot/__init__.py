"""The robot and the simulated world.

URDF -> Pinocchio model + coal capsule bodies (:class:`Robot`), the kinematic state at a
configuration (:class:`Kinematics`, :class:`KinematicState`), collision proximities with
gradients (:class:`ProximityModel`), the world with the hidden true object (:class:`World`,
shapes in :mod:`robot.world`) and simulated execution (``World.play``, ``World.close``,
``World.backw``), and the robot's surroundings as it knows them (:class:`Workspace`).
"""

from __future__ import annotations

from uagrasp.checks import check_closed_mesh
from uagrasp.robot.kinematics import Kinematics, KinematicState
from uagrasp.robot.model import Body, HandSpec, Robot, default_urdf_path
from uagrasp.robot.proximity import Proximities, ProximityModel
from uagrasp.robot.sim import Contact, ContactSensor, Motion, World
from uagrasp.robot.workspace import Workspace
from uagrasp.robot.world import (
    TABLE_TOP,
    Box,
    Capsule,
    Cylinder,
    MeshShape,
    Shape,
    Sphere,
    WorldObject,
    default_table,
    pose,
)

__all__ = [
    "TABLE_TOP",
    "Body",
    "Box",
    "Capsule",
    "Contact",
    "ContactSensor",
    "Cylinder",
    "HandSpec",
    "KinematicState",
    "Kinematics",
    "MeshShape",
    "Motion",
    "Proximities",
    "ProximityModel",
    "Robot",
    "Shape",
    "Sphere",
    "Workspace",
    "World",
    "WorldObject",
    "check_closed_mesh",
    "default_table",
    "default_urdf_path",
    "pose",
]
