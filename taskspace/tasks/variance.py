"""The variance task variable (paper IV-B): the belief's variance at the fingertips."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uagrasp.errors import InputError
from uagrasp.geometry import tangential
from uagrasp.taskspace.surface import MAX_PROJECTION, SurfaceReading, SurfaceRequest
from uagrasp.taskspace.tasks.base import FramePointsTaskVariable, KnotStates
from uagrasp.types import FloatArray


@dataclass(frozen=True, repr=False, kw_only=True)
class FingertipVariance(FramePointsTaskVariable):
    """phi_i = V at fingertip x_i = phi_i(q), the belief's variance (psi^2, dimensionless);
    dimension = fingers.

    Two readings of "the variance at the fingertip":

    - ``on_surface=True`` (the default, beyond the paper's letter): phi_i = V(p(x_i)) at the
      tip's projection onto the belief's zero level set, one Newton step
      p(x) = x - psi g / |g|^2 (g = grad psi(x), at most MAX_PROJECTION m). The Jacobian is the
      exact gradient of that value, through the projection:
      dp/dx = I - D, D = (g g^T + psi H - 2 psi g (H g)^T / |g|^2) / |g|^2 (H = Hessian of psi),
      so d phi / dq = grad V(p)^T (I - D) J_i. On the surface (psi = 0), I - D is the projector
      I - g g^T / |g|^2 onto the tangent plane: this *is* the paper's "maximise variance,
      keeping constant distance to surface" (IV-B-2), as an exact derivative, so the
      Gauss-Newton model and the cost that accepts its steps agree. ``tangential`` is then moot.
    - ``on_surface=False``: phi_i = V(x_i), the paper's phi. With ``tangential=False`` the row
      is grad V(x_i)^T J_i (eq. 2, exact). With ``tangential=True`` (IV-B-2) grad V is replaced
      by its tangential part v_t = v - (n.v / |n|^2) n, n = grad psi(x_i): that row is
      deliberately not d(phi)/dq (its raw gradient and its orthogonality to grad psi are what
      the tests check).

    Target per finger: an explore target (a reachable V*, see ``grasp_problem``) or 0
    (exploit-grasp); mixing them gives the mixed grasps of paper IV-C.
    """

    reads_belief = True

    tangential: bool = True
    on_surface: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        t = np.atleast_1d(np.asarray(self.target, dtype=float))
        if t.size not in (1, len(self.points)) or np.any(t < 0):
            raise InputError(f"{self.name}: target must be one value or one per finger, >= 0")

    @property
    def exact_jacobian(self) -> bool:
        return self.on_surface or not self.tangential

    def request(self, knots: KnotStates) -> SurfaceRequest:
        return SurfaceRequest(self.positions(knots), variance=True, hessian=self.on_surface,
                              project_variance=self.on_surface)

    def value(self, knots: KnotStates, reading: SurfaceReading | None
              ) -> tuple[FloatArray, FloatArray]:
        if reading is None or reading.variance is None or reading.variance_gradient is None:
            raise InputError(f"{self.name}: needs a belief reading with the variance")
        v: FloatArray = reading.variance_gradient
        if self.on_surface:
            v = np.einsum("kmji,kmj->kmi", projection_jacobian(reading), v)
        elif self.tangential:
            v = tangential(v, reading.gradient)
        return reading.variance, np.einsum("kmi,kmij->kmj", v, self.linear_jacobians(knots))


def projection_jacobian(reading: SurfaceReading) -> FloatArray:
    """dp/dx (K, m, 3, 3) of the clamped Newton projection p(x) of ``project_to_surface``.

    Unclamped, p = x - s with s = psi g / |g|^2 and ds/dx = D as in FingertipVariance. Clamped
    to length M (|s| > M), p = x - M s/|s| and dp/dx = I - (M/|s|)(I - u u^T) D, u = s/|s|.
    Where |g| vanishes p = x. ``reading`` must hold the Hessian at the unprojected points.
    """
    if reading.hessian is None:
        raise InputError("projection_jacobian: the reading has no Hessian of psi")
    psi, g, H = reading.mean, reading.gradient, reading.hessian
    gg = np.sum(g * g, axis=-1)
    ok = gg > 1e-12
    ggs = np.where(ok, gg, 1.0)
    Hg = np.einsum("kmij,kmj->kmi", H, g)
    D = (np.einsum("kmi,kmj->kmij", g, g) + psi[..., None, None] * H
         - 2.0 * psi[..., None, None] * np.einsum("kmi,kmj->kmij", g, Hg) / ggs[..., None, None])
    D /= ggs[..., None, None]
    s = np.where(ok, psi / ggs, 0.0)[..., None] * g
    norm = np.linalg.norm(s, axis=-1)
    eye = np.eye(3)
    clamped = norm > MAX_PROJECTION
    if np.any(clamped):
        u = s / np.maximum(norm, 1e-300)[..., None]
        scale = np.where(clamped, MAX_PROJECTION / np.maximum(norm, 1e-300), 1.0)
        tang = eye - np.einsum("kmi,kmj->kmij", u, u)
        Dc = scale[..., None, None] * np.einsum("kmij,kmjl->kmil", tang, D)
        D = np.where(clamped[..., None, None], Dc, D)
    dp = eye - D
    return np.where(ok[..., None, None], dp, eye)
