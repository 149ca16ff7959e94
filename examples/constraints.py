"""A constrained problem
=====================

Reach over a box, as KOMO's sos / eq / ineq objectives.

Any term can be a constraint instead of a cost: ``add(tv, knots, kind="eq")`` asks phi = y*
exactly, ``kind="ineq"`` asks g <= 0 (g = phi - y* by default). Here the palm must end exactly
at a point (eq), stay above a height and keep 3 cm from the table and a box (ineq), and move
smoothly (a cost on its velocity, a TV of order 1). The hand's joints are frozen at home.

    python examples/constraints.py [--quick]
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from task_variable import FramePosition  # the TV of examples/task_variable.py

from uagrasp.robot import Box, ProximityModel, Robot, WorldObject, default_table, pose
from uagrasp.taskspace import (
    CollisionAvoidance,
    FrameVelocity,
    GaussNewton,
    PlanResult,
    TaskVariable,
    TrajectoryProblem,
)
from uagrasp.taskspace.tasks import KnotStates
from uagrasp.types import FloatArray

GOAL = (0.2, -0.7, 0.85)  # world frame, metres
MIN_HEIGHT = 0.76  # metres
CLEARANCE = 0.03  # metres


@dataclass(frozen=True, repr=False)
class Height(TaskVariable):
    """phi = -z of a frame (1,), metres: as kind="ineq" with target -h it keeps z >= h."""

    frame: str = "palm_center"

    @property
    def frames(self) -> tuple[str, ...]:
        return (self.frame,)

    def dim(self, nv: int) -> int:
        return 1

    def value(self, knots: KnotStates, reading: object) -> tuple[FloatArray, FloatArray]:
        i = knots.frame([self.frame])[0]
        return -knots.positions[:, i, 2:], -knots.jacobians[:, i, 2:3, :]


def main(quick: bool = False) -> tuple[Robot, ProximityModel, PlanResult]:
    """Plan the constrained reach; returns the robot, the obstacles and the plan."""
    robot = Robot()
    box = WorldObject("box", Box((0.10, 0.12, 0.12)), pose((0.25, -0.55, 0.75)))
    obstacles = ProximityModel(robot, [default_table(), box])
    hand = [name for name in robot.dof_names if name.startswith("sdh_")]
    n_knots = 12 if quick else 20
    problem = TrajectoryProblem(robot, robot.home, n_knots=n_knots, frozen=hand)
    problem.add(CollisionAvoidance("clear", proximity=obstacles, margin=CLEARANCE), kind="ineq")
    problem.add(Height("above", target=-MIN_HEIGHT), kind="ineq")
    problem.add(FrameVelocity("smooth", frame="palm_center", precision=10.0))  # order 1
    problem.add(FramePosition("reach", target=GOAL), [n_knots], kind="eq")
    plan = GaussNewton().solve(problem)
    print(f"{plan.status}, meets its constraints {plan.meets_constraints}, "
          f"violations {plan.violations}")
    return robot, obstacles, plan


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.partition("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer knots (the tests)")
    main(parser.parse_args().quick)
