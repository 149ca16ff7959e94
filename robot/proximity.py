"""Collision proximities: signed distance, witness points, normal and dd/dq, over pairs.

Conventions (coal's): for a pair (robot body a, other b) the normal n points from a to b and
p_b = p_a + d n, separated (d > 0) and penetrating (d < 0). Then dd/dq = n^T (J_pb - J_pa),
with J_pb = 0 for a static obstacle. The normal comes from coal, never from (p_b - p_a) / d,
which is undefined at contact.

``compute`` answers one configuration through coal; ``compute_knots`` answers K at once, the
capsule/sphere/box pairs in closed form (robot/batched.py, the same conventions, equal to
coal's to 1e-9) and the others through coal, behind a bounding-volume broad phase
(docs/robot.md, "Batched distances").
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from uagrasp.checks import as_finite_array
from uagrasp.errors import InputError
from uagrasp.robot import batched
from uagrasp.robot.kinematics import KinematicState
from uagrasp.robot.model import Robot
from uagrasp.robot.world import Box, Capsule, Sphere, WorldObject
from uagrasp.types import FloatArray

_GJK_TOLERANCE = 1e-9  # coal GJK/EPA convergence tolerance (relative); see ProximityModel

BROAD_PHASE_MARGIN = 0.02
"""Metres, the default of ``ProximityModel(broad_phase_margin=)``. A pair of a robot body and a
mesh object whose distance to the object's convex hull (MeshShape.broad_phase_geometry) is at
least the margin reports the hull's distance, a lower bound, instead of the exact (per-triangle
BVH, ~100x dearer) one; nearer pairs are exact. A contact decision at a gap g needs a margin
above g (World passes at least twice its contact_tolerance), and play()'s conservative
advancement stays safe on a lower bound. 2 cm made play() against a 3,950-face sphere 1.8x the
box's time (5 cm: 3.2x; benchmarks/bench_robot.py)."""


@dataclass(frozen=True)
class Proximities:
    """Proximities of P pairs at one configuration (world frame, metres).

    Attributes:
        names: "<body>|<other>" per pair, (P,).
        body: robot body index of the first member, (P,).
        other_body: robot body index of the second member, or -1 for a world object, (P,).
        distance: signed distance, (P,), negative when penetrating.
        point_robot: witness point on the first member, (P, 3) (NaN for pairs beyond
            ``compute(..., within=)``).
        point_other: witness point on the second member, (P, 3) (likewise).
        normal: unit normal from the first member to the second, (P, 3) (likewise).
        gradient: dd/dq, (P, nv); None when not requested.
    """

    names: tuple[str, ...]
    body: FloatArray
    other_body: FloatArray
    distance: FloatArray
    point_robot: FloatArray
    point_other: FloatArray
    normal: FloatArray
    gradient: FloatArray | None


@dataclass(frozen=True)
class KnotProximities:
    """Proximities of P pairs at K configurations (world frame, metres): ``compute_knots``.

    Attributes:
        names, body, other_body: as in Proximities, (P,).
        distance: signed distance (K, P), negative when penetrating. Exact for every pair whose
            broad-phase bound is below ``within``; a pair whose bounding volumes are at least
            ``within`` apart holds that bound instead (a lower bound, >= within), and so does a
            mesh pair beyond ``broad_phase_margin`` of its hull (as in ``compute``).
        near: (K, P) bool, distance < within (all True when within is None): the pairs that
            have witnesses, normals and gradient rows.
        point_robot, point_other, normal: (K, P, 3), NaN where not near.
        gradient: dd/dq (K, P, nv), zero where not near; None when not requested.
    """

    names: tuple[str, ...]
    body: FloatArray
    other_body: FloatArray
    distance: FloatArray
    near: FloatArray
    point_robot: FloatArray
    point_other: FloatArray
    normal: FloatArray
    gradient: FloatArray | None

    def knot(self, k: int) -> Proximities:
        """The proximities of knot k, as ``compute`` returns them."""
        return Proximities(self.names, self.body, self.other_body, self.distance[k],
                           self.point_robot[k], self.point_other[k], self.normal[k],
                           None if self.gradient is None else self.gradient[k])


# Pair kinds of the batched path (robot/batched.py) and the coal path.
_CAPSULES, _CAPSULE_BOX, _BOX_CAPSULE, _COAL = 0, 1, 2, 3


class ProximityModel:
    """A fixed set of pairs (robot body vs world object, or robot body vs robot body).

    Args:
        robot: the robot.
        objects: world objects (static obstacles); each moving robot body is paired with each.
        self_pairs: robot body index pairs to include as well (self-collision).
        bodies: restrict the robot side to these body indices (default: every moving body).
        broad_phase_margin: metres; see BROAD_PHASE_MARGIN (pairs with a mesh object farther
            from its convex hull than this report the hull's distance, a lower bound).
    """

    def __init__(self, robot: Robot, objects: Sequence[WorldObject] = (),
                 self_pairs: Sequence[tuple[int, int]] = (), bodies: Sequence[int] | None = None,
                 broad_phase_margin: float = BROAD_PHASE_MARGIN):
        self.robot = robot
        self.broad_phase_margin = float(broad_phase_margin)
        self.objects = list(objects)
        if bodies is None:
            bodies = [k for k, b in enumerate(robot.bodies) if b.joint_id != 0]
        self.geometry = pin.GeometryModel()
        for obj in robot.geometry.geometryObjects:
            self.geometry.addGeometryObject(pin.GeometryObject(obj))
        nb = len(robot.bodies)
        for wo in self.objects:
            self.geometry.addGeometryObject(pin.GeometryObject(
                wo.name, 0, 0, pin.SE3(wo.pose), wo.shape.coal_geometry()))
        pairs: list[tuple[int, int]] = []
        for k in range(len(self.objects)):
            pairs += [(b, nb + k) for b in bodies]
        pairs += [tuple(p) for p in self_pairs]  # type: ignore[misc]
        for a, b in pairs:
            self.geometry.addCollisionPair(pin.CollisionPair(a, b))
        # Broad phase: each pair with a mesh object gets a shadow pair with the object's convex
        # hull, after the real pairs; the exact pair is computed only when the hull is near.
        exact, shadow = [], []
        for k, wo in enumerate(self.objects):
            hull = getattr(wo.shape, "broad_phase_geometry", lambda: None)()
            if hull is None:
                continue
            gid = self.geometry.addGeometryObject(pin.GeometryObject(
                f"{wo.name}#hull", 0, 0, pin.SE3(wo.pose), hull))
            for i, (a, b) in enumerate(pairs):
                if b == nb + k:
                    exact.append(i)
                    shadow.append(len(self.geometry.collisionPairs))
                    self.geometry.addCollisionPair(pin.CollisionPair(a, gid))
        self._exact = np.array(exact, dtype=int)
        self._shadow = np.array(shadow, dtype=int)
        self.pairs = np.array(pairs, dtype=int).reshape(-1, 2)
        self.body = self.pairs[:, 0].copy()
        self.other_body = np.where(self.pairs[:, 1] < nb, self.pairs[:, 1], -1)
        self.other_object = np.where(self.pairs[:, 1] >= nb, self.pairs[:, 1] - nb, -1)
        names = [o.name for o in self.geometry.geometryObjects]
        self.names = tuple(f"{names[a]}|{names[b]}" for a, b in pairs)
        self.data = self.geometry.createData()
        # coal's default GJK/EPA tolerance (1e-6) with its warm start makes GJK pairs (box or
        # cylinder vs capsule) return distances that depend on the previous query (~3e-7 m
        # apart at the same q) and witness points that jump by up to 0.2 mm: finite differences
        # of d then disagree with n^T (J_pb - J_pa). A tight tolerance removes that at no
        # measurable cost; analytic pairs (capsule-capsule, sphere) ignore it.
        # Pinocchio also warm-starts GJK from the pair's previous result (the deprecated
        # enable_cached_gjk_guess, on by default): a cylinder or convex-hull distance then
        # depends on the previous query at the 1e-9 level and its witness by up to 1e-5 m, so
        # compute() and compute_knots(), which visit the pairs in another order, disagreed in
        # dd/dq by 1e-5. Without it every query is history-free (and no slower, measured).
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            for request in self.data.distanceRequests:
                request.gjk_tolerance = _GJK_TOLERANCE
                request.epa_tolerance = _GJK_TOLERANCE
                request.enable_cached_gjk_guess = False
        if len(self._exact):  # computeDistances skips inactive pairs: the exact ones wait
            for i in self._exact:
                self.data.activeCollisionPairs[int(i)] = False
        # _source[k]: the result that pair k's values come from (its shadow when far).
        self._source = np.arange(len(pairs))
        self._pdata = robot.model.createData()
        self._model = robot.model
        self._plan: _BatchPlan | None = None  # built at the first compute_knots

    @property
    def size(self) -> int:
        return len(self.pairs)

    @functools.cached_property
    def gap_rates(self) -> FloatArray:
        """W (P, nv): along a joint step dq the gap of pair p changes by at most W[p] @ |dq|
        metres (``Robot.pair_reach`` for two robot bodies, the body's ``Robot.body_rates`` for
        a body and a static object)."""
        W = np.zeros((self.size, self.robot.nv))
        static = self.other_body < 0
        if static.any():
            W[static] = self.robot.body_rates(self.body[static])
        if (~static).any():
            W[~static] = self.robot.pair_reach(self.pairs[~static])
        return W

    def _run(self, q: FloatArray) -> FloatArray:
        """Distances (P,) at q; pairs with a mesh object beyond broad_phase_margin of its hull
        get the hull's distance (a lower bound), the others the exact one."""
        pin.forwardKinematics(self._model, self._pdata, q)
        pin.updateGeometryPlacements(self._model, self._pdata, self.geometry, self.data)
        pin.computeDistances(self.geometry, self.data)
        results = self.data.distanceResults
        P = len(self.pairs)
        d = np.array([results[k].min_distance for k in range(P)], dtype=float).reshape(P)
        if len(self._exact):
            source = np.arange(P)
            for i, j in zip(self._exact, self._shadow):
                hull = results[int(j)].min_distance
                if hull < self.broad_phase_margin:
                    d[i] = pin.computeDistance(self.geometry, self.data, int(i)).min_distance
                else:
                    d[i], source[i] = hull, j
            self._source = source
        return d

    def distances(self, q: FloatArray) -> FloatArray:
        """Signed distances (P,) only: the cheap call used while stepping a motion (beyond
        broad_phase_margin from a mesh object's hull, a lower bound)."""
        return self._run(q)

    def compute(self, state: KinematicState, gradients: bool = True,
                within: float | None = None) -> Proximities:
        """All pairs' proximities at state.q, with dd/dq (P, nv) unless gradients=False.

        ``within`` (metres): witness points, normals and dd/dq only for the pairs closer than
        this; the others get NaN points and normals and zero gradient rows. A hinge on distance
        needs nothing more where it is inactive, and reading coal's results into Python is
        most of the cost (~2 us per pair and quantity).
        """
        return self._collect(state.q, state if gradients else None, within)

    def witnesses(self, q: FloatArray) -> Proximities:
        """Proximities at q without gradients (no kinematic state needed)."""
        return self._collect(q, None)

    def _collect(self, q: FloatArray, state: KinematicState | None,
                 within: float | None = None) -> Proximities:
        d = self._run(q)
        results = self.data.distanceResults
        P = len(d)
        near = np.ones(P, dtype=bool) if within is None else d < within
        p1 = np.full((P, 3), np.nan)
        p2 = np.full((P, 3), np.nan)
        n = np.full((P, 3), np.nan)
        for k in np.flatnonzero(near):
            r = results[int(self._source[k])]
            p1[k] = r.getNearestPoint1()
            p2[k] = r.getNearestPoint2()
            n[k] = r.normal
        grad = None
        if state is not None:
            grad = np.zeros((P, self.robot.nv))
            if near.any():
                J1 = state.point_jacobians(self.robot, self.body[near], p1[near])
                grad[near] = -np.einsum("pi,pij->pj", n[near], J1)
                moving = near & (self.other_body >= 0)
                if moving.any():
                    J2 = state.point_jacobians(self.robot, self.other_body[moving], p2[moving])
                    grad[moving] += np.einsum("pi,pij->pj", n[moving], J2)
        return Proximities(self.names, self.body, self.other_body, d, p1, p2, n, grad)

    def compute_knots(self, knots: Any, within: float | None = None,
                      gradients: bool = True) -> KnotProximities:
        """All pairs' proximities at K configurations at once (the planner's call).

        Capsule-capsule, capsule-sphere and capsule-box pairs (a robot box body included) are
        evaluated by robot/batched.py over all (knot, pair) rows, with the joint placements of
        every knot from one batched forward kinematics; every other pair (box-box, cylinders,
        convex hulls, meshes with their hull broad phase) goes through coal, knot by knot. The
        values equal ``compute`` at each knot (distances to ~1e-12, coal's GJK/EPA tolerance
        1e-9 where coal is used).

        Broad phase (``within`` given): a pair whose bounding volumes (a sphere per robot body,
        the oriented bounding box of a world object) are at least ``within`` apart at a knot
        is not evaluated; it reports that lower bound. Pairs nearer than ``within`` get
        witnesses, normals and gradient rows (``near``).

        Args:
            knots: configurations (K, nq), radians, or a sequence of KinematicState, or any
                object with such a ``q`` attribute (taskspace's KnotStates).
            within: metres, the activation distance; None: every pair exact, with witnesses.
            gradients: whether to compute dd/dq (K, P, nv).

        Returns:
            KnotProximities.
        """
        Q = self._knot_configurations(knots)
        within = _check_within(within)
        plan = self._plan if self._plan is not None else self._build_plan()
        K, P = len(Q), self.size
        T = plan.kinematics.placements(Q)
        points = plan.body_points(T)  # (K, B, 3, 3)
        d = plan.bounds(points[:, :, 2])
        check = np.ones((K, P), dtype=bool) if within is None else d < within
        pa, pb, n = np.full((3, K, P, 3), np.nan)
        for kk, pp, sep in self._batched_pairs(plan, T, points, check, d):
            if within is not None:
                sel = sep.distance < within
                kk, pp = kk[sel], pp[sel]
                sep = batched.Separation(*(x[sel] for x in sep))
            pa[kk, pp], pb[kk, pp], n[kk, pp] = sep.point_a, sep.point_b, sep.normal
        self._coal_knots(Q, check, within, d, pa, pb, n)
        near = np.ones((K, P), dtype=bool) if within is None else d < within
        grad = self._gradients(plan, T, near, pa, pb, n) if gradients else None
        return KnotProximities(self.names, self.body, self.other_body, d, near, pa, pb, n, grad)

    def _batched_pairs(self, plan: Any, T: FloatArray, points: FloatArray, check: FloatArray,
                       d: FloatArray) -> list[tuple[FloatArray, FloatArray, batched.Separation]]:
        """The capsule-capsule and capsule-box pairs to ``check`` through robot/batched.py:
        their distances are written into ``d``; returns (knots, pairs, separation) per group."""
        ends = box = None
        found = []
        for kind, group in plan.groups:
            mask = check[:, group]
            if not mask.any():
                continue
            kk, jj = np.nonzero(mask)
            pp = group[jj]
            ma, mb = self.pairs[pp, 0], self.pairs[pp, 1]
            if ends is None:
                ends = plan.ends(points)
            if kind == _CAPSULES:
                ea, eb = ends[kk, ma], ends[kk, mb]
                sep = batched.capsule_capsule(ea[:, 0], ea[:, 1], plan.radius[ma], eb[:, 0],
                                              eb[:, 1], plan.radius[mb])
            else:  # capsule-box, either way round (a robot box body vs a capsule: flipped)
                if box is None:
                    box = plan.boxes(T)
                flip = plan.pair_kind[pp] == _BOX_CAPSULE
                cap, solid = np.where(flip, mb, ma), np.where(flip, ma, mb)
                e = ends[kk, cap]
                sep = batched.capsule_box(e[:, 0], e[:, 1], plan.radius[cap],
                                          box[0][kk, plan.box_slot[solid]],
                                          box[1][kk, plan.box_slot[solid]], plan.half[solid])
                if flip.any():  # seen from the capsule b: witnesses exchanged, n reversed
                    f = flip[:, None]
                    sep = batched.Separation(sep.distance, np.where(f, sep.point_b, sep.point_a),
                                             np.where(f, sep.point_a, sep.point_b),
                                             np.where(f, -sep.normal, sep.normal))
            d[kk, pp] = sep.distance
            found.append((kk, pp, sep))
        return found

    def _gradients(self, plan: Any, T: FloatArray, near: FloatArray, pa: FloatArray,
                   pb: FloatArray, n: FloatArray) -> FloatArray:
        """dd/dq (K, P, nv) of the ``near`` pairs, zero rows elsewhere."""
        K, P = near.shape
        grad = np.zeros((K, P, self.robot.nv))
        if near.any():
            kk, pp = np.nonzero(near)
            moving = self.other_body[pp] >= 0
            km, pm = kk[moving], pp[moving]
            # dd/dq = n^T J_pb - n^T J_pa: one batch of rows, (-n, p_a) then (n, p_b).
            g = self._normal_jacobian(
                plan.kinematics.twists(T), np.concatenate([kk, km]),
                np.concatenate([self.body[pp], self.other_body[pm]]),
                np.concatenate([pa[kk, pp], pb[km, pm]]),
                np.concatenate([-n[kk, pp], n[km, pm]]))
            grad[kk, pp] = g[:len(kk)]
            grad[km, pm] += g[len(kk):]
        return grad

    def _normal_jacobian(self, cols: FloatArray, knot: FloatArray, body: FloatArray,
                         point: FloatArray, normal: FloatArray) -> FloatArray:
        """n^T J_p (M, nv) for M world points p rigidly attached to robot bodies at knots.

        J_p = J_lin + [w] x p column by column (WORLD twists), so n^T J_p = [n; p x n]^T col.
        """
        wrench = np.concatenate([normal, batched.cross(point, normal)], axis=1)  # (M, 6)
        J = cols[knot[:, None], :, self.robot.body_columns[body]]  # (M, nv, 6)
        return np.einsum("mvi,mi->mv", J, wrench)

    def _knot_configurations(self, knots: Any) -> FloatArray:
        if hasattr(knots, "q") and not isinstance(knots, KinematicState):
            knots = knots.q
        elif (isinstance(knots, Sequence) and len(knots)
              and all(isinstance(s, KinematicState) for s in knots)):
            knots = [s.q for s in knots]
        Q = as_finite_array(knots, "compute_knots: knots", (None, self.robot.nq))
        if len(Q) == 0:
            raise InputError("compute_knots: knots holds no configuration (shape (0, nq))")
        return Q

    def _coal_knots(self, Q: FloatArray, check: FloatArray, within: float | None,
                    d: FloatArray, pa: FloatArray, pb: FloatArray, n: FloatArray) -> None:
        """The coal pairs (box-box, hulls, cylinders, meshes) that pass the broad phase, knot
        by knot, written into d, pa, pb, n in place; the same rules as ``_run``/``_collect``."""
        group = self._plan.coal if self._plan is not None else np.zeros(0, dtype=int)
        if not len(group):
            return
        shadow_of = dict(zip(self._exact.tolist(), self._shadow.tolist()))
        results = self.data.distanceResults
        rows: list[tuple[int, int]] = []
        values: list[float] = []
        witnessed: list[tuple[int, int]] = []
        witnesses: list = []
        for k in np.flatnonzero(check[:, group].any(axis=1)).tolist():
            pin.forwardKinematics(self._model, self._pdata, Q[k])
            pin.updateGeometryPlacements(self._model, self._pdata, self.geometry, self.data)
            for i in group[check[k, group]].tolist():
                res = None
                if i in shadow_of:  # a mesh: its hull first, the exact BVH only when near
                    j = shadow_of[i]
                    pin.computeDistance(self.geometry, self.data, j)
                    if results[j].min_distance >= self.broad_phase_margin:
                        res = results[j]
                if res is None:
                    res = pin.computeDistance(self.geometry, self.data, i)
                dist = res.min_distance
                rows.append((k, i))
                values.append(dist)
                if within is None or dist < within:
                    witnessed.append((k, i))
                    # Copied now: the vectors are views into coal's result, reused later.
                    witnesses.append(np.array((res.getNearestPoint1(), res.getNearestPoint2(),
                                               res.normal)))
        if rows:  # written in bulk: per-element numpy assignment costs more than the reads
            kk, ii = np.array(rows).T
            d[kk, ii] = values
        if witnessed:
            kk, ii = np.array(witnessed).T
            w = np.array(witnesses)  # (M, 3, 3)
            pa[kk, ii], pb[kk, ii], n[kk, ii] = w[:, 0], w[:, 1], w[:, 2]

    def _build_plan(self) -> _BatchPlan:
        self._plan = _BatchPlan(self)
        return self._plan

    def __repr__(self) -> str:
        return f"ProximityModel(pairs={self.size}, objects={[o.name for o in self.objects]})"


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
        pair_kind[mesh] = _COAL
        self.pair_kind = pair_kind
        # Two kernel calls at most: numpy's per-call cost, not the rows, is what they cost.
        self.groups = [(g, rows) for g, rows in (
            (_CAPSULES, np.flatnonzero(pair_kind == _CAPSULES)),
            (_CAPSULE_BOX, np.flatnonzero((pair_kind == _CAPSULE_BOX)
                                          | (pair_kind == _BOX_CAPSULE)))) if len(rows)]
        self.coal = np.flatnonzero(pair_kind == _COAL)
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


def _check_within(within: Any) -> float | None:
    """``within`` as a finite float (metres), or None; InputError naming it otherwise."""
    if within is None:
        return None
    raw = within
    try:
        within = float(within)
    except (TypeError, ValueError):
        within = float("nan")
    if not np.isfinite(within):
        raise InputError(f"compute_knots: within must be a finite distance in metres, got {raw!r}")
    return within
