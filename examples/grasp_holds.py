"""Lift-testing grasps
===================

Explore a little, then grasp: every grasp is lift-tested in MuJoCo and its contacts' analytic
quality measured on the true object (``outcome.lift``, ``uagrasp run --lift``).

The exploit controller aims the fingertips where the belief is surest (paper IV-C). After each
grasp's close() the lift test squeezes the fingers with bounded torques, lifts the palm 10 cm
in 1 s and holds it 1 s; the grasp holds if the object stays within 2 cm and 15 degrees of its
start pose in the palm frame, clear of the table. Force closure and the Ferrari-Canny epsilon
are computed from the same contacts with their true normals.

    python examples/grasp_holds.py [--quick]
"""

from __future__ import annotations

import argparse

from uagrasp.experiments.loop import Episode, run_episode
from uagrasp.experiments.scenes import sample_scene
from uagrasp.experiments.settings import load_settings, profile_settings
from uagrasp.robot.homes import robot_at_home
from uagrasp.robot.lift import LiftSettings
from uagrasp.robot.presets import load_robot

SAMPLE = 1  # a scene with the small cylinder


def main(quick: bool = False) -> Episode:
    """Three grasps of ``explore-exploit``-like play: explore, then exploit (quick: smaller
    plans), each lift-tested; returns the episode (its records carry the outcome)."""
    overrides = ["outcome.lift=true", "loop.grasps=3", "scene.objects=['small']"]
    if quick:
        overrides += ["planner.n_knots=10", "loop.max_iterations=10", "metrics.resolution=16"]
    settings = load_settings(None, overrides, base=profile_settings("best"))
    robot = robot_at_home(load_robot(settings.robot.preset), settings.loop.home)
    scene = sample_scene(settings.scene, SAMPLE, robot=robot)
    episode = run_episode(settings, scene, "exploit", robot=robot, keep_traces=True)
    print(f"the lift test: {LiftSettings().duration:.1f} s simulated; mu = "
          f"{settings.outcome.quality_mu} for the analytic quality")
    for r, trace in zip(episode.records, episode.traces):
        lift = trace.outcome.lift if trace.outcome is not None else None
        how = (f"moved {1000 * lift.displacement:.1f} mm, turned {lift.rotation:.1f} deg"
               if lift is not None else "")
        print(f"grasp {r.grasp}: {r.n_contacts} contacts, lifted {bool(r.lifted)} ({how}), "
              f"force closure {bool(r.force_closure)}, Ferrari-Canny {r.ferrari_canny:.3f}, "
              f"{r.fingers_in_contact} fingers on it at the end, eps {r.eps:.3f}")
    return episode


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.partition("\n")[0])
    parser.add_argument("--quick", action="store_true", help="smaller plans")
    main(quick=parser.parse_args().quick)
