"""MJCF for MuJoCo, written from a Robot, a table and the true object (the lift test's scene).

The robot's MJCF is written from its Pinocchio model and its collision bodies, not imported from
its URDF: composed presets (the Panda with the Allegro hand appended, joints locked, links
removed) exist only as a Pinocchio model, and writing every robot the same way keeps MuJoCo's
world exactly the one the planner and ``World.close`` saw: the same joint placements and axes,
the same capsules, boxes, spheres and convex hulls (MuJoCo collides a mesh as its convex hull,
which is what ``Robot.bodies`` holds already). One MuJoCo body per Pinocchio joint, at the
joint's placement in its parent's frame, carrying the joint's fused inertia (``model.inertias``)
and the bodies of ``Robot.bodies`` on that joint; bodies on the universe (joint 0) are static
world geoms. A mimic joint (the SDH's f2 knuckle) is a joint of its own tied to its driver by a
joint equality (q_mimic = offset + scaling * q_driver), so it stays coupled.

Collision filter: robot geoms do not collide with each other (``World.close`` already stopped
each finger at its self-contacts; MuJoCo's soft contacts would make neighbours by design push
apart), but with the object and the table; the object collides with both.

Non-convex mesh objects are decomposed into convex parts by CoACD (:func:`convex_parts`), cached
in memory by the mesh's hash and on disk (``UAGRASP_COACD_CACHE``, default
``$XDG_CACHE_HOME/uagrasp/coacd`` or ``~/.cache/uagrasp/coacd``).

Units: metres, radians, kilograms. Quaternions are MuJoCo's (w, x, y, z).
"""

from __future__ import annotations

import functools
import hashlib
import os
import threading
import weakref
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from uagrasp.errors import InputError
from uagrasp.robot.model import Robot, joint_driver
from uagrasp.robot.world import Box, Cylinder, MeshShape, Shape, Sphere, WorldObject
from uagrasp.types import FloatArray

CONVEX_ENOUGH = 0.995
"""A mesh whose volume is at least this fraction of its hull's is simulated as its hull."""

COACD_THRESHOLD = 0.05
"""CoACD's concavity threshold (its default): smaller gives more, tighter parts."""

COACD_MAX_PARTS = 32
"""At most this many convex parts per mesh (CoACD merges beyond it)."""

MIN_LINK_MASS = 1e-3
"""kg: MuJoCo refuses a moving body without mass; a joint that carries none gets this much."""

MIN_LINK_INERTIA = 1e-7
"""kg m^2: the same floor for the principal moments of a moving body."""

ROBOT_CONTYPE, ROBOT_CONAFFINITY = 2, 1
"""Collision bits: robot geoms collide with the object and table (1 | 2) but not each other."""

WORLD_CONTYPE, WORLD_CONAFFINITY = 1, 3


def _f(values: Any) -> str:
    """Numbers as MJCF text (repr precision: the model is the one Pinocchio has)."""
    return " ".join(repr(float(v)) for v in np.ravel(values))


def _quat(R: FloatArray) -> FloatArray:
    """(w, x, y, z) of a rotation matrix (3, 3)."""
    x, y, z, w = pin.Quaternion(np.asarray(R, dtype=float)).coeffs()
    return np.array([w, x, y, z])


def _pose_attrs(T: FloatArray) -> str:
    return f'pos="{_f(T[:3, 3])}" quat="{_f(_quat(T[:3, :3]))}"'


# --- the robot ------------------------------------------------------------------------------
@dataclass(frozen=True)
class RobotMjcf:
    """The robot's part of a scene, written once per Robot (:func:`robot_mjcf`).

    Attributes:
        bodies: the worldbody fragment (static geoms and the body tree).
        assets: the mesh assets of the robot's convex hulls.
        equality: the joint equalities of mimic joints.
        joints: the MuJoCo joint name of each coordinate of q (nq,), in the Robot's q order.
        hinge: per coordinate (nq,), True for a revolute joint, False for a prismatic one.
        geom_finger: per robot geom name, the finger it belongs to (HandSpec order) or -1.
        mimics: per mimic joint, (its joint, its driver's joint, offset, scaling):
            q_mimic = offset + scaling * q_driver.
        palm_site: the site at the hand's ``palm_center`` frame.
    """

    bodies: str
    assets: str
    equality: str
    joints: tuple[str, ...]
    hinge: tuple[bool, ...]
    geom_finger: dict[str, int]
    mimics: tuple[tuple[str, str, float, float], ...] = ()
    palm_site: str = "palm_center"


_ROBOTS: weakref.WeakKeyDictionary[Robot, RobotMjcf] = weakref.WeakKeyDictionary()


def robot_mjcf(robot: Robot) -> RobotMjcf:
    """The MJCF of ``robot`` (cached per Robot instance: its model does not change)."""
    if robot not in _ROBOTS:
        _ROBOTS[robot] = _write_robot(robot)
    return _ROBOTS[robot]


def _joint_motion(robot: Robot, jid: int) -> tuple[str, FloatArray, float, float, int]:
    """(MJCF type, axis (3,) in the joint frame, scaling, offset, driving coordinate) of joint
    ``jid``, read from the motion Pinocchio computes (the same for aligned, unaligned and mimic
    joints): the joint's own motion is exp(axis * (offset + scaling * q[driver]))."""
    model = robot.model
    joint = model.joints[jid]
    driver = joint_driver(model, jid)
    if driver is not None:
        k, scaling, offset = driver
    else:
        raise InputError(f"{robot.name}: joint {model.names[jid]!r} ({joint.shortname()}) has "
                         f"no MuJoCo counterpart here (1-DOF joints and mimic joints only)")
    data = model.createData()
    q = np.zeros(model.nq)
    q[k] = (0.5 - offset) / scaling  # the joint's own value becomes 0.5
    pin.forwardKinematics(model, data, q)
    parent = int(model.parents[jid])
    motion = pin.log6((data.oMi[parent] * model.jointPlacements[jid]).inverse() * data.oMi[jid])
    angular, linear = np.array(motion.angular) / 0.5, np.array(motion.linear) / 0.5
    if np.linalg.norm(angular) > 1e-9 and np.linalg.norm(linear) < 1e-9:
        return "hinge", angular / np.linalg.norm(angular), scaling, offset, k
    if np.linalg.norm(angular) < 1e-9 and np.linalg.norm(linear) > 1e-9:
        return "slide", linear / np.linalg.norm(linear), scaling, offset, k
    raise InputError(f"{robot.name}: joint {model.names[jid]!r} is neither revolute nor "
                     f"prismatic")


def _inertial(robot: Robot, jid: int) -> str:
    inertia = robot.model.inertias[jid]
    mass = max(float(inertia.mass), MIN_LINK_MASS)
    I = np.array(inertia.inertia, dtype=float)
    w, V = np.linalg.eigh(0.5 * (I + I.T))
    I = V @ np.diag(np.maximum(w, MIN_LINK_INERTIA)) @ V.T
    full = (I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2])
    return f'<inertial pos="{_f(inertia.lever)}" mass="{mass!r}" fullinertia="{_f(full)}"/>'


def _robot_geom(name: str, geometry: Any, placement: FloatArray) -> tuple[str, str]:
    """(geom element, mesh asset or "") of one collision body."""
    attrs = (f'name="{name}" {_pose_attrs(placement)} contype="{ROBOT_CONTYPE}" '
             f'conaffinity="{ROBOT_CONAFFINITY}" class="robot"')
    if isinstance(geometry, coal.Capsule):
        return (f'<geom type="capsule" size="{geometry.radius!r} {geometry.halfLength!r}" '
                f'{attrs}/>', "")
    if isinstance(geometry, coal.Box):
        return f'<geom type="box" size="{_f(geometry.halfSide)}" {attrs}/>', ""
    if isinstance(geometry, coal.Sphere):
        return f'<geom type="sphere" size="{geometry.radius!r}" {attrs}/>', ""
    if isinstance(geometry, coal.ConvexBase):
        points = np.asarray(geometry.points(), dtype=float)
        return (f'<geom type="mesh" mesh="{name}" {attrs}/>',
                f'<mesh name="{name}" vertex="{_f(points)}"/>')
    raise InputError(f"robot body {name}: collision geometry {type(geometry).__name__} has no "
                     f"MuJoCo counterpart here (capsule, box, sphere or convex hull)")


def _write_robot(robot: Robot) -> RobotMjcf:
    model = robot.model
    children: dict[int, list[int]] = {j: [] for j in range(model.njoints)}
    for jid in range(1, model.njoints):
        children[int(model.parents[jid])].append(jid)
    geoms: dict[int, list[str]] = {j: [] for j in range(model.njoints)}
    assets: list[str] = []
    geom_finger: dict[str, int] = {}
    for k, body in enumerate(robot.bodies):
        name = f"rb{k}"
        geom, asset = _robot_geom(name, body.geometry, body.placement)
        geoms[body.joint_id].append(geom)
        assets.append(asset)
        geom_finger[name] = body.finger
    palm = model.frames[robot.frame_id(robot.hand.palm_center)]
    geoms[int(palm.parentJoint)].append(
        f'<site name="palm_center" {_pose_attrs(palm.placement.homogeneous)} size="0.005"/>')
    joints: list[str] = [""] * robot.nq
    hinge: list[bool] = [True] * robot.nq
    equality: list[str] = []
    mimics: list[tuple[str, str, float, float]] = []
    finger_dofs = {d for f in robot.finger_dofs for d in f}
    joint_of_dof = {int(model.joints[j].idx_q): j for j in range(1, model.njoints)
                    if model.joints[j].nq == 1}

    def subtree(jid: int) -> str:
        kind, axis, scaling, offset, k = _joint_motion(robot, jid)
        name = f"rj{jid}"
        cls = "finger" if k in finger_dofs else "arm"
        if model.joints[jid].nq == 1:
            joints[k], hinge[k] = name, kind == "hinge"
            lo, hi = float(model.lowerPositionLimit[k]), float(model.upperPositionLimit[k])
            limit = f'limited="true" range="{lo!r} {hi!r}"'
        else:  # a mimic joint: no coordinate of its own, no limit (its driver has them)
            limit = 'limited="false"'
            driver = f"rj{joint_of_dof[k]}"
            equality.append(f'<joint joint1="{name}" joint2="{driver}" '
                            f'polycoef="{offset!r} {scaling!r} 0 0 0"/>')
            mimics.append((name, driver, offset, scaling))
        inner = "".join([f'<joint name="{name}" type="{kind}" axis="{_f(axis)}" {limit} '
                         f'class="{cls}"/>', _inertial(robot, jid), *geoms[jid],
                         *(subtree(c) for c in children[jid])])
        return (f'<body name="rl{jid}" {_pose_attrs(model.jointPlacements[jid].homogeneous)} '
                f'gravcomp="1">{inner}</body>')

    tree = "".join([*geoms[0], *(subtree(c) for c in children[0])])
    return RobotMjcf(tree, "".join(assets), "".join(equality), tuple(joints), tuple(hinge),
                     geom_finger, tuple(mimics))


# --- the object and the table ---------------------------------------------------------------
_PARTS: dict[str, list[FloatArray]] = {}
_PARTS_LOCK = threading.Lock()


def coacd_cache_dir() -> Path:
    """Where convex decompositions are kept: ``UAGRASP_COACD_CACHE``, else
    ``$XDG_CACHE_HOME/uagrasp/coacd`` (``~/.cache/uagrasp/coacd``)."""
    env = os.environ.get("UAGRASP_COACD_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "uagrasp" / "coacd"


def mesh_key(vertices: FloatArray, faces: Any) -> str:
    """The cache key of a mesh: a hash of its vertices, faces and the decomposition's
    parameters (a change of either gives a new decomposition)."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(vertices, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(faces, dtype="<i8").tobytes())
    h.update(f"coacd threshold={COACD_THRESHOLD} parts={COACD_MAX_PARTS}".encode())
    return h.hexdigest()[:32]


def convex_parts(shape: MeshShape) -> list[FloatArray]:
    """Convex parts of a mesh object, each the vertices (n, 3) of one part in the shape frame.

    A mesh convex within CONVEX_ENOUGH is its own hull (one part). Otherwise CoACD decomposes
    the collision mesh (seed 0: the same parts on every machine), cached in memory and on disk
    by :func:`mesh_key`; an unreadable cache file is recomputed and replaced.
    """
    mesh = shape.mesh()  # CoACD remeshes it itself (preprocess), so a huge one is no worse
    vertices, faces = np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces)
    key = mesh_key(vertices, faces)
    with _PARTS_LOCK:
        if key in _PARTS:
            return _PARTS[key]
        path = coacd_cache_dir() / f"{key}.npz"
        parts = _read_parts(path)
        if parts is None:
            if mesh.volume >= CONVEX_ENOUGH * mesh.convex_hull.volume:
                parts = [np.asarray(mesh.convex_hull.vertices, dtype=float)]
            else:
                parts = _decompose(vertices, faces)
            _write_parts(path, parts)
        _PARTS[key] = parts
        return parts


def _decompose(vertices: FloatArray, faces: Any) -> list[FloatArray]:
    try:
        import coacd
    except ImportError:
        raise InputError("a non-convex mesh object needs coacd for the lift test: "
                         "pip install coacd") from None
    coacd.set_log_level("error")
    result = coacd.run_coacd(coacd.Mesh(vertices, np.asarray(faces, dtype=np.int64)),
                             threshold=COACD_THRESHOLD, max_convex_hull=COACD_MAX_PARTS, seed=0)
    return [np.asarray(v, dtype=float) for v, _ in result]


def _read_parts(path: Path) -> list[FloatArray] | None:
    try:
        with np.load(path) as data:
            return [np.asarray(data[f"part{i}"], dtype=float) for i in range(int(data["n"]))]
    except (OSError, KeyError, ValueError):
        return None


def _write_parts(path: Path, parts: list[FloatArray]) -> None:
    """Write atomically (a temporary file renamed): parallel workers may race on one key."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.{threading.get_ident()}.tmp.npz")
        arrays: dict[str, Any] = {f"part{i}": p for i, p in enumerate(parts)}
        np.savez(tmp, n=np.array(len(parts)), **arrays)
        os.replace(tmp, path)
    except OSError:
        pass  # a read-only cache costs a recomputation next time, not a failure


def shape_geoms(shape: Shape, prefix: str, assets: list[str]) -> list[str]:
    """The geoms of a shape in its own frame (MJCF elements), mesh assets appended to
    ``assets``: primitives as MuJoCo primitives, a mesh as its convex parts."""
    attrs = f'contype="{WORLD_CONTYPE}" conaffinity="{WORLD_CONAFFINITY}" class="world"'
    if isinstance(shape, Box):
        return [f'<geom name="{prefix}" type="box" size="{_f(np.asarray(shape.size) / 2)}" '
                f'{attrs}/>']
    if isinstance(shape, Sphere):
        return [f'<geom name="{prefix}" type="sphere" size="{shape.radius!r}" {attrs}/>']
    if isinstance(shape, Cylinder):
        return [f'<geom name="{prefix}" type="cylinder" size="{shape.radius!r} '
                f'{shape.height / 2!r}" {attrs}/>']
    if isinstance(shape, MeshShape):
        out = []
        for i, part in enumerate(convex_parts(shape)):
            assets.append(f'<mesh name="{prefix}{i}" vertex="{_f(part)}"/>')
            out.append(f'<geom name="{prefix}{i}" type="mesh" mesh="{prefix}{i}" {attrs}/>')
        return out
    # A capsule or a shape of the user's: its convex hull (exact for convex shapes).
    assets.append(f'<mesh name="{prefix}" vertex="{_f(shape_mass_properties(shape)[2])}"/>')
    return [f'<geom name="{prefix}" type="mesh" mesh="{prefix}" {attrs}/>']


@functools.lru_cache(maxsize=64)
def shape_mass_properties(shape: Shape) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(centre of mass (3,), inertia about it per unit mass (3, 3), m^2; hull vertices (n, 3))
    of a shape in its own frame, from its closed mesh; cached per shape (primitives compare by
    value, meshes by identity), since a sphere's mesh alone takes ~20 ms to build."""
    mesh = shape.mesh()
    I = np.asarray(mesh.moment_inertia, dtype=float) / float(mesh.mass)
    hull = np.asarray(mesh.convex_hull.vertices, dtype=float)
    return np.asarray(mesh.center_mass, dtype=float), I, hull


def object_inertial(shape: Shape, density: float) -> str:
    """The object's inertial element: mass = density x the shape's volume (exact for
    primitives), the centre of mass and inertia of its closed mesh at that density."""
    com, I_unit, _ = shape_mass_properties(shape)
    mass = float(density * shape.volume)
    I = I_unit * mass
    full = (I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2])
    return f'<inertial pos="{_f(com)}" mass="{mass!r}" fullinertia="{_f(full)}"/>'


def world_body(obj: WorldObject, free: bool, density: float, assets: list[str],
               prefix: str) -> str:
    """A WorldObject as MJCF: a free body with its inertia (``free``), else static geoms."""
    geoms = "".join(shape_geoms(obj.shape, prefix, assets))
    if not free:
        return f'<body name="{prefix}" {_pose_attrs(obj.pose)}>{geoms}</body>'
    return (f'<body name="{prefix}" {_pose_attrs(obj.pose)}><freejoint name="{prefix}"/>'
            f'{object_inertial(obj.shape, density)}{geoms}</body>')
