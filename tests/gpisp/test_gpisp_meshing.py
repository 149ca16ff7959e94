"""Zero-level meshing of the posterior mean: empty, blob, sphere, clipping, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from uagrasp.errors import InputError
from uagrasp.gpisp import GPISP, zero_level_mesh

C = np.array([0.1, -0.6, 0.8])


def sphere_gp(n: int = 150, radius: float = 0.05, seed: int = 0) -> GPISP:
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    gp = GPISP()
    gp.add(C + radius * d, d)
    return gp


def test_empty_mesh_when_no_crossing() -> None:
    assert len(zero_level_mesh(GPISP(), C - 0.1, C + 0.1, 10).faces) == 0  # prior: psi = 1
    gp = GPISP()
    gp.add(C[None], np.array([[0.0, 0.0, 1.0]]))
    far = zero_level_mesh(gp, C + 0.3, C + 0.5, 12)  # the blob is elsewhere
    assert len(far.vertices) == 0 and len(far.faces) == 0


def test_one_contact_is_a_small_blob_behind_the_contact() -> None:
    """Paper III-A: with one observation the belief "appears as approximately a small sphere"."""
    n = np.array([0.0, 0.6, 0.8])
    gp = GPISP()
    gp.add(C[None], n[None])
    mesh = zero_level_mesh(gp, C - 0.06, C + 0.06, 61)
    assert mesh.is_watertight and mesh.volume > 0
    dist = np.linalg.norm(mesh.vertices - C, axis=1)
    assert dist.max() < 0.03  # a blob of ~2 cm, nowhere near the box faces
    offset = mesh.centroid - C
    assert offset @ n < -0.005  # it lies inside, behind the contact
    assert np.linalg.norm(offset - (offset @ n) * n) < 2e-3  # centred on the normal line
    ext = mesh.extents
    assert ext.max() / ext.min() < 2.0  # roughly round
    assert 1e-7 < mesh.volume < 4 / 3 * np.pi * 0.02**3


def test_learned_sphere_mesh_is_closed_outward_and_accurate() -> None:
    r = 0.05
    gp = sphere_gp(radius=r)
    mesh = zero_level_mesh(gp, C - 0.1, C + 0.1, 57)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(4 / 3 * np.pi * r**3, rel=0.05)
    radial = np.linalg.norm(mesh.vertices - C, axis=1)
    assert np.abs(radial - r).max() < 5e-3
    outward = np.einsum("ij,ij->i", mesh.triangles_center - C, mesh.face_normals)
    assert np.mean(outward > 0) > 0.999


def test_mesh_is_capped_where_the_belief_leaves_the_box() -> None:
    r = 0.05
    gp = sphere_gp(radius=r)
    hi = C + 0.1
    hi[2] = C[2]  # cut at the equator
    mesh = zero_level_mesh(gp, C - 0.1, hi, (41, 41, 21))
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(2 / 3 * np.pi * r**3, rel=0.05)
    assert mesh.bounds[1, 2] <= C[2] + 1e-6  # the cap sits on the box face


def test_anisotropic_resolution_and_spacing() -> None:
    gp = sphere_gp()
    mesh = zero_level_mesh(gp, C - [0.1, 0.07, 0.07], C + [0.1, 0.07, 0.07], (41, 29, 29))
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(4 / 3 * np.pi * 0.05**3, rel=0.05)


@pytest.mark.parametrize(
    "lower, upper, res, match",
    [
        (C + 0.1, C - 0.1, 10, "upper"),
        (C, C, 10, "upper"),
        (C - 0.1, C + 0.1, 1, "resolution"),
        (C - 0.1, C + 0.1, 10.5, "resolution"),
        (C - 0.1, C + 0.1, (10, 10), "resolution"),
        (C - 0.1, C + 0.1, 100_000, "resolution"),
        ([np.nan, 0, 0], C + 0.1, 10, "lower"),
        (C[:2], C + 0.1, 10, "lower"),
    ],
)
def test_bad_grid_arguments(lower, upper, res, match) -> None:
    with pytest.raises(InputError, match=match):
        zero_level_mesh(sphere_gp(n=5), lower, upper, res)


def test_grid_mean_equals_pointwise_mean() -> None:
    gp = sphere_gp(n=40)
    xs = np.linspace(C[0] - 0.1, C[0] + 0.1, 13)
    ys = np.linspace(C[1] - 0.08, C[1] + 0.07, 9)
    zs = np.linspace(C[2] - 0.06, C[2] + 0.1, 11)
    grid = gp.query_mean_grid(xs, ys, zs)
    nodes = np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), axis=-1).reshape(-1, 3)
    np.testing.assert_allclose(grid.ravel(), gp.query_mean(nodes), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(GPISP(prior_mean=0.5).query_mean_grid(xs, ys, zs), 0.5)
    with pytest.raises(InputError, match="ys"):
        gp.query_mean_grid(xs, np.zeros((2, 2)), zs)
