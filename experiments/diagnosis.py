"""Where and how each controller's grasps touched (docs/paper/diagnosis.md), from the
diagnosis columns of results.csv (experiments.loop.GraspRecord): a table of summary.md."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from uagrasp.errors import ConfigError, InputError
from uagrasp.experiments.results import _controller_rank
from uagrasp.types import FloatArray

# Columns of the per-grasp diagnosis (experiments.loop.GraspRecord), when results.csv has them.
DIAGNOSIS_COLUMNS = ("first_touch", "self_stop", "top_contacts", "side_contacts",
                     "bottom_contacts", "v_contact", "d_earlier", "min_height")


def _rows_with(path: str | Path, columns: tuple[str, ...]) -> list[dict[str, str]]:
    """The rows of results.csv at ``path``; [] when there is no such file or it lacks any of
    ``columns`` (results of an older version)."""
    if not Path(path).is_file():
        return []
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        if not set(columns) <= set(reader.fieldnames or []):
            return []
        return list(reader)


def diagnosis_rows(path: str | Path, n_knots: int = 20, grasp_knots: int = 5
                   ) -> list[dict[str, Any]]:
    """Where and how each controller's grasps touched (docs/paper/diagnosis.md), from
    results.csv: one row per controller. Shares are of grasps unless said otherwise."""
    rows = _rows_with(path, DIAGNOSIS_COLUMNS)
    if not rows:
        return []
    import warnings

    # A column with no finite value (no contact yet, no first touch) is reported as nan, which
    # is its meaning: numpy's "All-NaN slice" / "Mean of empty slice" warnings say nothing more.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return _diagnosis_rows(rows, n_knots, grasp_knots)


def _diagnosis_rows(rows: list[dict[str, str]], n_knots: int, grasp_knots: int
                    ) -> list[dict[str, Any]]:
    out = []
    for c in sorted({r["controller"] for r in rows}, key=_controller_rank):
        rs = [r for r in rows if r["controller"] == c]

        def col(name: str, rs: list[dict] = rs) -> FloatArray:
            def num(v: str) -> float:
                low = v.strip().lower()
                return float(low == "true") if low in ("true", "false") else float(v or "nan")
            return np.array([num(r[name]) for r in rs])

        obs = col("n_observations")
        faces = np.array([col("top_contacts").sum(), col("side_contacts").sum(),
                          col("bottom_contacts").sum()])
        d = col("d_earlier")
        touch = col("first_touch")
        height = col("min_height")
        bodies: dict[str, int] = {}
        for r in rs:
            for b in filter(None, r["bodies"].split(";")):
                bodies[b] = bodies.get(b, 0) + 1
        top_bodies = sorted(bodies.items(), key=lambda kv: -kv[1])[:3]
        n_b = max(sum(bodies.values()), 1)
        out.append({
            "controller": c, "grasps": len(rs),
            "observations per grasp": float(np.mean(obs)),
            "grasps with no observation": float(np.mean(obs == 0)),
            "close() runs": float(np.mean(col("closed"))),
            "table stops": float(np.mean(col("table_hit") * (obs == 0))),
            "self stops": float(np.mean(col("self_stop"))),
            "biased plans": float(np.mean(col("biased"))),
            # loop.check_plan (older results have no such column): plans whose dry run stopped
            # at the robot or the table, then repaired (1) or cut where it stopped (2).
            **({"plans repaired by the plan check": float(np.mean(col("replanned") == 1)),
                "plans cut where their dry run stopped": float(np.mean(col("replanned") == 2))}
               if "replanned" in rs[0] else {}),
            "top / side / bottom contacts": faces / max(faces.sum(), 1),
            "V at the new contact (median)": float(np.nanmedian(col("v_contact"))),
            "new contact within 5 mm of an earlier one": float(np.mean(d[np.isfinite(d)] < 0.005))
            if np.any(np.isfinite(d)) else float("nan"),
            "distance to earlier contacts (median, mm)": 1e3 * float(np.nanmedian(d)),
            "lowest contact < 3 cm above the table": float(np.mean(
                height[np.isfinite(height)] < 0.03)),
            "first touch knot (median)": float(np.nanmedian(touch)),
            f"first touch before knot {n_knots - grasp_knots}": float(np.mean(
                touch[np.isfinite(touch)] < n_knots - grasp_knots)),
            "touching bodies": ", ".join(f"{b} {100 * k / n_b:.0f} %" for b, k in top_bodies),
        })
    return out


COVERAGE_COLUMNS = ("low_contacts", "far_contacts", "faces", "coverage")
"""Columns of experiments.coverage in results.csv (issue 23), when it has them."""


def coverage_rows(path: str | Path, grasps: tuple[int, ...] = (5, 10, 20)
                  ) -> list[dict[str, Any]]:
    """Where the observations land, per object and controller, from results.csv: the share
    of all observations in the object's lower half, on each face (experiments.coverage.FACES),
    and the mean coverage of the exposed true surface after the given grasps (each run's last
    value carried forward when it stopped early). [] for results without the columns."""
    from uagrasp.experiments.coverage import FACES

    rows = _rows_with(path, COVERAGE_COLUMNS)
    out = []
    for obj in sorted({r["object"] for r in rows}):
        for c in sorted({r["controller"] for r in rows if r["object"] == obj},
                        key=_controller_rank):
            rs = [r for r in rows if r["object"] == obj and r["controller"] == c]
            n_obs = sum(int(r["n_observations"]) for r in rs)
            faces = [f for r in rs for f in filter(None, r["faces"].split(";"))]
            runs: dict[str, list[dict[str, str]]] = {}
            for r in rs:
                runs.setdefault(r["sample"], []).append(r)
            cover = {}
            for g in grasps:
                vals = []
                for run in runs.values():
                    done = [r for r in run if int(r["grasp"]) <= g]
                    if done:
                        vals.append(float(max(done, key=lambda r: int(r["grasp"]))["coverage"]))
                cover[g] = float(np.mean(vals)) if vals else float("nan")
            out.append({"object": obj, "controller": c, "runs": len(runs),
                        "observations": n_obs,
                        "lower half": sum(int(r["low_contacts"]) for r in rs) / max(n_obs, 1),
                        **{f: faces.count(f) / max(len(faces), 1) for f in FACES},
                        **{f"coverage @{g}": v for g, v in cover.items()}})
    return out


def _coverage_md(rows: list[dict[str, Any]]) -> list[str]:
    if not rows:
        return []
    keys = [k for k in rows[0] if k not in ("object", "controller")]
    lines = ["Per object and controller (experiments.coverage; it reads the truth, the "
             "controllers never do): the share of all observations in the lower half of the "
             "object's height and on each face (top, the side facing the robot, the far side, "
             "left, right, bottom), and the mean share of the exposed true surface within 3 cm "
             "of an observation after grasps 5, 10 and 20.", "",
             "| object | controller | " + " | ".join(keys) + " |",
             "|---|---|" + "---|" * len(keys)]
    for r in rows:
        cells = [str(r[k]) if isinstance(r[k], int) else f"{100 * r[k]:.1f} %" for k in keys]
        lines.append(f"| {r['object']} | {r['controller']} | " + " | ".join(cells) + " |")
    return lines + [""]


def _knots(directory: Path) -> tuple[int, int]:
    """(n_knots, grasp_knots) of the experiment's config.toml (the defaults without one), so
    that "first touch before the grasp knots" counts this run's grasp knots."""
    from uagrasp.experiments.settings import load_settings

    path = directory / "config.toml"
    try:
        planner = load_settings(path if path.is_file() else None).planner
    except (ConfigError, InputError):
        planner = load_settings().planner
    return planner.n_knots, planner.grasp_knots


def _diagnosis_md(rows: list[dict[str, Any]]) -> list[str]:
    if not rows:
        return []
    keys = [k for k in rows[0] if k != "controller"]
    lines = ["## Where the contacts land (diagnosis)", "",
             "| | " + " | ".join(r["controller"] for r in rows) + " |",
             "|---|" + "---|" * len(rows)]
    for k in keys:
        cells = []
        for r in rows:
            v = r[k]
            if isinstance(v, np.ndarray):
                cells.append(" / ".join(f"{100 * x:.0f} %" for x in v))
            elif isinstance(v, str):
                cells.append(v)
            elif isinstance(v, int):
                cells.append(str(v))
            elif k.startswith(("grasps with", "close", "table", "self", "biased", "new contact",
                               "lowest", "first touch before", "plans")):
                cells.append(f"{100 * v:.1f} %")
            elif "V at" in k:
                cells.append(f"{v:.2g}")
            else:
                cells.append(f"{v:.2f}")
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    return lines + [""]
