"""Collision proximities: signed distance, witness points, normal and dd/dq, over pairs.

Conventions (coal's): for a pair (robot body a, other b) the normal n points from a to b and
p_b = p_a + d n, separated (d > 0) and penetrating (d < 0). Then dd/dq = n^T (J_pb - J_pa),
with J_pb = 0 for a static obstacle. The normal comes from coal, never from (p_b - p_a) / d,
which is undefined at contact.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from uagrasp.robot.kinematics import KinematicState
from uagrasp.robot.model import Robot
from uagrasp.robot.world import WorldObject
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
        for k, wo in enumerate(self.objects):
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
        for request in self.data.distanceRequests:
            request.gjk_tolerance = _GJK_TOLERANCE
            request.epa_tolerance = _GJK_TOLERANCE
        if len(self._exact):  # computeDistances skips inactive pairs: the exact ones wait
            for i in self._exact:
                self.data.activeCollisionPairs[int(i)] = False
        # _source[k]: the result that pair k's values come from (its shadow when far).
        self._source = np.arange(len(pairs))
        self._pdata = robot.model.createData()
        self._model = robot.model

    @property
    def size(self) -> int:
        return len(self.pairs)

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

    def __repr__(self) -> str:
        return f"ProximityModel(pairs={self.size}, objects={[o.name for o in self.objects]})"
