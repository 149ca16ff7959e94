"""What the belief learns from a grasp's contacts, by where the robot senses (issue 33).

Under ``sensing.model = ["body"]`` (the paper's assumption, profile paper and best) every
object contact is an observation, exactly as before. Otherwise a contact no sensor read
(:class:`~uagrasp.robot.tactile.Skin`) still stopped the motion, and ``sensing.unsensed`` says
what it teaches:

- "stop": nothing;
- "wrench": the wrist force/torque sensor's localisation on the touching link
  (:func:`~uagrasp.robot.tactile.localise`), a surface observation with its own, larger
  noise (the paper: "A GP potentially allows to even mix modalities with different
  precision");
- "free": the free space the fingers swept before the stop (and while closing), observed
  outside: at a swept body centre x, whose depth r inside its body bounds the object's
  distance from below, f(x) = max(psi(x), r) (a value-only observation,
  ``GPISP.add_values``), where psi(x) < r + free_margin: near the belief's surface;
- "wrench+free": both.

:class:`Sensing` makes an :class:`Observed` of a grasp's :class:`~uagrasp.experiments.rollout
.Touched`: the loop adds it to the belief, and the imagination predicts with the same one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from uagrasp.experiments.rollout import Touched
from uagrasp.experiments.settings import Settings
from uagrasp.gpisp import GPISP
from uagrasp.robot.model import Robot
from uagrasp.robot.tactile import PadModel, Skin, WrenchModel, localise, swept_points
from uagrasp.types import FloatArray


@dataclass
class Observed:
    """What one grasp's contacts teach the belief (world frame, metres).

    Attributes:
        points, normals: the surface observations (n, 3): read contacts, then localised ones.
        value_noise_std, gradient_noise_std: their noise (n,) each; None: the belief's
            defaults (every observation of the "body" model, as before issue 33).
        sensed, unsensed: the object contacts a sensor read, and those it did not.
        sensors: the pad (or link) that read each sensed contact.
        localised: the unsensed contacts located from the wrench.
        free_points (m, 3), free_values (m,): the swept points observed outside, f = value.
        free_noise_std: their value noise.
    """

    points: FloatArray
    normals: FloatArray
    value_noise_std: FloatArray | None = None
    gradient_noise_std: FloatArray | None = None
    sensed: int = 0
    unsensed: int = 0
    sensors: list[str] = field(default_factory=list)
    localised: int = 0
    free_points: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    free_values: FloatArray = field(default_factory=lambda: np.zeros(0))
    free_noise_std: float = 0.01

    def add_to(self, gp: GPISP) -> None:
        """Condition ``gp`` on these observations (surface ones, then the free ones)."""
        if len(self.points):
            gp.add(self.points, self.normals, self.value_noise_std, self.gradient_noise_std)
        if len(self.free_points):
            gp.add_values(self.free_points, self.free_values, self.free_noise_std)


class Sensing:
    """The sensing model of an experiment (settings.sensing) on ``robot``.

    Raises:
        InputError: sensing.model names a link the robot does not have, or "pads" on a
            robot without pads.
    """

    def __init__(self, settings: Settings, robot: Robot):
        s = settings.sensing
        self.settings = s
        self.robot = robot
        self.skin = Skin(robot, s.model, PadModel(
            s.taxel_pitch, s.pad_angle, point_noise_std=s.pad_point_noise_std,
            normal_noise_std=s.pad_normal_noise_std))
        self.wrench = (WrenchModel(s.wrench_force, s.wrench_force_noise_std,
                                   s.wrench_torque_noise_std)
                       if "wrench" in s.unsensed else None)
        self.free = "free" in s.unsensed

    @property
    def everywhere(self) -> bool:
        """True under "body": every object contact is an observation, as in the paper."""
        return self.skin.everywhere

    def observe(self, touched: Touched, gp: GPISP,
                rng: np.random.Generator | None) -> Observed:
        """The observations of ``touched``'s object contacts (and, with "free", of the swept
        space, read against ``gp``: the belief before this grasp). ``rng``: the sensors'
        noise (None: exact readings, as in the imagination)."""
        contacts = touched.observations
        s = self.settings
        if self.everywhere:  # the paper's update: every object contact, as read
            out = Observed(np.array([c.point for c in contacts]).reshape(-1, 3),
                           np.array([c.normal for c in contacts]).reshape(-1, 3),
                           sensed=len(contacts), sensors=[c.body for c in contacts],
                           free_noise_std=s.free_value_noise_std)
            if self.free:
                out.free_points, out.free_values = self._free_space(touched, gp)
            return out
        pts, nrm, vn, gn, sensors, unsensed = [], [], [], [], [], []
        for c in contacts:
            reading = self.skin.read(c, rng)
            if reading is None:
                unsensed.append(c)
                continue
            pts.append(reading.point)
            nrm.append(reading.normal)
            sensors.append(reading.sensor)
        vn += [gp.value_noise_std] * len(pts)
        gn += [gp.gradient_noise_std] * len(pts)
        localised = 0
        for c in unsensed:
            found = (None if self.wrench is None
                     else localise(self.robot, c, self.wrench, rng))
            if found is not None:
                pts.append(found[0])
                nrm.append(found[1])
                vn.append(s.wrench_value_noise_std)
                gn.append(s.wrench_gradient_noise_std)
                localised += 1
        out = Observed(np.array(pts).reshape(-1, 3), np.array(nrm).reshape(-1, 3),
                       np.array(vn), np.array(gn), len(sensors), len(unsensed), sensors,
                       localised, free_noise_std=s.free_value_noise_std)
        if self.free:
            out.free_points, out.free_values = self._free_space(touched, gp)
        return out

    def _free_space(self, touched: Touched, gp: GPISP) -> tuple[FloatArray, FloatArray]:
        """The swept body centres x where the belief's psi(x) is below their depth r plus
        free_margin (there it contradicts the sweep, or could: near its surface), the most
        contradicted first, at most free_per_grasp, free_spacing apart. Each observes
        f(x) = max(psi(x), r): the sweep's bound where psi breaks it, else the belief's own
        value, which the sweep confirms (its variance there drops)."""
        s = self.settings
        path = np.vstack([touched.motion.path, touched.closing]).reshape(-1, self.robot.nq)
        points, depth = swept_points(self.robot, path, s.free_spacing)
        if not len(points) or s.free_per_grasp == 0:
            return np.zeros((0, 3)), np.zeros(0)
        psi = gp.query_mean(points)
        excess = psi - depth
        keep: list[int] = []
        for i in np.argsort(excess, kind="stable"):
            if excess[i] >= s.free_margin or len(keep) >= s.free_per_grasp:
                break
            if all(np.linalg.norm(points[i] - points[j]) >= s.free_spacing for j in keep):
                keep.append(int(i))
        return points[keep].reshape(-1, 3), np.maximum(psi[keep], depth[keep])

    def columns(self, observed: Observed) -> dict[str, object]:
        """The grasp's sensing columns of results.csv (experiments.record)."""
        out: dict[str, object] = {"sensed_contacts": observed.sensed,
                                  "unsensed_contacts": observed.unsensed}
        if not self.everywhere:
            out["pads_touched"] = ";".join(sorted(observed.sensors))
        if self.wrench is not None and not self.everywhere:
            out["localised_contacts"] = observed.localised
        if self.free:
            out["free_points"] = len(observed.free_points)
        return out


__all__ = ["Observed", "Sensing"]
