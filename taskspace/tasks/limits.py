"""Joint-limit avoidance directly in configuration space, and a posture term."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uagrasp.errors import InputError
from uagrasp.taskspace.surface import SurfaceReading
from uagrasp.taskspace.tasks.base import KnotStates, TaskVariable
from uagrasp.types import FloatArray


def _check_length(name: str, n: int, nv: int) -> None:
    if n != nv:
        raise InputError(f"{name}: {n} joint values given, the robot has nv = {nv}")


@dataclass(frozen=True, repr=False, kw_only=True)
class JointLimits(TaskVariable):
    """Penalise coordinates that come within ``margin`` (fraction of the range) of a limit.

    phi_j = min(0, q_j - (lo_j + m_j)) + max(0, q_j - (up_j - m_j)), m_j = margin (up_j - lo_j);
    dimension nv, radians, target 0; J = diag(1 where active). The hardware limits themselves
    bound the QP; this TV keeps the plan away from them (paper IV-D-3).
    """

    lower: tuple[float, ...]
    upper: tuple[float, ...]
    margin: float = 0.05

    def __post_init__(self) -> None:
        super().__post_init__()
        lo, up = np.asarray(self.lower, float), np.asarray(self.upper, float)
        if lo.shape != up.shape or lo.size == 0 or np.any(~np.isfinite(lo)) or np.any(up < lo):
            raise InputError(f"{self.name}: lower/upper must be finite, equal length, "
                             "lower <= upper")
        if not 0 <= self.margin < 0.5:
            raise InputError(f"{self.name}: margin must be a fraction in [0, 0.5), "
                             f"got {self.margin!r}")

    def dim(self, nv: int) -> int:
        _check_length(self.name, len(self.lower), nv)
        return nv

    def value(self, knots: KnotStates, reading: SurfaceReading | None
              ) -> tuple[FloatArray, FloatArray]:
        lo, up = np.asarray(self.lower), np.asarray(self.upper)
        m = self.margin * (up - lo)
        below = knots.q - (lo + m)
        above = knots.q - (up - m)
        phi = np.minimum(0.0, below) + np.maximum(0.0, above)
        active = (below < 0) | (above > 0)
        J = active[:, :, None] * np.eye(knots.nv)[None]
        return phi, J

    def constraint(self, knots: KnotStates, reading: SurfaceReading | None
                   ) -> tuple[FloatArray, FloatArray]:
        """g_j = max(lo_j + m_j - q_j, q_j - up_j + m_j) <= 0: inside the band-shrunk range.
        At most one side is positive; the nearer side gives the row (the switch is at
        mid-range, far from either band)."""
        lo, up = np.asarray(self.lower), np.asarray(self.upper)
        m = self.margin * (up - lo)
        low = lo + m - knots.q
        high = knots.q - (up - m)
        g = np.maximum(low, high)
        sign = np.where(high >= low, 1.0, -1.0)
        return g, sign[:, :, None] * np.eye(knots.nv)[None]


@dataclass(frozen=True, repr=False, kw_only=True)
class Posture(TaskVariable):
    """A mild pull toward a reference posture: phi = w * (q - q_ref), dimension nv, radians."""

    reference: tuple[float, ...]
    weights: tuple[float, ...]

    def __post_init__(self) -> None:
        super().__post_init__()
        ref, w = np.asarray(self.reference, float), np.asarray(self.weights, float)
        if ref.size == 0 or ref.shape != w.shape or not np.all(np.isfinite(ref)) or \
                not np.all(np.isfinite(w)) or np.any(w < 0):
            raise InputError(f"{self.name}: reference and weights must be finite, equal length, "
                             f"weights >= 0")

    def dim(self, nv: int) -> int:
        _check_length(self.name, len(self.reference), nv)
        return nv

    def value(self, knots: KnotStates, reading: SurfaceReading | None
              ) -> tuple[FloatArray, FloatArray]:
        w = np.asarray(self.weights)
        phi = w * (knots.q - np.asarray(self.reference))
        J = np.broadcast_to(np.diag(w), (len(knots), knots.nv, knots.nv)).copy()
        return phi, J
