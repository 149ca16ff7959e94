"""Shapes and placed objects: outward normals, surfaces, volumes, closed-mesh handling."""

from __future__ import annotations

import coal
import numpy as np
import pytest
import trimesh
from robot_helpers import analytic, pose_matrix, rotation_with_z

from uagrasp.robot import (
    Box,
    Capsule,
    Cylinder,
    MeshShape,
    Sphere,
    WorldObject,
    default_table,
    pose,
)

SHAPES = [Sphere(0.04), Box((0.06, 0.1, 0.03)), Cylinder(0.03, 0.08), Capsule(0.02, 0.07)]


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: s.kind)
def test_primitive_surface_samples_and_normals(shape) -> None:
    rng = np.random.default_rng(51)
    T = pose_matrix(rotation_with_z(rng.normal(size=3)), rng.uniform(-1, 1, 3))
    obj = WorldObject("object", shape, T)
    points, normals = obj.sample_surface(400, rng)
    local = obj.to_local(points)
    d, n_ref = analytic(shape, local)
    # Tessellated samples sit on the true surface to within the mesh's chord error.
    assert np.abs(d).max() < 3e-4
    # Away from edges the shape's normal is the analytic one (rotated into the world).
    smooth = np.ones(len(local), dtype=bool)
    if isinstance(shape, Box):
        h = np.asarray(shape.size) / 2
        smooth = np.sort(np.abs(np.abs(local) - h), axis=1)[:, 1] > 1e-3
    if isinstance(shape, Cylinder):
        # On the surface one of the two is 0; the other is the distance to the rim.
        rim = np.maximum(np.abs(np.hypot(local[:, 0], local[:, 1]) - shape.radius),
                         np.abs(np.abs(local[:, 2]) - shape.height / 2))
        smooth = rim > 1e-3
    assert smooth.mean() > 0.8
    world_ref = n_ref @ T[:3, :3].T
    assert np.allclose(normals[smooth], world_ref[smooth], atol=0.02)
    assert np.allclose(obj.normals(points[smooth]), world_ref[smooth], atol=0.02)
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
    # Exactly on the surface, the normal is exact.
    exact = local[smooth] - d[smooth, None] * n_ref[smooth]
    assert np.allclose(shape.normals(exact), n_ref[smooth], atol=1e-9)


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: s.kind)
def test_primitive_volume_extents_and_coal_geometry_agree(shape) -> None:
    mesh = shape.mesh()
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(shape.volume, rel=0.02)
    assert np.allclose(np.max(np.abs(mesh.bounds), axis=0), shape.half_extents, rtol=0.02)
    # coal's geometry is the same solid: a point 1 mm outside along the normal is 1 mm away.
    rng = np.random.default_rng(52)
    p, _ = trimesh.sample.sample_surface(mesh, 50, seed=rng)
    _, n = analytic(shape, np.asarray(p))
    d0, _ = analytic(shape, np.asarray(p))
    exact = np.asarray(p) - d0[:, None] * n
    geom = shape.coal_geometry()
    probe = coal.Sphere(1e-4)
    for x, nx in zip(exact, n):
        req, res = coal.DistanceRequest(), coal.DistanceResult()
        d = coal.distance(geom, coal.Transform3s(), probe,
                          coal.Transform3s(np.eye(3), x + 0.001 * nx), req, res)
        if isinstance(shape, (Box, Cylinder)) and not _is_face_point(shape, x):
            continue
        assert d == pytest.approx(0.001 - 1e-4, abs=1e-6)


def _is_face_point(shape, x: np.ndarray) -> bool:
    if isinstance(shape, Box):
        h = np.asarray(shape.size) / 2
        return np.sort(np.abs(np.abs(x) - h))[1] > 2e-3
    rho = np.hypot(x[0], x[1])
    return max(abs(rho - shape.radius), abs(abs(x[2]) - shape.height / 2)) > 2e-3


def test_torus_mesh_shape_is_closed_with_outward_face_normals() -> None:
    R, r = 0.07, 0.015
    torus = trimesh.creation.torus(major_radius=R, minor_radius=r, major_sections=48,
                                   minor_sections=16)
    shape = MeshShape(torus, "torus")
    assert shape.volume == pytest.approx(2 * np.pi**2 * R * r**2, rel=0.03)
    # Inward-wound input is turned outward.
    inverted = torus.copy()
    inverted.invert()
    assert MeshShape(inverted, "inverted torus").volume == pytest.approx(shape.volume)
    rng = np.random.default_rng(53)
    p, face = trimesh.sample.sample_surface(torus, 200, seed=rng)
    n = MeshShape(inverted, "inverted torus").normals(np.asarray(p))
    assert np.allclose(n, torus.face_normals[face], atol=1e-9)
    # Face normals point away from the tube's centre circle.
    rho = np.hypot(p[:, 0], p[:, 1])
    centre = np.column_stack([p[:, 0] / rho * R, p[:, 1] / rho * R, np.zeros(len(p))])
    outward = (p - centre) / np.linalg.norm(p - centre, axis=1)[:, None]
    assert np.all(np.sum(n * outward, axis=1) > 0.95)


def test_mesh_shape_from_file_and_scale(tmp_path) -> None:
    path = tmp_path / "box.stl"
    trimesh.creation.box(extents=(20.0, 40.0, 60.0)).export(path)  # millimetres
    shape = MeshShape.from_file(path, scale=0.001)
    assert np.allclose(shape.half_extents, [0.01, 0.02, 0.03])
    assert shape.volume == pytest.approx(0.02 * 0.04 * 0.06)


def test_world_object_normals_follow_the_pose() -> None:
    T = pose((0.1, -0.7, 0.8), yaw=0.7)
    obj = WorldObject("object", Box((0.1, 0.2, 0.3)), T)
    top = T[:3, :3] @ [0.01, 0.02, 0.15] + T[:3, 3]
    side = T[:3, :3] @ [0.05, 0.0, 0.0] + T[:3, 3]
    n = obj.normals(np.array([top, side]))
    assert np.allclose(n[0], [0, 0, 1])
    assert np.allclose(n[1], [np.cos(0.7), np.sin(0.7), 0])
    table = default_table()
    assert table.bounds()[1, 2] == pytest.approx(0.69)
