"""Recordings (one self-contained HTML file), the live viewer and the Fig. 3 picture.

One tiny real episode (3 grasps) is run once for the module. The browser test opens the
recording in headless Chromium with name resolution disabled, so it also proves the file
needs no network.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import os
import re
import shutil
import socket
import subprocess
import urllib.request
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import trimesh

from uagrasp.errors import InputError
from uagrasp.experiments import recording
from uagrasp.experiments.loop import Episode, GraspTrace, run_episode
from uagrasp.experiments.recording import (
    LiveViewer,
    belief_meshes,
    build_timeline,
    check_output_path,
    decimate,
    default_picture_grasps,
    fig3_picture,
    read_recording,
    record_episode,
    scene_commands,
    write_recording_safely,
)
from uagrasp.experiments.scenes import sample_scene
from uagrasp.experiments.settings import build_settings
from uagrasp.gpisp.meshing import zero_level_mesh
from uagrasp.robot.model import Robot
from uagrasp.robot.sim import World

FLOAT32 = 2e-6  # the recording packs floats in single precision (metres, ~1 m scene)


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot()


@pytest.fixture(scope="module")
def episode(robot: Robot) -> Episode:
    # The URDF home: from the top-down home, 5 Gauss-Newton iterations may not move the first
    # plan at all (every step rejected), and a grasp without motion has no timeline to check.
    settings = build_settings({
        "loop": {"grasps": 3, "max_iterations": 5, "home": "urdf"},
        "metrics": {"resolution": 16, "surface_samples": 100},
        "planner": {"n_knots": 8},
    })
    scene = sample_scene(settings.scene, 0)
    return run_episode(settings, scene, "explore", seed=0, robot=robot, keep_traces=True)


@pytest.fixture(scope="module")
def recorded(episode: Episode, robot: Robot, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record_episode(episode, robot, tmp_path_factory.mktemp("rec") / "run.html")


@pytest.fixture(scope="module")
def contents(recorded: Path) -> recording.RecordingContents:
    return read_recording(recorded)


def _tracks(contents: recording.RecordingContents) -> dict[str, dict[str, dict]]:
    """Animation tracks by node path and property name ("position", "visible", ...)."""
    out: dict[str, dict[str, dict]] = {}
    for anim in contents.animation()["animations"]:
        assert anim["clip"]["fps"] == 1  # key times are seconds
        out[anim["path"]] = {t["name"].lstrip("."): t for t in anim["clip"]["tracks"]}
    return out


def _visible(track: dict, t: float) -> bool:
    """A boolean track's value at time t (three.js: discrete, the last key at or before t)."""
    value = track["keys"][0]["value"]
    for key in track["keys"]:
        if key["time"] <= t + 1e-9:
            value = key["value"]
    return bool(value)


def _value(track: dict, t: float) -> np.ndarray:
    """A vector track's linearly interpolated value at time t."""
    times = np.array([k["time"] for k in track["keys"]])
    values = np.array([k["value"] for k in track["keys"]], dtype=float)
    return np.array([np.interp(t, times, values[:, i]) for i in range(values.shape[1])])


# --------------------------------------------------------------------------- self-contained
INERT_URLS = {"http://www.w3.org/1999/xhtml", "http://www.w3.org/2000/svg",
              "http://www.w3.org/1998/Math/MathML", "http://www.w3.org/XML/1998/namespace",
              "http://www.w3.org/2000/xmlns/", "http://www.w3.org/1999/xlink"}


def test_recording_is_one_self_contained_file(recorded: Path) -> None:
    page = recorded.read_text(encoding="utf-8")
    # Nothing is loaded from outside: no external script, stylesheet, image, frame or import.
    assert not re.search(r"<script[^>]*\bsrc\s*=", page, re.IGNORECASE)
    assert not re.search(r"<link[^>]*\bhref\s*=", page, re.IGNORECASE)
    assert not re.search(r"<(img|iframe|source|video|audio)[^>]*\bsrc\s*=\s*[\"']?(https?:)?//",
                         page, re.IGNORECASE)
    assert not re.search(r"@import|url\(\s*[\"']?(https?:)?//", page, re.IGNORECASE)
    # Every fetch() of the scene reads inline data.
    fetched = re.findall(r'fetch\("([^"]{0,40})', page)
    assert fetched and all(f.startswith("data:") for f in fetched)
    # The only absolute URLs are XML namespace names inside the viewer's JavaScript.
    urls = set(re.findall(r"https?://[^\s\"'<>)]*", page, re.IGNORECASE))
    assert urls <= INERT_URLS, urls - INERT_URLS
    assert "<title>uagrasp: explore" in page


def test_holds_one_belief_per_grasp_and_every_contact(episode: Episode,
                                                      contents: recording.RecordingContents
                                                      ) -> None:
    objects = contents.objects()
    transforms = contents.transforms()
    tracks = _tracks(contents)
    grasps = contents.timeline["grasps"]
    assert len(grasps) == len(episode.traces) == 3
    for g, trace in zip(grasps, episode.traces):
        belief = g["belief"]
        if belief["faces"]:
            geometry = objects[belief["path"]]["object"]["geometries"][0]
            assert geometry["type"] == "BufferGeometry"
        assert "visible" in tracks[belief["path"]]
        # Exactly one belief is shown while the robot rests at this grasp's contact, its own.
        shown = {p for p, tr in tracks.items()
                 if p.endswith("/belief") and _visible(tr["visible"], g["still"])}
        assert shown == {belief["path"]}
        assert len(g["contacts"]) == len(trace.contacts)
        for mark, contact in zip(g["contacts"], trace.contacts):
            assert objects[mark["path"]]["object"]["geometries"][0]["type"] == "SphereGeometry"
            np.testing.assert_allclose(transforms[mark["path"]][:3, 3], contact.point, atol=FLOAT32)
            visible = tracks[mark["path"]]["visible"]
            assert not _visible(visible, mark["time"] - 1e-3)
            assert _visible(visible, mark["time"])
            assert _visible(visible, contents.timeline["duration"])
    # The contacts so far: at the end, every contact of the run is visible.
    marks = [m["path"] for g in grasps for m in g["contacts"]]
    assert len(marks) == len(set(marks)) == sum(len(t.contacts) for t in episode.traces) > 0
    assert "/meshcat/uagrasp/initial_observation" in objects
    assert {"/meshcat/uagrasp/truth", "/meshcat/uagrasp/table"} <= set(objects)
    truth = objects["/meshcat/uagrasp/truth"]["object"]["materials"][0]
    assert truth["transparent"] and truth["opacity"] < 1


def test_timeline_matches_the_run_records(episode: Episode,
                                          contents: recording.RecordingContents) -> None:
    manifest = contents.timeline
    assert manifest["format"] == "uagrasp-timeline/1"
    assert manifest["controller"] == episode.controller
    np.testing.assert_allclose(manifest["initial_observation"]["point"],
                               episode.scene.initial_point)
    previous_end = -1.0
    for g, record, trace in zip(manifest["grasps"], episode.records, episode.traces):
        assert g["grasp"] == record.grasp
        assert g["record"]["n_contacts"] == record.n_contacts == len(g["contacts"])
        assert not any(k.startswith("t_") for k in g["record"])  # results only: same bytes
        assert g["record"]["n_observations"] == sum(m["observation"] for m in g["contacts"])
        assert g["closed"] == record.closed
        assert previous_end < g["start"] < g["touch"] <= g["sensed"] < g["update"] < g["end"]
        previous_end = g["end"]
        # The same contacts, in the same order, as the loop's trace.
        for k, (mark, c) in enumerate(zip(g["contacts"], trace.contacts)):
            assert mark["index"] == k
            assert (mark["body"], mark["other"], mark["phase"], mark["observation"]) == \
                (c.body, c.other, c.phase, c.observation)
            np.testing.assert_allclose(mark["point"], c.point, atol=1e-12)
            np.testing.assert_allclose(mark["normal"], c.normal, atol=1e-12)
            assert g["start"] <= mark["time"] <= g["sensed"]
            if c.phase == "play":
                assert mark["time"] == g["touch"]
    # Belief windows tile the time after the first update: from this update to the next.
    windows = [(g["belief"]["from"], g["belief"]["until"]) for g in manifest["grasps"]]
    for (_, a1), (b0, _) in itertools.pairwise(windows):
        assert a1 == b0
    assert windows[-1][1] is None


def test_robot_motion_is_forward_kinematics_of_the_traces(episode: Episode, robot: Robot,
                                                          contents: recording.RecordingContents
                                                          ) -> None:
    tracks = _tracks(contents)
    transforms = contents.transforms()
    data = robot.model.createData()
    for g, trace in zip(contents.timeline["grasps"], episode.traces):
        sensed = trace.closing[-1] if len(trace.closing) else trace.approach[-1]
        for t, q in ((g["start"], trace.approach[0]), (g["touch"], trace.approach[-1]),
                     (g["still"], sensed), (g["end"], trace.back[-1])):
            pin.forwardKinematics(robot.model, data, q)
            for body in robot.bodies:
                name = robot.model.names[body.joint_id]
                path = f"/meshcat/uagrasp/robot/{name}"
                # Body node: its placement on the joint, set once (shared geometry).
                np.testing.assert_allclose(transforms[f"{path}/{body.name}"], body.placement,
                                           atol=FLOAT32)
                oMi = data.oMi[body.joint_id]
                if body.joint_id == 0:
                    assert path not in tracks
                    continue
                np.testing.assert_allclose(_value(tracks[path]["position"], t), oMi.translation,
                                           atol=1e-5)
                xyzw = _value(tracks[path]["quaternion"], t)
                R = pin.Quaternion(xyzw[3], *xyzw[:3]).normalized().toRotationMatrix()
                np.testing.assert_allclose(R, oMi.rotation, atol=1e-4)


def test_phases_are_subsampled(episode: Episode, robot: Robot) -> None:
    trace = episode.traces[0]
    rng = np.random.default_rng(3)
    # A long, large approach: 400 configurations across the joint ranges.
    long = np.array([robot.random_q(rng, 0.1) for _ in range(400)])
    fake = dataclasses.replace(episode, traces=[GraspTrace(long, trace.closing, long[::-1],
                                                           trace.contacts)],
                               records=episode.records[:1])
    tl = build_timeline(fake, robot)
    w = tl.grasps[0]
    in_approach = np.sum((tl.times >= w.start) & (tl.times <= w.touch))
    in_back = np.sum(tl.times > w.update + recording.HOLD_AFTER)
    assert in_approach <= recording.MAX_FRAMES_PER_PHASE
    assert in_back <= recording.MAX_FRAMES_PER_PHASE
    np.testing.assert_allclose(tl.configurations[0], long[0])
    np.testing.assert_allclose(tl.configurations[np.searchsorted(tl.times, w.touch)], long[-1])
    assert np.all(np.diff(tl.times) >= 0)


def test_closing_contacts_appear_when_the_fingers_touch(episode: Episode, robot: Robot) -> None:
    """A grasp that closes: its contacts appear at their closing fraction, robot in place."""
    scene = episode.scene
    world = World(robot, scene.true_object, scene.table)
    trace = episode.traces[0]
    approach = trace.approach[:-1]  # stop just before the play contact, then close
    motion = world.close(approach[-1])
    assert len(motion.path) >= 2 and motion.contacts
    back = np.vstack([motion.path[::-1], approach[::-1]])
    fake = dataclasses.replace(
        episode, records=[dataclasses.replace(episode.records[0], closed=True)],
        traces=[GraspTrace(approach, motion.path, back, list(motion.contacts))])
    tl = build_timeline(fake, robot)
    w = tl.grasps[0]
    assert w.closed and w.touch < w.sensed
    for mark, _ in zip(w.contacts, motion.contacts):
        assert w.touch <= mark.time <= w.sensed
        # The recorded robot at the contact's time is close's configuration at that fraction.
        q_at = np.array([np.interp(mark.time, tl.times, tl.configurations[:, j])
                         for j in range(robot.nq)])
        stop = motion.path[np.argmin([np.max(np.abs(q - q_at)) for q in motion.path])]
        np.testing.assert_allclose(q_at, stop, atol=1e-6)


def test_belief_meshes_are_the_loop_meshes_or_rebuilt(episode: Episode) -> None:
    # By default: the mesh the loop's metrics were computed from, where the trace kept one.
    kept = [t.belief_mesh for t in episode.traces]
    for mesh, own in zip(belief_meshes(episode), kept):
        if own is not None:
            np.testing.assert_array_equal(mesh.faces, own.faces)
    # The episode keeps the belief's observations after each grasp: they grow by each grasp's
    # object contacts, and the last are the final belief's.
    counts = [len(t.observations.points) for t in episode.traces]
    assert np.diff([1, *counts]).tolist() == [r.n_observations for r in episode.records]
    np.testing.assert_array_equal(episode.traces[-1].observations.points,
                                  episode.belief.observations.points)
    # Rebuilt grasp by grasp from those observations: the last equals the final belief's.
    meshes = belief_meshes(episode, resolution=20, max_faces=None)
    assert len(meshes) == len(episode.traces)
    lower, upper = episode.scene.metric_box(recording.BELIEF_PADDING)
    final = zero_level_mesh(episode.belief, lower, upper, 20)
    np.testing.assert_allclose(meshes[-1].vertices, final.vertices, atol=1e-9)
    # A belief that disagrees with the traces is refused, not drawn wrong.
    tampered = dataclasses.replace(episode, records=[
        dataclasses.replace(r, n_observations=0) for r in episode.records])
    with pytest.raises(InputError, match="observations"):
        belief_meshes(tampered, resolution=20)
    # A trace without observations (made by hand) is refused when a mesh must be rebuilt.
    bare = dataclasses.replace(episode, traces=[
        dataclasses.replace(t, observations=None) for t in episode.traces])
    with pytest.raises(InputError, match="grasp 1: no belief observations kept"):
        belief_meshes(bare, resolution=20)


def test_decimate_keeps_the_shape() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.05)  # 20480 faces
    small = decimate(sphere, 800)
    assert 100 < len(small.faces) <= 800
    r = np.linalg.norm(small.vertices, axis=1)
    assert np.all(np.abs(r - 0.05) < 0.005)


def test_twenty_grasps_stay_a_few_megabytes(episode: Episode, robot: Robot, tmp_path: Path
                                            ) -> None:
    """Geometry is shared and beliefs decimated: 21 grasps with 20k-face beliefs < 4 MB."""
    center = episode.scene.true_object.bounds().mean(axis=0)
    traces, records = [], []
    for g in range(21):
        t = episode.traces[g % len(episode.traces)]
        blob = trimesh.creation.icosphere(subdivisions=5, radius=0.03 + 0.001 * g)
        blob.apply_translation(center)
        traces.append(GraspTrace(t.approach, t.closing, t.back, t.contacts, blob))
        records.append(dataclasses.replace(episode.records[g % len(episode.records)], grasp=g + 1))
    big = dataclasses.replace(episode, traces=traces, records=records, belief=None)
    path = record_episode(big, robot, tmp_path / "big.html")
    assert path.stat().st_size < 4_000_000
    contents = read_recording(path)
    assert len(contents.timeline["grasps"]) == 21
    faces = [g["belief"]["faces"] for g in contents.timeline["grasps"]]
    assert max(faces) <= recording.MAX_BELIEF_FACES
    robot_objects = [p for p in contents.objects() if "/robot/" in p]
    assert len(robot_objects) == len(robot.bodies)  # set once, only transforms animated


def test_identical_beliefs_are_drawn_once(episode: Episode, robot: Robot, tmp_path: Path) -> None:
    mesh = belief_meshes(episode)[0]
    t = episode.traces[0]
    traces = [GraspTrace(t.approach, t.closing, t.back, t.contacts, mesh) for _ in range(3)]
    records = [dataclasses.replace(episode.records[0], grasp=g) for g in (1, 2, 3)]
    same = dataclasses.replace(episode, traces=traces, records=records)
    contents = read_recording(record_episode(same, robot, tmp_path / "same.html"))
    paths = {g["belief"]["path"] for g in contents.timeline["grasps"]}
    assert paths == {"/meshcat/uagrasp/grasp_01/belief"}
    assert [g["belief"]["same_as"] for g in contents.timeline["grasps"]] == [None, 1, 1]
    visible = _tracks(contents)["/meshcat/uagrasp/grasp_01/belief"]["visible"]
    assert all(_visible(visible, g["still"]) for g in contents.timeline["grasps"])


# --------------------------------------------------------------------------- bad input, safety
def test_unwritable_output_path_fails_before_any_work(episode: Episode, robot: Robot,
                                                      tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    def expensive(*args: object, **kwargs: object) -> None:
        raise AssertionError("the path must be checked before any work")

    monkeypatch.setattr(recording.page, "build_timeline", expensive)
    monkeypatch.setattr(recording.page, "belief_meshes", expensive)
    monkeypatch.setattr(recording.stills, "belief_meshes", expensive)
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    bad = blocker / "run.html"  # its "folder" is a file: unwritable even for root
    with pytest.raises(InputError, match=re.escape(str(bad))):
        record_episode(episode, robot, bad)
    with pytest.raises(InputError, match=re.escape(str(bad.with_suffix(".png")))):
        fig3_picture(episode, bad.with_suffix(".png"))
    with pytest.raises(InputError, match="folder"):
        check_output_path(tmp_path)
    # Missing parent folders are created.
    assert check_output_path(tmp_path / "new" / "deep" / "run.html").parent.is_dir()


def test_recording_errors_never_cost_the_run(episode: Episode, robot: Robot, tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch,
                                             caplog: pytest.LogCaptureFixture) -> None:
    rows = [r.row() for r in episode.records]
    n_obs = len(episode.belief)
    target = tmp_path / "run.html"

    def broken(*args: object, **kwargs: object) -> None:
        raise RuntimeError("drawing exploded")

    monkeypatch.setattr(recording.page, "draw_episode", broken)
    with caplog.at_level(logging.WARNING, logger="uagrasp.experiments.recording"):
        assert write_recording_safely(episode, robot, target) is None
    assert str(target) in caplog.text and "drawing exploded" in caplog.text
    assert not target.exists() and list(tmp_path.iterdir()) == []  # no partial file
    with pytest.raises(RuntimeError):
        record_episode(episode, robot, target)
    assert list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    # Recording never modifies the episode.
    assert write_recording_safely(episode, robot, target) == target
    assert [r.row() for r in episode.records] == rows and len(episode.belief) == n_obs


def test_episode_without_traces_is_refused(episode: Episode, robot: Robot, tmp_path: Path) -> None:
    with pytest.raises(InputError, match="keep_traces"):
        record_episode(dataclasses.replace(episode, traces=[]), robot, tmp_path / "x.html")


# --------------------------------------------------------------------------- live viewer
def test_viewer_port_in_use_is_named() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        with pytest.raises(InputError, match=rf"port {port}\b"):
            LiveViewer(port=port)
        with pytest.raises(InputError, match=rf"zmq port {port}\b"):
            LiveViewer(port=0, zmq_port=port)


def test_viewer_port_taken_after_the_check_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    """The server itself failing to bind (a race with another program) is an InputError too."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        monkeypatch.setattr(recording.live, "_check_port", lambda *args: None)
        viewer = LiveViewer(port=port)
        with pytest.raises(InputError, match=rf"port {port}\b"):
            viewer.start()
        assert viewer._proc is None  # the failed server was reaped


def test_live_viewer_serves_the_run_on_localhost(episode: Episode, robot: Robot) -> None:
    with LiveViewer(port=0) as viewer:
        assert viewer.url.startswith("http://127.0.0.1:")
        timeline = viewer.show_episode(episode, robot)
        with urllib.request.urlopen(viewer.url, timeout=10) as page:  # local server only
            assert page.status == 200 and b"meshcat" in page.read().lower()
        commands = scene_commands(viewer.vis.static_html())
        proc = viewer._proc
    paths = {c["path"] for c in commands if c["type"] == "set_object"}
    assert {m["path"] for m in timeline_contacts(timeline)} <= paths
    manifest = recording.timeline_manifest(episode, timeline, belief_meshes(episode), "live")
    assert {g["belief"]["path"] for g in manifest["grasps"] if g["belief"]["faces"]} <= paths
    assert any(c["type"] == "set_animation" for c in commands)
    assert proc is not None and proc.poll() is not None  # the server stopped with the viewer


TINY_RUN = ["--grasps", "2", "--set", "loop.max_iterations=5", "--set", "metrics.resolution=16",
            "--set", "metrics.surface_samples=100", "--set", "planner.n_knots=8"]


def test_cli_viewer_port_in_use_fails_before_the_run(capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    from uagrasp.experiments.cli import main

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        assert main(["run", "--viewer", str(port), *TINY_RUN]) == 2
    captured = capsys.readouterr()
    assert f"port {port}" in captured.err and "error:" in captured.err
    assert "eps" not in captured.out  # failed before the run: no grasp table was printed


def test_cli_viewer_shows_the_run(capsys: pytest.CaptureFixture[str],
                                  monkeypatch: pytest.MonkeyPatch) -> None:
    from uagrasp.experiments.cli import main

    shown, closed = [], []
    show, close = LiveViewer.show_episode, LiveViewer.close
    monkeypatch.setattr(LiveViewer, "show_episode",
                        lambda self, ep, rb, **kw: shown.append(show(self, ep, rb, **kw)))
    monkeypatch.setattr(LiveViewer, "close", lambda self: (closed.append(self), close(self)))
    assert main(["run", "--viewer", "0", *TINY_RUN]) == 0
    out = capsys.readouterr().out
    assert "viewer: http://127.0.0.1:" in out
    assert len(shown) == 1 and len(shown[0].grasps) == 2  # the whole run, with its traces
    assert closed and closed[0]._proc is None


def timeline_contacts(timeline: recording.Timeline) -> list[dict]:
    n = len(timeline.grasps)
    return [m.to_json(f"/meshcat/uagrasp/{recording.scene._grasp_name(w.grasp, n)}"
                      f"/contact_{m.index:02d}")
            for w in timeline.grasps for m in w.contacts]


# --------------------------------------------------------------------------- pictures
def _colour_counts(png: Path) -> dict[str, int]:
    from PIL import Image

    a = np.asarray(Image.open(png).convert("RGB")).astype(int)
    r, g, b = a[..., 0], a[..., 1], a[..., 2]
    return {
        "blue": int(np.sum((b > 140) & (b - r > 70) & (b - g > 40))),
        "red": int(np.sum((r > 140) & (g < 70) & (b < 70))),
        "robot": int(np.sum((r > 170) & (g > 90) & (g < 200) & (b < 100) & (r - b > 100))),
        "grey": int(np.sum((np.abs(r - g) < 8) & (np.abs(g - b) < 8) & (r > 120) & (r < 235))),
        "spread": int(a.reshape(-1, 3).std(axis=0).max()),
    }


def test_fig3_picture(episode: Episode, tmp_path: Path) -> None:
    path = fig3_picture(episode, tmp_path / "fig3.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    counts = _colour_counts(path)
    assert counts["blue"] > 500 and counts["red"] > 30 and counts["grey"] > 500
    one = _colour_counts(fig3_picture(episode, tmp_path / "one.png", grasps=[1]))
    assert one["red"] > 10
    with pytest.raises(InputError, match="99"):
        fig3_picture(episode, tmp_path / "bad.png", grasps=[99])
    assert default_picture_grasps(3) == [1, 2, 3]
    assert default_picture_grasps(20) == [1, 7, 14, 20]


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        found = shutil.which(name)
        if found:
            return found
    return None


def _screenshot(browser: str, url: str, out: Path, profile: Path) -> Path:
    profile.mkdir()
    cmd = [browser, "--headless", "--no-sandbox", "--enable-unsafe-swiftshader", "--disable-gpu",
           "--disable-quic", "--no-first-run", "--disable-background-networking",
           "--disable-component-update", "--disable-sync", f"--user-data-dir={profile}",
           # No name resolves: a page that needed the network would be missing parts.
           "--host-resolver-rules=MAP * ~NOTFOUND",
           "--window-size=1280,720", f"--screenshot={out}", "--virtual-time-budget=6000", url]
    run = subprocess.run(cmd, check=False, capture_output=True, timeout=120,
                         env={**os.environ, "HOME": str(profile)})
    assert out.is_file(), run.stderr.decode(errors="replace")[-2000:]
    return out


@pytest.mark.browser
def test_recording_renders_in_a_real_browser(recorded: Path, contents: recording.RecordingContents,
                                             tmp_path: Path) -> None:
    browser = _chromium()
    if browser is None:
        # CI installs Debian's chromium (.ci/run): there the test must run, never skip.
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("CI=true but no chromium found: .ci/run installs Debian's chromium")
        pytest.skip("no chromium found: install Debian's chromium to run the browser test "
                    "(.ci/run does, and runs it under CI=true)")
    last = len(contents.timeline["grasps"])
    # #grasp=N: the recording's own script pauses the animator at grasp N's belief update.
    at_last = _colour_counts(_screenshot(browser, f"{recorded.as_uri()}#grasp={last}",
                                         tmp_path / "last.png", tmp_path / "p1"))
    at_start = _colour_counts(_screenshot(browser, f"{recorded.as_uri()}#t=0",
                                          tmp_path / "start.png", tmp_path / "p2"))
    assert at_last["spread"] > 10, "blank page"
    assert at_last["robot"] > 5000 and at_start["robot"] > 5000
    assert at_last["blue"] > 300, at_last  # the belief after the last grasp
    assert at_start["blue"] < 20, at_start  # no belief before the first update
    assert at_last["red"] > 60 and at_last["red"] > at_start["red"] + 30, (at_last, at_start)


@pytest.mark.parametrize("name", ["panda", "panda_allegro"])
def test_another_robot_is_recorded_with_its_own_meshes(name: str, tmp_path: Path) -> None:
    """A preset with visual meshes (example-robot-data's) is drawn with them, decimated, on
    its joints' nodes, and its still (robot_picture) is a PNG."""
    from experiment_helpers import tiny_settings

    from uagrasp.robots import load_robot

    robot = load_robot(name)
    settings = dataclasses.replace(tiny_settings(1), scene=build_settings(
        {"scene": robot.preset.scene}).scene)
    scene = sample_scene(settings.scene, 0, 0)
    episode = run_episode(settings, scene, "explore", 0, robot=robot, keep_traces=True)
    page = recording.recording_html(episode, robot)
    path = tmp_path / "rec.html"
    path.write_text(page)
    objects = recording.read_recording(path).objects()
    drawn = [p for p in objects if "/robot/" in p]
    names = {o.name for o in robot.visual.geometryObjects}
    assert any(p.rsplit("/", 1)[-1] in names for p in drawn)
    assert len(page) < 8e6  # decimated meshes: a few MB, not the 10 MB of the Panda's DAEs
    still = recording.robot_picture(episode, robot, tmp_path / "still.png")
    assert still.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# --------------------------------------------------------------------------- the lift test
@pytest.fixture(scope="module")
def lift_episode(robot: Robot) -> Episode:
    """A tiny run with outcome.lift: sample 2's second grasp lifts the small object about
    10 cm, then drops it during the hold (the loop's hand did not close: the test closed it)."""
    from experiment_helpers import TINY

    from uagrasp.experiments.settings import load_settings

    settings = load_settings(None, [*TINY, "loop.grasps=2", "outcome.lift=true",
                                    "scene.objects=['small']"])
    return run_episode(settings, sample_scene(settings.scene, 2), "explore", 0, robot=robot,
                       keep_traces=True)


@pytest.fixture(scope="module")
def lift_recorded(lift_episode: Episode, robot: Robot,
                  tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record_episode(lift_episode, robot, tmp_path_factory.mktemp("lift") / "lift.html")


def _rotation_xyzw(xyzw: np.ndarray) -> np.ndarray:
    return pin.Quaternion(xyzw[3], *xyzw[:3]).normalized().toRotationMatrix()


def test_recording_replays_the_lift(lift_episode: Episode, robot: Robot,
                                    lift_recorded: Path) -> None:
    """Each grasp's lift test is in the recording: the object's own node follows MuJoCo's
    poses (as displacements of the truth's world-frame mesh), the robot its configurations;
    then both are back where they stood for the update and the way home."""
    contents = read_recording(lift_recorded)
    tracks = _tracks(contents)
    node = f"/meshcat/uagrasp/{recording.LIFT_OBJECT}"
    assert node in contents.objects()
    obj, truth = tracks[node], tracks["/meshcat/uagrasp/truth"]
    data = robot.model.createData()
    joint = max(b.joint_id for b in robot.bodies)  # a finger joint: moves in every phase
    jpath = f"/meshcat/uagrasp/robot/{robot.model.names[joint]}"
    rose = 0.0
    for g, trace in zip(contents.timeline["grasps"], lift_episode.traces):
        lift, outcome = g["lift"], trace.outcome
        assert outcome is not None and lift["path"] == node
        assert (lift["held"], lift["reason"]) == (outcome.lifted, outcome.lift.reason)
        assert g["sensed"] <= lift["start"] < lift["squeeze"] < lift["lift"] < lift["hold"] \
            < lift["reset"] < lift["back"] < g["update"] < g["still"] < g["end"]
        times = outcome.lift.times
        T = outcome.lift.object_transforms()
        D = T @ np.linalg.inv(T[0])
        assert lift["hold"] - lift["start"] == pytest.approx(
            recording.LIFT_TIME_SCALE * (times[-1] - times[0]), abs=2e-3)
        keys = [k for k in obj["position"]["keys"]
                if lift["start"] - 1e-6 <= k["time"] <= lift["hold"] + 1e-6]
        assert 5 <= len(keys) <= recording.MAX_FRAMES_PER_PHASE
        for key in keys:
            t = key["time"]
            ts = times[0] + (t - lift["start"]) / recording.LIFT_TIME_SCALE
            row = int(np.argmin(np.abs(times - ts)))
            assert abs(times[row] - ts) < 1e-3  # a key is a recorded state of MuJoCo's
            np.testing.assert_allclose(key["value"], D[row, :3, 3], atol=1e-5)
            np.testing.assert_allclose(_rotation_xyzw(_value(obj["quaternion"], t)),
                                       D[row, :3, :3], atol=1e-4)
            pin.forwardKinematics(robot.model, data, outcome.lift.q[row])
            np.testing.assert_allclose(_value(tracks[jpath]["position"], t),
                                       data.oMi[joint].translation, atol=1e-5)
        # At the end of the hold the object is where MuJoCo left it; the highest key puts
        # the object's origin at the lift's peak (within the keyframes' spacing).
        np.testing.assert_allclose(_value(obj["position"], lift["hold"]), D[-1, :3, 3],
                                   atol=1e-5)
        p0 = outcome.lift.object_pose[0, :3]
        heights = [(_rotation_xyzw(_value(obj["quaternion"], k["time"])) @ p0)[2]
                   + k["value"][2] - p0[2] for k in keys]
        rise = float(np.max(outcome.lift.object_pose[:, 2]) - p0[2])
        assert max(heights) == pytest.approx(rise, abs=5e-3)
        rose = max(rose, rise)
        # Shown only during the test, the resting truth hidden meanwhile.
        mid = 0.5 * (lift["start"] + lift["hold"])
        assert _visible(obj["visible"], mid) and not _visible(truth["visible"], mid)
        for t in (g["start"], g["sensed"] - 1e-3, lift["reset"], g["still"], g["end"]):
            assert not _visible(obj["visible"], t) and _visible(truth["visible"], t)
        # Then the robot is back at the loop's sensed configuration, as before the test.
        sensed = trace.closing[-1] if len(trace.closing) else trace.approach[-1]
        pin.forwardKinematics(robot.model, data, sensed)
        for t in (lift["back"], g["still"]):
            np.testing.assert_allclose(_value(tracks[jpath]["position"], t),
                                       data.oMi[joint].translation, atol=1e-5)
    assert rose > 0.05  # the run's second lift raised the object (then dropped it)
    assert "lift test, " in lift_recorded.read_text(encoding="utf-8")  # the overlay's label


def test_without_lift_tests_the_recording_has_no_lift(lift_episode: Episode,
                                                      robot: Robot) -> None:
    """The same run with its outcomes removed is recorded as recordings always were (the
    module's other tests check that layout): no lift node, no lift in the manifest or the
    overlay, the truth never animated, the update HOLD_UPDATE after sensing."""
    bare = dataclasses.replace(lift_episode, traces=[
        dataclasses.replace(t, outcome=None) for t in lift_episode.traces])
    page = recording.recording_html(bare, robot)
    contents = read_recording(page)
    assert not any(recording.LIFT_OBJECT in p for p in contents.objects())
    assert "/meshcat/uagrasp/truth" not in _tracks(contents)
    assert "lift test" not in page
    for g in contents.timeline["grasps"]:
        assert "lift" not in g
        assert g["update"] == recording.timeline._tick(g["sensed"] + recording.HOLD_UPDATE)
    assert all(w.lift is None for w in build_timeline(bare, robot).grasps)


def test_lift_picture_shows_the_object_where_the_test_left_it(lift_episode: Episode,
                                                              robot: Robot,
                                                              tmp_path: Path) -> None:
    def object_pixels(png: Path) -> np.ndarray:
        from PIL import Image

        a = np.asarray(Image.open(png).convert("RGB")).astype(int)
        r, g, b = a[..., 0], a[..., 1], a[..., 2]
        # The object: a darker grey than the table (TRUTH_COLOR shaded, at most 0x8C).
        return (np.abs(r - g) < 6) & (np.abs(g - b) < 6) & (r > 25) & (r < 150)

    path = recording.lift_picture(lift_episode, robot, tmp_path / "lift.png", grasp=2)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    counts = _colour_counts(path)
    assert counts["spread"] > 10 and counts["robot"] > 3000, counts
    dropped = object_pixels(path)
    assert dropped.sum() > 150
    # The same test with the object left where it stood: the object is drawn elsewhere.
    trace = lift_episode.traces[1]
    assert trace.outcome is not None
    lift = trace.outcome.lift
    still = dataclasses.replace(lift, object_pose=np.tile(lift.object_pose[:1],
                                                          (len(lift.times), 1)))
    unmoved = dataclasses.replace(lift_episode, traces=[
        lift_episode.traces[0], dataclasses.replace(
            trace, outcome=dataclasses.replace(trace.outcome, lift=still))])
    standing = object_pixels(recording.lift_picture(unmoved, robot, tmp_path / "s.png", 2))
    assert standing.sum() > 150
    assert np.sum(dropped & ~standing) > 50
    # Default: the first grasp that held, else the first tested (here none held: grasp 1).
    assert not any(t.outcome is not None and t.outcome.lifted for t in lift_episode.traces)
    first = recording.lift_picture(lift_episode, robot, tmp_path / "first.png")
    one = recording.lift_picture(lift_episode, robot, tmp_path / "one.png", grasp=1)
    assert first.read_bytes() == one.read_bytes()
    with pytest.raises(InputError, match="lift-tested grasps are 1, 2"):
        recording.lift_picture(lift_episode, robot, tmp_path / "x.png", grasp=5)
    bare = dataclasses.replace(lift_episode, traces=[
        dataclasses.replace(t, outcome=None) for t in lift_episode.traces])
    with pytest.raises(InputError, match="outcome.lift"):
        recording.lift_picture(bare, robot, tmp_path / "x.png")


@pytest.mark.browser
def test_lift_overlay_names_the_phase_in_a_real_browser(lift_recorded: Path,
                                                        tmp_path: Path) -> None:
    browser = _chromium()
    if browser is None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("CI=true but no chromium found: .ci/run installs Debian's chromium")
        pytest.skip("no chromium found: install Debian's chromium to run the browser test")
    lift = read_recording(lift_recorded).timeline["grasps"][1]["lift"]
    t = 0.5 * (lift["lift"] + lift["hold"])
    profile = tmp_path / "p"
    profile.mkdir()
    run = subprocess.run(
        [browser, "--headless", "--no-sandbox", "--enable-unsafe-swiftshader", "--disable-gpu",
         "--no-first-run", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", f"--user-data-dir={profile}", "--host-resolver-rules=MAP * ~NOTFOUND",
         "--window-size=640,360", "--virtual-time-budget=6000", "--dump-dom",
         f"{lift_recorded.as_uri()}#t={t}"],
        check=False, capture_output=True, timeout=120, env={**os.environ, "HOME": str(profile)})
    dom = run.stdout.decode(errors="replace")
    assert "grasp 2 of 2: lift test, hold" in dom, run.stderr.decode(errors="replace")[-2000:]
