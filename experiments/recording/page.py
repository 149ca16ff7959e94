"""A recording as one self-contained HTML page: meshcat's viewer, the scene commands, the
embedded timeline manifest and the overlay; and reading such a page back.
"""

from __future__ import annotations

import base64
import contextlib
import html as html_lib
import json
import logging
import math
import os
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import trimesh

from uagrasp.errors import InputError
from uagrasp.experiments.recording.beliefs import MAX_BELIEF_FACES, belief_meshes
from uagrasp.experiments.recording.output import check_output_path, write_atomically
from uagrasp.experiments.recording.scene import (
    LIFT_OBJECT,
    ROOT,
    _belief_owners,
    _grasp_name,
    _InProcessWindow,
    _meshcat,
    draw_episode,
)
from uagrasp.experiments.recording.timeline import (
    HOLD_AFTER,
    MAX_FRAMES_PER_PHASE,
    Timeline,
    _tick,
    build_timeline,
)
from uagrasp.experiments.store import TIMING_FIELDS
from uagrasp.types import FloatArray

if TYPE_CHECKING:
    from uagrasp.experiments.loop import Episode
    from uagrasp.robot.model import Robot

log = logging.getLogger("uagrasp.experiments.recording")  # one logger for the package

TIMELINE_ID = "uagrasp-timeline"
"""id of the embedded JSON manifest's ``<script>`` element."""
TIMELINE_FORMAT = "uagrasp-timeline/1"
"""The manifest's ``format``: its name and version, raised when its layout changes."""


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
%(lift)s    var phase = t < g.touch ? "approach" : t < g.sensed ? (g.closed ? "closing" : "contact")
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


_LIFT_LABEL = """\
    var L = g.lift;
    if (L && t >= g.sensed - 1e-6 && t < L.back) {
      var what = t < L.start ? "closing (for the test)" : t < L.squeeze ? "squeeze"
        : t < L.lift ? "lift" : t < L.hold ? "hold"
        : L.held ? "held" : "not held (" + L.reason + ")";
      return "grasp " + g.grasp + " of " + gs.length + ": lift test, " + what;
    }
"""
"""The overlay's label of a lift phase (only in recordings with lift tests)."""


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
            # Results only: the phase times differ from run to run (timings.csv has them),
            # and the same run must give the same bytes.
            "record": {key: _plain(v) for key, v in record.row().items()
                       if key not in TIMING_FIELDS},
        })
        if w.lift is not None:  # outcome.lift; without it the manifest is as before
            grasps[-1]["lift"] = w.lift.to_json(f"/meshcat/{ROOT}/{LIFT_OBJECT}")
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
    lifts = any("lift" in g for g in manifest["grasps"])
    data = json.dumps(manifest, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    block = (f'<script type="application/json" id="{TIMELINE_ID}">{data}</script>\n'
             + _OVERLAY % {"id": TIMELINE_ID, "lift": _LIFT_LABEL if lifts else ""})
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
    mg.uuid = _Numbered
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
    write_atomically(out, page.encode("utf-8"))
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
    except Exception as exc:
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
