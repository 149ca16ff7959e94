"""A whole evaluation of the grasp problem on the compiled path equals the numpy reference.

``uagrasp.kernels`` selects the path of the per-evaluation work; the numpy code is the oracle.
On random trajectories near home of every robot preset, with a GPISP belief in front of the
hand and the table and self-collision models, every cost term's residuals and Jacobians and
the total cost agree to 1e-10 relative. The rows of convex pairs (box-box, hulls: GJK on the
compiled path, coal on the numpy path) agree to coal's GJK tolerance, 1e-9 m, in their
residuals; their Jacobians are not compared here, since where two faces are parallel the
witnesses, and with them the (sub)gradient, are not unique: tests/robot/test_kernels_proximity.py
checks those rows' witnesses and gradients.
"""

from __future__ import annotations

import numpy as np
import pytest

from uagrasp import kernels
from uagrasp.gpisp.model import GPISP
from uagrasp.robot import Kinematics, ProximityModel, default_table
from uagrasp.robots import load_robot
from uagrasp.taskspace import GraspSettings, grasp_problem
from uagrasp.taskspace.tasks import HeightTarget

pytestmark = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="numba is not installed")


GJK_TOLERANCE = 1e-9  # coal's (robot/proximity.py), the numpy path's for the convex pairs


def _closed_form_rows(problem, term: str, width: int) -> np.ndarray:
    """A mask (width,) of the term's rows that are not convex pairs (all, for a term that is
    not a collision TV)."""
    tv = next(t.tv for t in problem.terms if t.name == term)
    mask = np.ones(width, dtype=bool)
    proximity = getattr(tv, "proximity", None)
    if proximity is not None:
        convex = proximity._build_plan().convex
        mask[convex] = False
        if width == 2 * proximity.size:  # swept: the segment rows after the knot rows
            mask[proximity.size + convex] = False
    return mask


def _problem(name: str):
    robot = load_robot(name)
    kin = Kinematics(robot)
    hand = kin.state(robot.home).positions[kin.frame_names.index(robot.hand.wrist)]
    rng = np.random.default_rng(5)
    center = hand + np.array([0.0, -0.08, -0.05])
    dirs = rng.normal(size=(30, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    gp = GPISP()
    gp.add(center + 0.04 * dirs, dirs)
    obstacles = ProximityModel(robot, [default_table()])
    settings = GraspSettings(n_knots=8, align_knots=4, grasp_knots=3)
    target = [0.01] * len(robot.hand.fingertips)
    problem = grasp_problem(robot, gp, obstacles, settings, variance_target=target)
    # Every TV class the grasp problem does not use by default, on the compiled batch too.
    knots, ramp = problem.ramp(3)
    problem.add(HeightTarget("tips_height", target=float(center[2]), precision=1e2,
                             points=robot.hand.fingertips), knots, ramp)
    return robot, problem


@pytest.mark.parametrize("name", ["schunk_sdh", "panda", "panda_allegro"])
def test_compiled_evaluation_equals_numpy(name: str) -> None:
    robot, problem = _problem(name)
    rng = np.random.default_rng(11)
    span = robot.upper - robot.lower
    previous = kernels.kernels()
    active = 0
    try:
        for _ in range(3):
            X = np.clip(robot.home + rng.uniform(-0.3, 0.3, (problem.T + 1, robot.nv)),
                        robot.lower + 0.02 * span, robot.upper - 0.02 * span)
            X[0] = robot.home
            out = {}
            for path in ("numpy", "compiled"):
                kernels.set_kernels(path)
                out[path] = problem.evaluate(X)
            ref, got = out["numpy"], out["compiled"]
            assert set(got.residuals) == set(ref.residuals)
            for term in ref.residuals:
                scale = max(1.0, float(np.abs(ref.jacobians[term]).max()))
                exact = _closed_form_rows(problem, term, ref.residuals[term].shape[1])
                np.testing.assert_allclose(got.residuals[term][:, exact],
                                           ref.residuals[term][:, exact],
                                           rtol=1e-10, atol=1e-10 * scale, err_msg=term)
                np.testing.assert_allclose(got.jacobians[term][:, exact],
                                           ref.jacobians[term][:, exact],
                                           rtol=1e-10, atol=1e-10 * scale, err_msg=term)
                np.testing.assert_allclose(got.residuals[term], ref.residuals[term],
                                           rtol=0, atol=GJK_TOLERANCE * scale, err_msg=term)
            assert got.cost == pytest.approx(ref.cost, rel=1e-10, abs=1e-8)
            active += sum(int(np.count_nonzero(ref.residuals[t]))
                          for t in ("table", "self_collision"))
        assert active > 0  # the collision rows are not all inactive
    finally:
        kernels.set_kernels(previous)
