"""Does the grasp hold? outcome.lift in the loop, the grasp design, its statistics and the
adaptive controller (issue 30). Real MuJoCo, real plans; tiny settings."""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from experiment_helpers import TINY

from uagrasp.errors import InputError
from uagrasp.experiments.controllers import GraspContext, controller
from uagrasp.experiments.grasp_design import DESIGN_COLUMNS, TRUTH, run_design
from uagrasp.experiments.grasp_report import make_grasp_report, mcnemar, mcnemar_rows, wilson
from uagrasp.experiments.lift_report import attempts, attempts_rows, paired_attempts
from uagrasp.experiments.loop import GraspLoop, run_episode
from uagrasp.experiments.scenes import sample_scene
from uagrasp.experiments.settings import load_settings
from uagrasp.experiments.store import GRASP_RESULTS, atomic_write_text
from uagrasp.robot.homes import robot_at_home
from uagrasp.robot.presets import load_robot

SMALL = ["scene.objects=['small']"]


@pytest.fixture(scope="module")
def robot():
    return robot_at_home(load_robot("schunk_sdh"), "top_down")


def test_the_lift_changes_nothing_of_the_run(robot) -> None:
    """With outcome.lift a run's grasps are those without it (the test plays on copies), and
    every record carries the outcome; the same inputs give the same outcome."""
    plain = load_settings(None, [*TINY, *SMALL, "loop.grasps=3"])
    lifted = replace(plain, outcome=replace(plain.outcome, lift=True))
    scene = sample_scene(plain.scene, 1, robot=robot)
    a = run_episode(plain, scene, "naive", robot=robot)
    b = run_episode(lifted, scene, "naive", robot=robot)
    c = run_episode(lifted, scene, "naive", robot=robot)
    for ra, rb in zip(a.records, b.records):
        assert (ra.eps, ra.n_contacts, ra.plan_iterations) == (rb.eps, rb.n_contacts,
                                                              rb.plan_iterations)
        assert ra.lifted is None and rb.lifted in (0, 1) and rb.force_closure in (0, 1)
        assert rb.ferrari_canny >= 0 and 0 <= rb.fingers_in_contact <= 3
        assert (rb.ferrari_canny > 0) == bool(rb.force_closure)
        assert "lifted" not in ra.row() and "lifted" in rb.row()
    assert [r.lifted for r in b.records] == [r.lifted for r in c.records]


def test_stop_on_hold_ends_the_run_at_its_first_held_lift(robot) -> None:
    s = load_settings(None, [*TINY, *SMALL, "loop.grasps=4", "outcome.lift=true",
                             "outcome.stop_on_hold=true"])
    ep = run_episode(s, sample_scene(s.scene, 1, robot=robot), "exploit", robot=robot)
    held = [r.grasp for r in ep.records if r.lifted]
    assert held == [] or (held == [ep.records[-1].grasp] and ep.stopped_early)


def test_the_grasp_design_compares_controllers_from_the_same_belief(robot) -> None:
    s = load_settings(None, [*TINY, *SMALL])
    scene = sample_scene(s.scene, 1, robot=robot)
    rows = run_design(s, scene, 0, robot, (0, 1))
    assert len(rows) == 2 * 5
    assert all(tuple(r)[: len(DESIGN_COLUMNS) - 1] == DESIGN_COLUMNS[:-1] or
               set(DESIGN_COLUMNS) <= set(r) for r in rows)
    truth = [r for r in rows if r["controller"] == TRUTH]
    assert len(truth) == 2 and {r["k"] for r in truth} == {0, 1}
    assert truth[0]["lifted"] == truth[1]["lifted"]  # one upper bound per scene
    assert {r["controller"] for r in rows} == {"naive", "naive-bias", "explore", "exploit",
                                               TRUTH}
    # frozen belief: the same controller from the same belief twice gives the same grasp
    again = run_design(s, scene, 0, robot, (0,), ("exploit",))
    first = next(r for r in rows if r["k"] == 0 and r["controller"] == "exploit")
    assert again[0] == first
    with pytest.raises(InputError, match="explore-grasps"):
        run_design(s, scene, 0, robot, (-1,))


def test_wilson_and_mcnemar_have_their_known_values() -> None:
    lo, hi = wilson(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    assert wilson(0, 10)[0] == 0.0 and wilson(0, 10)[1] == pytest.approx(0.2775, abs=1e-4)
    assert wilson(0, 0) == (0.0, 1.0)
    b, c, p = mcnemar([1] * 8 + [0] * 2, [0] * 8 + [0] * 2)
    assert (b, c) == (8, 0) and p == pytest.approx(2 * 0.5 ** 8)
    assert mcnemar([1, 0], [1, 0])[2] == 1.0  # no discordant pair


def test_the_grasp_report_draws_fig5_and_tests_pairs(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    rows = []
    for s in range(30):
        for k in (0, 2):
            for c, p in (("naive", 0.3), ("exploit", 0.8), (TRUTH, 0.9)):
                rows.append({"sample": s, "object": "small", "k": k, "controller": c,
                             "lifted": int(rng.random() < p), "force_closure": 0,
                             "ferrari_canny": 0.0})
    text = "sample,object,k,controller,lifted,force_closure,ferrari_canny\n" + "".join(
        f"{r['sample']},{r['object']},{r['k']},{r['controller']},{r['lifted']},0,0.0\n"
        for r in rows)
    atomic_write_text(tmp_path / GRASP_RESULTS, text)
    summary, tests, _ = make_grasp_report(tmp_path)
    assert (tmp_path / "figures" / "fig5.png").is_file() and summary.is_file()
    with open(tests, newline="") as f:
        table = list(csv.DictReader(f))
    row = next(t for t in table if t["k"] == "0" and t["controller"] == "naive"
               and t["baseline"] == "exploit")
    first = [r["lifted"] for r in rows if r["k"] == 0 and r["controller"] == "naive"]
    second = [r["lifted"] for r in rows if r["k"] == 0 and r["controller"] == "exploit"]
    assert float(row["p_mcnemar"]) == pytest.approx(mcnemar(first, second)[2])
    assert float(row["p_mcnemar"]) < 0.01
    assert len(mcnemar_rows(rows)) == 2 * 3


def test_attempts_to_the_first_held_lift_are_censored(tmp_path: Path) -> None:
    lines = ["sample,object,controller,grasp,eps,omega,lifted"]
    held = {("adaptive", 0): 2, ("adaptive", 1): 1, ("naive", 0): None, ("naive", 1): 3}
    for (c, s), first in held.items():
        for g in range(1, 5):
            lines.append(f"{s},small,{c},{g},0.5,0.1,{int(first == g)}")
    path = tmp_path / "results.csv"
    path.write_text("\n".join(lines) + "\n")
    table = attempts(path, grasps=4)
    assert table["adaptive"] == {0: 2, 1: 1} and table["naive"] == {0: 5, 1: 3}
    rows = {r["controller"]: r for r in attempts_rows(path, 4)}
    assert rows["naive"]["held"] == 0.5 and rows["naive"]["mean"] == 4.0
    tests = paired_attempts(path, "adaptive", 4)
    assert tests[0]["against"] == "naive" and tests[0]["mean_diff"] == pytest.approx(-2.5)


def test_adaptive_explores_while_the_belief_learns_and_after_a_failed_lift(robot) -> None:
    """adaptive plans explore's grasp while omega-hat is still falling (here: too few grasps
    to tell), exploit's once it is flat, and explore's again right after a failed exploit."""
    s = load_settings(None, [*TINY, *SMALL])
    scene = sample_scene(s.scene, 1, robot=robot)
    run = GraspLoop(s, scene, controller("adaptive"), 0, robot)
    adaptive = controller("adaptive")

    def ctx(memory, lifted=None):
        return GraspContext(1, run.belief, run.planner, np.random.default_rng(0), None, False,
                            s.loop, None, lifted, memory)

    explore = controller("explore").choose(ctx({}))
    exploit = controller("exploit").choose(ctx({}))
    assert not np.allclose(explore.plan.trajectory, exploit.plan.trajectory)
    fresh = adaptive.choose(ctx({}))
    np.testing.assert_allclose(fresh.plan.trajectory, explore.plan.trajectory)
    from uagrasp.experiments.planner import belief_surface_mean_variance

    flat = {"omega_hat": [belief_surface_mean_variance(run.gp)] * 4}  # no longer falling
    np.testing.assert_allclose(adaptive.choose(ctx(flat)).plan.trajectory,
                               exploit.plan.trajectory)
    assert flat["last"] == "exploit"
    np.testing.assert_allclose(adaptive.choose(ctx(flat, lifted=False)).plan.trajectory,
                               explore.plan.trajectory)
