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
- :func:`lift_picture` draws a grasp's lift test (outcome.lift) at the end of its hold, the
  robot holding (or not) the true object, as a PNG the same way (:func:`robot_picture` draws
  a grasp's contact configuration).

Errors: every writer checks its output path first (:func:`check_output_path`: an
``InputError`` naming the path, before any expensive work) and writes atomically (a temporary
file renamed into place), so a failure never leaves a partial file. Recording never modifies
the episode. After a run, use :func:`write_recording_safely`: it logs a failure instead of
raising, so a broken recording can never cost the run's records (write those first).

Timeline of one grasp (seconds from the start of the recording): ``start`` (home) -> approach
-> ``touch`` (end of play: the contact configuration, or no contact) -> closing, when the
fingers closed -> ``sensed`` -> with outcome.lift, the lift test (MuJoCo's states replayed:
squeeze, lift, hold; the true object moves on its own node, then it and the robot are back
where they stood; :class:`LiftWindow`) -> ``update`` (the belief after this grasp's contacts
appears and stays until the next update) -> return home -> ``end``. A contact appears at the
moment it is made (play contacts at ``touch``, closing contacts at their closing fraction) and
stays.

The package, one module a job (every public name is importable from here):
``timeline`` (keyframes and grasp windows from ``Episode.traces``), ``beliefs`` (the belief's
mesh after each grasp, from the observations each trace kept; decimation), ``scene`` (the
meshcat scene: geometry, colours, the animation), ``page`` (the HTML page with its manifest
and overlay; reading a page back), ``live`` (the live viewer), ``stills`` (Fig. 3 and robot
pictures) and ``output`` (output paths checked first, files written atomically).
"""

from __future__ import annotations

from uagrasp.experiments.recording.beliefs import (
    BELIEF_PADDING,
    BELIEF_RESOLUTION,
    MAX_BELIEF_FACES,
    belief_meshes,
    decimate,
)
from uagrasp.experiments.recording.live import LiveViewer
from uagrasp.experiments.recording.output import check_output_path
from uagrasp.experiments.recording.page import (
    TIMELINE_FORMAT,
    TIMELINE_ID,
    RecordingContents,
    read_recording,
    record_episode,
    recording_html,
    scene_commands,
    timeline_manifest,
    write_recording_safely,
)
from uagrasp.experiments.recording.scene import (
    CONTACT_RADIUS,
    LIFT_OBJECT,
    MAX_VISUAL_FACES,
    ROOT,
    draw_episode,
    draw_scene,
)
from uagrasp.experiments.recording.stills import (
    default_picture_grasps,
    fig3_figure,
    fig3_picture,
    lift_picture,
    robot_picture,
)
from uagrasp.experiments.recording.timeline import (
    FRAME_DT,
    GAP,
    HOLD_AFTER,
    HOLD_TOUCH,
    HOLD_UPDATE,
    JOINT_STEP,
    LIFT_REST,
    LIFT_TIME_SCALE,
    MAX_FRAMES_PER_PHASE,
    OBJECT_STEP,
    ContactMark,
    GraspWindow,
    LiftWindow,
    Timeline,
    build_timeline,
)

__all__ = [
    "BELIEF_PADDING",
    "BELIEF_RESOLUTION",
    "CONTACT_RADIUS",
    "FRAME_DT",
    "GAP",
    "HOLD_AFTER",
    "HOLD_TOUCH",
    "HOLD_UPDATE",
    "JOINT_STEP",
    "LIFT_OBJECT",
    "LIFT_REST",
    "LIFT_TIME_SCALE",
    "MAX_BELIEF_FACES",
    "MAX_FRAMES_PER_PHASE",
    "MAX_VISUAL_FACES",
    "OBJECT_STEP",
    "ROOT",
    "TIMELINE_FORMAT",
    "TIMELINE_ID",
    "ContactMark",
    "GraspWindow",
    "LiftWindow",
    "LiveViewer",
    "RecordingContents",
    "Timeline",
    "belief_meshes",
    "build_timeline",
    "check_output_path",
    "decimate",
    "default_picture_grasps",
    "draw_episode",
    "draw_scene",
    "fig3_figure",
    "fig3_picture",
    "lift_picture",
    "read_recording",
    "record_episode",
    "recording_html",
    "robot_picture",
    "scene_commands",
    "timeline_manifest",
    "write_recording_safely",
]
