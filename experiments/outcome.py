"""Does the grasp hold? A grasp's outcome on the true object (beyond the paper; outcome.lift).

After close(), the grasp is tested twice, both on the truth (a controller never sees either,
only whether its own lift held, as a real robot's wrist would tell it):

- the **lift test** in MuJoCo (:mod:`uagrasp.robot.lift`): squeeze, lift the palm, hold; it
  holds if the object stays in the hand, clear of the table;
- the **analytic quality** of the grasp's contacts on the true surface with their true normals
  (:mod:`uagrasp.robot.quality`): force closure and the Ferrari-Canny epsilon.

A grasp whose fingers did not close (Algorithm 1 closes only when play() touched nothing) is
closed first, on the true world with a copy of the run's stream, so the test always judges a
closed hand and never changes the run: the belief learns from the loop's own contacts only.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from uagrasp.experiments.rollout import Rollout, Touched
from uagrasp.experiments.settings import OutcomeSettings
from uagrasp.robot.lift import LiftResult, LiftScene, LiftSettings
from uagrasp.robot.quality import contacts_quality
from uagrasp.robot.sim import Contact
from uagrasp.robot.world import WorldObject


@dataclass(frozen=True)
class GraspOutcome:
    """The outcome of one grasp.

    Attributes:
        lifted: the lift test held the object.
        force_closure: the contacts are force closure (mu = outcome.quality_mu).
        ferrari_canny: their Ferrari-Canny epsilon (0 when not force closure).
        fingers_in_contact: fingers touching the object at the end of the hold (MuJoCo).
        contacts: the object contacts judged (true points and normals).
        lift: the lift test's result with its recording (robot q and object poses over time).
        seconds: wall time of the whole test (closing a hand left open, quality, lift).
    """

    lifted: bool
    force_closure: bool
    ferrari_canny: float
    fingers_in_contact: int
    contacts: tuple[Contact, ...]
    lift: LiftResult
    seconds: float = 0.0

    def columns(self) -> dict[str, Any]:
        """The GraspRecord columns of the outcome (0/1 flags)."""
        return {"lifted": int(self.lifted), "force_closure": int(self.force_closure),
                "ferrari_canny": float(self.ferrari_canny),
                "fingers_in_contact": int(self.fingers_in_contact)}


def lift_settings(s: OutcomeSettings) -> LiftSettings:
    """The lift test's settings from the experiment's outcome section."""
    return LiftSettings(friction=s.friction, density=s.density, finger_torque=s.finger_torque,
                        finger_force=s.finger_force, lift_height=s.lift_height,
                        lift_time=s.lift_time, hold_time=s.hold_time,
                        max_displacement=s.max_displacement, max_rotation=s.max_rotation,
                        min_clearance=s.min_clearance)


class OutcomeTest:
    """Tests grasps on one true object: its MuJoCo scene is built once (first use).

    Args:
        settings: the outcome section (its physics, criteria and quality_mu).
        rollout: play and close on the true world (its robot, table and object).
        true_object: the object.
    """

    def __init__(self, settings: OutcomeSettings, rollout: Rollout, true_object: WorldObject):
        self.settings = settings
        self.rollout = rollout
        self.true_object = true_object
        self._scene: LiftScene | None = None

    @property
    def scene(self) -> LiftScene:
        if self._scene is None:
            world = self.rollout.world
            self._scene = LiftScene(world.robot, self.true_object, world.table,
                                    lift_settings(self.settings))
        return self._scene

    def __call__(self, touched: Touched, rng: np.random.Generator) -> GraspOutcome:
        """The outcome of the grasp ``touched`` (play() and close() done); ``rng``: the run's
        stream, of which only a copy is used (closing an open hand draws sensor noise)."""
        t0 = time.perf_counter()
        if not touched.closed:
            touched = copy.copy(touched)
            touched.contacts = list(touched.contacts)
            touched = Rollout(self.rollout.world, self.rollout.sensor, True).close(
                touched, copy.deepcopy(rng))
        q = touched.closing[-1] if len(touched.closing) else touched.motion.q
        contacts = tuple(c for c in touched.contacts if c.observation)
        quality = contacts_quality(self.true_object, contacts, mu=self.settings.quality_mu)
        lift = self.scene.run(q)
        return GraspOutcome(bool(lift.lifted), bool(quality.force_closure),
                            float(quality.epsilon), int(lift.fingers_in_contact), contacts, lift,
                            time.perf_counter() - t0)


__all__ = ["GraspOutcome", "OutcomeTest", "lift_settings"]
