"""What a planned grasp should touch, predicted from the belief alone (never the truth).

The planned grasp's fingertips at its last knot are projected onto the belief's zero level set
along its gradient (Newton steps p - psi grad / |grad|^2), with the belief's outward normal
there: the contacts the robot expects. Their variance says how sure it is of them; their
analytic quality (force closure, Ferrari-Canny: :mod:`uagrasp.robot.quality`) whether a grasp
there would hold if the belief were right. The adaptive controller reads both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uagrasp.experiments.planner import Planned, Planner
from uagrasp.gpisp import GPISP
from uagrasp.robot.kinematics import Kinematics
from uagrasp.robot.quality import DEFAULT_MU, GraspQuality, grasp_quality
from uagrasp.types import FloatArray

PROJECTION_STEPS = 8
"""Newton steps p <- p - psi grad / |grad|^2 onto the belief's zero level (psi is a signed
distance only near the contacts, so one step from a pre-grasp 2 cm out does not land)."""

MIN_TORQUE_SCALE = 0.01
"""Metres: the least torque scale of a belief's quality (a belief of one touch has no size)."""


@dataclass(frozen=True)
class PredictedGrasp:
    """The contacts a planned grasp is expected to make, on the belief.

    Attributes:
        points: (F, 3) the fingertips projected onto the belief surface, world frame, m.
        normals: (F, 3) the belief's outward unit normals there.
        variance: (F,) the belief's variance there (psi^2).
        tip_variance: (F,) the belief's variance at the planned fingertips themselves (psi^2):
            where the hand expects to touch. (On the projected points alone a belief of one
            touch looks sure: its zero level is a small blob around that touch, onto which
            every fingertip projects.)
        relative_variance: the mean of ``tip_variance`` over the prior variance sigma_p^2
            (0: sure, 1: the prior's ignorance).
        quality: force closure and epsilon of the predicted contacts (about the belief's
            observations' centroid, torques per their radius).
    """

    points: FloatArray
    normals: FloatArray
    variance: FloatArray
    tip_variance: FloatArray
    relative_variance: float
    quality: GraspQuality


def predict(planner: Planner, belief: GPISP, planned: Planned, mu: float = DEFAULT_MU
            ) -> PredictedGrasp:
    """The :class:`PredictedGrasp` of ``planned`` on ``belief``."""
    robot = planner.robot
    kin = Kinematics(robot)
    state = kin.state(planned.plan.trajectory[-1])
    tips = np.array([state.positions[state.index(f)] for f in robot.hand.fingertips])
    tip_variance = np.asarray(belief.query_variance(tips))
    points = tips
    for _ in range(PROJECTION_STEPS):
        q = belief.query(points)
        grad = np.asarray(q.gradient)
        g2 = np.maximum(np.sum(grad * grad, axis=1), 1e-12)
        points = points - (np.asarray(q.mean) / g2)[:, None] * grad
    at = belief.query(points)
    grad = np.asarray(at.gradient)
    normals = grad / np.maximum(np.linalg.norm(grad, axis=1), 1e-12)[:, None]
    variance = np.asarray(at.variance)
    obs = np.asarray(belief.observations.points)
    centre = obs.mean(axis=0) if len(obs) else points.mean(axis=0)
    scale = max(MIN_TORQUE_SCALE, float(np.max(np.linalg.norm(obs - centre, axis=1)))
                if len(obs) else MIN_TORQUE_SCALE)
    quality = grasp_quality(points, normals, centre, scale, mu)
    prior = max(belief.max_variance, 1e-300)
    return PredictedGrasp(points, normals, variance, tip_variance,
                          float(np.mean(tip_variance) / prior), quality)


__all__ = ["MIN_TORQUE_SCALE", "PredictedGrasp", "predict"]
