"""Task variables over several consecutive knots: velocities and accelerations (KOMO's order
1 and 2) of the joint coordinates or of a frame's origin.

A TV of order k gets the window (knots t-k, ..., t) as a tuple of k + 1 KnotStates and
returns phi (K, d) and J (K, d, k + 1, nv), one Jacobian block per knot of the window. Before
the start the robot rests at knot 0 (KOMO's prefix), so a velocity at knot 1 is measured from
the start and an acceleration at knot 1 sees the robot at rest before it. Differences are per
knot interval ``dt`` (seconds; 1 gives the plain difference per knot).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uagrasp.errors import InputError
from uagrasp.taskspace.surface import SurfaceReading
from uagrasp.taskspace.tasks.base import KnotStates, TaskVariable
from uagrasp.types import FloatArray

# Finite-difference stencils of order 1 and 2 (oldest knot first).
_STENCILS = {1: np.array([-1.0, 1.0]), 2: np.array([1.0, -2.0, 1.0])}


@dataclass(frozen=True, repr=False, kw_only=True)
class _Difference(TaskVariable):
    """phi = sum_j c_j x(q_{t-k+j}) / dt^k for the stencil c of order k."""

    dt: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not np.isfinite(self.dt) or self.dt <= 0:
            raise InputError(f"{self.name}: dt must be finite and > 0 s, got {self.dt!r}")

    def _stencil(self) -> FloatArray:
        return _STENCILS[self.order] / self.dt ** self.order

    def _quantity(self, knots: KnotStates) -> tuple[FloatArray, FloatArray]:
        """x (K, d) and dx/dq (K, d, nv) at one knot of the window."""
        raise NotImplementedError

    def value(self, knots: tuple[KnotStates, ...], reading: SurfaceReading | None  # type: ignore[override]
              ) -> tuple[FloatArray, FloatArray]:
        c = self._stencil()
        parts = [self._quantity(w) for w in knots]
        phi: FloatArray = sum((cj * x for cj, (x, _) in zip(c, parts)),
                              np.zeros_like(parts[0][0]))
        J = np.stack([cj * Jx for cj, (_, Jx) in zip(c, parts)], axis=2)  # (K, d, k + 1, nv)
        return phi, J


@dataclass(frozen=True, repr=False, kw_only=True)
class JointVelocity(_Difference):
    """phi = (q_t - q_{t-1}) / dt (weighted by ``weights``, default 1), dimension nv, rad/s.

    As a cost it is a transition metric on chosen joints; as an inequality with a target,
    e.g. ``target=0.2`` and kind="ineq", it bounds every coordinate's step from above (add
    a second term with weights -1 for the lower bound).
    """

    weights: tuple[float, ...] = ()

    @property
    def order(self) -> int:
        return 1

    def dim(self, nv: int) -> int:
        if self.weights and len(self.weights) != nv:
            raise InputError(f"{self.name}: {len(self.weights)} weights given, "
                             f"the robot has nv = {nv}")
        return nv

    def _quantity(self, knots: KnotStates) -> tuple[FloatArray, FloatArray]:
        w = np.asarray(self.weights, float) if self.weights else np.ones(knots.nv)
        return knots.q * w, np.broadcast_to(np.diag(w), (len(knots), knots.nv, knots.nv))


@dataclass(frozen=True, repr=False, kw_only=True)
class JointAcceleration(JointVelocity):
    """phi = (q_t - 2 q_{t-1} + q_{t-2}) / dt^2 (weighted), dimension nv, rad/s^2."""

    @property
    def order(self) -> int:
        return 2


@dataclass(frozen=True, repr=False, kw_only=True)
class FrameVelocity(_Difference):
    """phi = (p_t - p_{t-1}) / dt for the origin p of ``frame`` (any frame of the model, by
    name), world coordinates, dimension 3, m/s. J = the frame origin's linear Jacobian."""

    frame: str

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.frame:
            raise InputError(f"{self.name}: a frame name is required")

    @property
    def order(self) -> int:
        return 1

    @property
    def frames(self) -> tuple[str, ...]:
        return (self.frame,)

    def dim(self, nv: int) -> int:
        return 3

    def _quantity(self, knots: KnotStates) -> tuple[FloatArray, FloatArray]:
        i = knots.frame([self.frame])[0]
        return knots.positions[:, i], knots.jacobians[:, i, :3, :]


@dataclass(frozen=True, repr=False, kw_only=True)
class FrameAcceleration(FrameVelocity):
    """phi = (p_t - 2 p_{t-1} + p_{t-2}) / dt^2 for the origin of ``frame``, m/s^2."""

    @property
    def order(self) -> int:
        return 2
