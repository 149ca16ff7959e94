"""Task space: task variables, trajectory problems, and Gauss-Newton with a stacked QP.

Compose your own task variables by subclassing :class:`TaskVariable` (see README.md).
"""

from __future__ import annotations

from taskspace.grasp import GraspSettings, grasp_problem
from taskspace.problem import Evaluation, Term, TrajectoryProblem
from taskspace.qp import QP, QPSolver, assemble
from taskspace.solver import GaussNewton, IterationLog, PlanResult
from taskspace.surface import SurfaceModel, SurfaceReading, SurfaceRequest, read_surface, tangential
from taskspace.tasks import (BeliefCollision, CollisionAvoidance, FingertipVariance, JointLimits,
                             KnotStates, PositionTarget, Posture, SurfaceAlignment,
                             SurfacePotential, TaskVariable)

__all__ = [
    "TaskVariable", "KnotStates", "CollisionAvoidance", "BeliefCollision", "JointLimits", "Posture",
    "PositionTarget", "SurfacePotential", "SurfaceAlignment", "FingertipVariance",
    "TrajectoryProblem", "Term",
    "Evaluation", "GaussNewton", "PlanResult", "IterationLog", "QP", "QPSolver", "assemble",
    "SurfaceModel", "SurfaceReading", "SurfaceRequest", "read_surface", "tangential",
    "GraspSettings", "grasp_problem",
]
