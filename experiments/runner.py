"""The paired sweep of the paper's experiment (paper V): samples x controllers, resumable.

For every sample s in 0..N-1 and every controller c, one run = ``run_episode(settings,
sample_scene(settings.scene, s, seed), c, seed)``: both controllers of a sample see the same
scene, initial observation and random streams (paired). Runs are independent tasks:

- executed by ONE code path on any ``concurrent.futures.Executor``: a local process pool
  (default; 'spawn' context, one BLAS thread per worker) or a Dask cluster through
  ``client.get_executor()`` (``scheduler="local"`` or ``"tcp://host:port"``); ``workers`` <= 1
  without a scheduler runs in this process (for debugging);
- written by the parent, atomically, as each finishes (experiments.store), so a sweep can be
  killed at any time and rerun to resume; finished runs are skipped, failed runs (recorded with
  their traceback) are retried;
- built in the worker from picklable inputs only: the worker rebuilds the Robot from its URDF
  (Pinocchio geometry does not travel), once per process.
"""

from __future__ import annotations

import datetime as _dt
import functools
import importlib
import importlib.metadata
import multiprocessing
import os
import platform
import socket
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uagrasp.experiments.settings import Settings
from uagrasp.experiments.store import ExperimentStore, RunKey, config_digest, measurements_digest
import uagrasp
from uagrasp.errors import InputError

BLAS_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
"""Thread-count variables set to 1 for every worker: the machine's cores go to processes."""

VERSION_PACKAGES = ("numpy", "scipy", "pin", "coal", "proxsuite", "trimesh", "meshcat",
                    "qpsolvers", "manifold3d", "scikit-image", "matplotlib", "tqdm", "dask",
                    "distributed", "example-robot-data", "uagrasp")
"""Distributions whose versions go into manifest.json (None when not installed)."""

DEFAULT_CONTROLLERS = ("naive", "explore")


# --- validation ---------------------------------------------------------------------------
def check_controllers(controllers: Sequence[str]) -> tuple[str, ...]:
    """The controller names, validated against experiments.loop.CONTROLLERS (InputError)."""
    from uagrasp.experiments.loop import CONTROLLERS

    names = tuple(c.strip() for c in controllers if c.strip())
    if not names:
        raise InputError(f"--controllers: no controller given; controllers: {list(CONTROLLERS)}")
    unknown = [c for c in names if c not in CONTROLLERS]
    if unknown:
        raise InputError(f"--controllers: unknown controller(s) {unknown}; "
                         f"controllers: {list(CONTROLLERS)}")
    if len(set(names)) != len(names):
        raise InputError(f"--controllers: repeated controller in {list(names)}")
    return names


def check_objects(settings: Settings) -> None:
    """Load every object of settings.scene.objects once: unknown kinds and bad meshes fail now."""
    from uagrasp.experiments.scenes import object_shape

    for spec in settings.scene.objects:
        object_shape(spec, settings.scene.mesh_scale)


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


def init_worker() -> None:
    """Process-pool initializer (the env is also set in the parent before spawning)."""
    single_thread_env()


@functools.lru_cache(maxsize=4)
def worker_robot(robot: str | None = None) -> Any:
    """The Robot of this process, built once from a preset name or robot TOML file (None: the
    default, schunk_sdh); see ``uagrasp.robots``."""
    from uagrasp.robot.presets import load_robot

    return load_robot(robot)


@dataclass(frozen=True)
class RunTask:
    """Everything a worker needs for one run (picklable: settings are frozen dataclasses)."""

    sample: int
    controller: str
    seed: int
    settings: Settings
    digest: str
    record: bool = False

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


def episode_record(task: RunTask, episode: Any, started: str, elapsed: float,
                   cpu: float | None = None) -> dict[str, Any]:
    """The run record written to runs/<sample>_<controller>.json (elapsed, cpu: seconds of
    wall and of this process's CPU time for the whole run)."""
    return {
        "format": 1,
        "sample": task.sample,
        "controller": task.controller,
        "object": episode.scene.object_name,
        "seed": task.seed,
        "config_digest": task.digest,
        "n_grasps": len(episode.records),
        "stopped_early": bool(episode.stopped_early),
        "started": started,
        "elapsed": elapsed,
        "cpu": cpu,
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "records": [{k: _plain(v) for k, v in r.row().items()} for r in episode.records],
    }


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


def run_one(task: RunTask, keep_traces: bool = False, on_grasp: Any = None) -> tuple[Any, dict]:
    """Run one task in this process: (the Episode, its run record). Raises what the loop raises."""
    from uagrasp.experiments.loop import run_episode
    from uagrasp.experiments.scenes import sample_scene

    started, t0, c0 = _now(), time.perf_counter(), time.process_time()
    scene = sample_scene(task.settings.scene, task.sample, task.seed)
    robot = worker_robot(task.settings.robot.preset)
    episode = run_episode(task.settings, scene, task.controller, task.seed, robot=robot,
                          keep_traces=keep_traces, on_grasp=on_grasp)
    return episode, episode_record(task, episode, started, time.perf_counter() - t0,
                                   time.process_time() - c0)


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
        episode, record = run_one(task, keep_traces=task.record)
        object_name = record["object"]
    except Exception as exc:  # noqa: BLE001 - every failure of a run is recorded, not raised
        return {"status": "error", "html": None,
                "record": error_record(task, exc, traceback.format_exc(), object_name)}
    html = None
    if task.record:
        # Outside the run's failure capture: a recording that fails is logged by
        # write_recording_safely and costs only the HTML, never the run's records.
        recording = recording_module()
        with tempfile.TemporaryDirectory(prefix="uagrasp-rec-") as tmp:
            path = recording.write_recording_safely(episode, worker_robot(task.settings.robot.preset),
                                                    Path(tmp) / f"{task.key.name}.html",
                                                    title=recording_title(task, object_name))
            if path is not None:
                html = Path(path).read_bytes()  # bytes travel back: Dask workers may be remote
    if on_episode is not None:
        on_episode(task.key, episode)
    return {"status": "ok", "record": record, "html": html}


# --- executors ----------------------------------------------------------------------------
@dataclass
class ExecutorInfo:
    kind: str  # "in-process", "process-pool", "dask"
    workers: int
    address: str | None = None

    def describe(self) -> str:
        where = f" at {self.address}" if self.address else ""
        return f"{self.kind} ({self.workers} worker{'s' if self.workers != 1 else ''}){where}"


def check_scheduler(scheduler: str | None) -> Any:
    """The ``distributed`` module for a valid ``scheduler`` ("local" or "proto://host:port");
    None for no scheduler. InputError for a malformed address or a missing Dask."""
    if not scheduler:
        return None
    if scheduler != "local" and "://" not in scheduler:
        raise InputError(f"--scheduler {scheduler!r}: expected 'local' or an address such as "
                         f"tcp://host:8786")
    try:
        return importlib.import_module("distributed")
    except ImportError:
        raise InputError(f"--scheduler {scheduler}: Dask is not installed; install the extra "
                         f"with pip install 'uagrasp[dask]'") from None


def _dask_client(scheduler: str, workers: int) -> Any:
    distributed = check_scheduler(scheduler)
    if scheduler == "local":
        return distributed.Client(n_workers=max(1, workers), threads_per_worker=1,
                                  processes=True, dashboard_address=None)
    try:
        return distributed.Client(scheduler, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise InputError(f"--scheduler {scheduler}: cannot connect to the Dask scheduler "
                         f"({exc})") from None


@contextmanager
def open_executor(workers: int, scheduler: str | None = None,
                  n_tasks: int | None = None) -> Iterator[tuple[Executor | None, ExecutorInfo]]:
    """An executor for run_task, or None for in-process execution.

    - ``scheduler`` None: ``workers`` <= 1 -> None (in-process); else a ProcessPoolExecutor
      ('spawn' context; the BLAS variables are set to 1 in this process before spawning).
    - ``scheduler`` "local" or "tcp://host:port": a Dask client's concurrent.futures executor.
    """
    single_thread_env()  # inherited by pool processes and Dask nannies started from here
    if scheduler:
        client = _dask_client(scheduler, workers)
        try:
            n = len(client.scheduler_info().get("workers", {})) or max(1, workers)
            info = ExecutorInfo("dask", n, str(client.scheduler.address))
            executor = client.get_executor(pure=False)
            try:
                yield executor, info
            finally:
                executor.shutdown(wait=False)
        finally:
            client.close()
        return
    if workers <= 1:
        yield None, ExecutorInfo("in-process", 1)
        return
    n = workers if n_tasks is None else max(1, min(workers, n_tasks))
    pool = ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"),
                               initializer=init_worker)
    try:
        yield pool, ExecutorInfo("process-pool", n)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _completed(executor: Executor | None, tasks: Sequence[RunTask],
               on_episode: Callable[[RunKey, Any], None] | None = None,
               ) -> Iterator[tuple[RunTask, dict[str, Any]]]:
    """(task, payload) as tasks finish; failures of the executor itself become error payloads."""
    if executor is None:
        for task in tasks:
            yield task, run_task(task, on_episode)
        return
    futures: dict[Future, RunTask] = {executor.submit(run_task, t): t for t in tasks}
    try:
        for future in as_completed(futures):
            task = futures[future]
            try:
                payload = future.result()
            except Exception as exc:  # noqa: BLE001 - a dead worker, a lost Dask task, pickling
                hint = (" (a worker process died; rerun to retry)"
                        if isinstance(exc, BrokenProcessPool) else "")
                payload = {"status": "error", "html": None,
                           "record": error_record(task, exc, traceback.format_exc() + hint,
                                                  where="executor")}
            yield task, payload
    finally:
        for future in futures:
            future.cancel()


# --- the sweep ----------------------------------------------------------------------------
@dataclass
class SweepResult:
    """What a sweep did. ``failed``: (key, "Error: message") of the runs that raised."""

    out: Path
    total: int
    skipped: int
    finished: int
    failed: list[tuple[RunKey, str]] = field(default_factory=list)
    elapsed: float = 0.0
    executor: str = ""
    status: str = "complete"

    @property
    def ok(self) -> bool:
        return not self.failed and self.status == "complete"


def package_versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for name in VERSION_PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def source_checkout() -> Path | None:
    """The root of the uagrasp git checkout this code runs from, or None for an installed copy.

    An installed package (a wheel in site-packages) may sit inside some other repository, e.g. a
    user's project with a venv in it; its revision is not ours. So the root must be the folder
    that holds this package's own sources beside our pyproject.toml, and the top of a git work tree.
    """
    root = Path(__file__).resolve().parent.parent
    pyproject = root / "pyproject.toml"
    try:
        if not ((root / "experiments" / "runner.py").is_file() and (root / "uagrasp").is_dir()
                and 'name = "uagrasp"' in pyproject.read_text(encoding="utf-8")):
            return None
        top = subprocess.run(["git", "-C", str(root), "rev-parse", "--show-toplevel"],
                             capture_output=True, text=True, timeout=10, check=False)
    except (OSError, UnicodeDecodeError, subprocess.SubprocessError):
        return None
    if top.returncode != 0 or Path(top.stdout.strip()).resolve() != root:
        return None
    return root


def git_info() -> dict[str, Any] | None:
    """{"revision", "dirty"} of our own checkout when the code runs from one, else None."""
    root = source_checkout()
    if root is None:
        return None
    try:
        rev = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=10, check=False)
        if rev.returncode != 0:
            return None
        status = subprocess.run(["git", "-C", str(root), "status", "--porcelain",
                                 "--untracked-files=no"], capture_output=True, text=True,
                                timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return {"revision": rev.stdout.strip(), "dirty": bool(status.stdout.strip())}


def machine_info() -> dict[str, Any]:
    return {"platform": platform.platform(), "machine": platform.machine(),
            "processor": platform.processor(), "python": platform.python_version(),
            "host": socket.gethostname(), "cpu_count": os.cpu_count()}


def run_sweep(settings: Settings, out: str | Path, *, samples: int,
              controllers: Sequence[str] = DEFAULT_CONTROLLERS, seed: int = 0,
              workers: int | None = None, scheduler: str | None = None, record: bool = False,
              progress: bool = True, command: Sequence[str] | None = None,
              first_sample: int = 0,
              on_episode: Callable[[RunKey, Any], None] | None = None) -> SweepResult:
    """Run (or resume) the paired sweep into ``out`` and rebuild results.csv.

    Samples are first_sample .. first_sample + samples - 1; every sample runs every controller.
    Controller names are not validated here (see check_controllers): a run of an unknown
    controller fails inside its worker and is recorded as an error like any other failure.
    ``on_episode(key, episode)`` sees every finished Episode; it needs in-process execution.

    Raises:
        InputError: samples < 1, no controllers, an unwritable or foreign output directory,
            --record without experiments.recording, or a Dask scheduler that cannot be reached.
        KeyboardInterrupt: after recording what finished (rerun to resume).
    """
    from tqdm import tqdm

    if int(samples) < 1:
        raise InputError(f"--samples: must be >= 1, got {samples}")
    controllers = tuple(controllers)
    if not controllers:
        raise InputError("--controllers: no controller given")
    if record:
        recording_module()
    check_scheduler(scheduler)
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
    if on_episode is not None and (scheduler or workers > 1):
        raise InputError("on_episode needs in-process execution (workers <= 1, no scheduler)")
    store = ExperimentStore(out)
    store.prepare(settings, seed)
    digest = config_digest(settings, seed)
    keys = [RunKey(s, c) for s in range(int(first_sample), int(first_sample) + int(samples))
            for c in controllers]
    todo = [k for k in keys if not store.is_finished(k, digest)
            or (record and not store.recording_path(k).is_file())]
    tasks = [RunTask(k.sample, k.controller, int(seed), settings, digest, record)
             for k in todo]

    previous = store.read_manifest()
    history = list(previous.get("history", []))
    if previous.get("started"):
        history.append({k: previous.get(k) for k in ("command", "started", "finished",
                                                        "status", "executor", "runs")})
    manifest: dict[str, Any] = {
        "format": 1,
        "command": list(command) if command is not None else list(sys.argv),
        "cwd": os.getcwd(),
        "seed": int(seed),
        "samples": int(samples),
        "first_sample": int(first_sample),
        "controllers": list(controllers),
        "grasps": settings.loop.grasps,
        "robot": settings.robot.preset,
        "objects": list(settings.scene.objects),
        "config_digest": digest,
        "record": bool(record),
        "started": _now(),
        "finished": None,
        "status": "running",
        "executor": None,
        "runs": {"total": len(keys), "skipped": len(keys) - len(todo), "to_run": len(todo)},
        "uagrasp": uagrasp.__version__,
        "versions": package_versions(),
        "git": git_info(),
        "machine": machine_info(),
        "environment": {k: os.environ.get(k) for k in BLAS_ENV},
        "history": history,
    }
    store.write_manifest(manifest)

    result = SweepResult(Path(out), len(keys), len(keys) - len(todo), 0)
    t0 = time.perf_counter()
    bar = tqdm(total=len(keys), initial=len(keys) - len(todo), desc="runs", unit="run",
               disable=not progress, dynamic_ncols=True, file=sys.stderr)
    try:
        if tasks:
            with open_executor(workers, scheduler, len(tasks)) as (executor, info):
                result.executor = manifest["executor"] = info.describe()
                for task, payload in _completed(executor, tasks, on_episode):
                    _store_payload(store, task, payload, result)
                    bar.update(1)
                    if result.failed:
                        bar.set_postfix(failed=len(result.failed))
        else:
            result.executor = manifest["executor"] = "none (all runs finished before)"
    except KeyboardInterrupt:
        result.status = "interrupted"
        raise
    finally:
        bar.close()
        result.elapsed = time.perf_counter() - t0
        if result.status == "complete" and result.failed:
            result.status = "incomplete"
        store.write_results(digest)
        manifest.update({
            "finished": _now(), "status": result.status, "elapsed": result.elapsed,
            "runs": {**manifest["runs"], "finished": result.finished,
                     "failed": [k.name for k, _ in result.failed],
                     "records": len(store.run_records())},
            "measurements_sha256": measurements_digest(store.results_path),
        })
        store.write_manifest(manifest)
    return result


def _store_payload(store: ExperimentStore, task: RunTask, payload: dict[str, Any],
                   result: SweepResult) -> None:
    record = payload["record"]
    if payload.get("status") == "ok":
        if payload.get("html") is not None:
            store.write_recording(task.key, payload["html"])
        store.write_run(record)  # last: a run counts as finished only with its recording
        result.finished += 1
    else:
        store.write_error(record)
        result.failed.append((task.key, f"{record['error']}: {record['message']}"))


__all__ = [
    "DEFAULT_CONTROLLERS",
    "RunTask",
    "SweepResult",
    "check_controllers",
    "check_objects",
    "check_scheduler",
    "episode_record",
    "error_record",
    "git_info",
    "machine_info",
    "open_executor",
    "package_versions",
    "recording_module",
    "run_one",
    "run_sweep",
    "run_task",
    "worker_robot",
]
