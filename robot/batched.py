"""Vectorised exact signed distances between capsules, spheres and boxes, and batched kinematics.

Every robot body of the Schunk is a capsule (a segment swept by a ball), so its distances to the
other capsules, to spheres and to boxes (the table, obstacles, the palm housing) have closed
forms that numpy evaluates for all (knot, pair) rows at once; coal remains the reference and the
path for every other shape (``ProximityModel``).

Conventions (coal's, as in ``robot/proximity.py``): for members a (always a capsule here) and b,
the normal n is a unit vector from a to b, and the witness points satisfy p_b = p_a + d n, with
d > 0 separated and d < 0 penetrating. All positions share one frame (the world, in
``ProximityModel``) and are in metres. Arrays carry any leading batch shape ``(...)``: segments
``a0, a1`` are (..., 3), radii (...) or scalars, box rotations (..., 3, 3).

Signed distance of convex sets: sd(A (+) ball(r), B) = sd(A, B) - r, so a capsule's distance is
its axis segment's minus its radius, in penetration too. For two segments (or a segment and a
point) the segment distance is never negative: segments that cross can be separated by an
arbitrarily small shift. A segment inside a box has the penetration depth of the smallest
translation that separates them: the minimum overlap over the face normals of their Minkowski
difference, which for a box and a segment of direction D are the box axes e_i and e_i x D
(docs/robot.md, "Batched distances").

Degenerate cases: parallel segments (the distance is exact, the witness one of the closest
pairs), zero-length segments (a sphere), an axis through the other axis or through a sphere's
centre (any normal perpendicular to the axes; the witnesses are not unique there), a segment
parallel to a box face (the witness is one of the closest points), witnesses on a box edge or
corner (exact; the normal is the direction to the edge or corner).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from uagrasp.errors import InputError
from uagrasp.robot.model import joint_driver
from uagrasp.types import BoolArray, FloatArray, IntArray

if TYPE_CHECKING:  # robot/model.py does not import this module; the type is all we need
    from uagrasp.robot.model import Robot

_PARALLEL = 1e-12
"""Relative size of 1 - cos^2 of the angle between two segments below which they count as
parallel: their closest pair is then taken with s = 0 (exact distance either way)."""

_AXIS = 1e-9
"""Relative size |e_i x D| / |D| below which the SAT axis e_i x D is dropped (D along e_i: the
axis is undefined and the box axes suffice)."""


class Separation(NamedTuple):
    """Signed distances and witnesses of N pairs (a, b), one frame, metres.

    Attributes:
        distance: signed distance (...), negative when penetrating.
        point_a: witness point on member a (..., 3).
        point_b: witness point on member b (..., 3); point_b = point_a + distance * normal.
        normal: unit normal from a to b (..., 3).
    """

    distance: FloatArray
    point_a: FloatArray
    point_b: FloatArray
    normal: FloatArray

    def swapped(self) -> Separation:
        """The same separation seen from b: witnesses exchanged, normal reversed."""
        return Separation(self.distance, self.point_b, self.point_a, -self.normal)


def _dot(u: FloatArray, v: FloatArray) -> FloatArray:
    return np.einsum("...i,...i->...", u, v)


def _safe_div(num: FloatArray, den: FloatArray, ok: BoolArray) -> FloatArray:
    return np.where(ok, num / np.where(ok, den, 1.0), 0.0)


def segment_closest_parameters(p1: FloatArray, d1: FloatArray, p2: FloatArray, d2: FloatArray
                               ) -> tuple[FloatArray, FloatArray]:
    """Parameters (s, t) in [0, 1] (...) of a closest pair of the segments p1 + s d1, p2 + t d2.

    Ericson's clamped solution (Real-Time Collision Detection, 5.1.9), vectorised: s from the
    unconstrained optimum (0 for parallel or zero-length segments), t the best for that s,
    clamped, then s the best for that t, clamped (at the optimum this leaves s unchanged; KKT).
    Exact for parallel and zero-length segments (one of the closest pairs is returned).
    """
    r = p1 - p2
    a, e = _dot(d1, d1), _dot(d2, d2)
    b, c, f = _dot(d1, d2), _dot(d1, r), _dot(d2, r)
    denom = a * e - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(denom > _PARALLEL * a * e, np.clip((b * f - c * e) / denom, 0.0, 1.0), 0.0)
        t = np.where(e > 0.0, np.clip((b * s + f) / e, 0.0, 1.0), 0.0)
        s = np.where(a > 0.0, np.clip((b * t - c) / a, 0.0, 1.0), 0.0)
    return s, t


def _unit_or(v: FloatArray, norm: FloatArray, fallback: FloatArray) -> FloatArray:
    ok = norm > 0.0
    return np.where(ok[..., None], v / np.where(ok, norm, 1.0)[..., None], fallback)


def _perpendicular(u: FloatArray, v: FloatArray) -> FloatArray:
    """A unit vector perpendicular to u and v (..., 3), for normals at coincident axes:
    u x v if it is defined, else perpendicular to u (or v), else z."""
    w = cross(u, v)
    nw = np.linalg.norm(w, axis=-1)
    base = np.where((np.linalg.norm(u, axis=-1) > 0.0)[..., None], u, v)
    # The coordinate axis least aligned with base, crossed with it.
    axis = np.eye(3)[np.argmin(np.abs(base), axis=-1)]
    alt = cross(base, axis)
    alt = _unit_or(alt, np.linalg.norm(alt, axis=-1), np.array([0.0, 0.0, 1.0]))
    return _unit_or(w, nw, alt)


def capsule_capsule(a0: FloatArray, a1: FloatArray, ra: FloatArray, b0: FloatArray,
                    b1: FloatArray, rb: FloatArray) -> Separation:
    """Capsule (a0, a1, ra) vs capsule (b0, b1, rb): exact signed distance and witnesses.

    Args:
        a0, a1: end points of a's axis segment (..., 3), metres; a0 = a1 gives a sphere.
        ra: a's radius (...) or scalar, metres.
        b0, b1, rb: the same for b.

    Returns:
        Separation with d = |c_b - c_a| - ra - rb for the closest axis points c_a, c_b,
        n = (c_b - c_a) / |c_b - c_a|, p_a = c_a + ra n, p_b = c_b - rb n. Where the axes meet
        (|c_b - c_a| = 0) n is a unit vector perpendicular to both axes (not unique there).
    """
    a0, a1, b0, b1 = (np.asarray(x, dtype=float) for x in (a0, a1, b0, b1))
    da, db = a1 - a0, b1 - b0
    s, t = segment_closest_parameters(a0, da, b0, db)
    ca = a0 + s[..., None] * da
    cb = b0 + t[..., None] * db
    return _spheres(ca, _radius(ra, ca), cb, _radius(rb, cb), lambda: _perpendicular(da, db))


def capsule_sphere(a0: FloatArray, a1: FloatArray, ra: FloatArray, center: FloatArray,
                   rb: FloatArray) -> Separation:
    """Capsule (a0, a1, ra) vs sphere (center (..., 3), rb): exact signed distance, witnesses.

    The capsule-capsule formulas with b's segment reduced to its centre; where the centre lies
    on a's axis, n is perpendicular to the axis (not unique).
    """
    a0, a1, center = (np.asarray(x, dtype=float) for x in (a0, a1, center))
    da = a1 - a0
    a = _dot(da, da)
    s = np.clip(_safe_div(_dot(center - a0, da), a, a > 0.0), 0.0, 1.0)
    ca = a0 + s[..., None] * da
    return _spheres(ca, _radius(ra, ca), center, _radius(rb, center),
                    lambda: _perpendicular(da, np.zeros_like(da)))


def _radius(r: FloatArray, points: FloatArray) -> FloatArray:
    """Radii as an array of the points' batch shape (a scalar is broadcast)."""
    r = np.asarray(r, dtype=float)
    return r if r.shape == points.shape[:-1] else np.broadcast_to(r, points.shape[:-1])


def _spheres(ca: FloatArray, ra: FloatArray, cb: FloatArray, rb: FloatArray,
             fallback: Callable[[], FloatArray]) -> Separation:
    diff = cb - ca
    dist = np.sqrt(_dot(diff, diff))
    with np.errstate(divide="ignore", invalid="ignore"):
        n = diff / dist[..., None]
    coincide = dist <= 0.0
    if coincide.any():  # axes that meet: any unit normal perpendicular to them
        n = np.where(coincide[..., None], fallback(), n)
    ra, rb = ra[..., None], rb[..., None]
    return Separation(dist - ra[..., 0] - rb[..., 0], ca + ra * n, cb - rb * n, n)


def capsule_box(a0: FloatArray, a1: FloatArray, ra: FloatArray, rotation: FloatArray,
                center: FloatArray, half: FloatArray) -> Separation:
    """Capsule (a0, a1, ra) vs solid oriented box: exact signed distance and witnesses.

    Args:
        a0, a1: the capsule's axis end points (..., 3), metres (a0 = a1: a sphere).
        ra: its radius (...) or scalar, metres.
        rotation: R_world_box (..., 3, 3) (columns: the box axes in the common frame).
        center: the box centre (..., 3).
        half: the box half extents (..., 3), metres, > 0.

    Returns:
        Separation, a = the capsule, b = the box. Separated axis (the segment outside the box):
        the closest segment point is the exact minimiser of the piecewise quadratic squared
        distance (breakpoints where the segment crosses a face plane), p_b its nearest box
        point (on a face, edge or corner) and n the unit vector toward it. Segment meeting the
        box: d = -(depth + ra) with depth the smallest overlap over the separating axes e_i and
        e_i x D, n the axis (pointing from the capsule into the box), p_a the capsule's deepest
        point along n and p_b = p_a + d n, on the box's surface.
    """
    a0, a1 = np.asarray(a0, dtype=float), np.asarray(a1, dtype=float)
    shape = a0.shape[:-1]
    N = int(np.prod(shape))
    R = np.broadcast_to(np.asarray(rotation, dtype=float), (*shape, 3, 3)).reshape(N, 3, 3)
    c = np.broadcast_to(np.asarray(center, dtype=float), (*shape, 3)).reshape(N, 3)
    h = np.broadcast_to(np.asarray(half, dtype=float), (*shape, 3)).reshape(N, 3)
    ra = np.broadcast_to(np.asarray(ra, dtype=float), shape).reshape(N)
    # Both ends into the box frame at once: x = R^T (a - c).
    ends = np.stack([a0.reshape(N, 3), a1.reshape(N, 3)], axis=1) - c[:, None, :]
    local = ends @ R  # (N, 2, 3): rows a^T R = (R^T a)^T
    x0 = local[:, 0]
    D = local[:, 1] - x0
    t, meets = _segment_box_parameter(x0, D, h)
    xs = x0 + t[:, None] * D
    diff = np.clip(xs, -h, h) - xs
    dist = np.sqrt(_dot(diff, diff))
    with np.errstate(divide="ignore", invalid="ignore"):
        n = diff / dist[:, None]
    d = dist - ra
    if meets.any():
        idx = np.flatnonzero(meets)
        depth, n[idx], xs[idx] = _segment_box_penetration(x0[idx], D[idx], h[idx])
        d[idx] = -(depth + ra[idx])
    pa = xs + ra[:, None] * n
    pb = pa + d[:, None] * n
    # Back to the common frame, the three vectors in one product: v_world = R v.
    out = np.stack([pa, pb, n], axis=1) @ np.swapaxes(R, 1, 2)  # (N, 3, 3)
    out[:, :2] += c[:, None, :]
    return Separation(d.reshape(shape), out[:, 0].reshape(*shape, 3),
                      out[:, 1].reshape(*shape, 3), out[:, 2].reshape(*shape, 3))


def _segment_box_parameter(x0: FloatArray, D: FloatArray, h: FloatArray
                           ) -> tuple[FloatArray, FloatArray]:
    """Closest parameter of the segments x0 + t D (N, 3) to the boxes [-h, h], box frame.

    Returns (t (N,), meets (N,) bool). ``meets``: the segment meets the box (Liang-Barsky:
    the intersection of the three slab intervals with [0, 1] is not empty), decided from the
    slabs, not from a rounded distance. ``t`` minimises the squared distance
    f(t) = sum_i max(|x_i(t)| - h_i, 0)^2, which is convex with the piecewise linear,
    non-decreasing half-derivative g(t) = sum_i D_i (x_i - clip(x_i, -h_i, h_i)); g is linear
    between the breakpoints where x_i(t) = +-h_i, so its root (or 0, 1 when g keeps its sign)
    is found exactly by interpolating between the first breakpoint with g >= 0 and the one
    before it.
    """
    N = len(x0)
    moving = D != 0.0
    # Slab crossings where the coordinate moves, 0 elsewhere (no division by zero).
    ta = np.divide(-h - x0, D, out=np.zeros_like(D), where=moving)
    tb = np.divide(h - x0, D, out=np.zeros_like(D), where=moving)
    # A coordinate that does not move is in its slab always (-inf, inf) or never (inf, -inf).
    still = np.where(np.abs(x0) <= h, np.inf, -np.inf)
    lo = np.where(moving, np.minimum(ta, tb), -still)
    hi = np.where(moving, np.maximum(ta, tb), still)
    meets = np.maximum(lo.max(axis=1), 0.0) <= np.minimum(hi.min(axis=1), 1.0)
    T = np.zeros((N, 8))
    T[:, 1] = 1.0
    # The breakpoints in [0, 1] (0 for a coordinate that does not move: a duplicate of t = 0).
    T[:, 2:] = np.minimum(np.maximum(np.concatenate([lo, hi], axis=1), 0.0), 1.0) \
        * np.concatenate([moving, moving], axis=1)
    T.sort(axis=1)
    X = x0[:, None, :] + T[..., None] * D[:, None, :]  # (N, 8, 3)
    hh = h[:, None, :]
    G = np.einsum("nki,ni->nk", X - np.minimum(np.maximum(X, -hh), hh), D)
    up = G >= 0.0
    j = np.argmax(up, axis=1)  # the first breakpoint where f stops decreasing
    rows = np.arange(N)
    jm = np.maximum(j - 1, 0)
    t0, t1, g0, g1 = T[rows, jm], T[rows, j], G[rows, jm], G[rows, j]
    dg = g1 - g0
    # Where dg = 0 (j = 0, or a flat piece) the interpolation is not used or t0 is a root.
    t = t0 - g0 * np.divide(t1 - t0, dg, out=np.zeros_like(dg), where=dg != 0.0)
    t = np.minimum(np.maximum(t, t0), t1)
    t = np.where(j == 0, 0.0, t)  # g(0) >= 0: the start is closest
    t = np.where(up[:, -1], t, 1.0)  # g < 0 up to the end: the end is closest
    return t, meets


def _segment_box_penetration(x0: FloatArray, D: FloatArray, h: FloatArray
                             ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Segments x0 + t D (N, 3) that meet the box [-h, h], in the box frame.

    Returns (depth (N,), n (N, 3), s (N, 3)): the smallest overlap over the separating axes
    (e_i and e_i x D, both signs), that axis oriented from the segment into the box, and the
    segment's deepest point along it (p_b = s - depth n lies on the box surface).
    """
    N = len(x0)
    x1 = x0 + D
    eye = np.broadcast_to(np.eye(3), (N, 3, 3))
    edge_axes = cross(eye, D[:, None, :])  # (N, 3, 3): e_i x D
    norm = np.linalg.norm(edge_axes, axis=-1)
    valid = norm > _AXIS * np.linalg.norm(D, axis=-1, keepdims=True)
    edge_axes = _unit_or(edge_axes, np.where(valid, norm, 0.0), np.zeros(3))
    U = np.concatenate([eye, edge_axes], axis=1)  # (N, 6, 3)
    ok = np.concatenate([np.ones((N, 3), dtype=bool), valid], axis=1)
    p0, p1 = np.einsum("nai,ni->na", U, x0), np.einsum("nai,ni->na", U, x1)
    rho = np.einsum("nai,ni->na", np.abs(U), h)
    # n = +u: the segment leaves through the box's -u side (push it by -overlap u); n = -u too.
    over = np.concatenate([np.maximum(p0, p1) + rho, rho - np.minimum(p0, p1)], axis=1)
    over = np.where(np.concatenate([ok, ok], axis=1), over, np.inf)
    k = np.argmin(over, axis=1)
    rows = np.arange(N)
    depth = over[rows, k]
    axis = k % 6
    n = U[rows, axis] * np.where(k < 6, 1.0, -1.0)[:, None]
    # The segment's deepest point along n: an end point unless the segment is perpendicular.
    along = np.einsum("ni,ni->n", n, D)
    tol = _AXIS * np.linalg.norm(D, axis=-1)
    t = np.where(along > tol, 1.0, 0.0)
    flat = np.abs(along) <= tol
    face = flat & (axis < 3)
    if face.any():
        # Parallel to the face: the part of the segment over the face (its middle).
        i = np.flatnonzero(face)
        lo, hi = np.zeros(len(i)), np.ones(len(i))
        for j in range(3):  # three coordinates, vectorised over the rows
            tangential = axis[i] != j
            dj, xj, hj = D[i, j], x0[i, j], h[i, j]
            with np.errstate(divide="ignore", invalid="ignore"):
                ta, tb = (-hj - xj) / dj, (hj - xj) / dj
            moving = np.abs(dj) > 0.0
            lo = np.where(tangential & moving, np.maximum(lo, np.minimum(ta, tb)), lo)
            hi = np.where(tangential & moving, np.minimum(hi, np.maximum(ta, tb)), hi)
        t[i] = np.clip(0.5 * (lo + hi), 0.0, 1.0)
    edge = flat & (axis >= 3)
    if edge.any():
        # n = e_i x D / |.|: the deepest feature of the box along -n is an edge along e_i.
        i = np.flatnonzero(edge)
        e_axis = axis[i] - 3
        corner = -np.where(n[i] >= 0.0, 1.0, -1.0) * h[i]
        corner[np.arange(len(i)), e_axis] = -h[i, e_axis]
        direction = np.zeros((len(i), 3))
        direction[np.arange(len(i)), e_axis] = 2.0 * h[i, e_axis]
        t[i], _ = segment_closest_parameters(x0[i], D[i], corner, direction)
    return depth, n, x0 + t[:, None] * D


class BatchedKinematics:
    """Joint placements and joint twists of a robot at K configurations at once (numpy).

    Pinocchio answers one configuration per call, and reading its placements into numpy costs
    ~1-2 us each (14 joints x 21 knots ~ 0.5 ms); here the chain is composed joint by joint over
    all knots. Supports revolute (any axis), prismatic (any axis) and mimic joints (value =
    scaling * q_k + offset), i.e. what Robot accepts. Checked against Pinocchio in the tests.

    Attributes:
        robot: the robot.
    """

    def __init__(self, robot: Robot) -> None:
        model = robot.model
        self.robot = robot
        self.njoints = int(model.njoints)
        data = model.createData()
        q0 = np.array(robot.home, dtype=float)
        pin.computeJointJacobians(model, data, q0)
        J = np.array(data.J)
        self._parent = np.array([int(p) for p in model.parents], dtype=int)
        self._M_R = np.array([model.jointPlacements[j].rotation for j in range(self.njoints)])
        self._M_p = np.array([model.jointPlacements[j].translation for j in range(self.njoints)])
        self._axis = np.zeros((self.njoints, 3))
        self._revolute = np.zeros(self.njoints, dtype=bool)
        self._dof = np.zeros(self.njoints, dtype=int)
        self._scale = np.zeros(self.njoints)
        self._offset = np.zeros(self.njoints)
        self._ext = np.full(self.njoints, -1, dtype=int)
        self.n_ext = int(model.nvExtended)
        for j in range(1, self.njoints):
            joint = model.joints[j]
            driver = joint_driver(model, j)
            if driver is not None:
                k, scale, offset = driver
            else:
                raise InputError(f"{robot.name}: joint {model.names[j]!r} "
                                 f"({joint.shortname()}) is not supported by the batched "
                                 f"kinematics (revolute, prismatic or mimic joints only)")
            if joint.nvExtended != 1:
                raise InputError(f"{robot.name}: joint {model.names[j]!r} has "
                                 f"{joint.nvExtended} velocity columns; one is supported")
            # The joint's motion axis in its own frame, read from Pinocchio's world twist.
            twist = data.oMi[j].actInv(pin.Motion(J[:, int(joint.idx_vExtended)]))
            ang, lin = np.array(twist.angular) / scale, np.array(twist.linear) / scale
            revolute = np.linalg.norm(ang) > 0.5
            self._axis[j] = ang if revolute else lin
            self._revolute[j] = revolute
            self._dof[j], self._scale[j], self._offset[j] = k, scale, offset
            self._ext[j] = int(joint.idx_vExtended)
        # Pinocchio numbers joints so that a parent comes before its children.
        self._order = [(j, int(self._parent[j])) for j in range(1, self.njoints)]
        a = self._axis
        skew = np.zeros((self.njoints, 3, 3))
        skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -a[:, 2], a[:, 1], -a[:, 0]
        skew -= np.transpose(skew, (0, 2, 1))
        self._skew, self._skew2 = skew, skew @ skew
        self._M = np.tile(np.eye(4), (self.njoints, 1, 1))
        self._M[:, :3, :3], self._M[:, :3, 3] = self._M_R, self._M_p
        self._joints = np.arange(1, self.njoints)
        self._rev_idx = self._joints[self._revolute[1:]]
        self._pri_idx = self._joints[~self._revolute[1:]]
        self._rev_mask = self._revolute[1:][None, :, None]
        self._scaled_axis = self._axis * self._scale[:, None]
        # Basis of the parent-relative pose per joint (J, 4 coefficients, 16 entries):
        # [M, M S, M S^2, M P] with S = [a]x (revolute) and P the translation a (prismatic).
        basis = np.zeros((self.njoints, 4, 4, 4))
        basis[:, 0] = self._M
        rev = self._revolute
        basis[rev, 1, :3, :3] = self._M_R[rev] @ skew[rev]
        basis[rev, 2, :3, :3] = self._M_R[rev] @ self._skew2[rev]
        pri = ~rev
        pri[0] = False
        basis[pri, 3, :3, 3] = np.einsum("jab,jb->ja", self._M_R[pri], a[pri])
        self._basis = basis.reshape(self.njoints, 4, 16)

    def compiled_arrays(self, frame_joint: IntArray, frame_placement: FloatArray,
                        frame_columns: IntArray) -> tuple[npt.NDArray[Any], ...]:
        """The arguments of robot/_jit.py's ``knot_kinematics`` after Q (and before its
        outputs) for these task frames, contiguous and of its dtypes (float64, int64,
        bool), built once."""
        key = (frame_joint.tobytes(), frame_columns.tobytes())
        cached: tuple[tuple[bytes, bytes], tuple[npt.NDArray[Any], ...]] | None = getattr(
            self, "_compiled", None)
        if cached is None or cached[0] != key:
            c, i64 = np.ascontiguousarray, np.int64
            cached = self._compiled = (key, (
                c(self._dof, dtype=i64), c(self._scale), c(self._offset), c(self._basis),
                c(self._parent, dtype=i64), c(self._revolute), c(self._scaled_axis),
                c(np.maximum(self._ext, 0), dtype=i64), c(frame_joint, dtype=i64),
                c(frame_placement, dtype=float), c(frame_columns, dtype=i64)))
        return cached[1]

    def placements(self, Q: FloatArray) -> FloatArray:
        """World poses of every joint (joint 0 = the universe) at K configurations.

        Args:
            Q: configurations (K, nq), radians / metres (not checked against the limits).

        Returns:
            T (K, njoints, 4, 4): T_world_joint, metres. One (K, 4, 4) product per joint
            (numpy's per-call cost, not the arithmetic, is what a 21-knot batch pays for).
        """
        Q = np.asarray(Q, dtype=float)
        K = len(Q)
        theta = Q[:, self._dof] * self._scale + self._offset  # (K, njoints); column 0 unused
        # T_parent_joint = M_j * motion(theta) = M_j + sin(theta) M_j [a]x + (1 - cos(theta))
        # M_j [a]x^2 (Rodrigues) for a revolute joint, M_j + theta M_j [0 a; 0 0] for a
        # prismatic one: one product of per-joint coefficients with a per-joint basis, for all
        # joints and knots. Joint-major layout (J, K, 4, 4): each joint reads whole blocks.
        coef = np.empty((self.njoints, K, 4))
        coef[..., 0] = 1.0
        th = theta.T
        coef[..., 1] = np.sin(th)
        coef[..., 2] = 1.0 - np.cos(th)
        coef[..., 3] = th
        rel = (coef @ self._basis).reshape(self.njoints, K, 4, 4)
        T = np.empty((self.njoints, K, 4, 4))
        T[0] = np.eye(4)
        for j, parent in self._order:  # joint by joint on views: no gathers, no copies
            np.matmul(T[parent], rel[j], out=T[j])
        return np.swapaxes(T, 0, 1)

    def twists(self, T: FloatArray) -> FloatArray:
        """WORLD twist columns (K, 6, nvExtended + 1), KinematicState.dof_columns' layout.

        Column of joint j (scaled by its mimic multiplier): revolute [p_j x w; w] with
        w = R_j a_j, prismatic [R_j a_j; 0]; the last column is zero.
        """
        K = len(T)
        joints = self._joints
        axis = (T[:, joints, :3, :3] @ self._scaled_axis[joints, :, None])[..., 0]  # (K, J, 3)
        lin = np.where(self._rev_mask, cross(T[..., :3, 3][:, joints], axis), axis)
        cols = np.zeros((K, 6, self.n_ext + 1))
        cols[:, :3, self._ext[joints]] = np.swapaxes(lin, 1, 2)
        cols[:, 3:, self._ext[joints]] = np.swapaxes(axis * self._rev_mask, 1, 2)
        return cols


_ROLL1, _ROLL2 = np.array([1, 2, 0]), np.array([2, 0, 1])


def cross(u: FloatArray, v: FloatArray, axis: int = -1) -> FloatArray:
    """u x v along ``axis`` (broadcasting): (u1 v2 - u2 v1, u2 v0 - u0 v2, u0 v1 - u1 v0) from
    the components rolled by one and two places, four takes and three products in all;
    numpy.cross costs several times more on small batches (its axis moves and copies)."""
    u, v = np.asarray(u, dtype=float), np.asarray(v, dtype=float)
    return (u.take(_ROLL1, axis) * v.take(_ROLL2, axis)
            - u.take(_ROLL2, axis) * v.take(_ROLL1, axis))


__all__ = ["BatchedKinematics", "Separation", "capsule_box", "capsule_capsule",
           "capsule_sphere", "cross", "segment_closest_parameters"]
