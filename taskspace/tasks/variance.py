"""The variance task variable (paper IV-B): the belief's variance at the fingertips."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uagrasp.taskspace.surface import SurfaceReading, SurfaceRequest, tangential
from uagrasp.taskspace.tasks.base import FramePointsTaskVariable, KnotStates
from uagrasp.errors import InputError
from uagrasp.types import FloatArray


@dataclass(frozen=True, repr=False)
class FingertipVariance(FramePointsTaskVariable):
    """phi_i = V(x_i), the belief variance at each fingertip x_i = phi_i(q); dimension = fingers.

    Jacobian (``tangential=False``, paper eq. 2): grad V(x_i)^T J_i. With ``tangential=True``
    (paper IV-B-2, the default) grad V is replaced by its component along the surface,
    v_t = v - (n.v / |n|^2) n with n = grad psi(x_i): "maximise variance, keeping constant
    distance to surface". That row is deliberately not d(phi)/dq.

    ``on_surface`` (with ``tangential``; default on, beyond the paper): phi_i is read at the
    tip's projection onto the belief's zero level set, x - psi g / |g|^2 (g = grad psi(x)),
    and v is grad V there. Then moving a tip off the surface does not raise phi, so the
    Gauss-Newton acceptance test (on the true cost) agrees with the tangential row; without
    it, the variance term pulls the tips off the surface, where V is larger (measured on the
    one-sided sphere belief of tests/taskspace: tips 1-5 cm off the surface at the default
    variance_precision 100 without it, < 1.5 cm with it).

    Target per finger: V_max (explore-grasp) or 0 (exploit-grasp); mixing them gives the mixed
    grasps of paper IV-C. Units: V is in psi^2 (dimensionless).
    """

    tangential: bool = True
    on_surface: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        t = np.atleast_1d(np.asarray(self.target, dtype=float))
        if t.size not in (1, len(self.points)) or np.any(t < 0):
            raise InputError(f"{self.name}: target must be one value or one per finger, >= 0")

    @property
    def exact_jacobian(self) -> bool:
        return not self.tangential

    def request(self, knots: KnotStates) -> SurfaceRequest:
        return SurfaceRequest(self.positions(knots), variance=True,
                              project_variance=self.tangential and self.on_surface)

    def value(self, knots: KnotStates, reading: SurfaceReading | None
              ) -> tuple[FloatArray, FloatArray]:
        assert reading is not None and reading.variance is not None
        v = reading.variance_gradient
        if self.tangential:
            v = tangential(v, reading.gradient)
        return reading.variance, np.einsum("kmi,kmij->kmj", v, self.linear_jacobians(knots))
