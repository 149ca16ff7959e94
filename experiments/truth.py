"""What only the experiment knows: the true object, and the measures of a belief against it.

The loop measures every grasp's belief here (eps, omega, IoU, Chamfer: paper V-A-1) and the
coverage diagnosis; the oracle, the one controller that reads the truth, rolls its candidates out
here. No planner and no other controller is handed a :class:`Truth`.
"""

from __future__ import annotations

import copy
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from uagrasp.experiments.coverage import SurfaceProbe
from uagrasp.gpisp import GPISP
from uagrasp.gpisp.metrics import evaluate as shape_metrics
from uagrasp.robot.model import Robot

if TYPE_CHECKING:
    from uagrasp.experiments.belief import Belief
    from uagrasp.experiments.planner import Planned
    from uagrasp.experiments.rollout import Rollout
    from uagrasp.experiments.scenes import Scene
    from uagrasp.experiments.sensing import Sensing
    from uagrasp.experiments.settings import Settings

ORACLE_SURFACE_SAMPLES = 16
"""Surface samples of the oracle's eps (omega's samples do not enter eps)."""


class Truth:
    """The true object of ``scene`` and the measures against it.

    Args:
        settings: the experiment's settings (settings.metrics).
        scene: the scene (its true object).
        robot: the robot (its base, from which the coverage's near and far faces are seen).
        seed: the experiment seed (the metrics' surface samples come from (seed, sample)).
        rollout: play() and close() on the true world (the oracle's candidates).
        sensing: what the belief learns from contacts (experiments.sensing); None: every
            object contact, as under "body".
    """

    def __init__(self, settings: Settings, scene: Scene, robot: Robot, seed: int,
                 rollout: Rollout, sensing: Sensing | None = None):
        self.rollout = rollout
        self.sensing = sensing
        self.mesh = scene.true_object.mesh()
        self.lower, self.upper = scene.metric_box(settings.metrics.padding)
        self.spacing = float(np.max(self.upper - self.lower)) / settings.metrics.resolution
        self.surface_samples = settings.metrics.surface_samples
        # The same surface samples after every grasp, so omega's changes are the belief's alone.
        self.metric_seed = [seed, scene.sample, 0x3E7]
        # Joint 1's placement is the arm's base: "near" and "far" faces are seen from there.
        base = np.asarray(robot.model.jointPlacements[1].translation)[:2]
        self.probe = SurfaceProbe.of(scene.true_object, base, seed=scene.sample)

    def metrics(self, gp: GPISP, n_samples: int | None = None) -> Any:
        """eps, omega, IoU and Chamfer of ``gp`` (gpisp.metrics.ShapeMetrics) in the metric
        box, on the fixed surface samples (``n_samples``, default metrics.surface_samples)."""
        return shape_metrics(gp, self.mesh, lower=self.lower, upper=self.upper,
                             spacing=self.spacing,
                             n_samples=self.surface_samples if n_samples is None else n_samples,
                             rng=np.random.default_rng(self.metric_seed))

    def measure(self, gp: GPISP) -> tuple[Any, float]:
        """The metrics after a grasp, and seconds."""
        t0 = time.perf_counter()
        m = self.metrics(gp)
        return m, time.perf_counter() - t0

    def eps_after(self, planned: Planned, belief: Belief, rng: np.random.Generator) -> float:
        """eps of ``belief`` after ``planned`` were played and closed on the true world and its
        contacts added, on copies: the belief and ``rng`` are unchanged."""
        rng = copy.deepcopy(rng)
        touched = self.rollout(planned, rng)
        if self.sensing is None:
            obs = touched.observations
            points = np.array([c.point for c in obs]).reshape(-1, 3)
            normals = np.array([c.normal for c in obs]).reshape(-1, 3)
            noise: tuple[Any, Any] = (None, None)
            free: tuple[Any, Any, float] = (np.zeros((0, 3)), np.zeros(0), 0.0)
        else:
            seen = self.sensing.observe(touched, belief.gp, rng)
            points, normals = seen.points, seen.normals
            noise = (seen.value_noise_std, seen.gradient_noise_std)
            free = (seen.free_points, seen.free_values, seen.free_noise_std)
        if len(points) or len(free[0]):
            belief = belief.copy()
            belief.add(points, normals, *noise)
            belief.add_free(*free)
        return float(self.metrics(belief.gp, ORACLE_SURFACE_SAMPLES).approximation_error)


__all__ = ["ORACLE_SURFACE_SAMPLES", "Truth"]
