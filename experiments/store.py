"""The results store of an experiment: one directory, written so that a sweep can be resumed.

Layout of an experiment directory ``DIR``::

    config.toml                     the resolved settings (Settings.to_toml(); load_settings reads)
    manifest.json                   versions, git revision, command line, machine, times, seed
    runs/<sample>_<controller>.json        one finished run: its per-grasp records
    runs/<sample>_<controller>.error.json  one failed run: the exception and its traceback
    runs/<sample>_<controller>.timing.json what differs between two runs of one seed: times,
                                    host, pid
    runs/<sample>_<controller>.grasps.jsonl a run in progress (or interrupted): one line per
                                    grasp as it happens; removed when the run's record is written
    results.csv                     tidy: one row per sample x controller x grasp (no timings)
    timings.csv                     the per-grasp phase times (seconds) of results.csv's rows
    recordings/<sample>_<controller>.html  meshcat recordings (``--record``)
    figures/, paired_tests.csv, summary.md the report (experiments.report)

Every file is written atomically (a temporary file in the same directory, then ``os.replace``):
a sweep killed at any moment leaves only complete files, and the finished runs are exactly the
``runs/*.json`` records. ``results.csv`` is always rebuilt from the run records in a fixed order
(sample, then controller name, then grasp) with exact float formatting, so the same seed and
settings give the same file, however the runs were scheduled or resumed. The run records and
results.csv hold results only: for the same seed and settings on the same machine they are
byte-identical (wall-clock times, host and pid are in the timing files).
"""

from __future__ import annotations

import contextlib
import csv
import errno
import fcntl
import hashlib
import io
import json
import math
import os
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uagrasp.errors import DiskFull, InputError
from uagrasp.experiments.record import OPTIONAL_FIELDS, record_fields, timing_fields

if TYPE_CHECKING:  # settings pull in the planner; reading results does not need them
    from uagrasp.experiments.settings import Settings

FORMAT = 1
"""Version of the run-record format."""

RUN_FIELDS = ("sample", "object", "controller")
"""The run-level columns of results.csv, before the per-grasp record fields."""

RECORD_FIELDS = record_fields()
"""GraspRecord's results.csv columns, in the order results.csv writes them (unknown extra keys
follow): experiments.record states them."""

TIMING_FIELDS = timing_fields()
"""Wall-clock fields of a grasp (seconds): in timings.csv and runs/*.timing.json only."""

MAX_SAMPLES = 100_000
"""Upper bound of a sweep's samples (100,000 samples x 2 controllers is months of CPU)."""
MAX_SEED = 2**63 - 1
"""Seeds are integers in 0..MAX_SEED (numpy's SeedSequence refuses negative entropy)."""


LOCK_NAME = ".lock"
"""The directory's lock file (an flock; its content is the holder's pid)."""

EXPERIMENT_ENTRIES = ("config.toml", "manifest.json", "runs", "results.csv", "timings.csv",
                      "grasp_results.csv", "grasp_tests.csv",
                      "recordings", "figures", "paired_tests.csv", "summary.md")
"""What an experiment writes into its directory: all that --overwrite removes."""


def _say(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _read_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
        return int(text) if text else None
    except (OSError, ValueError):
        return None


# --- files --------------------------------------------------------------------------------
def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` via a temporary file in the same directory and os.replace."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_umask()  # what open() would give; mkstemp's files are 0600


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically: readers see the old file or the whole new one.
    DiskFull (naming ``path``; the old file kept, no temporary left) when the disk is full."""
    path = Path(path)
    try:
        return _atomic_write(path, data)
    except OSError as exc:
        if exc.errno not in (errno.ENOSPC, errno.EDQUOT):
            raise
        raise DiskFull(f"the disk is full: cannot write {path} ({exc.strerror})", path) from None


def _atomic_write(path: Path, data: bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, _FILE_MODE)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def check_writable(directory: str | Path) -> Path:
    """Create ``directory`` if needed and prove it is writable; InputError naming it otherwise."""
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise InputError(f"output directory {directory} exists and is not a directory")
    try:
        directory.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=directory, prefix=".write-probe.", suffix=".tmp")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise InputError(f"output directory {directory} is not writable: "
                         f"{exc.strerror or exc}") from None
    return directory


def _json_dumps(data: Any) -> str:
    # allow_nan: Chamfer is inf for an empty belief; Python's json reads Infinity/NaN back.
    return json.dumps(data, indent=1, sort_keys=False, allow_nan=True) + "\n"


# --- identity of an experiment -----------------------------------------------------------
def config_digest(settings: Settings, seed: int) -> str:
    """A short digest of (settings, seed): run records of another experiment are not mixed in."""
    text = settings.to_toml() + f"\n# seed = {int(seed)}\n"
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def settings_differences(a: Settings, b: Settings) -> list[str]:
    """``section.key: a -> b`` for every setting that differs."""
    da, db = a.to_dict(), b.to_dict()
    out = []
    for section in da:
        for key in da[section]:
            if da[section][key] != db.get(section, {}).get(key):
                out.append(f"{section}.{key}: {da[section][key]!r} -> {db[section][key]!r}")
    return out


def run_name(sample: int, controller: str) -> str:
    return f"{int(sample)}_{controller}"


@dataclass(frozen=True)
class RunKey:
    """One run of a sweep: a sample (scene index) and a controller."""

    sample: int
    controller: str

    @property
    def name(self) -> str:
        return run_name(self.sample, self.controller)


# --- the store ----------------------------------------------------------------------------
class ExperimentStore:
    """Reads and writes one experiment directory (see the module docstring for the layout)."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self._lock_fd: int | None = None

    def __repr__(self) -> str:
        return f"ExperimentStore({str(self.root)!r})"

    # paths
    @property
    def runs_dir(self) -> Path:
        return self.root / "runs"

    @property
    def recordings_dir(self) -> Path:
        return self.root / "recordings"

    @property
    def results_path(self) -> Path:
        return self.root / "results.csv"

    @property
    def config_path(self) -> Path:
        return self.root / "config.toml"

    @property
    def manifest_path(self) -> Path:
        return self.root / "manifest.json"

    def run_path(self, key: RunKey) -> Path:
        return self.runs_dir / f"{key.name}.json"

    def error_path(self, key: RunKey) -> Path:
        return self.runs_dir / f"{key.name}.error.json"

    def recording_path(self, key: RunKey) -> Path:
        return self.recordings_dir / f"{key.name}.html"

    def timing_path(self, key: RunKey) -> Path:
        return self.runs_dir / f"{key.name}.timing.json"

    def grasp_log_path(self, key: RunKey) -> Path:
        return self.runs_dir / f"{key.name}.grasps.jsonl"

    @property
    def timings_path(self) -> Path:
        return self.root / "timings.csv"

    # set-up and identity
    def prepare(self, settings: Settings, seed: int, *, overwrite: bool = False,
                say: Callable[[str], None] | None = None) -> None:
        """Make the directory, lock it, check it is writable and belongs to this experiment
        (or clear it: ``overwrite``), and write config.toml. Nothing is written before every
        check passed. The lock (see :meth:`lock`) is held until :meth:`close`.

        Raises:
            InputError: the directory (or runs/) is not writable, another process holds its
                lock, or it holds an experiment with other settings or another seed (naming
                the differences and --overwrite).
        """
        say = say or _say
        check_writable(self.root)
        self.lock(say)
        try:
            if overwrite:
                self.clear(say)
            self.check_same_experiment(settings, seed)
            check_writable(self.runs_dir)
        except BaseException:
            self.close()  # a refused directory stays free for the corrected command
            raise
        for stale in self.runs_dir.glob(".*.tmp"):  # left by a sweep killed mid-write
            stale.unlink(missing_ok=True)
        atomic_write_text(self.config_path, settings.to_toml())

    def check_same_experiment(self, settings: Settings, seed: int) -> None:
        if self.config_path.is_file():
            from uagrasp.experiments.settings import load_settings

            try:
                previous = load_settings(self.config_path)
            except InputError as exc:
                raise InputError(f"{self.config_path} cannot be read ({exc}); use another --out "
                                 f"or remove it") from None
            diff = settings_differences(previous, settings)
            if diff:
                raise InputError(f"output directory {self.root} holds an experiment with other "
                                 f"settings ({'; '.join(diff)}); use another --out, or "
                                 f"--overwrite to clear {self.root} and start anew")
        manifest = self.read_manifest()
        if manifest and "seed" in manifest and int(manifest["seed"]) != int(seed):
            raise InputError(f"output directory {self.root} holds an experiment with seed "
                             f"{manifest['seed']}, not {seed}; use another --out, or "
                             f"--overwrite to clear {self.root} and start anew")

    # the lock and --overwrite
    def lock(self, say: Callable[[str], None] | None = None) -> None:
        """Take the exclusive lock of the directory (an flock on DIR/.lock holding our pid).

        The kernel drops an flock when its process ends however it ends, so a lock left by a
        killed sweep is free: it is taken over (and said so). Idempotent.

        Raises:
            InputError: another live process holds it (naming its pid).
        """
        if self._lock_fd is not None:
            return
        path = self.root / LOCK_NAME
        fd = os.open(path, os.O_RDWR | os.O_CREAT, _FILE_MODE)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = _read_pid(fd)
            os.close(fd)
            raise InputError(f"output directory {self.root} is in use by another uagrasp run "
                             f"(pid {holder if holder is not None else 'unknown'}); wait for "
                             f"it to end, or use another --out") from None
        previous = _read_pid(fd)
        if previous is not None and previous != os.getpid():
            (say or _say)(f"note: took over the lock of {self.root} left by pid {previous}, "
                          f"which has ended")
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._lock_fd = fd

    def close(self) -> None:
        """Release the lock (idempotent). The lock file stays: its content is only a hint."""
        fd, self._lock_fd = self._lock_fd, None
        if fd is not None:
            os.ftruncate(fd, 0)
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)

    def __enter__(self) -> ExperimentStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def clear(self, say: Callable[[str], None] | None = None) -> list[str]:
        """Remove what an experiment wrote here (EXPERIMENT_ENTRIES only: never a user's other
        files), saying what; returns the names removed. Needs the lock."""
        if self._lock_fd is None:
            raise InputError(f"{self.root}: clear() needs the directory's lock")
        removed = []
        for name in EXPERIMENT_ENTRIES:
            path = self.root / name
            if path.is_dir() and not path.is_symlink():
                n = sum(1 for p in path.rglob("*") if p.is_file())
                shutil.rmtree(path)
                removed.append(f"{name}/ ({n} file{'s' if n != 1 else ''})")
            elif path.exists() or path.is_symlink():
                path.unlink()
                removed.append(name)
        if removed:
            (say or _say)(f"--overwrite: removed {', '.join(removed)} from {self.root}")
        return removed

    # run records
    def is_finished(self, key: RunKey, digest: str) -> bool:
        record = self.read_run(key)
        return record is not None and record.get("config_digest") == digest

    def read_run(self, key: RunKey) -> dict[str, Any] | None:
        path = self.run_path(key)
        if not path.is_file():
            return None
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError):
            return None  # unreadable: treated as not finished, so the run is redone
        return data if isinstance(data, dict) and data.get("format") == FORMAT else None

    def write_run(self, record: Mapping[str, Any]) -> Path:
        key = RunKey(int(record["sample"]), str(record["controller"]))
        path = atomic_write_text(self.run_path(key), _json_dumps(dict(record)))
        self.error_path(key).unlink(missing_ok=True)
        self.grasp_log_path(key).unlink(missing_ok=True)  # the record holds every grasp now
        return path

    def write_timing(self, timing: Mapping[str, Any]) -> Path:
        key = RunKey(int(timing["sample"]), str(timing["controller"]))
        return atomic_write_text(self.timing_path(key), _json_dumps(dict(timing)))

    def partial_runs(self) -> dict[str, int]:
        """{run name: grasps kept} of the runs interrupted before their record was written."""
        out = {}
        if self.runs_dir.is_dir():
            for path in sorted(self.runs_dir.glob("*.grasps.jsonl")):
                try:
                    n = sum(1 for line in path.read_text().splitlines() if line.strip())
                except OSError:
                    continue
                out[path.name[: -len(".grasps.jsonl")]] = n
        return out

    def kept_summary(self) -> str:
        """What the directory keeps, in a few words (for the message after an interruption)."""
        runs = len(self.run_records())
        partial = self.partial_runs()
        text = f"{runs} finished run{'s' if runs != 1 else ''}"
        if partial:
            grasps = sum(partial.values())
            text += (f" and {grasps} grasp{'s' if grasps != 1 else ''} of "
                     f"{len(partial)} unfinished run{'s' if len(partial) != 1 else ''} "
                     f"(runs/*.grasps.jsonl)")
        return f"{text} in {self.root}"

    def write_error(self, record: Mapping[str, Any]) -> Path:
        key = RunKey(int(record["sample"]), str(record["controller"]))
        return atomic_write_text(self.error_path(key), _json_dumps(dict(record)))

    def write_recording(self, key: RunKey, html: bytes) -> Path:
        return atomic_write_bytes(self.recording_path(key), html)

    def run_records(self) -> list[dict[str, Any]]:
        """All finished run records, ordered by (sample, controller)."""
        out: list[dict[str, Any]] = []
        if not self.runs_dir.is_dir():
            return out
        for path in self.runs_dir.glob("*.json"):
            if path.name.endswith((".error.json", ".timing.json")):
                continue
            try:
                data = json.loads(path.read_text())
            except (OSError, ValueError):
                continue
            if isinstance(data, dict) and data.get("format") == FORMAT:
                out.append(data)
        out.sort(key=lambda r: (int(r["sample"]), str(r["controller"])))
        return out

    def error_records(self) -> list[dict[str, Any]]:
        """All failed-run records, ordered by (sample, controller)."""
        out: list[dict[str, Any]] = []
        if not self.runs_dir.is_dir():
            return out
        for path in self.runs_dir.glob("*.error.json"):
            try:
                out.append(json.loads(path.read_text()))
            except (OSError, ValueError):
                continue
        out.sort(key=lambda r: (int(r.get("sample", -1)), str(r.get("controller", ""))))
        return out

    # results.csv
    def write_results(self, digest: str | None = None) -> Path:
        """Rebuild results.csv and timings.csv from the run and timing records (those of
        ``digest`` only, when given)."""
        records = [r for r in self.run_records()
                   if digest is None or r.get("config_digest") == digest]
        timings = []
        for r in records:
            t = self.read_timing(RunKey(int(r["sample"]), str(r["controller"])))
            if t is not None and t.get("config_digest") == r.get("config_digest"):
                timings.append(t)
        atomic_write_text(self.timings_path, timings_csv(timings))
        return self.write_results_of(records)

    def write_results_of(self, records: Iterable[Mapping[str, Any]]) -> Path:
        """Write results.csv of these run records (in the file's fixed order); the runs of
        the grasp design (their ``rows``) go to grasp_results.csv instead."""
        records = sorted(records, key=lambda r: (int(r["sample"]), str(r["controller"])))
        design = [r for r in records if "rows" in r]
        if design:
            atomic_write_text(self.root / GRASP_RESULTS, design_csv(design))
            if len(design) == len(records):
                return self.root / GRASP_RESULTS
        return atomic_write_text(self.results_path,
                                 results_csv([r for r in records if "rows" not in r]))

    def read_timing(self, key: RunKey) -> dict[str, Any] | None:
        try:
            data = json.loads(self.timing_path(key).read_text())
        except (OSError, ValueError):
            return None
        return data if isinstance(data, dict) else None

    # manifest
    def read_manifest(self) -> dict[str, Any]:
        if not self.manifest_path.is_file():
            return {}
        try:
            data = json.loads(self.manifest_path.read_text())
        except (OSError, ValueError):
            return {}
        return data if isinstance(data, dict) else {}

    def write_manifest(self, manifest: Mapping[str, Any]) -> Path:
        return atomic_write_text(self.manifest_path, _json_dumps(dict(manifest)))


# --- tidy table ---------------------------------------------------------------------------
def _cell(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)  # shortest string that reads back to the same float
    if value is None:
        return ""
    return str(value)


def result_rows(records: Iterable[Mapping[str, Any]]) -> tuple[list[str], list[list[str]]]:
    """Columns and rows of results.csv from run records (one row per grasp)."""
    records = list(records)
    extra: list[str] = []
    present: set[str] = set()
    for r in records:
        for row in r.get("records", []):
            present.update(row)
            extra.extend(k for k in row if k not in RECORD_FIELDS and k not in extra
                         and k not in RUN_FIELDS)
    # An optional column (GraspRecord's outcome) only when some run set it.
    columns = (list(RUN_FIELDS) + [f for f in RECORD_FIELDS
                                   if f in present or f not in OPTIONAL_FIELDS] + extra)
    rows = []
    for r in records:
        for row in sorted(r.get("records", []), key=lambda x: int(x["grasp"])):
            values = {"sample": int(r["sample"]), "object": r.get("object", ""),
                      "controller": r["controller"], **row}
            rows.append([_cell(values.get(c)) for c in columns])
    return columns, rows


GRASP_RESULTS = "grasp_results.csv"
"""The grasp design's table (experiments.grasp_design): a row per sample x k x controller."""


def design_csv(records: Iterable[Mapping[str, Any]]) -> str:
    """grasp_results.csv of the grasp design's run records, in (sample, k, controller) order
    as the runs list them; the columns of the first row, then any others."""
    rows = [row for r in records for row in r.get("rows", [])]
    columns: list[str] = []
    for row in rows:
        columns.extend(k for k in row if k not in columns)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(row.get(c)) for c in columns])
    return buf.getvalue()


def results_csv(records: Iterable[Mapping[str, Any]]) -> str:
    columns, rows = result_rows(records)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    writer.writerows(rows)
    return buf.getvalue()


def timings_csv(timings: Iterable[Mapping[str, Any]]) -> str:
    """timings.csv: sample, controller, grasp and the phase times (s) of each grasp."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["sample", "controller", "grasp", *TIMING_FIELDS])
    for t in sorted(timings, key=lambda t: (int(t["sample"]), str(t["controller"]))):
        for row in sorted(t.get("records", []), key=lambda x: int(x["grasp"])):
            writer.writerow([int(t["sample"]), t["controller"], int(row["grasp"]),
                             *(_cell(row.get(k)) for k in TIMING_FIELDS)])
    return buf.getvalue()


def measurements_digest(path: str | Path) -> str:
    """sha256 of results.csv without its timing columns: equal for equal seeds and settings
    (that of nothing when the file is not there: no run finished)."""
    if not Path(path).is_file():
        return hashlib.sha256(b"").hexdigest()
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        return hashlib.sha256(b"").hexdigest()
    keep = [i for i, c in enumerate(rows[0]) if c not in TIMING_FIELDS]
    h = hashlib.sha256()
    for row in rows:
        h.update(("\x1f".join(row[i] for i in keep) + "\n").encode("utf-8"))
    return h.hexdigest()


__all__ = [
    "RECORD_FIELDS",
    "RUN_FIELDS",
    "TIMING_FIELDS",
    "ExperimentStore",
    "RunKey",
    "atomic_write_bytes",
    "atomic_write_text",
    "check_writable",
    "config_digest",
    "measurements_digest",
    "result_rows",
    "results_csv",
    "run_name",
    "settings_differences",
    "timings_csv",
]
