"""The task-variable catalogue (paper III-B, IV-B, IV-D-3). Subclass TaskVariable for your own."""

from taskspace.tasks.base import KnotStates, TaskVariable
from taskspace.tasks.collision import BeliefCollision, CollisionAvoidance
from taskspace.tasks.limits import JointLimits, Posture
from taskspace.tasks.position import PositionTarget
from taskspace.tasks.surface_tasks import SurfaceAlignment, SurfacePotential
from taskspace.tasks.variance import FingertipVariance

__all__ = [
           "BeliefCollision",
           "CollisionAvoidance",
           "FingertipVariance",
           "JointLimits",
           "KnotStates",
           "PositionTarget",
           "Posture",
           "SurfaceAlignment",
           "SurfacePotential",
           "TaskVariable",
]
