"""What a GPISP holds and returns (its observations, the posterior at query points), the
tangential projection of paper IV-B, and the checks of its numeric inputs."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from uagrasp import geometry
from uagrasp.checks import as_finite_array
from uagrasp.errors import InputError
from uagrasp.types import FloatArray


@dataclass(frozen=True)
class Query:
    """Posterior at M query points (world frame, metres).

    Attributes:
        mean: (M,) psi(x), the posterior mean of f (negative inside the belief).
        gradient: (M, 3) grad psi(x), in 1/m (f is unitless, ~ metres near the surface).
        variance: (M,) V(x) = sp^2 - k*^T G^-1 k*, in [0, sp^2].
        variance_gradient: (M, 3) grad V(x) = -2 (dk*/dx)^T G^-1 k*, per metre.
    """

    mean: FloatArray
    gradient: FloatArray
    variance: FloatArray
    variance_gradient: FloatArray


@dataclass(frozen=True)
class MeanGradient:
    """Posterior mean psi (M,) and its gradient (M, 3) at M points: the planner's hot path."""

    mean: FloatArray
    gradient: FloatArray


@dataclass(frozen=True)
class MeanGradientHessian:
    """psi (M,), grad psi (M, 3) (1/m) and the Hessian of psi (M, 3, 3) (1/m^2) at M points."""

    mean: FloatArray
    gradient: FloatArray
    hessian: FloatArray


@dataclass(frozen=True)
class Observations:
    """The contacts a GPISP holds, in the order they were added (arrays are copies).

    Attributes:
        points: (N, 3) contact points, world frame, metres.
        normals: (N, 3) outward unit normals (normalised on input).
        value_noise_std: (N,) noise std of each value observation (as given, before the floor).
        gradient_noise_std: (N,) noise std of each gradient component (as given).
        values: (N,) the observed f (0 at a contact; > 0 at a free-space point, psi units).

    A value-only observation (:meth:`GPISP.add_values`) has a zero normal: its gradient
    observation is uninformative (see ``VALUE_ONLY_GRADIENT_NOISE_REL``).
    """

    points: FloatArray
    normals: FloatArray
    value_noise_std: FloatArray
    gradient_noise_std: FloatArray
    values: FloatArray

    @property
    def surface(self) -> np.ndarray:
        """(N,) bool: the contacts (a point on the surface with its normal), not the
        value-only observations."""
        return np.asarray(np.any(self.normals != 0.0, axis=1))

    @property
    def surface_points(self) -> FloatArray:
        """The contacts' points (n, 3): what bounds the belief (the touches' box)."""
        return self.points[self.surface]


def check_contacts(points: Any, normals: Any, value_noise_std: Any, gradient_noise_std: Any,
                   ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """GPISP.add's inputs checked: points (k, 3), unit normals (k, 3), the noise stds (k,)
    each (None: not allowed here; the model resolves its defaults first). InputError naming
    the input otherwise (non-finite values, shapes, zero normals, negative noise)."""
    pts = as_finite_array(points, "points", (None, 3))
    nrm = as_finite_array(normals, "normals", (None, 3))
    k = pts.shape[0]
    if nrm.shape[0] != k:
        raise InputError(f"normals: expected {k} rows to match points, got {nrm.shape[0]}")
    norms = np.linalg.norm(nrm, axis=1)
    bad = np.flatnonzero(norms < 1e-12)
    if bad.size:
        raise InputError(
            f"normals: {bad.size} zero-length normal(s) (rows {bad[:5].tolist()}) cannot be "
            "normalised"
        )
    vn = np.broadcast_to(_noise(value_noise_std, "value_noise_std", k), (k,)).astype(np.float64)
    gn = np.broadcast_to(_noise(gradient_noise_std, "gradient_noise_std", k), (k,))
    return pts, nrm / norms[:, None], vn, gn.astype(np.float64)


def tangential(v: FloatArray, n: FloatArray, min_norm: float = 1e-12) -> FloatArray:
    """The paper's tangential projection (IV-B): v_t = v - ((n . v) / |n|^2) n, row-wise
    (``uagrasp.geometry.tangential``, with its inputs checked).

    Used by the variance task variable with v = grad V and n = grad psi: "maximise variance,
    keeping constant distance to the surface". v_t is orthogonal to n.

    Args:
        v: (M, 3) or (3,) vectors to project (e.g. variance gradients).
        n: same shape, the directions to remove (e.g. mean gradients; need not be unit).
        min_norm: where |n| <= min_norm there is no surface direction to keep: v is returned
            unchanged at those rows (far from all contacts grad psi -> 0).

    Returns:
        v_t with the shape of v.

    Raises:
        InputError: non-finite values, or shapes other than two equal (M, 3) or (3,).
    """
    v = as_finite_array(v, "v")
    n = as_finite_array(n, "n")
    if v.shape != n.shape or v.shape[-1:] != (3,) or v.ndim > 2:
        raise InputError(f"tangential: v and n must both be (M, 3) or (3,), got {v.shape} and "
                         f"{n.shape}")
    return geometry.tangential(v, n, min_norm)


def _positive(value: Any, name: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected a number, got {value!r}") from exc
    if not (math.isfinite(x) and x > 0.0):
        raise InputError(f"{name}: must be finite and > 0, got {value!r}")
    return x


def _noise(value: Any, name: str, count: int | None = None) -> float | FloatArray:
    """A noise std: finite and >= 0; a scalar, or (count,) when count is given."""
    arr = as_finite_array(value, name)
    if count is None or arr.ndim == 0:
        if arr.ndim != 0:
            raise InputError(f"{name}: expected a scalar, got shape {arr.shape}")
        if arr < 0.0:
            raise InputError(f"{name}: a noise std must be >= 0, got {float(arr)!r}")
        return float(arr)
    if arr.shape != (count,):
        raise InputError(f"{name}: expected a scalar or shape ({count},), got {arr.shape}")
    if np.any(arr < 0.0):
        raise InputError(f"{name}: a noise std must be >= 0, got min {float(arr.min())!r}")
    return arr


def check_values(values: Any, count: int) -> FloatArray:
    """Observed values: finite, a scalar or (count,); returned as (count,) float64."""
    vals = as_finite_array(values, "values")
    if vals.shape not in ((), (count,)):
        raise InputError(f"values: expected a scalar or shape ({count},), got {vals.shape}")
    return np.broadcast_to(vals, (count,)).astype(np.float64)
