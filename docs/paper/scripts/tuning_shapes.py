"""Shapes of our own for tuning issue 31 beyond the built-in objects (never the checkers'):
trimesh primitives and their booleans, written as closed STL meshes (metres, z up, the base
at z = 0) into the folder given.

    .venv/bin/python docs/paper/scripts/tuning_shapes.py /tmp/shapes
    uagrasp experiment --object /tmp/shapes/cone.stl --object /tmp/shapes/tblock.stl ...
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import trimesh
from trimesh.creation import box, cone, cylinder, icosphere, torus


def _standing(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    mesh = mesh.copy()
    mesh.apply_translation([0.0, 0.0, -mesh.bounds[0, 2]])
    return mesh


def shapes() -> dict[str, trimesh.Trimesh]:
    """name -> closed mesh: a cone, an ellipsoid, a T-shaped block, a mug, a torus."""
    ellipsoid = icosphere(subdivisions=3, radius=1.0)
    ellipsoid.apply_scale([0.06, 0.04, 0.035])
    tee = trimesh.boolean.union([box([0.16, 0.04, 0.06]),
                                 box([0.04, 0.12, 0.06], trimesh.transformations.
                                     translation_matrix([0.0, 0.06, 0.0]))])
    body = cylinder(radius=0.04, height=0.10, sections=48)
    hole = cylinder(radius=0.031, height=0.10, sections=48)
    hole.apply_translation([0.0, 0.0, 0.012])
    handle = box([0.03, 0.012, 0.06], trimesh.transformations.translation_matrix([0.05, 0, 0]))
    mug = trimesh.boolean.union([trimesh.boolean.difference([body, hole]), handle])
    return {"cone": _standing(cone(radius=0.05, height=0.12, sections=48)),
            "ellipsoid": _standing(ellipsoid),
            "tblock": _standing(tee),
            "mug": _standing(mug),
            "torus": _standing(torus(major_radius=0.05, minor_radius=0.02))}


def main(out: str) -> None:
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    for name, mesh in shapes().items():
        assert mesh.is_watertight, name
        mesh.export(folder / f"{name}.stl")
        print(f"{name}: {len(mesh.faces)} faces, extents {np.round(mesh.extents, 3)} m")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "shapes")
