"""Shape metrics of a belief against the true object (paper V-A-1, plus IoU and Chamfer).

The truth is a closed, outward-oriented ``trimesh.Trimesh`` in the world frame (metres); callers
convert primitives to fine meshes (e.g. ``trimesh.creation.icosphere``). The belief is the
closed mesh of :func:`gpisp.meshing.zero_level_mesh`. Volumes of intersections come from exact
mesh booleans (manifold3d): counting grid nodes inside is biased by several percent (reference
notes), a marching-cubes mesh intersected with the truth matched a 4M-sample Monte Carlo to 3e-4.

Randomness (surface samples) comes in as ``rng``: a ``numpy.random.Generator`` or an int seed
(default 0, so repeated evaluations of the same belief agree); nothing seeds globally.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import manifold3d
import numpy as np
import trimesh
from scipy.spatial import cKDTree

from uagrasp.checks import as_finite_array, check_closed_mesh
from uagrasp.errors import InputError
from uagrasp.gpisp.meshing import zero_level_mesh
from uagrasp.types import FloatArray

if TYPE_CHECKING:
    from uagrasp.gpisp.model import GPISP

@dataclass(frozen=True)
class ShapeMetrics:
    """All metrics of one belief against one true object.

    Attributes:
        approximation_error: eps = 1 - (v_common - v_over) / v_true (paper eq. 3; 0 = perfect,
            1 = empty belief, > 1 when the belief over-covers).
        surface_variance: omega, the mean posterior variance on the true surface.
        iou: v_common / (v_belief + v_true - v_common), in [0, 1].
        chamfer: symmetric mean nearest-neighbour distance between the surfaces, metres
            (inf for an empty belief).
        belief_volume, true_volume, common_volume: the volumes behind them, m^3.
        mesh: the belief mesh the volumes and Chamfer were computed from (may be empty).
    """

    approximation_error: float
    surface_variance: float
    iou: float
    chamfer: float
    belief_volume: float
    true_volume: float
    common_volume: float
    mesh: trimesh.Trimesh = field(repr=False, compare=False)


def _rng(rng: np.random.Generator | int) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        return np.random.default_rng(int(rng))
    raise InputError("rng: expected a numpy.random.Generator or an int seed, "
                     f"got {type(rng).__name__}")


def _manifold(mesh: trimesh.Trimesh, name: str) -> manifold3d.Manifold:
    m = manifold3d.Manifold(
        manifold3d.Mesh64(
            vert_properties=np.ascontiguousarray(mesh.vertices, dtype=np.float64),
            tri_verts=np.ascontiguousarray(mesh.faces, dtype=np.uint64),
        )
    )
    if m.status() != manifold3d.Error.NoError:
        raise InputError(f"{name}: not an oriented closed 2-manifold ({m.status().name})")
    return m


def volumes(belief: trimesh.Trimesh, truth: trimesh.Trimesh) -> tuple[float, float, float]:
    """(v_belief, v_true, v_common) in m^3 by exact mesh booleans; an empty belief gives 0, v, 0."""
    truth = check_closed_mesh(truth, "truth")
    belief = check_closed_mesh(belief, "belief", allow_empty=True)
    t = _manifold(truth, "truth")
    if len(belief.faces) == 0:
        return 0.0, float(t.volume()), 0.0
    b = _manifold(belief, "belief")
    common = float((b ^ t).volume())
    return float(b.volume()), float(t.volume()), common


def approximation_error(belief: trimesh.Trimesh, truth: trimesh.Trimesh) -> float:
    """The paper's eps = 1 - (v_common - v_over) / v_true, v_over = v_belief - v_common.

    0 when the belief equals the truth, 1 for an empty belief; a belief disjoint from the truth
    with volume v gives 1 + v / v_true (over-estimation is penalised, eps is not bounded by 1).
    """
    vb, vt, vc = volumes(belief, truth)
    return 1.0 - (vc - (vb - vc)) / vt


def iou(belief: trimesh.Trimesh, truth: trimesh.Trimesh) -> float:
    """Intersection over union of the two solids, in [0, 1] (0 for an empty belief)."""
    vb, vt, vc = volumes(belief, truth)
    return vc / (vb + vt - vc)


def sample_surface(
    mesh: trimesh.Trimesh, count: int, rng: np.random.Generator | int = 0
) -> tuple[FloatArray, FloatArray]:
    """Area-uniform samples on a mesh surface: points (count, 3) and their face normals
    (count, 3)."""
    if len(mesh.faces) == 0:
        raise InputError("mesh: cannot sample an empty mesh")
    count = int(count)
    if count < 1:
        raise InputError(f"count: expected >= 1 samples, got {count}")
    g = _rng(rng)
    area = mesh.area_faces
    face = g.choice(len(area), size=count, p=area / area.sum())
    tri = mesh.triangles[face]
    u, v = g.random(count), g.random(count)
    flip = u + v > 1.0  # reflect into the triangle: uniform barycentric coordinates
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    pts = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
    return pts, np.asarray(mesh.face_normals)[face]


def chamfer(
    belief: trimesh.Trimesh, truth: trimesh.Trimesh, n_samples: int = 4000,
    rng: np.random.Generator | int = 0,
) -> float:
    """Symmetric Chamfer distance in metres: the mean of the two directed mean distances.

    With A, B area-uniform samples (n_samples each) of the belief and the true surface,
    chamfer = (mean_a min_b |a - b| + mean_b min_a |a - b|) / 2 (nearest neighbours by
    cKDTree). Sampling adds a bias of about half the sample spacing (~0.5 sqrt(area / n)).
    Returns inf for an empty belief.
    """
    truth = check_closed_mesh(truth, "truth")
    belief = check_closed_mesh(belief, "belief", allow_empty=True)
    if len(belief.faces) == 0:
        return float("inf")
    g = _rng(rng)
    a, _ = sample_surface(belief, n_samples, g)
    b, _ = sample_surface(truth, n_samples, g)
    d_ab, _ = cKDTree(b).query(a)
    d_ba, _ = cKDTree(a).query(b)
    return 0.5 * (float(d_ab.mean()) + float(d_ba.mean()))


def surface_variance(
    gp: GPISP, truth: trimesh.Trimesh, n_samples: int = 4000, rng: np.random.Generator | int = 0
) -> float:
    """omega = (1/|S|) int_S V dS over the true surface S, by area-uniform Monte Carlo samples."""
    truth = check_closed_mesh(truth, "truth")
    pts, _ = sample_surface(truth, n_samples, _rng(rng))
    return float(np.mean(gp.query_variance(pts)))


def default_box(gp: GPISP, truth: trimesh.Trimesh,
                margin: float | None = None) -> tuple[FloatArray, FloatArray]:
    """A box around the truth and the contacts, grown by ``margin`` (default: the length scale).

    The belief {psi < 0} stays within about a length scale of the contacts (psi relaxes to the
    prior mean, +1, further away), so this box contains it in practice.
    """
    margin = gp.length_scale if margin is None else float(margin)
    lo, hi = np.array(truth.bounds[0], float), np.array(truth.bounds[1], float)
    if gp.n_contacts:
        pts = gp.observations.surface_points
        lo, hi = np.minimum(lo, pts.min(axis=0)), np.maximum(hi, pts.max(axis=0))
    return lo - margin, hi + margin


def evaluate(
    gp: GPISP,
    truth: trimesh.Trimesh,
    *,
    lower: FloatArray | None = None,
    upper: FloatArray | None = None,
    spacing: float | None = None,
    n_samples: int = 4000,
    rng: np.random.Generator | int = 0,
) -> ShapeMetrics:
    """Mesh the belief once and compute eps, omega, IoU and Chamfer against the truth.

    Args:
        gp: the belief.
        truth: the true object, a closed mesh (world frame, metres).
        lower, upper: (3,) grid box; default :func:`default_box` (truth and contacts plus one
            length scale).
        spacing: grid spacing in metres; default the box's longest side / 63 (64 nodes), but
            at most a tenth of the truth's smallest extent so thin objects are resolved.
        n_samples: surface samples for omega and Chamfer.
        rng: Generator or int seed for the samples.
    """
    truth = check_closed_mesh(truth, "truth")
    if (lower is None) != (upper is None):
        raise InputError("lower and upper: give both or neither")
    if lower is None:
        lo, hi = default_box(gp, truth)
    else:
        lo = as_finite_array(lower, "lower", (3,))
        hi = as_finite_array(upper, "upper", (3,))
    if spacing is None:
        h = min(float(np.max(hi - lo)) / 63.0, float(np.min(truth.extents)) / 10.0)
    else:
        h = float(spacing)
        if not (np.isfinite(h) and h > 0.0):
            raise InputError(f"spacing: expected a positive length in metres, got {spacing!r}")
    nx, ny, nz = (int(max(2, np.ceil((hi[i] - lo[i]) / h) + 1)) for i in range(3))
    res = (nx, ny, nz)
    hi = lo + h * (np.array(res) - 1)  # exact spacing h on every axis
    g = _rng(rng)
    belief = zero_level_mesh(gp, lo, hi, res)
    vb, vt, vc = volumes(belief, truth)
    omega = surface_variance(gp, truth, n_samples, g)
    return ShapeMetrics(
        approximation_error=1.0 - (2.0 * vc - vb) / vt,
        surface_variance=omega,
        iou=vc / (vb + vt - vc),
        chamfer=chamfer(belief, truth, n_samples, g),
        belief_volume=vb,
        true_volume=vt,
        common_volume=vc,
        mesh=belief,
    )
