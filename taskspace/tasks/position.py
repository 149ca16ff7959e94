"""A Euclidean position task variable: frame origins toward fixed world points."""

from __future__ import annotations

from dataclasses import dataclass

from uagrasp.taskspace.surface import SurfaceReading
from uagrasp.taskspace.tasks.base import FramePointsTaskVariable, KnotStates
from uagrasp.types import FloatArray


@dataclass(frozen=True, repr=False, kw_only=True)
class PositionTarget(FramePointsTaskVariable):
    """phi = the frame origins stacked, (x_1, y_1, z_1, x_2, ...) in world metres; dim = 3 m.

    ``target`` is the world points, 3 m numbers in the same order. With the palm centre and
    the contacts' centroid this is the paper's "move wrist towards the object" (IV-D-3): unlike
    psi, which flattens to the prior mean a few length scales from the contacts, its pull
    never vanishes, so a plan cannot drift off into the belief's empty prior. J = J_lin.
    """

    def dim(self, nv: int) -> int:
        return 3 * len(self.points)

    def value(self, knots: KnotStates, reading: SurfaceReading | None
              ) -> tuple[FloatArray, FloatArray]:
        K = len(knots)
        return (self.positions(knots).reshape(K, -1),
                self.linear_jacobians(knots).reshape(K, -1, knots.nv))


@dataclass(frozen=True, repr=False, kw_only=True)
class HeightTarget(FramePointsTaskVariable):
    """phi = the frame origins' heights (z_1, ..., z_m), world metres; dim = m.

    ``target``: one world height per frame (or one for all). With the fingertips and a height
    between the belief and the known table this is a grasp height: objects stand on the
    table, so the fingers may aim below the belief's lowest part. J = the z row of J_lin.
    """

    def value(self, knots: KnotStates, reading: SurfaceReading | None
              ) -> tuple[FloatArray, FloatArray]:
        return self.positions(knots)[..., 2], self.linear_jacobians(knots)[:, :, 2, :]
