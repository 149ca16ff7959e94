"""Planning on your robot
=======================

From touched contacts to a trajectory a controller can take, on a setup of your own.

A Panda on a pedestal at the table's near edge, a crate on the table, and five contacts a
touch sensor reported on a box standing in front of the arm (world frame, metres, z up; the
table's top at 0.69 m). The planner builds the belief, plans the explore controller's grasp
from the robot's home posture, checks it between its knots against the table, the crate and
the robot's own body, and times it within the joint limits (TOPP-RA). The plan says what it
is: converged, meets its constraint rows, safe. Then a worked check: a motion of the arm
down to the table's height is refused, naming what it hits.

    python examples/on_your_robot.py [--quick] [--out DIR]
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from uagrasp.experiments.grasp_planner import GraspPlan, GraspPlanner, Table
from uagrasp.robot.world import Box, WorldObject, pose

# contacts on a 6 x 6 x 10 cm box on the table (its centre at (0, -0.66) m), outward normals
POINTS = [[0.03, -0.66, 0.74], [-0.03, -0.66, 0.74], [0.0, -0.63, 0.74], [0.0, -0.69, 0.74],
          [0.0, -0.66, 0.79]]
NORMALS = [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]]


def main(quick: bool = False, out: Path = Path("examples-output/on_your_robot")
         ) -> tuple[GraspPlanner, GraspPlan, Path]:
    """Plan, check and time the grasp; write the trajectory (JSON and CSV) into ``out``."""
    planner = GraspPlanner(
        "panda",
        # the world pose of the Panda's base: on a pedestal at the table's edge, facing it
        base=((0.0, -0.15, 0.69), (0.0, 0.0, -math.pi / 2)),
        table=Table(top=0.69, center=(0.0, -0.8), size=(1.2, 0.7)),
        obstacles=(WorldObject("crate", Box((0.1, 0.1, 0.1)), pose((0.45, -1.0, 0.74))),),
        controller="explore",
        planner={"n_knots": 10, "grasp_knots": 4, "align_knots": 6, "variance_knots": 4}
        if quick else None)
    belief = planner.belief(POINTS, NORMALS, noise=np.full(len(POINTS), 0.002))
    plan = planner.plan(belief, start="top_down")
    print(f"plan: {plan.status}")

    timed = planner.timed(plan)
    out.mkdir(parents=True, exist_ok=True)
    path = timed.write(out / "plan.json")
    timed.write(out / "plan.csv")
    print(f"trajectory: {len(timed.joint_names)} joints, {timed.duration:.2f} s, "
          f"{len(timed.times)} points -> {path}")

    # The worked check: from the home posture, the arm stretched forward and down (shoulder
    # and elbow, panda_joint2 and panda_joint4) until the gripper is at the table's height.
    # The check stops where a body first comes within its tolerance, and names both.
    down = planner.robot.home.copy()
    down[[1, 3]] = 1.3, -0.8
    check = planner.check(np.array([planner.robot.home, down]))
    where = "" if check.stop is None else f", stopped {check.stop:.2f} of the way"
    print(f"stretched down: safe {check.safe}{where}, touching {', '.join(check.touching)}")
    return planner, plan, path


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.partition("\n")[0])
    parser.add_argument("--quick", action="store_true", help="a shorter plan (the tests)")
    parser.add_argument("--out", type=Path, default=Path("examples-output/on_your_robot"))
    args = parser.parse_args()
    main(args.quick, args.out)
