"""The simulated world: shapes, placed objects, the table and the hidden true object.

Shapes are described in their own frame (metres) and placed by a pose T_world_object (4 x 4).
Analytic primitives (box, sphere, cylinder, capsule) have exact outward normals; any closed
triangle mesh (STL/OBJ/PLY, read with trimesh) can be an object too, with face normals, and
exact (per-triangle) contact detection through a coal BVH, so non-convex meshes are handled.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import coal
import numpy as np
import trimesh

from uagrasp.checks import as_finite_array, check_closed_mesh
from uagrasp.errors import InputError
from uagrasp.types import FloatArray


class Shape(ABC):
    """A solid in its own frame: collision geometry, a closed mesh and outward normals."""

    kind: str = "shape"

    @abstractmethod
    def coal_geometry(self) -> Any:
        """The coal collision geometry in the shape frame."""

    @abstractmethod
    def mesh(self) -> trimesh.Trimesh:
        """A closed triangle mesh of the surface in the shape frame (for metrics and viewing)."""

    @abstractmethod
    def normals(self, points: FloatArray) -> FloatArray:
        """Outward unit normals (n, 3) at surface points (n, 3) given in the shape frame."""

    @property
    @abstractmethod
    def volume(self) -> float:
        """Volume in m^3 (exact for primitives)."""

    @property
    @abstractmethod
    def half_extents(self) -> FloatArray:
        """Half sizes (3,) of the axis-aligned bounding box in the shape frame, metres."""


def _positive(value: float, name: str) -> float:
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise InputError(f"{name} must be a positive finite length in metres, got {value!r}")
    return value


@dataclass(frozen=True)
class Box(Shape):
    """Axis-aligned box centred at the origin; ``size`` = full edge lengths (3,), metres."""

    size: tuple[float, float, float]
    kind: str = field(default="box", init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "size", tuple(_positive(s, "box size") for s in self.size))

    def coal_geometry(self) -> Any:
        return coal.Box(*self.size)

    def mesh(self) -> trimesh.Trimesh:
        return trimesh.creation.box(extents=self.size)

    def normals(self, points: FloatArray) -> FloatArray:
        h = np.asarray(self.size) / 2
        # The face whose plane is nearest (largest signed excess) owns the point.
        axis = np.argmax(np.abs(points) - h, axis=1)
        n = np.zeros_like(points)
        rows = np.arange(len(points))
        n[rows, axis] = np.sign(points[rows, axis])
        n[n.sum(axis=1) == 0, 2] = 1.0
        return n

    @property
    def volume(self) -> float:
        return float(np.prod(self.size))

    @property
    def half_extents(self) -> FloatArray:
        return np.asarray(self.size) / 2


@dataclass(frozen=True)
class Sphere(Shape):
    """Sphere of ``radius`` (m) centred at the origin."""

    radius: float
    kind: str = field(default="sphere", init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "radius", _positive(self.radius, "sphere radius"))

    def coal_geometry(self) -> Any:
        return coal.Sphere(self.radius)

    def mesh(self) -> trimesh.Trimesh:
        return trimesh.creation.icosphere(subdivisions=4, radius=self.radius)

    def normals(self, points: FloatArray) -> FloatArray:
        return _unit(points, fallback=np.array([0.0, 0.0, 1.0]))

    @property
    def volume(self) -> float:
        return 4.0 / 3.0 * np.pi * self.radius**3

    @property
    def half_extents(self) -> FloatArray:
        return np.full(3, self.radius)


@dataclass(frozen=True)
class Cylinder(Shape):
    """Cylinder along z centred at the origin: ``radius`` and full ``height`` in metres."""

    radius: float
    height: float
    kind: str = field(default="cylinder", init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "radius", _positive(self.radius, "cylinder radius"))
        object.__setattr__(self, "height", _positive(self.height, "cylinder height"))

    def coal_geometry(self) -> Any:
        return coal.Cylinder(self.radius, self.height)

    def mesh(self) -> trimesh.Trimesh:
        return trimesh.creation.cylinder(radius=self.radius, height=self.height, sections=64)

    def normals(self, points: FloatArray) -> FloatArray:
        rho = np.hypot(points[:, 0], points[:, 1])
        side = rho - self.radius >= np.abs(points[:, 2]) - self.height / 2
        n = np.zeros_like(points)
        n[side, :2] = points[side, :2] / np.maximum(rho[side], 1e-12)[:, None]
        n[~side, 2] = np.where(points[~side, 2] >= 0, 1.0, -1.0)
        return n

    @property
    def volume(self) -> float:
        return float(np.pi * self.radius**2 * self.height)

    @property
    def half_extents(self) -> FloatArray:
        return np.array([self.radius, self.radius, self.height / 2])


@dataclass(frozen=True)
class Capsule(Shape):
    """Capsule along z centred at the origin: ``radius`` and axis segment ``length`` (m)."""

    radius: float
    length: float
    kind: str = field(default="capsule", init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "radius", _positive(self.radius, "capsule radius"))
        object.__setattr__(self, "length", _positive(self.length, "capsule length"))

    def coal_geometry(self) -> Any:
        return coal.Capsule(self.radius, self.length)

    def mesh(self) -> trimesh.Trimesh:
        return trimesh.creation.capsule(height=self.length, radius=self.radius, count=[32, 32])

    def normals(self, points: FloatArray) -> FloatArray:
        axis = np.zeros_like(points)
        axis[:, 2] = np.clip(points[:, 2], -self.length / 2, self.length / 2)
        return _unit(points - axis, fallback=np.array([1.0, 0.0, 0.0]))

    @property
    def volume(self) -> float:
        r = self.radius
        return float(np.pi * r**2 * self.length + 4.0 / 3.0 * np.pi * r**3)

    @property
    def half_extents(self) -> FloatArray:
        return np.array([self.radius, self.radius, self.length / 2 + self.radius])


COLLISION_FACE_LIMIT = 20_000
"""Meshes with more faces are simulated on a decimated copy of this many faces (quadric
decimation, checked to stay closed); the metrics keep the original. The bound keeps play() and
close() against a huge mesh as fast as against a modest one, at a surface error far below the
contact tolerance (docs/robot.md, "Large meshes")."""


class MeshShape(Shape):
    """A closed triangle mesh (any STL/OBJ/PLY trimesh reads), in metres, in its own frame.

    Contact detection is exact for non-convex meshes: coal computes per-triangle distances on a
    BVH. The outward normal at a surface point is the normal of the nearest face. Above
    COLLISION_FACE_LIMIT faces, the BVH is built on a decimated copy (``notes`` says so);
    ``mesh()``, the normals and volume stay the original's. ``broad_phase_geometry()`` is the
    convex hull of the collision mesh: a distance to it is a lower bound of the distance to the
    mesh, which lets a ProximityModel skip the exact BVH distance for far bodies.

    Attributes:
        notes: what was done to the mesh on loading (repairs, decimation), one line each.
    """

    kind = "mesh"

    def __init__(self, mesh: trimesh.Trimesh, source: str = "<mesh>",
                 face_limit: int = COLLISION_FACE_LIMIT):
        self.source = source
        self._mesh = check_closed_mesh(mesh, f"mesh {source}", orient=True)
        self.notes: list[str] = []
        self._collision = self._mesh
        if len(self._mesh.faces) > face_limit:
            self._collision = self._decimated(face_limit)
        self._bvh: Any = None
        self._hull: Any = None

    def _decimated(self, face_limit: int) -> trimesh.Trimesh:
        n = len(self._mesh.faces)
        try:
            import fast_simplification

            points, faces = fast_simplification.simplify(
                np.asarray(self._mesh.vertices, dtype=np.float64),
                np.asarray(self._mesh.faces, dtype=np.int64),
                target_reduction=1.0 - face_limit / n)
            copy = check_closed_mesh(trimesh.Trimesh(points, faces, process=False),
                                     f"mesh {self.source}", orient=True)
        except ImportError:
            self.notes.append(f"mesh {self.source}: {n} faces, and fast-simplification is not "
                              f"installed: the simulation uses every face (slow)")
            return self._mesh
        except InputError:
            self.notes.append(f"mesh {self.source}: {n} faces; its decimated copy was not a "
                              f"closed surface, so the simulation uses every face (slow)")
            return self._mesh
        self.notes.append(f"mesh {self.source}: {n} faces; the simulation uses a decimated "
                          f"closed copy of {len(copy.faces)} faces (above "
                          f"{face_limit}), the metrics the original")
        return copy

    @classmethod
    def from_file(cls, path: str | Path, scale: float = 1.0, repair: bool = False) -> MeshShape:
        """Read a mesh file; ``scale`` converts its units to metres. ``repair``: a mesh that is
        not closed is repaired (see :func:`repair_mesh`) and ``notes`` says what changed."""
        path = Path(path)
        if not path.is_file():
            raise InputError(f"mesh file not found: {path}")
        try:
            mesh = trimesh.load(str(path), force="mesh")
        except Exception as exc:  # trimesh raises many kinds on a bad file
            raise InputError(f"could not read mesh {path}: {exc}") from exc
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise InputError(f"mesh {path} holds no triangles")
        if scale != 1.0:
            mesh.apply_scale(_positive(scale, "mesh scale"))
        notes: list[str] = []
        if repair:
            mesh, changes = repair_mesh(mesh, str(path))
            if changes:
                notes.append(f"mesh {path} repaired: {'; '.join(changes)}")
        try:
            shape = cls(mesh, str(path))
        except InputError as exc:
            if repair or "not a closed surface" not in str(exc):
                raise
            raise InputError(f"{exc}; if it is nearly closed (scanned models often have a few "
                             f"degenerate faces) try --repair-mesh") from None
        shape.notes[:0] = notes
        return shape

    def coal_geometry(self) -> Any:
        if self._bvh is None:
            m = self._collision
            bvh = coal.BVHModelOBBRSS()
            bvh.beginModel(len(m.faces), len(m.vertices))
            bvh.addVertices(np.ascontiguousarray(m.vertices, dtype=float))
            bvh.addTriangles(np.ascontiguousarray(m.faces, dtype=np.int64))
            bvh.endModel()
            self._bvh = bvh
        return self._bvh

    def broad_phase_geometry(self) -> Any:
        """The convex hull (coal.Convex) of the collision mesh: it contains the mesh, so the
        distance of a body outside it is a lower bound of the body's distance to the mesh."""
        if self._hull is None:
            hull = self._collision.convex_hull
            self._hull = coal.Convex(_vec3s(hull.vertices), _triangles(hull.faces))
        return self._hull

    @property
    def collision_faces(self) -> int:
        """Faces of the mesh the simulation uses (the decimated copy's, if any)."""
        return len(self._collision.faces)

    def mesh(self) -> trimesh.Trimesh:
        return self._mesh.copy()

    def normals(self, points: FloatArray) -> FloatArray:
        _, _, tri = trimesh.proximity.closest_point(self._mesh, points)
        return np.asarray(self._mesh.face_normals[tri], dtype=float)

    @property
    def volume(self) -> float:
        return float(self._mesh.volume)

    @property
    def half_extents(self) -> FloatArray:
        return np.max(np.abs(self._mesh.bounds), axis=0)

    def __repr__(self) -> str:
        return f"MeshShape({self.source!r}, faces={len(self._mesh.faces)})"


def repair_mesh(mesh: trimesh.Trimesh, source: str = "<mesh>") -> tuple[trimesh.Trimesh, list[str]]:
    """A repaired copy of a nearly closed mesh and what changed (one phrase each): vertices
    merged, degenerate (zero-area) and duplicate faces dropped, unreferenced vertices removed,
    winding made consistent, small holes filled. Non-finite vertices are not repaired."""
    mesh = mesh.copy()
    if not np.all(np.isfinite(mesh.vertices)):
        raise InputError(f"mesh {source}: non-finite vertex coordinates (not repairable)")
    changes: list[str] = []
    v0 = len(mesh.vertices)
    mesh.merge_vertices()
    if len(mesh.vertices) < v0:
        changes.append(f"merged {v0 - len(mesh.vertices)} duplicate vertices")
    f0 = len(mesh.faces)
    mesh.update_faces(mesh.nondegenerate_faces())
    if len(mesh.faces) < f0:
        changes.append(f"dropped {f0 - len(mesh.faces)} degenerate faces")
    f0 = len(mesh.faces)
    mesh.update_faces(mesh.unique_faces())
    if len(mesh.faces) < f0:
        changes.append(f"dropped {f0 - len(mesh.faces)} duplicate faces")
    v0 = len(mesh.vertices)
    mesh.remove_unreferenced_vertices()
    if len(mesh.vertices) < v0:
        changes.append(f"removed {v0 - len(mesh.vertices)} unreferenced vertices")
    if not mesh.is_winding_consistent:
        trimesh.repair.fix_winding(mesh)
        changes.append("made the winding consistent")
    if not mesh.is_watertight:
        f0 = len(mesh.faces)
        trimesh.repair.fill_holes(mesh)
        if len(mesh.faces) > f0:
            changes.append(f"filled holes with {len(mesh.faces) - f0} faces")
    return mesh, changes


def _vec3s(points: Any) -> Any:
    out = coal.StdVec_Vec3s()
    out.extend(np.asarray(p, dtype=float) for p in points)
    return out


def _triangles(faces: Any) -> Any:
    out = coal.StdVec_Triangle()
    out.extend(coal.Triangle(int(a), int(b), int(c)) for a, b, c in faces)
    return out


def _unit(v: FloatArray, fallback: FloatArray) -> FloatArray:
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    out = np.where(norm > 1e-12, v / np.maximum(norm, 1e-300), fallback)
    return out


def pose(position: object = (0.0, 0.0, 0.0), yaw: float = 0.0) -> FloatArray:
    """T_world_object (4, 4) from a position (3,) in metres and a yaw about world z in radians."""
    p = as_finite_array(position, "position", (3,))
    c, s = np.cos(float(yaw)), np.sin(float(yaw))
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = p
    return T


class WorldObject:
    """A shape placed in the world by T_world_object.

    Args:
        name: a unique name ("table", "object", ...).
        shape: the solid.
        T_world_object: pose (4, 4); rotation must be orthonormal.
    """

    def __init__(self, name: str, shape: Shape, T_world_object: object):
        self.name = name
        self.shape = shape
        T = as_finite_array(T_world_object, f"{name} pose", (4, 4))
        R = T[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise InputError(f"{name} pose: rotation is not orthonormal/right-handed")
        self.pose = T

    def to_local(self, points: FloatArray) -> FloatArray:
        return (points - self.pose[:3, 3]) @ self.pose[:3, :3]

    def normals(self, points: FloatArray) -> FloatArray:
        """Outward unit normals (n, 3), world frame, at surface points (n, 3) in the world."""
        return self.shape.normals(self.to_local(np.atleast_2d(points))) @ self.pose[:3, :3].T

    def mesh(self) -> trimesh.Trimesh:
        """The closed surface mesh in the world frame."""
        return self.shape.mesh().apply_transform(self.pose)

    def sample_surface(self, n: int, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
        """Area-uniform surface points (n, 3) and their outward normals (n, 3), world frame."""
        mesh = self.shape.mesh()
        points, _ = trimesh.sample.sample_surface(mesh, n, seed=rng)
        points = np.asarray(points, dtype=float)
        normals = self.shape.normals(points)
        return points @ self.pose[:3, :3].T + self.pose[:3, 3], normals @ self.pose[:3, :3].T

    def bounds(self) -> FloatArray:
        """World axis-aligned bounds (2, 3) of the object, metres."""
        return np.asarray(self.mesh().bounds, dtype=float)

    def __repr__(self) -> str:
        return (f"WorldObject({self.name!r}, {self.shape!r}, "
                f"at {np.round(self.pose[:3, 3], 4).tolist()})")


TABLE_TOP = 0.69
"""Height (m, world z) of the lab table's top: the Schunk's URDF places the arm's column beside
a table whose surface is 0.69 m above the world origin (the floor)."""


def default_table(top: float = TABLE_TOP, center: tuple[float, float] = (0.0, -0.8),
                  size: tuple[float, float] = (1.2, 0.7), thickness: float = 0.05) -> WorldObject:
    """The lab's table in front of the arm (negative y): top surface at z = ``top`` metres."""
    box = Box((size[0], size[1], thickness))
    return WorldObject("table", box, pose((center[0], center[1], top - thickness / 2)))
