"""GraspPlanner, the planning API of a real setup: what a plan reads is true.

On every preset, 20 random beliefs of objects standing near the table are planned with the
defaults a user gets (the preset's planner settings, the loop's solver); every plan that reads
safe passes an independent dense check: the planned knots interpolated in joint space so that
no body point moves more than ~1 mm between samples (``Robot.motion_bound``), with coal's
distances (``ProximityModel.distances``: the table, the obstacle and the robot's self pairs) all
positive. At least 95 % of the default plans are safe.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from uagrasp.errors import InputError
from uagrasp.experiments.grasp_planner import GraspPlanner, Table
from uagrasp.robot.presets import PRESETS
from uagrasp.robot.proximity import ProximityModel
from uagrasp.robot.world import Box, WorldObject, pose

STEP = 1e-3  # m: the dense check's largest body motion between samples


def random_belief_data(preset_name: str, rng: np.random.Generator
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Contacts (6, 3) and normals on the sides and top of an upright cylinder standing on the
    preset's table, its centre uniform in the preset's object region."""
    p = PRESETS[preset_name]
    c = np.array([rng.uniform(*p.x_range), rng.uniform(*p.y_range), p.table_top])
    r, h = rng.uniform(0.025, 0.05), rng.uniform(0.06, 0.15)
    a = np.sort(rng.uniform(0, 2 * np.pi, 5))
    pts = np.vstack([np.c_[r * np.cos(a), r * np.sin(a), rng.uniform(0.2, 0.9, 5) * h],
                     [[0.0, 0.0, h]]]) + c
    nrm = np.vstack([np.c_[np.cos(a), np.sin(a), np.zeros(5)], [[0.0, 0.0, 1.0]]])
    return pts, nrm


def dense_clear(planner: GraspPlanner, knots: np.ndarray) -> bool:
    """Every sample of the knots' straight segments, ~1 mm of body motion apart, keeps every
    distance (table, obstacles, self pairs; coal) above 0."""
    robot = planner.robot
    pairs = ProximityModel(robot, planner.workspace.known_objects, self_pairs=robot.self_pairs)
    for a, b in itertools.pairwise(knots):
        n = max(1, int(np.ceil(robot.motion_bound(b - a).max() / STEP)))
        for t in np.linspace(0.0, 1.0, n + 1):
            if pairs.distances(a + t * (b - a)).min() <= 0.0:
                return False
    return True


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(PRESETS))
def test_safe_plans_pass_a_dense_check_and_default_plans_are_safe(name: str) -> None:
    crate = WorldObject("crate", Box((0.1, 0.1, 0.1)), pose((0.45, -1.0, 0.74)))
    planner = GraspPlanner(name, obstacles=(crate,))
    rng = np.random.default_rng(32)
    safe = 0
    for _ in range(20):
        plan = planner.plan(planner.belief(*random_belief_data(name, rng)))
        if plan.safe:
            safe += 1
            assert dense_clear(planner, plan.knots), plan.status
        else:  # what is played is the cut: clear too
            assert dense_clear(planner, plan.trajectory)
    assert safe >= 19, f"{name}: {safe} of 20 default plans safe"


def test_the_preset_defaults_go_under_the_users_settings() -> None:
    assert GraspPlanner("panda").settings.planner.collision_constraints == 1
    mine = GraspPlanner("panda", planner={"collision_constraints": 0, "n_knots": 8})
    assert mine.settings.planner.collision_constraints == 0 and mine.settings.planner.n_knots == 8
    assert GraspPlanner("schunk_sdh").settings.planner == GraspPlanner(
        "schunk_sdh", planner={}).settings.planner


def test_the_setup_places_the_robot_table_and_obstacles() -> None:
    from uagrasp.robot import Kinematics

    moved = GraspPlanner("panda", base=((0.1, -0.15, 0.70), (0.0, 0.0, -np.pi / 2)),
                         table=Table(top=0.70, center=(0.1, -0.8)),
                         obstacles=(WorldObject("post", Box((0.05, 0.05, 0.3)),
                                                pose((0.4, -0.9, 0.85))),))
    here = GraspPlanner("panda")
    palm = here.robot.hand.palm_center
    a, b = Kinematics(moved.robot).state(moved.robot.home), Kinematics(here.robot).state(
        here.robot.home)
    np.testing.assert_allclose(a.positions[a.index(palm)] - b.positions[b.index(palm)],
                               [0.1, 0.0, 0.01], atol=1e-9)
    assert moved.workspace.table_top == pytest.approx(0.70)
    assert [o.name for o in moved.planner.known_world.obstacles] == ["table", "post"]


def test_a_plan_starts_where_it_is_told_and_check_reads_the_truth_of_a_path() -> None:
    planner = GraspPlanner("schunk_sdh", planner={"n_knots": 6, "grasp_knots": 3,
                                                   "align_knots": 4, "variance_knots": 3})
    belief = planner.belief(*random_belief_data("schunk_sdh", np.random.default_rng(0)))
    start = planner.start_posture("urdf")
    plan = planner.plan(belief, "urdf")
    np.testing.assert_array_equal(plan.knots[0], start)
    np.testing.assert_array_equal(plan.start, start)
    assert planner.plan(belief).start.tolist() == planner.start_posture().tolist()
    still = planner.check(np.repeat(start[None], 3, 0))
    assert still.safe and still.stop is None
    # down through the table: stops, naming the table
    down = planner.robot.home.copy()
    down[1] += 1.2
    hit = planner.check(np.array([planner.robot.home, np.clip(down, planner.robot.lower,
                                                               planner.robot.upper)]))
    assert not hit.safe and 0 < hit.stop < 1 and hit.touching


def test_bad_observations_and_setups_are_refused() -> None:
    planner = GraspPlanner("schunk_sdh")
    with pytest.raises(InputError, match="contact 1: the normal"):
        planner.belief([[0, -0.66, 0.75], [0, -0.66, 0.76]], [[0, 0, 1], [0, 0, 0]])
    with pytest.raises(InputError, match="contact 0: .* inside the table"):
        planner.belief([[0, -0.66, 0.60]], [[0, 0, 1]])
    with pytest.raises(InputError, match="contact points"):
        planner.belief([[0, np.nan, 0.75]], [[0, 0, 1]])
    with pytest.raises(InputError, match="reads the truth"):
        GraspPlanner("schunk_sdh", controller="oracle")
    with pytest.raises(InputError, match="base xyz"):
        GraspPlanner("panda", base=((0, 0), (0, 0, 0)))
