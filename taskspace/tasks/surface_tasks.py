"""Object-centric task variables read from the belief's potential psi (paper III-B, IV-D-3)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uagrasp.errors import InputError
from uagrasp.robot.batched import cross
from uagrasp.taskspace.surface import SurfaceReading, SurfaceRequest
from uagrasp.taskspace.tasks.base import FramePointsTaskVariable, KnotStates, need_reading
from uagrasp.types import FloatArray


@dataclass(frozen=True, repr=False, kw_only=True)
class SurfacePotential(FramePointsTaskVariable):
    """The belief potential at frame origins: phi_i = psi(x_i), dimension = len(frames).

    With the fingertip frames and target 0 this is "bring fingertips to the surface"; with the
    palm centre it moves the hand toward the object. J_i = grad psi(x_i)^T J_lin,i.
    Units: psi is dimensionless, ~ signed distance in metres near the surface.
    """

    reads_belief = True

    def request(self, knots: KnotStates) -> SurfaceRequest:
        return SurfaceRequest(self.positions(knots))

    def value(self, knots: KnotStates, reading: SurfaceReading | None
              ) -> tuple[FloatArray, FloatArray]:
        reading = need_reading(reading, self.name)
        return reading.mean, np.einsum("kmi,kmij->kmj", reading.gradient,
                                       self.linear_jacobians(knots))


@dataclass(frozen=True, repr=False, kw_only=True)
class SurfaceAlignment(FramePointsTaskVariable):
    """Align a frame axis with the belief's unit normal: phi_i = a_i . n_i,
    n = grad psi / |grad psi|.

    a_i is the frame's z axis (world). With the fingertip frames (z = pad normal) and target -1
    the pads face the surface ("orient each finger to align with the surface locally"); with the
    palm centre (z = hand axis) and target -1 the palm's inner side faces the object.
    J_i = (a x n)^T J_ang + a^T (dn/dx) J_lin with dn/dx = (I - n n^T) Hess(psi) / |grad psi|.
    """

    reads_belief = True

    target: float | tuple[float, ...] = -1.0

    def request(self, knots: KnotStates) -> SurfaceRequest:
        return SurfaceRequest(self.positions(knots), hessian=True)

    def value(self, knots: KnotStates, reading: SurfaceReading | None
              ) -> tuple[FloatArray, FloatArray]:
        reading = need_reading(reading, self.name)
        if reading.hessian is None:
            raise InputError(f"{self.name}: needs a belief reading with the Hessian of psi")
        idx = knots.frame(self.points)
        a = knots.rotations[:, idx][..., 2]  # (K, m, 3): the frame z axes
        g = reading.gradient
        gn = np.maximum(np.linalg.norm(g, axis=-1, keepdims=True), 1e-9)
        n = g / gn
        phi = np.sum(a * n, axis=-1)
        J = knots.jacobians[:, idx]
        # d a / dq = J_ang x a  ->  n . (w x a) = w . (a x n)
        row_ang = np.einsum("kmi,kmij->kmj", cross(a, n), J[:, :, 3:, :])
        # a^T dn/dx = (a - (a.n) n)^T Hess / |g|: the projector applied to a, not to Hess.
        a_perp = (a - phi[..., None] * n) / gn
        row_lin = np.einsum("kmi,kmij->kmj", (a_perp[..., None, :] @ reading.hessian)[..., 0, :],
                            J[:, :, :3, :])
        return phi, row_ang + row_lin
