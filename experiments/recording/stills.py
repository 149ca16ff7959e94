"""Pictures of a run drawn with matplotlib's Agg canvas (no browser, no display): the
paper's Fig. 3, a still of the robot at a contact and one of a grasp's lift test at the end of
its hold (outcome.lift).
"""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from uagrasp.errors import InputError
from uagrasp.experiments.recording.beliefs import BELIEF_PADDING, belief_meshes
from uagrasp.experiments.recording.output import check_output_path, write_atomically
from uagrasp.experiments.recording.page import _default_title
from uagrasp.experiments.recording.scene import (
    BELIEF_COLOR,
    OBSERVATION_COLOR,
    OTHER_CONTACT_COLOR,
    ROBOT_COLOR,
    TRUTH_COLOR,
    _body_geometry,
    _rgb,
    _shape_geometry,
)
from uagrasp.types import FloatArray

if TYPE_CHECKING:
    from uagrasp.experiments.loop import Episode
    from uagrasp.robot.model import Robot

LIFT_TABLE_CELLS = 16
"""The table top of :func:`lift_picture` is drawn in this many squares a side, so that a
dropped object lying on it is painted over it (mplot3d sorts whole triangles by depth)."""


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
    write_atomically(out, buf.getvalue())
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
    lower, upper = episode.scene.metric_box(BELIEF_PADDING)  # the belief's (metrics') box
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
    out = check_output_path(path, "picture")
    if not episode.traces:
        raise InputError("episode has no traces to draw: run it with keep_traces=True")
    k = len(episode.traces) - 1 if grasp is None else int(grasp) - 1
    if not 0 <= k < len(episode.traces):
        raise InputError(f"grasp {grasp}: the run has grasps 1..{len(episode.traces)}")
    trace = episode.traces[k]
    moves = [m for m in (trace.closing, trace.approach) if np.size(m)]
    q = np.asarray(moves[0], dtype=float).reshape(-1, robot.nq)[-1] if moves else robot.home
    truth = episode.scene.true_object.mesh()
    parts = [*_robot_parts(robot, q), (truth.vertices[truth.faces], _rgb(TRUTH_COLOR))]
    _write_still(out, parts, episode.scene.table, dpi, title or (
        f"{getattr(robot, 'name', 'robot')}: grasp {k + 1} of "
        f"{episode.controller} on {episode.scene.object_name}"))
    return out


def lift_picture(episode: Episode, robot: Robot, path: str | os.PathLike[str],
                 grasp: int | None = None, *, dpi: int = 110, title: str | None = None) -> Path:
    """The end of a grasp's lift test (outcome.lift), as a PNG: the robot at its last recorded
    configuration (``LiftResult.q[-1]``, the end of the hold) and the true object where MuJoCo
    left it (``LiftResult.object_pose[-1]``, world frame), over the table; drawn as
    :func:`robot_picture` draws (matplotlib's Agg canvas, no browser).

    Args:
        grasp: the grasp number (1-based, as in the records); default the first grasp whose
            lift held, else (none held) the first lift-tested one.

    Raises:
        InputError: ``path`` cannot be written (before any work), the run has no lift tests
            (run it with outcome.lift and keep_traces=True), or ``grasp`` is not one of them.
    """
    out = check_output_path(path, "picture")
    tested = [(int(r.grasp), t.outcome) for r, t in zip(episode.records, episode.traces)
              if t.outcome is not None]
    if not tested:
        raise InputError("episode has no lift tests to draw: run it with outcome.lift = true "
                         "and keep_traces=True")
    if grasp is None:
        held = [item for item in tested if item[1].lifted]
        g, outcome = (held or tested)[0]
    else:
        found = [item for item in tested if item[0] == int(grasp)]
        if not found:
            raise InputError(f"grasp {grasp}: the lift-tested grasps are "
                             f"{', '.join(str(item[0]) for item in tested)}")
        g, outcome = found[0]
    lift = outcome.lift
    T = lift.object_transforms()
    D = T[-1] @ np.linalg.inv(T[0])  # the object's displacement over the test, world frame
    truth = episode.scene.true_object.mesh()
    V = np.asarray(truth.vertices, dtype=float) @ D[:3, :3].T + D[:3, 3]
    q = np.asarray(lift.q, dtype=float).reshape(-1, robot.nq)[-1]
    parts = [*_robot_parts(robot, q), (V[np.asarray(truth.faces)], _rgb(TRUTH_COLOR))]
    result = "held" if outcome.lifted else f"not held ({lift.reason})"
    _write_still(out, parts, episode.scene.table, dpi, title or (
        f"{getattr(robot, 'name', 'robot')}: grasp {g} of {episode.controller} on "
        f"{episode.scene.object_name}\nthe lift test at the end of its hold: {result}"),
        cells=LIFT_TABLE_CELLS)
    return out


def _robot_parts(robot: Robot, q: FloatArray) -> list[tuple[FloatArray, Any]]:
    """The robot's triangles at q (nq,), world frame, each part as (triangles (n, 3, 3), rgb):
    its visual meshes if it has them, else its collision bodies."""
    import pinocchio as pin

    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    parts: list[tuple[FloatArray, Any]] = []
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
    return parts


def _write_still(out: Path, parts: list[tuple[FloatArray, Any]], table: Any, dpi: int,
                 title: str, cells: int = 1) -> None:
    """Draw ``parts`` (triangles (n, 3, 3) world frame, m; rgb) with the table top cut to the
    view (in ``cells`` x ``cells`` squares), shaded from one light, as a PNG written
    atomically to ``out``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    parts = list(parts)
    pts = np.concatenate([f.reshape(-1, 3) for f, _ in parts])  # robot and object
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    center, span = 0.5 * (lo + hi), float(np.max(hi - lo))
    # The table top, cut to the view (mplot3d does not clip what lies beyond the axes).
    tb = table.bounds()
    x0, x1 = max(tb[0, 0], center[0] - span / 2), min(tb[1, 0], center[0] + span / 2)
    y0, y1 = max(tb[0, 1], center[1] - span / 2), min(tb[1, 1], center[1] + span / 2)
    z = tb[1, 2]
    if x0 < x1 and y0 < y1:
        # Cut into cells x cells squares: mplot3d paints whole triangles in the order of their
        # centres' depth, and one big table triangle would be painted over an object on it.
        xs, ys = np.linspace(x0, x1, cells + 1), np.linspace(y0, y1, cells + 1)
        quads = np.array([[[xs[i], ys[j], z], [xs[i + 1], ys[j], z], [xs[i + 1], ys[j + 1], z],
                           [xs[i], ys[j + 1], z]] for i in range(cells) for j in range(cells)])
        parts.append((np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]),
                      (0.85, 0.85, 0.85)))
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
    rgb = np.concatenate(colors)
    # Cells are edged in their own colour, or antialiasing would draw their seams.
    style: dict[str, Any] = ({"edgecolors": "none"} if cells == 1 else
                             {"edgecolors": rgb, "linewidths": 0.3})
    ax.add_collection3d(Poly3DCollection(np.concatenate(faces), facecolors=rgb, **style))
    for a, setter in enumerate((ax.set_xlim, ax.set_ylim, ax.set_zlim)):
        setter(center[a] - span / 2, center[a] + span / 2)
    ax.set_box_aspect((1, 1, 1), zoom=1.25)
    ax.view_init(elev=20, azim=25)
    ax.set_axis_off()
    ax.set_title(title, fontsize=10)
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.0, top=0.92 - 0.04 * title.count("\n"))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    write_atomically(out, buf.getvalue())
