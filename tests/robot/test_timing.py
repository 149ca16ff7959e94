"""robot.timing: a plan timed within the joint limits by TOPP-RA, every actuated joint (mimic
joints from their drivers), on the plan's own straight segments, exported as a ROS
JointTrajectory's fields (JSON) and CSV."""

from __future__ import annotations

import csv
import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from uagrasp.errors import InputError
from uagrasp.robot.model import Robot
from uagrasp.robot.presets import PANDA, SCHUNK_SDH, preset_from_mapping
from uagrasp.robot.timing import actuated_joints, joint_limits, time_parametrize


@pytest.fixture(scope="module")
def schunk() -> Robot:
    from uagrasp.robot.presets import build_robot

    return build_robot(SCHUNK_SDH)


def _knots(robot: Robot, n: int = 6, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    steps = rng.normal(0.0, 0.15, (n - 1, robot.nq))
    Q = robot.home + np.vstack([np.zeros(robot.nq), np.cumsum(steps, axis=0)])
    Q[2] = Q[1]  # a repeated knot: a segment of zero length
    return np.clip(Q, robot.lower, robot.upper)


def test_every_actuated_joint_is_exported_with_the_mimic_relation(schunk: Robot) -> None:
    names = [j[0] for j in actuated_joints(schunk)]
    assert "sdh_f2_knuckle" in names and "sdh_f2_knuckle" not in schunk.dof_names
    assert set(names) == set(schunk.dof_names) | {"sdh_f2_knuckle"}
    timed = time_parametrize(schunk, _knots(schunk))
    assert timed.joint_names == tuple(names)
    f1, f2 = names.index("sdh_f1_knuckle"), names.index("sdh_f2_knuckle")
    # the URDF's mimic: f2 = -f1 (Pinocchio's scaling -1, offset 0)
    np.testing.assert_allclose(timed.positions[:, f2], -timed.positions[:, f1])
    np.testing.assert_allclose(timed.velocities[:, f2], -timed.velocities[:, f1])


def test_the_timing_keeps_the_limits_and_the_plans_path(schunk: Robot) -> None:
    Q = _knots(schunk)
    timed = time_parametrize(schunk, Q, dt=0.02)
    lim = joint_limits(schunk)
    assert np.all(np.diff(timed.times) > 0) and timed.times[0] == 0.0
    assert np.all(np.abs(timed.velocities) <= lim.joint_velocity + 1e-9)
    assert np.all(np.abs(timed.accelerations) <= lim.joint_acceleration + 1e-9)
    assert np.abs(timed.accelerations).max() > 0.9 * lim.acceleration.min()  # not needlessly slow
    own = [timed.joint_names.index(n) for n in schunk.dof_names]
    q = timed.positions[:, own]
    np.testing.assert_allclose(q[0], Q[0], atol=1e-12)
    np.testing.assert_allclose(q[-1], Q[-1], atol=1e-9)
    np.testing.assert_allclose(timed.velocities[[0, -1]], 0.0, atol=1e-9)
    # every sample lies on one of the straight segments the check passed, and every knot is a
    # sample (at rest)
    distinct = Q[[0, 1, 3, 4, 5]]
    for sample in q:
        gaps = []
        for a, b in itertools.pairwise(distinct):
            t = np.clip(np.dot(sample - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
            gaps.append(np.abs(sample - (a + t * (b - a))).max())
        assert min(gaps) < 1e-9
    for knot in distinct:
        k = int(np.argmin(np.abs(q - knot).max(axis=1)))
        assert np.abs(q[k] - knot).max() < 1e-9
        assert np.abs(timed.velocities[k]).max() < 1e-6


def test_json_has_a_joint_trajectorys_fields_and_csv_a_column_each(schunk: Robot,
                                                                   tmp_path: Path) -> None:
    timed = time_parametrize(schunk, _knots(schunk, 3))
    data = json.loads(timed.write(tmp_path / "plan.json").read_text())
    assert set(data) == {"joint_names", "points"}
    assert data["joint_names"] == list(timed.joint_names)
    point = data["points"][-1]
    assert set(point) == {"positions", "velocities", "accelerations", "time_from_start"}
    assert point["time_from_start"] == pytest.approx(timed.duration)
    assert len(point["positions"]) == len(timed.joint_names)
    with timed.write(tmp_path / "plan.csv").open() as f:
        rows = list(csv.reader(f))
    assert rows[0][0] == "time_from_start" and len(rows[0]) == 1 + 3 * len(timed.joint_names)
    assert len(rows) == 1 + len(timed.times)
    np.testing.assert_allclose(np.array(rows[1:], dtype=float)[:, 1:1 + len(timed.joint_names)],
                               timed.positions)
    with pytest.raises(InputError, match="json or .csv"):
        timed.write(tmp_path / "plan.txt")


def test_standing_still_is_one_point_and_bad_knots_are_refused(schunk: Robot) -> None:
    timed = time_parametrize(schunk, np.repeat(schunk.home[None], 4, 0))
    assert len(timed.times) == 1 and timed.duration == 0.0
    with pytest.raises(InputError, match="trajectory"):
        time_parametrize(schunk, np.full((3, schunk.nq), np.nan))
    outside = np.repeat(schunk.home[None], 2, 0)
    outside[1, 0] = schunk.upper[0] + 0.5
    with pytest.raises(InputError, match="outside its limits"):
        time_parametrize(schunk, outside)


def test_acceleration_limits_come_from_the_preset_and_its_file() -> None:
    assert PANDA.acceleration_limit > 0 and dict(PANDA.acceleration_limits)
    preset = preset_from_mapping({"name": "x", "urdf": "x.urdf", "hand": {},
                                  "acceleration_limit": 3.0,
                                  "acceleration_limits": {"j1": 0.5},
                                  "planner": {"collision_constraints": 1}})
    assert preset.acceleration_limit == 3.0 and preset.acceleration_limits == (("j1", 0.5),)
    assert preset.planner == (("collision_constraints", 1.0),)
    with pytest.raises(InputError, match=r"\[planner\].*numbers"):
        preset_from_mapping({"name": "x", "urdf": "x.urdf", "hand": {},
                             "planner": {"n_knots": "many"}})
