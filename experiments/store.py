"""The results store of an experiment: one directory, written so that a sweep can be resumed.

Layout of an experiment directory ``DIR``::

    config.toml                     the resolved settings (Settings.to_toml(); load_settings reads)
    manifest.json                   versions, git revision, command line, machine, times, seed
    runs/<sample>_<controller>.json        one finished run: its per-grasp records
    runs/<sample>_<controller>.error.json  one failed run: the exception and its traceback
    results.csv                     tidy: one row per sample x controller x grasp
    recordings/<sample>_<controller>.html  meshcat recordings (``--record``)
    figures/, paired_tests.csv, summary.md the report (experiments.report)

Every file is written atomically (a temporary file in the same directory, then ``os.replace``):
a sweep killed at any moment leaves only complete files, and the finished runs are exactly the
``runs/*.json`` records. ``results.csv`` is always rebuilt from the run records in a fixed order
(sample, then controller name, then grasp) with exact float formatting, so the same seed and
settings give the same file, however the runs were scheduled or resumed.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import tempfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uagrasp.errors import InputError

if TYPE_CHECKING:  # settings pull in the planner; reading results does not need them
    from uagrasp.experiments.settings import Settings

FORMAT = 1
"""Version of the run-record format."""

RUN_FIELDS = ("sample", "object", "controller")
"""The run-level columns of results.csv, before the per-grasp record fields."""

RECORD_FIELDS = (
    "grasp", "eps", "omega", "iou", "chamfer", "n_contacts", "n_observations", "bodies",
    "table_hit", "closed", "plan_status", "plan_iterations", "biased",
    "t_plan", "t_play", "t_close", "t_update", "t_metrics",
    "v_star", "first_touch", "self_stop", "top_contacts", "side_contacts", "bottom_contacts",
    "v_contact", "d_earlier", "min_height", "candidates",
)
"""GraspRecord.row() keys, in the order results.csv writes them (unknown extra keys follow)."""

TIMING_FIELDS = ("t_plan", "t_play", "t_close", "t_update", "t_metrics")
"""Wall-clock columns (seconds): the only columns that differ between two runs of one seed."""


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
    """Write ``data`` to ``path`` atomically: readers see the old file or the whole new one."""
    path = Path(path)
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
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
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

    # set-up and identity
    def prepare(self, settings: Settings, seed: int) -> None:
        """Make the directory, check it is writable and belongs to this experiment, write config.

        Raises:
            InputError: the directory is not writable, or it holds an experiment with other
                settings or another seed (naming the differences).
        """
        check_writable(self.root)
        self.check_same_experiment(settings, seed)
        self.runs_dir.mkdir(exist_ok=True)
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
                                 f"settings ({'; '.join(diff)}); use another --out to start a "
                                 f"new experiment")
        manifest = self.read_manifest()
        if manifest and "seed" in manifest and int(manifest["seed"]) != int(seed):
            raise InputError(f"output directory {self.root} holds an experiment with seed "
                             f"{manifest['seed']}, not {seed}; use another --out")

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
        return path

    def write_error(self, record: Mapping[str, Any]) -> Path:
        key = RunKey(int(record["sample"]), str(record["controller"]))
        return atomic_write_text(self.error_path(key), _json_dumps(dict(record)))

    def write_recording(self, key: RunKey, html: bytes) -> Path:
        return atomic_write_bytes(self.recording_path(key), html)

    def run_records(self) -> list[dict[str, Any]]:
        """All finished run records, ordered by (sample, controller)."""
        out = []
        if not self.runs_dir.is_dir():
            return out
        for path in self.runs_dir.glob("*.json"):
            if path.name.endswith(".error.json"):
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
        out = []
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
        """Rebuild results.csv from the run records (those of ``digest`` only, when given)."""
        records = [r for r in self.run_records()
                   if digest is None or r.get("config_digest") == digest]
        return atomic_write_text(self.results_path, results_csv(records))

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
    for r in records:
        for row in r.get("records", []):
            extra.extend(k for k in row if k not in RECORD_FIELDS and k not in extra
                         and k not in RUN_FIELDS)
    columns = list(RUN_FIELDS) + list(RECORD_FIELDS) + extra
    rows = []
    for r in records:
        for row in sorted(r.get("records", []), key=lambda x: int(x["grasp"])):
            values = {"sample": int(r["sample"]), "object": r.get("object", ""),
                      "controller": r["controller"], **row}
            rows.append([_cell(values.get(c)) for c in columns])
    return columns, rows


def results_csv(records: Iterable[Mapping[str, Any]]) -> str:
    columns, rows = result_rows(records)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    writer.writerows(rows)
    return buf.getvalue()


def measurements_digest(path: str | Path) -> str:
    """sha256 of results.csv without its timing columns: equal for equal seeds and settings."""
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
]
