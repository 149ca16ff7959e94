"""The surface-model protocol the planner reads, and one batched reading for all knots.

``taskspace`` does not import ``gpisp``: any object with ``query(points)`` returning ``.mean``
(m,), ``.gradient`` (m, 3), ``.variance`` (m,) and ``.variance_gradient`` (m, 3), and a property
``max_variance`` serves (a GPISP does; so does an analytic shape in the tests). A cheaper
``query_mean_gradient(points)`` (``.mean`` and ``.gradient`` only) serves the cheap batch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from uagrasp.types import FloatArray

# Central-difference step (m) for the Hessian of the potential from its analytic gradient; the
# potential varies on the kernel length scale (~0.1 m), so h^2 truncation error is ~1e-6 relative.
HESSIAN_STEP = 1e-4
_STENCIL = np.vstack([np.eye(3), -np.eye(3)]) * HESSIAN_STEP


class SurfaceModel(Protocol):
    """Everything taskspace may ask of a belief (a GPISP, or any object with these members).

    - ``max_variance``: the prior variance (V far from every contact).
    - ``query(points (M, 3))``: an object with ``mean`` (M,) psi, ``gradient`` (M, 3),
      ``variance`` (M,) V and ``variance_gradient`` (M, 3).
    - ``query_mean_gradient(points (M, 3))``: the same without the variance (``mean`` and
      ``gradient`` only), the cheap call most TVs need.
    - ``observations``: the contacts the belief was fitted to, with ``points`` (N, 3) world
      metres, or None for an analytic surface (the grasp problem's reach centroid reads it).
    - optional, ``query_mean_hessian(points (M, 3))``: ``mean``, ``gradient`` and ``hessian``
      (M, 3, 3) of psi; without it ``read_surface`` differentiates grad psi centrally.
    """

    @property
    def max_variance(self) -> float: ...

    def query(self, points: FloatArray) -> Any: ...

    def query_mean_gradient(self, points: FloatArray) -> Any: ...

    @property
    def observations(self) -> Any | None: ...


@dataclass(frozen=True)
class SurfaceReading:
    """Belief readings at query points laid out (K knots, m points) for one term.

    Attributes:
        mean: potential psi, (K, m).
        gradient: grad psi, (K, m, 3), 1/m.
        variance: V, (K, m); None unless requested.
        variance_gradient: grad V, (K, m, 3); None unless requested.
        hessian: Hessian of psi, (K, m, 3, 3): the model's analytic one
            (``query_mean_hessian``) if it has it, else by central differences of grad psi;
            None unless requested.
        carry: the request's ``carry``, handed back unchanged.
    """

    mean: FloatArray
    gradient: FloatArray
    variance: FloatArray | None = None
    variance_gradient: FloatArray | None = None
    hessian: FloatArray | None = None
    carry: Any = None


@dataclass(frozen=True)
class SurfaceRequest:
    """Points (K, m, 3) a term wants read, and what it needs besides psi and grad psi.

    ``project_variance``: read the variance (and its gradient) not at the point but at its
    projection onto the belief's zero level set, one Newton step x - psi g / |g|^2 (at most
    MAX_PROJECTION metres; no projection where |g| vanishes).
    ``carry``: anything the term computed with its points and needs again in ``value`` (the
    points' Jacobians): the reading hands it back, so it is not computed twice.
    """

    points: FloatArray
    variance: bool = False
    hessian: bool = False
    project_variance: bool = False
    carry: Any = field(default=None, compare=False)


# Longest projection step (m): beyond about a length scale the linearisation means nothing.
MAX_PROJECTION = 0.05


def project_to_surface(points: FloatArray, mean: FloatArray, gradient: FloatArray) -> FloatArray:
    """One Newton step of points (n, 3) onto psi = 0, clamped to MAX_PROJECTION metres."""
    gg = np.sum(gradient * gradient, axis=-1)
    step = np.where(gg > 1e-12, mean / np.maximum(gg, 1e-12), 0.0)[:, None] * gradient
    norm = np.linalg.norm(step, axis=-1, keepdims=True)
    step *= np.minimum(1.0, MAX_PROJECTION / np.maximum(norm, 1e-300))
    return points - step


def read_surface(model: SurfaceModel, requests: Sequence[SurfaceRequest | None]
                 ) -> list[SurfaceReading | None]:
    """Answer all requests with at most two batched model calls (the hot path of planning).

    One mean-and-gradient call covers every point (with the Hessian from the model's
    ``query_mean_hessian`` if it has one, else from central-difference stencils in the same
    call); one full call covers the points whose variance is needed (at the points, or at
    their surface projections).
    """
    # A model with an analytic Hessian (GPISP.query_mean_hessian) answers every point in one
    # call when any request asks for it; the others get it by central differences.
    read_hessian = getattr(model, "query_mean_hessian", None)  # optional in the protocol
    analytic = read_hessian is not None and any(r is not None and r.hessian for r in requests)
    cheap: list[FloatArray] = []
    for req in requests:
        if req is None:
            continue
        pts = req.points.reshape(-1, 3)
        cheap.append(pts)
        if req.hessian and not analytic:
            cheap.append((pts[:, None, :] + _STENCIL[None]).reshape(-1, 3))
    c_hess = None
    if cheap:
        if analytic and read_hessian is not None:
            res = read_hessian(np.concatenate(cheap))
            c_hess = np.asarray(res.hessian)
        else:
            res = model.query_mean_gradient(np.concatenate(cheap))
        c_mean, c_grad = np.asarray(res.mean), np.asarray(res.gradient)
    partial: list[tuple[FloatArray, FloatArray, FloatArray | None] | None] = []
    full: list[FloatArray] = []
    i = 0
    for req in requests:
        if req is None:
            partial.append(None)
            continue
        K, m = req.points.shape[:2]
        n = K * m
        mean, grad = c_mean[i:i + n], c_grad[i:i + n]
        hess = None
        if req.hessian and c_hess is not None:
            hess = c_hess[i:i + n].reshape(K, m, 3, 3)
        i += n
        if req.hessian and c_hess is None:
            g = c_grad[i:i + 6 * n].reshape(n, 2, 3, 3)  # (point, +/-, axis, component)
            i += 6 * n
            H = (g[:, 0] - g[:, 1]) / (2 * HESSIAN_STEP)  # H[a, c] = d grad_c / d x_a
            hess = (0.5 * (H + np.swapaxes(H, 1, 2))).reshape(K, m, 3, 3)
        partial.append((mean, grad, hess))
        if req.variance:
            pts = req.points.reshape(-1, 3)
            full.append(project_to_surface(pts, mean, grad) if req.project_variance else pts)
    if full:
        res_full = model.query(np.concatenate(full))
        f_var, f_vgrad = np.asarray(res_full.variance), np.asarray(res_full.variance_gradient)
    out: list[SurfaceReading | None] = []
    j = 0
    for req, part in zip(requests, partial):
        if req is None or part is None:
            out.append(None)
            continue
        K, m = req.points.shape[:2]
        n = K * m
        mean, grad, hess = part
        var = vgrad = None
        if req.variance:
            var = f_var[j:j + n].reshape(K, m)
            vgrad = f_vgrad[j:j + n].reshape(K, m, 3)
            j += n
        out.append(SurfaceReading(mean.reshape(K, m), grad.reshape(K, m, 3), var, vgrad, hess,
                                  req.carry))
    return out
