"""A task variable of your own
===========================

The palm reaches a point, planned by Gauss-Newton.

A task variable (TV) is a frozen dataclass with ``dim`` and ``value``: phi and its Jacobian,
vectorised over the knots it acts on. The residual r = sqrt(rho) (phi - y*) is formed for you;
the problem decides at which knots the TV acts and with which schedule (here a ramp over the
last 5 knots).

    python examples/task_variable.py [--quick]
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np

from uagrasp.robot import Kinematics, Robot
from uagrasp.taskspace import GaussNewton, PlanResult, TaskVariable, TrajectoryProblem
from uagrasp.taskspace.tasks import KnotStates
from uagrasp.types import FloatArray

TARGET = (0.05, -0.6, 0.8)  # world frame, metres


@dataclass(frozen=True, repr=False)
class FramePosition(TaskVariable):
    """phi = world position of a task frame (3,), metres; J = its linear Jacobian (3, nv)."""

    frame: str = "palm_center"

    @property
    def frames(self) -> tuple[str, ...]:
        return (self.frame,)

    def dim(self, nv: int) -> int:
        return 3

    def value(self, knots: KnotStates, reading: object) -> tuple[FloatArray, FloatArray]:
        i = knots.frame([self.frame])[0]
        return knots.positions[:, i], knots.jacobians[:, i, :3, :]


def main(quick: bool = False) -> tuple[Robot, PlanResult]:
    """Plan the reach; returns the robot and the plan (``quick`` plans fewer knots)."""
    robot = Robot()
    problem = TrajectoryProblem(robot, robot.home, n_knots=10 if quick else 20)
    knots, ramp = problem.ramp(5)
    problem.add(FramePosition("reach", target=TARGET, precision=1e3), knots, ramp)
    plan = GaussNewton().solve(problem)
    state = Kinematics(robot).state(plan.trajectory[-1])
    miss = np.linalg.norm(state.positions[state.index("palm_center")] - TARGET)
    print(f"{plan.status} after {len(plan.iterations)} iterations, palm {miss * 1e3:.2f} mm "
          f"from the target; trajectory {plan.trajectory.shape}")
    return robot, plan


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.partition("\n")[0])
    parser.add_argument("--quick", action="store_true", help="a shorter plan (the tests)")
    main(parser.parse_args().quick)
