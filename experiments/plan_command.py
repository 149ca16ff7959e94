"""``uagrasp plan``: a grasp for a real setup from a file of observed contacts.

    uagrasp plan --robot panda --contacts contacts.csv --out plan.json

The contacts file is CSV with a header naming the columns ``x,y,z,nx,ny,nz`` (world frame, m;
the outward surface normal) and optionally ``noise`` (each point's position noise std, m).
The command builds the belief, plans the controller's grasp from the robot's home posture with
:class:`~uagrasp.experiments.grasp_planner.GraspPlanner`, prints its status (converged, meets
its constraints, safe), times the trajectory within the joint limits and writes it (``.json``:
a ROS JointTrajectory's fields; ``.csv``: a column per joint and derivative). It exits 0 only
for a safe plan (1 for an unsafe one, whose playable part is written); bad input is one line,
``error: <message>``, exit 2 (uagrasp.errors.InputError).
"""

from __future__ import annotations

import argparse
import csv
import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from uagrasp.errors import InputError
from uagrasp.types import FloatArray

if TYPE_CHECKING:
    from uagrasp.experiments.grasp_planner import GraspPlanner

COLUMNS = ("x", "y", "z", "nx", "ny", "nz")
"""The contacts file's required columns (``noise`` is optional)."""


def read_contacts(path: str | Path) -> tuple[FloatArray, FloatArray, FloatArray | None,
                                             list[str]]:
    """(points (n, 3), normals (n, 3), noise (n,) or None, a label per row naming its file
    and line) of a contacts CSV; InputError naming a missing column or a bad value."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise InputError(f"{path}: cannot read the contacts file ({exc.strerror})") from None
    rows = list(csv.reader(line for line in text.splitlines() if line.strip()))
    if not rows:
        raise InputError(f"{path}: empty; expected a header {','.join(COLUMNS)}[,noise]")
    header = [h.strip().lower() for h in rows[0]]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise InputError(f"{path}: missing column {missing[0]!r} (header {rows[0]}; expected "
                         f"{','.join(COLUMNS)}[,noise])")
    wanted = [*COLUMNS, "noise"] if "noise" in header else list(COLUMNS)
    index = [header.index(c) for c in wanted]
    values, labels = [], []
    for line, row in enumerate(rows[1:], start=2):
        label = f"{path} line {line}"
        if len(row) < len(header):
            raise InputError(f"{label}: {len(row)} values, the header has {len(header)}")
        values.append([_number(row[i], c, label) for i, c in zip(index, wanted)])
        labels.append(label)
    if not values:
        raise InputError(f"{path}: no contacts below the header")
    data = np.array(values, dtype=float)
    return data[:, :3], data[:, 3:6], (data[:, 6] if len(wanted) > 6 else None), labels


def _number(text: str, column: str, label: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise InputError(f"{label}: {column} is not a finite number ({text.strip()!r})")
    return value


def _floats(counts: tuple[int, ...], what: str) -> Callable[[str], list[float]]:
    """An argparse type: comma-separated finite numbers, as many as one of ``counts``."""

    def parse(text: str) -> list[float]:
        try:
            values = [float(v) for v in text.split(",")]
        except ValueError:
            values = []
        if len(values) not in counts or not all(math.isfinite(v) for v in values):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return values

    parse.__name__ = what
    return parse


def add_plan_arguments(p: argparse.ArgumentParser) -> None:
    """The arguments of ``uagrasp plan``."""
    p.add_argument("--robot", metavar="NAME|FILE", default="schunk_sdh",
                   help="robot preset (schunk_sdh, panda, panda_allegro) or a robot TOML file "
                        "(default schunk_sdh)")
    p.add_argument("--contacts", metavar="FILE.csv", required=True,
                   help="observed contacts: CSV with columns x,y,z,nx,ny,nz[,noise] (world "
                        "frame, m; outward normals; noise: position std, m)")
    p.add_argument("--controller", default="explore",
                   help="naive, explore, exploit or mixed (default explore)")
    p.add_argument("--base", type=_floats((3, 6), "X,Y,Z[,ROLL,PITCH,YAW]"), default=None,
                   metavar="X,Y,Z[,R,P,Y]", help="world pose of the robot's URDF root (m, rad; "
                   "default the preset's)")
    p.add_argument("--table", type=_floats((1, 3, 5, 6), "TOP | X,Y,TOP[,SX,SY[,YAW]]"),
                   default=None, metavar="TOP|X,Y,TOP[,SX,SY[,YAW]]",
                   help="the table: its top's height, centre, size and yaw (m, rad; default "
                        "the preset's table_top, centre (0, -0.8), 1.2 x 0.7 m)")
    p.add_argument("--box", type=_floats((6, 7), "X,Y,Z,SX,SY,SZ[,YAW]"), action="append",
                   default=[], metavar="X,Y,Z,SX,SY,SZ[,YAW]",
                   help="a box obstacle: centre and size (m), yaw (rad); repeatable")
    p.add_argument("--start", default=None, metavar="HOME",
                   help="the home posture the plan starts from (default the loop's, "
                        "top_down)")
    p.add_argument("--dt", type=float, default=0.01, help="seconds between the trajectory's "
                   "samples (default 0.01)")
    p.add_argument("--out", default="plan.json", metavar="FILE.json|FILE.csv",
                   help="the timed trajectory (default plan.json)")


def _setup(args: argparse.Namespace) -> GraspPlanner:
    """The GraspPlanner of the command line."""
    from uagrasp.experiments.grasp_planner import GraspPlanner, Table
    from uagrasp.robot.presets import get_preset
    from uagrasp.robot.world import Box, WorldObject, pose

    preset, _ = get_preset(args.robot)
    table = Table(top=preset.table_top)
    t = args.table
    if t is not None:
        top = t[0] if len(t) == 1 else t[2]
        center = (table.center if len(t) == 1 else (t[0], t[1]))
        size = (t[3], t[4]) if len(t) >= 5 else table.size
        table = Table(top=top, center=center, size=size, yaw=t[5] if len(t) == 6 else 0.0)
    boxes = [WorldObject(f"box{i}", Box((b[3], b[4], b[5])),
                         pose((b[0], b[1], b[2]), b[6] if len(b) == 7 else 0.0))
             for i, b in enumerate(args.box)]
    base = None if args.base is None else (args.base[:3], (args.base[3:] or [0.0, 0.0, 0.0]))
    return GraspPlanner(args.robot, base=base, table=table, obstacles=boxes,
                        controller=args.controller)


def run_plan(args: argparse.Namespace) -> int:
    """``uagrasp plan``: 0 for a safe plan, 1 for an unsafe one (its playable part written)."""
    if not (math.isfinite(args.dt) and args.dt > 0):
        raise InputError(f"--dt must be > 0 s, got {args.dt!r}")
    out = Path(args.out)
    if out.suffix.lower() not in (".json", ".csv"):
        raise InputError(f"--out {out}: a trajectory is written as .json or .csv")
    points, normals, noise, labels = read_contacts(args.contacts)
    planner = _setup(args)
    belief = planner.belief(points, normals, noise, labels)
    start = planner.start_posture(args.start)
    print(f"robot {planner.robot.name}, {len(points)} contacts, table top "
          f"{planner.workspace.table_top:.3f} m, {len(planner.workspace.obstacles)} obstacles, "
          f"controller {planner.controller.name}, start {args.start or 'the loop home'}")
    plan = planner.plan(belief, start)
    print(f"plan: {len(plan.knots) - 1} knots, {plan.status} ({plan.planned.seconds:.2f} s)")
    timed = planner.timed(plan, args.dt)
    timed.write(out)
    print(f"trajectory: {len(timed.joint_names)} joints, {len(timed.times)} points, "
          f"{timed.duration:.2f} s (TOPP-RA {timed.seconds:.2f} s) -> {out}")
    if not plan.safe:
        print("not safe: the trajectory written stops before where the check stopped")
    return 0 if plan.safe else 1


__all__ = ["COLUMNS", "add_plan_arguments", "read_contacts", "run_plan"]
