"""Where the observations land on the true object, and how much of it they cover (issue 23).

A diagnosis that reads the truth, as eps and omega do: the report uses it, the controllers
never do (the loop hands it only to :class:`~uagrasp.experiments.loop.GraspRecord`).

- **Height fraction** of an observation: its height above the object's lowest point divided by
  the object's height (0 at the table, 1 at the top). "Lower half" means a fraction < 0.5.
- **Face**: ``top`` (outward normal n_z > 0.7), ``bottom`` (n_z < -0.7), else a side named by
  where its horizontal normal points, seen from the robot's base: ``near`` (within 45 degrees of
  the direction from the object to the base), ``far`` (within 45 degrees of the opposite),
  ``left`` or ``right`` (as the robot looks at the object).
- **Coverage**: the share of the *exposed* true surface (every part but the face on the table,
  n_z >= -0.5) within ``COVER_RADIUS`` (3 cm) of an observation, on a fixed area-uniform sample.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from uagrasp.types import FloatArray

COVER_RADIUS = 0.03
"""Metres: an exposed surface point this close to an observation counts as covered."""
FACES = ("top", "near", "far", "left", "right", "bottom")
"""The face labels, in the order the report lists them."""
_COVER_SAMPLES = 2000


@dataclass(frozen=True)
class SurfaceProbe:
    """The true object as the diagnosis sees it.

    Attributes:
        bottom, height: the object's lowest world z and its height (m).
        toward_base: unit horizontal vector (2,) from the object's centre to the robot's base.
        exposed: area-uniform samples (S, 3) of the exposed true surface, world frame.
    """

    bottom: float
    height: float
    toward_base: FloatArray
    exposed: FloatArray

    @classmethod
    def of(cls, true_object: object, base_xy: Sequence[float] | FloatArray = (0.0, 0.0),
           seed: int = 0) -> SurfaceProbe:
        """The probe of a ``robot.world.WorldObject`` for a robot whose base stands at
        ``base_xy`` (world x, y in m); the surface sample is drawn from ``seed`` alone."""
        bounds = np.asarray(true_object.bounds())  # type: ignore[attr-defined]
        pts, nrm = true_object.sample_surface(  # type: ignore[attr-defined]
            _COVER_SAMPLES, np.random.default_rng([seed, 0xC0F]))
        centre = 0.5 * (bounds[0, :2] + bounds[1, :2])
        u = np.asarray(base_xy, dtype=float) - centre
        u = u / max(float(np.linalg.norm(u)), 1e-12)
        return cls(float(bounds[0, 2]), float(max(bounds[1, 2] - bounds[0, 2], 1e-9)), u,
                   pts[nrm[:, 2] >= -0.5])

    def height_fraction(self, points: FloatArray) -> FloatArray:
        """Height fractions (n,) of world points (n, 3)."""
        return (np.asarray(points, dtype=float)[:, 2] - self.bottom) / self.height

    def faces(self, normals: FloatArray) -> list[str]:
        """The face label (see the module docstring) of each outward normal (n, 3)."""
        n = np.asarray(normals, dtype=float)
        out = []
        for nx, ny, nz in n:
            if nz > 0.7:
                out.append("top")
            elif nz < -0.7:
                out.append("bottom")
            else:
                h = np.array([nx, ny]) / max(float(np.hypot(nx, ny)), 1e-12)
                c = float(h @ self.toward_base)
                s = float(self.toward_base[0] * h[1] - self.toward_base[1] * h[0])
                out.append("near" if c > 0.7071 else "far" if c < -0.7071
                           else "right" if s > 0 else "left")
        return out

    def coverage(self, observations: FloatArray) -> float:
        """Share of the exposed surface sample within COVER_RADIUS of any observation (n, 3)."""
        obs = np.asarray(observations, dtype=float).reshape(-1, 3)
        if not len(obs) or not len(self.exposed):
            return 0.0
        d2 = ((self.exposed[:, None, :] - obs[None, :, :]) ** 2).sum(-1).min(axis=1)
        return float(np.mean(d2 <= COVER_RADIUS ** 2))

    def record(self, points: FloatArray, normals: FloatArray, all_points: FloatArray
               ) -> dict[str, object]:
        """The GraspRecord fields of one grasp's new observations (points, normals: (n, 3))
        and the belief's observations after it (all_points (N, 3))."""
        frac = self.height_fraction(points) if len(points) else np.zeros(0)
        faces = self.faces(normals) if len(points) else []
        return {"low_contacts": int(np.sum(frac < 0.5)),
                "far_contacts": int(sum(f == "far" for f in faces)),
                "heights": ";".join(f"{x:.3f}" for x in frac),
                "faces": ";".join(faces),
                "coverage": self.coverage(all_points)}
