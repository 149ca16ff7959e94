"""The timeline of a recording: keyframes of the robot and each grasp's time window
(see the package docstring for the phases of a grasp).

With outcome.lift, a grasp's window has a lift phase between its closing and its belief
update (:class:`LiftWindow`): MuJoCo's recorded states of the lift test replayed (the robot's
configurations, the true object's poses), then the robot and the object back where they stood
(the loop's world is kinematic; the test ran on a copy of it), for the update and the way home.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from uagrasp.errors import InputError
from uagrasp.types import FloatArray, IntArray

if TYPE_CHECKING:
    from uagrasp.experiments.loop import Episode
    from uagrasp.experiments.outcome import GraspOutcome
    from uagrasp.robot.model import Robot

MAX_FRAMES_PER_PHASE = 25
"""At most this many keyframes per phase (approach, closing, back) of a grasp."""
JOINT_STEP = 0.05
"""Joint-space path length (rad, Euclidean) between keyframes before the cap applies."""
FRAME_DT = 0.08
"""Seconds between keyframes."""
HOLD_TOUCH = 0.3
"""Seconds the robot rests at the end of the approach."""
HOLD_UPDATE = 0.5
"""Seconds between the end of sensing and the belief update."""
HOLD_AFTER = 0.4
"""Seconds the robot rests at its contact configuration after the update."""
GAP = 0.3
"""Seconds between one grasp's return home and the next grasp's start."""
LIFT_TIME_SCALE = 1.0
"""Recording seconds per simulated second of a lift test (1: MuJoCo's own pace; the default
test's squeeze, lift and hold take 2.4 s)."""
LIFT_REST = 0.4
"""Seconds the robot rests at the end of the lift's hold before it and the object go back."""
OBJECT_STEP = 0.005
"""Object travel (m) that counts as one JOINT_STEP when the lift's keyframes are chosen."""


@dataclass(frozen=True)
class ContactMark:
    """One contact of the run as drawn: when it appears (s) and what it was.

    point, normal: world frame (3,), metres, as sensed (Contact.point / .normal).
    """

    grasp: int
    index: int
    time: float
    point: FloatArray
    normal: FloatArray
    body: str
    other: str
    phase: str
    observation: bool

    def to_json(self, path: str) -> dict[str, Any]:
        return {"index": self.index, "path": path, "time": self.time,
                "point": [float(x) for x in self.point], "normal": [float(x) for x in self.normal],
                "body": self.body, "other": self.other, "phase": self.phase,
                "observation": self.observation}


@dataclass(frozen=True)
class LiftWindow:
    """The lift test of one grasp in the recording (outcome.lift); times in seconds of the
    recording.

    Attributes:
        start: the test starts (the squeeze): the loop's sensed configuration, or, when the
            loop's hand did not close, the hand as the test closed it (a short move to it
            from ``GraspWindow.sensed``).
        squeeze, lift, hold: the ends of the test's phases (``LiftResult.phases``), simulated
            time x LIFT_TIME_SCALE after ``start``.
        reset: after a rest of LIFT_REST at the end of the hold, the object is back where it
            stood (the lifted object hidden, the truth shown) and the robot moves back.
        back: the robot is back at the sensed configuration (one FRAME_DT after ``reset``).
        held, reason: ``GraspOutcome.lifted``, ``LiftResult.reason``.
        times: (K,) keyframe times of the object, from ``start`` to ``reset``.
        object: (K, 4, 4) the object's displacement at each, world frame:
            T_world_object(t) T_world_object(0)^-1, which moves the truth's world-frame mesh.
    """

    start: float
    squeeze: float
    lift: float
    hold: float
    reset: float
    back: float
    held: bool
    reason: str
    times: FloatArray
    object: FloatArray

    def to_json(self, path: str) -> dict[str, Any]:
        """The manifest's entry: the phase times, the result and the object's node path."""
        return {"start": self.start, "squeeze": self.squeeze, "lift": self.lift,
                "hold": self.hold, "reset": self.reset, "back": self.back, "held": self.held,
                "reason": self.reason, "path": path}


@dataclass(frozen=True)
class GraspWindow:
    """The time window of one grasp in the recording, seconds (see the module docstring);
    ``lift``: its lift test (outcome.lift), else None."""

    grasp: int
    start: float
    touch: float
    sensed: float
    update: float
    end: float
    closed: bool
    contacts: tuple[ContactMark, ...]
    lift: LiftWindow | None = None

    @property
    def still(self) -> float:
        """A time at which the robot rests at its contact configuration, the new belief shown."""
        return _tick(self.update + 0.5 * HOLD_AFTER)


@dataclass(frozen=True)
class Timeline:
    """Keyframes of the robot and the grasps' windows.

    times: (F,) seconds, non-decreasing; configurations: (F, nq) the robot's q at each.
    """

    times: FloatArray
    configurations: FloatArray
    grasps: tuple[GraspWindow, ...]

    @property
    def duration(self) -> float:
        return float(self.times[-1]) if len(self.times) else 0.0

    def belief_window(self, k: int) -> tuple[float, float]:
        """[from, until) of the belief after grasp index k (0-based): until the next update."""
        until = self.grasps[k + 1].update if k + 1 < len(self.grasps) else math.inf
        return self.grasps[k].update, until


def _resample(path: FloatArray, max_frames: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Keyframes along a piecewise-linear joint path (M, nq), about JOINT_STEP apart.

    The path's own rows (its corners: knots, closing stops) are kept as keyframes when they fit
    in ``max_frames`` (extra keyframes split the longest segments); otherwise ``max_frames``
    rows spread evenly along the path are kept. Interpolating keyframes then never cuts a
    corner the robot actually turned.

    Returns (frames (n, nq), path-length progress of each frame in [0, 1], of each row).
    """
    P = np.asarray(path, dtype=float)
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(s[-1])
    if total <= 1e-12:
        return P[-1:].copy(), np.ones(1), np.ones(len(P))
    rows = np.concatenate([[0], np.flatnonzero(seg > 1e-12) + 1])  # drop repeated rows
    n = int(np.clip(math.ceil(total / JOINT_STEP) + 1, 2, max(2, max_frames)))
    if len(rows) >= n:
        # Too many corners: the rows nearest to n evenly spaced path positions.
        near = np.searchsorted(s[rows], np.linspace(0.0, total, n)).clip(0, len(rows) - 1)
        pick = np.unique(near)
        pick = np.unique(np.concatenate([[0], pick, [len(rows) - 1]]))
        idx = rows[pick]
        return P[idx].copy(), s[idx] / total, s / total
    # Every corner, plus extra points splitting the segments in proportion to their length.
    lengths = np.diff(s[rows])
    share = lengths / total * (n - len(rows))
    extra = np.floor(share).astype(int)
    for i in np.argsort(extra - share)[: n - len(rows) - int(extra.sum())]:
        extra[i] += 1
    points = [s[rows[0]]]
    for i in range(len(rows) - 1):
        a, b = s[rows[i]], s[rows[i + 1]]
        points.extend(a + (b - a) * (j + 1) / (extra[i] + 1) for j in range(extra[i]))
        points.append(b)
    u = np.array(points)
    frames = np.column_stack([np.interp(u, s[rows], P[rows, j]) for j in range(P.shape[1])])
    return frames, u / total, s / total


def _closing_fractions(robot: Robot, closing: FloatArray) -> FloatArray | None:
    """Closing fraction (robot.sim.World.close's ``time``) of each closing row, or None.

    close() moves every active finger's flexion joints from q0 toward their upper limits at one
    pace, so the largest per-finger progress is the closing fraction.
    """
    q0 = closing[0]
    per_finger = []
    for finger in robot.finger_dofs:
        dofs = list(finger)
        span = robot.close_target[dofs] - q0[dofs]
        j = int(np.argmax(np.abs(span)))
        if abs(span[j]) < 1e-9:
            continue
        per_finger.append((closing[:, dofs[j]] - q0[dofs[j]]) / span[j])
    if not per_finger:
        return None
    return np.maximum.accumulate(np.max(per_finger, axis=0))


def _tick(t: float) -> float:
    """t on a 1/1024 s grid: exact in float32 (the recording's precision), so that a key at
    the manifest's time is the key the viewer holds, not one a rounding later."""
    return round(float(t) * 1024.0) / 1024.0


def build_timeline(episode: Episode, robot: Robot,
                   max_frames_per_phase: int = MAX_FRAMES_PER_PHASE) -> Timeline:
    """The recording's timeline from ``episode.traces`` (run with ``keep_traces=True``).

    A trace with an outcome (outcome.lift) gets a lift phase after its closing
    (:class:`LiftWindow`); without one the timeline is as it was before outcomes existed.

    Raises:
        InputError: the episode has no traces, or traces of the wrong shape.
    """
    traces = list(episode.traces)
    if not traces:
        raise InputError("episode has no traces to record: run it with keep_traces=True")
    if len(traces) != len(episode.records):
        raise InputError(f"episode: {len(traces)} traces but {len(episode.records)} records")
    keys = _Keys(robot, max_frames_per_phase)
    windows = []
    t = 0.0
    for k, (trace, record) in enumerate(zip(traces, episode.records)):
        window = _grasp_window(keys, trace, int(record.grasp), t)
        windows.append(window)
        t = _tick(window.end + GAP)
        if k + 1 < len(traces):
            keys.key(t, keys.qs[-1])
    return Timeline(np.array(keys.times), np.array(keys.qs), tuple(windows))


class _Keys:
    """The robot's keyframes so far: times (s, on the 1/1024 s grid) and configurations."""

    def __init__(self, robot: Robot, max_frames: int):
        self.robot = robot
        self.max_frames = max_frames
        self.times: list[float] = []
        self.qs: list[FloatArray] = []

    def key(self, tk: float, q: FloatArray) -> None:
        self.times.append(_tick(tk))
        self.qs.append(np.asarray(q, dtype=float))

    def play(self, path: FloatArray, t0: float) -> FloatArray:
        """Keyframes of one phase from time t0 at constant joint speed; returns each row's time."""
        frames, progress, row_progress = _resample(path, self.max_frames)
        # A phase starts where the last one ended; if not, the jump takes one step.
        first = 1 if self.qs and np.allclose(frames[0], self.qs[-1], atol=1e-9) else 0
        t0 = t0 + (0.0 if first or not self.qs else FRAME_DT)
        duration = (len(frames) - 1) * FRAME_DT
        for i in range(first, len(frames)):
            self.key(t0 + progress[i] * duration, frames[i])
        return t0 + row_progress * duration


def _phases(trace: Any, nq: int, g: int) -> dict[str, FloatArray]:
    """The trace's approach, closing and back as (M, nq) arrays, checked."""
    phases = {}
    for name in ("approach", "closing", "back"):
        arr = np.asarray(getattr(trace, name), dtype=float).reshape(-1, nq) \
            if np.size(getattr(trace, name)) else np.zeros((0, nq))
        if not np.all(np.isfinite(arr)):
            raise InputError(f"episode trace of grasp {g}: non-finite {name} configurations")
        phases[name] = arr
    if len(phases["approach"]) == 0:
        raise InputError(f"episode trace of grasp {g}: empty approach")
    return phases


def _grasp_window(keys: _Keys, trace: Any, g: int, start: float) -> GraspWindow:
    """Keyframes of one grasp from ``start`` (s) on; its window."""
    robot = keys.robot
    phases = _phases(trace, robot.nq, g)
    keys.play(phases["approach"], start)
    touch = keys.times[-1]
    keys.key(touch + HOLD_TOUCH, keys.qs[-1])
    contact_time = [touch if c.phase != "close" else math.nan for c in trace.contacts]
    closing = phases["closing"]
    if len(closing):
        row_time = keys.play(closing, keys.times[-1])
        fractions = _closing_fractions(robot, closing)
        for j, c in enumerate(trace.contacts):
            if c.phase == "close" and fractions is not None and fractions[-1] > fractions[0]:
                contact_time[j] = float(np.interp(c.time, fractions, row_time))
    sensed = keys.times[-1]
    contact_time = [sensed if math.isnan(x) else _tick(min(x, sensed)) for x in contact_time]
    outcome = getattr(trace, "outcome", None)
    lift = _lift_window(keys, outcome, g) if outcome is not None else None
    update = _tick((sensed if lift is None else lift.back) + HOLD_UPDATE)
    keys.key(update, keys.qs[-1])
    keys.key(update + HOLD_AFTER, keys.qs[-1])
    if len(phases["back"]):
        keys.play(phases["back"], keys.times[-1])
    end = keys.times[-1]
    marks = tuple(
        ContactMark(g, j, float(contact_time[j]), np.asarray(c.point, float).copy(),
                    np.asarray(c.normal, float).copy(), str(c.body), str(c.other),
                    str(c.phase), bool(c.observation))
        for j, c in enumerate(trace.contacts))
    return GraspWindow(g, start, touch, sensed, update, end, len(closing) > 0, marks, lift)


def _lift_window(keys: _Keys, outcome: GraspOutcome, g: int) -> LiftWindow:
    """Keyframes of grasp g's lift test from the last keyframe on (see :class:`LiftWindow`)."""
    lift = outcome.lift
    nq = keys.robot.nq
    times = np.asarray(lift.times, dtype=float).reshape(-1)
    q = np.asarray(lift.q, dtype=float)
    pose = np.asarray(lift.object_pose, dtype=float)
    if not (len(times) and q.shape == (len(times), nq) and pose.shape == (len(times), 7)) \
            or not (np.all(np.isfinite(q)) and np.all(np.isfinite(pose))
                    and np.all(np.isfinite(times)) and np.all(np.diff(times) > 0)):
        raise InputError(f"episode trace of grasp {g}: the lift's recording must be finite "
                         f"times (M,) increasing, q (M, {nq}) and object_pose (M, 7); got "
                         f"{times.shape}, {q.shape}, {pose.shape}")
    before = keys.qs[-1].copy()
    # The loop's hand did not close (it touched in play()): the test closed it on a copy.
    keys.play(np.array([before, q[0]]), keys.times[-1])
    start = keys.times[-1]
    T = lift.object_transforms()
    D = T @ np.linalg.inv(T[0])
    rows = _lift_rows(q, D, times, lift.phases, keys.max_frames)

    def at(ts: float) -> float:  # recording time of simulated time ts
        return _tick(start + LIFT_TIME_SCALE * (ts - times[0]))

    for r in rows[1:]:  # row 0 is the keyframe at start
        keys.key(at(times[r]), q[r])
    hold = keys.times[-1]
    reset = _tick(hold + LIFT_REST)
    keys.key(reset, q[-1])
    back = _tick(reset + FRAME_DT)
    keys.key(back, before)
    squeeze_end, lift_end = (min(at(x), hold) for x in lift.phases[:2])
    return LiftWindow(start, squeeze_end, lift_end, hold, reset, back, bool(outcome.lifted),
                      str(lift.reason),
                      np.array([at(times[r]) for r in rows] + [reset]),
                      np.concatenate([D[rows], D[-1:]]))


def _lift_rows(q: FloatArray, D: FloatArray, times: FloatArray, phases: Sequence[float],
               max_frames: int) -> IntArray:
    """Rows of the lift's recording kept as keyframes: about JOINT_STEP of motion apart (the
    robot's joint path, rad, plus the object's travel, OBJECT_STEP m counting as one
    JOINT_STEP, and its rotation, rad), at most ``max_frames`` of them, and always the first,
    the last and those at the ends of the squeeze and the lift."""
    dq = np.linalg.norm(np.diff(q, axis=0), axis=1)
    dp = np.linalg.norm(np.diff(D[:, :3, 3], axis=0), axis=1) * (JOINT_STEP / OBJECT_STEP)
    R = D[:, :3, :3]
    cos = (np.einsum("kij,kij->k", R[:-1], R[1:]) - 1.0) / 2.0
    da = np.arccos(np.clip(cos, -1.0, 1.0))
    s = np.concatenate([[0.0], np.cumsum(dq + dp + da)])
    last = len(q) - 1
    corners = np.unique(np.r_[0, np.searchsorted(times, np.asarray(phases[:2], float)), last]
                        .clip(0, last))
    total = float(s[-1])
    if total <= 1e-12:
        return corners
    n = int(np.clip(math.ceil(total / JOINT_STEP) + 1, 2, max(2, max_frames - len(corners))))
    near = np.searchsorted(s, np.linspace(0.0, total, n)).clip(0, last)
    return np.unique(np.concatenate([near, corners]))
