"""The belief's zero-level mesh after each grasp, for drawing, and mesh decimation."""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import numpy as np
import trimesh

from uagrasp.errors import InputError

if TYPE_CHECKING:
    from uagrasp.experiments.loop import Episode
    from uagrasp.gpisp import GPISP

log = logging.getLogger("uagrasp.experiments.recording")  # one logger for the package

MAX_BELIEF_FACES = 1500
"""Belief meshes are decimated to at most this many triangles."""
BELIEF_RESOLUTION = 24
"""Grid nodes per axis when a belief mesh is rebuilt from the episode's belief."""
BELIEF_PADDING = 0.05
"""Margin (m) of the belief's grid box around the true object (as the loop's metrics)."""


def _per_grasp_beliefs(episode: Episode) -> Iterator[GPISP]:
    """The belief after each grasp, from the observations each trace kept
    (``GraspTrace.observations``): added as the loop added them (the initial observation,
    then each grasp's object contacts), with the hyperparameters of ``episode.belief``. The
    run itself is not repeated: nothing is planned, played or measured.

    Raises:
        InputError: the episode has no belief, a trace kept no observations, or the traces'
            observations do not match their records and contacts.
    """
    from uagrasp.gpisp import GPISP

    final = episode.belief
    if final is None:
        raise InputError("episode has no belief and its traces no belief meshes: nothing to draw")
    gp = GPISP(length_scale=final.length_scale, signal_std=final.signal_std,
               prior_mean=final.prior_mean, value_noise_std=final.value_noise_std,
               gradient_noise_std=final.gradient_noise_std)
    start = 0
    for trace, record in zip(episode.traces, episode.records):
        obs = _trace_observations(trace, record, start)
        if start == 0:  # the initial observation came first, on its own
            gp.extend(_rows(obs, slice(0, 1)))
            start = 1
        if len(obs.points) > start:
            gp.extend(_rows(obs, slice(start, len(obs.points))))
        start = len(obs.points)
        yield gp


def _rows(obs: Any, rows: slice) -> Any:
    """The observations ``obs`` (gpisp.Observations) at ``rows``."""
    from uagrasp.gpisp import Observations

    return Observations(obs.points[rows], obs.normals[rows], obs.value_noise_std[rows],
                        obs.gradient_noise_std[rows], obs.values[rows])


def _trace_observations(trace: Any, record: Any, before: int) -> Any:
    """The observations a trace kept, checked: they extend the ``before`` of the grasp
    before, first by this grasp's surface observations, as many as its record counts (then
    any support and free-space ones); where every object contact was read as it was
    (sensing.model "body"), those are the contacts' points, in order."""
    g = int(record.grasp)
    obs = getattr(trace, "observations", None)
    if obs is None:
        raise InputError(f"episode trace of grasp {g}: no belief observations kept (run the "
                         f"episode with keep_traces=True)")
    n, first = int(record.n_observations), max(before, 1)
    new = obs.points[first:first + n]
    contacts = np.array([c.point for c in trace.contacts if c.observation]).reshape(-1, 3)
    read = int(getattr(record, "sensed_contacts", len(contacts)))
    unread = int(getattr(record, "unsensed_contacts", 0))
    localised = int(getattr(record, "localised_contacts", None) or 0)
    counted = read + unread == len(contacts) and n == read + localised
    if len(obs.points) < first + n or not np.all(obs.surface[first:first + n]) or not counted \
            or (getattr(record, "pads_touched", None) is None  # "body": the contacts as read
                and not np.allclose(contacts, new, atol=1e-9)):
        raise InputError(f"episode trace of grasp {g}: its {len(obs.points)} belief "
                         f"observations are not the earlier {before} plus the grasp's {n} "
                         f"surface observations in order")
    return obs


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
    except Exception as exc:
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
    mesh rebuilt at that many grid nodes per axis. Rebuilding takes the belief after each grasp
    from the observations its trace kept (nothing of the run is repeated; the episode is not
    modified) and meshes it with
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

        lower, upper = episode.scene.metric_box(padding)
        res = BELIEF_RESOLUTION if resolution is None else resolution
        for k, gp in enumerate(_per_grasp_beliefs(episode)):
            if out[k] is None:
                out[k] = zero_level_mesh(gp, lower, upper, res)
    meshes = [m if m is not None else trimesh.Trimesh() for m in out]
    if max_faces is not None:
        meshes = [decimate(m, max_faces) if len(m.faces) else m for m in meshes]
    return meshes
