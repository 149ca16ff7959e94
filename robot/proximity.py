"""Collision proximities: signed distance, witness points, normal and dd/dq, over pairs.

Conventions (coal's): for a pair (robot body a, other b) the normal n points from a to b and
p_b = p_a + d n, separated (d > 0) and penetrating (d < 0). Then dd/dq = n^T (J_pb - J_pa),
with J_pb = 0 for a static obstacle. The normal comes from coal, never from (p_b - p_a) / d,
which is undefined at contact.

``compute`` answers one configuration through coal (one call for every pair; then two reads
per pair, p_b = p_a + d n, and dd/dq from one product of the pairs' wrenches [n; p x n] with
the state's twist columns); ``compute_knots`` answers K at once, the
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

import numpy as np
import pinocchio as pin

from uagrasp import kernels
from uagrasp.checks import as_finite_array
from uagrasp.errors import InputError
from uagrasp.robot import batched
from uagrasp.robot.kinematics import KinematicState
from uagrasp.robot.knot_plan import _BOX_CAPSULE, _CAPSULES, _BatchPlan
from uagrasp.robot.model import Robot
from uagrasp.robot.world import WorldObject
from uagrasp.types import BoolArray, FloatArray, IntArray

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
    near: BoolArray
    point_robot: FloatArray
    point_other: FloatArray
    normal: FloatArray
    gradient: FloatArray | None

    def knot(self, k: int) -> Proximities:
        """The proximities of knot k, as ``compute`` returns them."""
        return Proximities(self.names, self.body, self.other_body, self.distance[k],
                           self.point_robot[k], self.point_other[k], self.normal[k],
                           None if self.gradient is None else self.gradient[k])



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
        # The results, once: the list holds references into the data's vector (which coal
        # updates in place); indexing the vector converts each time (~2 us a pair).
        self._results = list(self.data.distanceResults)
        self._pair_results = self._results[:len(pairs)]
        self._flat_columns = _flat_columns(robot.body_columns[self.body],
                                           int(robot.model.nvExtended) + 1)
        self._static_only = bool(np.all(self.other_body < 0))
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
        # Forward kinematics, geometry placements and every active pair in one call.
        pin.computeDistances(self._model, self._pdata, self.geometry, self.data, q)
        results = self._results
        d = np.array([r.min_distance for r in self._pair_results], dtype=float)
        if len(self._exact):
            source = np.arange(len(d))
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
        most of the cost (~1 us per pair and quantity; coal's own distances for the Panda's 16
        table pairs take ~35 us, benchmarks/bench_robot.py).
        """
        return self._collect(state.q, state if gradients else None, within)

    def witnesses(self, q: FloatArray) -> Proximities:
        """Proximities at q without gradients (no kinematic state needed)."""
        return self._collect(q, None)

    def _collect(self, q: FloatArray, state: KinematicState | None,
                 within: float | None = None) -> Proximities:
        d = self._run(q)
        near = None if within is None else d < within
        if near is None and not len(self._exact):
            sources = self._pair_results  # every pair's own result
        else:
            rows = self._source.tolist() if near is None else self._source[near].tolist()
            sources = [self._results[k] for k in rows]
        # Two reads per pair, p_a and n (coal's p_b is p_a + d n to rounding, separated and
        # penetrating), into rows [1, p_a, n] by one conversion of the list: per-element
        # assignment, and every further numpy call, costs more than the arithmetic.
        read = np.concatenate([x for r in sources for x in (
            _ONE, r.getNearestPoint1(), r.normal)]) if sources else np.empty(0)
        read = read.reshape(len(sources), 7)
        p1, n = read[:, 1:4], read[:, 4:]
        p2 = p1 + (d if near is None else d[near])[:, None] * n
        grad = None if state is None else self._gradient_rows(state.dof_columns, near, read, p2)
        if near is not None:  # NaN where not near
            p1, p2, n = (_scatter(x, near) for x in (p1, p2, n))
            if grad is not None:
                grad = _scatter(grad, near, 0.0)
        return Proximities(self.names, self.body, self.other_body, d, p1, p2, n, grad)

    def _gradient_rows(self, cols: FloatArray, near: BoolArray | None, read: FloatArray,
                       p2: FloatArray) -> FloatArray:
        """dd/dq (M, nv) = n^T (J_pb - J_pa) of the M pairs ``near`` (None: all), from their
        rows [1, p_a, n] (M, 7) and witnesses p_b (M, 3), world frame, and the WORLD twists
        ``cols`` (6, n_ext + 1) (KinematicState.dof_columns).

        n^T J_p = [n; p x n]^T col for every twist column (J_p = J_lin + [w] x p): one
        wrench per member, one product with every column, and a gather of each row's own."""
        if near is None:
            body, other, flat = self.body, self.other_body, self._flat_columns
        else:
            body, other, flat = self.body[near], self.other_body[near], None
        wrench = _minus_wrench(read)
        moving = () if self._static_only else np.flatnonzero(other >= 0)
        if not len(moving):  # static objects only (the table): J_pb = 0
            return self._columns_product(cols, wrench, body, flat)
        M = len(body)
        wrench_b = -_minus_wrench(np.concatenate([np.ones((len(moving), 1)), p2[moving],
                                                   read[moving, 4:]], axis=1))
        g = self._columns_product(cols, np.concatenate([wrench, wrench_b]),
                                  np.concatenate([body, other[moving]]))
        grad = g[:M]
        grad[moving] += g[M:]
        return grad

    def _columns_product(self, cols: FloatArray, wrench: FloatArray, body: IntArray,
                         flat: IntArray | None = None) -> FloatArray:
        """w_m^T col for each row's wrench w (M, 6) and the twist columns of its body's chain
        (M, nv): every wrench against every column, then each row's own (``flat``: the
        precomputed flat indices, if at hand)."""
        if flat is None:
            flat = _flat_columns(self.robot.body_columns[body], cols.shape[1])
        return (wrench @ cols).take(flat)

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
        # The planner's knots carry the joint placements and twists of their kinematics
        # (taskspace KnotStates from Kinematics.batch): the same batched FK, not repeated.
        reuse = getattr(knots, "robot", None) is self.robot \
            and getattr(knots, "placements", None) is not None
        T = knots.placements if reuse else plan.kinematics.placements(Q)
        twists = knots.twists if reuse else None
        if kernels.compiled():
            return self._compiled_knots(plan, Q, T, twists, within, gradients)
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
        grad = self._gradients(plan, T, near, pa, pb, n, twists) if gradients else None
        return KnotProximities(self.names, self.body, self.other_body, d, near, pa, pb, n, grad)

    def _compiled_knots(self, plan: _BatchPlan, Q: FloatArray, T: FloatArray,
                        twists: FloatArray | None, within: float | None,
                        gradients: bool) -> KnotProximities:
        """compute_knots through robot/_jit.py: the broad phase, the batched pairs and the
        gradient rows in two compiled passes (the coal pairs as in the numpy path)."""
        from uagrasp.robot import _jit  # numba's import, only when used

        K, P = len(Q), self.size
        d = np.empty((K, P))
        pa, pb, n = np.full((3, K, P, 3), np.nan)
        limit = np.inf if within is None else within
        T = np.ascontiguousarray(T)
        _jit.knot_rows(T, *plan.compiled_arrays(self), limit, d, pa, pb, n)
        check = np.ones((K, P), dtype=bool) if within is None else d < within
        group = plan.coal
        if len(plan.convex):
            from uagrasp.robot import _gjk

            # The convex pairs by GJK over all knots; coal's EPA only where cores touch.
            touch = np.zeros((K, P), dtype=bool)
            _gjk.convex_rows(T, *plan.convex_arrays(self), limit, d, pa, pb, n, touch)
            check[:, plan.convex] = touch[:, plan.convex]
            group = plan.coal_only if not touch.any() else plan.coal
        self._coal_knots(Q, check, within, d, pa, pb, n, group)
        near = np.ones((K, P), dtype=bool) if within is None else d < within
        grad = None
        if gradients:
            grad = np.zeros((K, P, self.robot.nv))
            cols = plan.kinematics.twists(T) if twists is None else twists
            _jit.gradient_rows(np.ascontiguousarray(cols), near, self._body64,
                               self._other64, self._columns64, pa, pb, n, grad)
        return KnotProximities(self.names, self.body, self.other_body, d, near, pa, pb, n, grad)

    @functools.cached_property
    def _body64(self) -> FloatArray:
        return np.ascontiguousarray(self.body, dtype=np.int64)

    @functools.cached_property
    def _other64(self) -> FloatArray:
        return np.ascontiguousarray(self.other_body, dtype=np.int64)

    @functools.cached_property
    def _columns64(self) -> FloatArray:
        return np.ascontiguousarray(self.robot.body_columns, dtype=np.int64)

    def _batched_pairs(self, plan: Any, T: FloatArray, points: FloatArray, check: BoolArray,
                       d: FloatArray) -> list[tuple[IntArray, IntArray, batched.Separation]]:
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

    def _gradients(self, plan: Any, T: FloatArray, near: BoolArray, pa: FloatArray,
                   pb: FloatArray, n: FloatArray, twists: FloatArray | None = None
                   ) -> FloatArray:
        """dd/dq (K, P, nv) of the ``near`` pairs, zero rows elsewhere (``twists``: the knots'
        joint twists (K, 6, nvExtended + 1) if at hand)."""
        K, P = near.shape
        grad = np.zeros((K, P, self.robot.nv))
        if near.any():
            kk, pp = np.nonzero(near)
            moving = self.other_body[pp] >= 0
            km, pm = kk[moving], pp[moving]
            # dd/dq = n^T J_pb - n^T J_pa: one batch of rows, (-n, p_a) then (n, p_b).
            g = self._normal_jacobian(
                plan.kinematics.twists(T) if twists is None else twists,
                np.concatenate([kk, km]),
                np.concatenate([self.body[pp], self.other_body[pm]]),
                np.concatenate([pa[kk, pp], pb[km, pm]]),
                np.concatenate([-n[kk, pp], n[km, pm]]))
            grad[kk, pp] = g[:len(kk)]
            grad[km, pm] += g[len(kk):]
        return grad

    def _normal_jacobian(self, cols: FloatArray, knot: IntArray, body: IntArray,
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

    def _coal_knots(self, Q: FloatArray, check: BoolArray, within: float | None,
                    d: FloatArray, pa: FloatArray, pb: FloatArray, n: FloatArray,
                    group: IntArray | None = None) -> None:
        """The coal pairs (box-box, hulls, cylinders, meshes; default the plan's ``coal``, or
        ``group``) where ``check`` (K, P) holds, knot by knot, written into d, pa, pb, n in
        place; the same rules as ``_run``/``_collect``."""
        if group is None:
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


_ONE = np.ones(1)

# The wrench -[n; p x n] whose product with a WORLD twist column is -n^T J_p, as a linear map
# of the products [1, p]_j n_k (rows 0-2: -n; rows 3-5: -(p x n)_i = -eps_ijk p_j n_k).
_wrench_map = np.zeros((4, 3, 6))
for _i in range(3):
    _wrench_map[0, _i, _i] = -1.0
    _wrench_map[1 + (_i + 1) % 3, (_i + 2) % 3, 3 + _i] = -1.0
    _wrench_map[1 + (_i + 2) % 3, (_i + 1) % 3, 3 + _i] = 1.0
_MINUS_WRENCH = _wrench_map.reshape(12, 6)


def _minus_wrench(rows: FloatArray) -> FloatArray:
    """-[n; p x n] (M, 6) from rows [1, p, n] (M, 7): one outer product and one matrix product
    (numpy's cross or a three-operand einsum cost more on small batches)."""
    outer = rows[:, :4, None] * rows[:, None, 4:]  # (M, 4, 3)
    return outer.reshape(len(rows), 12) @ _MINUS_WRENCH


def _flat_columns(columns: IntArray, width: int) -> IntArray:
    """Flat indices (M, nv) into an (M, width) array of row m's columns ``columns[m]``."""
    return (np.arange(len(columns)) * width)[:, None] + columns


def _scatter(rows: FloatArray, mask: BoolArray, fill: float = np.nan) -> FloatArray:
    """(len(mask), ...) with ``rows`` where mask is True and ``fill`` elsewhere."""
    out = np.full((len(mask), *rows.shape[1:]), fill)
    out[mask] = rows
    return out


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
