"""Issue 31: a grasp played in the belief's imagination, the predicted information gain, and
the controllers that choose among K candidates (explore by gain, naive-bias at random, the
oracle by the truth)."""

from __future__ import annotations

import numpy as np
import pytest
from experiment_helpers import TINY

from uagrasp.errors import ConfigError
from uagrasp.experiments.controllers import GraspContext, controller
from uagrasp.experiments.imagine import BeliefShape, Imagination, variance_reduction
from uagrasp.experiments.loop import GraspLoop, run_episode
from uagrasp.experiments.scenes import sample_scene
from uagrasp.experiments.settings import load_settings
from uagrasp.gpisp import GPISP
from uagrasp.gpisp.meshing import zero_level_mesh
from uagrasp.robot import Robot
from uagrasp.robot.homes import robot_at_home

K4 = [*TINY, "loop.candidate_plans=4", "loop.candidate_iterations=2"]


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot()


def _sphere_contacts(n: int, centre=(0.0, -0.65, 0.78), r: float = 0.05, seed: int = 0,
                     upper: bool = False) -> tuple[np.ndarray, np.ndarray]:
    d = np.random.default_rng(seed).normal(size=(n, 3))
    if upper:
        d[:, 2] = np.abs(d[:, 2])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.asarray(centre) + r * d, d


def test_variance_reduction_is_the_share_removed_as_a_refit_gives_it():
    """The gain against an independent reference: a GP fitted on every contact at once."""
    pts, nrm = _sphere_contacts(8)
    new_p, new_n = _sphere_contacts(3, seed=1)
    at, _ = _sphere_contacts(50, seed=2)
    gp = GPISP()
    gp.add(pts, nrm)
    refit = GPISP()
    refit.add(np.vstack([pts, new_p]), np.vstack([nrm, new_n]))
    before = gp.query_variance(at)
    expected = np.sum(before - refit.query_variance(at)) / np.sum(before)
    got = variance_reduction(gp, new_p, new_n, at)
    assert got == pytest.approx(expected, rel=1e-6)
    assert 0.0 < got < 1.0
    assert len(gp.observations.points) == 8  # on a copy
    # Contacts where the belief is already sure teach nothing; none teach nothing.
    assert variance_reduction(gp, pts[:1], nrm[:1], at) < 0.25 * got
    assert variance_reduction(gp, np.zeros((0, 3)), np.zeros((0, 3)), at) == 0.0
    # The values observed do not enter a GP's variance: the normals' directions do not either.
    assert variance_reduction(gp, new_p, -new_n, at) == pytest.approx(got, rel=1e-9)


def test_the_belief_shape_takes_psi_s_normals():
    pts, nrm = _sphere_contacts(40)
    gp = GPISP()
    gp.add(pts, nrm)
    mesh = zero_level_mesh(gp, pts.min(0) - 0.1, pts.max(0) + 0.1, 24)
    shape = BeliefShape(mesh, gp)
    v = np.asarray(mesh.vertices)[::25]
    n = shape.normals(v)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    radial = (v - (0.0, -0.65, 0.78)) / np.linalg.norm(v - (0.0, -0.65, 0.78), axis=1)[:, None]
    assert np.min(np.sum(n * radial, axis=1)) > 0.9  # outward, about radial on a ball's belief


def _loop(robot: Robot, overrides: list[str], name: str = "explore") -> GraspLoop:
    settings = load_settings(None, overrides)
    scene = sample_scene(settings.scene, 0, seed=0)
    return GraspLoop(settings, scene, controller(name), 0, robot_at_home(robot, "top_down"))


def _context(run: GraspLoop, rng: np.random.Generator | None = None) -> GraspContext:
    return GraspContext(1, run.belief, run.planner, rng or np.random.default_rng(7), None, False,
                        run.settings.loop, run.truth)


def test_a_belief_that_knows_the_object_imagines_the_true_contacts(robot):
    """A belief of many exact touches of the true object: the candidate played in its
    imagination touches where the true world touches it (within the imagined mesh's cell).
    The planner's own settings: the tiny ones' plan stops short, and its fingers close on
    the palm, in both worlds alike."""
    run = _loop(robot, ["loop.close_after_contact=true"])
    obj = run.scene.true_object
    points, normals = obj.sample_surface(300, np.random.default_rng(0))
    keep = points[:, 2] > run.planner.workspace.table_top + 0.005
    belief = run.belief.copy()
    belief.add(points[keep][::3], normals[keep][::3])
    planner = run.planner
    plan = planner.plan(belief.gp, [0.0] * 3)  # the fingertips on the belief's surface
    imagined = Imagination(planner, belief.gp, close_after_contact=True, resolution=32)
    assert imagined.world is not None
    predicted = imagined.predict(plan)
    real = run.rollout(plan, np.random.default_rng(0)).observations
    assert len(real) and len(predicted.points)
    true_points = np.array([c.true_point for c in real])
    d = np.linalg.norm(predicted.points[:, None] - true_points[None], axis=-1).min(axis=1)
    assert np.median(d) < 0.02, d
    assert 0.0 <= predicted.gain <= 1.0
    np.testing.assert_allclose(np.linalg.norm(predicted.normals, axis=1), 1.0, atol=1e-9)


@pytest.mark.parametrize("model", ["pads", "[sdh_thumb_distal_link]"])
def test_the_imagination_predicts_what_the_sensors_would_read(robot, model):
    """Issue 33: under a sensing model other than "body", with "stop", the prediction holds
    only the imagined contacts a sensor would read (exactly, with no noise drawn; a pad's at
    its taxel's centre, so its gain need not be below every contact's)."""
    from uagrasp.experiments.sensing import Sensing

    run = _loop(robot, ["loop.close_after_contact=true", f"sensing.model={model}"])
    obj = run.scene.true_object
    points, normals = obj.sample_surface(300, np.random.default_rng(0))
    keep = points[:, 2] > run.planner.workspace.table_top + 0.005
    belief = run.belief.copy()
    belief.add(points[keep][::3], normals[keep][::3])
    plan = run.planner.plan(belief.gp, [0.0] * 3)
    body = Imagination(run.planner, belief.gp, True, resolution=32)
    pads = Imagination(run.planner, belief.gp, True, resolution=32, sensing=run.sensing)
    every, read = body.predict(plan), pads.predict(plan)
    touched = pads.rollout(plan, np.random.default_rng(0))
    skin = Sensing(run.settings, run.planner.robot).skin
    expected = [r for r in (skin.read(c, None) for c in touched.observations) if r is not None]
    assert len(read.points) == len(expected) <= len(every.points)
    if model != "pads":  # the thumb's last phalanx alone: the other fingers' contacts unread
        assert 0 < len(read.points) < len(every.points)
    np.testing.assert_allclose(read.points, np.array([r.point for r in expected]).reshape(-1, 3))
    assert 0.0 <= read.gain <= 1.0 and 0.0 <= every.gain <= 1.0


def test_nothing_to_imagine_predicts_no_gain(robot):
    """A belief whose zero level lies under the table has no surface to imagine there."""
    run = _loop(robot, TINY)
    gp = GPISP()
    gp.add(np.array([[0.0, -0.65, run.planner.workspace.table_top - 0.2]]),
           np.array([[0.0, 0.0, 1.0]]))
    imagined = Imagination(run.planner, gp)
    assert imagined.world is None
    plan = run.planner.plan(run.belief.gp, None)
    assert imagined.predict(plan).gain == 0.0
    empty = Imagination(run.planner, GPISP())  # a belief of nothing
    assert empty.world is None and empty.predict(plan).gain == 0.0


def test_naive_bias_and_the_oracle_choose_among_the_same_candidates(robot):
    """Equal compute: with the same stream, naive-bias's random pick and the oracle's pick are
    both among the same K candidates, and explore draws the same numbers from the stream."""
    run_nb, run_or = _loop(robot, K4, "naive-bias"), _loop(robot, K4, "oracle")
    nb, oracle = controller("naive-bias"), controller("oracle")
    cands, u = nb.plan_candidates(_context(run_nb))
    assert 1 <= len(cands) <= 4 and 0.0 <= u < 1.0
    assert not any(c.checked for c in cands)
    assert [c.biased for c in cands][1:] == [True] * (len(cands) - 1)
    picked = nb.choose(_context(run_nb))
    chosen = oracle.choose(_context(run_or))
    finals = [c.plan.trajectory[-1] for c in cands]
    for p in (picked, chosen):
        assert any(np.array_equal(p.plan.trajectory[-1], f) for f in finals)
        assert p.checked and p.candidates == len(cands)
    assert picked.plan is not None
    # explore draws as many numbers: the streams stand at the same place afterwards
    streams = [np.random.default_rng(7) for _ in range(2)]
    controller("naive-bias").plan_candidates(_context(run_nb, streams[0]))
    run_ex = _loop(robot, K4, "explore")
    controller("explore").plan_candidates(_context(run_ex, streams[1]))
    assert streams[0].random() == streams[1].random()


def test_explore_takes_the_highest_predicted_gain(robot):
    run = _loop(robot, K4)
    ctrl = controller("explore")
    context = _context(run)
    cands, _ = ctrl.plan_candidates(_context(run))
    imagined = Imagination(run.planner, run.belief.gp, run.settings.loop.close_after_contact)
    gains = [imagined.predict(c).gain for c in cands]
    chosen = ctrl.choose(context)
    assert chosen.columns["predicted_gain"] == pytest.approx(max(gains))
    best = cands[int(np.argmax(gains))]
    np.testing.assert_array_equal(chosen.plan.trajectory, best.plan.trajectory)


def test_the_gain_study_replays_explore_and_ranks_its_candidates(robot):
    """explore-study reads the truth only to measure: its runs are explore's, grasp for
    grasp, with a rank correlation in [-1, 1] (nan: a constant gain) and a realised gain."""
    settings = load_settings(None, [*K4, "loop.grasps=3"])
    scene = sample_scene(settings.scene, 1, seed=0)
    explore = run_episode(settings, scene, "explore", seed=0, robot=robot)
    study = run_episode(settings, scene, "explore-study", seed=0, robot=robot)
    assert [r.eps for r in study.records] == [r.eps for r in explore.records]
    assert [r.predicted_gain for r in study.records] == \
        [r.predicted_gain for r in explore.records]
    assert all(r.gain_rank is None for r in explore.records)
    for r in study.records:
        assert np.isnan(r.gain_rank) or -1.0 <= r.gain_rank <= 1.0
        assert 0.0 <= r.realised_gain <= 1.0
        assert r.candidates >= 1


def test_one_candidate_is_the_papers_single_plan(robot):
    """loop.candidate_plans = 1 (profile paper): explore plans once, records no gain."""
    settings = load_settings(None, [*TINY, "loop.grasps=2"])
    scene = sample_scene(settings.scene, 0, seed=0)
    ep = run_episode(settings, scene, "explore", seed=0, robot=robot)
    assert all(r.candidates == 1 and r.predicted_gain is None for r in ep.records)
    assert "predicted_gain" not in ep.records[0].row()


@pytest.mark.parametrize("item, text", [
    ("loop.candidate_plans=0", "loop.candidate_plans"),
    ("loop.candidate_iterations=0", "loop.candidate_iterations"),
    ("loop.candidate_kinds=[\"sideways\"]", "loop.candidate_kinds"),
    ("loop.gain_shell=0.02", "removed"),
    ("loop.candidates=4", "removed"),
])
def test_bad_candidate_settings_are_named(item, text):
    with pytest.raises(ConfigError, match=text):
        load_settings(None, [item])


def test_the_gain_report_averages_the_rank_correlation_per_grasp(tmp_path):
    """gain_rank_rows on a results.csv of known numbers: per-grasp means over the runs where
    the correlation is defined, the pooled mean with its standard error, and the chosen
    candidates' rank correlation (here predicted and realised in the same order: 1)."""
    from uagrasp.experiments.gain_report import gain_md, gain_rank_rows

    path = tmp_path / "results.csv"
    lines = ["sample,controller,grasp,eps,gain_rank,predicted_gain,realised_gain"]
    ranks = {(0, 1): "0.8", (1, 1): "0.4", (0, 2): "nan", (1, 2): "-0.2"}
    for (sample, grasp), rank in ranks.items():
        g = 0.1 * (sample + 2 * grasp)
        lines.append(f"{sample},explore-study,{grasp},0.5,{rank},{g},{g / 2}")
        lines.append(f"{sample},naive-bias,{grasp},0.6,,,")
    path.write_text("\n".join(lines) + "\n")
    (row,) = gain_rank_rows(path)
    assert row["controller"] == "explore-study"
    assert row["rank @1"] == pytest.approx(0.6) and row["n @1"] == 2
    assert row["rank @2"] == pytest.approx(-0.2) and row["n @2"] == 1
    assert row["rank"] == pytest.approx(1.0 / 3.0) and row["n"] == 3
    assert row["se"] == pytest.approx(np.std([0.8, 0.4, -0.2], ddof=1) / np.sqrt(3))
    assert row["chosen"] == pytest.approx(1.0)
    text = "\n".join(gain_md(path))
    assert "## The predicted information gain" in text and "0.60 (2)" in text
    empty = tmp_path / "none.csv"
    empty.write_text("sample,controller,grasp,eps\n0,naive,1,0.5\n")
    assert gain_rank_rows(empty) == [] and gain_md(empty) == []


def test_the_candidate_settings_round_trip_through_config_toml(tmp_path):
    """A run's config.toml reads back as the settings it was written from: an empty
    loop.candidate_kinds (its default, "the controller's own kind") too."""
    from uagrasp.experiments.settings import profile_settings

    for settings in (load_settings(), profile_settings("best"),
                     load_settings(None, ["loop.candidate_kinds=[]"], profile_settings("best"))):
        path = tmp_path / "config.toml"
        path.write_text(settings.to_toml())
        assert load_settings(path) == settings
    assert profile_settings("best").loop.candidate_kinds == ("naive",)
    assert load_settings().loop.candidate_plans == 1  # profile paper: the paper's single plan
