"""Collision avoidance task variables: robot bodies vs obstacles, and vs the belief."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uagrasp.taskspace.surface import SurfaceReading, SurfaceRequest
from uagrasp.taskspace.tasks.base import KnotStates, TaskVariable
from uagrasp.taskspace.tasks.points import frame_points
from uagrasp.errors import InputError
from uagrasp.types import FloatArray


@dataclass(frozen=True, repr=False)
class CollisionAvoidance(TaskVariable):
    """Hinge on the signed distances of a fixed set of pairs (paper IV-D-3).

    phi_p = max(0, margin - d_p) for every pair p of ``proximity`` (a robot.ProximityModel),
    dimension P, metres; target 0. J_p = -dd_p/dq where the hinge is active, 0 elsewhere, so the
    row count (and the QP pattern) never changes.
    """

    proximity: Any = field(default=None, compare=False)
    margin: float = 0.03

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.proximity is None:
            raise InputError(f"{self.name}: a robot.ProximityModel is required")
        if not np.isfinite(self.margin) or self.margin < 0:
            raise InputError(f"{self.name}: margin must be finite and >= 0 m, got {self.margin!r}")

    def dim(self, nv: int) -> int:
        return int(self.proximity.size)

    def value(self, knots: KnotStates, reading: SurfaceReading | None
              ) -> tuple[FloatArray, FloatArray]:
        K, P = len(knots), self.proximity.size
        phi = np.zeros((K, P))
        J = np.zeros((K, P, knots.nv))
        for k, state in enumerate(knots.states):
            prox = self.proximity.compute(state, within=self.margin)
            gap = self.margin - prox.distance
            active = gap > 0
            phi[k] = np.where(active, gap, 0.0)
            J[k][active] = -prox.gradient[active]
        return phi, J

    def __repr__(self) -> str:
        return f"CollisionAvoidance(name={self.name!r}, pairs={self.proximity.size}, margin={self.margin})"


@dataclass(frozen=True, repr=False)
class BeliefCollision(TaskVariable):
    """Keep points of the arm and palm out of the belief object: psi(x_i) >= margin_i.

    Points x_i = p_f + R_f o_i are attached to task frames (``frames[i]``, ``offsets[i]`` in
    metres). phi_i = max(0, margin_i - psi(x_i)), dimension m, target 0;
    J_i = -grad psi(x_i)^T J_x_i where active. Near the surface psi approximates the signed
    distance (its gradient is the unit normal at contacts), so margins are roughly metres.
    """

    point_frames: tuple[str, ...] = ()
    offsets: tuple[tuple[float, float, float], ...] = ()
    margins: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        m = len(self.point_frames)
        if m == 0 or len(self.offsets) != m or len(self.margins) != m:
            raise InputError(f"{self.name}: point_frames, offsets and margins must have the same "
                             f"non-zero length")
        if not np.all(np.isfinite(np.asarray(self.offsets, dtype=float))) or \
                not np.all(np.isfinite(self.margins)):
            raise InputError(f"{self.name}: offsets and margins must be finite")

    @property
    def frames(self) -> tuple[str, ...]:
        return tuple(self.point_frames)

    def dim(self, nv: int) -> int:
        return len(self.point_frames)

    def request(self, knots: KnotStates) -> SurfaceRequest:
        x, _ = frame_points(knots, knots.frame(self.point_frames), np.asarray(self.offsets, float))
        return SurfaceRequest(x)

    def value(self, knots: KnotStates, reading: SurfaceReading | None
              ) -> tuple[FloatArray, FloatArray]:
        assert reading is not None
        _, Jx = frame_points(knots, knots.frame(self.point_frames), np.asarray(self.offsets, float))
        gap = np.asarray(self.margins)[None, :] - reading.mean
        active = gap > 0
        phi = np.where(active, gap, 0.0)
        J = -np.einsum("kmi,kmij->kmj", reading.gradient, Jx) * active[..., None]
        return phi, J
