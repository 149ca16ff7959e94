"""The timeline of a recording: keyframes of the robot and each grasp's time window
(see the package docstring for the phases of a grasp).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from uagrasp.errors import InputError
from uagrasp.types import FloatArray

if TYPE_CHECKING:
    from uagrasp.experiments.loop import Episode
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
class GraspWindow:
    """The time window of one grasp in the recording, seconds (see the module docstring)."""

    grasp: int
    start: float
    touch: float
    sensed: float
    update: float
    end: float
    closed: bool
    contacts: tuple[ContactMark, ...]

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

    Raises:
        InputError: the episode has no traces, or traces of the wrong shape.
    """
    traces = list(episode.traces)
    if not traces:
        raise InputError("episode has no traces to record: run it with keep_traces=True")
    if len(traces) != len(episode.records):
        raise InputError(f"episode: {len(traces)} traces but {len(episode.records)} records")
    times: list[float] = []
    qs: list[FloatArray] = []
    windows = []
    t = 0.0

    def key(tk: float, q: FloatArray) -> None:
        times.append(_tick(tk))
        qs.append(np.asarray(q, dtype=float))

    def play(path: FloatArray, t0: float) -> FloatArray:
        """Keyframes of one phase from time t0 at constant joint speed; returns each row's time."""
        frames, progress, row_progress = _resample(path, max_frames_per_phase)
        # A phase starts where the last one ended; if not, the jump takes one step.
        first = 1 if qs and np.allclose(frames[0], qs[-1], atol=1e-9) else 0
        t0 = t0 + (0.0 if first or not qs else FRAME_DT)
        duration = (len(frames) - 1) * FRAME_DT
        for i in range(first, len(frames)):
            key(t0 + progress[i] * duration, frames[i])
        return t0 + row_progress * duration

    for k, (trace, record) in enumerate(zip(traces, episode.records)):
        g = int(record.grasp)
        phases = {}
        for name in ("approach", "closing", "back"):
            arr = np.asarray(getattr(trace, name), dtype=float).reshape(-1, robot.nq) \
                if np.size(getattr(trace, name)) else np.zeros((0, robot.nq))
            if not np.all(np.isfinite(arr)):
                raise InputError(f"episode trace of grasp {g}: non-finite {name} configurations")
            phases[name] = arr
        if len(phases["approach"]) == 0:
            raise InputError(f"episode trace of grasp {g}: empty approach")
        start = t
        play(phases["approach"], start)
        touch = times[-1]
        key(touch + HOLD_TOUCH, qs[-1])
        contact_time = [touch if c.phase != "close" else math.nan for c in trace.contacts]
        closing = phases["closing"]
        if len(closing):
            row_time = play(closing, times[-1])
            fractions = _closing_fractions(robot, closing)
            for j, c in enumerate(trace.contacts):
                if c.phase == "close" and fractions is not None and fractions[-1] > fractions[0]:
                    contact_time[j] = float(np.interp(c.time, fractions, row_time))
        sensed = times[-1]
        contact_time = [sensed if math.isnan(x) else _tick(min(x, sensed)) for x in contact_time]
        update = _tick(sensed + HOLD_UPDATE)
        key(update, qs[-1])
        key(update + HOLD_AFTER, qs[-1])
        if len(phases["back"]):
            play(phases["back"], times[-1])
        end = times[-1]
        marks = tuple(
            ContactMark(g, j, float(contact_time[j]), np.asarray(c.point, float).copy(),
                        np.asarray(c.normal, float).copy(), str(c.body), str(c.other),
                        str(c.phase), bool(c.observation))
            for j, c in enumerate(trace.contacts))
        windows.append(GraspWindow(g, start, touch, sensed, update, end, len(closing) > 0, marks))
        t = _tick(end + GAP)
        if k + 1 < len(traces):
            key(t, qs[-1])
    return Timeline(np.array(times), np.array(qs), tuple(windows))
