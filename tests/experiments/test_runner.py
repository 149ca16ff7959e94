"""The sweep runner and the results store, end to end on the real loop (tiny settings).

Every sweep here must reproduce the in-process reference sweep exactly (all columns but the
wall-clock ones): through the process pool, after a deleted record, after a kill -9 mid-sweep.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from experiment_helpers import CONTROLLERS, GRASPS, SAMPLES, measurements, tiny_cli, tiny_settings

from uagrasp.errors import InputError
from uagrasp.experiments.record import OPTIONAL_FIELDS
from uagrasp.experiments.runner import run_sweep
from uagrasp.experiments.settings import load_settings
from uagrasp.experiments.store import (
    RECORD_FIELDS,
    ExperimentStore,
    RunKey,
    atomic_write_text,
    check_writable,
    measurements_digest,
)

MAIN_COLUMNS = ["sample", "object", "controller", "grasp", "eps", "omega"]


def test_reference_sweep_layout(reference_dir: Path) -> None:
    """results.csv is tidy (one row per sample x controller x grasp) with the record fields;
    config.toml reads back to the same settings; the manifest says what ran where."""
    rows = measurements(reference_dir / "results.csv")
    assert len(rows) == SAMPLES * len(CONTROLLERS) * GRASPS
    header = (reference_dir / "results.csv").read_text().splitlines()[0].split(",")
    assert header[:6] == MAIN_COLUMNS
    # every column but the outcome's, which a run without outcome.lift does not write
    assert set(RECORD_FIELDS) - OPTIONAL_FIELDS <= set(header)
    assert not OPTIONAL_FIELDS & set(header)
    keys = {(r["sample"], r["controller"], r["grasp"]) for r in rows}
    assert keys == {(str(s), c, str(g)) for s in range(SAMPLES) for c in CONTROLLERS
                    for g in range(1, GRASPS + 1)}
    # Paired: both controllers of a sample saw the same object.
    for s in range(SAMPLES):
        assert len({r["object"] for r in rows if r["sample"] == str(s)}) == 1
    for r in rows:
        assert float(r["omega"]) >= 0.0 and float(r["eps"]) > -1.0

    assert load_settings(reference_dir / "config.toml") == tiny_settings()

    manifest = json.loads((reference_dir / "manifest.json").read_text())
    for pkg in ("numpy", "scipy", "pin", "coal", "proxsuite", "trimesh", "meshcat"):
        assert manifest["versions"][pkg], pkg
    assert manifest["seed"] == 0 and manifest["samples"] == SAMPLES
    assert manifest["status"] == "complete" and manifest["runs"]["failed"] == []
    assert manifest["started"] <= manifest["finished"]
    assert manifest["machine"]["cpu_count"] == os.cpu_count()
    assert "command" in manifest and "git" in manifest
    assert manifest["measurements_sha256"] == measurements_digest(reference_dir / "results.csv")

    store = ExperimentStore(reference_dir)
    for s in range(SAMPLES):
        for c in CONTROLLERS:
            record = store.read_run(RunKey(s, c))
            assert record is not None and len(record["records"]) == GRASPS
            assert [r["grasp"] for r in record["records"]] == list(range(1, GRASPS + 1))
    assert not list((reference_dir / "runs").glob("*.error.json"))
    assert not list((reference_dir / "runs").glob(".*.tmp"))


def test_same_seed_same_numbers_other_seed_other_numbers(reference_dir: Path,
                                                         tmp_path: Path) -> None:
    again = run_sweep(tiny_settings(), tmp_path / "again", samples=SAMPLES,
                      controllers=CONTROLLERS, seed=0, workers=0, progress=False)
    assert again.ok
    assert measurements(tmp_path / "again" / "results.csv") == \
        measurements(reference_dir / "results.csv")
    other = run_sweep(tiny_settings(), tmp_path / "other", samples=SAMPLES,
                      controllers=CONTROLLERS, seed=1, workers=0, progress=False)
    assert other.ok
    assert measurements(tmp_path / "other" / "results.csv") != \
        measurements(reference_dir / "results.csv")


def test_process_pool_same_numbers_and_failures_recorded(reference_dir: Path,
                                                         tmp_path: Path) -> None:
    """Two spawned workers reproduce the reference; an unknown controller raises inside its
    workers, is recorded with the traceback, and the other runs finish; a rerun retries it."""
    out = tmp_path / "pool"
    result = run_sweep(tiny_settings(), out, samples=SAMPLES,
                       controllers=[*CONTROLLERS, "no-such-controller"], seed=0, workers=2,
                       progress=False)
    assert result.executor.startswith("process-pool")
    assert result.finished == SAMPLES * len(CONTROLLERS)
    assert sorted(k.name for k, _ in result.failed) == [f"{s}_no-such-controller"
                                                        for s in range(SAMPLES)]
    assert result.status == "incomplete" and not result.ok
    assert measurements(out / "results.csv") == measurements(reference_dir / "results.csv")
    for s in range(SAMPLES):
        err = json.loads((out / "runs" / f"{s}_no-such-controller.error.json").read_text())
        assert err["error"] == "InputError" and "no-such-controller" in err["message"]
        assert "Traceback" in err["traceback"] and "run_episode" in err["traceback"]
        assert err["where"] == "worker"
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "incomplete"
    assert sorted(manifest["runs"]["failed"]) == [f"{s}_no-such-controller"
                                                  for s in range(SAMPLES)]

    # Rerun: the finished runs are skipped, the failed ones are tried again (in-process).
    again = run_sweep(tiny_settings(), out, samples=SAMPLES,
                      controllers=[*CONTROLLERS, "no-such-controller"], seed=0, workers=0,
                      progress=False)
    assert again.skipped == SAMPLES * len(CONTROLLERS) and again.finished == 0
    assert len(again.failed) == SAMPLES
    assert json.loads((out / "manifest.json").read_text())["history"], "first session kept"


def _copy_runs(src: Path, dst: Path) -> None:
    (dst / "runs").mkdir(parents=True)
    for name in ("config.toml", "manifest.json"):
        (dst / name).write_bytes((src / name).read_bytes())
    for p in (src / "runs").glob("*.json"):
        (dst / "runs" / p.name).write_bytes(p.read_bytes())


def test_resume_redoes_only_missing_and_failed_runs(reference_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "resume"
    _copy_runs(reference_dir, out)
    store = ExperimentStore(out)
    kept = store.read_run(RunKey(0, "naive"))
    store.run_path(RunKey(1, "explore")).unlink()  # a run that never finished
    failed = RunKey(0, "explore")  # a run that failed last time
    store.run_path(failed).unlink()
    atomic_write_text(store.error_path(failed), json.dumps({"sample": 0, "controller": "explore",
                                                            "error": "RuntimeError"}))
    (out / "runs" / ".1_naive.json.abc.tmp").write_text("{half a rec")  # killed mid-write
    (out / "results.csv").write_text("stale\n")

    result = run_sweep(tiny_settings(), out, samples=SAMPLES, controllers=CONTROLLERS, seed=0,
                       workers=0, progress=False)
    assert result.ok and result.finished == 2 and result.skipped == 2
    assert store.read_run(RunKey(0, "naive")) == kept  # not rerun
    assert not store.error_path(failed).exists()  # retried, and it worked
    assert not list((out / "runs").glob(".*.tmp"))
    assert measurements(out / "results.csv") == measurements(reference_dir / "results.csv")


def test_resume_after_kill_minus_nine(reference_dir: Path, tmp_path: Path) -> None:
    """A sweep killed (SIGKILL, whole process group) right after its first run file appears
    resumes to exactly the uninterrupted result."""
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "uagrasp", "experiment", "--workers", "0", "--samples",
           str(SAMPLES), "--controllers", ",".join(CONTROLLERS), "--out", str(out),
           "--no-report", "--no-progress", *tiny_cli()]
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, env=env, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if (out / "runs").is_dir() and any((out / "runs").glob("*.json")):
                break
            time.sleep(0.01)
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
        if proc.stderr:
            proc.stderr.close()
    done = list((out / "runs").glob("*.json"))
    assert 1 <= len(done) < SAMPLES * len(CONTROLLERS), "the kill came after the sweep ended"
    for p in done:
        json.loads(p.read_text())  # every record on disk is complete

    from uagrasp.experiments.cli import main

    assert main(["experiment", "--workers", "0", "--samples", str(SAMPLES), "--controllers",
                 ",".join(CONTROLLERS), "--out", str(out), "--no-report", "--no-progress",
                 *tiny_cli()]) == 0
    assert measurements(out / "results.csv") == measurements(reference_dir / "results.csv")


def test_directory_of_another_experiment_is_refused(reference_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "mixed"
    _copy_runs(reference_dir, out)
    with pytest.raises(InputError, match=r"loop\.grasps: 2 -> 3"):
        run_sweep(tiny_settings(grasps=3), out, samples=SAMPLES, controllers=CONTROLLERS,
                  workers=0, progress=False)
    with pytest.raises(InputError, match="seed 0, not 5"):
        run_sweep(tiny_settings(), out, samples=SAMPLES, controllers=CONTROLLERS, seed=5,
                  workers=0, progress=False)


def test_bad_sweep_arguments(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="--samples"):
        run_sweep(tiny_settings(), tmp_path / "x", samples=0, workers=0, progress=False)
    with pytest.raises(InputError, match="--controllers"):
        run_sweep(tiny_settings(), tmp_path / "x", samples=1, controllers=[], workers=0,
                  progress=False)
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    with pytest.raises(InputError, match=str(blocker / "out")):
        run_sweep(tiny_settings(), blocker / "out", samples=1, workers=0, progress=False)


def test_check_writable(tmp_path: Path) -> None:
    assert check_writable(tmp_path / "new" / "dir").is_dir()
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(InputError, match="exists and is not a directory"):
        check_writable(blocker)
    if os.geteuid() != 0:  # root writes through permissions
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        try:
            with pytest.raises(InputError, match="not writable"):
                check_writable(ro)
        finally:
            ro.chmod(0o700)


def test_atomic_write_replaces_whole_file(tmp_path: Path) -> None:
    path = tmp_path / "f.json"
    atomic_write_text(path, "one")
    atomic_write_text(path, "two")
    assert path.read_text() == "two"
    assert [p.name for p in tmp_path.iterdir()] == ["f.json"]
