"""A planned grasp played on a world: Algorithm 1's ``play`` and ``close``, on any world.

:class:`Rollout` plays a :class:`~uagrasp.experiments.planner.Planned` grasp on the world it is
given (the true one in the loop; a copy for the oracle's candidates; the belief's imagined one
for a controller that predicts) with the random stream it is given, and changes nothing else.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from uagrasp.experiments.planner import Planned
from uagrasp.robot.sim import Contact, ContactSensor, Motion, World


@dataclass
class Touched:
    """What play() and close() did: play's motion, every contact (play's, then close's new
    ones), the closing path (M, nq; empty when the fingers did not close), and seconds."""

    motion: Motion
    contacts: list[Contact]
    closing: np.ndarray
    self_stop: bool
    t_play: float
    closed: bool = False
    t_close: float = 0.0

    @property
    def observations(self) -> list[Contact]:
        """The contacts with the object (those that become observations)."""
        return [c for c in self.contacts if c.observation]


@dataclass(frozen=True)
class Rollout:
    """play() and close() on ``world`` with ``sensor``; ``close_after_contact``: close the
    fingers after an object contact too (loop.close_after_contact)."""

    world: World
    sensor: ContactSensor
    close_after_contact: bool = False

    def play(self, planned: Planned, rng: np.random.Generator) -> Touched:
        """Follow the plan until any robot body touches something (the object, the table, an
        obstacle or itself)."""
        t0 = time.perf_counter()
        motion = self.world.play(planned.trajectory, self.sensor, rng)
        t_play = time.perf_counter() - t0
        contacts = list(motion.contacts)
        robot_bodies = {b.name for b in self.world.robot.bodies}
        self_stop = bool(contacts) and all(c.other in robot_bodies for c in contacts)
        return Touched(motion, contacts, np.zeros((0, self.world.robot.nq)), self_stop, t_play)

    def close(self, touched: Touched, rng: np.random.Generator) -> Touched:
        """Close the fingers from where play() stopped. Algorithm 1 closes them only when
        play() touched nothing; close_after_contact (beyond the paper) also after an object
        contact, for more contacts per grasp. A closing contact within 2 mm of one of play's
        is the same contact and is not counted twice."""
        if touched.contacts and not (self.close_after_contact and touched.motion.touched):
            return touched
        t0 = time.perf_counter()
        fingers = self.world.close(touched.motion.q, self.sensor, rng)
        touched.t_close = time.perf_counter() - t0
        known = [c.true_point for c in touched.contacts]
        touched.contacts += [c for c in fingers.contacts
                             if all(np.linalg.norm(c.true_point - p) > 2e-3 for p in known)]
        touched.closing = fingers.path
        touched.closed = True
        return touched

    def __call__(self, planned: Planned, rng: np.random.Generator) -> Touched:
        """play(), then close()."""
        return self.close(self.play(planned, rng), rng)

    def backw(self, touched: Touched) -> np.ndarray:
        """The way home (M, nq): open the fingers along the closing path, then play the
        approach backwards."""
        return np.vstack([touched.closing[::-1], self.world.backw(touched.motion)])


__all__ = ["Rollout", "Touched"]
