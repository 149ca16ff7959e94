"""A grasp played in the robot's imagination: its predicted contacts and what they would teach.

Issue 31: the variance TV sends the fingertips where the belief is uncertain, but it does not
know what a grasp will teach. :class:`Imagination` predicts it from the belief alone, never
from the truth:

1. the belief's mean surface, the zero level set of psi, meshed (gpisp.meshing) in the box of
   the robot's touches and cut at the known table, is the object of an imagined world: the
   workspace (table, obstacles) with that object, the same :class:`~uagrasp.robot.sim.World`
   as the true one;
2. the candidate is played there with the same play() and close() as on the true world
   (:class:`~uagrasp.experiments.rollout.Rollout`, exact sensing): its predicted contacts;
3. a copy of the GP is conditioned on them, and the **predicted information gain** is the
   share of the posterior variance V summed over the gain points, a fixed sample of the
   belief's surface, that they remove (:func:`variance_reduction`): for a Gaussian belief, a
   proxy of the information the grasp brings about the surface. The GP's posterior variance does not
   depend on the observed values, only on where they are, so the prediction needs the
   contacts' places alone.

The realised gain of a grasp is the same measure with the contacts the true world gave
(:class:`GainStudy` in :mod:`uagrasp.experiments.controllers` compares the two).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from uagrasp.errors import InputError
from uagrasp.experiments.planner import Planned, Planner
from uagrasp.experiments.rollout import Rollout, Touched
from uagrasp.experiments.sensing import Observed, Sensing
from uagrasp.gpisp import GPISP
from uagrasp.robot.sim import ContactSensor
from uagrasp.robot.world import MeshShape, WorldObject
from uagrasp.types import FloatArray

IMAGINED_RESOLUTION = 16
"""Grid nodes per axis of the imagined surface's mesh (about 2 cm cells on a 0.35 m box;
24 ranked the candidates of the grasp measured alike, at 5-13 % more time a rollout)."""
IMAGINED_MARGIN = 0.1
"""Metres the imagined box extends beyond the robot's touches (one length scale)."""
TABLE_CLEARANCE = 2e-3
"""Metres above the known table top where the imagined object is cut (the world rejects an
object that goes through its table)."""
GAIN_POINTS = 400
"""About this many points of the belief's surface where the gain is measured."""


def variance_reduction(gp: GPISP, points: FloatArray, normals: FloatArray,
                       at: FloatArray, before: FloatArray | None = None,
                       seen: Observed | None = None) -> float:
    """The share of the posterior variance V at ``at`` (M, 3) that contacts at ``points``
    (k, 3), world frame, with outward normals ``normals`` (k, 3) would remove, were they added
    to ``gp`` (on a copy: ``gp`` is unchanged): sum(V before - V after) / sum(V before), in
    [0, 1]. ``before``: V at ``at`` now (M,), if known. ``seen``: instead of the points, a
    grasp's observations under a sensing model (their noise, the free space). 0 for no
    observations or no points."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    empty = not len(points) if seen is None else not (len(seen.points) or len(seen.free_points))
    if empty or not len(at):
        return 0.0
    if before is None:
        before = gp.query_variance(at)
    after = gp.copy()
    if seen is None:
        after.add(points, normals)
    else:
        seen.add_to(after)
    total = float(np.sum(before))
    return float(np.sum(before - after.query_variance(at)) / total) if total > 0 else 0.0


@dataclass(frozen=True)
class Prediction:
    """A candidate played in imagination.

    Attributes:
        points, normals: its predicted contacts with the imagined object (k, 3), world frame
            (the normals are the belief's, from psi's gradient).
        gain: the predicted information gain: the share of the belief's variance on its own
            surface the contacts would remove (:func:`variance_reduction` at the gain points).
    """

    points: FloatArray
    normals: FloatArray
    gain: float


class BeliefShape(MeshShape):
    """The belief's mean surface as a solid: the mesh of psi's zero level set (world frame)
    for contact detection, and psi's own gradient for the outward normals (exact on the level
    set, and cheaper than the nearest face's)."""

    kind = "belief"

    def __init__(self, mesh: trimesh.Trimesh, gp: GPISP):
        super().__init__(mesh, "the belief's mean surface")
        self.gp = gp

    def normals(self, points: FloatArray) -> FloatArray:
        """Outward unit normals (n, 3) at points (n, 3): psi's normalised gradient."""
        return _unit_normals(self.gp, np.atleast_2d(points))


class Imagination:
    """The robot's imagined world of one grasp: the workspace with the belief's mean surface
    as its object, and the gain points on that surface.

    Args:
        planner: the planner (its robot, standing at the plan's start, and its workspace).
        gp: the belief (never changed).
        close_after_contact: as the loop's (loop.close_after_contact).
        resolution, margin: the imagined surface's grid nodes per axis, and how far (m) its
            box extends beyond the robot's touches.

    Attributes:
        world: the imagined :class:`~uagrasp.robot.sim.World`; None when the belief has no
            surface in the box, or it cannot stand there (it would reach the robot's start
            posture): every prediction is then empty, its gain 0.
        at: the gain points (M, 3), world frame; before: V there now (M,).
    """

    def __init__(self, planner: Planner, gp: GPISP, close_after_contact: bool = False,
                 resolution: int = IMAGINED_RESOLUTION, margin: float = IMAGINED_MARGIN,
                 sensing: Sensing | None = None):
        from uagrasp.gpisp.meshing import zero_level_mesh

        self.gp = gp
        # "body" without the swept free space predicts as before issue 33: every contact
        self.sensing = (sensing if sensing is not None and (not sensing.everywhere or sensing.free)
                        else None)
        self.world = None
        self.at = np.zeros((0, 3))
        self.before = np.zeros(0)
        touches = np.asarray(gp.observations.surface_points).reshape(-1, 3)
        if not len(touches):
            return  # a belief of nothing has no surface
        table = planner.workspace.table_top + TABLE_CLEARANCE
        lower = touches.min(0) - margin
        upper = touches.max(0) + margin
        lower[2] = max(lower[2], table)
        if upper[2] <= lower[2] + 1e-3:
            return
        mesh = zero_level_mesh(gp, lower, upper, resolution)
        if not len(mesh.vertices):
            return
        verts = np.asarray(mesh.vertices)
        # The gain points: the belief's own surface, not the caps where the box cut it.
        inner = np.all((verts > lower + 1e-4) & (verts < upper - 1e-4), axis=1)
        at = verts[inner] if inner.any() else verts
        self.at = at[:: max(1, len(at) // GAIN_POINTS)]
        self.before = gp.query_variance(self.at)
        try:
            obj = WorldObject("object", BeliefShape(mesh, gp), np.eye(4))
            world = planner.workspace.world(planner.robot, obj)
        except InputError:
            return  # a belief lobe reaching the start posture: nothing to imagine there
        self.world = world
        self.rollout = Rollout(world, ContactSensor(), close_after_contact)
        self._rng = np.random.default_rng(0)  # exact sensing draws nothing

    def predict(self, planned: Planned) -> Prediction:
        """``planned`` played and closed in the imagined world: its contacts and their gain."""
        if self.world is None:
            return Prediction(np.zeros((0, 3)), np.zeros((0, 3)), 0.0)
        return self._gain(self.rollout(planned, self._rng), None)

    def realised(self, touched: Touched, rng: np.random.Generator | None = None) -> float:
        """The same measure for contacts that happened (``touched`` on the true world, read
        by the sensing model with the sensors' noise from ``rng``): the realised gain."""
        return self._gain(touched, rng).gain

    def _gain(self, touched: Touched, rng: np.random.Generator | None) -> Prediction:
        """What ``touched``'s contacts teach and its gain: every object contact, or what the
        sensing model reads of them (noise from ``rng``; None: exact)."""
        if self.sensing is not None:
            seen = self.sensing.observe(touched, self.gp, rng)
            return Prediction(seen.points, seen.normals, variance_reduction(
                self.gp, seen.points, seen.normals, self.at, self.before, seen))
        obs = touched.observations
        points = np.array([c.point for c in obs]).reshape(-1, 3)
        normals = np.array([c.normal for c in obs]).reshape(-1, 3)
        return Prediction(points, normals,
                          variance_reduction(self.gp, points, normals, self.at, self.before))


def _unit_normals(gp: GPISP, points: FloatArray) -> FloatArray:
    """The belief's outward unit normals (k, 3) at ``points`` (k, 3): psi's gradient, up where
    it vanishes (the gain does not depend on them, the GP's update needs them)."""
    if not len(points):
        return np.zeros((0, 3))
    g = np.asarray(gp.query(points).gradient, dtype=float)
    norm = np.linalg.norm(g, axis=1)
    flat = norm < 1e-12
    g[flat], norm[flat] = (0.0, 0.0, 1.0), 1.0
    return g / norm[:, None]


__all__ = ["GAIN_POINTS", "IMAGINED_MARGIN", "IMAGINED_RESOLUTION", "TABLE_CLEARANCE",
           "BeliefShape", "Imagination", "Prediction", "variance_reduction"]
