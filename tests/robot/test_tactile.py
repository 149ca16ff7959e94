"""What the hand senses of a contact (issue 33, robot.tactile): pads, the wrist's wrench, sweeps.

Every contact here is built by hand on the real robots (Pinocchio/coal, no mocks): its point
and normal are placed in a pad's frame (``framesForwardKinematics`` at the contact's
configuration) or on a body's known surface, computed here independently of the code under
test (capsule axes, box faces), so that a reading can be compared with what it should be.
"""

from __future__ import annotations

import dataclasses
import itertools

import coal
import numpy as np
import pinocchio as pin
import pytest

from uagrasp.errors import InputError
from uagrasp.robot.model import SDH_PADS, HandSpec, Robot
from uagrasp.robot.presets import load_robot
from uagrasp.robot.sim import Contact
from uagrasp.robot.tactile import (
    PadModel,
    Skin,
    WrenchModel,
    localise,
    robot_pads,
    swept_points,
)

EXACT = PadModel(point_noise_std=0.0, normal_noise_std=0.0)
QUIET = WrenchModel(force_noise_std=0.0, torque_noise_std=0.0)
SDH_CAPSULE_RADIUS = 0.013


# --- helpers ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sdh() -> Robot:
    return load_robot("schunk_sdh")


@pytest.fixture(scope="module")
def q_sdh(sdh: Robot) -> np.ndarray:
    """A configuration away from zero: the arm bent, the knuckle turned, every finger flexed."""
    q = np.clip(np.array([0.3, -0.7, 0.2, -0.9, 0.4, -0.6, 0.5, 0.6,
                          0.3, 0.5, 0.25, 0.45, 0.35, 0.55]), sdh.lower, sdh.upper)
    return sdh.check_q(q)


def frame(robot: Robot, q: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Rotation (3, 3) and translation (3,) of a named frame at q, world."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    M = data.oMf[robot.model.getFrameId(name)]
    return np.array(M.rotation), np.array(M.translation)


def body_pose(robot: Robot, q: np.ndarray, body: str) -> np.ndarray:
    """A body's geometry pose (4, 4), world."""
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    b = robot.bodies[robot.body_index(body)]
    return np.array(data.oMi[b.joint_id].homogeneous) @ b.placement


def contact(body: str, q: np.ndarray | None, point: np.ndarray, normal: np.ndarray,
            sensed_point: np.ndarray | None = None) -> Contact:
    """An object contact of ``body`` at q: the object's true point and outward normal."""
    point, normal = np.asarray(point, float), np.asarray(normal, float)
    normal = normal / np.linalg.norm(normal)
    sensed = point if sensed_point is None else np.asarray(sensed_point, float)
    return Contact(sensed, normal.copy(), point.copy(), normal.copy(), body, "object", "close",
                   1.0, 0.0, True, None if q is None else np.array(q))


def body_on_joint(robot: Robot, joint_id: int) -> str:
    return next(b.name for b in robot.bodies if b.joint_id == joint_id)


def pad_contact(robot: Robot, q: np.ndarray, pad_name: str, u: tuple[float, float, float],
                normal_in_pad: tuple[float, float, float] = (0.0, 0.0, -1.0)) -> Contact:
    """A contact at u (pad frame) whose object normal is ``normal_in_pad`` (pad frame)."""
    pad = next(p for p in robot_pads(robot) if p.name == pad_name)
    R, t = frame(robot, q, pad_name)
    return contact(body_on_joint(robot, pad.joint_id), q, t + R @ np.asarray(u),
                   R @ np.asarray(normal_in_pad))


def capsule_point(robot: Robot, q: np.ndarray, body: str, along: float, angle: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """A point on a capsule's cylindrical surface (``along`` in [0, 1] of its axis, ``angle``
    about it) and the body's outward normal there, world."""
    T = body_pose(robot, q, body)
    b = robot.bodies[robot.body_index(body)]
    half = float(b.geometry.halfLength)
    axis_pt = T[:3, :3] @ np.array([0.0, 0.0, (2 * along - 1) * half]) + T[:3, 3]
    out = T[:3, :3] @ np.array([np.cos(angle), np.sin(angle), 0.0])
    return axis_pt + b.radius * out, out


def surface_distance(robot: Robot, q: np.ndarray, body: str, p: np.ndarray) -> float:
    """Signed distance of p from the body's surface (coal), m."""
    b = robot.bodies[robot.body_index(body)]
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    req.enable_signed_distance = True
    Tp = np.eye(4)
    Tp[:3, 3] = p
    return float(coal.distance(b.geometry, tf(body_pose(robot, q, body)), coal.Sphere(1e-9),
                               tf(Tp), req, res))


def tf(T: np.ndarray) -> coal.Transform3s:
    return coal.Transform3s(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


def rotate(v: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    return np.asarray(pin.exp3(np.asarray(axis, float) * angle)) @ v


# --- robot_pads and HandSpec.pads -------------------------------------------------------------
def test_the_sdh_has_its_six_pads_each_on_its_phalanx(sdh: Robot) -> None:
    pads = robot_pads(sdh)
    assert [(p.name, *p.half) for p in pads] == [tuple(p) for p in SDH_PADS]
    joint = {"f1_tip": "sdh_f1_distal", "f2_tip": "sdh_f2_distal",
             "thumb_tip": "sdh_thumb_distal", "f1_proximal_pad": "sdh_f1_proximal",
             "f2_proximal_pad": "sdh_f2_proximal", "thumb_proximal_pad": "sdh_thumb_proximal"}
    for pad in pads:
        assert sdh.model.names[pad.joint_id] == joint[pad.name]
        assert pad.frame_id == sdh.model.getFrameId(pad.name)
        assert pad.joint_id == sdh.model.frames[pad.frame_id].parentJoint
        # the joint carries that phalanx's capsule
        link = [b.link for b in sdh.bodies if b.joint_id == pad.joint_id]
        assert link == [joint[pad.name] + "_link"]


def test_panda_has_two_pads_and_allegro_four(panda: Robot, allegro: Robot) -> None:
    p = robot_pads(panda)
    assert [(x.name, x.half) for x in p] == [("left_pad", (0.009, 0.02)),
                                             ("right_pad", (0.009, 0.02))]
    assert [panda.model.names[x.joint_id] for x in p] == ["panda_finger_joint1",
                                                          "panda_finger_joint2"]
    a = robot_pads(allegro)
    assert [x.name for x in a] == ["index_tip", "middle_tip", "ring_tip", "thumb_tip"]
    assert all(x.half == (0.012, 0.012) for x in a)
    assert [allegro.model.names[x.joint_id] for x in a] == ["joint_3.0", "joint_7.0",
                                                            "joint_11.0", "joint_15.0"]


def test_an_unknown_pad_frame_raises_naming_it(sdh: Robot) -> None:
    hand = HandSpec(pads=(("f1_tip", 0.02, 0.01), ("f1_tipp", 0.02, 0.01)))
    other = Robot(sdh.urdf_path, hand=hand, models=(sdh.model, sdh.geometry))
    with pytest.raises(InputError, match="'f1_tipp'") as err:
        robot_pads(other)
    assert "f1_tip" in str(err.value).split("nearest", 1)[1]  # the nearest is suggested
    with pytest.raises(InputError, match="'f1_tipp'"):
        Skin(other, ("pads",))


def test_a_hand_without_pads_cannot_sense_with_pads(sdh: Robot) -> None:
    bare = Robot(sdh.urdf_path, hand=HandSpec(pads=()), models=(sdh.model, sdh.geometry))
    assert robot_pads(bare) == ()
    with pytest.raises(InputError, match="no pads"):
        Skin(bare, ("pads",))
    assert Skin(bare, ("body",)).everywhere  # the other models do not need pads


@pytest.mark.parametrize("pads", [
    (("f1_tip", 0.0, 0.01),),
    (("f1_tip", 0.02, -0.01),),
    (("f1_tip", float("nan"), 0.01),),
    (("f1_tip", 0.02, float("inf")),),
    (("f1_tip", 0.02),),
    (("f1_tip", 0.02, 0.01, 0.01),),
    (("f1_tip", "wide", 0.01),),
    (0.02,),
    "f1_tip",
], ids=["zero", "negative", "nan", "inf", "pair", "quadruple", "text", "number", "string"])
def test_handspec_rejects_malformed_pads(pads: object) -> None:
    with pytest.raises(InputError, match="pad"):
        HandSpec(pads=pads)
    with pytest.raises(InputError, match="pad"):
        HandSpec.from_mapping({"pads": pads})


def test_handspec_normalises_pads_from_a_mapping() -> None:
    hand = HandSpec.from_mapping({"pads": [["f1_tip", 1, "0.01"]]})
    assert hand.pads == (("f1_tip", 1.0, 0.01),) and hand.pad_patches == hand.pads


def test_other_fingertips_without_pads_get_default_pads_at_their_frames(panda: Robot) -> None:
    hand = HandSpec.from_mapping({"fingertips": ["left_tip", "right_tip"],
                                  "proximal_pads": ["left_pad", "right_pad"],
                                  "palm_center": "gripper_center", "wrist": "panda_hand",
                                  "finger_joints": [["panda_finger_joint1"],
                                                    ["panda_finger_joint2"]],
                                  "knuckle_joints": [],
                                  "close_targets": [[0.0], [0.0]]})
    assert hand.pads is None
    assert hand.pad_patches == tuple((f, 0.01, 0.01) for f in
                                     ("left_tip", "right_tip", "left_pad", "right_pad"))
    # only one of the two lists given: the default pads sit at both lists' frames
    only_tips = HandSpec.from_mapping({"fingertips": ["a", "b"]})
    assert [p[0] for p in only_tips.pad_patches] == ["a", "b", *HandSpec().proximal_pads]
    assert all(p[1:] == (0.01, 0.01) for p in only_tips.pad_patches)
    # pads given with them are kept; a mapping of other keys keeps the SDH's pads
    given = HandSpec.from_mapping({"fingertips": ["a"], "pads": [["a", 0.03, 0.02]]})
    assert given.pad_patches == (("a", 0.03, 0.02),)
    assert HandSpec.from_mapping({"wrist": "wrist"}).pad_patches == SDH_PADS
    # and on the real Panda those default pads are found, on the fingers' joints
    robot = Robot(panda.urdf_path, hand=hand, models=(panda.model, panda.geometry))
    pads = robot_pads(robot)
    assert [(p.name, p.half) for p in pads] == [(f, (0.01, 0.01)) for f in
                                                ("left_tip", "right_tip", "left_pad",
                                                 "right_pad")]
    assert [robot.model.names[p.joint_id] for p in pads] == [
        "panda_finger_joint1", "panda_finger_joint2"] * 2


# --- Skin("pads") ------------------------------------------------------------------------------
def _taxel(u: float, pitch: float) -> float:
    """The centre of the taxel holding u: the odd multiple of pitch / 2 nearest u."""
    k = np.round((u / (pitch / 2) - 1) / 2)
    return float((2 * k + 1) * pitch / 2)


@pytest.mark.parametrize("pad_name", [p[0] for p in SDH_PADS])
@pytest.mark.parametrize("u", [(0.0004, -0.0003, 0.0), (-0.0121, 0.0052, 0.0008),
                               (0.0169, -0.0079, -0.0005)])
def test_a_pad_reads_a_contact_on_it_at_the_taxels_centre(sdh: Robot, q_sdh: np.ndarray,
                                                          pad_name: str, u: tuple) -> None:
    skin = Skin(sdh, ("pads",), EXACT)
    R, t = frame(sdh, q_sdh, pad_name)
    c = pad_contact(sdh, q_sdh, pad_name, u)
    reading = skin.read(c, np.random.default_rng(0))
    assert reading is not None and reading.sensor == pad_name
    v = R.T @ (reading.point - t)
    p = EXACT.pitch
    for j in (0, 1):
        assert abs(v[j] / (p / 2) - np.round(v[j] / (p / 2))) < 1e-9
        assert int(np.round(v[j] / (p / 2))) % 2 == 1  # an odd multiple of pitch / 2
        assert abs(v[j] - u[j]) <= p / 2 + 1e-12
        assert v[j] == pytest.approx(_taxel(u[j], p), abs=1e-12)
    assert v[2] == pytest.approx(u[2], abs=1e-12)  # the out-of-plane coordinate is kept
    np.testing.assert_allclose(reading.normal, -R[:, 2], atol=1e-12)
    # the reading is exact without a generator too
    again = skin.read(c, None)
    assert again is not None
    np.testing.assert_array_equal(again.point, reading.point)


def test_a_coarser_pitch_reads_coarser(sdh: Robot, q_sdh: np.ndarray) -> None:
    coarse = Skin(sdh, ("pads",), PadModel(pitch=0.01, point_noise_std=0.0, normal_noise_std=0.0))
    R, t = frame(sdh, q_sdh, "f2_proximal_pad")
    reading = coarse.read(pad_contact(sdh, q_sdh, "f2_proximal_pad", (0.0121, -0.0031, 0.0)),
                          None)
    assert reading is not None
    np.testing.assert_allclose((R.T @ (reading.point - t))[:2], [0.015, -0.005], atol=1e-12)


def test_a_reading_at_the_patchs_edge_stays_on_the_patch(sdh: Robot, q_sdh: np.ndarray
                                                          ) -> None:
    """The distal pad's 44 mm is not a whole number of 3.4 mm taxels: the outer taxel's centre
    (22.1 mm) is clipped to the patch's edge (22 mm)."""
    skin = Skin(sdh, ("pads",), EXACT)
    hx, hy = dict((p[0], p[1:]) for p in SDH_PADS)["f1_tip"]
    R, t = frame(sdh, q_sdh, "f1_tip")
    for u in ((hx - 5e-4, 0.0, 0.0), (-hx + 5e-4, -hy + 5e-4, 0.0)):
        reading = skin.read(pad_contact(sdh, q_sdh, "f1_tip", u), None)
        assert reading is not None
        v = R.T @ (reading.point - t)
        assert abs(v[0]) == pytest.approx(hx, abs=1e-12)
        assert abs(v[0] - u[0]) <= EXACT.pitch / 2 and abs(v[1]) <= hy + 1e-12


def test_what_a_pad_does_not_read(sdh: Robot, q_sdh: np.ndarray) -> None:
    skin = Skin(sdh, ("pads",), EXACT)
    rng = np.random.default_rng(0)
    hx, hy = dict((p[0], p[1:]) for p in SDH_PADS)["f1_proximal_pad"]
    read = lambda c: skin.read(c, rng)  # noqa: E731
    # on the patch: read (the control case)
    assert read(pad_contact(sdh, q_sdh, "f1_proximal_pad", (hx - 1e-3, hy - 1e-3, 0))) is not None
    # outside the patch, along either axis
    assert read(pad_contact(sdh, q_sdh, "f1_proximal_pad", (hx + 1e-3, 0, 0))) is None
    assert read(pad_contact(sdh, q_sdh, "f1_proximal_pad", (-hx - 1e-3, 0, 0))) is None
    assert read(pad_contact(sdh, q_sdh, "f1_proximal_pad", (0, hy + 1e-3, 0))) is None
    # on the back of the phalanx: behind the pad, the object's normal along the pad's +z
    back = pad_contact(sdh, q_sdh, "f1_proximal_pad", (0, 0, -2 * SDH_CAPSULE_RADIUS - 1e-3),
                       (0.0, 0.0, 1.0))
    assert read(back) is None
    # the object's normal tilted from the pad's: read within max_angle, not beyond
    for deg, seen in ((55.0, True), (59.0, True), (61.0, False), (80.0, False)):
        n = rotate(np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]), np.radians(deg))
        c = pad_contact(sdh, q_sdh, "f1_proximal_pad", (0.001, 0.001, 0.0), tuple(n))
        reading = read(c)
        assert (reading is not None) is seen, deg
        if reading is not None:  # the pad face's normal, not the object's
            face = -frame(sdh, q_sdh, "f1_proximal_pad")[0][:, 2]
            np.testing.assert_allclose(reading.normal, face, atol=1e-12)
    narrow = Skin(sdh, ("pads",), PadModel(max_angle=20.0, point_noise_std=0.0,
                                           normal_noise_std=0.0))
    n25 = rotate(np.array([0.0, 0.0, -1.0]), np.array([0.0, 1.0, 0.0]), np.radians(25.0))
    assert narrow.read(pad_contact(sdh, q_sdh, "f1_proximal_pad", (0, 0, 0), tuple(n25)),
                       None) is None
    # on bodies without a pad: the palm, an arm link; the pad's place seen from another body
    R, t = frame(sdh, q_sdh, "f1_proximal_pad")
    assert read(contact("sdh_palm_0", q_sdh, t, -R[:, 2])) is None
    assert read(contact("m5_0", q_sdh, t, -R[:, 2])) is None
    assert read(contact("sdh_f2_proximal_link_0", q_sdh, t, -R[:, 2])) is None


def test_a_pad_reads_where_its_phalanx_is_at_the_contacts_configuration(
        sdh: Robot, q_sdh: np.ndarray) -> None:
    """The contact's configuration places the pads: the same point at another one is off."""
    skin = Skin(sdh, ("pads",), EXACT)
    c = pad_contact(sdh, q_sdh, "thumb_tip", (0.0, 0.0, 0.0))
    moved = q_sdh.copy()
    moved[sdh.joint_dof("j1")] += 0.3  # the whole hand ~ 0.2 m away
    elsewhere = Contact(c.point, c.normal, c.true_point, c.true_normal, c.body, c.other,
                        c.phase, c.time, c.distance, c.observation, moved)
    assert skin.read(c, None) is not None
    assert skin.read(elsewhere, None) is None
    without = Contact(c.point, c.normal, c.true_point, c.true_normal, c.body, c.other,
                      c.phase, c.time, c.distance, c.observation, None)
    with pytest.raises(InputError, match="configuration"):
        skin.read(without, None)


@pytest.mark.parametrize("name", ["panda", "allegro"])
def test_panda_and_allegro_pads_read_a_contact_at_their_centre(
        name: str, request: pytest.FixtureRequest) -> None:
    robot = request.getfixturevalue(name)  # the session's presets (tests/robot/conftest.py)
    q = robot.home
    skin = Skin(robot, ("pads",), EXACT)
    for pad in robot_pads(robot):
        R, t = frame(robot, q, pad.name)
        reading = skin.read(pad_contact(robot, q, pad.name, (0.0002, -0.0002, 0.0)), None)
        assert reading is not None and reading.sensor == pad.name
        np.testing.assert_allclose(reading.normal, -R[:, 2], atol=1e-12)
        v = R.T @ (reading.point - t)
        np.testing.assert_allclose(np.abs(v), [EXACT.pitch / 2, EXACT.pitch / 2, 0.0],
                                   atol=1e-12)
        # facing away from the pad: not read
        assert skin.read(pad_contact(robot, q, pad.name, (0, 0, 0), (0, 0, 1.0)), None) is None
    palm = next(b for b in robot.bodies if b.finger < 0 and b.joint_id > 0)
    T = body_pose(robot, q, palm.name)
    assert skin.read(contact(palm.name, q, T[:3, 3], -T[:3, 2]), None) is None


def test_noisy_pad_readings_are_drawn_from_the_rng(sdh: Robot, q_sdh: np.ndarray) -> None:
    model = PadModel(point_noise_std=5e-4, normal_noise_std=0.02)
    skin = Skin(sdh, ("pads",), model)
    R, _ = frame(sdh, q_sdh, "f2_tip")
    c = pad_contact(sdh, q_sdh, "f2_tip", (0.0051, 0.0017, 0.0))
    exact = Skin(sdh, ("pads",), EXACT).read(c, None)
    a = skin.read(c, np.random.default_rng(7))
    b = skin.read(c, np.random.default_rng(7))
    other = skin.read(c, np.random.default_rng(8))
    assert a is not None and b is not None and other is not None and exact is not None
    np.testing.assert_array_equal(a.point, b.point)
    np.testing.assert_array_equal(a.normal, b.normal)
    assert not np.array_equal(a.point, other.point)
    assert not np.array_equal(a.point, exact.point)
    rng = np.random.default_rng(1)
    draws = [skin.read(c, rng) for _ in range(400)]
    assert all(d is not None and d.sensor == "f2_tip" for d in draws)
    err = np.array([d.point for d in draws]) - exact.point
    assert np.all(np.abs(err.mean(axis=0)) < 4 * 5e-4 / np.sqrt(len(draws)) + 1e-12)
    np.testing.assert_allclose(err.std(axis=0), 5e-4, rtol=0.2)
    normals = np.array([d.normal for d in draws])
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-12)
    tangential = normals @ R[:, :2]  # the components off the pad face's normal
    np.testing.assert_allclose(tangential.std(axis=0), 0.02, rtol=0.2)
    assert np.all(normals @ -R[:, 2] > 0.99)


# --- Skin("body") and links ------------------------------------------------------------------
def test_body_reads_the_contacts_own_point_without_drawing(sdh: Robot, q_sdh: np.ndarray
                                                            ) -> None:
    skin = Skin(sdh, ("body",))
    assert skin.everywhere
    rng = np.random.default_rng(3)
    before = rng.bit_generator.state
    p, n = capsule_point(sdh, q_sdh, "m5_0", 0.5, 1.0)
    sensed = p + np.array([1e-3, -2e-3, 5e-4])
    for c in (contact("m5_0", q_sdh, p, -n, sensed),
              pad_contact(sdh, q_sdh, "f1_tip", (0.003, 0.0, 0.0)),
              contact("sdh_palm_0", None, p, -n, sensed)):  # no configuration needed
        reading = skin.read(c, rng)
        assert reading is not None
        assert reading.point is c.point and reading.normal is c.normal  # the loop's reading
        assert reading.sensor == sdh.bodies[sdh.body_index(c.body)].link
    assert rng.bit_generator.state == before


def test_a_list_of_links_reads_their_contacts_only(sdh: Robot, q_sdh: np.ndarray) -> None:
    skin = Skin(sdh, ["sdh_palm", "sdh_f1_distal_link"])
    assert not skin.everywhere and skin.pads == ()
    rng = np.random.default_rng(3)
    before = rng.bit_generator.state
    T = body_pose(sdh, q_sdh, "sdh_palm_0")
    palm = skin.read(contact("sdh_palm_0", q_sdh, T[:3, 3], T[:3, 2]), rng)
    assert palm is not None and palm.sensor == "sdh_palm"
    np.testing.assert_array_equal(palm.point, T[:3, 3])
    # anywhere on the listed link, facing any way: its back too
    p, n = capsule_point(sdh, q_sdh, "sdh_f1_distal_link_0", 0.3, 2.0)
    back = skin.read(contact("sdh_f1_distal_link_0", q_sdh, p, n), rng)
    assert back is not None and back.sensor == "sdh_f1_distal_link"
    # other links read nothing, their pads neither
    assert skin.read(pad_contact(sdh, q_sdh, "f2_tip", (0.0, 0.0, 0.0)), rng) is None
    assert skin.read(pad_contact(sdh, q_sdh, "f1_proximal_pad", (0.0, 0.0, 0.0)), rng) is None
    assert skin.read(contact("m5_0", q_sdh, p, n), rng) is None
    assert rng.bit_generator.state == before


@pytest.mark.parametrize("bad, nearest", [("sdh_plam", "sdh_palm"),
                                          ("sdh_f1_distal", "sdh_f1_distal_link"),
                                          ("f1_tip", None)])
def test_an_unknown_link_raises_naming_it_and_the_nearest(sdh: Robot, bad: str,
                                                          nearest: str | None) -> None:
    with pytest.raises(InputError, match=f"'{bad}'") as err:
        Skin(sdh, ["sdh_palm", bad])
    assert "nearest" in str(err.value)
    if nearest is not None:
        assert f"'{nearest}'" in str(err.value).split("nearest", 1)[1]


# --- localise ----------------------------------------------------------------------------------
def _sdh_surface_cases(sdh: Robot, q: np.ndarray) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(body, point on its surface, the body's outward normal there): two finger capsules and
    two faces of the palm's box (bodies the wrist's sensor carries)."""
    cases = [("sdh_f2_proximal_link_0", *capsule_point(sdh, q, "sdh_f2_proximal_link_0", 0.4,
                                                       0.3)),
             ("sdh_thumb_distal_link_0", *capsule_point(sdh, q, "sdh_thumb_distal_link_0",
                                                        0.7, -2.0))]
    T = body_pose(sdh, q, "sdh_palm_0")
    half = np.asarray(sdh.bodies[sdh.body_index("sdh_palm_0")].geometry.halfSide)
    for axis, sign, offset in ((0, 1.0, (0.0, 0.3, 0.2)), (2, -1.0, (0.25, -0.4, 0.0))):
        local = np.asarray(offset) * half
        local[axis] = sign * half[axis]
        out = np.zeros(3)
        out[axis] = sign
        cases.append(("sdh_palm_0", T[:3, :3] @ local + T[:3, 3], T[:3, :3] @ out))
    return cases


def test_localise_without_noise_finds_the_true_point_and_normal(sdh: Robot, q_sdh: np.ndarray
                                                                ) -> None:
    for body, p, out in _sdh_surface_cases(sdh, q_sdh):
        assert abs(surface_distance(sdh, q_sdh, body, p)) < 1e-8  # the case is on the surface
        c = contact(body, q_sdh, p, -out)  # the object's normal points into the body
        for rng in (np.random.default_rng(0), None):
            found = localise(sdh, c, QUIET, rng)
            assert found is not None, body
            np.testing.assert_allclose(found[0], p, atol=1e-4, err_msg=body)
            np.testing.assert_allclose(found[1], -out, atol=1e-12, err_msg=body)


def test_localise_without_noise_on_a_convex_hull(panda: Robot) -> None:
    """The Panda's hand housing (a mesh's convex hull): its surface point found by coal from
    outside."""
    q = panda.home
    name = "panda_hand_0"
    b = panda.bodies[panda.body_index(name)]
    T = body_pose(panda, q, name)
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    for direction in ([1.0, 0.2, 0.1], [-0.3, 1.0, -0.5], [0.1, -0.2, -1.0]):
        outside = T[:3, 3] + 0.5 * np.asarray(direction) / np.linalg.norm(direction)
        Tp = np.eye(4)
        Tp[:3, 3] = outside
        res.clear()
        coal.distance(b.geometry, tf(T), coal.Sphere(1e-9), tf(Tp), req, res)
        p = np.array(res.getNearestPoint1())
        out = (outside - p) / np.linalg.norm(outside - p)
        found = localise(panda, contact(name, q, p, -out), QUIET, None)
        assert found is not None
        np.testing.assert_allclose(found[0], p, atol=1e-4)
        np.testing.assert_allclose(found[1], -out, atol=1e-12)


def test_localise_with_noise_errs_by_the_sensors_order(sdh: Robot, q_sdh: np.ndarray) -> None:
    body = "sdh_f2_proximal_link_0"
    p, out = capsule_point(sdh, q_sdh, body, 0.5, 0.0)
    c = contact(body, q_sdh, p, -out)
    _, w = frame(sdh, q_sdh, sdh.hand.wrist)
    lever = float(np.linalg.norm(p - w))
    model = WrenchModel()  # 5 N, 0.1 N, 0.005 N m
    per_axis = np.hypot(model.torque_noise_std / model.force,
                        model.force_noise_std / model.force * lever)
    expected = per_axis * np.sqrt(2 * np.log(2))  # the median of a 2-D Gaussian's length
    rng = np.random.default_rng(5)
    found = [localise(sdh, c, model, rng) for _ in range(300)]
    hits = [f for f in found if f is not None]
    assert len(hits) >= 0.9 * len(found)
    points = np.array([h[0] for h in hits])
    errors = np.linalg.norm(points - p, axis=1)
    assert 0.3 * expected < np.median(errors) < 3.0 * expected
    # every point found is on the link's surface, where the line of action enters it
    assert max(abs(surface_distance(sdh, q_sdh, body, x)) for x in points[:50]) < 1e-4
    # the normal is the measured force's direction: off by ~ force noise / force
    angles = np.arccos(np.clip(np.array([h[1] for h in hits]) @ -out, -1, 1))
    assert 0.3 * 0.02 < np.median(angles) < 3.0 * 0.02
    # a noisier sensor errs more; the same seed gives the same point
    noisy = WrenchModel(force_noise_std=0.1, torque_noise_std=0.05)
    r2 = np.random.default_rng(5)
    worse = [localise(sdh, c, noisy, r2) for _ in range(100)]
    worse_err = [np.linalg.norm(f[0] - p) for f in worse if f is not None]
    assert np.median(worse_err) > 2 * np.median(errors)
    a = localise(sdh, c, model, np.random.default_rng(9))
    b = localise(sdh, c, model, np.random.default_rng(9))
    assert a is not None and b is not None
    np.testing.assert_array_equal(a[0], b[0])


def test_a_line_of_action_that_misses_gives_no_point(sdh: Robot, q_sdh: np.ndarray) -> None:
    body = "sdh_f1_proximal_link_0"
    p, out = capsule_point(sdh, q_sdh, body, 0.5, 0.0)
    T = body_pose(sdh, q_sdh, body)
    tangent = np.cross(T[:3, 2], out)  # perpendicular to the axis and to the surface normal
    # the force along the tangent, 3 mm off the capsule: its line passes by
    off = contact(body, q_sdh, p + 0.003 * out, tangent)
    assert localise(sdh, off, QUIET, None) is None
    # the same on the palm's box: a force parallel to a face, 5 mm in front of it
    palm = next(c for c in _sdh_surface_cases(sdh, q_sdh) if c[0] == "sdh_palm_0")
    Tb = body_pose(sdh, q_sdh, "sdh_palm_0")
    along = Tb[:3, 1]  # the first palm case is on the +x face: y is parallel to it
    assert localise(sdh, contact("sdh_palm_0", q_sdh, palm[1] + 0.005 * palm[2], along),
                    QUIET, None) is None
    # with noise, a force nearly tangent 1 mm off the capsule: each line either misses (None)
    # or enters the link, and then the point is on its surface, never a wrong one
    grazing = contact(body, q_sdh, p + 0.001 * out, tangent)
    rng = np.random.default_rng(2)
    found = [localise(sdh, grazing, WrenchModel(), rng) for _ in range(80)]
    assert any(f is None for f in found)
    for f in found:
        if f is not None:
            assert abs(surface_distance(sdh, q_sdh, body, f[0])) < 1e-4


def test_localise_needs_the_contacts_configuration(sdh: Robot, q_sdh: np.ndarray) -> None:
    p, out = capsule_point(sdh, q_sdh, "m5_0", 0.5, 0.0)
    with pytest.raises(InputError, match="configuration"):
        localise(sdh, contact("m5_0", None, p, -out), QUIET, None)


# --- swept_points ------------------------------------------------------------------------------
def _finger_centres(robot: Robot, q: np.ndarray) -> np.ndarray:
    """The finger capsules' axis midpoints at q (F, 3), from their segments."""
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    out = []
    for b in robot.bodies:
        if b.finger >= 0:
            M = data.oMi[b.joint_id]
            out.append(np.asarray(M.rotation) @ b.segment.mean(axis=0) + np.asarray(M.translation))
    return np.array(out)


@pytest.fixture(scope="module")
def path(sdh: Robot, q_sdh: np.ndarray) -> np.ndarray:
    """Three knots: home, q_sdh, and q_sdh with the fingers closed further."""
    closed = q_sdh.copy()
    for finger in sdh.finger_dofs:
        closed[list(finger)] += 0.3
    return np.array([sdh.home, q_sdh, np.clip(closed, sdh.lower, sdh.upper)])


def test_swept_points_are_the_finger_bodies_centres_with_their_depth(sdh: Robot,
                                                                    path: np.ndarray) -> None:
    points, depths = swept_points(sdh, path, 0.02)
    fingers = sum(b.finger >= 0 for b in sdh.bodies)
    assert fingers == 6 and points.shape[1] == 3 and len(points) == len(depths)
    assert len(points) % fingers == 0 and len(points) > 3 * fingers
    np.testing.assert_allclose(depths, SDH_CAPSULE_RADIUS, atol=1e-6)
    samples = points.reshape(-1, fingers, 3)
    np.testing.assert_allclose(samples[0], _finger_centres(sdh, path[0]), atol=1e-12)
    np.testing.assert_allclose(samples[-1], _finger_centres(sdh, path[-1]), atol=1e-12)
    # every knot is among the samples
    for q in path:
        centres = _finger_centres(sdh, q)
        assert min(np.abs(s - centres).max() for s in samples) < 1e-12
    # a centre is inside its body by its depth
    finger_bodies = [b.name for b in sdh.bodies if b.finger >= 0]
    for name, x in zip(finger_bodies, samples[0]):
        assert surface_distance(sdh, path[0], name, x) == pytest.approx(-SDH_CAPSULE_RADIUS,
                                                                        abs=1e-6)


def test_finer_spacing_samples_more_and_no_body_jumps_a_spacing(sdh: Robot, path: np.ndarray
                                                               ) -> None:
    fingers = 6
    counts = []
    for spacing in (0.08, 0.04, 0.02, 0.01, 0.005):
        points, _ = swept_points(sdh, path, spacing)
        samples = points.reshape(-1, fingers, 3)
        counts.append(len(samples))
        steps = np.linalg.norm(np.diff(samples, axis=0), axis=-1)
        assert steps.max() <= spacing + 1e-9, spacing
    assert all(a < b for a, b in itertools.pairwise(counts)), counts
    assert counts[-1] > 4 * counts[1]  # roughly 1 / spacing: 8 times finer


def test_a_path_that_stands_still_sweeps_one_configuration(sdh: Robot, q_sdh: np.ndarray
                                                           ) -> None:
    still = np.tile(q_sdh, (5, 1))
    for p in (still, q_sdh[None]):
        points, depths = swept_points(sdh, p, 0.01)
        np.testing.assert_allclose(points, _finger_centres(sdh, q_sdh), atol=1e-12)
        assert depths.shape == (6,)
    points, depths = swept_points(sdh, np.zeros((0, sdh.nq)), 0.01)
    assert points.shape == (0, 3) and depths.shape == (0,)


def test_swept_depths_of_other_bodies(panda: Robot, allegro: Robot) -> None:
    """Boxes: the centre's depth is the smallest half side; spheres: their radius."""
    _, depths = swept_points(panda, panda.home[None], 0.01)
    boxes = [b for b in panda.bodies if b.finger >= 0]
    np.testing.assert_allclose(depths, [min(b.geometry.halfSide) for b in boxes], atol=1e-6)
    _, depths = swept_points(allegro, allegro.home[None], 0.01)
    fingers = [b for b in allegro.bodies if b.finger >= 0]
    for b, d in zip(fingers, depths):
        expected = (b.geometry.radius if isinstance(b.geometry, coal.Sphere)
                    else min(b.geometry.halfSide))
        assert d == pytest.approx(expected, abs=1e-6), b.name


def test_the_wrist_does_not_feel_a_contact_on_the_arm_before_it(sdh: Robot, q_sdh: np.ndarray
                                                               ) -> None:
    """An arm link the wrist's sensor does not carry: no localisation, however exact the
    wrench; a body it carries (the palm, a finger) is localised."""
    arm = next(b for b in sdh.bodies if b.finger < 0 and 0 < b.joint_id
               < sdh.model.frames[sdh.frame_id(sdh.hand.wrist)].parentJoint)
    T = body_pose(sdh, q_sdh, arm.name)
    far = T[:3, 3] + np.array([0.0, 0.0, 1.0])
    c = contact(arm.name, q_sdh, far, np.array([0.0, 0.0, -1.0]))
    assert localise(sdh, c, QUIET, None) is None
    body, p, out = _sdh_surface_cases(sdh, q_sdh)[0]
    assert localise(sdh, contact(body, q_sdh, p, -out), QUIET, None) is not None


def test_a_pad_does_not_read_a_point_off_its_plane(sdh: Robot, q_sdh: np.ndarray) -> None:
    """3 cm in front of the pad, beyond PadModel.depth: not on the pad, not read."""
    skin = Skin(sdh, ("pads",), EXACT)
    assert skin.read(pad_contact(sdh, q_sdh, "f1_tip", (0.0, 0.0, 0.005)), None) is not None
    assert skin.read(pad_contact(sdh, q_sdh, "f1_tip", (0.0, 0.0, 0.03)), None) is None


def test_links_need_no_configuration_off_their_links(sdh: Robot, q_sdh: np.ndarray) -> None:
    """A list of links has no pads to place: a contact elsewhere is unread, configuration or
    not."""
    skin = Skin(sdh, ("sdh_f1_distal_link",))
    c = pad_contact(sdh, q_sdh, "thumb_tip", (0.0, 0.0, 0.0))
    assert skin.read(dataclasses.replace(c, configuration=None), None) is None
