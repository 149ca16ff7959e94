"""Scenes of the experiment (paper V): a table, one hidden object, one initial observation.

Built-in objects (sizes in metres, resting on the table):
- "small": a cylinder of radius 0.03 and height 0.08, which fits in the hand;
- "long": a box 0.25 x 0.05 x 0.06, explored along one dimension;
- "big": a box 0.16 x 0.14 x 0.12, which needs several approach directions.
Four more built-ins, not in the default set and never tuned on (docs/paper/shapes.md):
- "sphere": a ball of radius 0.045;
- "lblock": an L-shaped block, legs 0.14 x 0.05 and 0.05 x 0.12, 0.10 high (non-convex);
- "bottle": a revolved bottle, body radius 0.035 and 0.10 high, neck radius 0.015, 0.16 tall
  (non-convex);
- "plate": a thin plate 0.18 x 0.12 x 0.025.
Any closed mesh file (STL/OBJ/PLY) can be given instead; it rests on the table with its lowest
point. The object's centre is uniform over SceneSettings.x_range x y_range, with a uniform yaw.
One integer seed determines a sample: object, pose and the initial observation.

Limits, checked before any run (InputError naming the object):
- size: every side of the object's bounding box in MIN_OBJECT_SIZE..MAX_OBJECT_SIZE metres
  (the hand's fingers are ~1 cm thick and open ~0.4 m at most). A mesh whose size fits once
  read in millimetres (or centimetres) gets the hint ``--set scene.mesh_scale=0.001`` (0.01).
- placement: the object rests on the table wherever its centre is drawn, and the placement
  region is within the arm's reach (:func:`arm_reach`).
- the robot's home posture: a drawn pose in which the object touches the robot standing at
  home (a tall object close to the robot) is drawn again, up to MAX_PLACEMENT_TRIES times from
  the sample's own random stream; poses clear at the first draw are the ones of earlier
  versions, so results of objects that fit are unchanged. An object that touches the robot
  wherever it is put is refused up front (:func:`check_placement`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator, MutableMapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uagrasp.errors import InputError
from uagrasp.experiments.settings import SceneSettings
from uagrasp.robot.workspace import Workspace
from uagrasp.robot.world import (
    Box,
    Cylinder,
    MeshShape,
    Shape,
    Sphere,
    WorldObject,
    default_table,
    pose,
)
from uagrasp.types import FloatArray

MIN_OBJECT_SIZE = 0.01
"""Smallest side (m) of an object's bounding box: thinner than a finger, contacts say nothing."""
MAX_OBJECT_SIZE = 0.40
"""Largest side (m) of an object's bounding box: about the hand's widest opening."""
MAX_PLACEMENT_TRIES = 100
"""Poses drawn for one sample before an object is declared impossible to place."""
HOME_CLEARANCE = 1e-3
"""Gap (m) an object keeps from the robot at home; the World refuses less (contact_tolerance)."""


def _lblock() -> MeshShape:
    import trimesh

    a = trimesh.creation.box((0.14, 0.05, 0.10))
    b = trimesh.creation.box((0.05, 0.12, 0.10))
    b.apply_translation((-0.045, 0.035, 0.0))
    return MeshShape(trimesh.boolean.union([a, b], engine="manifold"), "lblock")


def _bottle() -> MeshShape:
    import trimesh

    # (radius, height) profile, closed on the axis; revolved about z.
    profile = np.array([[0.0, 0.0], [0.035, 0.0], [0.035, 0.10], [0.015, 0.13], [0.015, 0.16],
                        [0.0, 0.16]])
    mesh = trimesh.creation.revolve(profile, sections=32)
    mesh.apply_translation((0.0, 0.0, -0.08))
    return MeshShape(mesh, "bottle")


class _Builtins(MutableMapping[str, Shape]):
    """The built-in objects by name, each made at first use (the L-block's mesh union and the
    bottle's revolve cost time that importing this module should not)."""

    def __init__(self, makers: dict[str, Callable[[], Shape]]):
        self._makers = dict(makers)
        self._made: dict[str, Shape] = {}

    def __getitem__(self, name: str) -> Shape:
        if name not in self._made:
            self._made[name] = self._makers[name]()
        return self._made[name]

    def __setitem__(self, name: str, shape: Shape) -> None:
        self._makers[name] = lambda: shape
        self._made[name] = shape

    def __delitem__(self, name: str) -> None:
        del self._makers[name]
        self._made.pop(name, None)

    def __iter__(self) -> Iterator[str]:
        return iter(self._makers)

    def __len__(self) -> int:
        return len(self._makers)


BUILTIN_OBJECTS: MutableMapping[str, Shape] = _Builtins({
    "small": lambda: Cylinder(radius=0.03, height=0.08),
    "long": lambda: Box((0.25, 0.05, 0.06)),
    "big": lambda: Box((0.16, 0.14, 0.12)),
    "sphere": lambda: Sphere(0.045),
    "lblock": _lblock,
    "bottle": _bottle,
    "plate": lambda: Box((0.18, 0.12, 0.025)),
})
# The paper's three (V): lengthy, small, big. The rest are ours, to test beyond them.
PAPER_OBJECTS = ("small", "long", "big")


def convexity(shape: Shape) -> float:
    """Volume of the shape over the volume of its convex hull (1 for a convex shape).

    Below about 0.95 the shape has cavities or concavities that the GP's smooth belief fills:
    eps counts that filled volume as overestimation (and can exceed 1); IoU and Chamfer are the
    fairer measures there.
    """
    mesh = shape.mesh()
    return float(mesh.volume / mesh.convex_hull.volume)


def object_shape(spec: str, mesh_scale: float = 1.0, repair: bool = False) -> Shape:
    """A built-in kind by name, or a closed mesh file by path (``repair``: see
    MeshShape.from_file), checked against the size limits; InputError otherwise."""
    if spec in BUILTIN_OBJECTS:
        return BUILTIN_OBJECTS[spec]
    path = Path(spec)
    if path.suffix.lower() in (".stl", ".obj", ".ply", ".off", ".glb") or path.exists():
        try:
            stamp = path.stat().st_mtime_ns
        except OSError:
            stamp = -1  # MeshShape.from_file says what is wrong with the path
        return _mesh_object(str(path), stamp, float(mesh_scale), bool(repair))
    raise InputError(f"unknown object {spec!r}: use one of {sorted(BUILTIN_OBJECTS)} or a mesh "
                     f"file (.stl, .obj, .ply)")


@functools.lru_cache(maxsize=8)
def _mesh_object(path: str, stamp: int, mesh_scale: float, repair: bool) -> MeshShape:
    """A checked mesh object, read once per process and file version (``stamp``): every sample
    of a sweep draws from the same few objects, and a large mesh takes seconds to prepare."""
    shape = MeshShape.from_file(path, scale=mesh_scale, repair=repair)
    check_object_size(shape, path, mesh_scale)
    return shape


def _fits(extents: FloatArray) -> bool:
    return bool(np.all(extents >= MIN_OBJECT_SIZE) and np.all(extents <= MAX_OBJECT_SIZE))


def check_object_size(shape: Shape, name: str, mesh_scale: float = 1.0) -> None:
    """InputError unless every bounding-box side is in MIN_OBJECT_SIZE..MAX_OBJECT_SIZE metres;
    the message suggests the mesh_scale under which the file's size would fit."""
    extents = 2.0 * np.asarray(shape.half_extents, dtype=float)
    if isinstance(shape, MeshShape):
        extents = np.asarray(shape.mesh().extents, dtype=float)
    if _fits(extents):
        return
    size = " x ".join(f"{e:.4g}" for e in extents)
    hint = ""
    for factor, unit in ((0.001, "millimetres"),):  # the common mistake: CAD files in mm
        if _fits(extents * factor):
            hint = (f"; it fits if the file is in {unit}: --set scene.mesh_scale="
                    f"{mesh_scale * factor:g}")
            break
    raise InputError(f"object {name}: size {size} m (at scene.mesh_scale={mesh_scale:g}) is "
                     f"outside the limits: every side must be {MIN_OBJECT_SIZE:g} to "
                     f"{MAX_OBJECT_SIZE:g} m (the hand's scale){hint}")


def arm_reach(robot: Any) -> tuple[FloatArray, float]:
    """(shoulder position (3,), reach radius in m): the first moving joint's origin at home and
    the largest distance from it to the palm centre over 2,000 random configurations (a fixed
    stream), an estimate from inside of the workspace's radius."""
    import pinocchio as pin

    model, data = robot.model, robot.model.createData()
    pin.forwardKinematics(model, data, robot.home)
    first = min(j for j in range(1, model.njoints) if model.joints[j].nq > 0)
    shoulder = np.array(data.oMi[first].translation)
    frame = robot.frame_id(robot.hand.palm_center)
    rng = np.random.default_rng(0x4EAC4)
    reach = 0.0
    for _ in range(2000):
        q = robot.lower + rng.random(robot.nq) * (robot.upper - robot.lower)
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacement(model, data, frame)
        reach = max(reach, float(np.linalg.norm(data.oMf[frame].translation - shoulder)))
    return shoulder, reach


def check_placement(settings: SceneSettings, robot: Any, clearance: float = HOME_CLEARANCE
                    ) -> None:
    """Before any run: every object of ``settings`` rests on the table wherever it is placed,
    the placement region is within the arm's reach, and a pose clear of the robot at home
    exists (MAX_PLACEMENT_TRIES draws). InputError naming the object and the reason."""
    table = default_table(top=settings.table_top)
    tb = table.bounds()
    shoulder, reach = arm_reach(robot)
    corners = np.array([[x, y, settings.table_top] for x in settings.x_range
                        for y in settings.y_range])
    far = float(np.max(np.linalg.norm(corners - shoulder, axis=1)))
    for name in settings.objects:
        shape = object_shape(name, settings.mesh_scale, settings.repair_mesh)
        radius = float(np.linalg.norm(np.asarray(shape.mesh().extents)[:2])) / 2
        lo = np.array([settings.x_range[0], settings.y_range[0]]) - radius
        hi = np.array([settings.x_range[1], settings.y_range[1]]) + radius
        if np.any(lo < tb[0, :2]) or np.any(hi > tb[1, :2]):
            raise InputError(f"object {name}: placed anywhere in scene.x_range "
                             f"{list(settings.x_range)}"
                             f" x scene.y_range {list(settings.y_range)} it must rest on the table "
                             f"(x {tb[0, 0]:.2f}..{tb[1, 0]:.2f}, "
                             f"y {tb[0, 1]:.2f}..{tb[1, 1]:.2f} m);"
                             f" with its radius {radius:.3f} m it may overhang: narrow the ranges")
        if far - radius > reach:
            raise InputError(f"object {name}: part of the placement region is {far:.2f} m from "
                             f"the arm's shoulder, beyond its reach ({reach:.2f} m): narrow "
                             f"scene.x_range / scene.y_range")
        rng = np.random.default_rng([0x9A5E, len(name)])
        for _ in range(MAX_PLACEMENT_TRIES):
            obj = _place(shape, settings, rng)
            if _clear_of_home(obj, robot, clearance):
                break
        else:
            height = float(np.asarray(shape.mesh().extents)[2])
            raise InputError(f"object {name} (height {height:.3f} m) touches the robot's home "
                             f"posture wherever it is placed in scene.x_range x scene.y_range "
                             f"({MAX_PLACEMENT_TRIES} poses tried): use a smaller object or move "
                             f"the region away from the robot (scene.y_range)")


def _place(shape: Shape, settings: SceneSettings, rng: np.random.Generator) -> WorldObject:
    """A pose drawn from the sample's stream: centre (x, y), yaw, resting on the table top."""
    x = rng.uniform(*settings.x_range)
    y = rng.uniform(*settings.y_range)
    yaw = rng.uniform(*settings.yaw_range)
    T = pose((x, y, 0.0), yaw)
    # Rest the object on the table: its lowest point at the top.
    z_min = float(WorldObject("object", shape, T).bounds()[0, 2])
    T[2, 3] = settings.table_top - z_min
    return WorldObject("object", shape, T)


def _clear_of_home(obj: WorldObject, robot: Any, clearance: float) -> bool:
    from uagrasp.robot.proximity import ProximityModel

    prox = ProximityModel(robot, [obj]).distances(robot.home)
    return bool(np.all(prox > clearance))


@dataclass(frozen=True)
class Scene:
    """One sampled environment.

    Attributes:
        sample: the seed index it came from.
        object_name: built-in kind or mesh path.
        true_object: the hidden object (world pose).
        workspace: the table (and obstacles) the robot knows, world frame.
        initial_point, initial_normal: the initial random observation on the true surface (3,).
    """

    sample: int
    object_name: str
    true_object: WorldObject
    workspace: Workspace
    initial_point: FloatArray
    initial_normal: FloatArray

    @property
    def table(self) -> WorldObject:
        """The workspace's table."""
        assert self.workspace.table is not None  # sample_scene always sets one
        return self.workspace.table

    def metric_box(self, padding: float) -> tuple[FloatArray, FloatArray]:
        """The box (lower (3,), upper (3,)), world frame, metres, in which the belief's
        zero-level mesh is built for the metrics and the recordings: the true object's
        bounding box grown by ``padding`` m, cut at the table top (the table is known and
        solid: belief volume below its top is not counted as object)."""
        bounds = self.true_object.bounds()
        lower = bounds[0] - padding
        upper = bounds[1] + padding
        lower[2] = max(lower[2], float(self.table.bounds()[1, 2]))
        return lower, upper


def sample_scene(settings: SceneSettings, sample: int, seed: int = 0, robot: Any = None,
                 clearance: float = HOME_CLEARANCE) -> Scene:
    """The scene of sample ``sample`` under experiment seed ``seed`` (deterministic).

    With ``robot``, a pose in which the object is within ``clearance`` (m) of the robot at
    home is drawn again from the same stream (see the module docstring); InputError after
    MAX_PLACEMENT_TRIES draws.
    """
    rng = np.random.default_rng([seed, sample, 0x5CE4E])
    name = settings.objects[int(rng.integers(len(settings.objects)))]
    shape = object_shape(name, settings.mesh_scale, settings.repair_mesh)
    for _ in range(MAX_PLACEMENT_TRIES):
        obj = _place(shape, settings, rng)
        if robot is None or _clear_of_home(obj, robot, clearance):
            break
    else:
        raise InputError(f"sample {sample}: object {name} touches the robot's home posture in "
                         f"all {MAX_PLACEMENT_TRIES} poses drawn; move scene.y_range away from "
                         f"the robot")
    table = default_table(top=settings.table_top)
    # The initial observation: a random surface point the hand could touch (not the face on
    # the table, whose outward normal points into it).
    for _ in range(1000):
        p, n = obj.sample_surface(1, rng)
        if n[0, 2] > -0.5 and p[0, 2] > settings.table_top + 0.005:
            break
    return Scene(sample, name, obj, Workspace(table), p[0], n[0])
