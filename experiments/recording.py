"""Recordings and pictures of a run: one self-contained HTML file, a live viewer, a Fig. 3 PNG.

- :func:`record_episode` writes one HTML file (meshcat's viewer with its JavaScript embedded;
  it opens offline from disk) with the robot's motion in every grasp as a meshcat animation
  (approach, contact, closing, return), the true object (transparent grey), the belief's
  zero-level mesh after each update (blue), the contact points so far (red; table and
  self-contacts orange), the table, and the grasp index in an overlay. A JSON manifest of the
  timeline is embedded (``<script type="application/json" id="uagrasp-timeline">``): per grasp
  its time window and contacts, in the order of ``Episode.traces``. ``file.html#grasp=N`` opens
  paused at grasp N's belief update, ``#t=SECONDS`` at any time.
- :class:`LiveViewer` serves the same scene from a meshcat server bound to 127.0.0.1.
- :func:`fig3_picture` draws the paper's Fig. 3 (truth grey, belief blue, contacts red after
  selected grasps, side by side) as a PNG with matplotlib's Agg canvas (no browser, no display).

Errors: every writer checks its output path first (:func:`check_output_path`: an
``InputError`` naming the path, before any expensive work) and writes atomically (a temporary
file renamed into place), so a failure never leaves a partial file. Recording never modifies
the episode. After a run, use :func:`write_recording_safely`: it logs a failure instead of
raising, so a broken recording can never cost the run's records (write those first).

Timeline of one grasp (seconds from the start of the recording): ``start`` (home) -> approach
-> ``touch`` (end of play: the contact configuration, or no contact) -> closing, when the
fingers closed -> ``sensed`` -> ``update`` (the belief after this grasp's contacts appears and
stays until the next update) -> return home -> ``end``. A contact appears at the moment it is
made (play contacts at ``touch``, closing contacts at their closing fraction) and stays.
"""

from __future__ import annotations

import atexit
import base64
import contextlib
import html as html_lib
import io
import json
import logging
import math
import os
import re
import select
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import trimesh

from uagrasp.errors import InputError
from uagrasp.types import FloatArray

if TYPE_CHECKING:
    from uagrasp.experiments.loop import Episode
    from uagrasp.gpisp import GPISP
    from uagrasp.robot.model import Robot

log = logging.getLogger(__name__)

TIMELINE_ID = "uagrasp-timeline"
"""id of the embedded JSON manifest's ``<script>`` element."""
TIMELINE_FORMAT = "uagrasp-timeline/1"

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
"""Seconds at home between grasps."""

MAX_BELIEF_FACES = 1500
"""Belief meshes are decimated to at most this many triangles."""
BELIEF_RESOLUTION = 24
"""Grid nodes per axis when a belief mesh is rebuilt from the episode's belief."""
BELIEF_PADDING = 0.05
"""Margin (m) of the belief's grid box around the true object (as the loop's metrics)."""
CONTACT_RADIUS = 0.007
"""Radius (m) of a contact marker."""

# Colours (0xRRGGBB). Fig. 3: truth transparent grey, belief blue, contacts red.
ROBOT_COLOR = 0xE3A33B
TRUTH_COLOR = 0x8C8C8C
TRUTH_OPACITY = 0.35
BELIEF_COLOR = 0x2457E6
BELIEF_OPACITY = 0.75
OBSERVATION_COLOR = 0xE01010
OTHER_CONTACT_COLOR = 0xFF9A00
TABLE_COLOR = 0xD8D8D0

ROOT = "uagrasp"


# --------------------------------------------------------------------------- output paths
def check_output_path(path: str | os.PathLike[str], what: str = "output") -> Path:
    """The output file ``path`` as a Path, after checking it can be written.

    Creates missing parent folders. Cheap: call it before a run whose result goes there.

    Raises:
        InputError: naming the path, when it is a folder, or its folder cannot be created or
            written (tested by creating and removing a temporary file there).
    """
    p = Path(path)
    if str(path) == "" or p.name in ("", ".", ".."):
        raise InputError(f"{what} path {str(path)!r}: not a file name")
    if p.is_dir():
        raise InputError(f"{what} path {p}: is a folder, not a file")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=p.parent, prefix=f".{p.name}.", suffix=".check"):
            pass
    except OSError as exc:
        raise InputError(f"{what} path {p}: cannot write there ({exc.strerror or exc})") from None
    if p.exists() and not os.access(p, os.W_OK):
        raise InputError(f"{what} path {p}: the file exists and is not writable")
    return p


def _write_atomically(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


# --------------------------------------------------------------------------- timeline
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
    u = [s[rows[0]]]
    for i in range(len(rows) - 1):
        a, b = s[rows[i]], s[rows[i + 1]]
        u.extend(a + (b - a) * (j + 1) / (extra[i] + 1) for j in range(extra[i]))
        u.append(b)
    u = np.array(u)
    frames = np.column_stack([np.interp(u, s[rows], P[rows, j]) for j in range(P.shape[1])])
    return frames, u / total, s / total


def _closing_fractions(robot: Robot, closing: FloatArray) -> FloatArray | None:
    """Closing fraction (robot.sim.World.close's ``time``) of each closing row, or None.

    close() moves every active finger's flexion joints from q0 toward their upper limits at one
    pace, so the largest per-finger progress is the closing fraction.
    """
    q0 = closing[0]
    per_finger = []
    for dofs in robot.finger_dofs:
        dofs = list(dofs)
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


# --------------------------------------------------------------------------- belief meshes
def _belief_box(episode: Episode, padding: float) -> tuple[FloatArray, FloatArray]:
    bounds = episode.scene.true_object.bounds()
    lower = bounds[0] - padding
    upper = bounds[1] + padding
    # As the loop's metrics: the table is known and solid, the belief is clipped at its top.
    lower[2] = max(lower[2], float(episode.scene.table.bounds()[1, 2]))
    return lower, upper


def _per_grasp_beliefs(episode: Episode) -> Iterator[GPISP]:
    """The belief after each grasp, rebuilt from the final belief's observations in order.

    The loop adds the initial observation, then each grasp's object contacts: the final
    belief's observations are exactly these, in that order (checked against the traces).
    """
    from uagrasp.gpisp import GPISP

    final = episode.belief
    if final is None:
        raise InputError("episode has no belief and its traces no belief meshes: nothing to draw")
    obs = final.observations
    counts = [int(r.n_observations) for r in episode.records]
    if len(obs.points) != 1 + sum(counts):
        raise InputError(f"episode: its belief holds {len(obs.points)} observations, but the "
                         f"initial one plus the records' {sum(counts)} make {1 + sum(counts)}")
    gp = GPISP(length_scale=final.length_scale, signal_std=final.signal_std,
               prior_mean=final.prior_mean, value_noise_std=final.value_noise_std,
               gradient_noise_std=final.gradient_noise_std)
    gp.add(obs.points[:1], obs.normals[:1], obs.value_noise_std[:1], obs.gradient_noise_std[:1])
    start = 1
    for trace, n in zip(episode.traces, counts):
        sl = slice(start, start + n)
        sensed = np.array([c.point for c in trace.contacts if c.observation]).reshape(-1, 3)
        if len(sensed) != n or not np.allclose(sensed, obs.points[sl], atol=1e-9):
            raise InputError("episode: the traces' object contacts are not the belief's "
                             "observations in order")
        if n:
            gp.add(obs.points[sl], obs.normals[sl], obs.value_noise_std[sl],
                   obs.gradient_noise_std[sl])
        start += n
        yield gp


def decimate(mesh: trimesh.Trimesh, max_faces: int = MAX_BELIEF_FACES) -> trimesh.Trimesh:
    """A copy of ``mesh`` with at most ``max_faces`` triangles, for drawing.

    Quadric decimation when trimesh's optional backend (fast-simplification) is installed,
    else vertex clustering on a grid coarsened until the face count fits.
    """
    if len(mesh.faces) <= max_faces:
        return mesh.copy()
    try:
        out = mesh.simplify_quadric_decimation(face_count=int(max_faces))
        if 0 < len(out.faces) <= max_faces:
            return out
    except Exception as exc:  # noqa: BLE001 - the optional backend is missing or failed
        log.debug("quadric decimation unavailable (%s): vertex clustering instead", exc)
    v = np.asarray(mesh.vertices, dtype=float)
    f = np.asarray(mesh.faces, dtype=np.int64)
    lo = v.min(axis=0)
    cell = float(np.max(np.ptp(v, axis=0))) / max(8.0, math.sqrt(max_faces / 2.0))
    for _ in range(40):
        keys = np.floor((v - lo) / cell).astype(np.int64)
        _, inverse = np.unique(keys, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        nf = inverse[f]
        good = (nf[:, 0] != nf[:, 1]) & (nf[:, 1] != nf[:, 2]) & (nf[:, 0] != nf[:, 2])
        nf = nf[good]
        # Duplicate triangles (the same three clusters) collapse to one.
        _, first = np.unique(np.sort(nf, axis=1), axis=0, return_index=True)
        nf = nf[np.sort(first)]
        if len(nf) <= max_faces:
            break
        cell *= 1.25
    counts = np.bincount(inverse).astype(float)
    sums = np.column_stack([np.bincount(inverse, weights=v[:, i]) for i in range(3)])
    verts = sums / counts[:, None]
    used, remap = np.unique(nf, return_inverse=True)
    return trimesh.Trimesh(vertices=verts[used], faces=remap.reshape(-1, 3), process=False)


def belief_meshes(episode: Episode, resolution: int | None = None,
                  padding: float = BELIEF_PADDING,
                  max_faces: int | None = MAX_BELIEF_FACES) -> list[trimesh.Trimesh]:
    """The belief's zero-level mesh after each grasp (world frame), one per trace.

    ``resolution`` None: the loop's own mesh where the trace kept one (``trace.belief_mesh``,
    the mesh its metrics were computed from), else rebuilt at BELIEF_RESOLUTION. An int: every
    mesh rebuilt at that many grid nodes per axis. Rebuilding replays ``episode.belief``'s
    observations grasp by grasp (the episode is not modified) and meshes each belief with
    :func:`gpisp.meshing.zero_level_mesh` over the true object's box plus ``padding`` (m),
    clipped at the table top. Empty meshes stand for "no surface yet". Decimated to
    ``max_faces`` triangles (None: as is).
    """
    out: list[trimesh.Trimesh | None] = [None] * len(episode.traces)
    if resolution is None:
        out = [t.belief_mesh if isinstance(getattr(t, "belief_mesh", None), trimesh.Trimesh)
               else None for t in episode.traces]
    if any(m is None for m in out):
        from uagrasp.gpisp.meshing import zero_level_mesh

        lower, upper = _belief_box(episode, padding)
        res = BELIEF_RESOLUTION if resolution is None else resolution
        for k, gp in enumerate(_per_grasp_beliefs(episode)):
            if out[k] is None:
                out[k] = zero_level_mesh(gp, lower, upper, res)
    meshes = [m if m is not None else trimesh.Trimesh() for m in out]
    if max_faces is not None:
        meshes = [decimate(m, max_faces) if len(m.faces) else m for m in meshes]
    return meshes


# --------------------------------------------------------------------------- meshcat scene
class _InProcessWindow:
    """meshcat's ViewerWindow without a server: keeps the scene as the server would.

    ``send`` / ``get_scene`` mirror meshcat.visualizer.ViewerWindow; the scene tree and the
    static HTML come from meshcat's own server code (ZMQWebSocketBridge.handle_zmq), run
    in-process with no socket: recording needs no port, no subprocess and no network.
    Floats are packed in single precision (the viewer draws in float32 anyway), which halves
    the animation's size.
    """

    class _Replies:
        def __init__(self) -> None:
            self.last = b""

        def send(self, data: bytes) -> None:
            self.last = data

    def __init__(self) -> None:
        _meshcat()
        from meshcat.servers.tree import SceneTree
        from meshcat.servers.zmqserver import ZMQWebSocketBridge

        self._replies = self._Replies()
        bridge = ZMQWebSocketBridge.__new__(ZMQWebSocketBridge)
        bridge.tree = SceneTree()
        bridge.websocket_pool = set()
        bridge.zmq_socket = self._replies
        bridge.web_url = ""
        self._bridge = bridge

    def send(self, command: Any) -> None:
        import umsgpack

        data = command.lower()
        self._bridge.handle_zmq([data["type"].encode("utf-8"), data["path"].encode("utf-8"),
                                 umsgpack.packb(data, force_float_precision="single")])
        if self._replies.last != b"ok":
            raise RuntimeError(f"meshcat scene rejected a {data['type']} command: "
                               f"{self._replies.last[:200]!r}")

    def get_scene(self) -> str:
        self._bridge.handle_zmq([b"get_scene"])
        return self._replies.last.decode("utf-8")


def _meshcat() -> Any:
    """meshcat, imported without its DeprecationWarning (0.3.2 imports zmq.eventloop.ioloop)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        import meshcat
        import meshcat.servers.zmqserver
    return meshcat


def _rgb(color: int) -> tuple[float, float, float]:
    return ((color >> 16 & 255) / 255, (color >> 8 & 255) / 255, (color & 255) / 255)


def _mesh_geometry(mesh: trimesh.Trimesh) -> Any:
    import meshcat.geometry as mg

    return mg.TriangularMeshGeometry(np.asarray(mesh.vertices), np.asarray(mesh.faces))


def _body_geometry(body: Any) -> Any | None:
    """meshcat geometry of a robot body in its own frame (body.placement puts it on its joint)."""
    return _shape_geometry(body.geometry)


MAX_VISUAL_FACES = 1500
"""Triangles per visual mesh of the robot in recordings: a Panda link's 20 000 become 1 500
(``decimate``), so a recording stays a few MB."""

_VISUAL_CACHE: dict[tuple[str, tuple[float, ...]], Any] = {}


def _bvh_mesh(g: Any, key: tuple[str, tuple[float, ...]]) -> Any:
    """A coal BVH (a visual mesh as Pinocchio loaded it) as decimated meshcat geometry."""
    if key[0] and key in _VISUAL_CACHE:
        return _VISUAL_CACHE[key]
    V = np.asarray(g.vertices(), dtype=float)
    F = np.array([[g.tri_indices(i)[k] for k in range(3)] for i in range(int(g.num_tris))],
                 dtype=np.int64).reshape(-1, 3)
    geometry = _mesh_geometry(decimate(trimesh.Trimesh(V, F, process=False), MAX_VISUAL_FACES))
    if key[0]:
        _VISUAL_CACHE[key] = geometry
    return geometry


def _shape_geometry(g: Any, key: tuple[str, tuple[float, ...]] = ("", ())) -> Any | None:
    """meshcat geometry of a coal shape in its own frame (None for a type not drawn)."""
    import coal
    import meshcat.geometry as mg

    if isinstance(g, coal.BVHModelBase):
        return _bvh_mesh(g, key)
    if isinstance(g, coal.ConvexBase):
        hull = trimesh.Trimesh(np.array(g.points()), process=False).convex_hull
        return _mesh_geometry(hull)
    if isinstance(g, coal.Capsule):
        return _mesh_geometry(trimesh.creation.capsule(height=2.0 * float(g.halfLength),
                                                       radius=float(g.radius), count=[12, 8]))
    if isinstance(g, coal.Box):
        return mg.Box([2.0 * float(x) for x in g.halfSide])
    if isinstance(g, coal.Sphere):
        return mg.Sphere(float(g.radius))
    if isinstance(g, coal.Cylinder):
        return _mesh_geometry(trimesh.creation.cylinder(radius=float(g.radius),
                                                        height=2.0 * float(g.halfLength),
                                                        sections=16))
    return None


def _grasp_name(g: int, n: int) -> str:
    return f"grasp_{g:0{max(2, len(str(n)))}d}"


def _track(name: str, jstype: str, times: Sequence[float], values: Sequence[Any]) -> Any:
    from meshcat.animation import AnimationTrack

    return AnimationTrack(name, jstype, [float(t) for t in times], list(values))


def _thin(times: FloatArray, values: FloatArray, tol: float = 1e-7) -> np.ndarray:
    """Indices of keyframes to keep: interior keys of a constant run are dropped (the linear
    interpolation between the run's ends is the same)."""
    n = len(times)
    if n <= 2:
        return np.arange(n)
    same_prev = np.r_[False, np.all(np.abs(np.diff(values, axis=0)) <= tol, axis=1)]
    same_next = np.r_[same_prev[1:], False]
    return np.flatnonzero(~(same_prev & same_next))


def _quaternions_xyzw(R: FloatArray) -> FloatArray:
    """Unit quaternions (F, 4) as three.js wants them (x, y, z, w) of rotations (F, 3, 3)."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(R).as_quat()  # (x, y, z, w)
    # Keep consecutive quaternions in one hemisphere, so that thinning sees constant runs.
    for i in range(1, len(q)):
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    return q


def _visibility(times: Sequence[float], values: Sequence[bool], duration: float) -> Any:
    t = list(times) + [duration]
    v = list(values) + [values[-1]]
    return _track("visible", "boolean", t, v)


def draw_episode(vis: Any, episode: Episode, robot: Robot, timeline: Timeline | None = None,
                 beliefs: Sequence[trimesh.Trimesh] | None = None) -> Timeline:
    """Draw a run into a meshcat Visualizer: static geometry once, then one animation.

    Scene paths (under the visualizer's root, e.g. ``/meshcat``): ``uagrasp/robot/<joint>/
    <body>``, ``uagrasp/truth``, ``uagrasp/table``, ``uagrasp/initial_observation``,
    ``uagrasp/grasp_NN/belief``, ``uagrasp/grasp_NN/contact_MM``.
    """
    import meshcat.geometry as mg
    import pinocchio as pin
    from meshcat.animation import Animation, AnimationClip

    timeline = timeline if timeline is not None else build_timeline(episode, robot)
    beliefs = list(beliefs) if beliefs is not None else belief_meshes(episode)
    if len(beliefs) != len(timeline.grasps):
        raise InputError(f"{len(beliefs)} belief meshes for {len(timeline.grasps)} grasps")
    duration = timeline.duration
    root = draw_scene(vis, episode.scene, robot, timeline.configurations[0])
    marker = mg.Sphere(CONTACT_RADIUS)
    animation = Animation(default_framerate=1)  # keyframe "frames" are seconds

    def clip(path: Any, *tracks: Any) -> None:
        animation.clips[path.path] = AnimationClip(tracks={t.name: t for t in tracks}, fps=1)

    # The robot's joints move (its bodies' geometry was set once, on their joint's node).
    model = robot.model
    data = model.createData()
    joints = _drawn_joints(robot)
    F = len(timeline.times)
    poses = {j: np.zeros((F, 4, 4)) for j in joints}
    for i, q in enumerate(timeline.configurations):
        pin.forwardKinematics(model, data, q)
        for j in joints:
            poses[j][i] = data.oMi[j].homogeneous
    for j in joints:
        node = root["robot"][model.names[j]]
        T = poses[j]
        if j == 0:
            continue  # the world: fixed
        quat = _quaternions_xyzw(T[:, :3, :3])
        keep = _thin(timeline.times, np.hstack([T[:, :3, 3], quat]))
        times = timeline.times[keep]
        clip(node, _track("position", "vector3", times, T[keep, :3, 3].tolist()),
             _track("quaternion", "quaternion", times, quat[keep].tolist()))

    # Beliefs: one per grasp, shown from its update to the next; a belief equal to the one
    # before it (a grasp without object contact) is drawn once, its window extended.
    n = len(timeline.grasps)
    # Slightly transparent, so that contacts inside it and the truth behind it show.
    material = mg.MeshLambertMaterial(color=BELIEF_COLOR, opacity=BELIEF_OPACITY,
                                      transparent=True, depthWrite=False)
    owner = _belief_owners(beliefs)
    for k, window in enumerate(timeline.grasps):
        if owner[k] != k:
            continue
        last = max(i for i in range(len(owner)) if owner[i] == k)
        bnode = root[_grasp_name(window.grasp, n)]["belief"]
        if len(beliefs[k].faces):
            bnode.set_object(_mesh_geometry(beliefs[k]), material)
        shown, until = timeline.belief_window(k)[0], timeline.belief_window(last)[1]
        keys = [0.0, shown] + ([until] if until < duration else [])
        vals = [False, True] + ([False] if until < duration else [])
        clip(bnode, _visibility(keys, vals, duration))
    # Contacts: from the moment they are made.
    for window in timeline.grasps:
        gnode = root[_grasp_name(window.grasp, n)]
        for mark in window.contacts:
            cnode = gnode[f"contact_{mark.index:02d}"]
            color = OBSERVATION_COLOR if mark.observation else OTHER_CONTACT_COLOR
            cnode.set_object(marker, mg.MeshLambertMaterial(color=color))
            cnode.set_transform(_translation(mark.point))
            clip(cnode, _visibility([0.0, mark.time], [False, True], duration))
    vis.set_animation(animation, play=True, repetitions=1)
    return timeline


def draw_scene(vis: Any, scene: Any, robot: Robot, q: FloatArray | None = None) -> Any:
    """Replace the drawing by a scene's static part: camera, table, truth (transparent grey),
    the initial observation and the robot at ``q`` (default its home). Returns the root node.
    """
    import meshcat.geometry as mg
    import pinocchio as pin

    root = vis[ROOT]
    root.delete()
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)
    _set_camera(vis, scene)  # after the delete: it sets the root's transform
    root["table"].set_object(_mesh_geometry(scene.table.mesh()),
                             mg.MeshLambertMaterial(color=TABLE_COLOR))
    root["truth"].set_object(_mesh_geometry(scene.true_object.mesh()),
                             mg.MeshPhongMaterial(color=TRUTH_COLOR, opacity=TRUTH_OPACITY,
                                                  transparent=True, depthWrite=False))
    # A transparent body's own shadow would stripe it.
    root["truth/<object>"].set_property("castShadow", False)
    root["truth/<object>"].set_property("receiveShadow", False)
    root["initial_observation"].set_object(mg.Sphere(CONTACT_RADIUS),
                                           mg.MeshLambertMaterial(color=OBSERVATION_COLOR))
    root["initial_observation"].set_transform(_translation(scene.initial_point))
    # The robot: geometry once per body, fixed on its joint's node (only joints move). A robot
    # with visual meshes (example-robot-data's) is drawn with them instead of its collision
    # bodies.
    model = robot.model
    visual = getattr(robot, "visual", None)
    if visual is not None:
        for obj in visual.geometryObjects:
            geometry = _shape_geometry(obj.geometry, (str(obj.meshPath),
                                                      tuple(float(v) for v in obj.meshScale)))
            if geometry is None:
                continue
            node = root["robot"][model.names[obj.parentJoint]][obj.name]
            node.set_object(geometry, mg.MeshLambertMaterial(color=ROBOT_COLOR))
            node.set_transform(np.asarray(obj.placement.homogeneous, dtype=float))
    for body in robot.bodies if visual is None else ():
        geometry = _body_geometry(body)
        if geometry is None:
            log.warning("recording: robot body %s has a geometry type (%s) that is not drawn",
                        body.name, type(body.geometry).__name__)
            continue
        node = root["robot"][model.names[body.joint_id]][body.name]
        node.set_object(geometry, mg.MeshLambertMaterial(color=ROBOT_COLOR))
        node.set_transform(np.asarray(body.placement, dtype=float))
    data = model.createData()
    pin.forwardKinematics(model, data, robot.home if q is None else np.asarray(q, dtype=float))
    for j in _drawn_joints(robot):
        root["robot"][model.names[j]].set_transform(data.oMi[j].homogeneous)
    return root


def _drawn_joints(robot: Any) -> list[int]:
    """Joints that carry drawn geometry (collision bodies, or visual meshes if any)."""
    visual = getattr(robot, "visual", None)
    if visual is not None:
        return sorted({int(o.parentJoint) for o in visual.geometryObjects})
    return sorted({b.joint_id for b in robot.bodies})


def _belief_owners(beliefs: Sequence[trimesh.Trimesh]) -> list[int]:
    """For each grasp index, the index of the first of its run of identical belief meshes."""
    owner: list[int] = []
    for k, mesh in enumerate(beliefs):
        prev = beliefs[k - 1] if k else None
        same = prev is not None and np.array_equal(np.asarray(prev.faces), np.asarray(mesh.faces)) \
            and np.array_equal(np.asarray(prev.vertices), np.asarray(mesh.vertices))
        owner.append(owner[-1] if same else k)
    return owner


def _translation(p: FloatArray) -> FloatArray:
    T = np.eye(4)
    T[:3, 3] = np.asarray(p, dtype=float)
    return T


def _set_camera(vis: Any, scene: Any) -> None:
    """Look at the object from the side of the table, the hand's reach in view.

    meshcat 0.3.2's orbit controls always look at (and turn about) the viewer's world origin,
    so the scene root is shifted to put the point of interest there; the camera sits at an
    offset from it. Everything under the root keeps world coordinates.
    """
    bounds = scene.true_object.bounds()
    target = bounds.mean(axis=0) + np.array([0.0, 0.08, 0.08])
    offset = np.array([0.80, -0.38, 0.34])
    vis[ROOT].set_transform(_translation(-target))
    # The camera sits in meshcat's y-up "rotated" frame: world (x, y, z) -> (x, z, -y).
    camera = vis["/Cameras/default/rotated/<object>"]
    camera.set_property("position", [float(offset[0]), float(offset[2]), float(-offset[1])])
    camera.set_property("fov", 45)
    # A light background: the belief is the only blue thing in the picture.
    vis["/Background"].set_property("top_color", [1.0, 1.0, 1.0])
    vis["/Background"].set_property("bottom_color", [0.82, 0.82, 0.80])


# --------------------------------------------------------------------------- HTML
_OVERLAY = """
<div id="uagrasp-label" style="position: fixed; left: 12px; top: 10px; z-index: 10;
  font: 15px/1.35 sans-serif; color: #111; background: rgba(255,255,255,0.82);
  padding: 6px 10px; border-radius: 4px; pointer-events: none; white-space: pre"></div>
<script>
(function () {
  var timeline = JSON.parse(document.getElementById("%(id)s").textContent);
  var label = document.getElementById("uagrasp-label");
  function now() { var a = viewer.animator; return a ? a.time || 0 : 0; }
  function describe(t) {
    var gs = timeline.grasps, g = null;
    for (var i = 0; i < gs.length; i++) { if (t >= gs[i].start - 1e-6) { g = gs[i]; } }
    if (g === null) { return "before grasp 1"; }
    var phase = t < g.touch ? "approach" : t < g.sensed ? (g.closed ? "closing" : "contact")
      : t < g.update ? "contact" : t < g.back ? "belief updated" : t < g.end ? "return" : "home";
    return "grasp " + g.grasp + " of " + gs.length + ": " + phase;
  }
  function refresh() {
    label.textContent = timeline.title + "\\n" + describe(now());
    window.requestAnimationFrame(refresh);
  }
  // #grasp=N: pause at grasp N's belief update (robot at contact); #t=S: pause at S seconds.
  function seek() {
    var m = /[#&](grasp|t)=([0-9.]+)/.exec(window.location.hash);
    if (!m) { return; }
    var a = viewer.animator;
    if (!a || a.actions.length === 0) { window.setTimeout(seek, 50); return; }
    var t = parseFloat(m[2]);
    if (m[1] === "grasp") {
      var g = timeline.grasps[Math.min(timeline.grasps.length, Math.max(1, t)) - 1];
      t = g.still;
    }
    a.pause();
    a.seek(t);
    a.display_progress(t);
    document.body.setAttribute("data-uagrasp-seeked", String(t));
  }
  window.addEventListener("load", function () { refresh(); seek(); });
  window.addEventListener("hashchange", seek);
})();
</script>
"""


def timeline_manifest(episode: Episode, timeline: Timeline, beliefs: Sequence[trimesh.Trimesh],
                      title: str) -> dict[str, Any]:
    """The JSON manifest embedded in a recording (format ``uagrasp-timeline/1``)."""
    n = len(timeline.grasps)
    owner = _belief_owners(beliefs)
    grasps = []
    for k, (w, record) in enumerate(zip(timeline.grasps, episode.records)):
        name = _grasp_name(w.grasp, n)
        shown, until = timeline.belief_window(k)
        drawn = _grasp_name(timeline.grasps[owner[k]].grasp, n)
        grasps.append({
            "grasp": w.grasp, "start": w.start, "touch": w.touch, "sensed": w.sensed,
            "update": w.update, "still": w.still, "back": _tick(w.update + HOLD_AFTER),
            "end": w.end,
            "closed": w.closed,
            # path: where this grasp's belief is drawn (an earlier grasp's node when equal).
            "belief": {"path": f"/meshcat/{ROOT}/{drawn}/belief", "from": shown,
                       "until": None if math.isinf(until) else until,
                       "same_as": None if owner[k] == k else timeline.grasps[owner[k]].grasp,
                       "vertices": len(beliefs[k].vertices),
                       "faces": len(beliefs[k].faces)},
            "contacts": [m.to_json(f"/meshcat/{ROOT}/{name}/contact_{m.index:02d}")
                         for m in w.contacts],
            "record": {key: _plain(v) for key, v in record.row().items()},
        })
    scene = episode.scene
    return {
        "format": TIMELINE_FORMAT, "title": title, "controller": episode.controller,
        "object": scene.object_name, "sample": int(scene.sample), "duration": timeline.duration,
        "initial_observation": {"path": f"/meshcat/{ROOT}/initial_observation",
                                "point": [float(x) for x in scene.initial_point],
                                "normal": [float(x) for x in scene.initial_normal]},
        "grasps": grasps,
    }


def _plain(v: Any) -> Any:
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


def _finish_html(page: str, manifest: dict[str, Any], title: str) -> str:
    # "</" inside the JSON would end the <script> element early.
    data = json.dumps(manifest, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    block = (f'<script type="application/json" id="{TIMELINE_ID}">{data}</script>\n'
             + _OVERLAY % {"id": TIMELINE_ID})
    page = page.replace("<title>MeshCat</title>", f"<title>{html_lib.escape(title)}</title>", 1)
    head, sep, tail = page.rpartition("</body>")
    if not sep:
        raise RuntimeError("meshcat's static HTML has no </body>")
    return head + block + sep + tail


def _default_title(episode: Episode) -> str:
    s = episode.scene
    return (f"uagrasp: {episode.controller} on {s.object_name} (sample {s.sample}), "
            f"{len(episode.records)} grasps")


def recording_html(episode: Episode, robot: Robot, title: str | None = None,
                   belief_resolution: int | None = None,
                   max_belief_faces: int = MAX_BELIEF_FACES,
                   max_frames_per_phase: int = MAX_FRAMES_PER_PHASE) -> str:
    """The recording of a run as one self-contained HTML page (see :func:`record_episode`)."""
    meshcat = _meshcat()
    title = title or _default_title(episode)
    timeline = build_timeline(episode, robot, max_frames_per_phase)
    beliefs = belief_meshes(episode, belief_resolution, max_faces=max_belief_faces)
    vis = meshcat.Visualizer(window=_InProcessWindow())
    with _deterministic_ids():
        draw_episode(vis, episode, robot, timeline, beliefs)
    return _finish_html(vis.static_html(), timeline_manifest(episode, timeline, beliefs, title),
                        title)


@contextlib.contextmanager
def _deterministic_ids() -> Iterator[None]:
    """meshcat names geometries and materials by time-based uuid1(): while drawing a recording
    they are numbered instead, so the same run gives the same bytes (ids are only unique within
    one page, which is all the viewer needs)."""
    import uuid

    import meshcat.geometry as mg

    counter = iter(range(1, 1 << 62))

    class _Numbered:
        @staticmethod
        def uuid1() -> uuid.UUID:
            return uuid.UUID(int=next(counter))

    saved = mg.uuid
    mg.uuid = _Numbered  # type: ignore[assignment]
    try:
        yield
    finally:
        mg.uuid = saved


def record_episode(episode: Episode, robot: Robot, path: str | os.PathLike[str],
                   title: str | None = None, *, belief_resolution: int | None = None,
                   max_belief_faces: int = MAX_BELIEF_FACES,
                   max_frames_per_phase: int = MAX_FRAMES_PER_PHASE) -> Path:
    """Write the run as one self-contained HTML file; returns its path.

    The episode must have been run with ``keep_traces=True``. Nothing in the file is fetched
    from the network: meshcat's viewer JavaScript and all geometry are inline.
    Open ``path#grasp=N`` to start paused at grasp N. Size: ~0.9 MB of viewer plus ~0.1 MB
    per grasp. ``belief_resolution``: see :func:`belief_meshes` (None: the loop's meshes);
    beliefs are decimated to ``max_belief_faces``, each phase to ``max_frames_per_phase``.

    Raises:
        InputError: ``path`` cannot be written (raised before any work), or the episode has
            no traces.
    """
    out = check_output_path(path, "recording")
    page = recording_html(episode, robot, title, belief_resolution, max_belief_faces,
                          max_frames_per_phase)
    _write_atomically(out, page.encode("utf-8"))
    return out


def write_recording_safely(episode: Episode, robot: Robot, path: str | os.PathLike[str],
                           title: str | None = None, **options: Any) -> Path | None:
    """:func:`record_episode` for the end of a run: a failure is logged, never raised.

    Call it after the run's records are written. Any error (an unwritable path included) is
    logged as a warning on this module's logger naming the path, and None is returned; the
    episode is never modified and no partial file is left. To fail before the run instead,
    call :func:`check_output_path` first.
    """
    try:
        return record_episode(episode, robot, path, title, **options)
    except Exception as exc:  # noqa: BLE001 - by contract: a recording never costs the run
        log.warning("recording %s failed, the run's records are unaffected: %s: %s",
                    path, type(exc).__name__, exc)
        return None


@dataclass(frozen=True)
class RecordingContents:
    """What a recording holds: its manifest and meshcat's scene commands (decoded msgpack)."""

    timeline: dict[str, Any]
    commands: list[dict[str, Any]]

    def objects(self) -> dict[str, dict[str, Any]]:
        """set_object commands by path."""
        return {c["path"]: c for c in self.commands if c.get("type") == "set_object"}

    def transforms(self) -> dict[str, FloatArray]:
        """set_transform matrices (4, 4) by path."""
        return {c["path"]: np.array(c["matrix"], dtype=float).reshape(4, 4).T
                for c in self.commands if c.get("type") == "set_transform"}

    def animation(self) -> dict[str, Any]:
        """The set_animation command."""
        found = [c for c in self.commands if c.get("type") == "set_animation"]
        if len(found) != 1:
            raise InputError(f"recording: expected one animation, found {len(found)}")
        return found[0]


_COMMAND = re.compile(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]*)"\)')


def read_recording(source: str | os.PathLike[str]) -> RecordingContents:
    """Parse a recording written by :func:`record_episode` (a path, or the HTML text)."""
    text = str(source)
    if "<html" not in text[:2000].lower():
        p = Path(source)
        if not p.is_file():
            raise InputError(f"recording {p}: no such file")
        text = p.read_text(encoding="utf-8")
    m = re.search(rf'<script type="application/json" id="{TIMELINE_ID}">(.*?)</script>', text,
                  re.DOTALL)
    if m is None:
        raise InputError("recording: no uagrasp timeline manifest found")
    return RecordingContents(json.loads(m.group(1)), scene_commands(text))


def scene_commands(page: str) -> list[dict[str, Any]]:
    """meshcat's scene commands embedded in a static HTML page, decoded, in page order."""
    import umsgpack

    return [umsgpack.unpackb(base64.b64decode(b)) for b in _COMMAND.findall(page)]


# --------------------------------------------------------------------------- live viewer
# meshcat 0.3.2's bridge binds its zmq socket to ``host`` but its web server (tornado's
# Application.listen) to every interface, whatever ``host`` says: listen() is made to bind
# 127.0.0.1 only, so that nothing of the viewer is reachable from another machine.
_SERVER = (
    "import sys\n"
    "import tornado.web\n"
    "_listen = tornado.web.Application.listen\n"
    "def _loopback_listen(self, port, address='127.0.0.1', **kwargs):\n"
    "    return _listen(self, port, address='127.0.0.1', **kwargs)\n"
    "tornado.web.Application.listen = _loopback_listen\n"
    "from meshcat.servers.zmqserver import ZMQWebSocketBridge\n"
    "bridge = ZMQWebSocketBridge(zmq_url=sys.argv[1], host='127.0.0.1', port=int(sys.argv[2]))\n"
    "print('zmq_url=' + bridge.zmq_url, flush=True)\n"
    "print('web_url=' + bridge.web_url, flush=True)\n"
    "bridge.run()\n"
)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _check_port(port: int, what: str) -> None:
    if not (isinstance(port, int) and 0 < port < 65536):
        raise InputError(f"viewer {what} port {port!r}: expected an integer in 1..65535")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as tornado and zmq bind
        try:
            s.bind(("127.0.0.1", port))
        except OSError as exc:
            raise InputError(f"viewer {what} port {port} on 127.0.0.1 is in use or not "
                             f"available ({exc.strerror or exc}); choose another port") from None


class LiveViewer:
    """A meshcat server on 127.0.0.1 showing runs live in a browser (open ``url``).

    Args:
        port: the web page's port (meshcat's default 7000; 0: any free port).
        zmq_port: the command socket's port (None or 0: any free port).
        timeout: seconds to wait for the server to start, and for each command.

    Use as a context manager; the server (a child process) stops on exit. A port in use
    raises InputError naming it, when the viewer is created: before the run, which is
    therefore never lost to the viewer.
    """

    def __init__(self, port: int = 7000, zmq_port: int | None = None, timeout: float = 20.0):
        self.port = _free_port() if port == 0 else port
        self.zmq_port = _free_port() if not zmq_port else zmq_port
        _check_port(self.port, "web")
        _check_port(self.zmq_port, "zmq")
        self.timeout = float(timeout)
        self._proc: subprocess.Popen[bytes] | None = None
        self._stderr: Any = None
        self.vis: Any = None
        self.url = f"http://127.0.0.1:{self.port}/static/"

    def start(self) -> LiveViewer:
        """Start the server and connect (idempotent)."""
        if self._proc is not None:
            return self
        import zmq

        meshcat = _meshcat()
        _check_port(self.port, "web")
        _check_port(self.zmq_port, "zmq")
        zmq_url = f"tcp://127.0.0.1:{self.zmq_port}"
        command = [sys.executable, "-u", "-c", _SERVER, zmq_url, str(self.port)]
        # stderr to a file: the server logs every browser connection there, and a full pipe
        # would block it. stdout unbuffered: two lines are read with select().
        self._stderr = tempfile.TemporaryFile()  # noqa: SIM115 - closed by close()
        self._proc = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                      stderr=self._stderr, start_new_session=True, bufsize=0)
        try:
            lines = self._read_lines(2)
            self.url = lines[1].split("=", 1)[1]
            window_out = io.StringIO()
            with contextlib.redirect_stdout(window_out):  # ViewerWindow prints the URL
                window = meshcat.visualizer.ViewerWindow(zmq_url=zmq_url, start_server=False,
                                                         server_args=[])
            window.zmq_socket.setsockopt(zmq.RCVTIMEO, int(self.timeout * 1000))
            window.zmq_socket.setsockopt(zmq.LINGER, 0)
            self.vis = meshcat.Visualizer(window=window)
        except BaseException:
            self.close()
            raise
        atexit.register(self.close)  # never leave the server behind, even on an error
        log.info("live viewer at %s", self.url)
        return self

    @property
    def server_pid(self) -> int | None:
        """The pid of the meshcat server process (None when stopped)."""
        return self._proc.pid if self._proc is not None else None

    def _read_lines(self, n: int) -> list[str]:
        assert self._proc is not None and self._proc.stdout is not None
        lines: list[str] = []
        deadline = time.monotonic() + self.timeout
        while len(lines) < n:
            left = deadline - time.monotonic()
            ready, _, _ = select.select([self._proc.stdout], [], [], max(0.0, left))
            line = self._proc.stdout.readline().decode("utf-8", "replace").strip() if ready else ""
            if line.startswith(("zmq_url=", "web_url=")):
                lines.append(line)
            elif self._proc.poll() is not None or left <= 0:
                self._stderr.seek(0)
                err = self._stderr.read().decode("utf-8", "replace")
                if "in use" in err or "EADDRINUSE" in err or "Errno 98" in err:
                    raise InputError(f"viewer port {self.port} or {self.zmq_port} on 127.0.0.1 is "
                                     "in use; choose another port")
                raise RuntimeError(f"the meshcat server did not start within {self.timeout} s: "
                                   f"{err.strip()[-500:]}")
        return lines

    def show_scene(self, scene: Any, robot: Robot) -> None:
        """Show a scene (table, truth, initial observation, robot at home), e.g. before a run."""
        if self._proc is None:
            self.start()
        draw_scene(self.vis, scene, robot)

    def show_episode(self, episode: Episode, robot: Robot, *,
                     belief_resolution: int | None = None) -> Timeline:
        """Replace the scene by a run (as in :func:`record_episode`) and play it."""
        if self._proc is None:
            self.start()
        timeline = build_timeline(episode, robot)
        beliefs = belief_meshes(episode, belief_resolution)
        return draw_episode(self.vis, episode, robot, timeline, beliefs)

    def close(self) -> None:
        """Stop the server (only the child process this viewer started). Idempotent."""
        atexit.unregister(self.close)
        if self.vis is not None:
            with contextlib.suppress(Exception):
                self.vis.window.zmq_socket.close(linger=0)
            self.vis = None
        proc, self._proc = self._proc, None
        if proc is not None:
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            if proc.stdout is not None:
                proc.stdout.close()
        if self._stderr is not None:
            self._stderr.close()
            self._stderr = None

    def __enter__(self) -> LiveViewer:  # noqa: PYI034 - not subclassed
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "running" if self._proc is not None else "stopped"
        return f"LiveViewer({self.url!r}, zmq port {self.zmq_port}, {state})"


# --------------------------------------------------------------------------- Fig. 3 picture
def default_picture_grasps(n: int, panels: int = 4) -> list[int]:
    """Grasp numbers (1-based) of up to ``panels`` evenly spread panels ending at the last."""
    if n <= panels:
        return list(range(1, n + 1))
    return sorted({round(float(x)) for x in np.linspace(1, n, panels)})


def fig3_picture(episode: Episode, path: str | os.PathLike[str],
                 grasps: Sequence[int] | None = None, *, resolution: int | None = None,
                 dpi: int = 110, title: str | None = None) -> Path:
    """The run in the style of the paper's Fig. 3, as a PNG; returns its path.

    One panel per selected grasp (1-based grasp numbers; default up to four, evenly spread,
    ending at the last): the true object transparent grey, the belief after that grasp blue,
    the contacts so far red (table and self-contacts orange, the initial observation too in
    red). ``resolution``: of the belief meshes, see :func:`belief_meshes`. Drawn with
    matplotlib's Agg canvas: no browser, no display.

    Raises:
        InputError: ``path`` cannot be written (before any work), an unknown grasp number.
    """
    out = check_output_path(path, "picture")
    fig = fig3_figure(episode, grasps, resolution=resolution, dpi=dpi, title=title)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    _write_atomically(out, buf.getvalue())
    return out


def fig3_figure(episode: Episode, grasps: Sequence[int] | None = None, *,
                resolution: int | None = None, dpi: int = 110, title: str | None = None) -> Any:
    """The matplotlib Figure of :func:`fig3_picture` (with its legend: truth, belief,
    contacts, other contacts)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    n = len(episode.records)
    if n == 0 or len(episode.traces) != n:
        raise InputError("episode has no traces to draw: run it with keep_traces=True")
    chosen = default_picture_grasps(n) if grasps is None else [int(g) for g in grasps]
    numbers = [int(r.grasp) for r in episode.records]
    bad = [g for g in chosen if g not in numbers]
    if bad or not chosen:
        raise InputError(f"grasps {bad or chosen}: the run has grasps {numbers[0]}..{numbers[-1]}")
    beliefs = belief_meshes(episode, resolution, max_faces=4000)
    truth = episode.scene.true_object.mesh()
    lower, upper = _belief_box(episode, BELIEF_PADDING)  # the belief's (metrics') box
    span = float(np.max(upper - lower))
    center = 0.5 * (lower + upper)

    fig = Figure(figsize=(3.2 * len(chosen), 3.6), dpi=dpi)
    FigureCanvasAgg(fig)
    fig.suptitle(title or _default_title(episode), fontsize=10)
    grey = (*_rgb(TRUTH_COLOR), 0.28)
    blue = (*_rgb(BELIEF_COLOR), 0.85)
    for i, g in enumerate(chosen):
        k = numbers.index(g)
        ax = fig.add_subplot(1, len(chosen), i + 1, projection="3d")
        ax.computed_zorder = False
        faces = [truth.vertices[truth.faces]]
        colors = [np.tile(grey, (len(truth.faces), 1))]
        belief = beliefs[k]
        if len(belief.faces):
            faces.append(belief.vertices[belief.faces])
            colors.append(np.tile(blue, (len(belief.faces), 1)))
        # One collection, so matplotlib depth-sorts truth and belief faces together.
        ax.add_collection3d(Poly3DCollection(np.concatenate(faces),
                                             facecolors=np.concatenate(colors),
                                             edgecolors="none", zorder=1))
        pts = [episode.scene.initial_point[None]]
        cols = [np.array([_rgb(OBSERVATION_COLOR)])]
        for trace in episode.traces[: k + 1]:
            for c in trace.contacts:
                pts.append(np.asarray(c.point, float)[None])
                cols.append(np.array([_rgb(OBSERVATION_COLOR if c.observation
                                           else OTHER_CONTACT_COLOR)]))
        P = np.concatenate(pts)
        ax.scatter(P[:, 0], P[:, 1], P[:, 2], c=np.concatenate(cols), s=22, depthshade=False,
                   edgecolors="none", zorder=2)
        for a, setter in enumerate((ax.set_xlim, ax.set_ylim, ax.set_zlim)):
            setter(center[a] - span / 2, center[a] + span / 2)
        ax.set_box_aspect((1, 1, 1), zoom=1.2)
        ax.view_init(elev=24, azim=-58)
        ax.set_axis_off()
        ax.set_title(f"after grasp {g}", fontsize=10)
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = [Patch(facecolor=grey, label="true object"),
               Patch(facecolor=blue, label="belief (zero level set)"),
               Line2D([], [], ls="", marker="o", color=_rgb(OBSERVATION_COLOR),
                      label="contacts (and the initial observation)"),
               Line2D([], [], ls="", marker="o", color=_rgb(OTHER_CONTACT_COLOR),
                      label="table / self contacts")]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8,
               frameon=False)
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.08, top=0.86, wspace=0.0)
    return fig


def robot_picture(episode: Episode, robot: Robot, path: str | os.PathLike[str],
                  grasp: int | None = None, *, dpi: int = 110, title: str | None = None) -> Path:
    """The robot (its visual meshes, else its collision bodies), the table and the true object
    at the contact configuration of one grasp (1-based; default the last), as a PNG: a still
    of the recording drawn with matplotlib's Agg canvas (no browser)."""
    import pinocchio as pin
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    out = check_output_path(path, "picture")
    if not episode.traces:
        raise InputError("episode has no traces to draw: run it with keep_traces=True")
    k = len(episode.traces) - 1 if grasp is None else int(grasp) - 1
    if not 0 <= k < len(episode.traces):
        raise InputError(f"grasp {grasp}: the run has grasps 1..{len(episode.traces)}")
    trace = episode.traces[k]
    moves = [m for m in (trace.closing, trace.approach) if np.size(m)]
    q = np.asarray(moves[0], dtype=float).reshape(-1, robot.nq)[-1] if moves else robot.home
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    parts: list[tuple[np.ndarray, Any]] = []
    visual = getattr(robot, "visual", None)
    items = ([(o.parentJoint, o.placement.homogeneous, _shape_geometry(
        o.geometry, (str(o.meshPath), tuple(float(v) for v in o.meshScale))))
        for o in visual.geometryObjects] if visual is not None else
        [(b.joint_id, b.placement, _body_geometry(b)) for b in robot.bodies])
    for joint, placement, geometry in items:
        if geometry is None or not hasattr(geometry, "vertices"):
            continue
        T = data.oMi[int(joint)].homogeneous @ np.asarray(placement, dtype=float)
        V = np.asarray(geometry.vertices, dtype=float) @ T[:3, :3].T + T[:3, 3]
        parts.append((V[np.asarray(geometry.faces, dtype=np.int64)], _rgb(ROBOT_COLOR)))
    truth = episode.scene.true_object.mesh()
    parts.append((truth.vertices[truth.faces], _rgb(TRUTH_COLOR)))
    pts = np.concatenate([f.reshape(-1, 3) for f, _ in parts])  # robot and object
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    center, span = 0.5 * (lo + hi), float(np.max(hi - lo))
    # The table top, cut to the view (mplot3d does not clip what lies beyond the axes).
    tb = episode.scene.table.bounds()
    x0, x1 = max(tb[0, 0], center[0] - span / 2), min(tb[1, 0], center[0] + span / 2)
    y0, y1 = max(tb[0, 1], center[1] - span / 2), min(tb[1, 1], center[1] + span / 2)
    z = tb[1, 2]
    if x0 < x1 and y0 < y1:
        quad = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]])
        parts.append((np.array([quad[[0, 1, 2]], quad[[0, 2, 3]]]), (0.85, 0.85, 0.85)))
    fig = Figure(figsize=(5.0, 4.2), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    # Lambert-like shading from one light, so the meshes read as solids.
    light = np.array([0.4, -0.5, 0.75]) / np.linalg.norm([0.4, -0.5, 0.75])
    faces, colors = [], []
    for tris, rgb in parts:
        n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        shade = 0.45 + 0.55 * np.abs(n @ light)
        faces.append(tris)
        colors.append(np.clip(np.asarray(rgb)[None] * shade[:, None], 0, 1))
    ax.add_collection3d(Poly3DCollection(np.concatenate(faces), facecolors=np.concatenate(colors),
                                         edgecolors="none"))
    for a, setter in enumerate((ax.set_xlim, ax.set_ylim, ax.set_zlim)):
        setter(center[a] - span / 2, center[a] + span / 2)
    ax.set_box_aspect((1, 1, 1), zoom=1.25)
    ax.view_init(elev=20, azim=25)
    ax.set_axis_off()
    ax.set_title(title or f"{getattr(robot, 'name', 'robot')}: grasp {k + 1} of "
                 f"{episode.controller} on {episode.scene.object_name}", fontsize=10)
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.0, top=0.92)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    _write_atomically(out, buf.getvalue())
    return out


__all__ = [
    "TIMELINE_ID",
    "ContactMark",
    "GraspWindow",
    "LiveViewer",
    "RecordingContents",
    "Timeline",
    "belief_meshes",
    "build_timeline",
    "check_output_path",
    "decimate",
    "default_picture_grasps",
    "draw_episode",
    "fig3_figure",
    "fig3_picture",
    "read_recording",
    "record_episode",
    "recording_html",
    "robot_picture",
    "scene_commands",
    "timeline_manifest",
    "write_recording_safely",
]
