"""Controllers, homes, the belief-relative explore target and the extra objects."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from experiment_helpers import tiny_settings

from uagrasp.errors import InputError
from uagrasp.experiments.loop import (
    CONTROLLERS,
    Controller,
    belief_surface_peak,
    belief_surface_variance,
    controller,
    controller_names,
    home_posture,
    register_controller,
    run_episode,
)
from uagrasp.experiments.scenes import BUILTIN_OBJECTS, PAPER_OBJECTS, convexity, sample_scene
from uagrasp.experiments.settings import load_settings
from uagrasp.gpisp import GPISP
from uagrasp.robot import Kinematics, Robot, World, default_table
from uagrasp.robot.world import WorldObject


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot()


def test_the_controllers_of_the_comparison():
    assert {"naive", "naive-bias", "explore", "exploit", "mixed"} <= set(CONTROLLERS)
    naive, fair, explore = controller("naive"), controller("naive-bias"), controller("explore")
    assert not naive.aware and not naive.repeat_bias
    assert not fair.aware and fair.repeat_bias  # naive with explore's random bias
    assert explore.aware and explore.repeat_bias
    assert explore.variance_targets(0.03, 3) == [0.03] * 3
    assert controller("exploit").variance_targets(0.03, 3) == [0.0] * 3
    assert controller("mixed").variance_targets(0.03, 3) == [0.0, 0.0, 0.03]
    assert naive.variance_targets(0.03, 3) is None
    # loop.repeat_bias_naive = true is the older spelling of naive-bias
    alias = controller("naive", load_settings(None, ["loop.repeat_bias_naive=true"]))
    assert alias.repeat_bias and not alias.aware
    with pytest.raises(InputError, match="naive-bias"):
        controller("naïve")


def test_naive_bias_is_naive_with_the_repeat_bias(robot):
    """naive-bias and naive with loop.repeat_bias_naive = true draw the same biases from the
    same stream: the same run, grasp for grasp."""
    scene = sample_scene(load_settings().scene, 0, seed=0)
    settings = tiny_settings(6)
    fair = run_episode(settings, scene, "naive-bias", seed=0, robot=robot)
    alias = run_episode(load_settings(None, [*_tiny(), "loop.grasps=6",
                                              "loop.repeat_bias_naive=true"]),
                        scene, "naive", seed=0, robot=robot)
    assert [r.eps for r in fair.records] == [r.eps for r in alias.records]
    assert [r.biased for r in fair.records] == [r.biased for r in alias.records]


def _tiny():
    from experiment_helpers import TINY

    return TINY


def test_top_down_home_points_the_hand_down_clear_of_the_table(robot):
    q = home_posture(robot, "top_down")
    robot.check_q(q)
    assert np.array_equal(home_posture(robot, "urdf"), robot.home)
    top = Robot(robot.urdf_path, hand=robot.hand, home=q)
    s = Kinematics(top).state(q)
    z = s.rotations[s.index("palm_center")][:, 2]  # the hand axis
    assert z[2] < -0.95
    np.testing.assert_allclose(s.positions[s.index("palm_center")], (0.0, -0.66, 1.0), atol=0.01)
    World(top, None, default_table())  # raises if the home posture touches the table
    with pytest.raises(InputError, match="home"):
        home_posture(robot, "sideways")


def test_belief_relative_explore_target():
    """V* reads the belief's own surface near its contacts: positive, below the prior
    variance, and equal to the largest V over that surface's vertices."""
    gp = GPISP()
    assert belief_surface_variance(gp) == 0.0
    rng = np.random.default_rng(0)
    n = rng.normal(size=(6, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n[:, 2] = np.abs(n[:, 2])  # a cap: the upper half of a 5 cm sphere
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    gp.add(0.05 * n + (0.0, -0.6, 0.75), n)
    v = belief_surface_variance(gp)
    assert 0.0 < v < gp.max_variance
    # more contacts on the same cap only lower it
    m = rng.normal(size=(20, 3))
    m[:, 2] = np.abs(m[:, 2])
    m /= np.linalg.norm(m, axis=1, keepdims=True)
    gp.add(0.05 * m + (0.0, -0.6, 0.75), m)
    assert belief_surface_variance(gp) < v


@pytest.mark.parametrize("name", sorted(BUILTIN_OBJECTS))
def test_every_built_in_object_is_closed_and_can_be_placed(name):
    shape = BUILTIN_OBJECTS[name]
    mesh = shape.mesh()
    assert mesh.is_watertight and mesh.volume > 0
    c = convexity(shape)
    assert (c < 0.95) == (name in ("lblock", "bottle")), c
    settings = load_settings(None, [f"scene.objects={name}"])
    scene = sample_scene(settings.scene, 0, seed=0)
    assert scene.object_name == name
    top = settings.scene.table_top
    assert abs(scene.true_object.bounds()[0, 2] - top) < 1e-9  # resting on the table
    assert isinstance(scene.true_object, WorldObject)


def test_the_paper_objects_are_the_default():
    assert tuple(load_settings().scene.objects) == PAPER_OBJECTS


# --- your own controller, without touching the loop ------------------------------------------
@dataclass(frozen=True)
class FingersExplore(Controller):
    """Fingers 1 and 2 explore, the thumb exploits (the opposite of "mixed")."""

    def variance_targets(self, v_star, n_fingers):
        return [v_star] * (n_fingers - 1) + [0.0]


def test_a_controller_of_ones_own_runs_by_object_and_by_name(robot):
    import pickle

    from uagrasp.experiments.runner import RunTask, _known_controller, check_controllers
    from uagrasp.experiments.store import TIMING_FIELDS, RunKey

    mine = FingersExplore("fingers-explore", variance="fingers", repeat_bias=True)
    assert mine.aware and mine.variance_targets(0.03, 3) == [0.03, 0.03, 0.0]
    with pytest.raises(InputError, match="unknown controller 'fingers-explore'"):
        controller("fingers-explore")
    assert register_controller(mine) is mine
    assert register_controller(mine) is mine  # the same one again is no conflict
    with pytest.raises(InputError, match="already registered"):
        register_controller(Controller("fingers-explore", "explore", True))
    with pytest.raises(InputError, match="commas"):
        register_controller(Controller("a,b", None, False))
    assert "fingers-explore" in controller_names() and "fingers-explore" not in CONTROLLERS
    assert check_controllers(["naive", "fingers-explore"]) == ("naive", "fingers-explore")
    scene = sample_scene(load_settings().scene, 0, seed=0)
    settings = tiny_settings(2)
    by_object = run_episode(settings, scene, mine, seed=0, robot=robot)
    by_name = run_episode(settings, scene, "fingers-explore", seed=0, robot=robot)
    assert by_object.controller == "fingers-explore"
    results = [{k: v for k, v in r.row().items() if k not in TIMING_FIELDS}
               for ep in (by_object, by_name) for r in ep.records]
    assert repr(results[:2]) == repr(results[2:])  # the same run (repr: nan == nan)
    assert [r.v_star for r in by_name.records] == [r.v_star for r in by_object.records]
    assert np.isfinite(by_name.records[0].v_star)  # aware: it sets the variance targets
    # A sweep's task carries the object to its worker process, which knows only the built-ins.
    spec = _known_controller(RunKey(0, "fingers-explore"))
    task = RunTask(0, "fingers-explore", 0, settings, "digest", controller_spec=spec)
    assert pickle.loads(pickle.dumps(task)).controller_spec == mine
    assert _known_controller(RunKey(0, "no-such")) is None


def test_a_kind_without_targets_is_named():
    with pytest.raises(InputError, match="override Controller.variance_targets"):
        Controller("odd", "sideways", True).variance_targets(0.03, 3)


def test_belief_surface_peak_is_the_most_uncertain_reachable_surface_point():
    """Contacts on the top half of a ball: the peak lies on the belief's zero level, far from
    every contact, faces sideways or up, is above the height asked for, and is the largest V
    among the surface points that qualify; V max is belief_surface_variance's."""
    rng = np.random.default_rng(3)
    d = rng.normal(size=(60, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d = d[d[:, 2] > 0.3][:12]
    centre = np.array([0.0, -0.65, 0.8])
    gp = GPISP()
    gp.add(centre + 0.05 * d, d)
    v_max, point = belief_surface_peak(gp, above=0.78)
    assert v_max == pytest.approx(belief_surface_variance(gp))
    assert point is not None and point[2] > 0.78
    q = gp.query(point[None])
    assert abs(float(q.mean[0])) < 0.02  # on the zero level (marching-cubes vertex)
    n = q.gradient[0] / np.linalg.norm(q.gradient[0])
    assert n[2] > -0.5
    dist = np.linalg.norm(gp.observations.points - point, axis=1).min()
    assert dist > 0.02  # not at a contact: there V is ~0
    assert float(q.variance[0]) > 10 * float(np.max(gp.query(gp.observations.points).variance))
    # Nothing qualifies above the belief: V max still, no point.
    v_none, none = belief_surface_peak(gp, above=2.0)
    assert none is None and v_none == pytest.approx(v_max)
    assert belief_surface_peak(GPISP()) == (0.0, None)
