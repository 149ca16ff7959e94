"""Task space: task variables, trajectory problems, and Gauss-Newton with a stacked QP.

Compose your own task variables by subclassing :class:`TaskVariable` (see README.md).
"""

from __future__ import annotations

from uagrasp.geometry import tangential
from uagrasp.taskspace.grasp import GraspSettings, grasp_problem
from uagrasp.taskspace.problem import Evaluation, Term, TrajectoryProblem
from uagrasp.taskspace.qp import QP, QPSolver, assemble
from uagrasp.taskspace.solver import GaussNewton, IterationLog, PlanResult, PlanStatus
from uagrasp.taskspace.surface import (
    SurfaceModel,
    SurfaceReading,
    SurfaceRequest,
    read_surface,
)
from uagrasp.taskspace.tasks import (
    BeliefCollision,
    CollisionAvoidance,
    FingertipVariance,
    FrameAcceleration,
    FrameVelocity,
    JointAcceleration,
    JointLimits,
    JointVelocity,
    KnotStates,
    PositionTarget,
    Posture,
    SurfaceAlignment,
    SurfacePotential,
    TaskVariable,
)
from uagrasp.taskspace.tasks.base import Kind

__all__ = [
    "QP",
    "BeliefCollision",
    "CollisionAvoidance",
    "Evaluation",
    "FingertipVariance",
    "FrameAcceleration",
    "FrameVelocity",
    "GaussNewton",
    "GraspSettings",
    "IterationLog",
    "JointAcceleration",
    "JointLimits",
    "JointVelocity",
    "Kind",
    "KnotStates",
    "PlanResult",
    "PlanStatus",
    "PositionTarget",
    "Posture",
    "QPSolver",
    "SurfaceAlignment",
    "SurfaceModel",
    "SurfacePotential",
    "SurfaceReading",
    "SurfaceRequest",
    "TaskVariable",
    "Term",
    "TrajectoryProblem",
    "assemble",
    "grasp_problem",
    "read_surface",
    "tangential",
]
