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
  their traceback) are retried; results.csv is rewritten as each run finishes, and each grasp is
  appended to runs/<key>.grasps.jsonl as it happens (local runs);
- guarded against a dead worker (a signal, the out-of-memory killer, a segfault in C code):
  the local pool is rebuilt, the dead worker's run is retried once in a fresh process and then
  recorded as failed with the signal, and the sweep goes on (LocalPool, _completed_local);
- built in the worker from picklable inputs only: the worker rebuilds the Robot from its URDF
  (Pinocchio geometry does not travel), once per process.
"""

from __future__ import annotations

import datetime as _dt
import functools
import importlib
import importlib.metadata
import json
import multiprocessing
import shutil
import signal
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

from uagrasp.experiments.settings import Settings, validate_settings
from uagrasp.experiments.store import (
    TIMING_FIELDS,
    ExperimentStore,
    RunKey,
    config_digest,
    measurements_digest,
)
import uagrasp
from uagrasp.errors import InputError

BLAS_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
"""Thread-count variables set to 1 for every worker: the machine's cores go to processes."""

VERSION_PACKAGES = ("numpy", "scipy", "pin", "coal", "proxsuite", "trimesh", "meshcat",
                    "qpsolvers", "manifold3d", "scikit-image", "matplotlib", "tqdm", "dask",
                    "distributed", "example-robot-data", "uagrasp")
"""Distributions whose versions go into manifest.json (None when not installed)."""

DEFAULT_CONTROLLERS = ("naive", "explore")

MAX_SAMPLES = 100_000
"""Upper bound of a sweep's samples (100,000 samples x 2 controllers is months of CPU)."""
MAX_SEED = 2**63 - 1
"""Seeds are integers in 0..MAX_SEED (numpy's SeedSequence refuses negative entropy)."""

REPEATING_ERRORS = ("InputError", "ConfigError")
"""Errors of a run that a rerun repeats: the same inputs give the same error."""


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


def check_objects(settings: Settings, placement: bool = False) -> list[str]:
    """Load every object of settings.scene.objects once: unknown kinds, bad meshes and sizes
    outside the limits fail now; with ``placement``, also objects that cannot be placed on the
    table, within reach and clear of the robot's home posture (scenes.check_placement).
    Returns the notes of the meshes (repairs, decimation) for the caller to show."""
    from uagrasp.experiments.scenes import check_placement, object_shape

    notes: list[str] = []
    for spec in settings.scene.objects:
        shape = object_shape(spec, settings.scene.mesh_scale, settings.scene.repair_mesh)
        notes += getattr(shape, "notes", [])
    if placement:
        check_placement(settings.scene, home_robot(settings.robot.preset, settings.loop.home),
                        clearance=settings.loop.contact_tolerance)
    return notes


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


@functools.lru_cache(maxsize=4)
def home_robot(robot_name: str | None, home: str) -> Any:
    """The Robot standing at the loop's home posture ``home`` (loop.home), against which scenes
    are placed: the loop starts every grasp there (experiments.loop.home_posture)."""
    import numpy as np

    from uagrasp.experiments.loop import home_posture
    from uagrasp.robot.model import Robot

    robot = worker_robot(robot_name)
    q = home_posture(robot, home)
    if np.array_equal(q, robot.home):
        return robot
    return Robot(robot.urdf_path, hand=robot.hand, home=q)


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
    }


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

    episode = run_episode(task.settings, scene, task.controller, task.seed, robot=robot,
                          keep_traces=keep_traces, on_grasp=each)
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


class WorkerDied(Exception):
    """A run's worker process died (a signal, the out-of-memory killer, a crash in C code)."""


def _how_died(exitcode: int | None) -> str:
    if exitcode is None:
        return "it ended without an exit status"
    if exitcode < 0:
        try:
            return f"killed by signal {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"killed by signal {-exitcode}"
    return f"exit status {exitcode}"


class LocalPool:
    """A local process pool ('spawn' context, one BLAS thread per worker) that outlives a dead
    worker: :meth:`rebuild` replaces a pool broken by a worker's death, and
    :meth:`dead_runs` names the runs the dead pool's workers held.

    Each worker leaves ``running_dir/<pid>`` (the run's name) while it runs a task, so that
    after a break the parent knows which run a worker held and how that worker ended (its
    exit code: -9 for SIGKILL); the other workers of a broken pool are ended by the pool with
    SIGTERM, and their runs are not charged.
    """

    def __init__(self, workers: int, running_dir: str | Path):
        self.workers = int(workers)
        self.running_dir = Path(running_dir)
        self.pool: ProcessPoolExecutor | None = None
        self._procs: dict[int, Any] = {}
        self.rebuilds = 0
        self.start()

    def start(self) -> None:
        shutil.rmtree(self.running_dir, ignore_errors=True)
        self.running_dir.mkdir(parents=True, exist_ok=True)
        self._procs = {}
        self.pool = ProcessPoolExecutor(max_workers=self.workers,
                                        mp_context=multiprocessing.get_context("spawn"),
                                        initializer=init_worker)

    def submit(self, task: RunTask) -> Future:
        assert self.pool is not None
        future = self.pool.submit(_pool_task, task, str(self.running_dir))
        self.snapshot()
        return future

    def snapshot(self) -> None:
        """Remember the pool's worker processes (the pool forgets them when it breaks)."""
        self._procs.update(getattr(self.pool, "_processes", None) or {})

    def dead_runs(self) -> dict[str, int | None]:
        """{run name: exit code of the worker that held it} for the runs in flight when the
        pool broke."""
        out: dict[str, int | None] = {}
        for marker in self.running_dir.iterdir():
            try:
                pid, name = int(marker.name), marker.read_text().strip()
            except (OSError, ValueError):
                continue
            proc = self._procs.get(pid)
            if proc is not None:
                proc.join(timeout=10)
            out[name] = proc.exitcode if proc is not None else None
        return out

    def rebuild(self) -> None:
        self.shutdown()
        self.rebuilds += 1
        self.start()

    def shutdown(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
            self.pool = None
        shutil.rmtree(self.running_dir, ignore_errors=True)


@contextmanager
def open_executor(workers: int, scheduler: str | None = None, n_tasks: int | None = None,
                  running_dir: str | Path | None = None
                  ) -> Iterator[tuple[Executor | LocalPool | None, ExecutorInfo]]:
    """An executor for run_task, or None for in-process execution.

    - ``scheduler`` None: ``workers`` <= 1 -> None (in-process); else a :class:`LocalPool`
      (the BLAS variables are set to 1 in this process before spawning), whose workers mark
      their runs in ``running_dir`` (default: a temporary folder).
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
    tmp = None
    if running_dir is None:
        tmp = running_dir = tempfile.mkdtemp(prefix="uagrasp-running-")
    pool = LocalPool(n, running_dir)
    try:
        yield pool, ExecutorInfo("process-pool", n)
    finally:
        pool.shutdown()
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def _executor_error(task: RunTask, exc: BaseException) -> dict[str, Any]:
    return {"status": "error", "html": None,
            "record": error_record(task, exc, traceback.format_exc(), where="executor")}


def _completed(executor: Executor | LocalPool | None, tasks: Sequence[RunTask],
               on_episode: Callable[[RunKey, Any], None] | None = None,
               say: Callable[[str], None] | None = None,
               ) -> Iterator[tuple[RunTask, dict[str, Any]]]:
    """(task, payload) as tasks finish; failures of the executor itself become error payloads."""
    if executor is None:
        for task in tasks:
            yield task, run_task(task, on_episode)
        return
    if isinstance(executor, LocalPool):
        yield from _completed_local(executor, tasks, say or _warn)
        return
    futures: dict[Future, RunTask] = {executor.submit(run_task, t): t for t in tasks}
    try:
        for future in as_completed(futures):
            task = futures[future]
            try:
                payload = future.result()
            except Exception as exc:  # noqa: BLE001 - a lost Dask task, pickling
                payload = _executor_error(task, exc)
            yield task, payload
    finally:
        for future in futures:
            future.cancel()


def _warn(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


MAX_BLIND_REBUILDS = 3
"""Pool breaks in a row that no run can be blamed for (no worker held a run) before the runs
still to do are recorded as failed: a pool that cannot even start must not loop forever."""


def _completed_local(pool: LocalPool, tasks: Sequence[RunTask], say: Callable[[str], None]
                     ) -> Iterator[tuple[RunTask, dict[str, Any]]]:
    """The local pool's results as they finish; a dead worker costs at most the run it held.

    When a worker dies the pool breaks and every unfinished future fails. The run the dead
    worker held is retried once in a fresh pool, and recorded as failed (with how the worker
    ended) if its worker dies again; the runs of the other workers, which the broken pool ended
    itself, and the runs not yet started are resubmitted as they were.
    """
    pending = list(tasks)
    deaths: dict[RunKey, int] = {}
    blind = 0
    while pending:
        futures = {pool.submit(t): t for t in pending}
        pending, lost = [], []
        for future in as_completed(futures):
            task = futures[future]
            try:
                payload = future.result()
            except BrokenProcessPool:
                lost.append(task)
                continue
            except Exception as exc:  # noqa: BLE001 - pickling and other pool failures
                payload = _executor_error(task, exc)
            yield task, payload
        if not lost:
            break
        dead = pool.dead_runs()
        # The pool SIGTERMs its other workers after a death: those runs are not to blame.
        blamed = {n for n, code in dead.items() if code != -signal.SIGTERM} or set(dead)
        blind = 0 if blamed else blind + 1
        for task in lost:
            name = task.key.name
            if name in blamed:
                deaths[task.key] = deaths.get(task.key, 0) + 1
                how = _how_died(dead[name])
                if deaths[task.key] >= 2:
                    exc = WorkerDied(f"the worker process running {name} died twice ({how}), "
                                     f"on its first try and on its retry in a fresh process")
                    payload = {"status": "error", "html": None,
                               "record": {**error_record(task, exc, "", where="worker"),
                                          "exit": _how_died(dead[name])}}
                    yield task, payload
                    continue
                say(f"warning: the worker process running {name} died ({how}); retrying "
                    f"{name} once in a fresh process")
            elif blind > MAX_BLIND_REBUILDS:
                yield task, _executor_error(task, WorkerDied(
                    "the process pool broke repeatedly before any run started"))
                continue
            pending.append(task)
        pool.rebuild()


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
    repeating: list[RunKey] = field(default_factory=list)
    """The failed runs whose error repeats on a rerun (bad input, not bad luck)."""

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
              on_episode: Callable[[RunKey, Any], None] | None = None,
              overwrite: bool = False) -> SweepResult:
    """Run (or resume) the paired sweep into ``out`` and rebuild results.csv.

    Samples are first_sample .. first_sample + samples - 1; every sample runs every controller.
    Controller names are not validated here (see check_controllers): a run of an unknown
    controller fails inside its worker and is recorded as an error like any other failure.
    ``on_episode(key, episode)`` sees every finished Episode; it needs in-process execution.
    ``overwrite`` clears what an earlier experiment left in ``out`` (saying what) first.

    While it runs, the sweep holds the lock of ``out`` (store.ExperimentStore.lock); results.csv
    is rewritten as each run finishes, and each grasp is appended to
    runs/<key>.grasps.jsonl as it happens (local runs; Dask workers may be remote). A worker
    that dies costs at most the run it held (see _completed_local).

    Raises:
        InputError: samples or seed out of range, no controllers, an unwritable, locked or
            foreign output directory, --record without experiments.recording, or a Dask
            scheduler that cannot be reached; all before anything is written.
        KeyboardInterrupt: after recording what finished (rerun to resume).
    """
    if not 1 <= int(samples) <= MAX_SAMPLES:
        raise InputError(f"--samples: must be in 1..{MAX_SAMPLES}, got {samples}")
    if not 0 <= int(seed) <= MAX_SEED:
        raise InputError(f"--seed: must be in 0..{MAX_SEED}, got {seed}")
    validate_settings(settings)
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
    store.prepare(settings, seed, overwrite=overwrite)
    try:
        return _sweep(store, settings, samples=samples, controllers=controllers, seed=seed,
                      workers=workers, scheduler=scheduler, record=record, progress=progress,
                      command=command, first_sample=first_sample,
                      on_episode=on_episode)
    finally:
        store.close()


def _sweep(store: ExperimentStore, settings: Settings, *, samples: int,
           controllers: Sequence[str], seed: int, workers: int, scheduler: str | None,
           record: bool, progress: bool, command: Sequence[str] | None,
           first_sample: int, on_episode: Callable[[RunKey, Any], None] | None) -> SweepResult:
    from tqdm import tqdm

    out = store.root
    digest = config_digest(settings, seed)
    keys = [RunKey(s, c) for s in range(int(first_sample), int(first_sample) + int(samples))
            for c in controllers]
    todo = [k for k in keys if not store.is_finished(k, digest)
            or (record and not store.recording_path(k).is_file())]
    remote = bool(scheduler)  # a Dask worker may not see this machine's disk
    tasks = [RunTask(k.sample, k.controller, int(seed), settings, digest, record,
                     None if remote else str(store.grasp_log_path(k)))
             for k in todo]
    finished = {RunKey(int(r["sample"]), str(r["controller"])): r
                for r in store.run_records() if r.get("config_digest") == digest}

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
            with open_executor(workers, scheduler, len(tasks),
                               running_dir=store.root / ".running") as (executor, info):
                result.executor = manifest["executor"] = info.describe()
                for task, payload in _completed(executor, tasks, on_episode):
                    _store_payload(store, task, payload, result)
                    if payload.get("status") == "ok":
                        finished[task.key] = payload["record"]
                        # results.csv grows as runs finish: a sweep can be read while it runs.
                        store.write_results_of(finished.values())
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
        if payload.get("timing") is not None:
            store.write_timing(payload["timing"])
        store.write_run(record)  # last: a run counts as finished only with its recording
        result.finished += 1
    else:
        store.write_error(record)
        result.failed.append((task.key, f"{record['error']}: {record['message']}"))
        if record["error"] in REPEATING_ERRORS:
            result.repeating.append(task.key)


__all__ = [
    "DEFAULT_CONTROLLERS",
    "GraspLog",
    "LocalPool",
    "RunTask",
    "SweepResult",
    "WorkerDied",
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
    "timing_record",
    "worker_robot",
]
