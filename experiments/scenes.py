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
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uagrasp.experiments.settings import SceneSettings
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
from uagrasp.errors import InputError
from uagrasp.types import FloatArray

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


BUILTIN_OBJECTS: dict[str, Shape] = {
    "small": Cylinder(radius=0.03, height=0.08),
    "long": Box((0.25, 0.05, 0.06)),
    "big": Box((0.16, 0.14, 0.12)),
    "sphere": Sphere(0.045),
    "lblock": _lblock(),
    "bottle": _bottle(),
    "plate": Box((0.18, 0.12, 0.025)),
}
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


def object_shape(spec: str, mesh_scale: float = 1.0) -> Shape:
    """A built-in kind by name, or a closed mesh file by path; InputError otherwise."""
    if spec in BUILTIN_OBJECTS:
        return BUILTIN_OBJECTS[spec]
    path = Path(spec)
    if path.suffix.lower() in (".stl", ".obj", ".ply", ".off", ".glb") or path.exists():
        return MeshShape.from_file(path, scale=mesh_scale)
    raise InputError(f"unknown object {spec!r}: use one of {sorted(BUILTIN_OBJECTS)} or a mesh "
                     f"file (.stl, .obj, .ply)")


@dataclass(frozen=True)
class Scene:
    """One sampled environment.

    Attributes:
        sample: the seed index it came from.
        object_name: built-in kind or mesh path.
        true_object: the hidden object (world pose).
        table: the table.
        initial_point, initial_normal: the initial random observation on the true surface (3,).
    """

    sample: int
    object_name: str
    true_object: WorldObject
    table: WorldObject
    initial_point: FloatArray
    initial_normal: FloatArray


def sample_scene(settings: SceneSettings, sample: int, seed: int = 0) -> Scene:
    """The scene of sample ``sample`` under experiment seed ``seed`` (deterministic)."""
    rng = np.random.default_rng([seed, sample, 0x5CE4E])
    name = settings.objects[int(rng.integers(len(settings.objects)))]
    shape = object_shape(name, settings.mesh_scale)
    x = rng.uniform(*settings.x_range)
    y = rng.uniform(*settings.y_range)
    yaw = rng.uniform(*settings.yaw_range)
    T = pose((x, y, 0.0), yaw)
    # Rest the object on the table: its lowest point at the table top.
    z_min = float(WorldObject("object", shape, T).bounds()[0, 2])
    T[2, 3] = settings.table_top - z_min
    obj = WorldObject("object", shape, T)
    table = default_table(top=settings.table_top)
    # The initial observation: a random surface point the hand could touch (not the face on
    # the table, whose outward normal points into it).
    for _ in range(1000):
        p, n = obj.sample_surface(1, rng)
        if n[0, 2] > -0.5 and p[0, 2] > settings.table_top + 0.005:
            break
    return Scene(sample, name, obj, table, p[0], n[0])
