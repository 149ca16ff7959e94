"""The default hyperparameters on the experiment's objects (5-20 cm): inside reads inside,
eps is small, and no spurious "inside" appears away from the object."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import Delaunay, cKDTree

from uagrasp.gpisp import GPISP, evaluate, zero_level_mesh
from uagrasp.gpisp.metrics import sample_surface

WORLD = np.array([0.05, -0.66, 0.76])  # on the experiment's table


def placed(mesh: trimesh.Trimesh, yaw: float) -> trimesh.Trimesh:
    m = mesh.copy()
    T = trimesh.transformations.rotation_matrix(yaw, [0, 0, 1])
    T[:3, 3] = WORLD
    m.apply_transform(T)
    return m


OBJECTS = {
    "small cylinder 6 x 8 cm": trimesh.creation.cylinder(radius=0.03, height=0.08, sections=64),
    "long box 25 x 5 x 6 cm": trimesh.creation.box((0.25, 0.05, 0.06)),
    "big box 16 x 14 x 12 cm": trimesh.creation.box((0.16, 0.14, 0.12)),
    "cube 20 cm": trimesh.creation.box((0.2, 0.2, 0.2)),
    "sphere 6 cm": trimesh.creation.icosphere(subdivisions=4, radius=0.03),
}


def outside_probes(truth: trimesh.Trimesh, rng: np.random.Generator) -> np.ndarray:
    """Points 3-30 cm outside the (convex) object."""
    lo, hi = truth.bounds[0] - 0.3, truth.bounds[1] + 0.3
    x = rng.uniform(lo, hi, size=(4000, 3))
    inside = Delaunay(truth.vertices).find_simplex(x) >= 0  # the objects are convex
    surf, _ = sample_surface(truth, 40000, rng)  # 1-2 mm apart: distance error << 3 cm
    dist, _ = cKDTree(surf).query(x)
    return x[~inside & (dist > 0.03) & (dist < 0.3)]


@pytest.mark.parametrize("name", list(OBJECTS))
def test_defaults_learn_each_object_from_150_contacts(name: str) -> None:
    rng = np.random.default_rng(42)
    truth = placed(OBJECTS[name], yaw=0.4)
    pts, nrm = sample_surface(truth, 150, rng)
    gp = GPISP()
    gp.add(pts, nrm)
    assert gp.query_mean(WORLD[None])[0] < 0.0, "the centre must read inside"
    m = evaluate(gp, truth, n_samples=1000, rng=1)
    assert m.approximation_error < 0.2
    assert m.mesh.is_watertight
    assert np.all(gp.query_mean(outside_probes(truth, rng)) > 0.0), "spurious inside far away"


def test_tight_noise_rings_into_spurious_lobes() -> None:
    """Why the default noise is large: unit normals enforced tightly make psi ring."""
    truth = placed(OBJECTS["long box 25 x 5 x 6 cm"], yaw=0.4)
    rng = np.random.default_rng(42)
    pts, nrm = sample_surface(truth, 150, rng)
    probes = outside_probes(truth, rng)
    tight = GPISP(value_noise_std=1e-3, gradient_noise_std=0.05)
    tight.add(pts, nrm)
    default = GPISP()
    default.add(pts, nrm)
    assert np.mean(tight.query_mean(probes) < 0) > 0.002
    assert np.all(default.query_mean(probes) > 0)


def test_one_contact_with_defaults_is_a_small_blob() -> None:
    p = WORLD + [0.0, 0.0, 0.05]
    gp = GPISP()
    gp.add(p[None], np.array([[0.0, 0.0, 1.0]]))
    mesh = zero_level_mesh(gp, p - 0.08, p + 0.08, 65)
    assert mesh.is_watertight
    assert np.linalg.norm(mesh.vertices - p, axis=1).max() < 0.03
    assert mesh.centroid[2] < p[2]
