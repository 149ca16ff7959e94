"""Task space: task variables, trajectory problems, and Gauss-Newton with a stacked QP.

Compose your own task variables by subclassing :class:`TaskVariable` (see README.md).
"""

from __future__ import annotations

from uagrasp.taskspace.grasp import GraspSettings, grasp_problem
from uagrasp.taskspace.problem import Evaluation, Term, TrajectoryProblem
from uagrasp.taskspace.qp import QP, QPSolver, assemble
from uagrasp.taskspace.solver import GaussNewton, IterationLog, PlanResult
from uagrasp.taskspace.surface import SurfaceModel, SurfaceReading, SurfaceRequest, read_surface, tangential
from uagrasp.taskspace.tasks import (
    BeliefCollision,
    CollisionAvoidance,
    FingertipVariance,
    JointLimits,
    KnotStates,
    PositionTarget,
    Posture,
    SurfaceAlignment,
    SurfacePotential,
    TaskVariable,
)

__all__ = [
    "QP",
    "BeliefCollision",
    "CollisionAvoidance",
    "Evaluation",
    "FingertipVariance",
    "GaussNewton",
    "GraspSettings",
    "IterationLog",
    "JointLimits",
    "KnotStates",
    "PlanResult",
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
