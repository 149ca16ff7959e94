"""The MuJoCo lift test (robot/lift.py, robot/mjcf.py) in real physics, no mocks.

Grasps are placed by hand: the palm frame put by inverse kinematics over the object (palm axis
down, a chosen roll), the fingers pre-shaped open, then the kinematic ``World.close`` closes
them to contact; the lift test starts there. Outcomes are asserted with margins, never exact
trajectories.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from uagrasp.errors import InputError
from uagrasp.experiments.scenes import BUILTIN_OBJECTS
from uagrasp.robot import (
    Box,
    Cylinder,
    MeshShape,
    Shape,
    World,
    WorldObject,
    default_table,
    mjcf,
    pose,
)
from uagrasp.robot.lift import (
    LiftResult,
    LiftScene,
    LiftSettings,
    arm_dofs,
    lift_test,
    palm_ik,
    palm_pose,
)
from uagrasp.robot.model import Robot
from uagrasp.robots import load_robot

TABLE_TOP = 0.69
SDH_AT = (-0.1, -0.55)  # where the Schunk reaches over an object with its palm facing down
PANDA_AT = (0.0, -0.55)


@pytest.fixture(scope="module", autouse=True)
def _empty_coacd_cache(tmp_path_factory: pytest.TempPathFactory) -> None:
    """The decompositions are computed here, never read from a cache filled elsewhere."""
    mp = pytest.MonkeyPatch()
    mp.setenv("UAGRASP_COACD_CACHE", str(tmp_path_factory.mktemp("coacd")))
    mp.setattr(mjcf, "_PARTS", {})
    yield
    mp.undo()


@pytest.fixture(scope="module")
def sdh() -> Robot:
    return load_robot("schunk_sdh")


# --- helpers: a hand-placed grasp -------------------------------------------------------------
def on_table(shape: Shape, xy: tuple[float, float]) -> WorldObject:
    """The shape resting on the default table with its lowest point, at (x, y)."""
    z = TABLE_TOP - float(shape.mesh().bounds[0, 2])
    return WorldObject("object", shape, pose((xy[0], xy[1], z)))


def palm_down(roll: float, position: np.ndarray) -> np.ndarray:
    """T_world_palm with the palm axis (z) pointing down, its x axis at angle ``roll`` from
    world x (the SDH's fingers oppose its thumb along palm x)."""
    c, s = math.cos(roll), math.sin(roll)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])
    T[:3, 3] = position
    return T


def sdh_preshape(robot: Robot, spread: float) -> np.ndarray:
    """Knuckle 0 (fingers 1 and 2 against the thumb), proximals opened by ``spread``, distals
    turned back by as much (the distal links parallel to the hand axis)."""
    q = robot.home.copy()
    for f in ("f1", "f2", "thumb"):
        q[robot.joint_dof(f"sdh_{f}_proximal")] = -spread
        q[robot.joint_dof(f"sdh_{f}_distal")] = spread
    return q


def reach(robot: Robot, world: World, q_pre: np.ndarray, T: np.ndarray) -> np.ndarray:
    """An arm configuration putting the palm at T from the pre-shape, free of contact: IK from
    the pre-shape, then from seeded random arm postures."""
    rng = np.random.default_rng(7)
    arm = arm_dofs(robot)
    for attempt in range(24):
        q0 = q_pre.copy()
        if attempt:
            q0[arm] = robot.random_q(rng, 0.1)[arm]
        q, dp, dr = palm_ik(robot, q0, T)
        if (dp < 1e-6 and dr < 1e-6 and world.contact_model.distances(q).min() > 2e-3
                and world.self_model.distances(q).min(initial=np.inf) > 1e-3):
            return q
    raise AssertionError("no contact-free IK solution for the hand-placed grasp")


def fingertip_depth(robot: Robot, q: np.ndarray) -> float:
    """How far the lowest fingertip frame lies beyond the palm frame along the palm axis, m."""
    import pinocchio as pin

    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    palm = data.oMf[robot.frame_id(robot.hand.palm_center)]
    return max(float((palm.inverse() * data.oMf[robot.frame_id(f)]).translation[2])
               for f in robot.hand.fingertips)


def top_grasp(robot: Robot, obj: WorldObject, q_pre: np.ndarray, tip_height: float,
              roll: float, offset: tuple[float, float] = (0.0, 0.0)):
    """(World, pre-grasp q, the Motion of close()): the palm over the object's centre (+
    offset, m), its fingertips ``tip_height`` above the table, the fingers closed to contact."""
    world = World(robot, obj, default_table())
    p = obj.pose[:3, 3].copy()
    p[:2] += offset
    p[2] = TABLE_TOP + tip_height + fingertip_depth(robot, q_pre)
    q = reach(robot, world, q_pre, palm_down(roll, p))
    return world, q, world.close(q)


def sdh_grasp(robot: Robot, name: str, spread: float, tip_height: float, roll: float,
              offset: tuple[float, float] = (0.0, 0.0)):
    obj = on_table(BUILTIN_OBJECTS[name], SDH_AT)
    _world, q, motion = top_grasp(robot, obj, sdh_preshape(robot, spread), tip_height, roll,
                                 offset)
    return obj, q, motion


def check_held(result: LiftResult, n_fingers: int) -> None:
    assert result.lifted, result
    assert result.reason == ""
    assert result.fingers_in_contact == n_fingers and result.fingers_after_squeeze == n_fingers
    assert result.displacement < 0.012 and result.rotation < 6.0  # bounds: 0.02 m, 15 deg
    assert result.clearance > 0.08  # the palm rose 0.10 m


# --- grasps that hold -------------------------------------------------------------------------
# (object, finger spread rad, fingertip height above the table m, roll rad): roll pi/2 puts the
# thumb against the fingers across world y, the long box's 5 cm side and the big box's 14 cm.
SDH_GRASPS = {
    "small": (0.5, 0.03, 0.0),
    "long": (0.5, 0.03, math.pi / 2),
    # the proximal links meet the box's top edges when the fingertips are below ~8 cm
    "big": (0.9, 0.09, math.pi / 2),
    "sphere": (0.5, 0.03, 0.0),
    "lblock": (0.5, 0.03, -math.pi / 2),  # the thumb on the L's long outer side
    "bottle": (0.5, 0.03, 0.0),
}


@pytest.mark.parametrize("name", list(SDH_GRASPS))
def test_a_hand_placed_sdh_grasp_holds(sdh: Robot, name: str) -> None:
    """The paper's three objects and three of the extra ones ("plate", 2.5 cm thin, cannot be
    reached from above without the fingertips meeting the table)."""
    spread, height, roll = SDH_GRASPS[name]
    obj, _, motion = sdh_grasp(sdh, name, spread, height, roll)
    assert motion.finger_stops == ("object",) * 3
    result = lift_test(sdh, motion.q, obj)
    check_held(result, 3)
    # the recording shows the lift: the object rises with the palm
    rise = result.object_pose[-1, 2] - result.object_pose[0, 2]
    assert abs(rise - 0.10) < 0.012
    assert result.q.shape == (len(result.times), sdh.nq)
    assert result.object_pose.shape == (len(result.times), 7)
    assert np.all(np.diff(result.times) > 0) and result.times[-1] == pytest.approx(2.4)


@pytest.mark.parametrize("name, height, roll", [("small", 0.05, 0.0), ("long", 0.03, 0.0)])
def test_a_panda_grasp_holds(panda: Robot, name: str, height: float, roll: float) -> None:
    obj = on_table(BUILTIN_OBJECTS[name], PANDA_AT)
    _, _, motion = top_grasp(panda, obj, panda.home.copy(), height, roll)
    assert motion.finger_stops == ("object", "object")
    check_held(lift_test(panda, motion.q, obj), 2)


def test_an_allegro_grasp_holds(allegro: Robot) -> None:
    """Four fingers around the bottle's shoulder, the palm 5 mm above its top (palm_center
    lies 7 cm in front of the palm, inside the bottle)."""
    obj = on_table(BUILTIN_OBJECTS["bottle"], PANDA_AT)
    world = World(allegro, obj, default_table())
    T = palm_down(0.0, obj.pose[:3, 3] - [0.025, 0.0, 0.0])
    T[2, 3] = obj.bounds()[1, 2] + 0.005 - 0.06
    motion = world.close(reach(allegro, world, allegro.home.copy(), T))
    assert motion.finger_stops == ("object",) * 4
    check_held(lift_test(allegro, motion.q, obj), 4)


# --- grasps that do not -----------------------------------------------------------------------
def test_an_open_hand_does_not_lift(sdh: Robot) -> None:
    obj = on_table(BUILTIN_OBJECTS["small"], SDH_AT)
    _, q_open, _ = top_grasp(sdh, obj, sdh_preshape(sdh, 0.5), 0.03, 0.0)
    result = lift_test(sdh, q_open, obj)
    assert not result.lifted and result.reason == "left on the table"
    assert result.fingers_in_contact == 0 and result.clearance < 0.005


def test_a_one_finger_touch_does_not_lift(sdh: Robot) -> None:
    obj, _, motion = sdh_grasp(sdh, "small", 0.5, 0.03, 0.0, offset=(0.0, 0.05))
    assert sorted(motion.finger_stops).count("object") == 1
    result = lift_test(sdh, motion.q, obj)
    assert not result.lifted and result.clearance < 0.01
    assert result.fingers_in_contact == 0


def test_a_grasp_beside_the_object_does_not_lift(sdh: Robot) -> None:
    obj, _, motion = sdh_grasp(sdh, "small", 0.5, 0.03, 0.0, offset=(0.15, 0.0))
    assert "object" not in motion.finger_stops
    result = lift_test(sdh, motion.q, obj)
    assert not result.lifted and result.reason == "left on the table"
    assert result.fingers_in_contact == 0 and result.fingers_after_squeeze == 0
    T = result.object_transforms()
    assert np.linalg.norm(T[-1, :3, 3] - obj.pose[:3, 3]) < 2e-3  # never touched


@pytest.mark.parametrize("name", ["small", "big", "lblock"])
def test_an_object_left_alone_stays_where_it_stands(sdh: Robot, name: str) -> None:
    obj = on_table(BUILTIN_OBJECTS[name], SDH_AT)
    result = lift_test(sdh, sdh.home, obj)
    assert not result.lifted and result.fingers_in_contact == 0
    T = result.object_transforms()
    drift = np.linalg.norm(T[:, :3, 3] - obj.pose[:3, 3], axis=1)
    assert drift.max() < 2e-3  # settling into the soft table contact, no more
    R = T[-1, :3, :3] @ obj.pose[:3, :3].T
    assert np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))) < 0.5
    assert abs(result.clearance) < 2e-3


# --- the scene --------------------------------------------------------------------------------
@pytest.mark.parametrize("preset", ["schunk_sdh", "panda", "panda_allegro"])
def test_the_mujoco_robot_is_the_pinocchio_robot(preset: str, request) -> None:
    """At a random configuration, every MuJoCo robot geom sits where Pinocchio puts its body,
    and the palm site where Pinocchio's palm frame is."""
    import mujoco
    import pinocchio as pin

    robot = request.getfixturevalue({"schunk_sdh": "sdh", "panda": "panda",
                                     "panda_allegro": "allegro"}[preset])
    scene = LiftScene(robot, on_table(Box((0.05, 0.05, 0.05)), (0.0, -0.9)))
    q = robot.random_q(np.random.default_rng(3), 0.1)
    data = mujoco.MjData(scene.model)
    data.qpos[scene._qadr] = q
    for qa, qb, offset, scaling in scene._mimic:
        data.qpos[qa] = offset + scaling * data.qpos[qb]
    mujoco.mj_kinematics(scene.model, data)
    pdata = robot.model.createData()
    pin.forwardKinematics(robot.model, pdata, q)
    for k, body in enumerate(robot.bodies):
        T = pdata.oMi[body.joint_id].homogeneous @ body.placement
        g = scene.model.geom(f"rb{k}").id
        R = data.geom_xmat[g].reshape(3, 3)
        if scene.model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
            # MuJoCo re-centres a mesh at its centroid: compare the vertices in the world
            mesh = scene.model.geom_dataid[g]
            a, n = scene.model.mesh_vertadr[mesh], scene.model.mesh_vertnum[mesh]
            mine = scene.model.mesh_vert[a:a + n] @ R.T + data.geom_xpos[g]
            theirs = np.asarray(body.geometry.points()) @ T[:3, :3].T + T[:3, 3]
            assert np.allclose(mine.min(axis=0), theirs.min(axis=0), atol=1e-5)
            assert np.allclose(mine.max(axis=0), theirs.max(axis=0), atol=1e-5)
        else:
            assert np.allclose(data.geom_xpos[g], T[:3, 3], atol=1e-9), body.name
            # a capsule's or box's axes (a sphere's frame is irrelevant)
            assert np.allclose(np.abs(R), np.abs(T[:3, :3]), atol=1e-9) or \
                scene.model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE, body.name
    palm = np.eye(4)
    palm[:3, :3] = data.site_xmat[scene._palm].reshape(3, 3)
    palm[:3, 3] = data.site_xpos[scene._palm]
    assert np.allclose(palm, palm_pose(robot, q), atol=1e-9)


def test_the_coupled_knuckle_stays_coupled(sdh: Robot) -> None:
    """The SDH's f2 knuckle is a MuJoCo joint tied to f1's by an equality (f2 = -1 x f1)."""
    import mujoco

    scene = LiftScene(sdh, on_table(Box((0.05, 0.05, 0.05)), (0.0, -0.9)))
    m = scene.model
    assert m.neq == 1 and m.eq_type[0] == mujoco.mjtEq.mjEQ_JOINT
    assert np.allclose(m.eq_data[0][:5], [0.0, -1.0, 0.0, 0.0, 0.0])
    # driven in physics: the knuckle servo turns f1, the equality turns f2 the other way
    data = mujoco.MjData(m)
    knuckle = sdh.joint_dof("sdh_f1_knuckle")
    data.qpos[scene._qadr] = sdh.home
    data.ctrl[:] = sdh.home
    data.ctrl[knuckle] = 0.6
    for _ in range(500):
        mujoco.mj_step(m, data)
    f1 = data.qpos[scene._qadr[knuckle]]
    f2 = data.qpos[m.jnt_qposadr[m.joint(scene.parts.mimics[0][0]).id]]
    assert f1 == pytest.approx(0.6, abs=0.02) and f2 == pytest.approx(-f1, abs=1e-3)


def test_a_mesh_object_is_decomposed_once_and_cached(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("UAGRASP_COACD_CACHE", str(tmp_path))
    monkeypatch.setattr(mjcf, "_PARTS", {})
    lblock = BUILTIN_OBJECTS["lblock"]
    parts = mjcf.convex_parts(lblock)
    assert len(parts) >= 2  # an L is no convex body
    lo, hi = lblock.mesh().bounds
    assert all(np.all(p >= lo - 2e-3) and np.all(p <= hi + 2e-3) for p in parts)
    files = list(tmp_path.glob("*.npz"))
    assert len(files) == 1 and files[0].stem == mjcf.mesh_key(lblock.mesh().vertices,
                                                              lblock.mesh().faces)
    assert mjcf.convex_parts(lblock) is parts  # memory
    monkeypatch.setattr(mjcf, "_PARTS", {})
    again = mjcf.convex_parts(lblock)  # disk
    assert len(again) == len(parts) and all(np.array_equal(a, b) for a, b in zip(again, parts))
    # a convex mesh is its own hull: one part, no decomposition
    import trimesh

    box = MeshShape(trimesh.creation.box((0.05, 0.06, 0.07)), "box")
    (hull,) = mjcf.convex_parts(box)
    assert np.allclose(np.ptp(hull, axis=0), [0.05, 0.06, 0.07])


def test_the_mass_follows_the_density(sdh: Robot) -> None:
    obj = on_table(Cylinder(0.03, 0.08), SDH_AT)
    for density in (300.0, 900.0):
        scene = LiftScene(sdh, obj, settings=LiftSettings(density=density))
        mass = scene.model.body_mass[scene.model.body("object").id]
        assert mass == pytest.approx(density * math.pi * 0.03**2 * 0.08, rel=1e-9)


# --- determinism and bad input ------------------------------------------------------------------
def test_the_same_inputs_give_the_same_result(sdh: Robot) -> None:
    obj, _, motion = sdh_grasp(sdh, "small", 0.5, 0.03, 0.0)
    scene = LiftScene(sdh, obj)
    a, b = scene.run(motion.q), lift_test(sdh, motion.q, obj)
    for f in dataclasses.fields(a):
        if f.compare:
            assert np.array_equal(getattr(a, f.name), getattr(b, f.name)), f.name


@pytest.mark.parametrize("bad", [np.zeros(13), np.zeros((14, 1)), np.full(14, np.nan),
                                 "abc"])
def test_a_bad_q_is_refused_naming_it(sdh: Robot, bad: object) -> None:
    scene = LiftScene(sdh, on_table(Box((0.05, 0.05, 0.05)), SDH_AT))
    with pytest.raises(InputError, match=r"^q"):
        scene.run(bad)


def test_a_q_outside_the_limits_is_refused(sdh: Robot) -> None:
    q = sdh.home.copy()
    q[2] = sdh.upper[2] + 0.5
    with pytest.raises(InputError, match="q: joint 'j3'"):
        lift_test(sdh, q, on_table(Box((0.05, 0.05, 0.05)), SDH_AT))


@pytest.mark.parametrize("name, value", [
    ("friction", 0.0), ("friction", math.nan), ("density", -1.0), ("timestep", 0.5),
    ("finger_torque", math.inf), ("lift_height", 0.0), ("max_rotation", 200.0),
    ("impratio", 0.5), ("hold_time", -1.0), ("squeeze_angle", "x"), ("arm_torque", True)])
def test_bad_settings_are_refused_naming_the_field(name: str, value: object) -> None:
    with pytest.raises(InputError, match=f"LiftSettings.{name}"):
        LiftSettings(**{name: value})


def test_settings_defaults_are_valid_and_stated() -> None:
    s = LiftSettings()
    assert s.duration == pytest.approx(2.4)
    assert (s.lift_height, s.max_displacement, s.max_rotation) == (0.10, 0.02, 15.0)
    with pytest.raises(InputError, match="record_interval"):
        LiftSettings(record_interval=0.001, timestep=0.002)
