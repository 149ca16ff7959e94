"""What ``ProximityModel.compute_knots`` precomputes once per model (robot/proximity.py).

Each pair member's primitive for the batched kernels of robot/batched.py (capsule, sphere or
box, in its joint frame for robot bodies, in the world for objects), the bounding volumes of the
broad phase, and the pairs grouped by kind; every other pair goes through coal.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import coal
import numpy as np

from uagrasp.robot import batched
from uagrasp.robot.world import Box, Capsule, Sphere
from uagrasp.types import FloatArray, IntArray

if TYPE_CHECKING:
    from uagrasp.robot.proximity import ProximityModel

# Pair kinds of the batched path (robot/batched.py), the coal path, and the convex pairs that
# the compiled path computes by GJK (robot/_gjk.py) and the numpy path through coal.
_CAPSULES, _CAPSULE_BOX, _BOX_CAPSULE, _COAL, _CONVEX = 0, 1, 2, 3, 4


class _BatchPlan:
    """What compute_knots needs, built once per ProximityModel: each member's primitive (in its
    joint frame for robot bodies, in the world for objects), bounding volumes, the pair groups.

    Members m = 0..B-1 are the robot bodies (geometry order), B..B+O-1 the world objects, so a
    pair (a, b) of ProximityModel.pairs indexes members directly.
    """

    def __init__(self, model: ProximityModel) -> None:
        robot = model.robot
        self.kinematics = batched.BatchedKinematics(robot)
        B, O = len(robot.bodies), len(model.objects)
        M = B + O
        self.n_bodies = B
        self.joint = np.array([b.joint_id for b in robot.bodies], dtype=int)
        kind = np.full(M, _COAL)  # per member: 0 capsule/sphere, 1 box, 3 other
        self.radius = np.zeros(M)
        self.half = np.zeros((M, 3))
        ends = np.zeros((M, 2, 3))  # joint frame (bodies) or world (objects)
        box_T = np.tile(np.eye(4), (M, 1, 1))
        center = np.zeros((M, 3))  # bounding sphere centre (bodies, joint frame)
        bound = np.zeros(M)  # bounding sphere radius (bodies)
        for m, body in enumerate(robot.bodies):
            geom, T = body.geometry, body.placement
            if body.segment is not None:
                kind[m], ends[m], self.radius[m] = 0, body.segment, body.radius
                center[m] = body.segment.mean(axis=0)
                bound[m] = 0.5 * np.linalg.norm(body.segment[1] - body.segment[0]) + body.radius
            elif isinstance(geom, coal.Sphere):
                kind[m], ends[m], self.radius[m] = 0, T[:3, 3], float(geom.radius)
                center[m], bound[m] = T[:3, 3], float(geom.radius)
            elif isinstance(geom, coal.Box):
                kind[m], box_T[m], self.half[m] = 1, T, np.asarray(geom.halfSide, dtype=float)
                center[m], bound[m] = T[:3, 3], float(np.linalg.norm(self.half[m]))
            else:
                center[m], bound[m] = _bounding_sphere(geom, T)
        self._add_objects(model, kind, ends, box_T)
        self.kind = kind
        self._ends, self._box_T = ends, box_T
        self._center, self.bound = center, bound
        pairs = model.pairs
        ka, kb = kind[pairs[:, 0]], kind[pairs[:, 1]]
        mesh = np.zeros(len(pairs), dtype=bool)
        mesh[model._exact] = True
        pair_kind = np.full(len(pairs), _COAL)
        pair_kind[(ka == 0) & (kb == 0)] = _CAPSULES
        pair_kind[(ka == 0) & (kb == 1)] = _CAPSULE_BOX
        pair_kind[(ka == 1) & (kb == 0)] = _BOX_CAPSULE
        core = self._cores(model)
        pair_kind[(pair_kind == _COAL) & (core[pairs[:, 0]] >= 0) & (core[pairs[:, 1]] >= 0)] \
            = _CONVEX
        pair_kind[mesh] = _COAL
        self.pair_kind = pair_kind
        # Two kernel calls at most: numpy's per-call cost, not the rows, is what they cost.
        self.groups = [(g, rows) for g, rows in (
            (_CAPSULES, np.flatnonzero(pair_kind == _CAPSULES)),
            (_CAPSULE_BOX, np.flatnonzero((pair_kind == _CAPSULE_BOX)
                                          | (pair_kind == _BOX_CAPSULE)))) if len(rows)]
        # The numpy path's coal pairs; the compiled path's are only the _COAL ones, its convex
        # pairs go through robot/_gjk.py (coal only where their cores touch).
        self.coal = np.flatnonzero((pair_kind == _COAL) | (pair_kind == _CONVEX))
        self.coal_only = np.flatnonzero(pair_kind == _COAL)
        self.convex = np.flatnonzero(pair_kind == _CONVEX)
        self._pairs = pairs
        # Box members: a robot box body moves with its joint, a box object with joint 0 (its
        # pose is then its world placement).
        self._box_members = np.flatnonzero(kind == 1)
        self._box_joint = np.array([self.joint[m] if m < B else 0 for m in self._box_members],
                                   dtype=int)
        self.box_slot = np.full(M, -1, dtype=int)
        self.box_slot[self._box_members] = np.arange(len(self._box_members))
        self._self = np.flatnonzero(pairs[:, 1] < B)
        self._object = np.flatnonzero(pairs[:, 1] >= B)
        self._self_a, self._self_b = pairs[self._self, 0], pairs[self._self, 1]
        self._self_r = self.bound[self._self_a] + self.bound[self._self_b]
        self._object_a, self._object_o = pairs[self._object, 0], pairs[self._object, 1] - B
        # Homogeneous local points per body (columns): segment ends, bounding-sphere centre
        # (joint frame).
        self._points = np.ones((B, 4, 3))
        self._points[:, :3, 0], self._points[:, :3, 1] = ends[:B, 0], ends[:B, 1]
        self._points[:, :3, 2] = center[:B]
        self._compiled: tuple[FloatArray, ...] | None = None
        self._compiled_convex: tuple[FloatArray, ...] | None = None

    def _add_objects(self, model: ProximityModel, kind: FloatArray, ends: FloatArray,
                     box_T: FloatArray) -> None:
        """The world objects' members B..B+O-1 (kind, shape arrays) and oriented boxes."""
        B, O = self.n_bodies, len(model.objects)
        self.obb_R = np.zeros((O, 3, 3))
        self.obb_c = np.zeros((O, 3))
        self.obb_h = np.zeros((O, 3))
        for o, wo in enumerate(model.objects):
            m, T, shape = B + o, wo.pose, wo.shape
            self.obb_R[o], self.obb_c[o] = T[:3, :3], T[:3, 3]
            self.obb_h[o] = np.asarray(shape.half_extents, dtype=float)
            if isinstance(shape, Box):
                kind[m], box_T[m], self.half[m] = 1, T, np.asarray(shape.size) / 2
            elif isinstance(shape, Sphere):
                kind[m], ends[m], self.radius[m] = 0, T[:3, 3], shape.radius
            elif isinstance(shape, Capsule):
                axis = T[:3, 2] * shape.length / 2
                kind[m], self.radius[m] = 0, shape.radius
                ends[m] = [T[:3, 3] - axis, T[:3, 3] + axis]

    def compiled_arrays(self, model: ProximityModel) -> tuple[FloatArray, ...]:
        """The arguments of robot/_jit.py's ``knot_rows`` after T (and before ``within``),
        contiguous and of the kernel's dtypes, built once."""
        if self._compiled is None:
            B = self.n_bodies
            member_joint = np.concatenate([self.joint, np.zeros(len(self.obb_c), dtype=int)])
            c = np.ascontiguousarray
            self._compiled = (
                c(self.joint, dtype=np.int64), c(self._points), c(self.bound[:B]),
                c(model.pairs, dtype=np.int64), c(self.pair_kind, dtype=np.int64),
                c(self.radius), c(self.half), c(self._ends), c(self._box_T),
                c(member_joint, dtype=np.int64), c(self.obb_R), c(self.obb_c), c(self.obb_h))
        return self._compiled

    def _cores(self, model: ProximityModel) -> IntArray:
        """Each member's convex core for robot/_gjk.py (-1: none, e.g. a mesh): a segment
        (capsule, sphere; ends and radius as the batched kernels have them), a box (its pose
        and half extents), or a convex hull's vertices (coal ConvexBase, in its own frame, with
        its placement in the joint frame). Kept as the arrays of ``convex_arrays``."""
        from uagrasp.robot import _gjk

        B = self.n_bodies
        M = len(self.radius)
        core = np.full(M, -1, dtype=np.int64)
        local = np.tile(np.eye(4), (M, 1, 1))
        verts: list[FloatArray] = []
        triangles: list[IntArray] = []
        count = np.zeros(M, dtype=np.int64)
        for m in range(M):
            if self.kind[m] == 0:
                core[m] = _gjk.SEGMENT
            elif self.kind[m] == 1:
                core[m], local[m] = _gjk.BOX, self._box_T[m]
            elif m < B and hasattr(model.robot.bodies[m].geometry, "points"):
                v = np.asarray(model.robot.bodies[m].geometry.points(), dtype=float)
                if len(v):
                    # The hull's own vertices and triangles (GJK's support climbs along their
                    # edges); points inside it are never a support. Degenerate: all, scanned.
                    tri = _gjk._triangulate(v)
                    if len(tri):
                        used, tri = np.unique(tri, return_inverse=True)
                        v, tri = v[used], tri.reshape(-1, 3)
                    core[m], local[m] = _gjk.HULL, model.robot.bodies[m].placement
                    triangles.append(tri + int(count.sum()))
                    verts.append(v)
                    count[m] = len(v)
        self._core, self._core_local = core, local
        self._verts = np.concatenate(verts) if verts else np.zeros((0, 3))
        self._vstart = np.concatenate([[0], np.cumsum(count)]).astype(np.int64)
        self._graph = _gjk.hull_graph(self._verts, triangles)
        return core

    def convex_arrays(self, model: ProximityModel) -> tuple[FloatArray, ...]:
        """The arguments of robot/_gjk.py's ``convex_rows`` after T (and before ``within``),
        contiguous and of the kernel's dtypes, built once."""
        if self._compiled_convex is None:
            c = np.ascontiguousarray
            member_joint = np.concatenate([self.joint, np.zeros(len(self.obb_c), dtype=int)])
            self._compiled_convex = (
                c(self.convex, dtype=np.int64), c(model.pairs, dtype=np.int64),
                c(self._core), c(member_joint, dtype=np.int64), c(self._core_local),
                c(self._ends), c(self.radius), c(self.half), c(self._verts), c(self._vstart),
                c(self._graph))
        return self._compiled_convex

    def body_points(self, T: FloatArray) -> FloatArray:
        """World points of every robot body (K, B, 3, 3) from the joint placements T
        (K, njoints, 4, 4): its capsule ends (0, 1) and bounding-sphere centre (2), in one
        product."""
        return np.swapaxes(T[:, self.joint] @ self._points, -1, -2)[..., :3]

    def ends(self, points: FloatArray) -> FloatArray:
        """Capsule axis ends (K, M, 2, 3) of every member: robot bodies, then objects (zeros
        for members that are no capsule; a sphere's ends are its centre)."""
        K = len(points)
        return np.concatenate([points[:, :, :2], np.broadcast_to(
            self._ends[self.n_bodies:], (K, *self._ends[self.n_bodies:].shape))], axis=1)

    def boxes(self, T: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Rotations (K, X, 3, 3) and centres (K, X, 3) of the X box members (robot box bodies,
        then box objects), world frame; member m's box is number ``box_slot[m]``."""
        Tb = T[:, self._box_joint] @ self._box_T[self._box_members]  # (K, X, 4, 4)
        return Tb[..., :3, :3], Tb[..., :3, 3]

    def bounds(self, c: FloatArray) -> FloatArray:
        """A lower bound (K, P) of every pair's signed distance: that of the bounding volumes,
        |c_a - c_b| - r_a - r_b for two robot bodies (bounding spheres), sd(c_a, OBB_b) - r_a
        for a body and a world object (its oriented bounding box). Containing sets are nearer,
        and overlap deeper, so the bound holds separated and penetrating. c: the bodies'
        bounding-sphere centres (K, B, 3), world frame."""
        lower = np.empty((len(c), len(self._pairs)))
        if len(self._self):
            a, b = self._self_a, self._self_b
            diff = c[:, a] - c[:, b]
            lower[:, self._self] = np.sqrt(np.einsum("kpi,kpi->kp", diff, diff)) - self._self_r
        if len(self._object):
            a, o = self._object_a, self._object_o
            # Every body centre in every object's frame (few objects: one product each).
            local = np.stack([(c - self.obb_c[k]) @ self.obb_R[k]
                              for k in range(len(self.obb_c))], axis=2)  # (K, B, O, 3)
            gap = np.abs(local[:, a, o]) - self.obb_h[o]
            excess = np.maximum(gap, 0.0)
            # Signed distance of the bounding sphere to the box: a centre inside the box is
            # max(gap) deep (negative), so the bound holds for penetrating pairs too.
            lower[:, self._object] = (np.sqrt(np.einsum("kpi,kpi->kp", excess, excess))
                                      + np.minimum(gap.max(axis=-1), 0.0) - self.bound[a])
        return lower


def _bounding_sphere(geometry: Any, placement: FloatArray) -> tuple[FloatArray, float]:
    """(centre (3,) in the joint frame, radius) of a sphere containing a coal geometry placed by
    ``placement`` (4 x 4): around its vertices for a convex hull, else its local AABB."""
    if hasattr(geometry, "points"):
        v = np.asarray(geometry.points(), dtype=float)
        c = 0.5 * (v.min(axis=0) + v.max(axis=0))
        r = float(np.max(np.linalg.norm(v - c, axis=1)))
    else:
        geometry.computeLocalAABB()
        lo = np.asarray(geometry.aabb_local.min_, dtype=float)
        hi = np.asarray(geometry.aabb_local.max_, dtype=float)
        c, r = 0.5 * (lo + hi), float(0.5 * np.linalg.norm(hi - lo))
    return placement[:3, :3] @ c + placement[:3, 3], r
