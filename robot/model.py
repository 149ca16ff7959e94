"""The robot: URDF -> Pinocchio model + coal collision bodies, hand frame names, limits.

The default robot is our Schunk PRL 7-DOF arm with the Schunk Dexterous Hand (``urdf/``, 14 DOF:
7 arm joints, the coupled knuckle and six finger flexion joints). Any other URDF can be loaded by
path, together with a :class:`HandSpec` naming its hand frames and finger joints, or as an
already built Pinocchio model (``uagrasp.robots`` composes the Panda and the Allegro hand so).

Collision geometry is taken as the URDF gives it: cylinders become capsules, spheres and boxes
stay, and every mesh becomes its convex hull (coal ``Convex``, built once per file and scale).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from uagrasp.checks import as_finite_array
from uagrasp.config import check_keys
from uagrasp.errors import InputError
from uagrasp.robot.loading import _load, convex_hull, convexify, load_visual
from uagrasp.types import FloatArray

NEIGHBOUR_GAP = 5e-3
"""Body pairs closer than this at home (metres) are neighbours by design, not self pairs."""

HOME_TOUCH = 1e-3
"""Bodies this close at home (metres, the default contact tolerance) touch."""

SDH_BELIEF_POINTS: tuple[tuple[tuple[float, float, float], float], ...] = (
    ((0.0, 0.0, -0.08), 0.045), ((0.0, 0.0, 0.0), 0.06), ((0.0, 0.0, 0.04), 0.06))
"""The SDH's points kept out of the belief: on the hand axis behind and inside the palm (wrist
frame; the palm housing spans z = 0 .. 0.074 with a ~0.06 m half width), margins ~ the
housing's radius."""

SDH_PADS: tuple[tuple[str, float, float], ...] = (
    ("f1_tip", 0.022, 0.010), ("f2_tip", 0.022, 0.010), ("thumb_tip", 0.022, 0.010),
    ("f1_proximal_pad", 0.024, 0.010), ("f2_proximal_pad", 0.024, 0.010),
    ("thumb_proximal_pad", 0.024, 0.010))
"""The SDH-2's six tactile pads (Weiss DSA 9205 matrices of 3.4 mm taxels, 6 x 13 on a distal
and 6 x 14 on a proximal phalanx: about 20 x 44 and 20 x 48 mm) on the phalanges' inner
faces: (pad frame, half extent along its x = the phalanx, along its y), metres."""


@dataclass(frozen=True)
class HandSpec:
    """Names of the hand frames and finger joints: the one place where frame names live.

    Attributes:
        fingertips: frames at the fingertip contact points (inner pad); their z axis is the pad
            normal, pointing out of the pad toward a grasped object. Order = finger order.
        proximal_pads: frames at the proximal phalanx contact points (same convention).
        palm_center: a frame in front of the palm on the hand axis; its z axis is the hand axis,
            pointing out of the palm toward the fingers.
        wrist: the hand root frame (where the hand is mounted on the arm).
        finger_joints: per finger, the flexion joints that ``close`` drives toward their upper
            limits (positive flexion closes a finger).
        knuckle_joints: the hand's other joints (the SDH's base rotation), which the planner
            moves but ``close`` does not.
        belief_points: points kept out of the belief, each ((x, y, z) in the wrist frame in
            metres, margin in psi units ~ metres): the palm housing and what is behind it.
        close_targets: per finger, the joint positions (rad or m) ``close`` drives the finger
            joints toward; None: their upper limits (positive flexion closes a finger). A
            gripper whose fingers close toward their lower limit names those here.
        pads: the tactile pads (sensing.model "pads"; robot.tactile), each (frame, half
            extent along its x, along its y): a rectangular patch centred at a frame of a
            link, the frame's z the pad's normal (out of the pad), metres.
            None: a 2 x 2 cm pad at every fingertip and proximal pad frame.
    """

    fingertips: tuple[str, ...] = ("f1_tip", "f2_tip", "thumb_tip")
    proximal_pads: tuple[str, ...] = ("f1_proximal_pad", "f2_proximal_pad", "thumb_proximal_pad")
    palm_center: str = "palm_center"
    wrist: str = "wrist"
    finger_joints: tuple[tuple[str, ...], ...] = (
        ("sdh_f1_proximal", "sdh_f1_distal"),
        ("sdh_f2_proximal", "sdh_f2_distal"),
        ("sdh_thumb_proximal", "sdh_thumb_distal"),
    )
    knuckle_joints: tuple[str, ...] = ("sdh_f1_knuckle",)
    belief_points: tuple[tuple[tuple[float, float, float], float], ...] = SDH_BELIEF_POINTS
    close_targets: tuple[tuple[float, ...], ...] | None = None
    pads: tuple[tuple[str, float, float], ...] | None = SDH_PADS

    def __post_init__(self) -> None:
        pts = tuple((tuple(float(v) for v in p), float(m)) for p, m in self.belief_points)
        if any(len(p) != 3 or not np.all(np.isfinite(p)) or not (np.isfinite(m) and m > 0)
               for p, m in pts):
            raise InputError(f"hand config: belief_points must be [[x, y, z], margin > 0] pairs "
                             f"(metres), got {self.belief_points!r}")
        object.__setattr__(self, "belief_points", pts)
        if self.close_targets is not None:
            targets = tuple(tuple(float(v) for v in f) for f in self.close_targets)
            if [len(f) for f in targets] != [len(f) for f in self.finger_joints]:
                raise InputError(f"hand config: close_targets must give one value per finger "
                                 f"joint {[list(f) for f in self.finger_joints]}, got "
                                 f"{[list(f) for f in targets]}")
            object.__setattr__(self, "close_targets", targets)
        if self.pads is not None:
            try:
                pads = tuple((str(f), float(a), float(b)) for f, a, b in self.pads)
            except (TypeError, ValueError):
                raise InputError(f"hand config: pads must be [frame, half length, half width] "
                                 f"triples (metres), got {self.pads!r}") from None
            if any(not (np.isfinite(a) and np.isfinite(b) and a > 0 and b > 0)
                   for _, a, b in pads):
                raise InputError(f"hand config: a pad's half extents must be finite and > 0 "
                                 f"(metres), got {[list(p) for p in pads]}")
            object.__setattr__(self, "pads", pads)

    @property
    def pad_patches(self) -> tuple[tuple[str, float, float], ...]:
        """The pads, (frame, half length, half width) each (``pads``, or its default)."""
        if self.pads is not None:
            return self.pads
        return tuple((f, 0.01, 0.01) for f in (*self.fingertips, *self.proximal_pads))

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> HandSpec:
        """Build from a config mapping (e.g. a TOML table); unknown keys raise InputError."""
        check_keys(data, cls.__dataclass_fields__, "hand config", InputError)
        # A hand of other frames without its own pads: a default pad at each contact frame.
        kwargs: dict[str, Any] = ({"pads": None} if "pads" not in data and
                                  ("fingertips" in data or "proximal_pads" in data) else {})
        for key, value in data.items():
            if key == "finger_joints":
                what = "a list of joint-name lists (one per finger)"
                if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
                    raise InputError(f"hand config: {key} must be {what}, got {value!r}")
                kwargs[key] = tuple(_names(finger, key, what) for finger in value)
            elif key in ("fingertips", "proximal_pads", "knuckle_joints"):
                kwargs[key] = _names(value, key, "a list of names")
            elif key == "pads":
                kwargs[key] = value
            elif key in ("belief_points", "close_targets"):
                try:
                    kwargs[key] = (tuple((tuple(p), float(m)) for p, m in value)
                                   if key == "belief_points" else tuple(tuple(f) for f in value))
                except (TypeError, ValueError):
                    raise InputError(f"hand config: {key} has the wrong shape: {value!r}") from None
            else:
                kwargs[key] = str(value)
        return cls(**kwargs)

    @property
    def task_frames(self) -> tuple[str, ...]:
        """All frames task variables may read, in a fixed order."""
        return (*self.fingertips, *self.proximal_pads, self.palm_center, self.wrist)


@dataclass(frozen=True)
class Body:
    """One collision body of the robot, rigidly attached to a joint.

    Attributes:
        name: unique body name (``<link>_<k>``).
        link: the URDF link it belongs to.
        joint_id: Pinocchio joint the body moves with (0 = fixed to the world).
        placement: pose of the body's geometry in the joint frame (4 x 4).
        geometry: the coal geometry (capsules along local z for every URDF cylinder, boxes and
            spheres as given, a convex hull for every mesh).
        segment: for capsules, the axis end points (2, 3) in the joint frame, metres; else None.
        radius: capsule radius in metres (0 for other shapes).
        reach: upper bound of the distance from the joint origin to any point of the body, m.
        finger: index of the finger the body belongs to in HandSpec.finger_joints, or -1.
    """

    name: str
    link: str
    joint_id: int
    placement: FloatArray
    geometry: Any
    segment: FloatArray | None
    radius: float
    reach: float
    finger: int = -1


class Robot:
    """A kinematic tree with collision bodies (capsules, primitives, convex hulls) and named
    hand frames.

    Units: metres, radians. ``q`` always means a configuration of shape (nq,); for this robot
    nq = nv (revolute joints only; mimic joints carry no coordinate).

    Attributes:
        model: the Pinocchio model (mimic joints loaded as such).
        geometry: the Pinocchio geometry model of the robot's collision bodies (capsules).
        bodies: the collision bodies, in ``geometry`` order.
        hand: the hand frame names.
        lower, upper: joint position limits, shape (nq,).
        home: the home configuration q_1 of every trajectory (zeros clipped into the limits).
        urdf_path: where the model came from (a preset's arm URDF).
        name: the robot's name (a preset's, else the URDF's stem).
        visual: the visual GeometryModel (meshes for recordings), or None (draw the bodies).
        task_frames: the frames of every KinematicState: the hand's, then any others.
        close_target: where close() drives each finger joint (nq,), rad or m.
        preset: the ``RobotPreset`` it was built from (``uagrasp.robots``), or None.
    """

    def __init__(self, urdf_path: str | Path | None = None, hand: HandSpec | None = None,
                 home: FloatArray | None = None, *, models: tuple[Any, Any] | None = None,
                 visual: Any = None, name: str | None = None,
                 task_frames: Iterable[str] = (), neighbour_gap: float | None = None,
                 adjacency: int = 2):
        """Load ``urdf_path`` (default: the bundled Schunk) or take ``models`` = (Pinocchio
        model, collision GeometryModel) built by the caller (``urdf_path`` then only names the
        source). ``task_frames``: model frames task variables may read besides the hand's.
        ``neighbour_gap`` (m, default NEIGHBOUR_GAP) and ``adjacency`` (joints apart): see
        ``_self_pairs``. ``visual``: an optional visual GeometryModel for recordings."""
        self.urdf_path = Path(urdf_path) if urdf_path is not None else default_urdf_path()
        self.name = name or self.urdf_path.stem
        self.hand = hand if hand is not None else HandSpec()
        self.model, self.geometry = models if models is not None else _load(self.urdf_path)
        self.visual = visual
        self.preset: Any = None  # the RobotPreset it was built from (robot.presets), if any
        self.neighbour_gap = NEIGHBOUR_GAP if neighbour_gap is None else float(neighbour_gap)
        self.adjacency = int(adjacency)
        extra = [f for f in task_frames if f not in self.hand.task_frames]
        self.task_frames: tuple[str, ...] = (*self.hand.task_frames, *dict.fromkeys(extra))
        self.nq, self.nv = int(self.model.nq), int(self.model.nv)
        self.lower = np.array(self.model.lowerPositionLimit, dtype=float)
        self.upper = np.array(self.model.upperPositionLimit, dtype=float)
        if self.nq != self.nv:
            raise InputError(f"{self.urdf_path}: only revolute/prismatic joints are supported "
                             f"(nq = {self.nq} != nv = {self.nv})")
        self.task_frame_ids = self._frame_ids(self.task_frames)
        self.finger_dofs = self._finger_dofs()
        self.hand_dofs  # noqa: B018 - validates knuckle_joints now, not at first use
        self.bodies = self._bodies()
        self.home = self.check_q(np.clip(np.zeros(self.nq), self.lower, self.upper) if home is None
                                 else home, "home")
        self.close_target = self._close_target()
        self.body_columns = self._body_columns()
        self.self_pairs = self._self_pairs()
        self._dof_reach = self._reach_table()

    # --- names ---------------------------------------------------------------------------
    def frame_id(self, name: str) -> int:
        """Pinocchio frame id of a named frame; InputError naming the frame if it is unknown."""
        return self._frame_ids((name,))[0]

    def joint_dof(self, name: str) -> int:
        """Index into q of a named (non-mimic) joint."""
        if not self.model.existJointName(name):
            raise InputError(f"unknown joint {name!r} in {self.urdf_path.name}; nearest: "
                             f"{nearest_names(name, list(self.model.names)[1:])}; joints: "
                             f"{list(self.model.names)[1:]}")
        joint = self.model.joints[self.model.getJointId(name)]
        if joint.nq != 1:
            raise InputError(f"joint {name!r} has no coordinate of its own (mimic or fixed)")
        return int(joint.idx_q)

    def _frame_ids(self, names: tuple[str, ...]) -> tuple[int, ...]:
        ids = []
        for name in names:
            if not self.model.existFrame(name):
                known = sorted({f.name for f in self.model.frames})
                raise InputError(f"unknown frame {name!r} in {self.urdf_path.name}; nearest: "
                                 f"{nearest_names(name, known)}; frames: {known}")
            ids.append(int(self.model.getFrameId(name)))
        return tuple(ids)

    def _finger_dofs(self) -> tuple[tuple[int, ...], ...]:
        return tuple(tuple(self.joint_dof(j) for j in finger) for finger in self.hand.finger_joints)

    def _close_target(self) -> FloatArray:
        """Where close() drives every coordinate (nq,): the finger joints' close_targets (or
        upper limits); the other coordinates keep their value (the entries are unused)."""
        target = self.upper.copy()
        if self.hand.close_targets is not None:
            for f, dofs in enumerate(self.finger_dofs):
                for d, v in zip(dofs, self.hand.close_targets[f]):
                    if not self.lower[d] - 1e-9 <= v <= self.upper[d] + 1e-9:
                        raise InputError(f"hand config: close target {v:.6g} of joint "
                                         f"{self.dof_names[d]!r} is outside its limits "
                                         f"[{self.lower[d]:.6g}, {self.upper[d]:.6g}]")
                    target[d] = v
        return target

    @property
    def hand_dofs(self) -> list[int]:
        """Coordinates of the hand: finger flexion and knuckle joints."""
        return [d for f in self.finger_dofs for d in f] + [self.joint_dof(j) for j in
                                                          self.hand.knuckle_joints]

    # --- configurations ------------------------------------------------------------------
    def check_q(self, q: object, name: str = "q", tol: float = 1e-9) -> FloatArray:
        """Validate a configuration: shape (nq,), finite, inside the joint limits (+- tol)."""
        q = as_finite_array(q, name, (self.nq,))
        low = q < self.lower - tol
        high = q > self.upper + tol
        if low.any() or high.any():
            k = int(np.flatnonzero(low | high)[0])
            raise InputError(f"{name}: joint {self.dof_names[k]!r} = {q[k]:.6g} rad is outside its "
                             f"limits [{self.lower[k]:.6g}, {self.upper[k]:.6g}]")
        return q

    @property
    def dof_names(self) -> list[str]:
        """Joint name of each coordinate of q, in q order."""
        names = [""] * self.nq
        for jid in range(1, self.model.njoints):
            joint = self.model.joints[jid]
            if joint.nq == 1:
                names[joint.idx_q] = self.model.names[jid]
        return names

    def random_q(self, rng: np.random.Generator, margin: float = 0.0) -> FloatArray:
        """A configuration uniform inside the limits shrunk by ``margin`` (fraction of range)."""
        span = self.upper - self.lower
        return rng.uniform(self.lower + margin * span, self.upper - margin * span)

    # --- collision bodies ----------------------------------------------------------------
    def _bodies(self) -> list[Body]:
        finger_of_joint: dict[int, int] = {}
        for f, dofs in enumerate(self.finger_dofs):
            for jid in range(1, self.model.njoints):
                joint = self.model.joints[jid]
                if joint.nq == 1 and joint.idx_q in dofs:
                    finger_of_joint[jid] = f
        bodies = []
        for obj in self.geometry.geometryObjects:
            placement = obj.placement.homogeneous.copy()
            geom = obj.geometry
            segment = None
            radius = 0.0
            if isinstance(geom, coal.Capsule):
                radius = float(geom.radius)
                half = float(geom.halfLength)
                ends = np.array([[0, 0, -half], [0, 0, half]])
                segment = ends @ placement[:3, :3].T + placement[:3, 3]
                reach = float(np.max(np.linalg.norm(segment, axis=1))) + radius
            else:
                geom.computeLocalAABB()
                corners = np.array(np.meshgrid(*zip(geom.aabb_local.min_, geom.aabb_local.max_),
                                               indexing="ij")).reshape(3, -1).T
                reach = float(np.max(np.linalg.norm(corners @ placement[:3, :3].T
                                                    + placement[:3, 3], axis=1)))
            link = obj.name.rsplit("_", 1)[0]
            # A finger body belongs to the finger whose flexion joint carries it (directly or
            # through the distal joint).
            finger = -1
            jid = int(obj.parentJoint)
            while jid > 0:
                if jid in finger_of_joint:
                    finger = finger_of_joint[jid]
                    break
                jid = int(self.model.parents[jid])
            bodies.append(Body(obj.name, link, int(obj.parentJoint), placement, geom, segment,
                               radius, reach, finger))
        return bodies

    def body_index(self, name: str) -> int:
        for k, body in enumerate(self.bodies):
            if body.name == name:
                return k
        raise InputError(f"unknown body {name!r}; bodies: {[b.name for b in self.bodies]}")

    def _ancestors(self, jid: int) -> list[int]:
        out = []
        while jid > 0:
            out.append(jid)
            jid = int(self.model.parents[jid])
        return out

    def _joint_hops(self, ja: int, jb: int) -> int:
        """Edges between two joints in the kinematic tree (0: the same joint)."""
        a, b = self._ancestors(ja) + [0], self._ancestors(jb) + [0]
        common = next(j for j in a if j in b)
        return a.index(common) + b.index(common)

    def _self_pairs(self) -> list[tuple[int, int]]:
        """Body pairs checked for self-collision: every pair that is not in contact by design.

        Excluded: bodies on the same joint (the fixed base's too) or on parent/child joints
        (they touch by construction at the joint), and pairs at most ``adjacency`` (2) joints
        apart in the tree that are within ``neighbour_gap`` (default 5 mm) at the home
        configuration: overlapping capsules at a shared module, or a housing that keeps
        a constant small gap around a joint (the palm and the proximal links, 4 mm whatever the
        fingers do): such a pair would cost play() tiny steps for a contact that cannot happen.
        Arm pairs stay in: within the Schunk arm's limits the wrist module (m8) can fold back
        onto the base, and the hand can reach the base and the lower modules (found by sampling
        random configurations: ``tests/robot/test_model.py``).

        Raises:
            InputError: naming the pair, when two bodies further apart than ``adjacency``
                touch (within 1 mm) at home: that is a bad home posture, not a neighbour.
        """
        data = self.model.createData()
        pin.forwardKinematics(self.model, data, self.home)
        pairs = []
        for a in range(len(self.bodies)):
            for b in range(a + 1, len(self.bodies)):
                ja, jb = self.bodies[a].joint_id, self.bodies[b].joint_id
                if ja == jb:
                    continue
                if int(self.model.parents[ja]) == jb or int(self.model.parents[jb]) == ja:
                    continue
                d = _body_distance(self.bodies[a], self.bodies[b], data)
                hops = self._joint_hops(ja, jb)
                if hops > self.adjacency and d <= HOME_TOUCH:
                    raise InputError(f"{self.name}: the home posture touches itself: bodies "
                                     f"{self.bodies[a].name} and {self.bodies[b].name} are "
                                     f"{d * 1000:.1f} mm apart (pair {self.bodies[a].name}|"
                                     f"{self.bodies[b].name}); change the home posture")
                if d > self.neighbour_gap or hops > self.adjacency:
                    pairs.append((a, b))
        return pairs

    def _body_columns(self) -> np.ndarray:
        """Which column of KinematicState.dof_columns is each body's Jacobian column.

        Pinocchio's joint Jacobian buffer has one column per joint including mimic joints
        (the "extended" velocity space). Returns an int array (B, nv): for body b and
        coordinate k, the extended column of the joint through which k moves the body, or the
        trailing zero column (index nvExtended) when k does not move it.
        """
        return np.array([self.joint_columns(body.joint_id) for body in self.bodies],
                        dtype=int).reshape(len(self.bodies), self.nv)

    def joint_columns(self, joint_id: int) -> np.ndarray:
        """For each coordinate k (nv,), the column of KinematicState.dof_columns through which
        k moves joint ``joint_id`` (and everything attached to it), or the zero column."""
        columns = np.full(self.nv, int(self.model.nvExtended), dtype=int)
        for jid in self._ancestors(int(joint_id)):
            joint = self.model.joints[jid]
            if joint.nvExtended == 1:
                columns[joint.idx_v] = joint.idx_vExtended
        return columns

    def _reach_table(self) -> FloatArray:
        """R[b, k]: upper bound of how far any point of body b moves per unit of dof k.

        Revolute k (per radian): the chain length from the joint of dof k to body b's joint
        (sum of bounds of the distances between consecutive joint origins, valid at every
        configuration) plus the body's reach from its own joint. Prismatic k (per metre): 1.
        The distance from a joint's origin to its parent's is its placement offset, plus the
        largest slide if the joint is prismatic. Displacement of body b along a straight
        segment dq in configuration space is then at most sum_k R[b, k] |dq_k|.
        Used by play() and close() to step safely (no contact is skipped).
        """
        model = self.model
        dof_of_joint: dict[int, int] = {}
        scale: dict[int, float] = {}  # |mimic multiplier| (1 for a joint with its own coordinate)
        slide: dict[int, float] = {}  # largest |translation| of a prismatic joint, metres
        prismatic_dofs = {int(model.joints[j].idx_q) for j in range(1, model.njoints)
                          if model.joints[j].nq == 1
                          # PX, PY, PZ, PrismaticUnaligned
                          and model.joints[j].shortname().startswith("JointModelP")}
        for jid in range(1, model.njoints):
            driver = joint_driver(model, jid)
            if driver is None:
                continue
            k, scaling, offset = driver
            scale[jid], shift = abs(scaling), abs(offset)
            dof_of_joint[jid] = k
            if k in prismatic_dofs:
                slide[jid] = scale[jid] * max(abs(self.lower[k]), abs(self.upper[k])) + shift
        table = np.zeros((len(self.bodies), self.nv))
        for b, body in enumerate(self.bodies):
            length = 0.0  # bound of the distance from body b's joint origin to joint jid's
            for jid in self._ancestors(body.joint_id):  # body joint first, root last
                if jid in dof_of_joint:
                    k = dof_of_joint[jid]
                    rate = 1.0 if jid in slide else length + body.reach
                    table[b, k] = max(table[b, k], scale[jid] * rate)
                # |o_j - o_parent(j)|: the joint placement's offset, plus the slide if prismatic.
                length += float(np.linalg.norm(model.jointPlacements[jid].translation))
                length += slide.get(jid, 0.0)
        self._dof_of_joint = dof_of_joint
        return table

    def motion_bound(self, dq: FloatArray) -> FloatArray:
        """Upper bound (B,) of each body's point displacement, metres, for a joint step dq (nv,)."""
        return self._dof_reach @ np.abs(dq)

    def body_rates(self, bodies: Iterable[int]) -> FloatArray:
        """R[b, k] (len(bodies), nv): how far any point of each body moves per unit of dof k
        (m/rad or m/m); ``motion_bound`` is R @ |dq|."""
        return self._dof_reach[np.asarray(list(bodies), dtype=int)].copy()

    def body_motion_bound(self, body: int, dq: FloatArray) -> float:
        """``motion_bound(dq)[body]`` for one body (index into ``bodies``), metres."""
        return float(self._dof_reach[body] @ np.abs(dq))

    def pair_reach(self, pairs: Iterable[tuple[int, int]]) -> FloatArray:
        """W[p, k]: bound of how fast the gap of body pair p changes per unit of dof k (m/unit).

        A joint above both bodies moves them as one rigid whole, which leaves their distance
        unchanged, so only the coordinates that drive a joint on one body's chain and not on
        the other's count, each with both bodies' reach (``motion_bound``). For two fingers the
        arm's motion then drops out: play() steps a large arm motion past fingers 4 cm apart in
        one step instead of dozens. The gap changes by at most W @ |dq| along a step dq.
        """
        pairs = [(int(a), int(b)) for a, b in pairs]
        key = tuple(pairs)
        # Every World needs its robot's self pairs' (half of building one); the kinematics of a
        # robot never change, so the table is computed once (read-only, shared).
        cache: dict[Any, FloatArray] = self.__dict__.setdefault("_pair_reach_cache", {})
        if key not in cache:
            W = self._pair_reach(pairs)
            W.setflags(write=False)
            cache[key] = W
        return cache[key]

    def _pair_reach(self, pairs: list[tuple[int, int]]) -> FloatArray:
        W = np.zeros((len(pairs), self.nv))
        for p, (a, b) in enumerate(pairs):
            chains = [set(self._ancestors(self.bodies[x].joint_id)) for x in (a, b)]
            for k in range(self.nv):
                on = [{j for j in c if self._dof_of_joint.get(j) == k} for c in chains]
                if on[0] != on[1]:
                    W[p, k] = self._dof_reach[a, k] + self._dof_reach[b, k]
        return W

    def __repr__(self) -> str:
        return (f"Robot({self.name!r}, nq={self.nq}, bodies={len(self.bodies)}, "
                f"fingertips={list(self.hand.fingertips)})")


def _names(value: Any, key: str, what: str) -> tuple[str, ...]:
    """A config list of names; a bare string would otherwise split into one-letter names."""
    if isinstance(value, (str, bytes)) or not isinstance(value, Iterable) or not all(
            isinstance(v, str) for v in value):
        raise InputError(f"hand config: {key} must be {what}, got {value!r}")
    return tuple(value)


def default_urdf_path() -> Path:
    """Path of the bundled Schunk arm + SDH URDF (package data, independent of the cwd)."""
    return Path(str(resources.files("uagrasp.urdf").joinpath("schunk_sdh.urdf")))


def nearest_names(name: str, names: Iterable[str], n: int = 5) -> list[str]:
    """The ``n`` names most similar to ``name`` (for error messages naming a misspelt name)."""
    import difflib

    names = list(names)
    close = difflib.get_close_matches(name, names, n=n, cutoff=0.3)
    return close or names[:n]


def _body_distance(a: Body, b: Body, data: Any) -> float:
    ta = data.oMi[a.joint_id].homogeneous @ a.placement
    tb = data.oMi[b.joint_id].homogeneous @ b.placement
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    return float(coal.distance(a.geometry, coal_transform(ta), b.geometry, coal_transform(tb),
                               req, res))


def joint_driver(model: Any, jid: int) -> tuple[int, float, float] | None:
    """(the coordinate k that moves joint ``jid`` of a Pinocchio model, scaling, offset): the
    joint's position is offset + scaling * q[k] (rad or m). A 1-DOF joint drives itself
    (scaling 1, offset 0); a mimic joint (``JointModelMimic``) its driver's coordinate with the
    URDF's multiplier and offset. None for any other joint (fixed, free, spherical)."""
    joint = model.joints[jid]
    if joint.nq == 1:
        return int(joint.idx_q), 1.0, 0.0
    if joint.shortname() == "JointModelMimic":
        mimic = joint.extract()
        return int(mimic.idx_v), float(mimic.scaling), float(mimic.offset)
    return None


def coal_transform(T: FloatArray) -> Any:
    """coal.Transform3s of a pose T (4, 4)."""
    return coal.Transform3s(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


__all__ = ["Body", "HandSpec", "Robot", "convex_hull", "convexify", "default_urdf_path",
           "load_visual", "nearest_names"]
