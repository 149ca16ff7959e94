"""Issue 13: bad input refused before any work, crashes cost one run at most, nothing exposed
to the network. Every test runs the real components (robot, loop, process pool, meshcat)."""

from __future__ import annotations

import fcntl
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
from experiment_helpers import CONTROLLERS, SAMPLES, tiny_cli, tiny_settings

from uagrasp.errors import ConfigError, InputError
from uagrasp.experiments.cli import main
from uagrasp.experiments.runner import run_sweep
from uagrasp.experiments.settings import RULES, Settings, load_settings, rule_for
from uagrasp.experiments.store import LOCK_NAME, ExperimentStore, RunKey


@pytest.fixture(scope="module")
def robot():
    from uagrasp.experiments.runner import worker_robot

    return worker_robot(None)


def _cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


# --- 1. the viewer listens on the loopback interface only -------------------------------
def test_live_viewer_listens_on_loopback_only() -> None:
    psutil = pytest.importorskip("psutil")
    from uagrasp.experiments.recording import LiveViewer

    with LiveViewer(port=0) as viewer:
        viewer.start()
        server = psutil.Process(viewer.server_pid)
        listening = [c for c in server.net_connections(kind="inet")
                     if c.status == psutil.CONN_LISTEN]
        ours = [c for c in psutil.Process().net_connections(kind="inet")
                if c.status == psutil.CONN_LISTEN]
    ports = {c.laddr.port for c in listening}
    assert {viewer.port, viewer.zmq_port} <= ports  # the web page and the zmq command socket
    for c in listening + ours:
        assert c.laddr.ip in ("127.0.0.1", "::1"), f"listening on {c.laddr.ip}:{c.laddr.port}"


# --- 2, 8. every key has one rule, checked before anything is written ---------------------
BAD_VALUES = [
    ("belief.length_scale=0", "belief.length_scale: must be in (0, 10]"),
    ("belief.length_scale=-0.1", "belief.length_scale: must be in (0, 10]"),
    ("belief.signal_std=0", "belief.signal_std: must be in (0, 1000]"),
    ("planner.c_w=0", "planner.c_w: must be finite and > 0"),
    ("planner.c_w=-1", "planner.c_w: must be finite and > 0"),
    ("loop.max_iterations=0", "loop.max_iterations: must be in [1, 1000]"),
    ("loop.backend=osqpp", "loop.backend: must be an installed QP backend"),
    ("loop.grasps=1000000000000000000000", "loop.grasps: must be in [1, 10000]"),
    ("metrics.resolution=100000", "metrics.resolution: must be in [8, 256]"),
]


@pytest.mark.parametrize("override, message", BAD_VALUES)
def test_bad_value_refused_before_any_file(override: str, message: str, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "P3"
    code, _, err = _cli(capsys, "experiment", "--samples", "3", "--grasps", "2", "--out",
                        str(out), "--no-progress", "--set", override)
    assert code == 2 and err.startswith(f"error: {message}") and len(err.splitlines()) == 1
    assert "retry" not in err and "Traceback" not in err
    assert not out.exists()


def test_one_rule_per_key_for_every_setting() -> None:
    """Every key of Settings has exactly one rule, and the defaults meet all of them."""
    for section, values in Settings().to_dict().items():
        for key in values:
            rule_for(f"{section}.{key}")  # ConfigError for a key without a rule
    assert all(k.split(".", 1)[0] in Settings().to_dict() for k in RULES)
    load_settings()  # the defaults are valid


def test_seed_out_of_range_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["run", "--seed", "-1"])
    assert exc.value.code == 2
    assert "argument --seed: must be >= 0, got -1" in capsys.readouterr().err
    with pytest.raises(InputError, match="--seed"):
        run_sweep(tiny_settings(), tmp_path / "s", samples=1, seed=-1, workers=0,
                  progress=False)
    assert not (tmp_path / "s").exists()


def test_non_utf8_config_is_a_clear_error(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "bad.toml"
    config.write_bytes(b"[loop]\ngrasps = 2 # \xff\xfe\n")
    code, _, err = _cli(capsys, "run", "--config", str(config))
    assert code == 2
    assert err.startswith(f"error: config file {config}: not UTF-8 text (byte 0xff")
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_settings(config)


def test_unwritable_output_refused_before_the_run(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "runs").write_text("a file where runs/ must go")  # unwritable for root as well
    t0 = time.process_time()
    code, stdout, err = _cli(capsys, "run", "--out", str(out), *tiny_cli())
    assert code == 2 and err.startswith(f"error: output directory {out / 'runs'} exists and "
                                        f"is not a directory")
    assert "grasp" not in stdout  # refused before the first grasp
    assert not (out / "config.toml").exists()
    assert time.process_time() - t0 < 30  # (loose: no run was computed)


# --- 4, 5. objects of the wrong size, tall objects ------------------------------------------
def _box_file(tmp_path: Path, name: str, extents: tuple[float, float, float]) -> str:
    path = tmp_path / name
    trimesh.creation.box(extents=extents).export(path)
    return str(path)


def test_object_in_millimetres_gets_the_scale_hint(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    mm = _box_file(tmp_path, "box_mm.stl", (100, 50, 60))
    code, _, err = _cli(capsys, "run", "--grasps", "2", "--object", mm)
    assert code == 2 and err.startswith(f"error: object {mm}: size 100 x 50 x 60 m")
    assert "--set scene.mesh_scale=0.001" in err
    code, _, err = _cli(capsys, "objects", "--object", mm)
    assert code == 2 and "--set scene.mesh_scale=0.001" in err
    code, out, _ = _cli(capsys, "objects", "--object", mm, "--mesh-scale", "0.001")
    assert code == 0 and "extents 0.100 x 0.050 x 0.060 m" in out


@pytest.mark.parametrize("extents", [(2.0, 2.0, 2.0), (0.001, 0.001, 0.001)])
def test_objects_too_big_or_too_small_are_refused(extents: tuple[float, float, float],
                                                  tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    path = _box_file(tmp_path, "box.stl", extents)
    code, _, err = _cli(capsys, "run", "--grasps", "2", "--object", path)
    assert code == 2 and "outside the limits: every side must be 0.01 to 0.4 m" in err
    assert "--set scene.mesh_scale" not in err  # no unit fits: no hint


def test_tall_object_is_placed_clear_of_the_robot(robot) -> None:
    """An upright 0.19 m column used to intersect the robot's home posture (the URDF's, the
    ``robot`` fixture's) in 12-13 of 30 scenes: now every scene places it clear of the robot
    (World refuses any other)."""
    import uagrasp.experiments.scenes as scenes
    from uagrasp.experiments.scenes import HOME_CLEARANCE, sample_scene
    from uagrasp.robot.proximity import ProximityModel
    from uagrasp.robot.sim import World
    from uagrasp.robot.world import Cylinder

    scenes.BUILTIN_OBJECTS["column"] = Cylinder(radius=0.02, height=0.19)
    try:
        settings = load_settings(None, ["scene.objects=[column]"]).scene
        moved = 0
        for s in range(30):
            free = sample_scene(settings, s, 0)
            scene = sample_scene(settings, s, 0, robot=robot)
            World(robot, scene.true_object, scene.table)  # raises on an intersection
            d = ProximityModel(robot, [scene.true_object]).distances(robot.home)
            assert d.min() > HOME_CLEARANCE
            moved += not np.allclose(free.true_object.pose, scene.true_object.pose)
        assert moved >= 1  # some first draws touched the robot and were drawn again
    finally:
        del scenes.BUILTIN_OBJECTS["column"]


def test_object_touching_the_robot_everywhere_is_refused_up_front(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    column = tmp_path / "column.stl"
    trimesh.creation.cylinder(radius=0.02, height=0.39).export(column)
    # A region under the arm hanging at home: nowhere clear of it.
    code, _, err = _cli(capsys, "run", "--grasps", "2", "--object", str(column),
                        "--set", "scene.y_range=[-0.52,-0.50]",
                        "--set", "scene.x_range=[-0.07,-0.05]",
                        "--set", "loop.home=urdf")
    assert code == 2, err
    assert err.startswith(f"error: object {column} (height 0.390 m) touches the robot's home "
                          f"posture wherever it is placed")


def test_placement_region_off_the_table_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = _cli(capsys, "run", "--grasps", "2", "--set", "scene.x_range=[0.5,0.9]")
    assert code == 2 and "must rest on the table" in err and "narrow the ranges" in err


# --- 6. --repair-mesh ---------------------------------------------------------------------
def _nearly_closed(tmp_path: Path) -> Path:
    """A sphere with three zero-area sliver faces (two corners at one point), as scans have."""
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.04)
    faces = np.vstack([m.faces, [[0, 0, 1], [2, 3, 3], [5, 5, 7]]])
    path = tmp_path / "scan.ply"
    trimesh.Trimesh(m.vertices, faces, process=False).export(path)
    return path


def test_repair_mesh_makes_a_nearly_closed_mesh_usable(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    path = _nearly_closed(tmp_path)
    code, _, err = _cli(capsys, "objects", "--object", str(path))
    assert code == 2 and "not a closed surface" in err and "--repair-mesh" in err
    code, out, _ = _cli(capsys, "objects", "--object", str(path), "--repair-mesh")
    assert code == 0
    assert f"note: mesh {path} repaired: dropped 3 degenerate faces" in out
    assert f"{path}: OK" in out
    settings = load_settings(None, [f"scene.objects=[{path}]", "scene.repair_mesh=true"])
    assert settings.scene.repair_mesh


# --- 7. huge meshes: decimated collision copy, broad phase ---------------------------------
def test_large_mesh_simulated_on_a_closed_decimated_copy() -> None:
    from uagrasp.robot.world import MeshShape

    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.05)  # 20,480 faces
    shape = MeshShape(sphere, "sphere", face_limit=5000)
    assert shape.collision_faces <= 5000 and len(shape.mesh().faces) == 20480  # metrics: all
    assert shape._collision.is_watertight and shape._collision.is_winding_consistent
    assert "decimated closed copy" in shape.notes[0]
    assert abs(shape.volume - sphere.volume) < 1e-12  # the original's volume


def test_broad_phase_is_a_lower_bound_and_exact_near(robot) -> None:
    """Beyond BROAD_PHASE_MARGIN the hull's distance (never more than the mesh's); within it
    the exact BVH distance, so contacts are decided on the mesh itself."""
    import uagrasp.robot.proximity as proximity
    from uagrasp.robot.world import MeshShape, WorldObject, pose

    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.03)
    obj = WorldObject("object", MeshShape(mesh), pose((0.0, -0.8, 0.85)))
    fast = proximity.ProximityModel(robot, [obj])
    exact = proximity.ProximityModel(robot, [obj])
    exact._exact = exact._exact[:0]  # every pair exact
    for i in range(len(fast.pairs)):
        exact.data.activeCollisionPairs[i] = True
    rng = np.random.default_rng(3)
    near = 0
    for _ in range(30):
        q = robot.random_q(rng)
        a, b = fast.distances(q), exact.distances(q)
        assert np.all(a <= b + 1e-9)
        close = b < fast.broad_phase_margin - 1e-3
        near += int(close.sum())
        np.testing.assert_allclose(a[close], b[close], atol=1e-9)
    assert fast.distances(robot.home).shape == (fast.size,)


# --- 9. a dead worker costs at most its run ------------------------------------------------
def _killer(out: Path, victim: str, times: int, stop: threading.Event, killed: list[int]) -> None:
    """Kill (SIGKILL) each worker that starts run ``victim``, ``times`` times."""
    running = out / ".running"
    seen: set[int] = set()
    while not stop.is_set() and len(killed) < times:
        for marker in list(running.glob("*")) if running.is_dir() else []:
            try:
                pid, name = int(marker.name), marker.read_text().strip()
            except (OSError, ValueError):
                continue
            if name == victim and pid not in seen:
                seen.add(pid)
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
        time.sleep(0.01)


def test_sigkilled_worker_costs_only_its_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                             ) -> None:
    out = tmp_path / "sweep"
    stop, killed = threading.Event(), []
    thread = threading.Thread(target=_killer, args=(out, "1_naive", 2, stop, killed))
    thread.start()
    try:
        result = run_sweep(tiny_settings(), out, samples=3, controllers=["naive"], seed=0,
                           workers=2, progress=False)
    finally:
        stop.set()
        thread.join()
    assert len(killed) == 2  # the first try and the retry in a fresh process
    assert result.finished == 2 and [k.name for k, _ in result.failed] == ["1_naive"]
    err = json.loads((out / "runs" / "1_naive.error.json").read_text())
    assert err["error"] == "WorkerDied" and "SIGKILL" in err["message"]
    assert err["exit"] == "killed by signal SIGKILL"
    assert "retrying 1_naive once in a fresh process" in capsys.readouterr().err
    store = ExperimentStore(out)
    assert store.read_run(RunKey(0, "naive")) and store.read_run(RunKey(2, "naive"))


# --- 10. interruptions keep the grasps; results.csv grows ---------------------------------
def test_interrupted_run_keeps_its_grasps(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    """Ctrl-C (SIGINT) after the second grasp of `run`: the grasps are on disk, and one line
    says what was kept."""
    out = tmp_path / "run"
    # 200 grasps: the run must still be going when the signal lands, however fast this machine
    # is (with 6, a fast moment finished the run between the poll and the signal).
    cmd = [sys.executable, "-m", "uagrasp", "run", "--out", str(out), *tiny_cli(200)]
    # A shell runs background jobs with SIGINT ignored, and the child would inherit that (a
    # CI started with `&`): give it the default disposition, as a terminal's Ctrl-C finds it.
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    log = out / "runs" / "0_explore.grasps.jsonl"
    try:
        while proc.poll() is None:
            if log.is_file() and len(log.read_text().splitlines()) >= 2:
                proc.send_signal(signal.SIGINT)
                break
            time.sleep(0.02)
        _, stderr = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 130, stderr
    lines = log.read_text().splitlines()
    assert 2 <= len(lines) < 200
    assert [json.loads(line)["grasp"] for line in lines] == list(range(1, len(lines) + 1))
    assert stderr.strip().splitlines()[-1] == (
        f"interrupted: kept 0 finished runs and {len(lines)} grasp"
        f"{'s' if len(lines) != 1 else ''} of 1 unfinished run (runs/*.grasps.jsonl) in {out}; "
        f"rerun the same command to resume")
    assert "Traceback" not in stderr


def test_results_csv_grows_as_runs_finish(tmp_path: Path) -> None:
    out = tmp_path / "grow"
    sizes: list[int] = []

    def look(key, episode) -> None:
        path = out / "results.csv"
        sizes.append(len(path.read_text().splitlines()) if path.is_file() else 0)

    result = run_sweep(tiny_settings(), out, samples=3, controllers=["naive"], seed=0,
                       workers=0, progress=False, on_episode=look)
    assert result.ok
    # on_episode runs inside the worker function, before the parent writes that run: so the
    # file holds the runs before it (header + 2 grasps per run).
    assert sizes == [0, 3, 5]
    assert len((out / "results.csv").read_text().splitlines()) == 7


# --- 11. one sweep per folder --------------------------------------------------------------
def test_second_sweep_into_a_locked_folder_exits_2_naming_the_pid(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "locked"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", (
        "import fcntl, os, sys, time\n"
        f"fd = os.open({str(out / LOCK_NAME)!r}, os.O_RDWR | os.O_CREAT)\n"
        "fcntl.flock(fd, fcntl.LOCK_EX)\n"
        "os.write(fd, f'{os.getpid()}\\n'.encode())\n"
        "print('locked', flush=True)\n"
        "sys.stdin.read()\n")], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        code, _, err = _cli(capsys, "experiment", "--samples", "1", "--out", str(out),
                            "--no-progress", *tiny_cli())
        assert code == 2
        assert err == (f"error: output directory {out} is in use by another uagrasp run "
                       f"(pid {holder.pid}); wait for it to end, or use another --out\n")
        assert not (out / "config.toml").exists()
    finally:
        holder.communicate("")
    # The holder is gone (as a killed sweep would be): its lock is taken over, and said so.
    result = run_sweep(tiny_settings(), out, samples=1, controllers=["naive"], workers=0,
                       progress=False)
    assert result.ok
    assert f"took over the lock of {out} left by pid {holder.pid}" in capsys.readouterr().err
    fd = os.open(out / LOCK_NAME, os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # released at the end of the sweep
    finally:
        os.close(fd)


# --- 12. --overwrite ------------------------------------------------------------------------
def test_overwrite_clears_an_experiment_with_other_settings(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "demo-output"
    assert run_sweep(tiny_settings(), out, samples=1, controllers=["naive"], workers=0,
                     progress=False).ok
    (out / "notes.txt").write_text("the user's own file")
    code, _, err = _cli(capsys, "experiment", "--samples", "1", "--controllers", "naive",
                        "--out", str(out), "--no-progress", "--no-report", *tiny_cli(3))
    assert code == 2 and "--overwrite" in err and str(out) in err
    code, _, err = _cli(capsys, "experiment", "--samples", "1", "--controllers", "naive",
                        "--out", str(out), "--no-progress", "--no-report", "--overwrite",
                        *tiny_cli(3))
    assert code == 0
    assert "--overwrite: removed config.toml, manifest.json, runs/" in err
    assert (out / "notes.txt").read_text() == "the user's own file"  # only ours is removed
    assert load_settings(out / "config.toml").loop.grasps == 3


# --- 13. results byte-identical for the same seed ----------------------------------------
def test_same_sweep_twice_gives_the_same_bytes(reference_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "again"
    assert run_sweep(tiny_settings(), out, samples=SAMPLES, controllers=CONTROLLERS, seed=0,
                     workers=2, progress=False).ok
    files = ["results.csv", *(f"runs/{s}_{c}.json" for s in range(SAMPLES) for c in CONTROLLERS)]
    for name in files:
        assert (out / name).read_bytes() == (reference_dir / name).read_bytes(), name
    timing = json.loads((out / "runs" / "0_naive.timing.json").read_text())
    assert {"started", "elapsed", "host", "pid"} <= set(timing)
    from uagrasp.experiments.record import TIMING_FIELDS

    assert (out / "timings.csv").read_text().splitlines()[0] == \
        "sample,controller,grasp," + ",".join(TIMING_FIELDS)
    assert TIMING_FIELDS[:5] == ("t_plan", "t_play", "t_close", "t_update", "t_metrics")



def test_recording_ids_are_deterministic(robot) -> None:
    """meshcat's time-based object ids are numbered: the same run records to the same bytes."""
    from uagrasp.experiments.loop import run_episode
    from uagrasp.experiments.recording import recording_html
    from uagrasp.experiments.scenes import sample_scene

    settings = tiny_settings()
    episode = run_episode(settings, sample_scene(settings.scene, 0, 0), "naive", 0, robot=robot,
                          keep_traces=True)
    first, second = recording_html(episode, robot), recording_html(episode, robot)
    assert first == second
    import uuid

    import meshcat.geometry as mg

    assert mg.uuid is uuid  # meshcat is left as it was


# --- 14. reports: panels for what was run, no warnings, a legend ---------------------------
def test_single_controller_report_has_no_empty_panels_and_no_warnings(
        tmp_path: Path, recwarn: pytest.WarningsRecorder) -> None:
    import warnings

    from uagrasp.experiments.report import make_report

    out = tmp_path / "single"
    assert run_sweep(tiny_settings(), out, samples=1, controllers=["explore"], workers=0,
                     progress=False).ok
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any matplotlib warning fails the test
        report = make_report(out)
    assert "c" not in report.figures and "d" not in report.figures
    assert not list((out / "figures").glob("fig4c*")) and not list((out / "figures").glob("fig4d*"))
    assert (out / "figures" / "fig4.png").is_file()


def test_fig3_picture_has_a_legend(robot) -> None:
    from uagrasp.experiments.loop import run_episode
    from uagrasp.experiments.recording import fig3_figure
    from uagrasp.experiments.scenes import sample_scene

    settings = tiny_settings()
    episode = run_episode(settings, sample_scene(settings.scene, 0, 0), "explore", 0,
                          robot=robot, keep_traces=True)
    fig = fig3_figure(episode, resolution=12)
    (legend,) = fig.legends
    labels = [t.get_text() for t in legend.get_texts()]
    assert labels[:3] == ["true object", "belief (zero level set)",
                          "contacts (and the initial observation)"]


def _running(pid: int) -> bool:
    """Whether ``pid`` runs: an ended orphan stays a zombie until its new parent reaps it
    (a container's init may never), and a zombie runs no more."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    except OSError:  # no /proc: ask the kernel
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        return True
    return state not in ("Z", "X")


def test_pool_workers_end_with_a_killed_sweep(tmp_path: Path) -> None:
    """A sweep killed by SIGKILL cannot shut its pool down: the workers end themselves
    (worker.exit_with_parent) instead of holding the cores for nobody."""
    script = tmp_path / "sweep.py"
    script.write_text(
        "import multiprocessing as mp, os, sys, time\n"
        "from concurrent.futures import ProcessPoolExecutor\n"
        "from uagrasp.experiments.worker import init_worker\n"
        "if __name__ == '__main__':\n"
        "    pool = ProcessPoolExecutor(1, mp_context=mp.get_context('spawn'),\n"
        "                               initializer=init_worker)\n"
        "    print(pool.submit(os.getpid).result(), flush=True)\n"
        "    time.sleep(60)\n")
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        worker = int(parent.stdout.readline())
        os.kill(worker, 0)  # alive while its parent is
        parent.kill()
        parent.wait(10)
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and _running(worker):
            time.sleep(0.2)
        if _running(worker):
            os.kill(worker, signal.SIGKILL)
            pytest.fail(f"pool worker {worker} outlived its killed sweep by 15 s")
    finally:
        parent.kill()
