"""Robot presets: which URDFs, composed how, with which hand frames, home posture and workspace.

A preset is data (:class:`RobotPreset`); :func:`build_robot` turns it into a
:class:`~uagrasp.robot.model.Robot`. Built in (``uagrasp.robots.PRESETS``):

- ``schunk_sdh``: our Schunk PRL arm with the Schunk Dexterous Hand (``urdf/``), the default;
- ``panda``: example-robot-data's Franka Panda with its two-finger gripper;
- ``panda_allegro``: the same arm with the gripper locked and its links dropped, and
  example-robot-data's Allegro right hand appended on the flange (``pin.appendModel``).

A user's robot is a TOML file with the same fields (:func:`load_preset_file`; format in
``docs/robots.md``). URDFs of example-robot-data are named ``example-robot-data:<path>`` (a path
under its ``robots/`` folder) and found through the installed distribution's cmeel prefix, never
a hard-coded path. Every number is metres and radians; frame offsets are poses in the named
parent frame (xyz, then fixed-axis roll-pitch-yaw as URDF defines it).
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from uagrasp.config import check_keys, read_toml
from uagrasp.errors import InputError
from uagrasp.robot.model import (
    HandSpec,
    Robot,
    _load,
    default_urdf_path,
    load_visual,
    nearest_names,
)
from uagrasp.robot.world import TABLE_TOP

ERD = "example-robot-data:"
"""Prefix of a URDF inside example-robot-data's ``robots/`` folder."""

BUNDLED = "uagrasp:"
"""Prefix of a URDF bundled with uagrasp (``urdf/``)."""

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class FrameSpec:
    """An operational frame added to the model: ``name`` at pose (xyz, rpy) in frame ``parent``."""

    name: str
    parent: str
    xyz: Vec3 = (0.0, 0.0, 0.0)
    rpy: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Attachment:
    """A second URDF (a hand) appended with its universe at pose (xyz, rpy) in frame ``parent``."""

    urdf: str
    parent: str
    xyz: Vec3 = (0.0, 0.0, 0.0)
    rpy: Vec3 = (0.0, 0.0, 0.0)
    mimic: bool = True


@dataclass(frozen=True)
class RobotPreset:
    """Everything that makes a URDF a robot of this package. Metres, radians.

    Attributes:
        name: the preset's name.
        urdf: the arm's URDF: ``example-robot-data:<path>``, ``uagrasp:<file>`` or a file path.
        hand: the hand's frames and joints (:class:`HandSpec`).
        description: one line for listings.
        mimic: load the URDF's mimic joints as such (False: as independent joints).
        base_xyz, base_rpy: world pose of the URDF's root; None keeps the URDF's own (the
            Schunk's URDF places itself).
        lock_joints: joints fixed at 0 (``pin.buildReducedModel``), e.g. a gripper replaced by
            another hand; remove_links: links whose collision and visual geometry is dropped.
        attach: further URDFs appended (``pin.appendModel``).
        frames: operational frames added (fingertip pads, palm centre) where the URDF has none.
        home: joint -> position of the default home posture q_1 (others: 0 clipped into the
            limits), the robot's ``home``; it goes by the name DEFAULT_HOME ("top_down") unless
            ``homes`` names a posture so.
        homes: further named home postures (loop.home), name -> (joint -> position); "urdf"
            (every joint at 0, clipped into the limits) is every robot's.
        task_frames: further model frames task variables may read.
        neighbour_gap, adjacency: self pairs (``Robot._self_pairs``): bodies at most
            ``adjacency`` joints apart and within ``neighbour_gap`` at home are neighbours.
        self_pair_reach, self_pair_samples: if set (m), only the self pairs that come within
            this distance at some of ``self_pair_samples`` seeded random configurations inside
            the limits stay (see :func:`reachable_self_pairs`); None keeps every pair.
        table_top, x_range, y_range: the table height and the region of object centres on it
            (world frame) for this robot; ``scene`` settings of an experiment default to them.
        planner: the grasp problem's settings (``GraspSettings`` field -> value) that make
            this robot's plans safe, applied under a user's own (a robot file's
            ``[planner]`` table; ``--robot`` applies them to an experiment's ``[planner]``).
        acceleration_limit: every joint's acceleration limit (rad/s^2, m/s^2 if prismatic)
            for the timed trajectory (``robot.timing``; URDFs carry none);
            acceleration_limits: joint -> limit where a joint differs.
    """

    name: str
    urdf: str
    hand: HandSpec
    description: str = ""
    mimic: bool = True
    base_xyz: Vec3 | None = None
    base_rpy: Vec3 = (0.0, 0.0, 0.0)
    lock_joints: tuple[str, ...] = ()
    remove_links: tuple[str, ...] = ()
    attach: tuple[Attachment, ...] = ()
    frames: tuple[FrameSpec, ...] = ()
    home: tuple[tuple[str, float], ...] = ()
    homes: tuple[tuple[str, tuple[tuple[str, float], ...]], ...] = ()
    task_frames: tuple[str, ...] = ()
    neighbour_gap: float = 5e-3
    adjacency: int = 2
    self_pair_reach: float | None = None
    self_pair_samples: int = 2000
    table_top: float = TABLE_TOP
    x_range: tuple[float, float] = (-0.10, 0.10)
    y_range: tuple[float, float] = (-0.72, -0.60)
    planner: tuple[tuple[str, float], ...] = ()
    acceleration_limit: float = 1.0
    acceleration_limits: tuple[tuple[str, float], ...] = ()
    source: str = field(default="built-in", compare=False)

    @property
    def scene(self) -> dict[str, Any]:
        """The ``[scene]`` settings this robot's workspace implies."""
        return {"table_top": self.table_top, "x_range": list(self.x_range),
                "y_range": list(self.y_range)}


# --- example-robot-data ---------------------------------------------------------------------
def erd_share() -> Path:
    """example-robot-data's ``share`` folder (the root ``package://example-robot-data/...``
    names resolve against), found through the installed distribution."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        raise InputError("example-robot-data is not installed: pip install "
                         "'example-robot-data>=6'") from None
    share = Path(str(dist.locate_file("cmeel.prefix/share")))
    if not (share / "example-robot-data" / "robots").is_dir():
        raise InputError(f"example-robot-data {dist.version}: no robots/ folder under {share}")
    return share


def resolve_urdf(spec: str, base_dir: Path | None = None) -> tuple[Path, list[Path]]:
    """(URDF path, package dirs) of a preset's ``urdf`` entry."""
    if spec.startswith(ERD):
        share = erd_share()
        return share / "example-robot-data" / "robots" / spec[len(ERD):], [share]
    if spec.startswith(BUNDLED):
        path = default_urdf_path().parent / spec[len(BUNDLED):]
        return path, []
    path = Path(spec)
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    return path, []


# --- building ----------------------------------------------------------------------------
def _se3(xyz: Vec3, rpy: Vec3) -> Any:
    return pin.SE3(pin.rpy.rpyToMatrix(*(float(v) for v in rpy)), np.array(xyz, dtype=float))


def _frame(model: Any, name: str, what: str) -> int:
    if not model.existFrame(name):
        known = sorted({f.name for f in model.frames})
        raise InputError(f"{what}: unknown frame {name!r}; nearest: {nearest_names(name, known)}")
    return int(model.getFrameId(name))


def _joint(model: Any, name: str, what: str) -> int:
    if not model.existJointName(name):
        known = list(model.names)[1:]
        raise InputError(f"{what}: unknown joint {name!r}; nearest: {nearest_names(name, known)}")
    return int(model.getJointId(name))


def build_robot(preset: RobotPreset, base_dir: Path | None = None) -> Robot:
    """The Robot of a preset (InputError naming any bad name, missing file or bad posture)."""
    path, dirs = resolve_urdf(preset.urdf, base_dir)
    if preset.urdf.startswith(BUNDLED) and not (preset.attach or preset.frames or preset.lock_joints
                                               or preset.remove_links or preset.base_xyz):
        # The Schunk: loaded exactly as Robot() always loaded it.
        model, geometry = _load(path)
        visual = None
    else:
        model, geometry, visual = _composed_models(preset, path, dirs, base_dir)
    robot = Robot(path, preset.hand, _home_posture(preset, model), models=(model, geometry),
                  visual=visual, name=preset.name, task_frames=preset.task_frames,
                  neighbour_gap=preset.neighbour_gap, adjacency=preset.adjacency)
    if preset.self_pair_reach is not None:
        robot.self_pairs = reachable_self_pairs(robot, preset.self_pair_reach,
                                                preset.self_pair_samples)
    robot.preset = preset
    return robot


def _composed_models(preset: RobotPreset, path: Path, dirs: list[Path],
                     base_dir: Path | None) -> tuple[Any, Any, Any]:
    """(model, collision geometry, visual geometry or None) of a preset's URDF with its joints
    locked, links removed, hands attached, base placed and frames added, in that order."""
    model, geometry = _load(path, dirs, mimic=preset.mimic)
    visual = load_visual(model, path, dirs)
    if preset.lock_joints:
        ids = [_joint(model, j, f"robot {preset.name}: lock_joints") for j in preset.lock_joints]
        q_ref = np.clip(np.zeros(model.nq), model.lowerPositionLimit, model.upperPositionLimit)
        geoms = [geometry] + ([visual] if visual is not None else [])
        model, geoms = pin.buildReducedModel(model, geoms, ids, q_ref)
        geometry, visual = geoms[0], (geoms[1] if len(geoms) > 1 else None)
    for link in preset.remove_links:
        _frame(model, link, f"robot {preset.name}: remove_links")
        for gm in (geometry, visual):
            if gm is None:
                continue
            names = [o.name for o in gm.geometryObjects]  # removal moves the objects
            for name in names:
                if name.rsplit("_", 1)[0] == link:
                    gm.removeGeometryObject(name)
    for att in preset.attach:
        hpath, hdirs = resolve_urdf(att.urdf, base_dir)
        hmodel, hgeom = _load(hpath, hdirs, mimic=att.mimic)
        hvisual = load_visual(hmodel, hpath, hdirs)
        fid = _frame(model, att.parent, f"robot {preset.name}: attach {att.urdf}")
        aMb = _se3(att.xyz, att.rpy)
        if visual is not None and hvisual is not None:
            _, visual = pin.appendModel(model, hmodel, visual, hvisual, fid, aMb)
        model, geometry = pin.appendModel(model, hmodel, geometry, hgeom, fid, aMb)
    if preset.base_xyz is not None:
        # The whole robot under a fixed world placement: appended to an empty model.
        root = pin.Model()
        T = _se3(preset.base_xyz, preset.base_rpy)
        if visual is not None:
            _, visual = pin.appendModel(root, model, pin.GeometryModel(), visual, 0, T)
        model, geometry = pin.appendModel(root, model, pin.GeometryModel(), geometry, 0, T)
    for spec in preset.frames:
        if model.existFrame(spec.name):
            raise InputError(f"robot {preset.name}: frame {spec.name!r} already exists")
        pid = _frame(model, spec.parent, f"robot {preset.name}: frame {spec.name!r}")
        parent = model.frames[pid]
        placement = parent.placement * _se3(spec.xyz, spec.rpy)
        model.addFrame(pin.Frame(spec.name, parent.parentJoint, pid, placement,
                                 pin.FrameType.OP_FRAME))
    return model, geometry, visual


def _home_posture(preset: RobotPreset, model: Any,
                  joints: tuple[tuple[str, float], ...] | None = None,
                  what: str = "home") -> np.ndarray:
    """A posture (nq,) of the preset: ``joints`` (default its [home]) at their positions,
    every other joint at 0, all clipped into the limits."""
    lower, upper = model.lowerPositionLimit, model.upperPositionLimit
    home = np.clip(np.zeros(model.nq), lower, upper)
    for name, value in preset.home if joints is None else joints:
        joint = model.joints[_joint(model, name, f"robot {preset.name}: {what}")]
        if joint.nq != 1:
            raise InputError(f"robot {preset.name}: {what}: joint {name!r} has no coordinate")
        home[joint.idx_q] = float(value)
    return np.clip(home, lower, upper)


def reachable_self_pairs(robot: Robot, reach: float, samples: int = 2000
                         ) -> list[tuple[int, int]]:
    """The self pairs that come within ``reach`` (m) at some of ``samples`` random
    configurations (uniform in the limits, a fixed seed: the same pairs in every process).

    Most pairs of a long chain never meet (the Panda's base and its forearm; one Allegro
    finger's root and another's tip): each costs the planner one QP row per knot and play()
    one distance per step. A sampled bound is not a proof, so ``reach`` is kept generous
    (several centimetres, beyond the planner's self margin plus a step's motion).
    """
    from uagrasp.robot.proximity import ProximityModel

    if not robot.self_pairs:
        return []
    model = ProximityModel(robot, (), self_pairs=robot.self_pairs)
    rng = np.random.default_rng(0x5E1F)
    closest = np.full(model.size, np.inf)
    for _ in range(int(samples)):
        closest = np.minimum(closest, model.distances(robot.random_q(rng)))
    return [pair for pair, d in zip(robot.self_pairs, closest) if d < reach]


# --- the built-in presets -------------------------------------------------------------------
_HALF_PI = math.pi / 2

SCHUNK_SDH = RobotPreset(
    name="schunk_sdh", urdf=BUNDLED + "schunk_sdh.urdf", hand=HandSpec(),
    description="Schunk PRL 7-DOF arm + Schunk Dexterous Hand (3 fingers), our own URDF",
    # "top_down" (loop.home's default): the hand pointing down above the middle of the object
    # area (palm centre at (0, -0.66, 1.00) m), found by IK; joints 2 and 7 are about 6 % of
    # their range from their limits. Its default home is the URDF's q = 0: the hand level,
    # pointing away from the robot, 7-19 cm above the object tops.
    homes=(("top_down", (("j1", -0.086), ("j2", -1.754), ("j3", -0.137), ("j4", -0.777),
                         ("j5", -1.554), ("j6", -0.744), ("j7", 1.760))),),
    # its URDF's velocities are 1 rad/s (arm) and 1.4-1.7 rad/s (hand): 1 rad/s^2 reaches
    # them in a second. No planner settings: the paper's experiment plans with the defaults.
    acceleration_limit=1.0)

PANDA = RobotPreset(
    name="panda",
    urdf=ERD + "panda_description/urdf/panda.urdf",
    description="Franka Panda + its two-finger gripper (example-robot-data)",
    # The two fingers as two independent prismatic joints: close() moves each until it
    # touches, as the real gripper's fingers settle on an object off its centre.
    mimic=False,
    # On a pedestal at the table's near edge (the table spans y = -1.15 .. -0.45), facing the
    # table (its x axis along world -y): the objects' region lies 0.45-0.57 m in front.
    base_xyz=(0.0, -0.15, 0.69), base_rpy=(0.0, 0.0, -_HALF_PI),
    hand=HandSpec(
        fingertips=("left_tip", "right_tip"),
        proximal_pads=("left_pad", "right_pad"),
        palm_center="gripper_center", wrist="panda_hand",
        finger_joints=(("panda_finger_joint1",), ("panda_finger_joint2",)),
        knuckle_joints=(),
        close_targets=((0.0,), (0.0,)),  # a finger closes toward 0 (its lower limit)
        # the finger pads: each finger's inner face, 18 mm wide, 4 cm of it along the finger
        pads=(("left_pad", 0.009, 0.02), ("right_pad", 0.009, 0.02)),
        # the hand housing (~0.2 x 0.06 x 0.066 m) and the flange behind it, panda_hand frame
        belief_points=(((0.0, 0.0, -0.06), 0.05), ((0.0, 0.0, 0.02), 0.05),
                       ((0.0, 0.06, 0.03), 0.035), ((0.0, -0.06, 0.03), 0.035))),
    frames=(
        # Inner finger faces (the fingers meet at y = 0 when closed), z = the pad normal
        # toward the other finger: near the tip and 2 cm lower.
        FrameSpec("left_tip", "panda_leftfinger", (0.0, 0.0, 0.045), (_HALF_PI, 0.0, 0.0)),
        FrameSpec("right_tip", "panda_rightfinger", (0.0, 0.0, 0.045), (-_HALF_PI, 0.0, 0.0)),
        FrameSpec("left_pad", "panda_leftfinger", (0.0, 0.008, 0.025), (_HALF_PI, 0.0, 0.0)),
        FrameSpec("right_pad", "panda_rightfinger", (0.0, -0.008, 0.025), (-_HALF_PI, 0.0, 0.0)),
        # between the finger roots, z = the approach axis
        FrameSpec("gripper_center", "panda_hand", (0.0, 0.0, 0.08)),
    ),
    # franka's "ready" posture (the SRDF's default), gripper open
    home=(("panda_joint1", 0.0), ("panda_joint2", -0.785398), ("panda_joint3", 0.0),
          ("panda_joint4", -2.35619), ("panda_joint5", 0.0), ("panda_joint6", 1.5707),
          ("panda_joint7", 0.785398), ("panda_finger_joint1", 0.04),
          ("panda_finger_joint2", 0.04)),
    neighbour_gap=0.012,
    self_pair_reach=0.05,
    # With the clearances as penalties 13 of 20 plans failed the continuous check; as
    # constraint rows none did (docs/tutorials/on-your-robot.md).
    planner=(("collision_constraints", 1.0),),
    # Franka's datasheet allows 7.5-20 rad/s^2 on the arm joints: a third of the smallest;
    # the gripper's fingers (0.2 m/s in the URDF) 1 m/s^2
    acceleration_limit=2.5,
    acceleration_limits=(("panda_finger_joint1", 1.0), ("panda_finger_joint2", 1.0)),
)

PANDA_ALLEGRO = RobotPreset(
    name="panda_allegro",
    urdf=ERD + "panda_description/urdf/panda.urdf",
    description="Franka Panda + Allegro right hand (4 fingers) on the flange (example-robot-data)",
    mimic=False,
    base_xyz=(0.0, -0.15, 0.69), base_rpy=(0.0, 0.0, -_HALF_PI),
    lock_joints=("panda_finger_joint1", "panda_finger_joint2"),
    remove_links=("panda_hand", "panda_leftfinger", "panda_rightfinger"),
    # The palm's mount face is 0.095 below palm_link's origin (its collision box spans
    # z = -0.095 .. 0): on the flange, the fingers point along the flange's z axis.
    attach=(Attachment(ERD + "allegro_hand_description/urdf/allegro_right_hand.urdf",
                       "panda_link8", (0.0, 0.0, 0.095), (0.0, 0.0, 0.0)),),
    hand=HandSpec(
        fingertips=("index_tip", "middle_tip", "ring_tip", "thumb_tip"),
        proximal_pads=("index_pad", "middle_pad", "ring_pad", "thumb_pad"),
        palm_center="allegro_palm_center", wrist="palm_link",
        finger_joints=(("joint_1.0", "joint_2.0", "joint_3.0"),
                       ("joint_5.0", "joint_6.0", "joint_7.0"),
                       ("joint_9.0", "joint_10.0", "joint_11.0"),
                       ("joint_14.0", "joint_15.0")),
        knuckle_joints=("joint_0.0", "joint_4.0", "joint_8.0", "joint_12.0", "joint_13.0"),
        # fingers curl to 1.2 rad per joint (their upper limits, ~1.6, curl a finger into
        # the palm); the thumb's last two joints likewise
        close_targets=((1.2, 1.2, 1.2), (1.2, 1.2, 1.2), (1.2, 1.2, 1.2), (1.2, 1.2)),
        # tactile fingertips: the 12 mm tip spheres' flexion side
        pads=(("index_tip", 0.012, 0.012), ("middle_tip", 0.012, 0.012),
              ("ring_tip", 0.012, 0.012), ("thumb_tip", 0.012, 0.012)),
        # the palm box (0.041 x 0.113 x 0.095, centre (-0.009, 0, -0.048)) and the flange
        belief_points=(((-0.009, 0.0, -0.03), 0.06), ((-0.009, 0.0, -0.075), 0.06),
                       ((-0.009, 0.0, -0.15), 0.05))),
    frames=(
        # Pads on the flexion side (+x of every phalanx: positive flexion about y turns a
        # finger's z toward +x), z = the pad normal: on the 12 mm fingertip spheres, and on
        # the middle phalanges 2 cm past their joints.
        FrameSpec("index_tip", "link_3.0_tip", (0.012, 0.0, 0.0), (0.0, _HALF_PI, 0.0)),
        FrameSpec("middle_tip", "link_7.0_tip", (0.012, 0.0, 0.0), (0.0, _HALF_PI, 0.0)),
        FrameSpec("ring_tip", "link_11.0_tip", (0.012, 0.0, 0.0), (0.0, _HALF_PI, 0.0)),
        FrameSpec("thumb_tip", "link_15.0_tip", (0.012, 0.0, 0.0), (0.0, _HALF_PI, 0.0)),
        FrameSpec("index_pad", "link_2.0", (0.0098, 0.0, 0.02), (0.0, _HALF_PI, 0.0)),
        FrameSpec("middle_pad", "link_6.0", (0.0098, 0.0, 0.02), (0.0, _HALF_PI, 0.0)),
        FrameSpec("ring_pad", "link_10.0", (0.0098, 0.0, 0.02), (0.0, _HALF_PI, 0.0)),
        FrameSpec("thumb_pad", "link_15.0", (0.0098, 0.0, 0.02), (0.0, _HALF_PI, 0.0)),
        # 6 cm in front of the palm face (x = 0.011), level with the finger roots; z = the
        # palm normal (+x of palm_link)
        FrameSpec("allegro_palm_center", "palm_link", (0.07, 0.0, 0.0), (0.0, _HALF_PI, 0.0)),
    ),
    home=(("panda_joint1", 0.0), ("panda_joint2", -0.785398), ("panda_joint3", 0.0),
          ("panda_joint4", -2.35619), ("panda_joint5", 0.0), ("panda_joint6", 1.5707),
          ("panda_joint7", 0.785398),
          # the thumb opposed to the fingers, every finger straight
          ("joint_12.0", 1.3), ("joint_13.0", 0.3)),
    # The finger roots sit 16 mm from each other and the proximal phalanges 14 mm from the
    # palm by design (they turn about axes at the palm's rim): neighbours, not self pairs.
    neighbour_gap=0.02,
    self_pair_reach=0.05,
    # With the default clearances 8 of 20 plans stopped at the table or between fingers, and
    # the constraint form mostly stood still: with wider margins (penalties) 19 of 20 were
    # safe (docs/tutorials/on-your-robot.md).
    planner=(("self_margin", 0.02), ("table_margin", 0.05)),
    acceleration_limit=2.5,  # the Panda's arm; the Allegro's joints alike (7 rad/s in its URDF)
)

PRESETS: dict[str, RobotPreset] = {p.name: p for p in (SCHUNK_SDH, PANDA, PANDA_ALLEGRO)}
"""The built-in presets by name."""

DEFAULT_PRESET = "schunk_sdh"


# --- TOML files ---------------------------------------------------------------------------
_VEC_KEYS = ("xyz", "rpy")


def _vec(value: Any, where: str) -> Vec3:
    try:
        v = tuple(float(x) for x in value)
    except (TypeError, ValueError):
        v = ()
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise InputError(f"{where}: expected 3 finite numbers, got {value!r}")
    return v


def _keys(data: Mapping[str, Any], known: set[str], where: str) -> None:
    check_keys(data, known, where, InputError)


def preset_from_mapping(data: Mapping[str, Any], source: str = "<mapping>") -> RobotPreset:
    """A preset from a TOML-like mapping (the format of docs/robots.md)."""
    fields = {f.name for f in dataclasses.fields(RobotPreset)} - {"source"}
    _keys(data, (fields | {"base", "workspace"}) - {"base_xyz", "base_rpy", "table_top",
                                                   "x_range", "y_range"}, source)
    for key in ("name", "urdf", "hand"):
        if key not in data:
            raise InputError(f"{source}: missing key {key!r}")
    kw: dict[str, Any] = {"name": str(data["name"]), "urdf": str(data["urdf"]), "source": source}
    if not isinstance(data["hand"], Mapping):
        raise InputError(f"{source}: [hand] must be a table")
    kw["hand"] = HandSpec.from_mapping(data["hand"])
    kw.update(_plain_keys(data, source))
    if "base" in data:
        base = data["base"]
        _keys(base, set(_VEC_KEYS), f"{source}: [base]")
        kw["base_xyz"] = _vec(base.get("xyz", (0, 0, 0)), f"{source}: base.xyz")
        kw["base_rpy"] = _vec(base.get("rpy", (0, 0, 0)), f"{source}: base.rpy")
    if "frames" in data:
        kw["frames"] = tuple(_frame_spec(f, f"{source}: frames[{k}]")
                             for k, f in enumerate(data["frames"]))
    if "attach" in data:
        kw["attach"] = tuple(_attachment(a, f"{source}: attach[{k}]")
                             for k, a in enumerate(data["attach"]))
    if "home" in data:
        kw["home"] = _home(data["home"], source)
    if "homes" in data:
        if not isinstance(data["homes"], Mapping):
            raise InputError(f"{source}: [homes] must be a table of [homes.NAME] tables")
        kw["homes"] = tuple((str(n), _home(h, f"{source}: homes.{n}"))
                            for n, h in data["homes"].items())
    if "workspace" in data:
        kw.update(_workspace(data["workspace"], source))
    for key in ("planner", "acceleration_limits"):  # tables of name = number
        if key in data:
            kw[key] = _home(data[key], f"{source}: [{key}]")
    return RobotPreset(**kw)


def _plain_keys(data: Mapping[str, Any], source: str) -> dict[str, Any]:
    """The preset's scalar and name-list keys, as given."""
    kw: dict[str, Any] = {}
    if "description" in data:
        kw["description"] = str(data["description"])
    if "mimic" in data:
        kw["mimic"] = bool(data["mimic"])
    for key in ("lock_joints", "remove_links", "task_frames"):
        if key in data:
            value = data[key]
            if isinstance(value, str) or not all(isinstance(v, str) for v in value):
                raise InputError(f"{source}: {key} must be a list of names, got {value!r}")
            kw[key] = tuple(value)
    for key in ("neighbour_gap", "self_pair_reach", "acceleration_limit"):
        if key in data:
            kw[key] = float(data[key])
    if "self_pair_samples" in data:
        kw["self_pair_samples"] = int(data["self_pair_samples"])
    if "adjacency" in data:
        kw["adjacency"] = int(data["adjacency"])
    return kw


def _frame_spec(f: Mapping[str, Any], where: str) -> FrameSpec:
    """One [[frames]] entry: name, parent and an optional offset."""
    _keys(f, {"name", "parent", *_VEC_KEYS}, where)
    if "name" not in f or "parent" not in f:
        raise InputError(f"{where}: needs name and parent")
    return FrameSpec(str(f["name"]), str(f["parent"]),
                     _vec(f.get("xyz", (0, 0, 0)), f"{where}.xyz"),
                     _vec(f.get("rpy", (0, 0, 0)), f"{where}.rpy"))


def _attachment(a: Mapping[str, Any], where: str) -> Attachment:
    """One [[attach]] entry: a URDF appended at a parent frame."""
    _keys(a, {"urdf", "parent", "mimic", *_VEC_KEYS}, where)
    if "urdf" not in a or "parent" not in a:
        raise InputError(f"{where}: needs urdf and parent")
    return Attachment(str(a["urdf"]), str(a["parent"]),
                      _vec(a.get("xyz", (0, 0, 0)), f"{where}.xyz"),
                      _vec(a.get("rpy", (0, 0, 0)), f"{where}.rpy"), bool(a.get("mimic", True)))


def _home(home: Any, source: str) -> tuple[tuple[str, float], ...]:
    """The [home] table: joint = position (rad or m)."""
    what = "" if source.endswith("]") else " [home]"
    if not isinstance(home, Mapping):
        raise InputError(f"{source}:{what} must be a table of name = number")
    try:
        return tuple((str(k), float(v)) for k, v in home.items())
    except (TypeError, ValueError):
        raise InputError(f"{source}:{what} values must be numbers, got {dict(home)!r}") from None


def _workspace(ws: Mapping[str, Any], source: str) -> dict[str, Any]:
    """The [workspace] table: table_top (m) and the object region's x_range, y_range (m)."""
    _keys(ws, {"table_top", "x_range", "y_range"}, f"{source}: [workspace]")
    kw: dict[str, Any] = {}
    if "table_top" in ws:
        kw["table_top"] = float(ws["table_top"])
    for key in ("x_range", "y_range"):
        if key in ws:
            lo, hi = (float(v) for v in ws[key])
            if lo > hi:
                raise InputError(f"{source}: workspace.{key}: {lo} > {hi}")
            kw[key] = (lo, hi)
    return kw


def load_preset_file(path: str | Path) -> RobotPreset:
    """A preset from a TOML file; InputError naming the file and the bad entry."""
    path = Path(path)
    return preset_from_mapping(read_toml(path, "robot file", InputError), str(path))


def get_preset(spec: str | None) -> tuple[RobotPreset, Path | None]:
    """The preset named ``spec`` (None: the default) or read from the TOML file ``spec``;
    with the folder relative URDF paths resolve against (None for built-ins)."""
    spec = DEFAULT_PRESET if spec is None else str(spec)
    if spec in PRESETS:
        return PRESETS[spec], None
    path = Path(spec)
    if path.suffix.lower() == ".toml" or path.exists():
        return load_preset_file(path), path.resolve().parent
    raise InputError(f"unknown robot {spec!r}: use one of {sorted(PRESETS)} or a TOML file; "
                     f"nearest: {nearest_names(spec, PRESETS)}")


def load_robot(spec: str | None = None) -> Robot:
    """The Robot of a preset name or TOML file (None: ``schunk_sdh``)."""
    preset, base_dir = get_preset(spec)
    return build_robot(preset, base_dir)


__all__ = [
    "DEFAULT_PRESET",
    "PANDA",
    "PANDA_ALLEGRO",
    "PRESETS",
    "SCHUNK_SDH",
    "Attachment",
    "FrameSpec",
    "RobotPreset",
    "build_robot",
    "erd_share",
    "get_preset",
    "load_preset_file",
    "load_robot",
    "preset_from_mapping",
    "resolve_urdf",
]
