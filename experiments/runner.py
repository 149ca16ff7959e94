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

import errno
import importlib
import importlib.metadata
import os
import platform
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import uagrasp
from uagrasp.errors import DiskFull, ExecutorLost, InputError
from uagrasp.experiments.executors import (
    ExecutorInfo,
    LocalPool,
    WorkerDied,
    _completed,
    check_scheduler,
    open_executor,
)
from uagrasp.experiments.settings import Settings, validate_settings
from uagrasp.experiments.store import (
    GRASP_RESULTS,
    MAX_SAMPLES,
    MAX_SEED,
    ExperimentStore,
    RunKey,
    config_digest,
    measurements_digest,
)
from uagrasp.experiments.worker import (
    BLAS_ENV,
    GraspLog,
    RunTask,
    _now,
    episode_record,
    error_record,
    home_robot,
    init_worker,
    recording_module,
    recording_title,
    run_one,
    run_task,
    single_thread_env,
    timing_record,
    worker_robot,
)

VERSION_PACKAGES = ("numpy", "scipy", "pin", "coal", "proxsuite", "trimesh", "meshcat",
                    "qpsolvers", "manifold3d", "scikit-image", "matplotlib", "tqdm", "dask",
                    "distributed", "example-robot-data", "uagrasp")
"""Distributions whose versions go into manifest.json (None when not installed)."""

DEFAULT_CONTROLLERS = ("naive", "explore")


REPEATING_ERRORS = ("InputError", "ConfigError")
"""Errors of a run that a rerun repeats: the same inputs give the same error."""

DISK_FULL_ERRNOS = (f"[Errno {errno.ENOSPC}]", f"[Errno {errno.EDQUOT}]")
"""How a run's OSError message starts when its disk was full (ENOSPC, EDQUOT)."""


# --- validation ---------------------------------------------------------------------------
def check_controllers(controllers: Sequence[str]) -> tuple[str, ...]:
    """The controller names, validated against experiments.loop.controller_names() (the
    built-in and the registered controllers; InputError)."""
    from uagrasp.experiments.loop import controller_names

    known = list(controller_names())
    names = tuple(c.strip() for c in controllers if c.strip())
    if not names:
        raise InputError(f"--controllers: no controller given; controllers: {known}")
    unknown = [c for c in names if c not in known]
    if unknown:
        raise InputError(f"--controllers: unknown controller(s) {unknown}; controllers: {known}")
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
        robot = home_robot(settings.robot.preset, settings.loop.home)
        check_placement(settings.scene, robot, clearance=settings.loop.contact_tolerance)
        from uagrasp.robot.tactile import Skin

        Skin(robot, settings.sensing.model)  # sensing.model's links, or the robot's pads
    return notes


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
    # uagrasp.__version__ is where the version is set; an editable install's metadata keeps
    # the version it was installed at
    out["uagrasp"] = uagrasp.__version__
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
              overwrite: bool = False, design: str = "loop",
              explore_grasps: Sequence[int] = ()) -> SweepResult:
    """Run (or resume) the paired sweep into ``out`` and rebuild results.csv.

    Samples are first_sample .. first_sample + samples - 1; every sample runs every controller.
    Controller names are not validated here (see check_controllers): a run of an unknown
    controller fails inside its worker and is recorded as an error like any other failure.
    ``on_episode(key, episode)`` sees every finished Episode; it needs in-process execution.
    ``overwrite`` clears what an earlier experiment left in ``out`` (saying what) first.
    ``design="grasp"``: the exploit experiment (experiments.grasp_design) at ``explore_grasps``
    (k), comparing ``controllers``; one run per sample, its rows in grasp_results.csv.

    While it runs, the sweep holds the lock of ``out`` (store.ExperimentStore.lock); results.csv
    is rewritten as each run finishes, and each grasp is appended to
    runs/<key>.grasps.jsonl as it happens (local runs; Dask workers may be remote). A worker
    that dies costs at most the run it held (see _completed_local).

    Raises:
        InputError: samples or seed out of range, no controllers, an unwritable, locked or
            foreign output directory, --record without experiments.recording, or a Dask
            scheduler that cannot be reached; all before anything is written.
        DiskFull: the disk filled; every run stored before is kept (rerun to resume).
        ExecutorLost: the Dask scheduler went away, or had no workers for
            executors.WORKER_TIMEOUT seconds; the runs it had not finished are not recorded
            as failed (rerun to resume).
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
    design_spec = _design(design, controllers, explore_grasps, record)
    store = ExperimentStore(out)
    store.prepare(settings, seed, overwrite=overwrite)
    try:
        return _sweep(store, settings, samples=samples, controllers=controllers, seed=seed,
                      workers=workers, scheduler=scheduler, record=record, progress=progress,
                      command=command, first_sample=first_sample,
                      on_episode=on_episode, design=design_spec)
    finally:
        store.close()


def _design(design: str, controllers: Sequence[str], explore_grasps: Sequence[int],
            record: bool) -> dict[str, Any]:
    """The sweep's design: {"design", and for the grasp design its k and controllers}."""
    if design == "loop":
        return {"design": "loop"}
    if design != "grasp":
        raise InputError(f"--design: 'loop' or 'grasp', got {design!r}")
    from uagrasp.experiments.grasp_design import DEFAULT_EXPLORE_GRASPS, check_explore_grasps

    if record:
        raise InputError("--record: the grasp design records no runs (its report draws Fig. 5)")
    return {"design": "grasp", "controllers": list(controllers),
            "explore_grasps": list(check_explore_grasps(explore_grasps
                                                        or DEFAULT_EXPLORE_GRASPS))}


def _sweep(store: ExperimentStore, settings: Settings, *, samples: int,
           controllers: Sequence[str], seed: int, workers: int, scheduler: str | None,
           record: bool, progress: bool, command: Sequence[str] | None,
           first_sample: int, on_episode: Callable[[RunKey, Any], None] | None,
           design: dict[str, Any] | None = None) -> SweepResult:
    """The sweep proper, under ``store``'s lock: the runs still to do, then the manifest,
    results.csv and timings written whatever happens (a crash or Ctrl-C included)."""
    design = design or {"design": "loop"}
    digest = config_digest(settings, seed)
    grasp = design["design"] == "grasp"
    if grasp:  # one run per scene, named after the design
        digest = f"{digest}-k{'.'.join(map(str, design['explore_grasps']))}"
    names = ("grasp",) if grasp else tuple(controllers)
    keys = [RunKey(s, c) for s in range(int(first_sample), int(first_sample) + int(samples))
            for c in names]
    todo = [k for k in keys if not store.is_finished(k, digest)
            or (record and not store.recording_path(k).is_file())]
    remote = bool(scheduler)  # a Dask worker may not see this machine's disk
    extra: dict[str, Any] = ({"design": "grasp",
                              "explore_grasps": tuple(design["explore_grasps"]),
                              "design_controllers": tuple(controllers)} if grasp else {})
    tasks = [RunTask(k.sample, k.controller, int(seed), settings, digest, record,
                     None if remote or grasp else str(store.grasp_log_path(k)),
                     None if grasp else _known_controller(k), **extra)
             for k in todo]
    manifest = _start_manifest(store, settings, command=command, seed=seed, samples=samples,
                               first_sample=first_sample, controllers=controllers,
                               digest=digest, record=record,
                               runs={"total": len(keys), "skipped": len(keys) - len(todo),
                                     "to_run": len(todo)})
    manifest.update(design)
    store.write_manifest(manifest)

    result = SweepResult(Path(store.root), len(keys), len(keys) - len(todo), 0)
    t0 = time.perf_counter()
    try:
        _run_tasks(store, tasks, digest, result, manifest, workers=workers,
                   scheduler=scheduler, progress=progress, on_episode=on_episode)
    except KeyboardInterrupt:
        result.status = "interrupted"
        raise
    except DiskFull:
        result.status = "disk full"
        raise
    except ExecutorLost:
        result.status = "executor lost"
        raise
    finally:
        result.elapsed = time.perf_counter() - t0
        if result.status == "complete" and result.failed:
            result.status = "incomplete"
        try:
            _finish(store, manifest, result, digest, grasp)
        except DiskFull:
            if result.status != "disk full":
                raise  # else the first DiskFull says it: the finished runs are all on disk
    return result


def _finish(store: ExperimentStore, manifest: dict[str, Any], result: SweepResult, digest: str,
            grasp: bool) -> None:
    """results.csv and timings.csv rebuilt from the run records, and the manifest's end."""
    store.write_results(digest)
    manifest.update({
        "finished": _now(), "status": result.status, "elapsed": result.elapsed,
        "runs": {**manifest["runs"], "finished": result.finished,
                 "failed": [k.name for k, _ in result.failed],
                 "records": len(store.run_records())},
        "measurements_sha256": measurements_digest(
            store.root / GRASP_RESULTS if grasp else store.results_path),
    })
    store.write_manifest(manifest)


def _start_manifest(store: ExperimentStore, settings: Settings, *,
                    command: Sequence[str] | None, seed: int, samples: int, first_sample: int,
                    controllers: Sequence[str], digest: str, record: bool,
                    runs: dict[str, int]) -> dict[str, Any]:
    """manifest.json at the start of a sweep: what is run, where, with which versions; the
    earlier sweeps into the same folder move to its ``history``."""
    previous = store.read_manifest()
    history = list(previous.get("history", []))
    if previous.get("started"):
        history.append({k: previous.get(k) for k in ("command", "started", "finished",
                                                        "status", "executor", "runs")})
    return {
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
        "runs": runs,
        "uagrasp": uagrasp.__version__,
        "versions": package_versions(),
        "git": git_info(),
        "machine": machine_info(),
        "environment": {k: os.environ.get(k) for k in BLAS_ENV},
        "history": history,
    }


def _run_tasks(store: ExperimentStore, tasks: Sequence[RunTask], digest: str,
               result: SweepResult, manifest: dict[str, Any], *, workers: int,
               scheduler: str | None, progress: bool,
               on_episode: Callable[[RunKey, Any], None] | None) -> None:
    """Execute the tasks, storing each run as it finishes (results.csv grows with them)."""
    from tqdm import tqdm

    finished = {RunKey(int(r["sample"]), str(r["controller"])): r
                for r in store.run_records() if r.get("config_digest") == digest}
    bar = tqdm(total=result.total, initial=result.skipped, desc="runs", unit="run",
               disable=not progress, dynamic_ncols=True, file=sys.stderr)
    try:
        if not tasks:
            result.executor = manifest["executor"] = "none (all runs finished before)"
            return
        from uagrasp import kernels

        if workers > 1 and kernels.compiled():
            kernels.warm_up()  # compiled once here: the workers load numba's cache, not compile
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
    finally:
        bar.close()


def _known_controller(key: RunKey) -> Any:
    """The registered Controller of a run, to travel with its task (a worker process knows
    only the built-in ones); None for a name not known here, which fails in the worker and
    is recorded like any failing run."""
    from uagrasp.experiments.loop import controller, controller_names

    return controller(key.controller) if key.controller in controller_names() else None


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
        if record["error"] == "OSError" and record["message"].startswith(DISK_FULL_ERRNOS):
            # the run could not write its grasps: the disk's failure, not the run's
            raise DiskFull(f"the disk is full: run {task.key.name} could not write its grasps "
                           f"({record['message']})", store.runs_dir)
        store.write_error(record)
        result.failed.append((task.key, f"{record['error']}: {record['message']}"))
        if record["error"] in REPEATING_ERRORS:
            result.repeating.append(task.key)


__all__ = [
    "BLAS_ENV",
    "DEFAULT_CONTROLLERS",
    "ExecutorInfo",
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
    "home_robot",
    "init_worker",
    "machine_info",
    "open_executor",
    "package_versions",
    "recording_module",
    "recording_title",
    "run_one",
    "run_sweep",
    "run_task",
    "single_thread_env",
    "timing_record",
    "worker_robot",
]
