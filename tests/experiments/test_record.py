"""One record of columns: a field added to GraspRecord reaches results.csv, timings.csv and the
report, with nothing else edited.

The test copies the package, adds three lines to the copy's experiments/record.py (a metric, a
phase time and a plain column) and runs a one-grasp sweep and its report with the copy.
"""

from __future__ import annotations

import csv
import importlib
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import uagrasp
from uagrasp.experiments import record
from uagrasp.experiments.record import GraspRecord
from uagrasp.experiments.store import RECORD_FIELDS, TIMING_FIELDS, result_rows

NEW_FIELDS = '''
    probe_metric: float = metric("a metric of the test", default=0.25)
    t_probe: float = timing()
    probe_flag: int = column(7)
'''


def _package_copy(tmp: Path) -> Path:
    """The installed package's tree (setup.py's layout: uagrasp/ with robot/, gpisp/, ...
    inside) copied under ``tmp``; returns the folder to put on sys.path."""
    root = Path(uagrasp.__file__).parent
    dest = tmp / "pkg" / "uagrasp"
    dest.mkdir(parents=True)
    for f in root.iterdir():
        if f.is_file():
            shutil.copy2(f, dest / f.name)
    for sub in ("robot", "gpisp", "taskspace", "experiments", "urdf"):
        src = Path(str(importlib.import_module(f"uagrasp.{sub}").__file__)).parent
        shutil.copytree(src, dest / sub, ignore=shutil.ignore_patterns("__pycache__"))
    return tmp / "pkg"


def test_the_columns_are_the_record_fields() -> None:
    names = [f for f in GraspRecord.__dataclass_fields__]
    assert set(RECORD_FIELDS) | set(TIMING_FIELDS) == set(names)
    assert all(f.startswith("t_") for f in TIMING_FIELDS)
    assert "replanned" in RECORD_FIELDS  # the column the old list lacked
    assert record.METRICS == ("eps", "omega") and record.PHASES[0] == "plan"
    # results.csv writes the record's columns in field order, the timings left out
    columns, _ = result_rows([{"sample": 0, "object": "small", "controller": "naive",
                               "records": [{k: v for k, v in GraspRecord(grasp=1).row().items()
                                            if k not in TIMING_FIELDS}]}])
    assert columns[3:] == [f for f in RECORD_FIELDS if f not in record.OPTIONAL_FIELDS]
    # the grasp's outcome is a column only when a run set it (outcome.lift), and so are the
    # predicted information gain and its study's columns (loop.candidate_plans > 1), and the
    # pads' columns (sensing.model other than body); the sensed counts are in every run
    assert {"lifted", "force_closure", "ferrari_canny", "fingers_in_contact", "predicted_gain",
            "gain_rank", "realised_gain", "pads_touched", "localised_contacts",
            "free_points"} == set(record.OPTIONAL_FIELDS)
    assert {"sensed_contacts", "unsensed_contacts"} <= set(RECORD_FIELDS)
    columns, _ = result_rows([{"sample": 0, "object": "small", "controller": "naive",
                                  "records": [{"grasp": 1, "lifted": 1, "force_closure": 0}]}])
    assert "lifted" in columns and "force_closure" in columns and "ferrari_canny" not in columns


@pytest.mark.slow
def test_a_field_added_to_the_record_reaches_every_output(tmp_path: Path) -> None:
    pkg = _package_copy(tmp_path)
    path = pkg / "uagrasp" / "experiments" / "record.py"
    text = path.read_text()
    anchor = "    replanned: int = column(0)\n"
    assert anchor in text
    path.write_text(text.replace(anchor, anchor + NEW_FIELDS.lstrip("\n")))
    out = tmp_path / "exp"
    code = textwrap.dedent(f"""
        import uagrasp
        assert uagrasp.__file__.startswith({str(pkg)!r}), uagrasp.__file__
        from uagrasp.experiments.report import make_report
        from uagrasp.experiments.runner import run_sweep
        from uagrasp.experiments.settings import load_settings
        s = load_settings(None, ["planner.n_knots=8", "loop.max_iterations=3",
                                 "metrics.resolution=16", "metrics.surface_samples=100",
                                 "loop.grasps=1", "scene.objects=['small']"])
        r = run_sweep(s, {str(out)!r}, samples=1, controllers=["naive"], workers=1,
                      progress=False)
        assert not r.failed, r.failed
        make_report({str(out)!r})
    """)
    env = {**os.environ, "PYTHONPATH": str(pkg), "UAGRASP_KERNELS": "numpy"}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                          cwd=tmp_path, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    with open(out / "results.csv", newline="") as f:
        row = next(csv.DictReader(f))
    assert row["probe_metric"] == "0.25" and row["probe_flag"] == "7" and "t_probe" not in row
    with open(out / "timings.csv", newline="") as f:
        timing = next(csv.DictReader(f))
    assert float(timing["t_probe"]) == 0.0 and "probe_metric" not in timing
    summary = (out / "summary.md").read_text()
    assert "Mean probe_metric" in summary  # the per-object table of the metrics
    speed = next(line for line in summary.splitlines() if line.startswith("| controller | plan"))
    assert "| probe |" in speed  # the phase table
