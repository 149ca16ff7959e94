"""The belief's surface: the zero level set of the posterior mean psi as a closed triangle mesh."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import trimesh
from skimage.measure import marching_cubes

from uagrasp.checks import as_finite_array
from uagrasp.errors import InputError
from uagrasp.types import FloatArray

if TYPE_CHECKING:
    from uagrasp.gpisp.model import GPISP

MAX_GRID_NODES = 8_000_000
"""Refuse grids above this many nodes (~64 MB of psi values): a typo, not a request."""


def grid_axes(
    lower: FloatArray, upper: FloatArray, resolution: int | tuple[int, int, int]
) -> tuple[list[FloatArray], FloatArray]:
    """Node coordinates along x, y, z and the spacing (3,) of a regular grid over a box.

    Args:
        lower, upper: (3,) opposite corners of the box, world frame, metres (upper > lower).
        resolution: nodes per axis (an int for all three axes, or three ints), each >= 2.
    """
    lo = as_finite_array(lower, "lower", (3,))
    hi = as_finite_array(upper, "upper", (3,))
    if np.any(hi <= lo):
        raise InputError(f"upper must exceed lower on every axis, got lower={lo}, upper={hi}")
    res = np.asarray(resolution)
    if res.ndim == 0:
        res = np.full(3, res)
    if res.shape != (3,) or res.dtype.kind not in "iu" or np.any(res < 2):
        raise InputError(
            f"resolution: expected an int or three ints >= 2 (nodes per axis), got {resolution!r}"
        )
    res = res.astype(int)
    if int(np.prod(res)) > MAX_GRID_NODES:
        raise InputError(f"resolution: {res.tolist()} is more than {MAX_GRID_NODES} grid nodes")
    axes = [np.linspace(lo[i], hi[i], res[i]) for i in range(3)]
    spacing = (hi - lo) / (res - 1)
    return axes, spacing


def zero_level_mesh(
    gp: GPISP,
    lower: FloatArray,
    upper: FloatArray,
    resolution: int | tuple[int, int, int] = 48,
) -> trimesh.Trimesh:
    """The belief surface {psi = 0} inside a box, as a closed, outward-oriented mesh.

    psi is sampled at the nodes of a regular grid over [lower, upper] (world frame, metres) and
    contoured by marching cubes (Lewiner). The grid is padded by one layer of nodes with a
    large positive value ("outside") so that where the belief {psi < 0} reaches the box, the
    mesh is capped on the box face: the result is always the boundary of {psi < 0} clipped to
    the box, closed and watertight, with outward normals (positive volume).

    Args:
        gp: the model.
        lower, upper: (3,) corners of the box.
        resolution: nodes per axis (int or three ints); spacing = (upper - lower) / (res - 1).

    Returns:
        A ``trimesh.Trimesh``; empty (no vertices, no faces) when psi does not change sign
        inside the box (e.g. few contacts and a coarse grid).
    """
    axes, spacing = grid_axes(lower, upper, resolution)
    psi = gp.query_mean_grid(*axes)
    if not np.any(psi < 0.0):
        return trimesh.Trimesh()
    # A pad far above |psi| puts the cap's vertices within 1e-3 spacing of the box face.
    pad = 1e3 * max(1.0, float(np.max(np.abs(psi))))
    vol = np.pad(psi, 1, mode="constant", constant_values=pad)
    try:
        verts, faces, _, _ = marching_cubes(
            vol, level=0.0, spacing=tuple(float(s) for s in spacing),
            gradient_direction="ascent", allow_degenerate=False,
        )
    except (ValueError, RuntimeError):  # pragma: no cover - a sign change exists, so a surface does
        return trimesh.Trimesh()
    origin = np.array([axes[i][0] for i in range(3)]) - spacing
    verts = verts.astype(np.float64) + origin
    # process=False: the vertices are already shared per grid edge; trimesh's merging by rounding
    # would fuse distinct cap vertices near the box face and break the manifold.
    mesh = trimesh.Trimesh(vertices=verts, faces=faces, process=False)
    if len(mesh.faces) and mesh.volume < 0.0:
        mesh.invert()
    return mesh
