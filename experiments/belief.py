"""The robot's belief: the GPISP of its touches, and what it adds to them (belief.table_support).

:class:`Belief` is everything the robot knows of the object: the GP (``gp``), the support
observations it added at the feet of walls on the known table, and its own touches. The loop
updates it after every grasp (Algorithm 1's ``GP = update(contacts)``); a controller reads it;
a rollout on a copy (:meth:`Belief.copy`) never changes it.
"""

from __future__ import annotations

import copy
from typing import TYPE_CHECKING

import numpy as np

from uagrasp.gpisp import GPISP

if TYPE_CHECKING:
    from uagrasp.experiments.settings import BeliefSettings, Settings

SUPPORT_FOOT = 0.01
"""Metres above the known table top of belief.table_support's wall-foot observations."""


def make_belief(settings: Settings) -> GPISP:
    """An empty GPISP with the settings' hyperparameters (settings.belief)."""
    b = settings.belief
    return GPISP(length_scale=b.length_scale, signal_std=b.signal_std, prior_mean=b.prior_mean,
                 value_noise_std=b.value_noise_std, gradient_noise_std=b.gradient_noise_std)


class Belief:
    """The GP of the robot's touches with its support observations.

    Args:
        settings: the experiment's settings (settings.belief: hyperparameters and support).
        table_top: the known table's top (m, world z), where support observations stand.
        point, normal: the initial observation (3,), world frame, unit outward normal.

    Attributes:
        gp: the GPISP.
        support: the support observations' points added so far (belief.table_support).
        touches: the robot's own touches (N, 3): the initial observation, then every grasp's
            observations, without the support ones (what coverage and repeats count).
    """

    def __init__(self, settings: Settings, table_top: float, point: np.ndarray,
                 normal: np.ndarray):
        self.settings: BeliefSettings = settings.belief
        self.table_top = float(table_top)
        self.gp = make_belief(settings)
        self.support: list[np.ndarray] = []
        self.touches = np.asarray(point, dtype=float)[None].copy()
        self.gp.add(self.touches, np.asarray(normal, dtype=float)[None])
        self._add_support(self.touches, np.asarray(normal, dtype=float)[None])

    @classmethod
    def from_observations(cls, settings: Settings, table_top: float, points: np.ndarray,
                          normals: np.ndarray, noise: np.ndarray | None = None) -> Belief:
        """The belief of observed contacts (n, 3) with outward normals (n, 3), world frame,
        and their support observations; ``noise``: each point's position noise (n,), m (the
        GP's value noise std; None: belief.value_noise_std)."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        normals = np.asarray(normals, dtype=float).reshape(-1, 3)
        belief = cls(settings, table_top, points[0], normals[0])
        if noise is not None:  # every observation with its own noise, the first one too
            belief.gp, belief.support = make_belief(settings), []
            belief.gp.add(points, normals, value_noise_std=np.asarray(noise, dtype=float))
            belief._add_support(points, normals)
        elif len(points) > 1:
            belief.gp.add(points[1:], normals[1:])
            belief._add_support(points[1:], normals[1:])
        belief.touches = points.copy()
        return belief

    def copy(self) -> Belief:
        """An independent copy: adding to it leaves this belief as it is."""
        other = copy.copy(self)
        other.gp = self.gp.copy()
        other.support = list(self.support)
        other.touches = self.touches.copy()
        return other

    def add(self, points: np.ndarray, normals: np.ndarray,
            value_noise_std: np.ndarray | None = None,
            gradient_noise_std: np.ndarray | None = None) -> None:
        """Add touches (n, 3) with their outward normals (n, 3) as surface observations, and
        their support observations; the noise stds (n,) each, None: the GP's defaults."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        normals = np.asarray(normals, dtype=float).reshape(-1, 3)
        if len(points):
            self.gp.add(points, normals, value_noise_std, gradient_noise_std)
            self._add_support(points, normals)
        self.touches = np.vstack([self.touches, points])

    def add_free(self, points: np.ndarray, values: np.ndarray, noise_std: float) -> None:
        """Add free space seen outside: f = values (m,) at points (m, 3), value-only
        (sensing.unsensed "free"); they are not touches."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        if len(points):
            self.gp.add_values(points, values, noise_std)

    def _add_support(self, touches: np.ndarray, normals: np.ndarray) -> None:
        """belief.table_support: below each touch on a wall (outward normal |n_z| <= 0.7)
        more than belief.support_spacing above the table, a support observation at the wall's
        foot, SUPPORT_FOOT above the known table top, with the touch's horizontal normal (the
        wall continues down to the table); none within support_spacing of another."""
        b = self.settings
        if not b.table_support:
            return
        new: list[np.ndarray] = []
        normal: list[np.ndarray] = []
        for p, n in zip(touches, normals):
            h = np.array([n[0], n[1], 0.0])
            if abs(n[2]) > 0.7 or p[2] - self.table_top < b.support_spacing:
                continue
            foot = np.array([p[0], p[1], self.table_top + SUPPORT_FOOT])
            if any(np.linalg.norm(foot - o) < b.support_spacing for o in self.support + new):
                continue
            new.append(foot)
            normal.append(h / np.linalg.norm(h))
        if new:
            self.gp.add(np.array(new), np.array(normal))
            self.support += new


__all__ = ["SUPPORT_FOOT", "Belief", "make_belief"]
