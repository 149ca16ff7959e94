"""World.play and World.close against analytic objects, brute-force path sampling and meshes."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import trimesh
from robot_helpers import (
    TOL,
    analytic,
    frame_pose,
    ik,
    overlapping_hand_configuration,
    path_distances,
    point_body_distance,
    pose_matrix,
    rotation_with_z,
)

from uagrasp.robot import (
    Box,
    ContactSensor,
    Cylinder,
    Kinematics,
    MeshShape,
    ProximityModel,
    Robot,
    Sphere,
    World,
    WorldObject,
    pose,
)

TARGET = np.array([0.0, -0.8, 0.85])  # in front of the arm, 16 cm above the table
# The palm's orientation at TARGET: hand axis (z) along -y, away from the robot, fingers' plane
# vertical. A full pose, so that the fixture does not depend on where a position-only IK drifts
# in the arm's null space (that drift differs in the last bits between BLAS kernels).
# (This is the palm's orientation at home, rounded.)
R_REACH = np.array([[-0.906308, 0.0, 0.422618], [-0.422618, 0.0, -0.906308], [0.0, -1.0, 0.0]])


def ik_checked(kin: Kinematics, target: np.ndarray, q0: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The 6-D IK of palm_center to (target, R), asserted to have reached it."""
    q = ik(kin, target, q0, rotation=R)
    p, Rq = frame_pose(kin, q, "palm_center")
    assert np.linalg.norm(p - target) < 1e-6, "IK fixture missed its position"
    assert np.linalg.norm(pin.log3(R @ Rq.T)) < 1e-6, "IK fixture missed its orientation"
    return q


@pytest.fixture(scope="module")
def reach(robot: Robot, kin: Kinematics) -> dict:
    """A configuration with palm_center at (TARGET, R_REACH) and a 6-knot path from home to it."""
    qt = ik_checked(kin, TARGET, robot.home, R_REACH)
    return {"q": qt, "Q": np.linspace(robot.home, qt, 6), "R": R_REACH}


def _check_stop(world: World, Q: np.ndarray, m) -> None:
    """The stop is where play says it is, and nothing came within tol / 2 before it."""
    k = min(int(np.floor(m.time)), len(Q) - 2)
    s = m.time - k
    assert 0 <= s <= 1
    assert np.allclose(m.q, Q[k] + s * (Q[k + 1] - Q[k]), atol=1e-12)
    assert np.array_equal(m.path[: k + 1], Q[: k + 1])
    assert np.array_equal(m.path[-1], m.q)
    assert all(c.time == m.time and c.phase == "play" for c in m.contacts)
    d_stop = world.contact_model.distances(m.q)
    assert 0.5 * TOL - 1e-9 <= d_stop.min() <= TOL
    # Brute force: before the stop every body stayed at least tol / 2 from everything.
    t, d = path_distances(world.contact_model, Q[: k + 2], 400)
    assert np.all(d[t < m.time] > 0.5 * TOL - 1e-9)


def _check_contact_geometry(robot: Robot, obj: WorldObject, m, tol: float = TOL) -> None:
    """Contacts lie on the true surface, within tol of their robot body, with a true normal."""
    R = obj.pose[:3, :3]
    for c in m.contacts:
        local = obj.to_local(c.point[None])
        d, n = analytic(obj.shape, local)
        assert abs(d[0]) < 1e-6, "contact point not on the true surface"
        assert np.array_equal(c.point, c.true_point) and np.array_equal(c.normal, c.true_normal)
        # The normal is an outward normal there: stepping along it leaves the (convex) solid at
        # unit rate; a direction 0.3 degrees off would fall short by more than the tolerance.
        step = analytic(obj.shape, local + 1e-4 * (c.normal @ R))[0][0]
        assert step == pytest.approx(1e-4 + d[0], abs=1e-9)
        gap, nearest = point_body_distance(robot, m.q, c.body, c.point)
        assert -1e-9 <= gap <= tol + 1e-9
        assert gap == pytest.approx(c.distance, abs=1e-6)
        assert (nearest - c.point) @ c.normal >= -1e-9  # the body is on the outer side
        if _smooth_point(obj.shape, local[0]):
            # Where the surface is smooth the normal is unique and the body lies along it.
            assert np.allclose(c.normal, n[0] @ R.T, atol=1e-6)
            assert np.allclose(nearest, c.point + gap * c.normal, atol=1e-6)


def _smooth_point(shape, x: np.ndarray, margin: float = 1e-4) -> bool:
    if isinstance(shape, Box):
        return bool(np.sort(np.abs(np.abs(x) - np.asarray(shape.size) / 2))[1] > margin)
    if isinstance(shape, Cylinder):
        rho = np.hypot(x[0], x[1])
        return max(abs(rho - shape.radius), abs(abs(x[2]) - shape.height / 2)) > margin
    return True


# Face contact for "box" (16 mm from an edge), an edge contact for "box_edge".
SHAPES = {"sphere": Sphere(0.03), "box": Box((0.08, 0.08, 0.08)),
          "box_edge": Box((0.06, 0.05, 0.04)), "cylinder": Cylinder(0.025, 0.06)}


@pytest.mark.parametrize("kind", list(SHAPES))
def test_play_stops_at_first_contact_with_an_analytic_object(robot: Robot, reach: dict,
                                                             kind: str) -> None:
    obj = WorldObject("object", SHAPES[kind], pose(TARGET, yaw=0.3))
    world = World(robot, obj)
    m = world.play(reach["Q"])
    assert m.touched and m.contacts
    assert 0 < m.time < len(reach["Q"]) - 1
    assert all(c.other == "object" and c.observation for c in m.contacts)
    assert m.observations == m.contacts
    _check_contact_geometry(robot, obj, m)
    _check_stop(world, reach["Q"], m)
    smooth = [_smooth_point(obj.shape, obj.to_local(c.point[None])[0]) for c in m.contacts]
    assert all(smooth) if kind != "box_edge" else not any(smooth)
    assert np.array_equal(world.backw(m), m.path[::-1])


def test_play_that_misses_ends_at_the_last_knot(robot: Robot, reach: dict) -> None:
    obj = WorldObject("object", Sphere(0.03), pose(TARGET + [0.35, 0.0, 0.0]))
    world = World(robot, obj)
    Q = reach["Q"]
    _, d = path_distances(world.contact_model, Q, 50)
    assert d.min() > 0.01  # a real miss
    m = world.play(Q)
    assert m.contacts == () and not m.touched
    assert m.time == len(Q) - 1
    assert np.array_equal(m.q, Q[-1]) and np.array_equal(m.path, Q)


def test_play_through_the_table_stops_at_the_table(robot: Robot, kin: Kinematics) -> None:
    below = np.array([0.0, -0.75, 0.55])  # 14 cm under the table top
    q = ik(kin, below, robot.home)
    Q = np.linspace(robot.home, q, 4)
    obj = WorldObject("object", Sphere(0.03), pose([0.4, -0.9, 0.72]))  # on the table, aside
    world = World(robot, obj)
    m = world.play(Q, sensor=ContactSensor(0.01, 0.1), rng=np.random.default_rng(61))
    assert m.contacts and not m.touched
    for c in m.contacts:
        assert c.other == "table" and not c.observation
        assert c.point[2] == pytest.approx(0.69, abs=1e-6)  # on the top face
        assert np.allclose(c.normal, [0, 0, 1])
        assert np.array_equal(c.point, c.true_point)  # sensor noise is for the object only
    _check_contact_geometry(robot, world.table, m)
    _check_stop(world, Q, m)


def test_fast_sweep_cannot_skip_a_thin_plate(robot: Robot, kin: Kinematics) -> None:
    """Two knots, large joint steps, a 2 mm plate half way: play still stops at the plate."""
    qa = robot.home.copy()
    qb = qa.copy()
    qb[:7] = [0.603, 0.174, -0.38, -0.823, 0.2, 0.174, 0.522]
    Q = np.array([qa, qb])
    mid, _ = frame_pose(kin, 0.5 * (qa + qb), "palm_center")
    ahead, _ = frame_pose(kin, qa + 0.501 * (qb - qa), "palm_center")
    behind, _ = frame_pose(kin, qa + 0.499 * (qb - qa), "palm_center")
    assert np.linalg.norm(ahead - behind) / 0.002 > 1.0  # the hand moves > 1 m per unit path
    plate = WorldObject("object", Box((0.2, 0.2, 0.002)),
                        pose_matrix(rotation_with_z(ahead - behind), mid))
    world = World(robot, plate)
    plate_only = ProximityModel(robot, [plate])
    assert plate_only.distances(qa).min() > 0.2 and plate_only.distances(qb).min() > 0.2
    m = world.play(Q)
    assert m.touched and m.contacts[0].other == "object"
    t, d = path_distances(world.contact_model, Q, 4000)
    first_collision = t[np.argmax(d <= 0.0)]
    assert d.min() <= 0.0  # the straight path does go through the plate
    assert m.time <= first_collision
    assert m.time <= t[np.argmax(d < 0.5 * TOL)]
    assert m.time >= t[np.argmax(d <= TOL)] - 1 / 4000
    _check_contact_geometry(robot, plate, m)


def test_play_on_a_torus_mesh_uses_the_true_nonconvex_surface(robot: Robot, kin: Kinematics,
                                                               reach: dict) -> None:
    """The fingers thread the hole; the palm stops on the ring. Its convex hull stops earlier."""
    # 10 cm further out than TARGET: a ring around the hand at TARGET would touch the fingers at
    # home, and the world refuses an object that the home posture intersects.
    R = reach["R"]
    z = R[:, 2]
    target = TARGET + 0.1 * z
    qt = ik_checked(kin, target, reach["q"], R)
    wrist, _ = frame_pose(kin, qt, "wrist")
    # A straight Cartesian approach along the hand axis from 12 cm back (further, joints 3 and 5
    # reach their limits), as 11 checked IK knots, each from the one before so that the arm
    # stays on one branch: the stop is then set by the geometry, the last 4 mm of the path, not
    # by how a joint-space line bends.
    Q = [qt]
    for back in np.linspace(0.012, 0.12, 10):
        Q.insert(0, ik_checked(kin, target - back * z, Q[0], R))
    Q = np.array(Q)
    torus = trimesh.creation.torus(major_radius=0.085, minor_radius=0.01, major_sections=32,
                                   minor_sections=8)
    center = wrist + (0.074 + 0.01 - 0.004) * z  # the ring dips 4 mm into the palm at qt
    T = pose_matrix(R, center)
    obj = WorldObject("object", MeshShape(torus, "torus"), T)
    world = World(robot, obj)
    m = world.play(Q)
    assert m.touched and 9.0 < m.time < 10.0  # within the last 1.2 cm segment
    assert {c.body for c in m.contacts} == {"sdh_palm_0"}
    s = kin.state(m.q)
    for tip in robot.hand.fingertips:  # the fingertips went through the hole
        assert (s.positions[s.index(tip)] - center) @ z > 0.1
    for c in m.contacts:
        local = obj.to_local(c.point[None])
        _, dist, tri = trimesh.proximity.closest_point(torus, local)
        assert dist[0] < 1e-6
        assert np.allclose(c.normal, torus.face_normals[tri[0]] @ R.T, atol=1e-9)
        gap, _ = point_body_distance(robot, m.q, c.body, c.point)
        assert 0 <= gap <= TOL + 1e-9
    hull = World(robot, WorldObject("object", MeshShape(torus.convex_hull, "hull"), T))
    mh = hull.play(Q)
    assert mh.touched and mh.time < m.time - 3  # the tips meet the cap's face 4+ cm earlier
    assert any(c.body.startswith("sdh_f") for c in mh.contacts)  # a finger hit the hull's cap


def test_play_single_knot_and_contact_at_the_start(robot: Robot, reach: dict) -> None:
    obj = WorldObject("object", Sphere(0.03), pose(TARGET))
    world = World(robot, obj)
    m = world.play(reach["Q"][:1])
    assert m.contacts == () and m.time == 0.0 and np.array_equal(m.q, reach["Q"][0])
    first = world.play(reach["Q"])
    # Starting where the first play stopped: contact at time 0, also with a single knot.
    for Q in (np.array([first.q, reach["q"]]), first.q[None]):
        again = world.play(Q)
        assert again.time == 0.0 and again.touched
        assert {c.body for c in again.contacts} >= {c.body for c in first.contacts}


def test_a_world_without_anything_to_touch(robot: Robot, reach: dict) -> None:
    world = World(robot, None, table=None)
    m = world.play(reach["Q"])
    assert m.contacts == () and m.time == len(reach["Q"]) - 1
    c = world.close(reach["q"])
    assert set(c.finger_stops) <= {"self", "limit"}


def test_play_stops_where_two_fingers_would_meet(robot: Robot) -> None:
    """A pre-shape that drives the fingers into each other stops at their first touch."""
    world = World(robot, None, table=None)
    q = overlapping_hand_configuration(robot, world.self_model, seed=5)
    Q = np.linspace(robot.home, q, 3)
    m = world.play(Q)
    assert m.contacts and m.time < len(Q) - 1
    bodies = {b.name for b in robot.bodies}
    for c in m.contacts:
        assert c.other in bodies and c.body in bodies and not c.observation
        assert robot.bodies[robot.body_index(c.body)].finger >= 0
        assert robot.bodies[robot.body_index(c.other)].finger >= 0
    d_stop = world.self_model.distances(m.q)
    assert 0.5 * TOL - 1e-9 <= d_stop.min() <= TOL
    k = min(int(np.floor(m.time)), len(Q) - 2)
    t, d = path_distances(world.self_model, Q[: k + 2], 400)
    assert np.all(d[t < m.time] > 0.5 * TOL - 1e-9)


# --- close ---------------------------------------------------------------------------------
def _finger_of(robot: Robot, body: str) -> int:
    return robot.bodies[robot.body_index(body)].finger


def _check_close(robot: Robot, world: World, q0: np.ndarray, m) -> None:
    hand = np.zeros(robot.nq, dtype=bool)
    for finger in robot.finger_dofs:
        hand[list(finger)] = True
    assert np.array_equal(m.q[~hand], q0[~hand])  # only the flexion joints move
    assert np.all(m.q[hand] >= q0[hand] - 1e-12) and np.all(m.q[hand] <= robot.upper[hand])
    assert all(c.phase == "close" and 0 <= c.time <= m.time for c in m.contacts)
    for f, stop in enumerate(m.finger_stops):
        mine = [c for c in m.contacts if _finger_of(robot, c.body) == f
                or (c.other in [b.name for b in robot.bodies] and _finger_of(robot, c.other) == f)]
        dofs = list(robot.finger_dofs[f])
        if stop == "limit":
            assert np.allclose(m.q[dofs], robot.upper[dofs])
        else:
            assert mine, (f, stop)
            expected = {"object": "object", "table": "table", "obstacle": "obstacle"}.get(stop)
            if expected is not None:
                names = {"object": [world.true_object.name] if world.true_object else [],
                         "table": [world.table.name] if world.table else [],
                         "obstacle": [o.name for o in world.obstacles if o is not world.table]}
                assert any(c.other in names[expected] for c in mine)
            else:
                assert any(c.other in [b.name for b in robot.bodies] for c in mine)
    # No finger got into anything: distances at the end stay above tol / 2.
    d = world.close_model.distances(m.q)
    assert d.min(initial=np.inf) > 0.5 * TOL - 1e-9
    ds = world.close_self.distances(m.q)
    assert ds.min(initial=np.inf) > 0.5 * TOL - 1e-9


@pytest.mark.parametrize("role", ["object", "table", "obstacle"])
def test_close_on_a_sphere_between_the_fingers(robot: Robot, kin: Kinematics, reach: dict,
                                              role: str) -> None:
    q0 = reach["q"]
    center, _ = frame_pose(kin, q0, "palm_center")
    thing = WorldObject("object" if role == "object" else role, Sphere(0.02), pose(center))
    world = {"object": lambda: World(robot, thing),
             "table": lambda: World(robot, None, table=thing),
             "obstacle": lambda: World(robot, None, table=None, obstacles=[thing])}[role]()
    m = world.close(q0)
    assert m.finger_stops == (role,) * 3
    assert {_finger_of(robot, c.body) for c in m.contacts} == {0, 1, 2}
    assert all(c.other == thing.name for c in m.contacts)
    assert all(c.observation == (role == "object") for c in m.contacts)
    assert m.touched == (role == "object")
    _check_contact_geometry(robot, thing, m)
    _check_close(robot, world, q0, m)
    assert 0 < m.time < 1


def test_close_on_an_offset_object_stops_only_the_finger_that_touched(robot: Robot,
                                                                     kin: Kinematics,
                                                                     reach: dict) -> None:
    q0 = reach["q"]
    wrist, R = frame_pose(kin, q0, "wrist")
    center = wrist + R @ [-0.01, 0.033, 0.2]  # in finger 1's closing plane only
    obj = WorldObject("object", Sphere(0.012), pose(center))
    world = World(robot, obj)
    m = world.close(q0)
    assert m.finger_stops[0] == "object"
    assert m.finger_stops[1] != "object" and m.finger_stops[2] != "object"
    assert {_finger_of(robot, c.body) for c in m.contacts if c.observation} == {0}
    _check_contact_geometry(robot, obj, _Only(m, [c for c in m.contacts if c.observation]))
    _check_close(robot, world, q0, m)


class _Only:
    """A motion's stop with only some of its contacts (for the geometry check)."""

    def __init__(self, m, contacts):
        self.q, self.contacts = m.q, contacts


@pytest.mark.parametrize("knuckle", [0.0, 0.8, np.pi / 2])
def test_close_in_free_space_ends_at_limits_or_self_contact(robot: Robot, reach: dict,
                                                            knuckle: float) -> None:
    q0 = reach["q"].copy()
    q0[robot.joint_dof("sdh_f1_knuckle")] = knuckle
    world = World(robot, None)
    m = world.close(q0)
    assert set(m.finger_stops) <= {"limit", "self"}
    assert not m.touched and all(not c.observation for c in m.contacts)
    assert all(c.other != "table" for c in m.contacts)
    for c in m.contacts:
        assert c.distance <= TOL
    _check_close(robot, world, q0, m)


# --- sensing noise -------------------------------------------------------------------------
def test_sensor_noise_comes_from_the_given_generator_only(robot: Robot, kin: Kinematics,
                                                          reach: dict) -> None:
    q0 = reach["q"]
    center, _ = frame_pose(kin, q0, "palm_center")
    world = World(robot, WorldObject("object", Sphere(0.02), pose(center)))
    sensor = ContactSensor(point_noise_std=0.002, normal_noise_std=0.05)
    exact = world.close(q0)
    global_state = np.random.get_state()  # noqa: NPY002 - checks numpy's legacy global state
    a = world.close(q0, sensor=sensor, rng=np.random.default_rng(62))
    b = world.close(q0, sensor=sensor, rng=np.random.default_rng(62))
    c = world.close(q0, sensor=sensor, rng=np.random.default_rng(63))
    after = np.random.get_state()  # noqa: NPY002 - the legacy global state is untouched
    assert global_state[0] == after[0] and np.array_equal(global_state[1], after[1])
    replay = np.random.default_rng(62)
    for ea, ca, cb, cc in zip(exact.contacts, a.contacts, b.contacts, c.contacts):
        assert np.array_equal(ca.true_point, ea.point) and np.array_equal(ca.true_normal, ea.normal)
        assert np.array_equal(ca.point, cb.point) and np.array_equal(ca.normal, cb.normal)
        assert not np.allclose(ca.point, cc.point)
        # Exactly point + N(0, s_p^2 I), then normal + N(0, s_n^2 I) renormalised, per contact.
        p = ea.point + replay.normal(0.0, 0.002, 3)
        n = ea.normal + replay.normal(0.0, 0.05, 3)
        assert np.array_equal(ca.point, p) and np.allclose(ca.normal, n / np.linalg.norm(n))
    assert len(a.contacts) == len(exact.contacts) > 0
    # The motion itself does not depend on the noise.
    assert np.array_equal(a.q, exact.q) and a.finger_stops == exact.finger_stops
    # The same in play.
    pa = world.play(reach["Q"], sensor=sensor, rng=np.random.default_rng(64))
    pb = world.play(reach["Q"], sensor=sensor, rng=np.random.default_rng(64))
    assert [x.point.tolist() for x in pa.contacts] == [x.point.tolist() for x in pb.contacts]
    assert not np.allclose(pa.contacts[0].point, pa.contacts[0].true_point)
