"""URDF -> Pinocchio model and collision geometry: the file checks that name the bad element,
and the convex geometry the proximities need (capsules for cylinders, hulls for meshes)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import coal
import pinocchio as pin

from uagrasp.errors import InputError


def _load(path: Path, package_dirs: Iterable[str | Path] = (), mimic: bool = True
          ) -> tuple[Any, Any]:
    """Pinocchio model and collision GeometryModel of a URDF file (capsules, convex hulls).

    ``package_dirs``: where ``package://`` mesh names resolve (the URDF's folder is added).
    ``mimic``: load URDF mimic joints as such (else as independent joints).
    """
    if not path.is_file():
        raise InputError(f"URDF file not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise InputError(f"malformed URDF {path}: {exc}") from exc
    if root.tag != "robot":
        raise InputError(f"malformed URDF {path}: root element is <{root.tag}>, not <robot>")
    dirs = [Path(d) for d in package_dirs] + [path.parent]
    for link in root.iter("link"):
        for elem in link.iter("geometry"):
            for shape in elem:
                if shape.tag not in ("box", "cylinder", "sphere", "mesh"):
                    # Pinocchio would silently drop every collision element of this link.
                    raise InputError(f"URDF {path}: link {link.get('name')!r} has an unsupported "
                                     f"geometry <{shape.tag}> (use cylinder, sphere, box or mesh)")
        for elem in link.iter("collision"):
            for mesh in elem.iter("mesh"):
                _mesh_file(mesh.get("filename", ""), dirs, path, link.get("name", "?"))
    try:
        model = pin.buildModelFromUrdf(str(path), mimic=mimic)
        geometry = pin.buildGeomFromUrdf(model, str(path), pin.GeometryType.COLLISION,
                                         package_dirs=[str(d) for d in dirs])
    except (ValueError, RuntimeError) as exc:
        raise InputError(f"malformed URDF {path}: Pinocchio says: {exc}") from exc
    convexify(geometry)
    return model, geometry


def load_visual(model: Any, path: Path, package_dirs: Iterable[str | Path] = ()) -> Any:
    """The URDF's visual GeometryModel (meshes as files, for recordings), or None if it has no
    visual element whose mesh file exists."""
    dirs = [str(d) for d in package_dirs] + [str(path.parent)]
    try:
        return pin.buildGeomFromUrdf(model, str(path), pin.GeometryType.VISUAL, package_dirs=dirs)
    except (ValueError, RuntimeError):
        return None


def _mesh_file(name: str, dirs: list[Path], urdf: Path, link: str) -> Path:
    """The file a URDF mesh name refers to; InputError naming it when it does not exist."""
    if name.startswith("package://"):
        rel = name[len("package://"):]
        candidates = [d / rel for d in dirs]
    elif name.startswith("file://"):
        candidates = [Path(name[len("file://"):])]
    else:
        candidates = [Path(name)] if Path(name).is_absolute() else [urdf.parent / name]
    for c in candidates:
        if c.is_file():
            return c
    raise InputError(f"URDF {urdf}: link {link!r}: collision mesh file {name!r} not found "
                     f"(looked in {[str(c) for c in candidates]})")


def convexify(geometry: Any) -> None:
    """Replace, in place, every cylinder by its capsule and every triangle mesh by its hull.

    URDF has no capsule: every cylinder becomes the capsule over the same segment, whose
    distance is smooth (cylinder rims give non-smooth distance gradients). A mesh (a coal BVH)
    gives per-triangle distances, ~45x slower and not volumetric: its convex hull (coal
    ``Convex``) has a signed distance (GJK/EPA) and a normal the gradient can use.
    """
    for obj in geometry.geometryObjects:
        if isinstance(obj.geometry, coal.Cylinder):
            obj.geometry = coal.Capsule(float(obj.geometry.radius),
                                        2.0 * float(obj.geometry.halfLength))
        elif isinstance(obj.geometry, coal.BVHModelBase):
            obj.geometry = convex_hull(obj.geometry, obj.meshPath,
                                       tuple(float(v) for v in obj.meshScale))


_HULLS: dict[tuple[str, tuple[float, ...]], Any] = {}


def convex_hull(mesh: Any, key_path: str = "", scale: tuple[float, ...] = (1.0, 1.0, 1.0)) -> Any:
    """coal ``Convex`` hull of a coal BVH mesh (vertices in the mesh frame, metres).

    Cached per (mesh file, scale): a robot's hulls are built once per process, and robots
    loaded again (worker processes, tests) share them. Qhull's "Qt" (triangulated output).
    """
    key = (key_path, scale)
    if key_path and key in _HULLS:
        return _HULLS[key]
    if int(mesh.num_vertices) < 4:
        raise InputError(f"collision mesh {key_path or '<mesh>'} has {mesh.num_vertices} "
                         f"vertices; a convex hull needs at least 4")
    mesh.buildConvexHull(False, "Qt")
    hull = mesh.convex
    if key_path:
        _HULLS[key] = hull
    return hull
