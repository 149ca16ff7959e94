"""The task-variable catalogue (paper III-B, IV-B, IV-D-3). Subclass TaskVariable for your own."""

from uagrasp.taskspace.tasks.base import Kind, KnotStates, TaskVariable
from uagrasp.taskspace.tasks.collision import BeliefCollision, CollisionAvoidance
from uagrasp.taskspace.tasks.limits import JointLimits, Posture
from uagrasp.taskspace.tasks.motion import (
           FrameAcceleration,
           FrameVelocity,
           JointAcceleration,
           JointVelocity,
)
from uagrasp.taskspace.tasks.position import HeightTarget, PositionTarget
from uagrasp.taskspace.tasks.surface_tasks import SurfaceAlignment, SurfacePotential
from uagrasp.taskspace.tasks.variance import FingertipVariance

__all__ = [
           "BeliefCollision",
           "CollisionAvoidance",
           "FingertipVariance",
           "FrameAcceleration",
           "FrameVelocity",
           "HeightTarget",
           "JointAcceleration",
           "JointLimits",
           "JointVelocity",
           "Kind",
           "KnotStates",
           "PositionTarget",
           "Posture",
           "SurfaceAlignment",
           "SurfacePotential",
           "TaskVariable",
]
