"""Faults a long sweep meets, each through ``uagrasp experiment`` on the real loop (tiny
settings): the disk fills up, the Dask scheduler goes away, a scheduler has no workers.

Each must end in one clear line naming the cause, with every finished run kept, no run the
machine stopped recorded as the run's own failure, and a rerun that resumes. The full disk is
simulated deterministically (ENOSPC from a write after N runs); the schedulers are real ones in
a subprocess, bound to 127.0.0.1.
"""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from experiment_helpers import CONTROLLERS, tiny_cli

from uagrasp.experiments import executors, runner, store
from uagrasp.experiments.cli import main
from uagrasp.experiments.store import ExperimentStore

SAMPLES = 3  # 6 runs: the fault strikes after 2


def _experiment(out: Path, *extra: str, samples: int = SAMPLES) -> list[str]:
    return ["experiment", "--samples", str(samples), "--controllers", ",".join(CONTROLLERS),
            "--seed", "0", "--out", str(out), "--no-progress", *extra, *tiny_cli()]


def _one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


def _finished_runs(out: Path) -> int:
    return len(ExperimentStore(out).run_records())


# --- (a) the disk fills up ----------------------------------------------------------------
def _fill_disk_after(monkeypatch: pytest.MonkeyPatch, out: Path, runs: int, where: str) -> None:
    """From the moment ``runs`` run records are on disk, every write fails with ENOSPC: in the
    store's atomic write (``where="store"``) or in every fsync, the runs' own grasp logs
    included (``where="fsync"``)."""
    def full() -> bool:
        return _finished_runs(out) >= runs

    def no_space() -> OSError:
        return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    if where == "store":
        write = store._atomic_write

        def atomic(path: Path, data: bytes) -> Path:
            if full():
                raise no_space()
            return write(path, data)

        monkeypatch.setattr(store, "_atomic_write", atomic)
    else:
        fsync = os.fsync

        def sync(fd: int) -> None:
            if full():
                raise no_space()
            fsync(fd)

        monkeypatch.setattr(os, "fsync", sync)


@pytest.mark.parametrize("where", ["store", "fsync"])
def test_a_full_disk_keeps_every_finished_run_says_one_line_and_resumes(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
        where: str) -> None:
    out = tmp_path / "exp"
    with monkeypatch.context() as patch:
        _fill_disk_after(patch, out, 2, where)
        code = main(_experiment(out, "--workers", "0"))
    captured = capsys.readouterr()
    assert code == 1, captured
    line = _one_error_line(captured.err)
    assert "the disk is full" in line and str(out) in line
    assert "kept 2 finished runs" in line and "rerun the same command to resume" in line
    kept = ExperimentStore(out)
    assert len(kept.run_records()) == 2 and kept.error_records() == []
    assert not list(out.rglob(".*.tmp")), "a temporary file was left behind"

    code = main(_experiment(out, "--workers", "0"))  # space again: the rerun resumes
    stdout = capsys.readouterr().out
    assert code == 0, stdout
    assert f"{2 * SAMPLES} runs: {2 * SAMPLES - 2} ran now, 2 finished before, 0 failed" in stdout
    assert _finished_runs(out) == 2 * SAMPLES


def test_a_report_on_a_full_disk_says_one_line(reference_dir: Path, tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    import shutil

    out = tmp_path / "exp"
    shutil.copytree(reference_dir, out)
    monkeypatch.setattr(store, "_atomic_write", lambda path, data: (_ for _ in ()).throw(
        OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))))
    assert main(["report", str(out)]) == 1
    line = _one_error_line(capsys.readouterr().err)
    assert line.startswith(f"error: the disk is full: cannot write {out}")


# --- (b) the Dask scheduler ---------------------------------------------------------------
CLUSTER = textwrap.dedent("""
    import sys, time
    from distributed import LocalCluster
    workers = int(sys.argv[1])
    if workers:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=False,
                               protocol="tcp",
                               host="127.0.0.1", scheduler_port=0, dashboard_address=None)
        print(cluster.scheduler_address, flush=True)
    else:
        import asyncio
        from distributed import Scheduler

        async def serve():
            async with Scheduler(host="127.0.0.1", port=0, dashboard=False) as s:
                print(s.address, flush=True)
                await asyncio.sleep(600)

        asyncio.run(serve())
    time.sleep(600)
""")


@pytest.fixture
def scheduler(request: pytest.FixtureRequest) -> Iterator[tuple[str, subprocess.Popen[str]]]:
    """A Dask scheduler on 127.0.0.1 in a subprocess, with ``request.param`` in-process
    workers (0: none); its address and process. Killed at the end."""
    pytest.importorskip("distributed")
    env = {**os.environ, "DASK_LOGGING__DISTRIBUTED": "error", "OMP_NUM_THREADS": "1",
           "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-c", CLUSTER, str(request.param)],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            env=env)
    try:
        assert proc.stdout is not None
        address = proc.stdout.readline().strip()
        assert address.startswith("tcp://127.0.0.1:"), address
        yield address, proc
    finally:
        proc.kill()
        proc.wait(timeout=30)


@pytest.mark.parametrize("scheduler", [1], indirect=True)
def test_a_lost_scheduler_keeps_the_finished_runs_fails_none_and_says_one_line(
        scheduler: tuple[str, subprocess.Popen[str]], tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    address, proc = scheduler
    out = tmp_path / "exp"
    store_payload = runner._store_payload

    def store_then_kill(*args: Any) -> None:  # the scheduler dies once 2 runs are stored
        store_payload(*args)
        if _finished_runs(out) == 2:
            proc.send_signal(signal.SIGKILL)

    monkeypatch.setattr(runner, "_store_payload", store_then_kill)
    t0 = time.monotonic()
    code = main(_experiment(out, "--scheduler", address))
    captured = capsys.readouterr()
    assert code == 1, captured
    line = _one_error_line(captured.err)
    assert f"lost the Dask scheduler at {address}" in line, line
    assert "not recorded as failed" in line and "kept 2 finished runs" in line
    assert time.monotonic() - t0 < 60
    kept = ExperimentStore(out)
    assert len(kept.run_records()) == 2
    assert kept.error_records() == [], "runs the executor cancelled were recorded as failed"
    assert kept.read_manifest()["status"] == "executor lost"

    monkeypatch.undo()  # a rerun in this process resumes: the 2 runs are not redone
    assert main(_experiment(out, "--workers", "0")) == 0
    assert "4 ran now, 2 finished before, 0 failed" in capsys.readouterr().out


@pytest.mark.parametrize("scheduler", [0], indirect=True)
def test_a_scheduler_without_workers_is_reported_within_the_timeout(
        scheduler: tuple[str, subprocess.Popen[str]], reference_dir: Path, tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    import shutil

    address, _ = scheduler
    out = tmp_path / "exp"
    shutil.copytree(reference_dir, out)  # 4 runs finished before: they are counted, then
    monkeypatch.setattr(executors, "WORKER_TIMEOUT", 2.0)
    t0 = time.monotonic()
    code = main(_experiment(out, "--scheduler", address))
    elapsed = time.monotonic() - t0
    captured = capsys.readouterr()
    assert code == 1, captured
    line = _one_error_line(captured.err)
    assert f"the Dask scheduler at {address} has no workers (none joined within 2 s)" in line
    assert "kept 4 finished runs" in line
    assert elapsed < 30, elapsed
    kept = ExperimentStore(out)
    assert len(kept.run_records()) == 4 and kept.error_records() == []
