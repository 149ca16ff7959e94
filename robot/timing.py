"""A planned path as a trajectory a controller can take: timed within the joint limits by TOPP-RA.

A plan is K knots (K, nq) joined by straight segments in joint space: the path the continuous
check (``Planner.check``) passed. :func:`time_parametrize` keeps exactly that path: each segment
is timed by TOPP-RA (``toppra``), rest to rest, the fastest within the joint velocity and
acceleration limits, and the pieces are joined: every configuration lies on its checked segment.
The robot comes to rest at every knot: a corner of a polygonal path can be passed no other way
without leaving it. The samples include every knot, so a controller that interpolates between
them turns where the plan does.

Limits (:func:`joint_limits`): velocities are the URDF's (``<limit velocity=...>``, Pinocchio's
``model.velocityLimit``), rad/s or m/s; URDFs carry no acceleration limits, so the robot's
preset states them (``RobotPreset.acceleration_limit``, per joint
``RobotPreset.acceleration_limits``; DEFAULT_ACCELERATION for a robot without a preset),
rad/s^2 or m/s^2. TOPP-RA meets them at its grid points; the samples exported are checked and,
where one exceeds a limit between grid points, the whole timing is slowed uniformly until none
does.

Joints: every actuated joint of the model in its order, mimic joints included (the SDH's
``sdh_f2_knuckle`` mirrors ``sdh_f1_knuckle``): a mimic joint's position is Pinocchio's
``offset + scaling * q[driver]``, its velocity and acceleration ``scaling`` times its driver's;
its limits are its driver's times ``|scaling|`` (the model keeps no limits of its own for it).

Exports (:class:`TimedTrajectory`): JSON in the shape of a ROS ``trajectory_msgs/
JointTrajectory`` (``joint_names``, ``points`` with ``positions``, ``velocities``,
``accelerations`` and ``time_from_start`` in seconds) and CSV; no ROS dependency.
"""

from __future__ import annotations

import csv
import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uagrasp.checks import as_finite_array
from uagrasp.errors import InputError
from uagrasp.robot.model import Robot
from uagrasp.types import FloatArray, IntArray

DEFAULT_ACCELERATION = 1.0
"""Acceleration limit (rad/s^2, m/s^2 for a prismatic joint) of every joint of a robot built
without a preset (a preset states its own: ``RobotPreset.acceleration_limit``)."""

GRID_PER_SEGMENT = 16
"""TOPP-RA grid intervals per segment of the plan."""

DEFAULT_DT = 0.01
"""Seconds between the exported samples."""


@dataclass(frozen=True)
class JointLimits:
    """Every actuated joint of a robot and its limits.

    Attributes:
        names: the joints, (J,), in the model's order; mimic joints included.
        driver: the coordinate of q each joint follows, (J,).
        scaling, offset: joint position = offset + scaling * q[driver] (rad or m), (J,); 1 and
            0 for a joint with a coordinate of its own.
        velocity: per coordinate of q, (nq,), rad/s or m/s (the URDF's).
        acceleration: per coordinate of q, (nq,), rad/s^2 or m/s^2 (the preset's).
    """

    names: tuple[str, ...]
    driver: IntArray
    scaling: FloatArray
    offset: FloatArray
    velocity: FloatArray
    acceleration: FloatArray

    def joints(self, values: FloatArray, derivative: int = 0) -> FloatArray:
        """Per-joint values (M, J) of coordinate values (M, nq): positions (``derivative`` 0,
        the offset added) or velocities, accelerations (1, 2: scaled only)."""
        out = values[:, self.driver] * self.scaling + 0.0  # (no -0.0)
        return out + self.offset if derivative == 0 else out

    @property
    def joint_velocity(self) -> FloatArray:
        """Velocity limit of each joint (J,): its driver's times |scaling|."""
        return np.asarray(self.velocity[self.driver] * np.abs(self.scaling))

    @property
    def joint_acceleration(self) -> FloatArray:
        """Acceleration limit of each joint (J,): its driver's times |scaling|."""
        return np.asarray(self.acceleration[self.driver] * np.abs(self.scaling))


def actuated_joints(robot: Robot) -> list[tuple[str, int, float, float]]:
    """(name, driving coordinate, scaling, offset) of every 1-DOF and mimic joint of the
    model, in its order: the joint's position is offset + scaling * q[coordinate]."""
    model = robot.model
    found = []
    for jid in range(1, model.njoints):
        joint = model.joints[jid]
        if joint.nq == 1:
            found.append((str(model.names[jid]), int(joint.idx_q), 1.0, 0.0))
        elif joint.shortname() == "JointModelMimic":
            mimic = joint.extract()
            found.append((str(model.names[jid]), int(mimic.idx_v), float(mimic.scaling),
                          float(mimic.offset)))
    return found


def joint_limits(robot: Robot) -> JointLimits:
    """The robot's joints and limits: velocities from the URDF, accelerations from its preset
    (InputError naming a joint without a positive, finite limit)."""
    joints = actuated_joints(robot)
    velocity = np.array(robot.model.velocityLimit, dtype=float)
    preset = robot.preset
    acceleration = np.full(robot.nq, DEFAULT_ACCELERATION if preset is None
                           else float(preset.acceleration_limit))
    for name, value in (() if preset is None else preset.acceleration_limits):
        acceleration[robot.joint_dof(name)] = float(value)
    names = robot.dof_names
    for what, limit in (("velocity", velocity), ("acceleration", acceleration)):
        bad = np.flatnonzero(~(np.isfinite(limit) & (limit > 0)))
        if len(bad):
            k = int(bad[0])
            raise InputError(f"robot {robot.name}: joint {names[k]!r} has no positive, finite "
                             f"{what} limit ({limit[k]!r}); "
                             + ("give one in its URDF" if what == "velocity" else
                                "set acceleration_limit(s) in its robot file"))
    return JointLimits(tuple(j[0] for j in joints), np.array([j[1] for j in joints], dtype=int),
                       np.array([j[2] for j in joints]), np.array([j[3] for j in joints]),
                       velocity, acceleration)


@dataclass(frozen=True)
class TimedTrajectory:
    """A trajectory sampled in time, every actuated joint (see :func:`time_parametrize`).

    Attributes:
        joint_names: (J,), the model's order, mimic joints included.
        times: seconds from the start, (M,), strictly increasing from 0.
        positions, velocities, accelerations: (M, J): rad, rad/s, rad/s^2 (m, m/s, m/s^2 for
            a prismatic joint).
        seconds: wall time TOPP-RA took.
        slowed: the uniform slow-down applied after TOPP-RA so that every sample keeps its
            limits (1: none needed).
    """

    joint_names: tuple[str, ...]
    times: FloatArray
    positions: FloatArray
    velocities: FloatArray
    accelerations: FloatArray
    seconds: float = 0.0
    slowed: float = 1.0

    @property
    def duration(self) -> float:
        """Seconds from the first sample to the last."""
        return float(self.times[-1])

    def to_ros(self) -> dict[str, Any]:
        """The trajectory as a ROS JointTrajectory's fields (``time_from_start`` in seconds)."""
        points = [{"positions": p.tolist(), "velocities": v.tolist(),
                   "accelerations": a.tolist(), "time_from_start": float(t)}
                  for t, p, v, a in zip(self.times, self.positions, self.velocities,
                                        self.accelerations)]
        return {"joint_names": list(self.joint_names), "points": points}

    def write(self, path: str | Path) -> Path:
        """Write JSON (``.json``, :meth:`to_ros`) or CSV (``.csv``: a column
        ``time_from_start``, then ``<joint>``, ``<joint>_velocity``, ``<joint>_acceleration``
        per joint); InputError for another suffix."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in (".json", ".csv"):
            raise InputError(f"{path}: a trajectory is written as .json or .csv")
        path.parent.mkdir(parents=True, exist_ok=True)
        if suffix == ".json":
            path.write_text(json.dumps(self.to_ros(), indent=1) + "\n", encoding="utf-8")
            return path
        with path.open("w", newline="", encoding="utf-8") as f:
            out = csv.writer(f)
            out.writerow(["time_from_start", *self.joint_names,
                          *(f"{n}_velocity" for n in self.joint_names),
                          *(f"{n}_acceleration" for n in self.joint_names)])
            for row in np.column_stack([self.times, self.positions, self.velocities,
                                        self.accelerations]):
                out.writerow([repr(float(v)) for v in row])
        return path


class _Segment:
    """One straight segment of the plan as toppra's geometric path: q(s) = a + s (b - a) / L
    for s in [0, L], L = max |b - a| (so that max |q'| = 1 however short the segment: TOPP-RA's
    solver fails on tiny ones otherwise); q' constant and q'' = 0, so TOPP-RA's
    constant-acceleration timing keeps the limits between its grid points too."""

    def __init__(self, a: FloatArray, b: FloatArray):
        self.length = float(np.max(np.abs(b - a)))
        self.a, self.step = a, (b - a) / self.length
        self.dof = len(a)
        self.path_interval = np.array([0.0, self.length])

    def __call__(self, s: Any, order: int = 0) -> FloatArray:
        s = np.asarray(s, dtype=float)[..., None]
        if order == 0:
            return np.asarray(self.a + s * self.step)
        return np.asarray(np.broadcast_to(self.step if order == 1 else 0.0 * self.step,
                                          (*s.shape[:-1], self.dof)).copy())


def _distinct(knots: FloatArray) -> FloatArray:
    """The knots without repeats (a segment of zero length has no timing)."""
    keep = [0] + [k for k in range(1, len(knots))
                  if np.max(np.abs(knots[k] - knots[k - 1])) > 1e-9]
    return knots[keep]


def time_parametrize(robot: Robot, knots: object, dt: float = DEFAULT_DT,
                     limits: JointLimits | None = None) -> TimedTrajectory:
    """The fastest timing of the polygonal path through ``knots`` (K, nq, rad or m) within
    the joint limits (default :func:`joint_limits`), at rest at every knot, sampled every
    ``dt`` seconds (and at the end).

    Raises:
        InputError: bad knots (shape, not finite, outside the joint limits) or ``dt``.
    """
    import time

    Q = as_finite_array(knots, "trajectory", (None, robot.nq))
    if len(Q) == 0 or not (np.isfinite(dt) and dt > 0):
        raise InputError(f"time_parametrize: needs at least one knot and dt > 0 s, got "
                         f"{len(Q)} knots, dt {dt!r}")
    for k, q in enumerate(Q):
        robot.check_q(q, f"trajectory knot {k}", tol=1e-6)
    lim = joint_limits(robot) if limits is None else limits
    t0 = time.perf_counter()
    Q = _distinct(Q)
    if len(Q) == 1:  # standing still
        zero = np.zeros((1, robot.nq))
        return _sampled(lim, np.zeros(1), Q, zero, zero, time.perf_counter() - t0)
    times, pos, vel, acc = _toppra(Q, lim, dt)
    # TOPP-RA meets the limits at its grid points; between them a sample may exceed one by a
    # little: slow the whole timing down uniformly (v / c, a / c^2) until none does.
    c = max(1.0, float(np.max(np.abs(vel) / lim.velocity)),
            float(np.sqrt(np.max(np.abs(acc) / lim.acceleration))))
    if c > 1.0:
        c *= 1.0 + 1e-9
        times, vel, acc = times * c, vel / c, acc / c ** 2
    return _sampled(lim, times, pos, vel, acc, time.perf_counter() - t0, c)


def _toppra(Q: FloatArray, lim: JointLimits, dt: float
            ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """TOPP-RA on each segment of Q, rest to rest: (times (M,), q, dq, ddq (M, nq)), sampled
    every dt and at every knot (a controller interpolating the samples turns at the knots)."""
    import toppra
    import toppra.algorithm

    logging.getLogger("toppra").setLevel(logging.ERROR)
    constraints = [toppra.constraint.JointVelocityConstraint(lim.velocity),
                   toppra.constraint.JointAccelerationConstraint(lim.acceleration)]
    pieces = []
    for k in range(len(Q) - 1):
        segment = _Segment(Q[k], Q[k + 1])
        grid = np.linspace(0.0, segment.length, GRID_PER_SEGMENT + 1)
        algo = toppra.algorithm.TOPPRA(constraints, segment, gridpoints=grid,
                                       parametrizer="ParametrizeConstAccel")
        timed = algo.compute_trajectory(0.0, 0.0)
        if timed is None:
            raise InputError(f"time_parametrize: TOPP-RA found no timing of segment {k} "
                             f"({algo.problem_data.return_code})")
        pieces.append(timed)
    starts = np.concatenate([[0.0], np.cumsum([float(p.duration) for p in pieces])])
    times = np.union1d(np.arange(0.0, starts[-1], dt), starts)
    times = times[np.concatenate([[True], np.diff(times) > 1e-6])]
    times[-1] = starts[-1]
    seg = np.clip(np.searchsorted(starts, times, side="right") - 1, 0, len(pieces) - 1)
    out = np.zeros((3, len(times), Q.shape[1]))
    for k, piece in enumerate(pieces):
        sel = seg == k
        local = np.clip(times[sel] - starts[k], 0.0, float(piece.duration))
        for order in range(3):
            out[order, sel] = piece(local, order)
    return times, out[0], out[1], out[2]


def _sampled(lim: JointLimits, times: FloatArray, q: FloatArray, dq: FloatArray,
             ddq: FloatArray, seconds: float, slowed: float = 1.0) -> TimedTrajectory:
    """The coordinates' samples as every joint's (mimic joints from their drivers)."""
    return TimedTrajectory(lim.names, np.asarray(times, dtype=float), lim.joints(q),
                           lim.joints(dq, 1), lim.joints(ddq, 2), seconds, slowed)


__all__ = ["DEFAULT_ACCELERATION", "DEFAULT_DT", "GRID_PER_SEGMENT", "JointLimits",
           "TimedTrajectory", "actuated_joints", "joint_limits", "time_parametrize"]
