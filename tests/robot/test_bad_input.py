"""Every bad input raises uagrasp.errors.InputError with a message naming the input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from robot_helpers import frame_pose

from uagrasp.checks import check_closed_mesh
from uagrasp.errors import InputError
from uagrasp.robot import (
    Box,
    ContactSensor,
    HandSpec,
    Kinematics,
    MeshShape,
    Robot,
    Sphere,
    World,
    WorldObject,
    default_urdf_path,
    pose,
)


def _urdf(tmp_path: Path, text: str, name: str = "robot.urdf") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# --- URDF ----------------------------------------------------------------------------------
def test_missing_urdf(tmp_path: Path) -> None:
    path = tmp_path / "nowhere.urdf"
    with pytest.raises(InputError, match="not found.*nowhere.urdf"):
        Robot(path)


def test_invalid_xml(tmp_path: Path) -> None:
    text = default_urdf_path().read_text()[:-200]  # truncated
    path = _urdf(tmp_path, text, "truncated.urdf")
    with pytest.raises(InputError, match="malformed URDF.*truncated.urdf"):
        Robot(path)


@pytest.mark.parametrize("text,what", [
    ("<robot name='x'></robot>", "malformed URDF"),  # no links
    ("<foo/>", "root element is <foo>"),
    ("", "malformed URDF"),
])
def test_not_a_robot_description(tmp_path: Path, text: str, what: str) -> None:
    with pytest.raises(InputError, match=what):
        Robot(_urdf(tmp_path, text, "bad.urdf"))


def test_urdf_that_pinocchio_rejects(tmp_path: Path) -> None:
    text = default_urdf_path().read_text().replace(
        '<parent link="m8"/><child link="m9"/>', '<parent link="nolink"/><child link="m9"/>')
    with pytest.raises(InputError, match="broken.urdf"):
        Robot(_urdf(tmp_path, text, "broken.urdf"))
    text = default_urdf_path().read_text().replace('<mimic joint="sdh_f1_knuckle"',
                                                   '<mimic joint="no_such_joint"')
    with pytest.raises(InputError, match="mimic"):
        Robot(_urdf(tmp_path, text, "mimic.urdf"))


def test_capsule_element_is_rejected_not_silently_dropped(tmp_path: Path) -> None:
    old = '<cylinder radius="0.013" length="0.0865"/>'
    text = default_urdf_path().read_text().replace(old, '<capsule radius="0.013" length="0.0865"/>',
                                                   1)
    with pytest.raises(InputError, match=r"sdh_f1_proximal_link.*<capsule>"):
        Robot(_urdf(tmp_path, text))


# --- hand spec -----------------------------------------------------------------------------
@pytest.mark.parametrize("field,value,name", [
    ("fingertips", ("f1_tip", "f2_tip", "no_tip"), "no_tip"),
    ("proximal_pads", ("f1_proximal_pad", "pad_x", "thumb_proximal_pad"), "pad_x"),
    ("palm_center", "hand_centre", "hand_centre"),
    ("wrist", "wristt", "wristt"),
])
def test_unknown_frame_in_hand_spec(field: str, value, name: str) -> None:
    with pytest.raises(InputError, match=f"unknown frame '{name}'"):
        Robot(hand=HandSpec(**{field: value}))


@pytest.mark.parametrize("field,value,name", [
    ("finger_joints", (("sdh_f1_proximal", "f1_middle"),), "f1_middle"),
    ("knuckle_joints", ("knuckle",), "knuckle"),
])
def test_unknown_joint_in_hand_spec(field: str, value, name: str) -> None:
    with pytest.raises(InputError, match=f"unknown joint '{name}'"):
        Robot(hand=HandSpec(**{field: value}))


def test_mimic_joint_cannot_be_a_finger_joint() -> None:
    with pytest.raises(InputError, match="sdh_f2_knuckle"):
        Robot(hand=HandSpec(knuckle_joints=("sdh_f2_knuckle",)))


def test_hand_spec_from_mapping() -> None:
    spec = HandSpec.from_mapping({"fingertips": ["f1_tip", "f2_tip", "thumb_tip"],
                                  "finger_joints": [["sdh_f1_proximal"], ["sdh_f2_proximal"],
                                                    ["sdh_thumb_proximal"]]})
    assert spec.finger_joints == (("sdh_f1_proximal",), ("sdh_f2_proximal",),
                                  ("sdh_thumb_proximal",))
    assert Robot(hand=spec).finger_dofs[0] == (Robot().joint_dof("sdh_f1_proximal"),)
    with pytest.raises(InputError, match=r"unknown key\(s\) \['fingertip'\]"):
        HandSpec.from_mapping({"fingertip": ["f1_tip"]})
    # A bare string is not a list of names (it would split into letters).
    with pytest.raises(InputError, match="fingertips"):
        HandSpec.from_mapping({"fingertips": "f1_tip"})
    with pytest.raises(InputError, match="finger_joints"):
        HandSpec.from_mapping({"finger_joints": ["sdh_f1_proximal", "sdh_f1_distal"]})
    with pytest.raises(InputError, match="knuckle_joints"):
        HandSpec.from_mapping({"knuckle_joints": 3})


# --- meshes --------------------------------------------------------------------------------
def test_open_mesh_is_rejected(tmp_path: Path) -> None:
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    open_box = trimesh.Trimesh(box.vertices, box.faces[1:], process=False)
    with pytest.raises(InputError, match="open box.*not a closed surface"):
        MeshShape(open_box, "open box")
    path = tmp_path / "open.stl"
    open_box.export(path)
    with pytest.raises(InputError, match="open.stl"):
        MeshShape.from_file(path)
    with pytest.raises(InputError, match="missing.stl"):
        MeshShape.from_file(tmp_path / "missing.stl")
    bad = box.copy()
    bad.vertices[0, 0] = np.nan
    with pytest.raises(InputError, match="nan box.*non-finite"):
        check_closed_mesh(bad, "nan box")


def test_bad_shape_sizes() -> None:
    with pytest.raises(InputError, match="sphere radius"):
        Sphere(-0.01)
    with pytest.raises(InputError, match="box size"):
        Box((0.1, float("nan"), 0.1))
    with pytest.raises(InputError, match="not orthonormal"):
        WorldObject("object", Sphere(0.1), np.diag([2.0, 1.0, 1.0, 1.0]))


# --- configurations and trajectories -------------------------------------------------------
def test_non_finite_and_out_of_limit_configurations(robot: Robot, kin: Kinematics) -> None:
    q = robot.home.copy()
    q[3] = np.nan
    with pytest.raises(InputError, match="q: 1 non-finite"):
        kin.state(q)
    q = robot.home.copy()
    q[robot.joint_dof("j3")] = 0.5  # upper limit 0.2
    with pytest.raises(InputError, match="'j3' = 0.5 rad is outside its limits"):
        kin.state(q)
    with pytest.raises(InputError, match=r"q: expected shape \(14\), got \(13,\)"):
        kin.state(np.zeros(13))
    with pytest.raises(InputError, match="home"):
        Robot(home=np.full(14, 3.0))
    with pytest.raises(InputError, match="'palm' is not a task frame"):
        kin.state(robot.home).index("palm")


def test_bad_trajectories(robot: Robot) -> None:
    world = World(robot, None)
    Q = np.linspace(robot.home, robot.home + 0.1, 4)
    bad = Q.copy()
    bad[2, robot.joint_dof("sdh_f1_knuckle")] = -0.5
    with pytest.raises(InputError, match="trajectory knot 2: joint 'sdh_f1_knuckle'"):
        world.play(bad)
    bad = Q.copy()
    bad[1, 0] = np.inf
    with pytest.raises(InputError, match="trajectory: 1 non-finite"):
        world.play(bad)
    with pytest.raises(InputError, match="trajectory: expected shape"):
        world.play(Q[:, :7])
    with pytest.raises(InputError, match="at least one knot"):
        world.play(Q[:0])
    q = robot.home.copy()
    q[0] = np.nan
    with pytest.raises(InputError, match="close start configuration"):
        world.close(q)


def test_noisy_sensor_without_generator(robot: Robot) -> None:
    world = World(robot, None)
    noisy = ContactSensor(point_noise_std=0.001)
    Q = np.array([robot.home, robot.home])  # no contact at all: still refused up front
    with pytest.raises(InputError, match="Generator"):
        world.play(Q, sensor=noisy)
    with pytest.raises(InputError, match="Generator"):
        world.close(robot.home, sensor=noisy)
    with pytest.raises(InputError, match="point_noise_std"):
        ContactSensor(point_noise_std=-1.0)
    assert world.play(Q, sensor=ContactSensor()).contacts == ()  # exact sensing needs no rng


# --- worlds --------------------------------------------------------------------------------
def test_object_intersecting_the_table(robot: Robot) -> None:
    sphere = Sphere(0.05)
    World(robot, WorldObject("object", sphere, pose([0.2, -0.9, 0.69 + 0.05])))  # resting: fine
    with pytest.raises(InputError, match="intersects the table.*penetration 10.0 mm"):
        World(robot, WorldObject("object", sphere, pose([0.2, -0.9, 0.69 + 0.04])))


def test_object_intersecting_the_home_posture(robot: Robot, kin: Kinematics) -> None:
    center, _ = frame_pose(kin, robot.home, "palm_center")
    with pytest.raises(InputError, match="'object' intersects the robot's home posture"):
        World(robot, WorldObject("object", Sphere(0.03), pose(center)))
    with pytest.raises(InputError, match="'table' intersects the robot's home posture"):
        World(robot, None, table=WorldObject("table", Box((1.0, 1.0, 0.05)), pose(center)))


def test_bad_contact_tolerance(robot: Robot) -> None:
    with pytest.raises(InputError, match="contact_tolerance"):
        World(robot, None, contact_tolerance=0.0)
