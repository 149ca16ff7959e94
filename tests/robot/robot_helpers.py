"""Helpers for the robot tests: a small IK, independent geometry, brute-force path sampling.

The helpers here are deliberately independent of the code under test where they serve as a
reference: distances from a point to a robot body are computed analytically (segment / box),
not through coal.
"""

from __future__ import annotations

import weakref

import numpy as np
import pinocchio as pin

from uagrasp.robot import (
    Box,
    Capsule,
    Cylinder,
    Kinematics,
    KinematicState,
    Proximities,
    ProximityModel,
    Robot,
    Sphere,
)

TOL = 1e-3  # World's default contact tolerance, metres


def flex_hand(robot: Robot, q: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """q with the SDH's knuckle near pi/2 and every finger flexed (finger pairs come close)."""
    q = np.array(q, dtype=float)
    q[robot.joint_dof("sdh_f1_knuckle")] = rng.uniform(1.2, 1.55)
    for finger in robot.finger_dofs:
        q[list(finger)] = rng.uniform(0.2, 0.9, len(finger))
    return q


def arm_dofs(robot: Robot) -> np.ndarray:
    """Coordinates that are not the hand's (the arm joints)."""
    return np.setdiff1d(np.arange(robot.nv), robot.hand_dofs)


def ik(kin: Kinematics, target: np.ndarray, q0: np.ndarray, rotation: np.ndarray | None = None,
       frame: str = "palm_center", iters: int = 300, damping: float = 1e-4) -> np.ndarray:
    """Damped least squares on a task frame's position (and orientation), arm joints only.

    Returns the configuration (clipped to the limits at every step); the caller checks the error
    when it matters.
    """
    robot = kin.robot
    q = np.array(q0, dtype=float)
    i = robot.task_frames.index(frame)
    rows = 3 if rotation is None else 6
    arm = arm_dofs(robot)
    for _ in range(iters):
        s = kin.state(q, check=False)
        e = target - s.positions[i]
        if rotation is not None:
            e = np.r_[e, pin.log3(rotation @ s.rotations[i].T)]
        if np.linalg.norm(e) < 1e-10:
            break
        J = np.zeros((rows, robot.nv))
        J[:, arm] = s.jacobians[i, :rows][:, arm]
        dq = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(rows), e)
        q = np.clip(q + dq, robot.lower, robot.upper)
    return q


def in_palm(robot: Robot, q: np.ndarray, names: list[str]) -> dict[str, np.ndarray]:
    """Poses (4, 4) of named Pinocchio frames in the hand's wrist (palm) frame at q."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    T_world_palm = data.oMf[robot.model.getFrameId(robot.hand.wrist)]
    return {n: (T_world_palm.inverse() * data.oMf[robot.model.getFrameId(n)]).homogeneous
            for n in names}


def frame_pose(kin: Kinematics, q: np.ndarray, frame: str) -> tuple[np.ndarray, np.ndarray]:
    s = kin.state(q, check=False)
    i = s.index(frame)
    return s.positions[i].copy(), s.rotations[i].copy()


def body_transforms(robot: Robot, q: np.ndarray) -> list[np.ndarray]:
    """World pose (4, 4) of every body's geometry frame at q (independent FK call)."""
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    return [data.oMi[b.joint_id].homogeneous @ b.placement for b in robot.bodies]


def point_body_distance(robot: Robot, q: np.ndarray, body_name: str,
                        point: np.ndarray) -> tuple[float, np.ndarray]:
    """Distance (m) from a world point to a robot body's surface and the nearest body point.

    Analytic: capsules (segment + radius) and boxes; positive outside.
    """
    k = robot.body_index(body_name)
    body = robot.bodies[k]
    T = body_transforms(robot, q)[k]
    local = T[:3, :3].T @ (point - T[:3, 3])
    geom = body.geometry
    if body.segment is not None:
        half = float(geom.halfLength)
        axis_point = np.array([0.0, 0.0, np.clip(local[2], -half, half)])
        v = local - axis_point
        r = np.linalg.norm(v)
        nearest = axis_point + body.radius * v / r
        return float(r - body.radius), T[:3, :3] @ nearest + T[:3, 3]
    h = np.asarray(geom.halfSide, dtype=float)
    clamped = np.clip(local, -h, h)
    outside = np.linalg.norm(local - clamped)
    if outside > 0:
        return float(outside), T[:3, :3] @ clamped + T[:3, 3]
    raise AssertionError(f"point inside box body {body_name}")


def path_distances(model, Q: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Brute force: min distance of ``model`` at n + 1 evenly spaced parameters per segment.

    Returns (parameters in knots, min distances), both (n * (K - 1) + 1,).
    """
    times, dists = [], []
    for k in range(len(Q) - 1):
        for s in np.linspace(0.0, 1.0, n + 1)[(0 if k == 0 else 1):]:
            q = Q[k] + s * (Q[k + 1] - Q[k])
            times.append(k + s)
            dists.append(model.distances(q).min())
    return np.array(times), np.array(dists)


def overlapping_hand_configuration(robot: Robot, self_model, seed: int,
                                   depth: float = 0.01) -> np.ndarray:
    """A configuration with the arm at home and random hand joints in which two of
    ``self_model``'s pairs overlap by more than ``depth`` metres (rejection sampling)."""
    rng = np.random.default_rng(seed)
    hand = list(robot.hand_dofs)
    span = robot.upper[hand] - robot.lower[hand]
    while True:
        q = robot.home.copy()
        q[hand] = robot.lower[hand] + rng.random(len(hand)) * span
        if self_model.distances(q).min() < -depth:
            return q


def rotation_with_z(z: np.ndarray) -> np.ndarray:
    """A rotation matrix whose third column is the unit vector z."""
    z = z / np.linalg.norm(z)
    a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def pose_matrix(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def _box_sdf(p: np.ndarray, h: np.ndarray) -> np.ndarray:
    q = np.abs(p) - h
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)


def analytic(shape, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (n,) and outward normal (n, 3) of a primitive at points p (n, 3) given
    in the shape frame: an independent reference for the shapes' own normals."""
    if isinstance(shape, Sphere):
        r = np.linalg.norm(p, axis=1)
        return r - shape.radius, p / r[:, None]
    if isinstance(shape, Capsule):
        axis = np.zeros_like(p)
        axis[:, 2] = np.clip(p[:, 2], -shape.length / 2, shape.length / 2)
        v = p - axis
        r = np.linalg.norm(v, axis=1)
        return r - shape.radius, v / r[:, None]
    if isinstance(shape, Box):
        h = np.asarray(shape.size) / 2
        k = np.argmax(np.abs(p) - h, axis=1)
        n = np.zeros_like(p)
        n[np.arange(len(p)), k] = np.sign(p[np.arange(len(p)), k])
        return _box_sdf(p, h), n
    if isinstance(shape, Cylinder):
        rho = np.hypot(p[:, 0], p[:, 1])
        side = rho - shape.radius > np.abs(p[:, 2]) - shape.height / 2
        n = np.zeros_like(p)
        n[side, :2] = p[side, :2] / rho[side, None]
        n[~side, 2] = np.sign(p[~side, 2])
        d = np.maximum(rho - shape.radius, np.abs(p[:, 2]) - shape.height / 2)
        return d, n
    raise TypeError(shape)


def reference_proximities(model: ProximityModel, state: KinematicState) -> Proximities:
    """``model.compute(state)`` (every pair exact, with witnesses, normals and dd/dq) as it was
    computed before the per-pair reads were batched: coal's three witnesses read pair by pair,
    point Jacobians J_p = J_lin - [p]x J_ang per witness. The tests' and the benchmark's
    reference (same coal calls, same GJK tolerance)."""
    q = state.q
    pin.forwardKinematics(model._model, model._pdata, q)
    pin.updateGeometryPlacements(model._model, model._pdata, model.geometry, model.data)
    pin.computeDistances(model.geometry, model.data)
    results = model.data.distanceResults
    P = model.size
    d = np.array([results[k].min_distance for k in range(P)], dtype=float).reshape(P)
    source = np.arange(P)
    for i, j in zip(model._exact, model._shadow):
        hull = results[int(j)].min_distance
        if hull < model.broad_phase_margin:
            d[i] = pin.computeDistance(model.geometry, model.data, int(i)).min_distance
        else:
            d[i], source[i] = hull, j
    p1, p2, n = np.empty((P, 3)), np.empty((P, 3)), np.empty((P, 3))
    for k in range(P):
        r = results[int(source[k])]
        p1[k], p2[k], n[k] = r.getNearestPoint1(), r.getNearestPoint2(), r.normal
    robot = model.robot
    grad = -np.einsum("pi,pij->pj", n, state.point_jacobians(robot, model.body, p1))
    moving = model.other_body >= 0
    if moving.any():
        J2 = state.point_jacobians(robot, model.other_body[moving], p2[moving])
        grad[moving] += np.einsum("pi,pij->pj", n[moving], J2)
    return Proximities(model.names, model.body, model.other_body, d, p1, p2, n, grad)


_REFERENCE_DATA: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def reference_state(kin: Kinematics, q: np.ndarray) -> KinematicState:
    """``kin.state(q, check=False)`` as it was computed before the frame model: Pinocchio's
    per-frame updateFramePlacement and getFrameJacobian (LOCAL_WORLD_ALIGNED) on the robot's
    own model, with one Pinocchio data and the frame ids kept per Kinematics. The tests' and
    the benchmark's reference."""
    model = kin.model
    if kin not in _REFERENCE_DATA:
        _REFERENCE_DATA[kin] = (model.createData(),
                                [model.getFrameId(name) for name in kin.frame_names])
    data, ids = _REFERENCE_DATA[kin]
    pin.computeJointJacobians(model, data, q)
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    H = np.array([pin.updateFramePlacement(model, data, f).homogeneous for f in ids])
    jacobians = np.array([pin.getFrameJacobian(model, data, f, lwa) for f in ids])
    cols = np.zeros((6, model.nvExtended + 1))
    cols[:, :model.nvExtended] = data.J
    return KinematicState(np.array(q, dtype=float), kin.frame_names, H[:, :3, 3].copy(),
                          H[:, :3, :3].copy(), jacobians, cols)


def witnesses_on_surfaces(model: ProximityModel, Q: np.ndarray, prox, rows: np.ndarray) -> None:
    """The witnesses of the (knot, pair) ``rows`` (K, P) of ``prox`` (KnotProximities at the
    configurations Q) lie on the surfaces of both members (coal's distance of a point-sized
    sphere there: 0 to its body, d to the other's), and their gradient rows are
    n^T (J_pb - J_pa) at them (where two faces are parallel the witnesses are not unique: any
    valid pair will do)."""
    import coal

    data = model._model.createData()
    gdata = pin.GeometryData(model.geometry)
    dot = coal.Sphere(1e-12)
    for k, p in zip(*np.nonzero(rows)):
        pin.forwardKinematics(model._model, data, Q[k])
        pin.updateGeometryPlacements(model._model, data, model.geometry, gdata)
        pair = model.geometry.collisionPairs[int(p)]
        for member, point, want in ((pair.first, prox.point_robot[k, p], 0.0),
                                    (pair.second, prox.point_robot[k, p], prox.distance[k, p]),
                                    (pair.second, prox.point_other[k, p], 0.0)):
            obj = model.geometry.geometryObjects[member]
            M = gdata.oMg[member]
            got = coal.distance(dot, coal.Transform3s(np.eye(3), point), obj.geometry,
                                coal.Transform3s(M.rotation, M.translation),
                                coal.DistanceRequest(), coal.DistanceResult())
            assert abs(got - want) < 1e-8, (k, p, obj.name, got, want)
    plan = model._build_plan()
    T = plan.kinematics.placements(Q)
    want = model._gradients(plan, T, rows, prox.point_robot, prox.point_other, prox.normal)
    np.testing.assert_allclose(prox.gradient[rows], want[rows], rtol=1e-10, atol=1e-10)
