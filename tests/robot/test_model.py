"""The bundled Schunk arm + SDH model: DOF, the mimic knuckle, geometry against schunk.md."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest
from robot_helpers import body_transforms, in_palm

from uagrasp.robot import HandSpec, Kinematics, Robot, default_urdf_path

FINGERS = ("f1", "f2", "thumb")
# schunk.md section 2, palm frame (z = hand axis, out of the palm toward the fingers).
BASE_XY = {"f1": (0.01905, 0.033), "f2": (0.01905, -0.033), "thumb": (-0.03811, 0.0)}
KNUCKLE_Z, PROXIMAL_Z, DISTAL_Z = 0.0745, 0.091, 0.1775
PROXIMAL_LEN, DISTAL_LEN = 0.0865, 0.0685
TIP_ALONG, PAD_IN, PROX_PAD_ALONG = 0.044, 0.014, 0.055


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_loads_14_dof_with_one_mimic_knuckle(robot: Robot) -> None:
    assert robot.nq == robot.nv == 14
    kinds = {robot.model.names[j]: robot.model.joints[j].shortname()
             for j in range(1, robot.model.njoints)}
    assert kinds["sdh_f2_knuckle"] == "JointModelMimic"
    assert sum(k == "JointModelMimic" for k in kinds.values()) == 1
    assert sorted(robot.dof_names) == sorted(
        [f"j{i}" for i in range(1, 8)] + ["sdh_f1_knuckle"]
        + [f"sdh_{f}_{p}" for f in FINGERS for p in ("proximal", "distal")])
    # The knuckle limits are the hand's: 0 .. pi/2; flexion -pi/2 .. pi/2.
    k = robot.joint_dof("sdh_f1_knuckle")
    assert (robot.lower[k], robot.upper[k]) == pytest.approx((0.0, np.pi / 2), abs=1e-8)
    for finger in robot.finger_dofs:
        assert np.allclose(robot.lower[list(finger)], -np.pi / 2)
        assert np.allclose(robot.upper[list(finger)], np.pi / 2)
    # Every URDF cylinder became a capsule (smooth distances); the palm is a box.
    shapes = [type(b.geometry).__name__ for b in robot.bodies]
    assert "Cylinder" not in shapes
    assert shapes.count("Capsule") == len(shapes) - 1
    assert isinstance(robot.bodies[robot.body_index("sdh_palm_0")].geometry, coal.Box)
    # Finger bodies know their finger (the f2 ones hang below the mimic joint).
    for f, name in enumerate(FINGERS):
        assert {b.name for b in robot.bodies if b.finger == f} == {
            f"sdh_{name}_proximal_link_0", f"sdh_{name}_distal_link_0"}


def _finger_config(robot: Robot, knuckle: float, flex: float) -> np.ndarray:
    q = robot.home.copy()
    q[robot.joint_dof("sdh_f1_knuckle")] = knuckle
    for finger in robot.finger_dofs:
        q[finger[0]] = flex
    return q


def test_knuckle_turns_fingers_1_and_2_oppositely_about_the_palm_normal(robot: Robot) -> None:
    rng = np.random.default_rng(11)
    names = ["sdh_f1_proximal", "sdh_f2_proximal", "sdh_thumb_proximal"]
    q0 = _finger_config(robot, 0.0, 0.4)
    ref = in_palm(robot, q0, names)
    for knuckle in rng.uniform(0.05, np.pi / 2, 4):
        T = in_palm(robot, _finger_config(robot, knuckle, 0.4), names)
        for name, sign in zip(names, (1.0, -1.0, 0.0)):
            # The finger base turns about the palm normal through its base point, by +-knuckle.
            assert np.allclose(T[name][:3, :3], _rz(sign * knuckle) @ ref[name][:3, :3],
                               atol=1e-9)
            assert np.allclose(T[name][:3, 3], ref[name][:3, 3], atol=1e-9)


@pytest.mark.parametrize("knuckle", [0.0, np.pi / 2])
def test_knuckle_limits_close_toward_thumb_or_face_each_other(robot: Robot,
                                                              knuckle: float) -> None:
    tips = [f"{f}_tip" for f in FINGERS]
    straight = in_palm(robot, _finger_config(robot, knuckle, 0.0), tips)
    bent = in_palm(robot, _finger_config(robot, knuckle, 0.5), tips)
    move = {f: bent[f"{f}_tip"][:3, 3] - straight[f"{f}_tip"][:3, 3] for f in FINGERS}
    pad = {f: bent[f"{f}_tip"][:3, 2] for f in FINGERS}  # pad normal = tip frame z
    toward_thumb = np.array([-1.0, 0.0, 0.0])
    if knuckle == 0.0:  # fingers 1 and 2 parallel, closing toward the thumb
        expected = {"f1": toward_thumb, "f2": toward_thumb, "thumb": -toward_thumb}
    else:  # fingers 1 and 2 face each other
        expected = {"f1": np.array([0.0, -1.0, 0.0]), "f2": np.array([0.0, 1.0, 0.0]),
                    "thumb": -toward_thumb}
    for f in FINGERS:
        horizontal = move[f][:2] / np.linalg.norm(move[f][:2])
        assert np.allclose(horizontal, expected[f][:2], atol=1e-6), f
        pad_h = pad[f][:2] / np.linalg.norm(pad[f][:2])
        assert np.allclose(pad_h, expected[f][:2], atol=1e-6), f
    if knuckle == np.pi / 2:
        assert np.dot(pad["f1"], pad["f2"]) < -0.5


def test_fingertips_at_home_are_where_the_lab_had_them(robot: Robot, kin: Kinematics) -> None:
    s = kin.state(robot.home)
    tips = np.array([s.positions[s.index(n)] for n in robot.hand.fingertips])
    assert np.all(np.linalg.norm(tips - [0.03, -0.64, 0.88], axis=1) < 0.05)
    assert np.linalg.norm(tips.mean(axis=0) - [0.03, -0.64, 0.88]) < 0.02
    # The shoulder point (j1 axis origin) of schunk.md.
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, robot.home)
    shoulder = data.oMi[robot.model.getJointId("j1")].translation
    assert np.allclose(shoulder, [0.1061, 0.0225, 1.1870], atol=1e-3)


def test_palm_frame_geometry_at_home(robot: Robot) -> None:
    names = (["sdh_f1_knuckle", "sdh_f2_knuckle", "sdh_thumb_base"]
             + [f"sdh_{f}_{j}" for f in FINGERS for j in ("proximal", "distal")]
             + [f"{f}_tip" for f in FINGERS] + [f"{f}_proximal_pad" for f in FINGERS]
             + ["palm_center"])
    T = in_palm(robot, robot.home, names)
    base_joint = {"f1": "sdh_f1_knuckle", "f2": "sdh_f2_knuckle", "thumb": "sdh_thumb_base"}
    bases = []
    for f in FINGERS:
        x, y = BASE_XY[f]
        assert np.allclose(T[base_joint[f]][:3, 3], [x, y, KNUCKLE_Z], atol=1e-9)
        assert np.allclose(T[f"sdh_{f}_proximal"][:3, 3], [x, y, PROXIMAL_Z], atol=1e-9)
        assert np.allclose(T[f"sdh_{f}_distal"][:3, 3], [x, y, DISTAL_Z], atol=1e-9)
        inward = -np.array([x, y, 0.0]) / np.hypot(x, y)  # toward the hand axis at home
        if f != "thumb":
            inward = np.array([-1.0, 0.0, 0.0])  # knuckle 0: f1, f2 close toward the thumb
        tip = T[f"{f}_tip"]
        assert np.allclose(tip[:3, 3], [x, y, DISTAL_Z + TIP_ALONG] + PAD_IN * inward,
                           atol=1e-9)
        # Pad normal: inward, tilted 10 degrees toward the tip.
        assert np.allclose(tip[:3, 2], np.cos(np.radians(10)) * inward
                           + [0, 0, np.sin(np.radians(10))], atol=1e-6)
        pad = T[f"{f}_proximal_pad"]
        assert np.allclose(pad[:3, 3], [x, y, PROXIMAL_Z + PROX_PAD_ALONG] + PAD_IN * inward,
                           atol=1e-9)
        assert np.allclose(pad[:3, 2], inward, atol=1e-6)
        bases.append([x, y])
    bases = np.array(bases)
    sides = [np.linalg.norm(bases[i] - bases[j]) for i, j in ((0, 1), (1, 2), (0, 2))]
    assert np.allclose(sides, 0.066, atol=2e-4)  # equilateral, side 0.066
    assert np.allclose(np.linalg.norm(bases, axis=1), 0.0381, atol=1e-4)
    assert np.allclose(T["palm_center"], [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.174],
                                          [0, 0, 0, 1]], atol=1e-9)


def test_phalanx_lengths_and_markers_hold_at_any_flexion(robot: Robot) -> None:
    rng = np.random.default_rng(12)
    for _ in range(4):
        q = robot.random_q(rng)
        names = ([f"sdh_{f}_{j}" for f in FINGERS for j in ("proximal", "distal")]
                 + [f"{f}_tip" for f in FINGERS])
        T = in_palm(robot, q, names)
        world = body_transforms(robot, q)
        for f in FINGERS:
            prox, dist = T[f"sdh_{f}_proximal"][:3, 3], T[f"sdh_{f}_distal"][:3, 3]
            assert np.linalg.norm(dist - prox) == pytest.approx(PROXIMAL_LEN, abs=1e-9)
            # The distal capsule starts on the distal axis and ends 0.0685 past it.
            k = robot.body_index(f"sdh_{f}_distal_link_0")
            b = robot.bodies[k]
            half = float(b.geometry.halfLength)
            start = world[k][:3, :3] @ [0, 0, -half] + world[k][:3, 3]
            end = world[k][:3, :3] @ [0, 0, half] + world[k][:3, 3]
            axis = (end - start) / np.linalg.norm(end - start)
            joint = joint_position(robot, q, f"sdh_{f}_distal")
            assert np.linalg.norm(start - joint) == pytest.approx(0.0, abs=1e-9)
            assert np.linalg.norm(end - joint) + b.radius == pytest.approx(DISTAL_LEN, abs=1e-9)
            # Tip marker: 0.044 along the distal link, 0.014 to the pad side.
            rel = tip_position(robot, q, f"{f}_tip") - joint
            along = float(rel @ axis)
            assert along == pytest.approx(TIP_ALONG, abs=1e-9)
            assert np.linalg.norm(rel - along * axis) == pytest.approx(PAD_IN, abs=1e-9)


def joint_position(robot: Robot, q: np.ndarray, joint: str) -> np.ndarray:
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    return data.oMi[robot.model.getJointId(joint)].translation.copy()


def tip_position(robot: Robot, q: np.ndarray, frame: str) -> np.ndarray:
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return data.oMf[robot.model.getFrameId(frame)].translation.copy()


def test_default_urdf_is_package_data_from_any_working_directory(tmp_path: Path) -> None:
    code = ("from uagrasp.robot import Robot, default_urdf_path; r = Robot(); "
            "print(default_urdf_path()); print(r.nq)")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=120, check=True)
    path, nq = out.stdout.split()
    assert Path(path).is_file() and Path(path).name == "schunk_sdh.urdf"
    assert not Path(path).is_relative_to(tmp_path)
    assert nq == "14"
    assert default_urdf_path().is_file()


def test_user_urdf_path_loads_with_the_default_hand_spec(tmp_path: Path) -> None:
    text = default_urdf_path().read_text()
    # A modified copy: another j3 limit and palm_center marker.
    old_limit = '<limit lower="-2" upper="0.2" effort="100" velocity="1"/>'
    assert text.count(old_limit) == 2  # j3 and j5
    text = text.replace(old_limit, '<limit lower="-1.5" upper="0.1" effort="100" velocity="1"/>', 1)
    old_center = '<origin xyz="0 0 0.174" rpy="0 0 0"/>'
    assert text.count(old_center) == 1
    text = text.replace(old_center, '<origin xyz="0 0 0.2" rpy="0 0 0"/>')
    path = tmp_path / "my robot" / "arm.urdf"
    path.parent.mkdir()
    path.write_text(text)
    user = Robot(path, hand=HandSpec())
    assert user.urdf_path == path
    k = user.joint_dof("j3")
    assert (user.lower[k], user.upper[k]) == (-1.5, 0.1)
    assert user.nq == 14 and len(user.bodies) == 15
    T = in_palm(user, user.home, ["palm_center"])["palm_center"]
    assert T[2, 3] == pytest.approx(0.2)


def _check_motion_bound(robot: Robot, rng: np.random.Generator, random_trials: int) -> None:
    """Robot.motion_bound is what makes play/close unable to skip a contact: check it."""
    # Probe points of each body, in its geometry frame: capsule caps and rim, box corners.
    probes = []
    for b in robot.bodies:
        if b.segment is not None:
            h, r = float(b.geometry.halfLength), b.radius
            pts = [[0, 0, s * (h + r)] for s in (-1, 1)]
            pts += [[r * c, r * s, z] for z in (-h, h) for c, s in ((1, 0), (0, 1), (-1, 0))]
        else:
            hs = np.asarray(b.geometry.halfSide)
            pts = [hs * (2 * np.array(sg) - 1) for sg in np.ndindex(2, 2, 2)]
        probes.append(np.array(pts, dtype=float))
    knuckle = robot.joint_dof("sdh_f1_knuckle")
    # Random segments, then each coordinate alone (where one body term dominates the bound).
    for trial in range(random_trials + robot.nv):
        qa, qb = robot.random_q(rng), robot.random_q(rng)
        if trial >= random_trials:
            k = trial - random_trials
            qb = qa.copy()
            qa[k], qb[k] = robot.lower[k], robot.upper[k]
        bound = robot.motion_bound(qb - qa)
        prev = None
        length = np.zeros(len(robot.bodies))
        for s in np.linspace(0, 1, 101):
            Ts = body_transforms(robot, qa + s * (qb - qa))
            pos = [P @ T[:3, :3].T + T[:3, 3] for P, T in zip(probes, Ts)]
            if prev is not None:
                length += [np.max(np.linalg.norm(a - b, axis=1)) for a, b in zip(pos, prev)]
            prev = pos
        assert np.all(length <= bound + 1e-12), (trial, length - bound)
        if trial == random_trials + knuckle:  # the mimic knuckle alone moves finger 2
            f2 = [k for k, b in enumerate(robot.bodies) if b.finger == 1]
            assert np.all(length[f2] > 0.01)


def test_motion_bound_bounds_every_body_point_path_length(robot: Robot) -> None:
    _check_motion_bound(robot, np.random.default_rng(13), random_trials=4)


def test_one_body_motion_bound_is_its_row(robot: Robot) -> None:
    dq = np.random.default_rng(5).normal(0.0, 0.3, robot.nv)
    bound = robot.motion_bound(dq)
    for b in range(len(robot.bodies)):
        assert robot.body_motion_bound(b, dq) == pytest.approx(bound[b], rel=1e-12, abs=1e-15)
    assert robot.body_motion_bound(0, -dq) == robot.body_motion_bound(0, dq) >= 0.0


def test_motion_bound_holds_for_a_user_urdf_with_a_slide_and_a_mimic_gain(tmp_path: Path) -> None:
    """A slide changes the distance between joint origins (the bound must cover the limits); a
    mimic multiplier of 2 doubles the mimicking joint's speed."""
    old = ('<joint name="j6" type="revolute">\n    <parent link="m7"/><child link="m8"/>\n'
           '    <origin xyz="0 0 -0.12575" rpy="-1.57079633 -1.57079633 0"/>\n'
           '    <axis xyz="1 0 0"/>\n    <limit lower="-3" upper="3"')
    text = default_urdf_path().read_text()
    assert text.count(old) == 1
    new = old.replace('"revolute"', '"prismatic"').replace('lower="-3" upper="3"',
                                                           'lower="-0.2" upper="0.2"')
    text = text.replace(old, new)
    assert text.count('multiplier="-1"') == 1
    text = text.replace('multiplier="-1"', 'multiplier="-2"')
    path = tmp_path / "slide.urdf"
    path.write_text(text)
    slide = Robot(path)
    assert slide.model.joints[slide.model.getJointId("j6")].shortname() == "JointModelPX"
    mimic = slide.model.joints[slide.model.getJointId("sdh_f2_knuckle")].extract()
    assert mimic.scaling == -2.0
    rng = np.random.default_rng(14)
    _check_motion_bound(slide, rng, random_trials=3)
    # The rotation above the slide, with the slide extended: the chain is longer than at home.
    k1, k6 = slide.joint_dof("j1"), slide.joint_dof("j6")
    for _ in range(3):
        qa = slide.random_q(rng)
        qa[k6] = slide.upper[k6]
        qb = qa.copy()
        qb[k1] = np.clip(qa[k1] + 0.5, slide.lower[k1], slide.upper[k1])
        bound = slide.motion_bound(qb - qa)
        before, after = body_transforms(slide, qa), body_transforms(slide, qb)
        moved = [np.linalg.norm(a[:3, 3] - b[:3, 3]) for a, b in zip(before, after)]
        assert np.all(np.array(moved) <= bound + 1e-12)


def test_self_pairs_include_every_pair_that_meets_within_the_limits(robot: Robot) -> None:
    """Sampling the joint box: any two non-neighbouring bodies that overlap somewhere are checked.

    Among them the arm's own wrist module and base (m8 folds back onto the base within the
    limits): a pair the hand-only selection once missed.
    """
    from uagrasp.robot import ProximityModel

    B = len(robot.bodies)
    candidates = [(a, b) for a in range(B) for b in range(a + 1, B)
                  if robot.bodies[a].joint_id != robot.bodies[b].joint_id
                  and robot.model.parents[robot.bodies[a].joint_id] != robot.bodies[b].joint_id
                  and robot.model.parents[robot.bodies[b].joint_id] != robot.bodies[a].joint_id]
    model = ProximityModel(robot, (), self_pairs=candidates)
    rng = np.random.default_rng(3)
    met = np.zeros(len(candidates), dtype=bool)
    for _ in range(3000):
        met |= model.distances(robot.lower + rng.random(robot.nq) * (robot.upper - robot.lower)) < 0
    meeting = {candidates[i] for i in np.flatnonzero(met)}
    assert meeting <= set(robot.self_pairs)
    names = {(robot.bodies[a].name, robot.bodies[b].name) for a, b in meeting}
    assert ("base_0", "m8_0") in names
    assert ("sdh_f1_distal_link_0", "sdh_f2_distal_link_0") in names


def test_pair_reach_bounds_the_gap_change_and_ignores_shared_joints(robot: Robot) -> None:
    """Random straight steps: every self pair's gap changes by at most W @ |dq|; the arm's
    coordinates do not count for two fingers (they move both rigidly)."""
    from uagrasp.robot import ProximityModel

    pairs = robot.self_pairs
    W = robot.pair_reach(pairs)
    model = ProximityModel(robot, (), self_pairs=pairs)
    rng = np.random.default_rng(11)
    span = robot.upper - robot.lower
    worst = 0.0
    for _ in range(300):
        qa = robot.lower + rng.random(robot.nq) * span
        qb = np.clip(qa + rng.normal(0.0, 0.2, robot.nq), robot.lower, robot.upper)
        change = np.abs(model.distances(qb) - model.distances(qa))
        bound = W @ np.abs(qb - qa)
        assert np.all(change <= bound + 1e-9)
        worst = max(worst, float(np.max(change / np.maximum(bound, 1e-12))))
    assert worst > 0.2  # the bound is not vacuous
    arm = [k for k in range(robot.nv) if k not in robot.hand_dofs]
    for p, (a, b) in enumerate(pairs):
        if robot.bodies[a].finger >= 0 and robot.bodies[b].finger >= 0:
            assert np.all(W[p, arm] == 0.0)
            assert np.any(W[p] > 0)


def test_self_pairs_cover_finger_contacts_and_skip_neighbours(robot: Robot) -> None:
    names = {(robot.bodies[a].name, robot.bodies[b].name) for a, b in robot.self_pairs}
    for pair in [("sdh_f1_distal_link_0", "sdh_f2_distal_link_0"),
                 ("sdh_f1_distal_link_0", "sdh_thumb_distal_link_0"),
                 ("sdh_f2_distal_link_0", "sdh_thumb_distal_link_0"),
                 ("sdh_palm_0", "sdh_f1_distal_link_0")]:
        assert pair in names
    for a, b in robot.self_pairs:
        ja, jb = robot.bodies[a].joint_id, robot.bodies[b].joint_id
        assert ja != jb
        assert robot.model.parents[ja] != jb and robot.model.parents[jb] != ja
