"""Analytic grasp quality from contacts on the true surface: force closure and the
Ferrari-Canny epsilon (Ferrari and Canny 1992; as in Miller and Allen's GraspIt!).

Model, and every choice that changes the number:

- **Point contacts with Coulomb friction** (no torsional friction), coefficient ``mu``
  (default 0.5). The friction cone at contact i, with inward normal n_i = -(outward normal), is
  linearised by ``edges`` (default 8) forces f_ij = n_i + mu (cos a_j t1_i + sin a_j t2_i),
  a_j = 2 pi j / edges: unit normal component, so the hull is that of grasps whose normal forces
  sum to at most 1 (the "L1" grasp, Ferrari-Canny's Q_1). With mu = 0 each contact gives its
  normal force only.
- **Wrenches about the object's centre** c, torques divided by ``torque_scale`` (a length, m:
  :func:`object_radius`, the largest distance from the centre to the surface, by default), so
  that forces and torques share one unit and epsilon does not depend on the object's size:
  w_ij = (f_ij, (p_i - c) x f_ij / torque_scale), shape (6,).
- **Force closure** iff the origin lies strictly inside the convex hull of the wrenches
  (scipy.spatial.ConvexHull, Qhull); **epsilon** = the distance from the origin to the hull's
  nearest facet (the largest ball of wrenches the grasp resists in every direction), 0 when
  not force closure. Fewer than 7 wrenches, or wrenches of rank < 6 (e.g. two antipodal
  contacts: nothing resists a torque about the line through them), cannot enclose the origin of
  6D space: not force closure, epsilon 0, no exception.

Frames and units: points (K, 3) and outward normals (K, 3) in the world frame, metres; the
centre (3,) in the same frame. Epsilon is invariant to a rigid motion of the whole set.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from uagrasp.checks import as_finite_array
from uagrasp.errors import InputError
from uagrasp.robot.sim import Contact
from uagrasp.robot.world import WorldObject
from uagrasp.types import FloatArray

DEFAULT_MU = 0.5
"""Friction coefficient of the quality measure: a rubber-padded finger on wood or plastic."""

DEFAULT_EDGES = 8
"""Edges of the linearised friction cone."""

INSIDE_TOL = 1e-10
"""The origin must lie at least this far inside every facet (in wrench units) to count."""


@dataclass(frozen=True)
class GraspQuality:
    """Force closure and the Ferrari-Canny epsilon of a set of contacts.

    Attributes:
        force_closure: the contact wrenches positively span the wrench space.
        epsilon: distance from the origin to the nearest facet of the wrench hull (force units
            of a unit total normal force; torques per ``torque_scale``); 0 if not force closure.
        wrenches: the contact wrenches (K * edges, 6) the hull was built from.
        rank: the rank of the wrench set (6 for a set that can be force closure).
        weakest: the outward unit normal (6,) of the hull's nearest facet, the wrench
            direction the grasp resists least; None if not force closure.
    """

    force_closure: bool
    epsilon: float
    wrenches: FloatArray
    rank: int
    weakest: FloatArray | None = None


def _tangents(n: FloatArray, P: FloatArray, c: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Two unit tangents (K, 3) orthogonal to the unit normals n (K, 3) and each other.

    The first edge of each cone points, in the tangent plane, toward the other contacts'
    centroid (else away from the centre c, else along a world axis): a choice that moves with
    the contacts, so that a rigid motion of the whole set moves every cone's edges with it and
    epsilon does not change (a world-fixed choice would turn the linearised cones against the
    contacts and change epsilon by up to a percent)."""
    K = len(n)
    toward = (P.sum(axis=0)[None, :] - P) / max(K - 1, 1) - P if K > 1 else np.zeros_like(P)
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.empty_like(n)
    for k in range(K):
        for v in (toward[k], P[k] - c, helper[k]):
            t = v - float(v @ n[k]) * n[k]
            if np.linalg.norm(t) > 1e-6 * max(float(np.linalg.norm(v)), 1e-12):
                break
        t1[k] = t / np.linalg.norm(t)
    return t1, np.cross(n, t1)


def contact_wrenches(points: object, normals: object, center: object, torque_scale: float,
                     mu: float = DEFAULT_MU, edges: int = DEFAULT_EDGES) -> FloatArray:
    """The linearised friction-cone wrenches (K * edges, 6) of point contacts (see the module):
    forces first, then torques about ``center`` divided by ``torque_scale`` (m).

    Args:
        points: contact points (K, 3) on the object's surface, world frame, m.
        normals: the surface's outward normals (K, 3) there (normalised here).
        center: the object's centre (3,), m.
        torque_scale: the length torques are divided by, m (> 0).
        mu: the friction coefficient (>= 0); 0 gives one wrench per contact.
        edges: the friction cone's edges (>= 3).
    """
    P = as_finite_array(points, "points", (None, 3))
    N = as_finite_array(normals, "normals", (len(P), 3))
    c = as_finite_array(center, "center", (3,))
    mu, scale, edges = _check_parameters(mu, torque_scale, edges)
    norm = np.linalg.norm(N, axis=1, keepdims=True)
    if np.any(norm < 1e-12):
        raise InputError(f"normals: row {int(np.argmin(norm))} is zero; outward unit normals "
                         f"are needed")
    n = -N / norm  # the contact force pushes into the object
    if mu == 0.0 or len(P) == 0:
        forces = n[:, None, :]
    else:
        t1, t2 = _tangents(n, P, c)
        a = 2.0 * np.pi * np.arange(edges) / edges
        forces = (n[:, None, :] + mu * (np.cos(a)[None, :, None] * t1[:, None, :]
                                        + np.sin(a)[None, :, None] * t2[:, None, :]))
    arms = np.broadcast_to((P - c)[:, None, :], forces.shape)
    torques = np.cross(arms, forces) / scale
    return np.concatenate([forces, torques], axis=2).reshape(-1, 6)


def _check_parameters(mu: float, torque_scale: float, edges: int) -> tuple[float, float, int]:
    try:
        mu, scale = float(mu), float(torque_scale)
    except (TypeError, ValueError):
        raise InputError(f"mu and torque_scale must be numbers, got {mu!r}, "
                         f"{torque_scale!r}") from None
    if not (math.isfinite(mu) and mu >= 0):
        raise InputError(f"mu must be a finite friction coefficient >= 0, got {mu!r}")
    if not (math.isfinite(scale) and scale > 0):
        raise InputError(f"torque_scale must be a positive finite length in metres, "
                         f"got {torque_scale!r}")
    if isinstance(edges, bool) or not isinstance(edges, (int, np.integer)) or edges < 3:
        raise InputError(f"edges must be an integer >= 3 (friction cone edges), got {edges!r}")
    return mu, scale, int(edges)


def grasp_quality(points: object, normals: object, center: object, torque_scale: float,
                  mu: float = DEFAULT_MU, edges: int = DEFAULT_EDGES) -> GraspQuality:
    """Force closure and the Ferrari-Canny epsilon of point contacts with friction (see the
    module; arguments as in :func:`contact_wrenches`). Degenerate sets (fewer than 7 wrenches,
    rank < 6, a hull Qhull cannot build) are not force closure, epsilon 0."""
    W = contact_wrenches(points, normals, center, torque_scale, mu, edges)
    rank = int(np.linalg.matrix_rank(W, tol=1e-9)) if len(W) else 0
    if len(W) < 7 or rank < 6:
        return GraspQuality(False, 0.0, W, rank)
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(W)
    except QhullError:  # flat within Qhull's precision: no interior for the origin to be in
        return GraspQuality(False, 0.0, W, rank)
    # Facet equations: a . x + b <= 0 inside, |a| = 1, so -b is the origin's distance to it.
    k = int(np.argmin(-hull.equations[:, -1]))
    depth = float(-hull.equations[k, -1])
    if depth <= INSIDE_TOL:
        return GraspQuality(False, 0.0, W, rank)
    return GraspQuality(True, depth, W, rank, hull.equations[k, :6].copy())


def object_radius(obj: WorldObject) -> float:
    """The largest distance from the object's centre (its frame's origin) to its surface, m:
    the default torque scale."""
    vertices = np.asarray(obj.shape.mesh().vertices, dtype=float)
    return float(np.max(np.linalg.norm(vertices, axis=1)))


def object_quality(obj: WorldObject, points: object, normals: object, mu: float = DEFAULT_MU,
                   edges: int = DEFAULT_EDGES) -> GraspQuality:
    """:func:`grasp_quality` of contacts on ``obj``: about its centre (its pose's origin),
    torques per :func:`object_radius`."""
    return grasp_quality(points, normals, obj.pose[:3, 3], object_radius(obj), mu, edges)


def contacts_quality(obj: WorldObject, contacts: Iterable[Contact], mu: float = DEFAULT_MU,
                     edges: int = DEFAULT_EDGES) -> GraspQuality:
    """:func:`object_quality` of the contacts with the true object among ``contacts`` (e.g.
    ``World.close(q).contacts``), at their true points and normals (no sensor noise)."""
    mine = [c for c in contacts if c.observation]
    points = np.array([c.true_point for c in mine], dtype=float).reshape(-1, 3)
    normals = np.array([c.true_normal for c in mine], dtype=float).reshape(-1, 3)
    return object_quality(obj, points, normals, mu, edges)


__all__ = ["DEFAULT_EDGES", "DEFAULT_MU", "GraspQuality", "contact_wrenches", "contacts_quality",
           "grasp_quality", "object_quality", "object_radius"]
