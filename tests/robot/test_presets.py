"""Robot presets (uagrasp.robots): the Panda and the Allegro hand from example-robot-data.

Convex-hull collision meshes are checked against coal's BVH distance on the hull's own
triangles (the same surface, per triangle) and against the original mesh (the hull is never
further), and their dd/dq against central differences. Presets are checked for what the method
needs: frames where the docs say, pads facing the pads, close() closing, bad files exiting
with a message naming the bad entry.
"""

from __future__ import annotations

from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest
import trimesh

from uagrasp.errors import InputError
from uagrasp.robot import Kinematics, ProximityModel, Robot, World, default_table
from uagrasp.robot.world import Sphere, WorldObject, pose
from uagrasp.robots import (
    PRESETS,
    build_robot,
    erd_share,
    get_preset,
    load_robot,
    preset_from_mapping,
)

H = 1e-6
STABLE_WITNESS_RATE = 20.0  # m/rad, as in test_proximity: beyond it the witness switched feature


def test_registry_default_is_the_schunk_unchanged() -> None:
    assert set(PRESETS) >= {"schunk_sdh", "panda", "panda_allegro"}
    schunk, reference = load_robot(), Robot()
    assert schunk.nq == reference.nq == 14
    assert schunk.self_pairs == reference.self_pairs
    assert [b.name for b in schunk.bodies] == [b.name for b in reference.bodies]
    assert np.array_equal(schunk.home, reference.home)
    assert np.array_equal(schunk.close_target, reference.upper)  # close() as before


def test_example_robot_data_is_found_through_the_package() -> None:
    share = erd_share()
    assert (share / "example-robot-data" / "robots" / "panda_description").is_dir()


def test_panda_meshes_are_convex_hulls_and_boxes_stay(panda: Robot) -> None:
    kinds = {type(b.geometry).__name__ for b in panda.bodies}
    assert "BVHModelOBBRSS" not in kinds
    assert any(isinstance(b.geometry, coal.ConvexBase) for b in panda.bodies)
    assert any(isinstance(b.geometry, coal.Box) for b in panda.bodies)  # the finger pads
    assert panda.nq == 9 and len(panda.finger_dofs) == 2


def test_hulls_are_built_once_and_shared(panda: Robot) -> None:
    again = load_robot("panda")
    for a, b in zip(panda.bodies, again.bodies):
        if isinstance(a.geometry, coal.ConvexBase):
            assert a.geometry is b.geometry or a.geometry.id() == b.geometry.id()


def _hull_bvh(hull: coal.ConvexBase) -> coal.BVHModelOBBRSS:
    pts = np.array(hull.points())
    tm = trimesh.Trimesh(pts).convex_hull
    bvh = coal.BVHModelOBBRSS()
    bvh.beginModel(len(tm.faces), len(tm.vertices))
    bvh.addVertices(np.asarray(tm.vertices, dtype=float))
    bvh.addTriangles(np.asarray(tm.faces, dtype=np.int64))
    bvh.endModel()
    return bvh


def test_convex_distance_equals_bvh_distance_of_the_hull(panda: Robot) -> None:
    """Separated from a sphere, the Convex's GJK distance equals coal's per-triangle BVH
    distance on the hull's triangles (within 1e-6 m), and is at most the mesh's own."""
    rng = np.random.default_rng(161)
    share = erd_share()
    sphere = coal.Sphere(0.03)
    checked = 0
    for body in panda.bodies:
        if not isinstance(body.geometry, coal.ConvexBase):
            continue
        bvh = _hull_bvh(body.geometry)
        link = body.link.removeprefix("panda_")
        mesh = trimesh.load(share / "example-robot-data/robots/panda_description/meshes/"
                                    f"collision/{link}.stl", force="mesh")
        raw = coal.BVHModelOBBRSS()
        raw.beginModel(len(mesh.faces), len(mesh.vertices))
        raw.addVertices(np.asarray(mesh.vertices, dtype=float))
        raw.addTriangles(np.asarray(mesh.faces, dtype=np.int64))
        raw.endModel()
        centre = np.asarray(mesh.bounds).mean(axis=0)
        for _ in range(4):
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            p = centre + direction * (0.2 + 0.1 * rng.random())
            Ts = coal.Transform3s(np.eye(3), p)
            I = coal.Transform3s()
            d_cvx = coal.distance(body.geometry, I, sphere, Ts, coal.DistanceRequest(),
                                  coal.DistanceResult())
            d_bvh = coal.distance(bvh, I, sphere, Ts, coal.DistanceRequest(), coal.DistanceResult())
            d_raw = coal.distance(raw, I, sphere, Ts, coal.DistanceRequest(), coal.DistanceResult())
            assert d_cvx > 0
            assert abs(d_cvx - d_bvh) < 1e-6, (body.name, d_cvx, d_bvh)
            assert d_cvx <= d_raw + 1e-9
            checked += 1
    assert checked >= 8 * 4


@pytest.mark.parametrize("seed", [162, 163, 164])
def test_convex_mesh_gradients_match_central_differences(panda: Robot, seed: int) -> None:
    """dd/dq of every Panda body vs the table and a sphere near the hand, and of its self
    pairs, against central differences (tangent space, pin.integrate)."""
    rng = np.random.default_rng(seed)
    q = panda.random_q(rng, margin=0.05)
    kin = Kinematics(panda)
    s = kin.state(q)
    hand = s.positions[s.index(panda.hand.wrist)]
    ball = WorldObject("ball", Sphere(0.04), pose(hand + rng.normal(0, 0.05, 3)))
    model = ProximityModel(panda, [default_table(), ball], self_pairs=panda.self_pairs)
    prox = model.compute(s)
    G = np.zeros((model.size, panda.nv))
    rate = np.zeros(model.size)
    kink = np.zeros(model.size)
    d0 = model.distances(q)
    for k in range(panda.nv):
        e = np.zeros(panda.nv)
        e[k] = H
        plus = model.witnesses(pin.integrate(panda.model, q, e))
        minus = model.witnesses(pin.integrate(panda.model, q, -e))
        G[:, k] = (plus.distance - minus.distance) / (2 * H)
        # one-sided slopes that disagree: d(q) has a kink here (e.g. parallel faces of a box
        # and a hull, where the nearest feature switches), so no gradient to compare
        kink = np.maximum(kink, np.abs((plus.distance - d0) - (d0 - minus.distance)) / H)
        for a, b in ((plus.point_robot, minus.point_robot), (plus.point_other, minus.point_other)):
            rate = np.maximum(rate, np.linalg.norm(a - b, axis=1) / (2 * H))
    stable = (rate < STABLE_WITNESS_RATE) & (kink < 1e-4)
    assert stable.mean() >= 0.9
    convex = np.array([isinstance(panda.bodies[b].geometry, coal.ConvexBase) for b in prox.body])
    assert (stable & convex).sum() >= 10  # convex-mesh pairs were among those compared
    err = np.abs(G - prox.gradient).max(axis=1)
    bad = [(prox.names[i], float(err[i])) for i in np.flatnonzero(stable & (err > 1e-5))]
    assert not bad
    assert np.allclose(prox.point_other, prox.point_robot + prox.distance[:, None] * prox.normal,
                       atol=1e-8)


@pytest.mark.parametrize("name", ["panda", "panda_allegro"])
def test_preset_frames_and_pads_face_each_other(name: str) -> None:
    robot = load_robot(name)
    kin = Kinematics(robot)
    s = kin.state(robot.home)
    tips = [s.index(f) for f in robot.hand.fingertips]
    palm = s.index(robot.hand.palm_center)
    assert len(tips) == len(robot.finger_dofs)
    if name == "panda":
        # The two pads face each other across the open gripper (8 cm).
        n0, n1 = s.rotations[tips[0]][:, 2], s.rotations[tips[1]][:, 2]
        gap = s.positions[tips[1]] - s.positions[tips[0]]
        assert n0 @ n1 < -0.99 and gap @ n0 > 0.07
        # the gripper points down at home, toward the table
        assert s.rotations[palm][2, 2] < -0.99
    else:
        # The thumb is opposed: its pad faces the fingers' pads' side of the hand.
        thumb = s.positions[tips[-1]]
        fingers = s.positions[tips[:-1]].mean(axis=0)
        assert s.rotations[tips[-1]][:, 2] @ (fingers - thumb) > 0


@pytest.mark.parametrize("name", ["panda", "panda_allegro"])
def test_close_closes_every_finger_until_it_touches(name: str) -> None:
    """close() in free space: every finger reaches its close target ("limit"); around a ball
    held between the pads, every finger stops on the object."""
    robot = load_robot(name)
    free = World(robot, None, table=None).close(robot.home)
    assert free.finger_stops == tuple("limit" for _ in robot.finger_dofs) or \
        all(s in ("limit", "self") for s in free.finger_stops)
    for dofs in robot.finger_dofs:
        if free.finger_stops[robot.finger_dofs.index(dofs)] == "limit":
            assert np.allclose(free.q[list(dofs)], robot.close_target[list(dofs)])
    if name == "panda":
        s = Kinematics(robot).state(robot.home)
        mid = s.positions[[s.index(f) for f in robot.hand.fingertips]].mean(axis=0)
        ball = WorldObject("object", Sphere(0.02), pose(mid))
        held = World(robot, ball, table=None).close(robot.home)
        assert held.finger_stops == ("object", "object")
        assert all(c.observation for c in held.contacts)


def test_any_model_frame_is_a_task_frame(panda: Robot) -> None:
    """A TV may read a frame no HandSpec names (panda_link4): the problem's kinematic state
    grows to include it, with its Jacobian matching finite differences."""
    from uagrasp.taskspace import TrajectoryProblem
    from uagrasp.taskspace.tasks import PositionTarget

    prob = TrajectoryProblem(panda, panda.home, 3)
    prob.add(PositionTarget("elbow", target=(0.0, -0.3, 1.2), precision=1.0,
                            points=("panda_link4",)))
    assert "panda_link4" in prob.kinematics.frame_names
    kin = prob.kinematics
    q = panda.random_q(np.random.default_rng(165), margin=0.05)
    s = kin.state(q)
    i = s.index("panda_link4")
    J = np.zeros((3, panda.nv))
    for k in range(panda.nv):
        e = np.zeros(panda.nv)
        e[k] = H
        J[:, k] = (kin.state(pin.integrate(panda.model, q, e)).positions[i]
                   - kin.state(pin.integrate(panda.model, q, -e)).positions[i]) / (2 * H)
    assert np.abs(J - s.jacobians[i, :3]).max() < 1e-7
    with pytest.raises(InputError, match="nearest.*panda_link4"):
        prob.add(PositionTarget("bad", target=(0, 0, 0), precision=1.0, points=("panda_lnk4",)))


# --- preset files and bad input ------------------------------------------------------------
_PANDA_TOML = """
name = "my_panda"
urdf = "example-robot-data:panda_description/urdf/panda.urdf"
mimic = false
[base]
xyz = [0.0, -0.15, 0.69]
rpy = [0.0, 0.0, -1.5707963267948966]
[hand]
fingertips = ["left_tip", "right_tip"]
proximal_pads = []
palm_center = "panda_hand_tcp"
wrist = "panda_hand"
finger_joints = [["panda_finger_joint1"], ["panda_finger_joint2"]]
knuckle_joints = []
close_targets = [[0.0], [0.0]]
[[frames]]
name = "left_tip"
parent = "panda_leftfinger"
xyz = [0.0, 0.0, 0.045]
rpy = [1.5707963267948966, 0.0, 0.0]
[[frames]]
name = "right_tip"
parent = "panda_rightfinger"
xyz = [0.0, 0.0, 0.045]
rpy = [-1.5707963267948966, 0.0, 0.0]
[home]
panda_joint2 = -0.785398
panda_joint4 = -2.35619
panda_joint6 = 1.5707
panda_joint7 = 0.785398
panda_finger_joint1 = 0.04
panda_finger_joint2 = 0.04
[workspace]
table_top = 0.69
x_range = [-0.1, 0.1]
y_range = [-0.72, -0.6]
"""


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "robot.toml"
    path.write_text(text)
    return path


def test_a_toml_robot_loads(tmp_path: Path) -> None:
    preset, base = get_preset(str(_write(tmp_path, _PANDA_TOML)))
    robot = build_robot(preset, base)
    assert robot.nq == 9 and robot.hand.fingertips == ("left_tip", "right_tip")
    assert preset.scene["y_range"] == [-0.72, -0.6]


@pytest.mark.parametrize("old,new,match", [
    ('name = "left_tip"\nparent = "panda_leftfinger"',
     'name = "left_tip"\nparent = "panda_leftfingr"',
     "unknown frame 'panda_leftfingr'.*nearest.*panda_leftfinger"),
    ('palm_center = "panda_hand_tcp"', 'palm_center = "panda_hand_tc"',
     "unknown frame 'panda_hand_tc'.*nearest.*panda_hand_tcp"),
    ('[["panda_finger_joint1"]', '[["panda_fingr_joint1"]',
     "unknown joint 'panda_fingr_joint1'.*nearest.*panda_finger_joint1"),
    ("panda_joint4 = -2.35619", "panda_joint44 = -2.35619", "unknown joint 'panda_joint44'"),
    ('mimic = false', 'mimic = false\ncolour = "red"', "unknown key"),
])
def test_bad_names_in_a_robot_file_are_named_with_the_nearest(tmp_path: Path, old: str,
                                                             new: str, match: str) -> None:
    assert old in _PANDA_TOML
    with pytest.raises(InputError, match=match):
        build_robot(*get_preset(str(_write(tmp_path, _PANDA_TOML.replace(old, new)))))


def test_a_missing_mesh_file_is_named(tmp_path: Path) -> None:
    share = erd_share() / "example-robot-data/robots/panda_description/urdf/panda.urdf"
    text = share.read_text().replace("collision/link3.stl", "collision/link3_missing.stl")
    urdf = tmp_path / "panda_broken.urdf"
    urdf.write_text(text.replace("package://example-robot-data/",
                                 f"file://{erd_share() / 'example-robot-data'}/"))
    toml = _PANDA_TOML.replace('"example-robot-data:panda_description/urdf/panda.urdf"',
                               f'"{urdf.name}"')
    preset, base = get_preset(str(_write(tmp_path, toml)))
    with pytest.raises(InputError, match="link3_missing.stl"):
        build_robot(preset, base)


def test_a_home_posture_touching_itself_names_the_pair(tmp_path: Path) -> None:
    # elbow folded back (joint 4 at its limit) and the wrist turned into the upper arm
    toml = _PANDA_TOML.replace("panda_joint2 = -0.785398", "panda_joint2 = 0.0").replace(
        "panda_joint4 = -2.35619", "panda_joint4 = -3.0718").replace(
        "panda_joint6 = 1.5707", "panda_joint6 = 0.0")
    preset, base = get_preset(str(_write(tmp_path, toml)))
    with pytest.raises(InputError, match=r"home posture touches itself.*pair panda_\w+\|panda_"):
        build_robot(preset, base)


def test_a_home_posture_touching_the_table_names_the_pair(panda: Robot) -> None:
    low = default_table(top=1.2)  # above the home fingertips (z = 1.18), below the hand
    with pytest.raises(InputError, match=r"'table' intersects the robot's home posture \(pair "):
        World(panda, None, table=low)


def test_unknown_preset_lists_the_nearest() -> None:
    with pytest.raises(InputError, match="nearest.*panda"):
        get_preset("pand")


def test_preset_mapping_rejects_bad_vectors() -> None:
    with pytest.raises(InputError, match="base.xyz"):
        preset_from_mapping({"name": "x", "urdf": "x.urdf", "hand": {}, "base": {"xyz": [0, 1]}})
