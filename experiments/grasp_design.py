"""The exploit experiment (issue 30): from the same belief, which controller's grasp holds?

``uagrasp experiment --design grasp --explore-grasps 0,1,2,5,10``. For each scene and each k:

1. the profile's ``explore`` controller explores k grasps (Algorithm 1, one run per scene: the
   belief after k grasps is that run's after its k-th);
2. the belief is frozen;
3. from that same belief each compared controller (naive, naive-bias, explore, exploit by
   default) plans one grasp, with the run's stream as it stood (paired: naive-bias and explore
   draw the same bias), which is played on the true world, closed (after a contact too) and
   tested (experiments.outcome: the lift in MuJoCo, force closure, Ferrari-Canny);
4. the **upper bound** ``truth``: the exploit grasp planned on a belief of dense exact surface
   samples of the true object (TRUTH_SAMPLES points with their true normals), from home, once
   per scene (repeated at every k in the table): which objects this hand can hold at all.

Every grasp of the comparison is played on a copy of the stream and changes nothing of the
run. The rows go to ``grasp_results.csv`` (one per sample x k x controller:
:data:`DESIGN_COLUMNS`); the report (experiments.grasp_report) draws Fig. 5 and the paired
exact McNemar tests.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from uagrasp.errors import InputError
from uagrasp.experiments.belief import Belief
from uagrasp.experiments.controllers import GraspContext, controller
from uagrasp.experiments.loop import GraspLoop
from uagrasp.experiments.outcome import OutcomeTest
from uagrasp.experiments.rollout import Rollout
from uagrasp.experiments.scenes import Scene
from uagrasp.experiments.settings import Settings
from uagrasp.robot.model import Robot

DESIGN = "grasp"
"""The design's name (--design) and the controller part of its run files' names."""

DESIGN_CONTROLLERS = ("naive", "naive-bias", "explore", "exploit")
"""The controllers compared from each frozen belief by default."""

DEFAULT_EXPLORE_GRASPS = (0, 1, 2, 5, 10)
"""The k of --explore-grasps by default."""

TRUTH = "truth"
"""The upper bound's controller name in grasp_results.csv."""

TRUTH_SAMPLES = 200
"""Exact surface samples of the upper bound's belief."""

DESIGN_COLUMNS = ("sample", "object", "k", "controller", "lifted", "force_closure",
                  "ferrari_canny", "fingers_in_contact", "n_contacts", "reason")
"""grasp_results.csv's columns, in order."""


def check_explore_grasps(ks: Sequence[int]) -> tuple[int, ...]:
    """The sorted distinct k (each in 0..loop.grasps' bound); InputError naming a bad one."""
    out = tuple(sorted({int(k) for k in ks}))
    if not out or out[0] < 0 or out[-1] > 1000:
        raise InputError(f"--explore-grasps: k must be integers in 0..1000, got {list(ks)}")
    return out


def design_settings(settings: Settings) -> Settings:
    """The settings a design run uses: the lift on (its outcome is the point), and close()
    after a contact too (a grasp of the comparison is always a closed hand)."""
    return replace(settings, outcome=replace(settings.outcome, lift=True),
                   loop=replace(settings.loop, close_after_contact=True))


def run_design(settings: Settings, scene: Scene, seed: int, robot: Robot,
               ks: Sequence[int], controllers: Sequence[str] = DESIGN_CONTROLLERS
               ) -> list[dict[str, Any]]:
    """The rows (see DESIGN_COLUMNS) of one scene: every k x controller, and the truth's."""
    ks = check_explore_grasps(ks)
    explore = replace(settings, loop=replace(settings.loop, grasps=max(ks)))
    run = GraspLoop(explore, scene, controller("explore", explore), seed, robot)
    compare = design_settings(settings)
    rollout = Rollout(run.rollout.world, run.rollout.sensor, close_after_contact=True)
    tester = OutcomeTest(compare.outcome, rollout, scene.true_object)
    truth = _truth_row(compare, scene, run, rollout, tester)
    rows: list[dict[str, Any]] = []
    for g in range(max(ks) + 1):
        if g in ks:
            rows += [_row(scene, g, name, *_compare(run, g + 1, name, compare, rollout, tester))
                     for name in controllers]
            rows.append({**truth, "k": g})
        if g < max(ks):  # the run's own grasp g + 1 (Algorithm 1; no lift test)
            touched = run.close(run.play(run.plan(g + 1)))
            run.update(touched)
    return rows


def _compare(run: GraspLoop, grasp: int, name: str, settings: Settings, rollout: Rollout,
             tester: OutcomeTest) -> tuple[Any, int]:
    """One controller's grasp (index ``grasp``) from the run's belief as it stands, played on
    copies."""
    ctx = GraspContext(grasp, run.belief, run.planner, copy.deepcopy(run.rng), run.previous,
                       run.self_stopped, settings.loop)
    planned = controller(name, settings).choose(ctx)
    touched = rollout(planned, copy.deepcopy(ctx.rng))
    return tester(touched, ctx.rng), len([c for c in touched.contacts if c.observation])


def _truth_row(settings: Settings, scene: Scene, run: GraspLoop, rollout: Rollout,
               tester: OutcomeTest) -> dict[str, Any]:
    """The upper bound: the exploit grasp planned from home on a belief of the true surface."""
    rng = np.random.default_rng([scene.sample, 0x7A07])
    top = run.table_top
    pts, nrm = scene.true_object.sample_surface(4 * TRUTH_SAMPLES, rng)
    keep = (nrm[:, 2] > -0.5) & (pts[:, 2] > top + 0.005)  # not the face on the table
    pts, nrm = pts[keep][:TRUTH_SAMPLES], nrm[keep][:TRUTH_SAMPLES]
    belief = Belief(replace(settings, belief=replace(settings.belief, table_support=False)),
                    top, pts[0], nrm[0])
    belief.add(pts[1:], nrm[1:])
    ctx = GraspContext(1, belief, run.planner, np.random.default_rng(0), None, False,
                       settings.loop)
    planned = controller("exploit", settings).choose(ctx)
    touched = rollout(planned, np.random.default_rng(0))
    outcome = tester(touched, np.random.default_rng(0))
    return _row(scene, 0, TRUTH, outcome, len([c for c in touched.contacts if c.observation]))


def _row(scene: Scene, k: int, name: str, outcome: Any, n_contacts: int) -> dict[str, Any]:
    return {"sample": scene.sample, "object": scene.object_name, "k": int(k),
            "controller": name, **outcome.columns(), "n_contacts": int(n_contacts),
            "reason": outcome.lift.reason}


def run_design_task(task: Any) -> tuple[None, dict[str, Any], dict[str, Any]]:
    """A sweep task of the design (worker.RunTask with design "grasp"): (no episode, its run
    record with the scene's ``rows``, its timing record)."""
    from uagrasp.experiments.scenes import sample_scene
    from uagrasp.experiments.worker import _now, home_robot, worker_robot

    started, t0 = _now(), time.perf_counter()
    s = task.settings
    robot = home_robot(s.robot.preset, s.loop.home)
    scene = sample_scene(s.scene, task.sample, task.seed, robot=robot,
                         clearance=s.loop.contact_tolerance)
    worker_robot(s.robot.preset)
    rows = run_design(s, scene, task.seed, robot, task.explore_grasps,
                      task.design_controllers or DESIGN_CONTROLLERS)
    record = {"format": 1, "sample": task.sample, "controller": task.controller,
              "object": scene.object_name, "seed": task.seed, "config_digest": task.digest,
              "design": DESIGN, "explore_grasps": list(task.explore_grasps), "records": [],
              "rows": rows}
    timing = {"format": 1, "sample": task.sample, "controller": task.controller,
              "config_digest": task.digest, "started": started,
              "elapsed": time.perf_counter() - t0, "records": []}
    return None, record, timing


__all__ = ["DEFAULT_EXPLORE_GRASPS", "DESIGN", "DESIGN_COLUMNS", "DESIGN_CONTROLLERS", "TRUTH",
           "TRUTH_SAMPLES", "check_explore_grasps", "design_settings", "run_design",
           "run_design_task"]
