"""Where the pads touched (issue 33): summary.md's section on sensing.

From results.csv of runs whose sensing.model is not "body" (their ``pads_touched`` column):
per controller, the object contacts a sensor read and those only felt as a force (with the
wrench-localised and swept free-space observations when the runs made them), and per pad (or
sensing link) its share of the sensed contacts.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

from uagrasp.experiments.diagnosis import _rows_with

COLUMNS = ("sensed_contacts", "unsensed_contacts", "pads_touched")


def _int(v: str) -> int:
    try:
        return int(v)
    except ValueError:
        return 0


def sensing_rows(path: str | Path) -> list[dict[str, Any]]:
    """One row per controller: ``grasps``, ``sensed``, ``unsensed``, ``localised``, ``free``
    (totals over its grasps; the last two None when the runs had no such column) and ``pads``
    (a Counter of the sensors that read the contacts). [] without such runs."""
    rows = _rows_with(path, COLUMNS)
    out = []
    for c in sorted({r["controller"] for r in rows}):
        mine = [r for r in rows if r["controller"] == c]
        pads: Counter[str] = Counter()
        for r in mine:
            pads.update(p for p in r["pads_touched"].split(";") if p)
        row: dict[str, Any] = {"controller": c, "grasps": len(mine), "pads": pads}
        for key, column in (("sensed", "sensed_contacts"), ("unsensed", "unsensed_contacts"),
                            ("localised", "localised_contacts"), ("free", "free_points")):
            row[key] = (sum(_int(r[column]) for r in mine) if column in mine[0] else None)
        out.append(row)
    return out


def sensing_md(path: str | Path) -> list[str]:
    """summary.md's section "Where the pads touched" ([] for runs that sensed everywhere)."""
    rows = sensing_rows(path)
    if not rows:
        return []
    sensors = sorted({p for r in rows for p in r["pads"]})
    lines = ["## Where the pads touched", "",
             "Object contacts per grasp that a sensor read (sensing.model) and that were only "
             "felt as a force; of those, the ones localised from the wrist's wrench "
             "(sensing.unsensed \"wrench\"), and the swept free-space points observed outside "
             "(\"free\"). Then each pad's share of the read contacts.", "",
             "| controller | grasps | read / grasp | unsensed / grasp | localised | "
             "free points / grasp |", "|---|---|---|---|---|---|"]
    for r in rows:
        n = max(r["grasps"], 1)
        total = r["sensed"] + r["unsensed"]
        loc = "-" if r["localised"] is None else f"{r['localised']} of {r['unsensed']}"
        free = "-" if r["free"] is None else f"{r['free'] / n:.2f}"
        lines.append(f"| {r['controller']} | {r['grasps']} | {r['sensed'] / n:.2f} "
                     f"({r['sensed'] / max(total, 1):.0%}) | {r['unsensed'] / n:.2f} | {loc} | "
                     f"{free} |")
    lines += ["", "| controller | " + " | ".join(sensors) + " |",
              "|---|" + "---|" * len(sensors)]
    for r in rows:
        read = max(sum(r["pads"].values()), 1)
        lines.append(f"| {r['controller']} | "
                     + " | ".join(f"{r['pads'][p] / read:.0%}" for p in sensors) + " |")
    return lines + [""]


__all__ = ["COLUMNS", "sensing_md", "sensing_rows"]
