"""Input validation helpers: turn bad arrays and meshes into an InputError that names the input."""

from __future__ import annotations

from typing import Any

import numpy as np

from uagrasp.errors import InputError
from uagrasp.types import FloatArray


def as_finite_array(value: object, name: str,
                    shape: tuple[int | None, ...] | None = None) -> FloatArray:
    """Return ``value`` as a float64 array, checking shape (None = any size) and finiteness.

    Raises:
        InputError: naming ``name`` when the value is not numeric, has the wrong shape, or holds
            NaN or infinity.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected a numeric array, got {type(value).__name__}") from exc
    if shape is not None:
        ok = arr.ndim == len(shape) and all(s is None or s == a for s, a in zip(shape, arr.shape))
        if not ok:
            want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
            raise InputError(f"{name}: expected shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise InputError(f"{name}: {bad} non-finite value(s) (NaN or inf)")
    return arr


MIN_VOLUME = 1e-12
"""Smallest volume (m^3) a closed mesh must enclose: below it, a flat or collapsed surface."""


def check_closed_mesh(mesh: Any, name: str, *, allow_empty: bool = False,
                      orient: bool = False) -> Any:
    """Return ``mesh`` if it is a trimesh.Trimesh bounding a solid: finite vertices, watertight,
    consistently wound, outward (positive volume of at least MIN_VOLUME m^3).

    The one closed-mesh rule of the project: object files, decimated copies, the truth and the
    belief of the metrics all pass through it.

    Args:
        mesh: the mesh to check (not modified).
        name: what the error messages call it, e.g. "mesh box.stl" or "belief".
        allow_empty: an empty mesh (no triangles; an empty belief) passes as it is.
        orient: return an outward copy instead of refusing an inside-out mesh: its vertices
            merged first (files store each triangle with its own vertex copies, which would
            look open) and the winding inverted if its volume is negative.

    Raises:
        InputError: naming ``name`` otherwise.
    """
    import trimesh  # only the mesh-handling callers pay for the import

    if not isinstance(mesh, trimesh.Trimesh):
        raise InputError(f"{name}: expected a trimesh.Trimesh, got {type(mesh).__name__}")
    if len(mesh.faces) == 0:
        if allow_empty:
            return mesh
        raise InputError(f"{name}: the mesh is empty (no triangles)")
    if not np.all(np.isfinite(mesh.vertices)):
        raise InputError(f"{name}: non-finite vertex coordinates")
    if orient:
        mesh = mesh.copy()
        mesh.merge_vertices()
    if not mesh.is_watertight or not mesh.is_winding_consistent:
        raise InputError(f"{name}: the mesh is not a closed surface (boundary or non-manifold "
                         f"edges, or inconsistent winding); objects must be watertight solids")
    with np.errstate(invalid="ignore", divide="ignore"):  # trimesh's centre of a flat mesh
        volume = float(mesh.volume)
    if orient and volume < 0:
        mesh.invert()
        volume = -volume
    if volume < -MIN_VOLUME:
        raise InputError(f"{name}: the mesh is inside out (negative volume); use mesh.invert()")
    if volume < MIN_VOLUME:
        raise InputError(f"{name}: the mesh encloses no volume")
    return mesh
