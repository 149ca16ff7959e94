"""What a real hand senses of a contact (issue 33): its tactile pads, its wrist's wrench, and
the space its bodies swept. Paper V: "commonly tactile sensors are only available on very
limited area of the body".

- :class:`Skin` says which robot bodies sense a contact (``sensing.model``): every body (the
  paper's assumption, "body"), the hand's pads ("pads", ``HandSpec.pads``), or named links
  over their whole surface. A pad is a rectangular patch centred at a frame of a link, the
  frame's z its normal. It reads a contact on its patch whose surface faces it (the object's
  normal within ``PadModel.max_angle`` of the pad's): the point quantised to the taxel pitch
  in the pad's plane, the normal the pad face's, each with Gaussian noise.
- :func:`localise` is the contact a wrist force/torque sensor gives when no pad felt it: the
  wrench's line of action (frictionless contact: the force along the object's normal, with
  the sensor's noise) met with the touching link's known surface, where the line enters it.
- :func:`swept_points` is the free space the hand's finger bodies swept along a path: their
  centres, each with its depth inside its own body (the least distance to the object there).

Units: metres, newtons, world frame. Only what the robot knows is read, but for a contact's
true point and normal, from which the simulated sensors make their readings.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from uagrasp.errors import InputError
from uagrasp.robot.model import Robot, coal_transform, nearest_names
from uagrasp.robot.sim import Contact
from uagrasp.types import FloatArray

SENSING_MODELS = ("body", "pads")
"""The named sensing models; any other sensing.model is a list of the robot's links."""


@dataclass(frozen=True)
class Pad:
    """One tactile pad: ``name`` its frame (id ``frame_id``, moving with joint ``joint_id``),
    ``half`` its patch's half extents along the frame's x and y (m)."""

    name: str
    frame_id: int
    joint_id: int
    half: tuple[float, float]


@dataclass(frozen=True)
class PadModel:
    """A pad's reading: taxel ``pitch`` (m; the point is quantised to the taxel centre in the
    pad's plane), the largest angle between the object's normal and the pad's (degrees) at
    which the pad reads, its ``depth``: how far (m) off the pad's plane a point on it may lie
    (the phalanx's curvature), and Gaussian noise on the point (m) and the normal (added to
    the unit vector, then renormalised). The taxel grid has an edge at the pad frame's origin;
    an outer taxel's centre beyond the patch is clipped into it."""

    pitch: float = 0.0034
    max_angle: float = 60.0
    depth: float = 0.01
    point_noise_std: float = 5e-4
    normal_noise_std: float = 0.02


@dataclass(frozen=True)
class Reading:
    """A sensed contact: point and outward normal of the object (world, m), the pad (or
    link) that read it."""

    point: FloatArray
    normal: FloatArray
    sensor: str


def robot_pads(robot: Robot) -> tuple[Pad, ...]:
    """The robot's pads (``robot.hand.pad_patches``); InputError naming an unknown frame."""
    pads = []
    for name, hx, hy in robot.hand.pad_patches:
        fid = robot.frame_id(name)
        pads.append(Pad(name, fid, int(robot.model.frames[fid].parentJoint), (hx, hy)))
    return tuple(pads)


class Skin:
    """Which bodies sense, and what they read (see the module docstring).

    Args:
        robot: the robot.
        model: ("body",), ("pads",) or link names (sensing.model).
        pads: the pad reading's model (``model`` "pads").

    Raises:
        InputError: a link the robot does not have (naming the nearest), or a robot without
            pads under "pads".
    """

    def __init__(self, robot: Robot, model: Sequence[str] = ("body",),
                 pads: PadModel | None = None):
        self.robot = robot
        self.model = tuple(model)
        self.pad_model = pads or PadModel()
        self.pads: tuple[Pad, ...] = ()
        self.links: frozenset[str] = frozenset()
        self._data = robot.model.createData()
        if self.model == ("pads",):
            self.pads = robot_pads(robot)
            if not self.pads:
                raise InputError(f"sensing.model = 'pads': robot {robot.name!r} has no pads "
                                 "(its hand's pads are empty)")
        elif self.model != ("body",):
            known = sorted({b.link for b in robot.bodies})
            bad = [link for link in self.model if link not in known]
            if bad:
                raise InputError(f"sensing.model: {bad[0]!r} is not a link with collision "
                                 f"geometry of {robot.name!r}; nearest: "
                                 f"{nearest_names(bad[0], known)}")
            self.links = frozenset(self.model)

    @property
    def everywhere(self) -> bool:
        """True under "body": every contact is read exactly as detected (the paper)."""
        return self.model == ("body",)

    def read(self, contact: Contact, rng: np.random.Generator | None) -> Reading | None:
        """The reading of an object contact, or None when no sensor felt it. "body" and the
        links return the contact's own point and normal (the loop's sensor noise); a pad its
        quantised, noisy reading (drawn from ``rng``)."""
        body = self.robot.bodies[self.robot.body_index(contact.body)]
        if self.everywhere or body.link in self.links:
            return Reading(contact.point, contact.normal, body.link)
        pads = [p for p in self.pads if p.joint_id == body.joint_id]
        if not pads:
            return None
        if contact.configuration is None:
            raise InputError(f"contact of {contact.body!r}: no configuration to place the pads")
        pin.framesForwardKinematics(self.robot.model, self._data, contact.configuration)
        m = self.pad_model
        cos_max = np.cos(np.radians(m.max_angle))
        for pad in pads:
            frame = self._data.oMf[pad.frame_id]
            R, t = np.asarray(frame.rotation), np.asarray(frame.translation)
            u = R.T @ (contact.true_point - t)
            face = -R[:, 2]  # the object's outward normal at a pad contact points into it
            if (abs(u[0]) > pad.half[0] or abs(u[1]) > pad.half[1] or abs(u[2]) > m.depth
                    or float(contact.true_normal @ face) < cos_max):
                continue
            # the taxel's centre: quantised in the pad's plane, clipped into the patch
            for j in (0, 1):
                cell = (np.floor(u[j] / m.pitch) + 0.5) * m.pitch
                u[j] = float(np.clip(cell, -pad.half[j], pad.half[j]))
            point, normal = t + R @ u, face.copy()
            if rng is not None and m.point_noise_std > 0:
                point = point + rng.normal(0.0, m.point_noise_std, 3)
            if rng is not None and m.normal_noise_std > 0:
                normal = normal + rng.normal(0.0, m.normal_noise_std, 3)
                normal /= np.linalg.norm(normal)
            return Reading(point, normal, pad.name)
        return None


@dataclass(frozen=True)
class WrenchModel:
    """The wrist force/torque sensor at a stop: the contact force's magnitude (N) and the
    Gaussian noise of each force (N) and torque (N m) component."""

    force: float = 5.0
    force_noise_std: float = 0.1
    torque_noise_std: float = 0.005


def localise(robot: Robot, contact: Contact, model: WrenchModel,
             rng: np.random.Generator | None) -> tuple[FloatArray, FloatArray] | None:
    """An unsensed contact located from the wrist's wrench: (point, outward normal), world,
    or None when the wrist cannot feel it (a body the wrist does not carry: the arm before
    it) or the noisy line of action enters none of the hand's bodies.

    The force on the robot is ``model.force`` along the object's outward normal (a
    frictionless contact), the torque its moment about the wrist frame's origin, each with the
    sensor's noise. The line of action, w + f x tau / |f|^2 + s f, is followed along f (from
    the object into the robot) to where it enters the touching body's known geometry (sphere
    tracing on coal's distance): the point. The body is taken as known (the finger that
    stopped, its joints' torques tell): on one line the wrench cannot tell a finger beyond the
    object from the palm before it. The normal is the measured force's direction. Assumes the
    stop's contacts are felt one at a time (the wrench's change at each)."""
    if contact.configuration is None:
        raise InputError(f"contact of {contact.body!r}: no configuration to localise it at")
    wrist_id = robot.frame_id(robot.hand.wrist)
    wrist_joint = int(robot.model.frames[wrist_id].parentJoint)
    if wrist_joint not in robot._ancestors(robot.bodies[robot.body_index(contact.body)].joint_id):
        return None  # the arm before the wrist: its sensor cannot feel that force
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, contact.configuration)
    w = np.asarray(data.oMf[wrist_id].translation)
    f = model.force * contact.true_normal
    tau = np.cross(contact.true_point - w, f)
    if rng is not None:
        f = f + rng.normal(0.0, model.force_noise_std, 3)
        tau = tau + rng.normal(0.0, model.torque_noise_std, 3)
    norm = float(np.linalg.norm(f))
    if norm < 1e-9:
        return None
    d = f / norm
    foot = w + np.cross(f, tau) / norm**2
    body = robot.bodies[robot.body_index(contact.body)]
    T = np.asarray(data.oMi[body.joint_id].homogeneous) @ body.placement
    hit = _enter(body.geometry, T, foot, d, reach=body.reach + 0.1)
    return None if hit is None else (hit, d)


def _enter(geometry: object, T: FloatArray, origin: FloatArray, d: FloatArray,
           reach: float) -> FloatArray | None:
    """Where the line origin + s d (s increasing) enters the convex ``geometry`` at pose T
    (4 x 4), within ``reach`` of the line's point nearest the body's origin; None if it
    misses."""
    probe, tf = coal.Sphere(1e-9), coal_transform(T)
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    s = float(d @ (T[:3, 3] - origin)) - reach
    end = s + 2.0 * reach
    last = np.inf
    for _ in range(400):
        p = origin + s * d
        res.clear()
        gap = coal.distance(geometry, tf, probe, coal_transform(_translation(p)), req, res)
        if gap < 1e-5:
            return p
        if s > end or gap > last:
            return None  # past the line's closest approach (a convex body): missed
        last = gap
        s += gap
    return None


def _translation(p: FloatArray) -> FloatArray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


def swept_points(robot: Robot, path: FloatArray, spacing: float
                 ) -> tuple[FloatArray, FloatArray]:
    """The free space the finger bodies swept along ``path`` (M, nq), followed linearly:
    their geometry's centres wherever the path had moved any body by ``spacing`` (m) since the
    last sample, and each centre's depth inside its own body (m): the object was at least that
    far from the point. Returns points (S, 3) and depths (S,)."""
    bodies = [b for b in robot.bodies if b.finger >= 0]
    if len(path) == 0 or not bodies:
        return np.zeros((0, 3)), np.zeros(0)
    centres, depths = zip(*(_centre(b) for b in bodies))
    data = robot.model.createData()
    configs = [path[0]]
    for a, b in itertools.pairwise(path):
        n = int(np.ceil(float(np.max(robot.motion_bound(b - a), initial=0.0)) / spacing))
        configs += [a + (b - a) * (i / n) for i in range(1, n + 1)]
    out = []
    for q in configs:
        pin.forwardKinematics(robot.model, data, q)
        for body, c in zip(bodies, centres):
            M = data.oMi[body.joint_id]
            out.append(np.asarray(M.rotation) @ c + np.asarray(M.translation))
    return np.array(out).reshape(-1, 3), np.tile(np.array(depths), len(configs))


def _centre(body: object) -> tuple[FloatArray, float]:
    """A body's geometry's centre in its joint's frame and its depth inside the body (m)."""
    geom, T = body.geometry, body.placement  # type: ignore[attr-defined]
    geom.computeLocalAABB()
    centre = T[:3, :3] @ np.asarray(geom.aabb_center) + T[:3, 3]
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    req.enable_signed_distance = True
    gap = coal.distance(geom, coal_transform(T), coal.Sphere(1e-9),
                        coal_transform(_translation(centre)), req, res)
    return centre, max(0.0, -float(gap))


__all__ = ["SENSING_MODELS", "Pad", "PadModel", "Reading", "Skin", "WrenchModel", "localise",
           "robot_pads", "swept_points"]
