"""The robot and the simulated world.

URDF -> Pinocchio model + coal capsule bodies (:class:`Robot`), the kinematic state at a
configuration (:class:`Kinematics`, :class:`KinematicState`), collision proximities with
gradients (:class:`ProximityModel`), the world with the hidden true object (:class:`World`,
shapes in :mod:`robot.world`) and simulated execution (``World.play``, ``World.close``,
``World.backw``).
"""

from __future__ import annotations

from robot.kinematics import KinematicState, Kinematics
from robot.model import Body, HandSpec, Robot, default_urdf_path
from robot.proximity import Proximities, ProximityModel
from robot.sim import Contact, ContactSensor, Motion, World
from robot.world import (Box, Capsule, Cylinder, MeshShape, Shape, Sphere, WorldObject,
                         check_closed_mesh, default_table, pose)

__all__ = [
    "Robot", "HandSpec", "Body", "default_urdf_path", "Kinematics", "KinematicState",
    "ProximityModel", "Proximities", "World", "Contact", "ContactSensor", "Motion", "Shape",
    "Box", "Sphere", "Cylinder", "Capsule", "MeshShape", "WorldObject", "default_table", "pose",
    "check_closed_mesh",
]
