"""The grasp loop's policies: who gets the repeat bias, and where plans start."""

from __future__ import annotations

import numpy as np
import pytest

from uagrasp.experiments.loop import run_episode
from uagrasp.experiments.planner import Planner
from uagrasp.experiments.scenes import sample_scene
from uagrasp.experiments.settings import load_settings
from uagrasp.robot.model import Robot

GRASPS = 5


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot()


@pytest.fixture(scope="module")
def scene():
    return sample_scene(load_settings().scene, 0, seed=0)


def _episode(scene, robot, controller, *overrides):
    settings = load_settings(None, [f"loop.grasps={GRASPS}", *overrides])
    return run_episode(settings, scene, controller, seed=0, robot=robot)


def test_the_naive_controller_gets_the_repeat_bias_only_when_asked(scene, robot):
    """Paper IV-C adds the bias "for repeating explore cases": by default naive repeats.

    A repeat tolerance of 10 rad makes every plan after the first a "repeat", so the test does
    not depend on whether some grasp of a short run happens to repeat its predecessor."""
    every = "loop.repeat_tolerance=10"
    plain = _episode(scene, robot, "naive", every)
    assert not any(r.biased for r in plain.records)
    biased = _episode(scene, robot, "naive", every, "loop.repeat_bias_naive=true")
    assert [r.biased for r in biased.records] == [False] + [True] * (GRASPS - 1)
    # Up to the first biased grasp both runs are the same run.
    first = next(i for i, r in enumerate(biased.records) if r.biased)
    for a, b in zip(plain.records[:first], biased.records[:first]):
        assert a.eps == b.eps and a.omega == b.omega


@pytest.mark.parametrize("warm", [True, False])
def test_plans_start_from_the_previous_trajectory_or_from_home(scene, robot, monkeypatch, warm):
    starts = []
    original = Planner.solve

    def spy(self, problem, initial=None):
        starts.append(None if initial is None else np.array(initial))
        return original(self, problem, initial)

    monkeypatch.setattr(Planner, "solve", spy)
    ep = _episode(scene, robot, "explore", f"loop.warm_start={str(warm).lower()}")
    # One plan per grasp, plus a replan from a biased start when a plan repeated.
    assert len(starts) == GRASPS + sum(r.biased for r in ep.records)
    assert starts[0] is None
    first_plans = []
    i = 0
    for r in ep.records:
        first_plans.append(starts[i])
        i += 2 if r.biased else 1
    if warm:
        assert all(s is not None for s in first_plans[1:])
    else:
        assert all(s is None for s in first_plans)


def test_a_self_stopped_grasp_gets_the_bias_for_every_controller(scene, robot, monkeypatch):
    """After an approach that stopped at a self-contact the belief has learned nothing, so the
    next plan repeats it: then even naive gets the repeat bias (a recovery, not exploration).

    The situation is built directly, not found deep in some long run: the planner's second and
    third plans are replaced by a trajectory whose fingers cross between its knots (arm at
    home, the hand moving into a configuration where two fingers overlap by more than 1 cm).
    play() really stops there, at a self-contact.
    """
    from dataclasses import replace

    from tests.robot.robot_helpers import overlapping_hand_configuration
    from uagrasp.robot.proximity import ProximityModel

    self_model = ProximityModel(robot, (), self_pairs=robot.self_pairs)
    crossed = overlapping_hand_configuration(robot, self_model, seed=3, depth=0.01)
    crossing = np.linspace(robot.home, crossed, 21)
    calls = []
    original = Planner.solve

    def planner(self, problem, initial=None):
        plan = original(self, problem, initial)
        calls.append(initial)
        return replace(plan, trajectory=crossing) if len(calls) in (2, 3) else plan

    monkeypatch.setattr(Planner, "solve", planner)
    # Without the plan check: with it, the crossing plan is cut before the fingers meet
    # (tests/experiments/test_plan_check.py), and no grasp stops at the robot itself.
    ep = run_episode(load_settings(None, ["loop.grasps=4", "loop.check_plan=false"]), scene,
                     "naive", seed=0, robot=robot, keep_traces=True)
    bodies = {b.name for b in robot.bodies}
    stopped = [r.grasp for r, t in zip(ep.records, ep.traces)
               if t.contacts and all(c.other in bodies for c in t.contacts)]
    assert stopped == [2]  # the crossing plan stopped at the self-contact; nothing learned
    assert ep.records[1].n_observations == 0
    # Grasp 3's plan (the crossing one again) repeated grasp 2's after a self-stop: naive got
    # the bias and replanned from a perturbed start (the 4th call); grasp 3 then played that.
    assert [r.biased for r in ep.records] == [False, False, True, False]
    assert len(calls) == 5 and calls[3] is not None
