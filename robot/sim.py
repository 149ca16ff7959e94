"""Simulated execution (paper Algorithm 1, IV-D-1): play until first contact, close, go back.

Only this module sees the true object. Motion between knots is linear in configuration space.

Resolution: contact is declared when a robot body comes within ``contact_tolerance`` (default
1 mm) of an obstacle. Stepping is conservative advancement: from the current distances d_b of
every body b and an upper bound of how far any point of b can move per unit of path
(``Robot.motion_bound``), each step advances the path only as far as no body can close the gap
below half the tolerance. So no contact is ever skipped, bodies never penetrate, and the contact
point found lies within the tolerance of the true first contact, with few steps far from
obstacles and fine ones near them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from uagrasp.checks import as_finite_array
from uagrasp.errors import InputError
from uagrasp.robot.model import Robot, coal_transform
from uagrasp.robot.proximity import BROAD_PHASE_MARGIN, Proximities, ProximityModel
from uagrasp.robot.world import WorldObject, default_table
from uagrasp.types import FloatArray


@dataclass(frozen=True)
class ContactSensor:
    """Tactile sensing noise: Gaussian on the contact point (m) and on the normal (before
    re-normalising; a std of 0.05 tilts normals by about 3 degrees). Zero = exact sensing."""

    point_noise_std: float = 0.0
    normal_noise_std: float = 0.0

    def __post_init__(self) -> None:
        for name in ("point_noise_std", "normal_noise_std"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise InputError(f"ContactSensor.{name} must be finite and >= 0, got {v!r}")

    def measure(self, point: FloatArray, normal: FloatArray,
                rng: np.random.Generator | None) -> tuple[FloatArray, FloatArray]:
        if self.point_noise_std == 0 and self.normal_noise_std == 0:
            return point.copy(), normal.copy()
        if rng is None:
            raise InputError("a noisy ContactSensor needs a numpy.random.Generator (rng)")
        p = point + rng.normal(0.0, self.point_noise_std, 3)
        n = normal + rng.normal(0.0, self.normal_noise_std, 3)
        return p, n / np.linalg.norm(n)


@dataclass(frozen=True)
class Contact:
    """A contact of a robot body with something.

    Attributes:
        point: sensed contact point on the other member's surface (world, m), (3,).
        normal: sensed outward surface normal of the other member there (world), (3,).
        true_point, true_normal: the same without sensor noise.
        body: name of the robot body that touched.
        other: "object" name, an obstacle name (e.g. "table"), or a robot body (self-contact).
        phase: "play" or "close".
        time: in "play", the path parameter in knots (k + s for s in [0, 1] between knots k and
            k+1); in "close", the closing fraction in [0, 1].
        distance: the gap at detection (<= contact tolerance), m.
        observation: True when it is a contact with the true object (the belief learns from it).
        configuration: the robot's configuration (nq,) at detection (where its pads were).
    """

    point: FloatArray
    normal: FloatArray
    true_point: FloatArray
    true_normal: FloatArray
    body: str
    other: str
    phase: str
    time: float
    distance: float
    observation: bool
    configuration: FloatArray | None = None


@dataclass(frozen=True)
class Motion:
    """Result of play() or close().

    Attributes:
        path: the configurations passed through, (M, nq): the knots reached and the stop.
        q: the final configuration, (nq,).
        contacts: every contact at the stop, in the order detected.
        time: play: path parameter at the stop (knots); close: final closing fraction.
        steps: distance evaluations made.
        finger_stops: close() only: per finger "object", "table", "self", "obstacle" or "limit".
    """

    path: FloatArray
    q: FloatArray
    contacts: tuple[Contact, ...]
    time: float
    steps: int
    finger_stops: tuple[str, ...] = field(default=())

    @property
    def touched(self) -> bool:
        """True when the true object was touched."""
        return any(c.observation for c in self.contacts)

    @property
    def observations(self) -> tuple[Contact, ...]:
        return tuple(c for c in self.contacts if c.observation)


@dataclass(frozen=True)
class _ClosingRates:
    """What close() steps with, from its start: direction (n_f, nq) of each finger's joints to
    their close targets; finger_of_body (F,) of the finger bodies; body_rate (F,) and
    pair_rate (P,), metres per unit of closing progress of a finger body and of a self-pair
    with a finger body; pair_fingers (P, 2), the fingers of each pair's bodies (-1: none)."""

    direction: FloatArray
    finger_of_body: np.ndarray
    body_rate: FloatArray
    pair_fingers: np.ndarray
    pair_rate: FloatArray


class World:
    """The robot, a table, optional obstacles and the hidden true object.

    Args:
        robot: the robot.
        true_object: the object to be explored (never shown to the planner); None for none.
        table: the table (default: ``default_table()``); None for no table.
        obstacles: further static obstacles.
        contact_tolerance: contact is declared at this gap, metres (the play resolution).

    Raises:
        InputError: when the object intersects the table (beyond 1 mm) or the robot's home
            posture, or the robot at home already touches the table.
    """

    def __init__(self, robot: Robot, true_object: WorldObject | None,
                 table: WorldObject | str | None = "default", obstacles: Sequence[WorldObject] = (),
                 contact_tolerance: float = 1e-3):
        self.robot = robot
        self.true_object = true_object
        self.table = default_table() if isinstance(table, str) else table
        self.obstacles = ([self.table] if self.table is not None else []) + list(obstacles)
        if not (np.isfinite(contact_tolerance) and 0 < contact_tolerance < 0.05):
            raise InputError(f"contact_tolerance must be in (0, 0.05) m, got {contact_tolerance!r}")
        self.tol = float(contact_tolerance)
        touchable = ([true_object] if true_object is not None else []) + self.obstacles
        self._touchable = touchable
        moving = [k for k, b in enumerate(robot.bodies) if b.joint_id != 0]
        self._moving = np.array(moving)
        # play(): every moving body against everything touchable.
        # A mesh object's exact distances are needed within the contact decision's reach only.
        margin = max(BROAD_PHASE_MARGIN, 2.0 * self.tol)
        self.contact_model = ProximityModel(robot, touchable, bodies=moving,
                                            broad_phase_margin=margin)
        # ... and every robot body against the others (a plan may drive two fingers, or the
        # wrist and the base, into each other: the real robot would stop there too).
        self.self_model = ProximityModel(robot, (), self_pairs=robot.self_pairs)
        self._self_reach = robot.pair_reach(robot.self_pairs)
        # close(): finger bodies against everything, and finger self-collisions.
        fingers = [k for k, b in enumerate(robot.bodies) if b.finger >= 0]
        self._finger_bodies = np.array(fingers)
        self.close_model = ProximityModel(robot, touchable, bodies=fingers,
                                          broad_phase_margin=margin)
        self.close_self = ProximityModel(
            robot, (), self_pairs=[(a, b) for a, b in robot.self_pairs
                                   if robot.bodies[a].finger >= 0 or robot.bodies[b].finger >= 0])
        self._validate()

    def _validate(self) -> None:
        import coal

        if self.true_object is not None and self.table is not None:
            req, res = coal.DistanceRequest(), coal.DistanceResult()
            d = coal.distance(self.true_object.shape.coal_geometry(),
                              coal_transform(self.true_object.pose),
                              self.table.shape.coal_geometry(), coal_transform(self.table.pose),
                              req, res)
            if d < -1e-3:
                raise InputError(f"the object {self.true_object!r} intersects the table "
                                 f"(penetration {-d * 1000:.1f} mm)")
        prox = self.contact_model.witnesses(self.robot.home)
        bad = np.flatnonzero(prox.distance <= self.tol)
        if bad.size:
            name = prox.names[bad[0]]
            what = name.split("|")[1]
            raise InputError(f"{what!r} intersects the robot's home posture (pair {name}, "
                             f"gap {prox.distance[bad[0]] * 1000:.1f} mm)")

    # --- play --------------------------------------------------------------------------
    def play(self, knots: object, sensor: ContactSensor | None = None,
             rng: np.random.Generator | None = None) -> Motion:
        """Follow a knot trajectory (K, nq) from knots[0] until the first contact of any body.

        Returns the configurations passed, the stop configuration and the contacts there.
        Table/obstacle contacts and self-contacts (two robot bodies, ``Robot.self_pairs``) stop
        the motion too; they are reported with observation=False.
        """
        Q = as_finite_array(knots, "trajectory", (None, self.robot.nq))
        if len(Q) == 0:
            raise InputError(f"trajectory: needs at least one knot, got shape {Q.shape}")
        _check_sensor(sensor, rng)
        for k in range(len(Q)):
            self.robot.check_q(Q[k], f"trajectory knot {k}", tol=1e-6)
        model, selfm = self.contact_model, self.self_model
        n_obj = len(self._touchable)
        moving = self._moving
        pair_reach = self._self_reach
        path = [Q[0]]
        steps = 0

        def distances(q: FloatArray) -> tuple[FloatArray, FloatArray]:
            return model.distances(q), selfm.distances(q)

        def stop(q: FloatArray, time: float) -> tuple[Contact, ...]:
            return (self._contacts(model, q, "play", time, sensor, rng)
                    + self._contacts(selfm, q, "play", time, sensor, rng))

        if len(Q) == 1:  # no segment to follow: the robot only stands at knots[0]
            d0, ds_ = distances(Q[0])
            if min(d0.min(initial=np.inf), ds_.min(initial=np.inf)) <= self.tol:
                return Motion(np.array([Q[0], Q[0]]), Q[0].copy(), stop(Q[0], 0.0), 0.0, 1)
            return Motion(Q.copy(), Q[0].copy(), (), 0.0, 1)
        d: FloatArray | None = None  # distances at the current configuration, once evaluated
        for k in range(len(Q) - 1):
            dq = Q[k + 1] - Q[k]
            rate = self.robot.motion_bound(dq)  # metres per unit path parameter, per body
            # Conservative advancement: a gap to an obstacle closes at most at the body's rate,
            # a gap between two bodies at their relative rate (Robot.pair_reach).
            rates = np.concatenate([np.tile(rate[moving], n_obj), pair_reach @ np.abs(dq)])
            s = 0.0
            while True:
                if d is None:
                    q = Q[k] + s * dq
                    d = np.concatenate(distances(q))
                    steps += 1
                    if d.min(initial=np.inf) <= self.tol:
                        path.append(q)
                        return Motion(np.array(path), q, stop(q, k + s), k + s, steps)
                if s >= 1.0:
                    break  # d now belongs to knot k + 1: the next segment starts from it
                with np.errstate(divide="ignore"):
                    ds = np.min(np.where(rates > 0, (d - 0.5 * self.tol) / rates, np.inf))
                s = min(1.0, s + ds)
                d = None
            path.append(Q[k + 1])
        return Motion(np.array(path), Q[-1].copy(), (), float(len(Q) - 1), steps)

    # --- close -------------------------------------------------------------------------
    def close(self, q: object, sensor: ContactSensor | None = None,
              rng: np.random.Generator | None = None) -> Motion:
        """Close every finger's joints toward their close targets (``Robot.close_target``: the
        HandSpec's close_targets, by default the upper limits), all at the same pace.

        A finger stops when one of its bodies touches the object, the table, an obstacle or
        another robot body (self-collision), or when its joints reach their limits.
        """
        q0 = self.robot.check_q(q, "close start configuration", tol=1e-6)
        _check_sensor(sensor, rng)
        rates = self._closing_rates(q0)
        n_f = len(self.robot.finger_dofs)
        progress = np.zeros(n_f)  # per finger, fraction of the way to its close target
        active = np.ones(n_f, dtype=bool)
        stops = ["limit"] * n_f
        contacts: list[Contact] = []
        steps = 0
        path = [q0]
        while active.any():
            qc = q0 + progress @ rates.direction
            d_env = self.close_model.distances(qc).reshape(len(self._touchable),
                                                           len(self._finger_bodies))
            d_self = self.close_self.distances(qc) if len(rates.pair_fingers) else np.zeros(0)
            steps += 1
            new_stop = self._finger_stops(d_env, d_self, active, stops, rates)
            if new_stop.any():
                time = float(progress[new_stop].max())
                contacts += self._stop_contacts(qc, new_stop, time, sensor, rng)
                active &= ~new_stop
                path.append(qc)
                if not active.any():
                    break
            if np.all(progress[active] >= 1.0):
                break
            ds = self._closing_step(d_env, d_self, active, rates)
            progress[active] = np.minimum(1.0, progress[active] + ds)
        qf = q0 + progress @ rates.direction
        if not np.array_equal(path[-1], qf):
            path.append(qf)
        return Motion(np.array(path), qf, tuple(contacts), float(progress.max()), steps,
                      tuple(stops))

    def _closing_rates(self, q0: FloatArray) -> _ClosingRates:
        """Each finger's closing direction from q0 and the rates at which the finger bodies
        (and the self-pairs with a finger body) can close a gap per unit of closing."""
        robot = self.robot
        direction = np.zeros((len(robot.finger_dofs), robot.nq))
        for f, dofs in enumerate(robot.finger_dofs):
            direction[f, list(dofs)] = robot.close_target[list(dofs)] - q0[list(dofs)]

        def rate(b: int) -> float:
            return robot.body_motion_bound(b, direction[robot.bodies[b].finger])

        pairs = self.close_self.pairs
        return _ClosingRates(
            direction=direction,
            finger_of_body=np.array([robot.bodies[b].finger for b in self._finger_bodies]),
            body_rate=np.array([rate(b) for b in self._finger_bodies]),
            pair_fingers=np.array([[robot.bodies[a].finger, robot.bodies[b].finger]
                                   for a, b in pairs]).reshape(-1, 2),
            pair_rate=np.array([sum(rate(b) for b in (a, c) if robot.bodies[b].finger >= 0)
                                for a, c in pairs]))

    def _finger_stops(self, d_env: FloatArray, d_self: FloatArray, active: np.ndarray,
                      stops: list[str], rates: _ClosingRates) -> np.ndarray:
        """Which active fingers touch something now (n_f,); their ``stops`` entry says what
        ("object", "table", "obstacle" or "self")."""
        hit_env = d_env <= self.tol
        hit_self = d_self <= self.tol
        new_stop = np.zeros(len(active), dtype=bool)
        for f in np.flatnonzero(active):
            env = hit_env[:, rates.finger_of_body == f].any(axis=1)
            slf = hit_self & (rates.pair_fingers == f).any(axis=1)
            if not (env.any() or slf.any()):
                continue
            new_stop[f] = True
            if env.any():
                other = self._touchable[int(np.flatnonzero(env)[0])]
                stops[f] = ("object" if other is self.true_object else
                            "table" if other is self.table else "obstacle")
            else:
                stops[f] = "self"
        return new_stop

    def _stop_contacts(self, qc: FloatArray, new_stop: np.ndarray, time: float,
                       sensor: ContactSensor | None,
                       rng: np.random.Generator | None) -> list[Contact]:
        """The contacts at qc of the fingers that stopped there."""
        robot = self.robot
        found = self._contacts(self.close_model, qc, "close", time, sensor, rng)
        if len(self.close_self.pairs):
            found += self._contacts(self.close_self, qc, "close", time, sensor, rng)
        stopped = {robot.bodies[b].name for b in self._finger_bodies
                   if new_stop[robot.bodies[b].finger]}
        return [c for c in found if c.body in stopped or c.other in stopped]

    def _closing_step(self, d_env: FloatArray, d_self: FloatArray, active: np.ndarray,
                      rates: _ClosingRates) -> float:
        """The safe step of closing progress for the fingers still moving: no gap closes
        below half the tolerance (conservative advancement)."""
        moving_body = active[rates.finger_of_body]
        gap = d_env.min(axis=0, initial=np.inf)  # (finger bodies,); inf: nothing touchable
        cand = [(gap[moving_body] - 0.5 * self.tol)
                / np.maximum(rates.body_rate[moving_body], 1e-12)]
        if len(rates.pair_fingers):
            pm = np.array([(f0 >= 0 and active[f0]) or (f1 >= 0 and active[f1])
                           for f0, f1 in rates.pair_fingers])
            if pm.any():
                cand.append((d_self[pm] - 0.5 * self.tol)
                            / np.maximum(rates.pair_rate[pm], 1e-12))
        return float(min(np.min(c) for c in cand if len(c)))

    def backw(self, motion: Motion) -> FloatArray:
        """The path back home: the configurations of a motion, in reverse order (M, nq)."""
        return motion.path[::-1].copy()

    # --- contacts ----------------------------------------------------------------------
    def _contacts(self, model: ProximityModel, q: FloatArray, phase: str, time: float,
                  sensor: ContactSensor | None,
                  rng: np.random.Generator | None) -> tuple[Contact, ...]:
        prox: Proximities = model.witnesses(q)
        out = []
        for k in np.flatnonzero(prox.distance <= self.tol):
            body_name = self.robot.bodies[prox.body[k]].name
            if prox.other_body[k] >= 0:
                other_name = self.robot.bodies[prox.other_body[k]].name
                is_obj = False
                true_n = -prox.normal[k]
            else:
                obj = model.objects[model.other_object[k]]
                other_name = obj.name
                is_obj = obj is self.true_object
                true_n = obj.normals(prox.point_other[k][None])[0]
            true_p = prox.point_other[k].copy()
            if is_obj and sensor is not None:
                p, n = sensor.measure(true_p, true_n, rng)
            else:
                p, n = true_p.copy(), true_n.copy()
            out.append(Contact(p, n, true_p, true_n, body_name, other_name, phase, float(time),
                               float(prox.distance[k]), is_obj, q.copy()))
        return tuple(out)

    def __repr__(self) -> str:
        return (f"World(robot={self.robot!r}, object={self.true_object!r}, "
                f"obstacles={[o.name for o in self.obstacles]})")


def _check_sensor(sensor: ContactSensor | None, rng: np.random.Generator | None) -> None:
    """Reject a noisy sensor without a Generator up front, not at the first object contact."""
    if sensor is not None and (sensor.point_noise_std > 0 or sensor.normal_noise_std > 0) \
            and rng is None:
        raise InputError("a noisy ContactSensor needs a numpy.random.Generator (rng)")
