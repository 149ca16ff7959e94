"""Where the runs of a sweep execute: in this process, a local process pool that outlives a dead
worker (:class:`LocalPool`), or a Dask cluster; one code path (:func:`open_executor`,
:func:`_completed`) over all three.
"""

from __future__ import annotations

import contextlib
import importlib
import logging
import multiprocessing
import shutil
import signal
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import (
    FIRST_COMPLETED,
    CancelledError,
    Executor,
    Future,
    ProcessPoolExecutor,
    as_completed,
    wait,
)
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uagrasp.errors import ExecutorLost, InputError
from uagrasp.experiments.store import RunKey
from uagrasp.experiments.worker import (
    RunTask,
    _pool_task,
    error_record,
    init_worker,
    run_task,
    single_thread_env,
)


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


WORKER_TIMEOUT = 30.0
"""Seconds a Dask scheduler may be without workers (at the start of a sweep, or while runs
wait) before the sweep stops with ExecutorLost naming it."""

POLL = 1.0
"""Seconds between two looks at a Dask scheduler while no run finishes."""


@dataclass
class DaskPool:
    """A Dask client and its concurrent.futures executor, with the scheduler's address: what
    :func:`_completed` needs to tell a lost scheduler from a failing run."""

    client: Any
    executor: Executor
    address: str

    def workers(self) -> int:
        """The scheduler's workers as the client last heard (it asks every few seconds)."""
        return len(self.client.scheduler_info().get("workers", {}))

    def lost(self) -> bool:
        """Whether the client's connection to the scheduler is gone."""
        return str(getattr(self.client, "status", "running")) != "running"


def _wait_for_workers(client: Any, address: str, timeout: float) -> None:
    """Return once the scheduler has a worker; ExecutorLost after ``timeout`` seconds."""
    try:
        client.wait_for_workers(1, timeout=timeout)
    except (TimeoutError, OSError):
        raise ExecutorLost(f"the Dask scheduler at {address} has no workers (none joined "
                           f"within {timeout:g} s): start workers (dask worker {address})",
                           address) from None


@contextmanager
def _dask_pool(scheduler: str, workers: int) -> Iterator[tuple[DaskPool, ExecutorInfo]]:
    """A :class:`DaskPool` of ``scheduler`` with a worker; the client closed at the end, its
    own logging of a lost connection silenced (the sweep says it in one line)."""
    client = _dask_client(scheduler, workers)
    address = str(client.scheduler.address)
    quiet = logging.getLogger("distributed")
    level = quiet.level
    quiet.setLevel(logging.CRITICAL + 1)
    try:
        _wait_for_workers(client, address, WORKER_TIMEOUT)
        n = len(client.scheduler_info().get("workers", {})) or max(1, workers)
        pool = DaskPool(client, client.get_executor(pure=False), address)
        try:
            yield pool, ExecutorInfo("dask", n, address)
        finally:
            pool.executor.shutdown(wait=False)
    finally:
        with contextlib.suppress(Exception):  # a dead scheduler's client cannot close cleanly
            client.close(timeout=5)
        quiet.setLevel(level)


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
                # The pool's own manager thread reaps a dead worker too. When its waitpid wins,
                # ours sees ECHILD and reads no code, and the code lands on the process object
                # a moment later (a CI run saw "without an exit status" for a SIGKILL).
                deadline = time.monotonic() + 2.0
                while proc.exitcode is None and time.monotonic() < deadline:
                    time.sleep(0.01)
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
                  ) -> Iterator[tuple[Executor | LocalPool | DaskPool | None, ExecutorInfo]]:
    """An executor for run_task, or None for in-process execution.

    - ``scheduler`` None: ``workers`` <= 1 -> None (in-process); else a :class:`LocalPool`
      (the BLAS variables are set to 1 in this process before spawning), whose workers mark
      their runs in ``running_dir`` (default: a temporary folder).
    - ``scheduler`` ``"local"`` or ``"tcp://host:port"``: a :class:`DaskPool`, once the
      scheduler has a worker (ExecutorLost naming it after WORKER_TIMEOUT seconds without).
    """
    single_thread_env()  # inherited by pool processes and Dask nannies started from here
    if scheduler:
        with _dask_pool(scheduler, workers) as (dask_pool, info):
            yield dask_pool, info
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


def _completed(executor: Executor | LocalPool | DaskPool | None, tasks: Sequence[RunTask],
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
    if isinstance(executor, DaskPool):
        yield from _completed_dask(executor, tasks)
        return
    futures: dict[Future, RunTask] = {executor.submit(run_task, t): t for t in tasks}
    try:
        for future in as_completed(futures):
            task = futures[future]
            try:
                payload = future.result()
            except Exception as exc:
                payload = _executor_error(task, exc)
            yield task, payload
    finally:
        for future in futures:
            future.cancel()


def _completed_dask(pool: DaskPool, tasks: Sequence[RunTask]
                    ) -> Iterator[tuple[RunTask, dict[str, Any]]]:
    """The Dask runs' results as they finish. A run the executor cancelled (the client lost
    its scheduler) is not the run's failure: ExecutorLost names the scheduler, and the runs
    not yet finished stay undone for a rerun. So does a scheduler without workers for
    WORKER_TIMEOUT seconds while runs wait."""
    futures: dict[Future, RunTask] = {pool.executor.submit(run_task, t): t for t in tasks}
    pending = set(futures)
    idle, finished = time.monotonic(), 0
    try:
        while pending:
            done, pending = wait(pending, timeout=POLL, return_when=FIRST_COMPLETED)
            for future in done:
                try:
                    payload = future.result()
                except CancelledError:
                    raise _lost(pool, finished) from None
                except Exception as exc:
                    payload = _executor_error(futures[future], exc)
                finished += 1
                yield futures[future], payload
            if done or pool.workers():
                idle = time.monotonic()
            elif pool.lost():
                raise _lost(pool, finished)
            elif time.monotonic() - idle > WORKER_TIMEOUT:
                raise ExecutorLost(f"the Dask scheduler at {pool.address} has had no workers "
                                   f"for {WORKER_TIMEOUT:g} s with {len(pending)} runs waiting",
                                   pool.address)
    finally:
        for future in futures:
            future.cancel()


def _lost(pool: DaskPool, finished: int) -> ExecutorLost:
    return ExecutorLost(f"lost the Dask scheduler at {pool.address} (its connection closed) "
                        f"after {finished} run{'s' if finished != 1 else ''} of this session; "
                        f"the runs it had not finished are not recorded as failed", pool.address)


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
            except Exception as exc:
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
                    died = WorkerDied(f"the worker process running {name} died twice ({how}), "
                                      f"on its first try and on its retry in a fresh process")
                    payload = {"status": "error", "html": None,
                               "record": {**error_record(task, died, "", where="worker"),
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
