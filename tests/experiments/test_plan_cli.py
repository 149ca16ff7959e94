"""``uagrasp plan``: a contacts file in, the plan's status printed, a timed trajectory out; exit 0
only for a safe plan, bad input one line (``error: ...``, exit 2)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from uagrasp.experiments.cli import build_parser, main, resolve_settings
from uagrasp.robot.presets import load_robot
from uagrasp.robot.timing import actuated_joints, joint_limits

HEADER = "x,y,z,nx,ny,nz"
# a 6 cm box standing on the table in front of the arm: its sides and top
CONTACTS = """x,y,z,nx,ny,nz,noise
0.03,-0.66,0.74,1,0,0,0.002
-0.03,-0.66,0.74,-1,0,0,0.002
0.0,-0.63,0.74,0,1,0,0.002
0.0,-0.69,0.74,0,-1,0,0.002
0.0,-0.66,0.79,0,0,1,0.002
"""


def test_plan_writes_a_trajectory_of_every_joint_within_the_limits(tmp_path: Path, capsys
                                                                   ) -> None:
    contacts = tmp_path / "contacts.csv"
    contacts.write_text(CONTACTS)
    out = tmp_path / "plan.json"
    code = main(["plan", "--robot", "schunk_sdh", "--contacts", str(contacts), "--out", str(out),
                 "--box", "0.45,-1.0,0.74,0.1,0.1,0.1"])
    printed = capsys.readouterr().out
    assert "converged" in printed and "meets its constraints" in printed and "safe" in printed
    assert code == (0 if "safe yes" in printed else 1)
    assert code == 0, printed  # this box is planned safely
    data = json.loads(out.read_text())
    robot = load_robot("schunk_sdh")
    assert data["joint_names"] == [j[0] for j in actuated_joints(robot)]
    assert "sdh_f2_knuckle" in data["joint_names"]
    times = np.array([p["time_from_start"] for p in data["points"]])
    assert times[0] == 0.0 and np.all(np.diff(times) > 0)
    lim = joint_limits(robot)
    vel = np.array([p["velocities"] for p in data["points"]])
    acc = np.array([p["accelerations"] for p in data["points"]])
    assert np.all(np.abs(vel) <= lim.joint_velocity + 1e-9)
    assert np.all(np.abs(acc) <= lim.joint_acceleration + 1e-9)
    assert np.abs(vel).max() > 0  # it moves


@pytest.mark.parametrize(("text", "message"), [
    ("x,y,z,nx,ny\n0,-0.66,0.74,1,0\n", "missing column 'nz'"),
    (f"{HEADER}\n0,-0.66,nan,1,0,0\n", "line 2: z is not a finite number"),
    (f"{HEADER}\n0,-0.66,0.74,1,0,0\n0,-0.66,0.78,0,0,0\n", "line 3: the normal .* is zero"),
    (f"{HEADER}\n0,-0.66,0.65,0,0,1\n", "line 2: .* inside the table"),
    (f"{HEADER}\n0,-0.66,0.74,1,0\n", "line 2: 5 values"),
    (f"{HEADER}\n", "no contacts"),
    (f"{HEADER},noise\n0,-0.66,0.74,1,0,0,-1\n", "noise must be > 0"),
])
def test_bad_contacts_get_one_line_naming_them(tmp_path: Path, capsys, text: str,
                                               message: str) -> None:
    import re

    contacts = tmp_path / "contacts.csv"
    contacts.write_text(text)
    out = tmp_path / "plan.json"
    code = main(["plan", "--contacts", str(contacts), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and not out.exists()
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert re.search(message, err), err


def test_bad_options_are_refused_before_planning(tmp_path: Path, capsys) -> None:
    contacts = tmp_path / "contacts.csv"
    contacts.write_text(CONTACTS)
    assert main(["plan", "--contacts", str(tmp_path / "missing.csv")]) == 2
    assert "cannot read" in capsys.readouterr().err
    assert main(["plan", "--contacts", str(contacts), "--out", str(tmp_path / "x.txt")]) == 2
    assert main(["plan", "--contacts", str(contacts), "--controller", "oracle"]) == 2
    assert "reads the truth" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # argparse: a base of two numbers
        main(["plan", "--contacts", str(contacts), "--base", "0,1"])


def test_robot_sets_its_planner_defaults_under_the_users_settings() -> None:
    """--robot panda plans with the Panda's constraint form; --set still overrides it, and the
    Schunk (the paper's experiment) keeps the defaults."""
    parser = build_parser()
    panda = resolve_settings(parser.parse_args(["run", "--robot", "panda"]))
    assert panda.planner.collision_constraints == 1
    mine = resolve_settings(parser.parse_args(["run", "--robot", "panda", "--set",
                                               "planner.collision_constraints=0"]))
    assert mine.planner.collision_constraints == 0
    schunk = resolve_settings(parser.parse_args(["run", "--robot", "schunk_sdh"]))
    default = resolve_settings(parser.parse_args(["run"]))
    assert schunk.planner == default.planner
