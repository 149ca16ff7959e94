"""The one closed-mesh rule (uagrasp.checks.check_closed_mesh) that objects and metrics share."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from uagrasp.checks import check_closed_mesh
from uagrasp.errors import InputError


def test_inside_out_is_refused_or_oriented() -> None:
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    inverted = box.copy()
    inverted.invert()
    with pytest.raises(InputError, match="truth: the mesh is inside out"):
        check_closed_mesh(inverted, "truth")
    out = check_closed_mesh(inverted, "mesh inverted.stl", orient=True)
    assert out.volume == pytest.approx(1e-3) and out is not inverted
    assert inverted.volume < 0  # the caller's mesh is not modified


def test_triangle_soup_is_merged_only_when_orienting() -> None:
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    soup = trimesh.Trimesh(box.vertices[box.faces].reshape(-1, 3),
                           np.arange(3 * len(box.faces)).reshape(-1, 3), process=False)
    with pytest.raises(InputError, match="not a closed surface"):
        check_closed_mesh(soup, "soup")
    assert check_closed_mesh(soup, "soup", orient=True).is_watertight


def test_flat_and_empty_meshes() -> None:
    flat = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 1]],
                           process=False)
    with pytest.raises(InputError, match="flat: .*(no volume|not a closed)"):
        check_closed_mesh(flat, "flat", orient=True)
    empty = trimesh.Trimesh()
    assert check_closed_mesh(empty, "belief", allow_empty=True) is empty
    with pytest.raises(InputError, match="belief: the mesh is empty"):
        check_closed_mesh(empty, "belief")
    with pytest.raises(InputError, match="expected a trimesh.Trimesh, got list"):
        check_closed_mesh([], "mesh x")
