"""The meshcat scene of a run: static geometry (table, truth, robot) and one animation."""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import trimesh

from uagrasp.errors import InputError
from uagrasp.experiments.recording.beliefs import belief_meshes, decimate
from uagrasp.experiments.recording.timeline import Timeline, build_timeline
from uagrasp.types import FloatArray

if TYPE_CHECKING:
    from uagrasp.experiments.loop import Episode
    from uagrasp.robot.model import Robot

log = logging.getLogger("uagrasp.experiments.recording")  # one logger for the package

CONTACT_RADIUS = 0.007
"""Radius (m) of a contact marker."""

# Colours (0xRRGGBB). Fig. 3: truth transparent grey, belief blue, contacts red.
ROBOT_COLOR = 0xE3A33B
TRUTH_COLOR = 0x8C8C8C
TRUTH_OPACITY = 0.35
BELIEF_COLOR = 0x2457E6
BELIEF_OPACITY = 0.75
OBSERVATION_COLOR = 0xE01010
OTHER_CONTACT_COLOR = 0xFF9A00
TABLE_COLOR = 0xD8D8D0

ROOT = "uagrasp"
"""The meshcat path under which a run's scene is drawn (``/meshcat/uagrasp/...``)."""
LIFT_OBJECT = "lift_object"
"""The node (under ROOT) of the true object as the lift tests move it (outcome.lift): shown
during the lift phases only, the resting truth hidden meanwhile."""


class _InProcessWindow:
    """meshcat's ViewerWindow without a server: keeps the scene as the server would.

    ``send`` / ``get_scene`` mirror meshcat.visualizer.ViewerWindow; the scene tree and the
    static HTML come from meshcat's own server code (ZMQWebSocketBridge.handle_zmq), run
    in-process with no socket: recording needs no port, no subprocess and no network.
    Floats are packed in single precision (the viewer draws in float32 anyway), which halves
    the animation's size.
    """

    class _Replies:
        def __init__(self) -> None:
            self.last = b""

        def send(self, data: bytes) -> None:
            self.last = data

    def __init__(self) -> None:
        _meshcat()
        from meshcat.servers.tree import SceneTree
        from meshcat.servers.zmqserver import ZMQWebSocketBridge

        self._replies = self._Replies()
        bridge = ZMQWebSocketBridge.__new__(ZMQWebSocketBridge)
        bridge.tree = SceneTree()
        bridge.websocket_pool = set()
        bridge.zmq_socket = self._replies
        bridge.web_url = ""
        self._bridge = bridge

    def send(self, command: Any) -> None:
        import umsgpack

        data = command.lower()
        self._bridge.handle_zmq([data["type"].encode("utf-8"), data["path"].encode("utf-8"),
                                 umsgpack.packb(data, force_float_precision="single")])
        if self._replies.last != b"ok":
            raise RuntimeError(f"meshcat scene rejected a {data['type']} command: "
                               f"{self._replies.last[:200]!r}")

    def get_scene(self) -> str:
        self._bridge.handle_zmq([b"get_scene"])
        return self._replies.last.decode("utf-8")


def _meshcat() -> Any:
    """meshcat, imported without its DeprecationWarning (0.3.2 imports zmq.eventloop.ioloop)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        import meshcat
        import meshcat.servers.zmqserver
    return meshcat


def _rgb(color: int) -> tuple[float, float, float]:
    return ((color >> 16 & 255) / 255, (color >> 8 & 255) / 255, (color & 255) / 255)


def _mesh_geometry(mesh: trimesh.Trimesh) -> Any:
    import meshcat.geometry as mg

    return mg.TriangularMeshGeometry(np.asarray(mesh.vertices), np.asarray(mesh.faces))


def _body_geometry(body: Any) -> Any | None:
    """meshcat geometry of a robot body in its own frame (body.placement puts it on its joint)."""
    return _shape_geometry(body.geometry)


MAX_VISUAL_FACES = 1500
"""Triangles per visual mesh of the robot in recordings: a Panda link's 20 000 become 1 500
(``decimate``), so a recording stays a few MB."""

_VISUAL_CACHE: dict[tuple[str, tuple[float, ...]], Any] = {}


def _bvh_mesh(g: Any, key: tuple[str, tuple[float, ...]]) -> Any:
    """A coal BVH (a visual mesh as Pinocchio loaded it) as decimated meshcat geometry."""
    if key[0] and key in _VISUAL_CACHE:
        return _VISUAL_CACHE[key]
    V = np.asarray(g.vertices(), dtype=float)
    F = np.array([[g.tri_indices(i)[k] for k in range(3)] for i in range(int(g.num_tris))],
                 dtype=np.int64).reshape(-1, 3)
    geometry = _mesh_geometry(decimate(trimesh.Trimesh(V, F, process=False), MAX_VISUAL_FACES))
    if key[0]:
        _VISUAL_CACHE[key] = geometry
    return geometry


def _shape_geometry(g: Any, key: tuple[str, tuple[float, ...]] = ("", ())) -> Any | None:
    """meshcat geometry of a coal shape in its own frame (None for a type not drawn)."""
    import coal
    import meshcat.geometry as mg

    if isinstance(g, coal.BVHModelBase):
        return _bvh_mesh(g, key)
    if isinstance(g, coal.ConvexBase):
        hull = trimesh.Trimesh(np.array(g.points()), process=False).convex_hull
        return _mesh_geometry(hull)
    if isinstance(g, coal.Capsule):
        return _mesh_geometry(trimesh.creation.capsule(height=2.0 * float(g.halfLength),
                                                       radius=float(g.radius), count=[12, 8]))
    if isinstance(g, coal.Box):
        return mg.Box([2.0 * float(x) for x in g.halfSide])
    if isinstance(g, coal.Sphere):
        return mg.Sphere(float(g.radius))
    if isinstance(g, coal.Cylinder):
        return _mesh_geometry(trimesh.creation.cylinder(radius=float(g.radius),
                                                        height=2.0 * float(g.halfLength),
                                                        sections=16))
    return None


def _grasp_name(g: int, n: int) -> str:
    return f"grasp_{g:0{max(2, len(str(n)))}d}"


def _track(name: str, jstype: str, times: Sequence[float], values: Sequence[Any]) -> Any:
    from meshcat.animation import AnimationTrack

    return AnimationTrack(name, jstype, [float(t) for t in times], list(values))


def _thin(times: FloatArray, values: FloatArray, tol: float = 1e-7) -> np.ndarray:
    """Indices of keyframes to keep: interior keys of a constant run are dropped (the linear
    interpolation between the run's ends is the same)."""
    n = len(times)
    if n <= 2:
        return np.arange(n)
    same_prev = np.r_[False, np.all(np.abs(np.diff(values, axis=0)) <= tol, axis=1)]
    same_next = np.r_[same_prev[1:], False]
    return np.flatnonzero(~(same_prev & same_next))


def _quaternions_xyzw(R: FloatArray) -> FloatArray:
    """Unit quaternions (F, 4) as three.js wants them (x, y, z, w) of rotations (F, 3, 3)."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(R).as_quat()  # (x, y, z, w)
    # Keep consecutive quaternions in one hemisphere, so that thinning sees constant runs.
    for i in range(1, len(q)):
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    return q


def _visibility(times: Sequence[float], values: Sequence[bool], duration: float) -> Any:
    t = list(times) + [duration]
    v = list(values) + [values[-1]]
    return _track("visible", "boolean", t, v)


def draw_episode(vis: Any, episode: Episode, robot: Robot, timeline: Timeline | None = None,
                 beliefs: Sequence[trimesh.Trimesh] | None = None) -> Timeline:
    """Draw a run into a meshcat Visualizer: static geometry once, then one animation.

    Scene paths (under the visualizer's root, e.g. ``/meshcat``): ``uagrasp/robot/<joint>/
    <body>``, ``uagrasp/truth``, ``uagrasp/table``, ``uagrasp/initial_observation``,
    ``uagrasp/grasp_NN/belief``, ``uagrasp/grasp_NN/contact_MM``, and with lift tests
    (outcome.lift) ``uagrasp/lift_object``.
    """
    import meshcat.geometry as mg
    import pinocchio as pin
    from meshcat.animation import Animation, AnimationClip

    timeline = timeline if timeline is not None else build_timeline(episode, robot)
    beliefs = list(beliefs) if beliefs is not None else belief_meshes(episode)
    if len(beliefs) != len(timeline.grasps):
        raise InputError(f"{len(beliefs)} belief meshes for {len(timeline.grasps)} grasps")
    duration = timeline.duration
    root = draw_scene(vis, episode.scene, robot, timeline.configurations[0])
    marker = mg.Sphere(CONTACT_RADIUS)
    animation = Animation(default_framerate=1)  # keyframe "frames" are seconds

    def clip(path: Any, *tracks: Any) -> None:
        animation.clips[path.path] = AnimationClip(tracks={t.name: t for t in tracks}, fps=1)

    # The robot's joints move (its bodies' geometry was set once, on their joint's node).
    model = robot.model
    data = model.createData()
    joints = _drawn_joints(robot)
    F = len(timeline.times)
    poses = {j: np.zeros((F, 4, 4)) for j in joints}
    for i, q in enumerate(timeline.configurations):
        pin.forwardKinematics(model, data, q)
        for j in joints:
            poses[j][i] = data.oMi[j].homogeneous
    for j in joints:
        node = root["robot"][model.names[j]]
        T = poses[j]
        if j == 0:
            continue  # the world: fixed
        quat = _quaternions_xyzw(T[:, :3, :3])
        keep = _thin(timeline.times, np.hstack([T[:, :3, 3], quat]))
        times = timeline.times[keep]
        clip(node, _track("position", "vector3", times, T[keep, :3, 3].tolist()),
             _track("quaternion", "quaternion", times, quat[keep].tolist()))

    # Beliefs: one per grasp, shown from its update to the next; a belief equal to the one
    # before it (a grasp without object contact) is drawn once, its window extended.
    n = len(timeline.grasps)
    # Slightly transparent, so that contacts inside it and the truth behind it show.
    material = mg.MeshLambertMaterial(color=BELIEF_COLOR, opacity=BELIEF_OPACITY,
                                      transparent=True, depthWrite=False)
    owner = _belief_owners(beliefs)
    for k, window in enumerate(timeline.grasps):
        if owner[k] != k:
            continue
        last = max(i for i in range(len(owner)) if owner[i] == k)
        bnode = root[_grasp_name(window.grasp, n)]["belief"]
        if len(beliefs[k].faces):
            bnode.set_object(_mesh_geometry(beliefs[k]), material)
        shown, until = timeline.belief_window(k)[0], timeline.belief_window(last)[1]
        keys = [0.0, shown] + ([until] if until < duration else [])
        vals = [False, True] + ([False] if until < duration else [])
        clip(bnode, _visibility(keys, vals, duration))
    # Contacts: from the moment they are made.
    for window in timeline.grasps:
        gnode = root[_grasp_name(window.grasp, n)]
        for mark in window.contacts:
            cnode = gnode[f"contact_{mark.index:02d}"]
            color = OBSERVATION_COLOR if mark.observation else OTHER_CONTACT_COLOR
            cnode.set_object(marker, mg.MeshLambertMaterial(color=color))
            cnode.set_transform(_translation(mark.point))
            clip(cnode, _visibility([0.0, mark.time], [False, True], duration))
    _draw_lifts(root, episode.scene, timeline, clip)
    vis.set_animation(animation, play=True, repetitions=1)
    return timeline


def _draw_lifts(root: Any, scene: Any, timeline: Timeline, clip: Callable[..., None]) -> None:
    """The lift tests (outcome.lift), if any: the true object on its own node (LIFT_OBJECT),
    in the truth's colours, shown and moved only during each lift (from its ``start`` to its
    ``reset``), the resting truth hidden meanwhile. Nothing is drawn without lifts."""
    import meshcat.geometry as mg

    lifts = [w.lift for w in timeline.grasps if w.lift is not None]
    if not lifts:
        return
    duration = timeline.duration
    node = root[LIFT_OBJECT]
    node.set_object(_mesh_geometry(scene.true_object.mesh()),
                    mg.MeshPhongMaterial(color=TRUTH_COLOR, opacity=TRUTH_OPACITY,
                                         transparent=True, depthWrite=False))
    node["<object>"].set_property("castShadow", False)
    node["<object>"].set_property("receiveShadow", False)
    times = np.concatenate([lift.times for lift in lifts])
    D = np.concatenate([lift.object for lift in lifts])
    quat = _quaternions_xyzw(D[:, :3, :3])
    keep = _thin(times, np.hstack([D[:, :3, 3], quat]))
    shown = [t for lift in lifts for t in (lift.start, lift.reset)]
    clip(node, _track("position", "vector3", times[keep], D[keep, :3, 3].tolist()),
         _track("quaternion", "quaternion", times[keep], quat[keep].tolist()),
         _visibility([0.0, *shown], [False, *[True, False] * len(lifts)], duration))
    clip(root["truth"], _visibility([0.0, *shown], [True, *[False, True] * len(lifts)],
                                    duration))


def draw_scene(vis: Any, scene: Any, robot: Robot, q: FloatArray | None = None) -> Any:
    """Replace the drawing by a scene's static part: camera, table, truth (transparent grey),
    the initial observation and the robot at ``q`` (default its home). Returns the root node.
    """
    import meshcat.geometry as mg
    import pinocchio as pin

    root = vis[ROOT]
    root.delete()
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)
    _set_camera(vis, scene)  # after the delete: it sets the root's transform
    root["table"].set_object(_mesh_geometry(scene.table.mesh()),
                             mg.MeshLambertMaterial(color=TABLE_COLOR))
    root["truth"].set_object(_mesh_geometry(scene.true_object.mesh()),
                             mg.MeshPhongMaterial(color=TRUTH_COLOR, opacity=TRUTH_OPACITY,
                                                  transparent=True, depthWrite=False))
    # A transparent body's own shadow would stripe it.
    root["truth/<object>"].set_property("castShadow", False)
    root["truth/<object>"].set_property("receiveShadow", False)
    root["initial_observation"].set_object(mg.Sphere(CONTACT_RADIUS),
                                           mg.MeshLambertMaterial(color=OBSERVATION_COLOR))
    root["initial_observation"].set_transform(_translation(scene.initial_point))
    # The robot: geometry once per body, fixed on its joint's node (only joints move). A robot
    # with visual meshes (example-robot-data's) is drawn with them instead of its collision
    # bodies.
    model = robot.model
    visual = getattr(robot, "visual", None)
    if visual is not None:
        for obj in visual.geometryObjects:
            geometry = _shape_geometry(obj.geometry, (str(obj.meshPath),
                                                      tuple(float(v) for v in obj.meshScale)))
            if geometry is None:
                continue
            node = root["robot"][model.names[obj.parentJoint]][obj.name]
            node.set_object(geometry, mg.MeshLambertMaterial(color=ROBOT_COLOR))
            node.set_transform(np.asarray(obj.placement.homogeneous, dtype=float))
    for body in robot.bodies if visual is None else ():
        geometry = _body_geometry(body)
        if geometry is None:
            log.warning("recording: robot body %s has a geometry type (%s) that is not drawn",
                        body.name, type(body.geometry).__name__)
            continue
        node = root["robot"][model.names[body.joint_id]][body.name]
        node.set_object(geometry, mg.MeshLambertMaterial(color=ROBOT_COLOR))
        node.set_transform(np.asarray(body.placement, dtype=float))
    data = model.createData()
    pin.forwardKinematics(model, data, robot.home if q is None else np.asarray(q, dtype=float))
    for j in _drawn_joints(robot):
        root["robot"][model.names[j]].set_transform(data.oMi[j].homogeneous)
    return root


def _drawn_joints(robot: Any) -> list[int]:
    """Joints that carry drawn geometry (collision bodies, or visual meshes if any)."""
    visual = getattr(robot, "visual", None)
    if visual is not None:
        return sorted({int(o.parentJoint) for o in visual.geometryObjects})
    return sorted({b.joint_id for b in robot.bodies})


def _belief_owners(beliefs: Sequence[trimesh.Trimesh]) -> list[int]:
    """For each grasp index, the index of the first of its run of identical belief meshes."""
    owner: list[int] = []
    for k, mesh in enumerate(beliefs):
        prev = beliefs[k - 1] if k else None
        same = prev is not None and np.array_equal(np.asarray(prev.faces), np.asarray(mesh.faces)) \
            and np.array_equal(np.asarray(prev.vertices), np.asarray(mesh.vertices))
        owner.append(owner[-1] if same else k)
    return owner


def _translation(p: FloatArray) -> FloatArray:
    T = np.eye(4)
    T[:3, 3] = np.asarray(p, dtype=float)
    return T


def _set_camera(vis: Any, scene: Any) -> None:
    """Look at the object from the side of the table, the hand's reach in view.

    meshcat 0.3.2's orbit controls always look at (and turn about) the viewer's world origin,
    so the scene root is shifted to put the point of interest there; the camera sits at an
    offset from it. Everything under the root keeps world coordinates.
    """
    bounds = scene.true_object.bounds()
    target = bounds.mean(axis=0) + np.array([0.0, 0.08, 0.08])
    offset = np.array([0.80, -0.38, 0.34])
    vis[ROOT].set_transform(_translation(-target))
    # The camera sits in meshcat's y-up "rotated" frame: world (x, y, z) -> (x, z, -y).
    camera = vis["/Cameras/default/rotated/<object>"]
    camera.set_property("position", [float(offset[0]), float(offset[2]), float(-offset[1])])
    camera.set_property("fov", 45)
    # A light background: the belief is the only blue thing in the picture.
    vis["/Background"].set_property("top_color", [1.0, 1.0, 1.0])
    vis["/Background"].set_property("bottom_color", [0.82, 0.82, 0.80])
