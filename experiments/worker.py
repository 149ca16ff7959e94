"""The worker side of a sweep: one run from picklable inputs, and the records it writes.

A worker (this process, a local pool's, or a Dask worker) gets a :class:`RunTask`, rebuilds the
Robot from its URDF once per process (Pinocchio geometry does not travel), runs the episode and
returns its records (and its recording's bytes) to the parent, which writes them
(experiments.store). :func:`run_task` never raises for a failing run: the failure is recorded
with the traceback, formatted here where it still points into the loop.
"""

from __future__ import annotations

import datetime as _dt
import functools
import importlib
import json
import os
import socket
import tempfile
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uagrasp.errors import InputError
from uagrasp.experiments.settings import Settings
from uagrasp.experiments.store import TIMING_FIELDS, RunKey

BLAS_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
"""Thread-count variables set to 1 for every worker: the machine's cores go to processes."""


def recording_module() -> Any:
    """experiments.recording (meshcat recordings, Fig. 3 pictures), imported only when a
    recording is asked for (meshcat is slow to import); an InputError if it cannot be."""
    try:
        return importlib.import_module("uagrasp.experiments.recording")
    except ImportError as exc:
        raise InputError(f"recordings need experiments.recording, which does not import "
                         f"({exc}); run without --record (demo: --no-record)") from None

# --- the worker side ----------------------------------------------------------------------
def single_thread_env() -> None:
    """One BLAS/OpenMP thread: set before numpy loads in a child, or the children inherit it."""
    for name in BLAS_ENV:
        os.environ[name] = "1"


ORPHAN_POLL = 1.0
"""Seconds between a pool worker's checks that the sweep that started it still runs."""


def init_worker() -> None:
    """Process-pool initializer (the env is also set in the parent before spawning); the
    worker ends itself when its parent is gone (:func:`exit_with_parent`)."""
    single_thread_env()
    exit_with_parent()


def exit_with_parent(poll: float = ORPHAN_POLL) -> threading.Thread:
    """A daemon thread that ends this process when its parent dies. A sweep killed by a signal
    (SIGKILL, or SIGTERM from a scheduler) cannot shut its pool down, and the pool's workers
    would go on with their runs for nobody, holding the cores; the finished runs are on disk
    already (experiments.store), the unfinished ones run again when the same command is rerun."""
    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(poll)
            if os.getppid() != parent:
                os._exit(1)  # no cleanup to wait for: the parent that would read us is gone

    thread = threading.Thread(target=watch, name="uagrasp-exit-with-parent", daemon=True)
    thread.start()
    return thread


@functools.lru_cache(maxsize=4)
def worker_robot(robot: str | None = None) -> Any:
    """The Robot of this process, built once from a preset name or robot TOML file (None: the
    default, schunk_sdh); see ``uagrasp.robots``."""
    from uagrasp.robot.presets import load_robot

    return load_robot(robot)


@functools.lru_cache(maxsize=4)
def home_robot(robot_name: str | None, home: str) -> Any:
    """The Robot standing at the loop's home posture ``home`` (loop.home), against which scenes
    are placed: the loop starts every grasp there (robot.homes.robot_at_home)."""
    from uagrasp.robot.homes import robot_at_home

    return robot_at_home(worker_robot(robot_name), home)


@dataclass(frozen=True)
class RunTask:
    """Everything a worker needs for one run (picklable: settings are frozen dataclasses)."""

    sample: int
    controller: str
    seed: int
    settings: Settings
    digest: str
    record: bool = False
    grasp_log: str | None = None  # a JSON-lines file each grasp's record is appended to
    # The Controller object, for one registered in the parent (experiments.loop
    # .register_controller) that a fresh worker process would not know; None: by name.
    controller_spec: Any = None
    # The design (experiments.grasp_design): "loop" runs Algorithm 1 with ``controller``;
    # "grasp" runs the exploit experiment of one scene at ``explore_grasps`` (k), comparing
    # ``design_controllers`` (empty: its defaults).
    design: str = "loop"
    explore_grasps: tuple[int, ...] = ()
    design_controllers: tuple[str, ...] = ()

    @property
    def key(self) -> RunKey:
        return RunKey(self.sample, self.controller)


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _plain(value: Any) -> Any:
    """JSON-safe Python scalars (numpy scalars have .item())."""
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        try:
            return value.item()
        except (TypeError, ValueError):
            pass
    return value


def episode_record(task: RunTask, episode: Any) -> dict[str, Any]:
    """The run record written to runs/<sample>_<controller>.json: the results only, so that the
    same seed and settings give the same bytes (timings and host facts: :func:`timing_record`).
    """
    return {
        "format": 1,
        "sample": task.sample,
        "controller": task.controller,
        "object": episode.scene.object_name,
        "seed": task.seed,
        "config_digest": task.digest,
        "n_grasps": len(episode.records),
        "stopped_early": bool(episode.stopped_early),
        "records": [{k: _plain(v) for k, v in r.row().items() if k not in TIMING_FIELDS}
                    for r in episode.records],
        # The final belief's observations (world frame, m; unit outward normals), in the order
        # they were added: the initial one, then every grasp's. With the run's settings they
        # rebuild its final GPISP exactly (docs/paper/scripts/fill_probe.py reads them).
        **_final_observations(episode),
    }


def _final_observations(episode: Any) -> dict[str, Any]:
    import numpy as np  # not at import time: single_thread_env must run before numpy loads

    if episode.belief is None:
        return {}
    obs = episode.belief.observations
    return {"final_points": np.round(np.asarray(obs.points), 9).tolist(),
            "final_normals": np.round(np.asarray(obs.normals), 9).tolist()}


def timing_record(task: RunTask, episode: Any, started: str, elapsed: float,
                  cpu: float | None = None) -> dict[str, Any]:
    """What differs between two runs of one seed, written to runs/<key>.timing.json: the
    start time (UTC), elapsed wall and CPU seconds of the whole run, host, pid, and each
    grasp's phase times (seconds, store.TIMING_FIELDS)."""
    return {
        "format": 1,
        "sample": task.sample,
        "controller": task.controller,
        "config_digest": task.digest,
        "started": started,
        "elapsed": elapsed,
        "cpu": cpu,
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "records": [{"grasp": r.grasp, **{k: _plain(getattr(r, k)) for k in TIMING_FIELDS}}
                    for r in episode.records],
    }


class GraspLog:
    """Appends each grasp's record (results and timings) to a JSON-lines file as it happens,
    one fsynced line per grasp: a run killed or interrupted keeps the grasps it did.

    The file starts empty with each run (a resumed sweep redoes an unfinished run whole).
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.path.write_text("")
        self.count = 0

    def __call__(self, record: Any) -> None:
        line = json.dumps({k: _plain(v) for k, v in record.row().items()}, allow_nan=True)
        with open(self.path, "a", encoding="utf-8") as f:
            f.write(line + "\n")
            f.flush()
            os.fsync(f.fileno())
        self.count += 1


def error_record(task: RunTask, exc: BaseException, tb: str, object_name: str | None = None,
                 where: str = "worker") -> dict[str, Any]:
    """The record written to runs/<sample>_<controller>.error.json."""
    return {
        "format": 1,
        "sample": task.sample,
        "controller": task.controller,
        "object": object_name,
        "seed": task.seed,
        "config_digest": task.digest,
        "error": type(exc).__name__,
        "message": str(exc),
        "traceback": tb,
        "where": where,
        "time": _now(),
        "host": socket.gethostname(),
        "pid": os.getpid(),
    }


def run_one(task: RunTask, keep_traces: bool = False, on_grasp: Any = None
            ) -> tuple[Any, dict, dict]:
    """Run one task in this process: (the Episode, its run record, its timing record).
    Each grasp is appended to ``task.grasp_log`` (when set) before ``on_grasp`` sees it.
    Raises what the loop raises."""
    from uagrasp.experiments.loop import run_episode
    from uagrasp.experiments.scenes import sample_scene

    if task.design == "grasp":
        from uagrasp.experiments.grasp_design import run_design_task

        return run_design_task(task)

    started, t0, c0 = _now(), time.perf_counter(), time.process_time()
    robot = worker_robot(task.settings.robot.preset)
    scene = sample_scene(task.settings.scene, task.sample, task.seed,
                         robot=home_robot(task.settings.robot.preset, task.settings.loop.home),
                         clearance=task.settings.loop.contact_tolerance)
    log = GraspLog(task.grasp_log) if task.grasp_log else None

    def each(record: Any) -> None:
        if log is not None:
            log(record)
        if on_grasp is not None:
            on_grasp(record)

    episode = run_episode(task.settings, scene, task.controller_spec or task.controller,
                          task.seed, robot=robot, keep_traces=keep_traces, on_grasp=each)
    return (episode, episode_record(task, episode),
            timing_record(task, episode, started, time.perf_counter() - t0,
                          time.process_time() - c0))


def recording_title(task: RunTask, object_name: str) -> str:
    return f"sample {task.sample} ({object_name}), {task.controller}, seed {task.seed}"


def run_task(task: RunTask, on_episode: Callable[[RunKey, Any], None] | None = None
             ) -> dict[str, Any]:
    """The worker function: never raises for a failing run, returns {"status", "record", "html"}.

    The traceback is formatted here, in the worker, where it still points into the loop.
    ``on_episode(key, episode)`` (in-process only) is called after a successful run, outside
    the failure capture: its errors are the caller's.
    """
    object_name = None
    try:
        episode, record, timing = run_one(task, keep_traces=task.record)
        object_name = record["object"]
    except Exception as exc:
        return {"status": "error", "html": None,
                "record": error_record(task, exc, traceback.format_exc(), object_name)}
    html = None
    if task.record:
        # Outside the run's failure capture: a recording that fails is logged by
        # write_recording_safely and costs only the HTML, never the run's records.
        recording = recording_module()
        with tempfile.TemporaryDirectory(prefix="uagrasp-rec-") as tmp:
            robot = worker_robot(task.settings.robot.preset)
            path = recording.write_recording_safely(episode, robot,
                                                    Path(tmp) / f"{task.key.name}.html",
                                                    title=recording_title(task, object_name))
            if path is not None:
                html = Path(path).read_bytes()  # bytes travel back: Dask workers may be remote
    if on_episode is not None:
        on_episode(task.key, episode)
    return {"status": "ok", "record": record, "timing": timing, "html": html}


def _pool_task(task: RunTask, running_dir: str) -> dict[str, Any]:
    """run_task in a local pool worker, leaving ``running_dir/<pid>`` (the run's name) while it
    runs: if the worker dies, the parent knows which run it held (see _completed_local)."""
    marker = Path(running_dir) / str(os.getpid())
    marker.write_text(task.key.name)
    try:
        return run_task(task)
    finally:
        marker.unlink(missing_ok=True)
