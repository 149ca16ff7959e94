"""loop.check_plan: the dry run of a plan against the known world, and the cut where it stops."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tests.robot.robot_helpers import overlapping_hand_configuration
from uagrasp.experiments.loop import GraspLoop, controller
from uagrasp.experiments.scenes import sample_scene
from uagrasp.experiments.settings import load_settings
from uagrasp.robot import ProximityModel, Robot, World


@pytest.fixture(scope="module")
def loop_and_plan():
    settings = load_settings(None, ["planner.n_knots=10", "loop.max_iterations=20",
                                    "loop.backend=proxsuite-sparse"])
    robot = Robot()
    scene = sample_scene(settings.scene, 0, seed=0)
    run = GraspLoop(settings, scene, controller("naive"), 0, robot)
    return run, run.plan(1).plan


def _crossing(run, plan):
    """The plan with two fingers driven into each other over its last three knots."""
    robot = run.robot
    self_model = ProximityModel(robot, (), self_pairs=robot.self_pairs)
    q_bad = overlapping_hand_configuration(robot, self_model, seed=3, depth=0.005)
    X = plan.trajectory.copy()
    hand = list(robot.hand_dofs)
    for k, w in zip((-3, -2, -1), (0.5, 0.8, 1.0)):
        X[k, hand] = (1 - w) * X[k, hand] + w * q_bad[hand]
    return replace(plan, trajectory=X)


def test_a_crossing_plan_is_cut_where_its_dry_run_stopped(loop_and_plan):
    """A plan whose fingers cross stops in its dry run (the robot and the table only); it is
    kept for the warm start but play() follows it only up to its dry run's stop: the real play
    cannot stop at the robot or the table on that cut, and the grasp goes on to close(). Its
    status says so: checked, not safe."""
    run, plan = loop_and_plan
    bodies = {b.name for b in run.robot.bodies}
    bad = _crossing(run, plan)
    dry = run.planner.check(bad.trajectory)
    assert dry.contacts and all(c.other in bodies or c.other == run.scene.table.name
                                for c in dry.contacts)
    planned = run.planner.finish(bad)
    assert planned.replanned == 2 and planned.plan is bad and planned.safe is False
    cut = planned.trajectory
    assert 0 < dry.time < len(bad.trajectory) - 1
    np.testing.assert_allclose(cut[-1], dry.q)
    np.testing.assert_allclose(cut[:-1], bad.trajectory[:int(dry.time) + 1])
    real = run.rollout.world.play(cut)
    assert not any(c.other in bodies or c.other == run.scene.table.name for c in real.contacts)
    # standing still at home passes the check: safe
    still = replace(plan, trajectory=np.repeat(run.robot.home[None], len(plan.trajectory), 0))
    assert run.planner.finish(still).safe is True


def test_the_dry_run_knows_only_the_robot_and_the_table(loop_and_plan):
    """The known world holds no object: the hidden truth never reaches the planner."""
    run, _ = loop_and_plan
    known = run.planner.known_world
    assert isinstance(known, World) and known.true_object is None
    assert [o.name for o in known.obstacles] == [run.scene.table.name]
    assert known.tol == pytest.approx(2.5 * run.rollout.world.tol)


def test_check_plan_off_plays_every_plan_as_planned(loop_and_plan):
    """With loop.check_plan = false even the crossing plan is played as planned, and its
    status does not claim it safe: unchecked (None)."""
    run, plan = loop_and_plan
    off = replace(run.settings, loop=replace(run.settings.loop, check_plan=False))
    run = GraspLoop(off, run.scene, run.ctrl, 0, run.robot)
    bad = _crossing(run, plan)
    planned = run.planner.finish(bad)
    assert planned.plan is bad and planned.replanned == 0 and planned.play_trajectory is None
    assert planned.safe is None and planned.trajectory is bad.trajectory


def test_bad_plan_check_settings_name_the_key():
    from uagrasp.errors import ConfigError

    for bad in ("loop.check_plan=maybe", "loop.repair_rounds=1"):
        # a removed setting is an unknown key, named as such
        with pytest.raises(ConfigError, match=bad.split("=")[0].split(".")[1]):
            load_settings(None, [bad])
